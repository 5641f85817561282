"""The ``recorder`` node as a real process over DDS, checked through rosbags and mcap_ros2."""

import json
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, Dict, List

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String
import yaml

from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes.recorder import CONTRACT, DEFAULT_TOPICS, is_recording

pytestmark = [pytest.mark.ros,
              pytest.mark.filterwarnings('ignore::DeprecationWarning')]

REPO = Path(__file__).resolve().parent.parent
TS = get_typestore(Stores.ROS2_JAZZY)
ACK = Duration(seconds=15.0)
DEEP = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _wait_for(predicate: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.05)


class _Recorder:
    """A recorder process with its output captured in files."""

    def __init__(self, env: Dict[str, str], tmp: Path, *ros_args: str,
                 executor: str = 'single'):
        self.out_file = open(tmp / 'recorder.out', 'w+')
        self.err_file = open(tmp / 'recorder.err', 'w+')
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'srcseek_ros', 'recorder', '--executor', executor,
             '--ros-args', *ros_args],
            env=env, cwd=str(REPO), stdout=self.out_file, stderr=self.err_file)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self.kill()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        for f in (self.out_file, self.err_file):
            if not f.closed:
                f.close()

    def log(self) -> str:
        path = Path(self.err_file.name)
        return path.read_text() + Path(self.out_file.name).read_text()


@pytest.fixture
def ros_node(in_process_ros):
    """Give the test its own rclpy node, on the test's domain."""
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node('recorder_test', context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def recorders():
    """Track recorder processes started by a test, so none is left running."""
    started: List[_Recorder] = []
    yield started
    for r in started:
        r.kill()


def _topics(bag: Path) -> Dict[str, tuple]:
    with Reader(bag) as reader:
        return {c.topic: (c.msgtype, c.msgcount, c.ext.offered_qos_profiles)
                for c in reader.connections}


def _messages(bag: Path) -> Dict[str, list]:
    out: Dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, TS.deserialize_cdr(raw, conn.msgtype)))
    return out


def _publish_acked(pub, msgs, each: bool = False) -> None:
    for m in msgs:
        pub.publish(m)
        if each:
            assert pub.wait_for_all_acked(ACK)
    assert pub.wait_for_all_acked(ACK)


