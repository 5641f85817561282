"""
``replay``: a recorded bag played into a fresh estimator process reproduces its estimates.

The bag (written with ``rosbags``) holds odometry and measurements at the same stamps, so
the estimator pairs every measurement exactly; replayed in order it must fuse the same
measurements with the same time steps as the recording and give the same estimates.
Tolerance: 1e-6 m on position and 1e-6 relative on tr(P) (the floats differ only by the
nanosecond rounding of stamps).
"""

import subprocess
import time

from geometry_msgs.msg import PoseWithCovarianceStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from test_analyze import PYTHON, ROOT, run_cli, simulate, write_bag

from srcseek_ros.analysis.bagread import read_bag
from srcseek_ros.replay import qos_for

pytestmark = pytest.mark.ros
PARAMS = ROOT / 'config' / 'paper_stationary.yaml'


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_replay_into_fresh_estimator_reproduces_estimates(tmp_path, ros_env, in_process_ros):
    """
    Every recorded estimate comes back from the replayed graph, to 1e-6.

    The estimator subscribes its sensor streams best effort by default (a SensorDataQoS
    driver must match), and a best-effort reader gets no retransmission: once a run lost the
    last measurement (299 of 300 estimates).  Exact re-estimation asks for reliable inputs,
    as ``sim`` does, so replay's linger waits until they are acknowledged.
    """
    sim = simulate(duration=30.0)
    bag = write_bag(tmp_path / 'run', sim)
    recorded = {int(round(r['t'] * 1e9)): r for r in sim['rows']}
    est = subprocess.Popen([PYTHON, '-m', 'srcseek_ros', 'estimator', '--ros-args',
                            '--params-file', str(PARAMS), '-p', 'use_sim_time:=true',
                            '-p', 'qos_overrides./odom.subscription.reliability:=reliable',
                            '-p', 'qos_overrides./measurement.subscription.reliability:='
                            'reliable'],
                           env=ros_env, cwd=ROOT, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node('replay_test')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    got, clocks = {}, []
    node.create_subscription(
        PoseWithCovarianceStamped, '/estimate',
        lambda m: got.__setitem__(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, m),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock.sec), 10)
    replay = None
    try:
        deadline = time.monotonic() + 60
        while node.count_publishers('/estimate') == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        assert node.count_publishers('/estimate') > 0, est.stderr.read() if est.poll() else ''
        for topic in ('/odom', '/measurement'):
            while (not node.get_subscriptions_info_by_topic(topic)
                   and time.monotonic() < deadline):
                ex.spin_once(timeout_sec=0.1)
            subs = node.get_subscriptions_info_by_topic(topic)
            assert [s.qos_profile.reliability for s in subs] == [ReliabilityPolicy.RELIABLE]
        replay = subprocess.Popen(
            [PYTHON, '-m', 'srcseek_ros', 'replay', str(bag), '--rate', '5', '--topics', 'odom',
             'measurement', '--wait-for-subscriber', 'odom', '--wait-for-subscriber',
             'measurement'], env=ros_env, cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and (replay.poll() is None
                                               or len(got) < len(recorded)):
            ex.spin_once(timeout_sec=0.1)
            if replay.poll() is not None and replay.returncode != 0:
                break
        out, err = replay.communicate(timeout=10)
        assert replay.returncode == 0, err
        assert 'Traceback' not in err
    finally:
        if replay is not None:
            _stop(replay)
        _stop(est)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    assert set(got) == set(recorded), (len(got), len(recorded))
    for ns, msg in got.items():
        r = recorded[ns]
        assert abs(msg.pose.pose.position.x - r['ex']) < 1e-6
        assert abs(msg.pose.pose.position.y - r['ey']) < 1e-6
        tr = msg.pose.covariance[0] + msg.pose.covariance[7]
        assert abs(tr - (r['pxx'] + r['pyy'])) <= 1e-6 * (r['pxx'] + r['pyy'])
    assert clocks and max(clocks) >= 25, 'the bag time did not reach /clock'


def test_qos_follows_the_recording(tmp_path):
    """Best effort and transient_local as recorded; reliable/volatile by default."""
    sim = simulate(duration=2.0)
    bag = read_bag(write_bag(tmp_path / 'run', sim))
    state = qos_for(bag.topics['/guidance/state'])
    assert state.durability.name == 'TRANSIENT_LOCAL' and state.depth == 1
    odom = qos_for(bag.topics['/odom'])
    assert odom.reliability.name == 'RELIABLE' and odom.depth == 50
    assert odom.durability.name == 'VOLATILE'


def test_bad_input_fails_cleanly(tmp_path, ros_env):
    """Missing bag, unknown topic, bad rate: a message and a non-zero exit, no traceback."""
    sim = simulate(duration=2.0)
    bag = write_bag(tmp_path / 'run', sim)
    for args, code, word in (((tmp_path / 'nope',), 1, 'no such file'),
                             ((bag, '--topics', 'nothing'), 2, 'not in the bag'),
                             ((bag, '--rate', '0'), 2, '--rate')):
        res = run_cli('replay', *args, env=ros_env)
        assert res.returncode == code, res.stderr
        assert word in res.stderr and 'Traceback' not in res.stderr
