"""
``sim --composed``: every node in one process on one executor, over real DDS.

One short run (RTF 5, 25 sim s: passes on a loaded two-core host) is shared by the
output and bag tests; the bag is checked by header stamps, never by delivery order.
Also: SIGINT leaves a complete bag, and a bad node parameter stops the run with one
line and exit code 2.  No timing asserts (the real-time factor reached is the
benchmark's, docs/BENCHMARKS.md part 3b).
"""

import json
import re
import signal
import subprocess
import sys

from geometry_msgs.msg import Twist
import pytest
from ros_harness import (driver, kill_group, ROOT, start_sim_past,  # noqa: F401
                         stop_process)
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.bringup.composed import nest, ros_args, write_node_params
from srcseek_ros.bringup.sim import clock_publish_period, odometry_period, sim_node_params
from srcseek_ros.core.params import load
from srcseek_ros.nodes import qos, topics
from srcseek_ros.ros_env import claim_domain, graph_env

PRESET = ROOT / 'config' / 'paper_stationary.yaml'
RTF = 5.0
DURATION = 25.0


def _ns(stamp) -> int:
    return stamp.sec * 10 ** 9 + stamp.nanosec


def _read_bag(path):
    """``{topic: [msg, ...]}`` of a bag, via rosbags (a standard reader)."""
    out = {}
    with AnyReader([path]) as reader:
        for con, _, raw in reader.messages():
            out.setdefault(con.topic, []).append(reader.deserialize(raw, con.msgtype))
    return out


def _metadata_counts(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count'] if t['message_count']}


@pytest.fixture(scope='module')
def composed_run(tmp_path_factory):
    """One ``sim --composed`` run; yields (process, summary, bag messages, run dir)."""
    out = tmp_path_factory.mktemp('composed') / 'run'
    with claim_domain() as claim:
        argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET),
                '--rtf', str(RTF), '--duration', str(DURATION), '--out', str(out),
                '--domain-id', str(claim.domain_id), '--composed']
        proc = subprocess.Popen(argv, env=graph_env(claim.domain_id), cwd=str(ROOT),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                process_group=0)
        try:
            stdout, stderr = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            stop_process(proc, signal.SIGINT, 60.0)
            stdout, stderr = proc.communicate()
            pytest.fail(f'sim --composed did not finish in 300 s; stderr: {stderr[-2000:]}')
        finally:
            kill_group(proc)
    summary = json.loads((out / 'summary.json').read_text())
    result = subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)
    yield result, summary, _read_bag(out / 'bag'), out


@pytest.mark.ros
@pytest.mark.shared_run
def test_composed_run_writes_the_outputs_of_a_process_run(composed_run):
    """Exit 0 at the duration; run dir, bag (metadata), summary and logs as ``sim`` writes."""
    proc, summary, _, out = composed_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary['bringup'] == 'composed' and summary['executor'] == 'single'
    assert summary['ended'] == 'duration'
    assert summary['exit_code'] == 0 and summary['unclean_exit'] == []
    assert set(summary['exit_codes']) == {'plant', 'field', 'estimator', 'guidance',
                                          'recorder'}
    assert all(c == 0 for c in summary['exit_codes'].values())
    assert summary['metrics_source'] == 'bag'
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert 'ended: duration (exit 0)' in proc.stdout
    log = (out / 'logs' / 'composed.log').read_text()
    for name in ('plant', 'field', 'estimator', 'guidance', 'recorder'):
        assert f'[{name}]' in log, name  # the nodes' log goes to the run's log
    # The recorder reports ready only once its driver inputs are reliable, so simulated
    # time starts after both upgrades (one process: the log's lines are in order).
    start = log.index('[plant]: starting')
    for topic in ('/odom', '/measurement'):
        assert -1 < log.find(f'[recorder]: {topic}: subscribing reliable') < start, topic


@pytest.mark.ros
@pytest.mark.shared_run
def test_composed_bag_holds_every_measurement_once_with_its_estimate(composed_run):
    """Every measurement stamp in (0, duration] once, an estimate of each, cmd_vel, /clock."""
    _, _, bag, _ = composed_run
    period_ns = int(round(load(str(PRESET))['sim.measurement_period'] * 1e9))
    end_ns = int(DURATION * 1e9)
    expected = list(range(period_ns, end_ns + 1, period_ns))
    meas = [_ns(m.header.stamp) for m in bag['/measurement']]
    in_window = sorted(s for s in meas if 0 < s <= end_ns)
    assert in_window == expected, sorted(set(expected) ^ set(in_window))[:20]
    estimates = {_ns(m.header.stamp) for m in bag['/estimate']}
    assert not set(expected) - estimates, sorted(set(expected) - estimates)[:20]
    truth = {_ns(m.header.stamp) for m in bag['/source/truth']}
    assert set(meas) <= truth
    cmds = bag['/cmd_vel']
    assert len(cmds) > 0.5 * DURATION / 0.1
    last = cmds[-1]
    assert last.linear.x == 0.0 and last.angular.z == 0.0  # guidance stopped first
    odom = [_ns(m.header.stamp) for m in bag['/odom']]
    assert max(odom) <= max(truth) + period_ns  # the plant stopped before the field
    # /clock at guidance's control period (the sim bring-up's plant.clock_publish_period)
    control_ns = int(round(load(str(PRESET))['guidance.control_period'] * 1e9))
    clocks = [_ns(c.clock) for c in bag['/clock']]
    assert clocks and all(c % control_ns == 0 for c in clocks)
    ticks = sorted({c for c in clocks if 0 < c <= end_ns})
    assert ticks == list(range(control_ns, end_ns + 1, control_ns))  # every guidance tick