@pytest.mark.parametrize('executor', ['single', 'events'])
def test_records_listed_topics_exactly(ros_env, ros_node, recorders, tmp_path, executor):
    """
    Every message published after start (and a latched one before) is in the bag.

    On either executor; on the EventsExecutor (no MessageInfo with a serialized message)
    the publish time is the receive time, on the SingleThreadedExecutor the writer's
    source timestamp, at or before it.
    """
    out = tmp_path / 'bags' / 'run1'
    state_pub = ros_node.create_publisher(String, topics.STATE, qos.LATCHED)
    state_pub.publish(String(data='LOOP'))  # latched before the recorder exists
    listed = [topics.CMD_VEL, topics.ODOM, topics.STATE, topics.LAMBDA, topics.DIAGNOSTICS,
              'extra/chatter']
    rec = _Recorder(ros_env, tmp_path, '-p', f'recorder.output:={out}',
                    '-p', f'recorder.topics:={listed!r}',
                    '-p', 'recorder.discovery_period:=0.2', '-p', 'recorder.chunk_size:=4096',
                    '-p', 'recorder.diagnostics_period:=0.0',  # /diagnostics: ours only
                    executor=executor)
    recorders.append(rec)
    cmd_pub = ros_node.create_publisher(Twist, topics.CMD_VEL, qos.COMMAND)
    odom_pub = ros_node.create_publisher(Odometry, topics.ODOM, DEEP)
    lambda_pub = ros_node.create_publisher(Float64, topics.LAMBDA, DEEP)
    diag_pub = ros_node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DEEP)
    chatter_pub = ros_node.create_publisher(String, 'extra/chatter', DEEP)
    contract = ['/cmd_vel', '/odom', '/guidance/state', '/guidance/lambda', '/diagnostics']
    _wait_for(lambda: is_recording(ros_node, contract), 'the recorder subscriptions')
    pubs = [cmd_pub, odom_pub, lambda_pub, diag_pub, chatter_pub, state_pub]
    _wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs),
              'the publishers to match the recorder')
    assert rec.proc.poll() is None, rec.log()

    twists = []
    for i in range(20):
        t = Twist()
        t.linear.x = 0.6
        t.angular.z = 0.01 * i
        twists.append(t)
    _publish_acked(cmd_pub, twists, each=True)  # depth 1: one at a time, as a controller
    odoms = []
    for i in range(15):
        o = Odometry()
        o.header.frame_id = topics.ODOM_FRAME
        o.header.stamp.sec = 100 + i
        o.child_frame_id = topics.BASE_FRAME
        o.pose.pose.position.x = float(i)
        o.pose.covariance[0] = 0.5 * i
        odoms.append(o)
    _publish_acked(odom_pub, odoms)
    _publish_acked(lambda_pub, [Float64(data=float(i) / 4) for i in range(10)])
    _publish_acked(diag_pub, [DiagnosticArray(status=[DiagnosticStatus(name='rec', message=m)])
                              for m in ('a', 'b', 'c')])
    _publish_acked(chatter_pub, [String(data=f'chat{i}') for i in range(5)])
    _publish_acked(state_pub, [String(data='SWITCH')])

    assert rec.stop(signal.SIGINT) == 0, rec.log()
    found = _topics(out)
    counts = {t: n for t, (_, n, _) in found.items()}
    assert counts == {'/cmd_vel': 20, '/odom': 15, '/guidance/state': 2,
                      '/guidance/lambda': 10, '/diagnostics': 3, '/extra/chatter': 5}
    assert found['/cmd_vel'][0] == CONTRACT[topics.CMD_VEL]
    assert found['/odom'][0] == CONTRACT[topics.ODOM]
    assert found['/extra/chatter'][0] == 'std_msgs/msg/String'
    state_qos = found['/guidance/state'][2]
    assert [q.durability.name for q in state_qos] == ['TRANSIENT_LOCAL']
    assert [q.reliability.name for q in found['/cmd_vel'][2]] == ['RELIABLE']
    assert [q.durability.name for q in found['/odom'][2]] == ['VOLATILE']

    msgs = _messages(out)
    assert [m.angular.z for _, m in msgs['/cmd_vel']] == pytest.approx(
        [0.01 * i for i in range(20)])
    assert [m.pose.pose.position.x for _, m in msgs['/odom']] == [float(i) for i in range(15)]
    assert [m.header.stamp.sec for _, m in msgs['/odom']] == list(range(100, 115))
    assert msgs['/odom'][7][1].pose.covariance[0] == 3.5
    assert msgs['/odom'][0][1].child_frame_id == 'base_link'
    assert [m.data for _, m in msgs['/guidance/state']] == ['LOOP', 'SWITCH']
    assert [m.data for _, m in msgs['/guidance/lambda']] == [i / 4 for i in range(10)]
    assert [m.status[0].message for _, m in msgs['/diagnostics']] == ['a', 'b', 'c']
    assert [m.data for _, m in msgs['/extra/chatter']] == [f'chat{i}' for i in range(5)]
    stamps = [s for s, _ in msgs['/cmd_vel']]
    assert stamps == sorted(stamps) and stamps[0] > 1_600_000_000 * 10 ** 9  # wall clock

    by_topic: Dict[str, list] = {}
    for m in read_ros2_messages(str(out / 'run1_0.mcap')):
        by_topic.setdefault(m.channel.topic, []).append(m.ros_msg)
        sent, got = m.publish_time_ns, m.log_time_ns
        assert sent == got if executor == 'events' else 0 < sent <= got, m.channel.topic
    assert {t: len(v) for t, v in by_topic.items()} == counts
    assert [m.linear.x for m in by_topic['/cmd_vel']] == [0.6] * 20
    assert by_topic['/diagnostics'][1].status[0].name == 'rec'

    log = rec.log()
    assert ("spinning on rclpy's EventsExecutor" in log) == (executor == 'events')
    assert 'recording 6 topics to' in log
    assert '/cmd_vel: 20 messages' in log and '/extra/chatter: 5 messages' in log


