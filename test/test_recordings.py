"""
Recordings survive how runs end: SIGINT/SIGTERM to ``sim``, SIGKILL to the recorder.

A stopped run leaves a complete bag whose counts equal what the recorder says it
received; a killed recorder leaves an ``.mcap`` readable up to its last completed chunk,
losing at most one chunk; an existing or unwritable ``--out`` is a clear start-up error.
"""

import json
import re
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import pytest
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from ros_harness import (driver, kill_group, process, ROOT, spin_until,  # noqa: F401
                         start_sim_past, stop_process, stream_mcap_messages)
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import ns_from_sec, odometry_msg, stamp_from_ns

pytestmark = pytest.mark.ros
PRESET = ROOT / 'config' / 'paper_stationary.yaml'


def _bag_counts(bag):
    counts = {}
    with AnyReader([bag]) as reader:
        for con, _, _ in reader.messages():
            counts[con.topic] = counts.get(con.topic, 0) + 1
    return counts


def _metadata_counts(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count'] if t['message_count']}


def _recorder_log_counts(log_text):
    """Per-topic counts from the recorder's shutdown summary (what it received)."""
    found = re.finditer(r'\[recorder\]:\s+(/\S+): (\d+) messages', log_text)
    return {m.group(1): int(m.group(2)) for m in found if int(m.group(2))}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_to_sim_leaves_a_complete_bag(sig, driver, ros_env, in_process_ros,  # noqa
                                             tmp_path):
    """SIGINT or SIGTERM to sim: exit 130, every child clean, bag == recorder's counts."""
    node, ex = driver
    out = tmp_path / 'run'
    cmds = []
    node.create_subscription(Twist, topics.CMD_VEL, cmds.append, qos.COMMAND)
    argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET), '--rtf', '5',
            '--duration', '300', '--out', str(out), '--domain-id', str(in_process_ros)]
    # Stop a running graph: guidance commanding (on a busy host the estimator can take a
    # few sim seconds to be discovered, and until its first estimate there is no cmd_vel).
    proc = start_sim_past(ex, node, argv, ros_env, 5.0, until=lambda: len(cmds) >= 20)
    try:
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            stop_process(proc, signal.SIGINT, 60.0)
        kill_group(proc)
    assert proc.returncode == 130, stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ended'] == 'interrupted'
    assert all(c == 0 for c in summary['exit_codes'].values()), summary['exit_codes']
    bag = out / 'bag'
    counts = _bag_counts(bag)
    assert counts == _metadata_counts(bag)
    received = _recorder_log_counts((out / 'logs' / 'recorder.log').read_text())
    assert received and received == counts, (received, counts)
    assert counts['/odom'] > 50 and counts['/cmd_vel'] > 10


def test_sigkill_recorder_loses_at_most_one_chunk(driver, ros_env, tmp_path):  # noqa: F811
    """SIGKILL: the .mcap reads up to the last chunk; the loss is below one chunk's bytes."""
    node, ex = driver
    # A history deep enough for the whole burst: a KEEP_LAST writer overwrites samples
    # not yet delivered once its history is full, which would lose them before the recorder.
    pub = node.create_publisher(Odometry, topics.ODOM,
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    chunk = 8192
    bag = tmp_path / 'bag'
    argv = [sys.executable, '-m', 'srcseek_ros', 'recorder', '--ros-args',
            '-p', f'recorder.output:={bag}', '-p', "recorder.topics:=['odom']",
            '-p', f'recorder.chunk_size:={chunk}', '-p', 'recorder.flush_period:=0.0',
            '-p', 'recorder.diagnostics_period:=0.2']
    handled = {'n': 0}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': recorder'):
                values = {kv.key: kv.value for kv in status.values}
                handled['n'] = int(values.get('/odom.received', 0))

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 10)
    sent = 0
    with process(argv, ros_env, tmp_path / 'recorder.log', stop_signal=signal.SIGKILL) as rec:
        # The recorder subscribes odom (a driver input) best effort first and upgrades to
        # reliable once it has seen that every publisher is reliable (before any message):
        # only a reliable subscription loses nothing published after matching.
        def recorder_reliable():
            return any(i.node_name == 'recorder' and
                       i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                       for i in node.get_subscriptions_info_by_topic('/odom'))
        assert spin_until(ex, recorder_reliable, 30.0, rec)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 30.0, rec)
        for k in range(400):
            pub.publish(odometry_msg(stamp_from_ns(ns_from_sec(0.05 * k)),
                                     Pose2D(0.01 * k, 0.0, 0.0), 0.5, 0.0, 'odom',
                                     'base_link'))
            sent += 1
            if k % 20 == 0:
                ex.spin_once(timeout_sec=0.01)
        assert spin_until(ex, lambda: pub.wait_for_all_acked(Duration(seconds=0.1)), 30.0,
                          rec)
        # Acknowledged by DDS is not yet handled by the recorder: wait until its own
        # report says every message reached the writer; only then is the loss bounded
        # by the chunk that was not yet complete.
        assert spin_until(ex, lambda: handled['n'] == sent, 30.0, rec), handled
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
        assert rec.returncode == -signal.SIGKILL
    files = list(bag.glob('*.mcap'))
    assert len(files) == 1
    got = stream_mcap_messages(files[0])
    size = len(got[0][1]) if got else 0
    assert got and all(t == '/odom' for t, _ in got)
    lost = sent - len(got)
    assert 0 <= lost * size < chunk + size, (sent, len(got), size)
    # the messages kept are the first ones, in order
    xs = [deserialize_message(d, Odometry).pose.pose.position.x for _, d in got]
    assert xs == pytest.approx([0.01 * k for k in range(len(got))])
    assert _metadata_counts(bag) == {'/odom': len(got)}


def test_existing_or_unwritable_out_is_a_startup_error(ros_env, tmp_path):
    """Refuse ``sim --out`` onto a bag or under a file: exit 2, one line with the path."""
    taken = tmp_path / 'taken'
    (taken / 'bag').mkdir(parents=True)
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    for out, expect in ((taken, 'already holds a bag'), (blocker / 'sub', str(blocker))):
        proc = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'sim', '--params',
                               str(PRESET), '--out', str(out)],
                              env=ros_env, cwd=str(ROOT), capture_output=True, text=True,
                              timeout=60)
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and lines[0].startswith('error: ') and expect in lines[0], \
            proc.stderr