@pytest.mark.ros
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_to_composed_sim_leaves_a_complete_bag(sig, driver, ros_env,  # noqa: F811
                                                      in_process_ros, tmp_path):
    """SIGINT or SIGTERM: exit 130, nodes stopped cleanly, bag == recorder's own counts."""
    node, ex = driver
    out = tmp_path / 'run'
    cmds = []
    node.create_subscription(Twist, topics.CMD_VEL, cmds.append, qos.COMMAND)
    argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET), '--rtf', '5',
            '--duration', '300', '--out', str(out), '--domain-id', str(in_process_ros),
            '--composed']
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
    msgs = _read_bag(bag)
    counts = {t: len(m) for t, m in msgs.items()}
    assert counts == _metadata_counts(bag)
    log = (out / 'logs' / 'composed.log').read_text()
    received = {m.group(1): int(m.group(2)) for m in re.finditer(
        r'\[recorder\]:\s+(/\S+): (\d+) messages', log) if int(m.group(2))}
    assert received and received == counts, (received, counts)
    # No gap in the measurements up to the last one recorded.
    stamps = sorted(_ns(m.header.stamp) for m in msgs['/measurement'])
    period_ns = int(round(load(str(PRESET))['sim.measurement_period'] * 1e9))
    assert stamps == list(range(period_ns, stamps[-1] + 1, period_ns))
    assert counts['/cmd_vel'] > 10


@pytest.mark.ros
def test_bad_node_parameter_stops_composed_run_with_one_line(ros_env, ros_domain, tmp_path):
    """A node refusing its parameter at start-up: exit 2, its one line on stderr, no bag."""
    params = tmp_path / 'bad.yaml'
    params.write_text(PRESET.read_text() + '\nrecorder:\n  ros__parameters:\n    recorder:\n'
                      '      queue_depth: 0\n', encoding='utf-8')
    out = tmp_path / 'run'
    proc = subprocess.run(
        [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(params), '--rtf', '5',
         '--duration', '5', '--out', str(out), '--domain-id', str(ros_domain), '--composed'],
        env=ros_env, cwd=str(ROOT), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), proc.stderr
    assert 'recorder.queue_depth' in lines[0]
    assert not (out / 'bag').exists()


def test_node_params_file_has_one_section_per_node(tmp_path):
    """Per-node values are nested under the node's fully qualified name."""
    path = write_node_params(tmp_path / 'p.yaml', '/a1', {
        'plant': {'plant.real_time_factor': 20.0, 'use_sim_time': False},
        'recorder': {'recorder.topics': ('odom', '/clock')}})
    doc = yaml.safe_load(path.read_text())
    assert doc == {'/a1/plant': {'ros__parameters': {'plant': {'real_time_factor': 20.0},
                                                     'use_sim_time': False}},
                   '/a1/recorder': {'ros__parameters': {
                       'recorder': {'topics': ['odom', '/clock']}}}}
    assert nest({'a.b.c': 1, 'a.d': 2}) == {'a': {'b': {'c': 1}, 'd': 2}}
    args = ros_args('user.yaml', path, '/a1', ['/clock:=/a1/clock'])
    assert args[args.index('--params-file') + 1] == 'user.yaml'  # the user's file first
    assert args[-4:] == ['-r', '__ns:=/a1', '-r', '/clock:=/a1/clock']


def test_sim_publishes_clock_at_the_control_period_where_it_is_whole_steps(tmp_path):
    """/clock every guidance control period if that is whole plant steps, else every step."""
    assert clock_publish_period({}) == pytest.approx(0.1)
    assert clock_publish_period({'guidance.control_period': 0.25}) == pytest.approx(0.25)
    assert clock_publish_period({'guidance.control_period': 0.125}) == 0.0
    assert clock_publish_period({'guidance.control_period': 0.02}) == 0.0
    assert clock_publish_period({'plant.clock_period': 0.1,
                                 'guidance.control_period': 0.3}) == pytest.approx(0.3)
    plant = sim_node_params(str(PRESET), 20.0, None, tmp_path / 'bag')['plant']
    assert plant['plant.clock_publish_period'] == pytest.approx(0.1)
    given = tmp_path / 'p.yaml'
    given.write_text(PRESET.read_text() + '\nplant:\n  ros__parameters:\n    plant:\n'
                     '      clock_publish_period: 0.05\n', encoding='utf-8')
    plant = sim_node_params(str(given), 20.0, None, tmp_path / 'bag')['plant']
    assert 'plant.clock_publish_period' not in plant  # the params file's value stands


def test_sim_publishes_odometry_at_the_longest_period_guidance_and_field_allow(tmp_path):
    """Odometry every 0.1 s for the paper's periods; one step where no longer one divides."""
    assert odometry_period({}) == pytest.approx(0.1)
    assert odometry_period({'guidance.control_period': 0.25}) == pytest.approx(0.05)
    assert odometry_period({'sim.measurement_period': 0.05}) == pytest.approx(0.05)
    assert odometry_period({'guidance.control_period': 0.2,
                            'sim.measurement_period': 0.3}) == pytest.approx(0.1)
    assert odometry_period({'guidance.control_period': 0.02}) == pytest.approx(0.05)
    assert odometry_period({'plant.clock_period': 0.1, 'guidance.control_period': 0.3,
                            'sim.measurement_period': 0.2}) == pytest.approx(0.1)
    plant = sim_node_params(str(PRESET), 20.0, None, tmp_path / 'bag')['plant']
    assert plant['plant.odom_period'] == pytest.approx(0.1)
    given = tmp_path / 'p.yaml'
    given.write_text(PRESET.read_text() + '    plant:\n      odom_period: 0.05\n')
    assert 'plant.odom_period' not in sim_node_params(str(given), 20.0, None,
                                                      tmp_path / 'bag')['plant']