def test_namespaced_run_with_default_topics(ros_env, ros_node, recorders, tmp_path):
    """Under -r __ns:=/robot1 the contract resolves into /robot1; SIGTERM still closes."""
    out = tmp_path / 'ns_bag'
    rec = _Recorder(ros_env, tmp_path, '-r', '__ns:=/robot1', '-p', f'recorder.output:={out}',
                    '-p', 'recorder.discovery_period:=0.2',
                    '-p', 'recorder.diagnostics_period:=0.0')
    recorders.append(rec)
    expected = [ros_node.resolve_topic_name(f'/robot1/{t}') if not t.startswith('/') else t
                for t in DEFAULT_TOPICS]
    _wait_for(lambda: is_recording(ros_node, expected, recorder_namespace='/robot1'),
              'the recorder subscriptions in /robot1')
    cmd_pub = ros_node.create_publisher(Twist, '/robot1/cmd_vel', DEEP)
    other_pub = ros_node.create_publisher(Twist, '/cmd_vel', DEEP)  # another robot's
    diag_pub = ros_node.create_publisher(DiagnosticArray, '/diagnostics', DEEP)
    sensor = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    odom_pub = ros_node.create_publisher(Odometry, '/robot1/odom', sensor)  # a real driver

    def recorder_odom_reliability():
        return [s.qos_profile.reliability for s in
                ros_node.get_subscriptions_info_by_topic('/robot1/odom')
                if s.node_name == 'recorder']

    _wait_for(lambda: recorder_odom_reliability() == [ReliabilityPolicy.BEST_EFFORT],
              'the recorder to re-subscribe /robot1/odom best effort')
    _wait_for(lambda: cmd_pub.get_subscription_count() >= 1
              and diag_pub.get_subscription_count() >= 1, 'matching publishers')
    _publish_acked(cmd_pub, [Twist() for _ in range(12)])
    _publish_acked(other_pub, [Twist() for _ in range(4)])
    _publish_acked(diag_pub, [DiagnosticArray() for _ in range(2)])
    for i in range(3):
        o = Odometry()
        o.pose.pose.position.y = float(i)
        odom_pub.publish(o)

    assert rec.stop(signal.SIGTERM) == 0, rec.log()
    found = _topics(out)
    assert found['/robot1/cmd_vel'][1] == 12
    assert found['/diagnostics'][1] == 2
    assert '/cmd_vel' not in found
    assert all(t.startswith('/robot1/') or t == '/diagnostics' for t in found)
    odom_type, odom_count, odom_qos = found['/robot1/odom']
    assert odom_type == 'nav_msgs/msg/Odometry'
    assert [q.reliability.name for q in odom_qos] == ['BEST_EFFORT']
    assert odom_count <= 3  # best effort: what arrived, in order
    ys = [m.pose.pose.position.y for _, m in _messages(out).get('/robot1/odom', [])]
    assert ys == sorted(ys) and set(ys) <= {0.0, 1.0, 2.0}
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['custom_data']['namespace'] == '/robot1'
    # the contract name -> graph topic map analyze reads (namespace applied)
    topic_map = json.loads(info['custom_data']['srcseek_ros.topics'])
    assert topic_map['odom'] == '/robot1/odom' and topic_map['/clock'] == '/clock'
    assert info['message_count'] == 14 + odom_count


@pytest.mark.parametrize('case', ['existing', 'missing', 'escape'])
def test_bad_output_exits_2_with_one_line(ros_env, tmp_path, case):
    """An existing, missing or escaping output path: exit code 2, one clear stderr line."""
    existing = tmp_path / 'old_bag'
    existing.mkdir()
    args = {'existing': ['-p', f'recorder.output:={existing}'],
            'missing': [],
            'escape': ['-p', 'recorder.output:=../outside',
                       '-p', f'recorder.output_root:={tmp_path / "root"}']}[case]
    proc = subprocess.run(
        [sys.executable, '-m', 'srcseek_ros', 'recorder', '--ros-args', *args],
        env=ros_env, cwd=str(REPO), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    expected = {'existing': 'already exists', 'missing': 'recorder.output must be set',
                'escape': 'outside the output root'}[case]
    assert lines[0].startswith('error: ') and expected in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ['old_bag']
    assert list(existing.iterdir()) == []


def test_sim_time_stamps_and_clock_recording(ros_env, ros_node, recorders, tmp_path):
    """Under use_sim_time, log times come from /clock, and /clock is recorded when listed."""
    out = tmp_path / 'sim_bag'
    rec = _Recorder(ros_env, tmp_path, '-p', f'recorder.output:={out}',
                    '-p', 'use_sim_time:=true', '-p', 'recorder.flush_period:=0.1',
                    '-p', "recorder.topics:=['/clock', 'cmd_vel']")
    recorders.append(rec)
    clock_pub = ros_node.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
    cmd_pub = ros_node.create_publisher(Twist, topics.CMD_VEL, DEEP)
    _wait_for(lambda: is_recording(ros_node, ['/clock', '/cmd_vel']), 'the recorder')
    _wait_for(lambda: cmd_pub.get_subscription_count() >= 1
              and clock_pub.get_subscription_count() >= 2, 'matching publishers')
    sim_ns = 50 * 10 ** 9
    tick = Clock()
    tick.clock.sec = 50

    def clock_count() -> int:
        try:
            info = yaml.safe_load((out / 'metadata.yaml').read_text())
        except (OSError, yaml.YAMLError):
            return 0
        return sum(t['message_count'] for t in
                   info['rosbag2_bagfile_information']['topics_with_message_count']
                   if t['topic_metadata']['name'] == '/clock')

    def clock_seen() -> bool:
        clock_pub.publish(tick)
        return clock_count() >= 5

    _wait_for(clock_seen, 'the recorder to record /clock')
    _publish_acked(cmd_pub, [Twist() for _ in range(6)])
    assert rec.stop() == 0, rec.log()
    msgs = _messages(out)
    assert len(msgs['/cmd_vel']) == 6
    assert {s for s, _ in msgs['/cmd_vel']} == {sim_ns}
    assert all(m.clock.sec == 50 for _, m in msgs['/clock'])
    assert _topics(out)['/clock'][0] == 'rosgraph_msgs/msg/Clock'


def test_recorder_reports_counts_on_diagnostics(ros_env, ros_node, recorders, tmp_path):
    """The recorder's /diagnostics status carries per-topic received and committed counts."""
    out = tmp_path / 'diag'
    rec = _Recorder(ros_env, tmp_path, '-p', f'recorder.output:={out}',
                    '-p', f'recorder.topics:={[topics.LAMBDA, "never/published"]!r}',
                    '-p', 'recorder.diagnostics_period:=0.2', '-p', 'recorder.flush_period:=0.2')
    recorders.append(rec)
    seen: List[DiagnosticStatus] = []
    ros_node.create_subscription(
        DiagnosticArray, topics.DIAGNOSTICS,
        lambda m: seen.extend(s for s in m.status if s.name.endswith(': recorder')), 10)
    pub = ros_node.create_publisher(Float64, topics.LAMBDA, DEEP)
    _wait_for(lambda: is_recording(ros_node, ['/guidance/lambda']), 'the recorder')
    _wait_for(lambda: pub.get_subscription_count() >= 1, 'the recorder subscription')
    _publish_acked(pub, [Float64(data=float(i)) for i in range(7)])

    executor = SingleThreadedExecutor(context=ros_node.context)
    executor.add_node(ros_node)

    def reported() -> bool:
        executor.spin_once(timeout_sec=0.05)
        if not seen:
            return False
        values = {kv.key: kv.value for kv in seen[-1].values}
        return values.get('/guidance/lambda.committed') == '7'

    _wait_for(reported, 'a diagnostics report with the committed count')
    values = {kv.key: kv.value for kv in seen[-1].values}
    assert values['/guidance/lambda.received'] == '7'
    assert values['no_publisher'] == '/never/published'
    assert seen[-1].level == DiagnosticStatus.OK
    assert rec.stop(signal.SIGINT) == 0, rec.log()


def test_killed_recorder_bag_is_recovered_for_standard_readers(ros_env, ros_node, recorders,
                                                               tmp_path):
    """SIGKILL mid-run: the committed messages survive, and ``recover`` makes rosbags open them."""
    out = tmp_path / 'killed'
    rec = _Recorder(ros_env, tmp_path, '-p', f'recorder.output:={out}',
                    '-p', f'recorder.topics:={[topics.LAMBDA]!r}',
                    '-p', 'recorder.flush_period:=0.2', '-p', 'recorder.diagnostics_period:=0.0')
    recorders.append(rec)
    pub = ros_node.create_publisher(Float64, topics.LAMBDA, DEEP)
    _wait_for(lambda: is_recording(ros_node, ['/guidance/lambda'])
              and pub.get_subscription_count() >= 1, 'the recorder')
    _publish_acked(pub, [Float64(data=float(i)) for i in range(25)])

    def committed() -> int:
        try:
            info = yaml.safe_load((out / 'metadata.yaml').read_text())
        except (OSError, yaml.YAMLError):
            return 0
        return info['rosbag2_bagfile_information']['message_count']

    _wait_for(lambda: committed() == 25, 'the recorder to commit the messages')
    rec.proc.kill()
    rec.proc.wait(timeout=10)
    with pytest.raises(Exception):  # noqa: B017 - no summary or footer: rosbags refuses it
        _messages(out)

    fixed = tmp_path / 'fixed'
    proc = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'recover', str(out),
                           '--out', str(fixed)], env=ros_env, cwd=str(REPO),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert yaml.safe_load(proc.stdout)['topics'] == {'/guidance/lambda': 25}
    assert [m.data for _, m in _messages(fixed)['/guidance/lambda']] == [
        float(i) for i in range(25)]
    assert [q.reliability.name for q in _topics(fixed)['/guidance/lambda'][2]] == ['RELIABLE']
