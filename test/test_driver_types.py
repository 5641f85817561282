"""
Real drivers' message types over DDS: every sensor type, TwistStamped, a robot run analysed.

- the estimator reads each supported scalar sensor type (``sensor.type``) and estimates;
- an unstamped ``std_msgs/Float64`` is refused at start-up with one line (estimator,
  guidance);
- ``sim`` with ``cmd_vel.type: twist_stamped`` (guidance -> plant) converges like Twist,
  and the bag's commands are TwistStamped on the control ticks in ``base_link``;
- ``robot`` against stand-in drivers (best-effort SensorDataQoS publishers, wall time,
  remapped names, TwistStamped base, Illuminance sensor) is analysed by ``analyze BAG``
  alone, and no subscription of ours requested reliability from the drivers.
"""

import json
import math
from pathlib import Path
import signal
import subprocess
import sys

from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos import qos_profile_sensor_data
from ros_harness import driver, node_process, run_node_once, spin_until  # noqa: F401
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.interfaces import SENSOR_TYPES
from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import (ns_from_stamp, odometry_msg, scalar_msg,
                                            sensor_class, stamp_from_ns, unicycle_command)

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'paper_stationary.yaml'
SOURCE = (6.0, 4.0)


@pytest.mark.parametrize('sensor', list(SENSOR_TYPES))
def test_estimator_reads_each_sensor_type(driver, ros_env, tmp_path, sensor):  # noqa: F811
    """Odometry + readings of ``sensor``'s type: estimates come, stamped as the readings."""
    node, ex = driver
    s = SENSOR_TYPES[sensor]
    field = GaussianField(12.0, 14.0, 0.01, 0.0)
    estimates = {}
    node.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE,
                             lambda m: estimates.setdefault(ns_from_stamp(m.header.stamp), m),
                             qos.STREAM)
    odom_pub = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
    meas_pub = node.create_publisher(sensor_class(s), topics.MEASUREMENT, qos.STREAM)
    params = {'sensor.type': sensor, 'field.amplitude': 12.0, 'field.sigma': 14.0,
              'field.noise_variance': 0.01, 'estimator.initial_estimate': [3.0, 3.0],
              'estimator.max_stamp_skew': 0.0}
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert spin_until(ex, lambda: odom_pub.get_subscription_count() > 0
                          and meas_pub.get_subscription_count() > 0, 20.0, proc)
        sent = []
        for k in range(30):
            t_ns = 1_000_000_000 + k * 100_000_000
            pose = Pose2D(2.0 * math.cos(0.2 * k), 2.0 * math.sin(0.2 * k), 0.2 * k)
            odom_pub.publish(odometry_msg(stamp_from_ns(t_ns), pose, 1.0, 1.0, 'odom',
                                          'base_link'))
            odom_pub.publish(odometry_msg(stamp_from_ns(t_ns + 50_000_000), pose, 1.0, 1.0,
                                          'odom', 'base_link'))
            z = field.value(pose.xy, SOURCE)
            meas_pub.publish(scalar_msg(s, stamp_from_ns(t_ns), z, 0.01, 'base_link'))
            sent.append(t_ns)
            spin_until(ex, lambda: t_ns in estimates, 3.0, proc)
        assert spin_until(ex, lambda: len(estimates) >= 25, 10.0, proc), (
            f'{len(estimates)} estimates from 30 {s.type_name} readings')
    assert set(estimates) <= set(sent)


@pytest.mark.parametrize('node', ['estimator', 'guidance'])
def test_unstamped_float64_refused_at_startup(ros_env, tmp_path, node):
    """sensor.type std_msgs/msg/Float64: exit 2, one line saying why and how to relay."""
    done = run_node_once(node, ros_env, {'sensor.type': 'std_msgs/msg/Float64'}, tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if line.startswith('error:')]
    assert len(errors) == 1, done.stderr[-2000:]
    assert 'has no header stamp' in errors[0] and 'Relay it into' in errors[0]


def _run(argv, env, timeout):
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=str(ROOT))
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        pytest.fail(f'{argv[3]} did not finish in {timeout} s; stderr: {err[-2000:]}')
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def test_sim_with_twist_stamped_commands_converges(ros_env, tmp_path):
    """Guidance -> plant over TwistStamped: converged near the source, stamped commands."""
    doc = yaml.safe_load(PRESET.read_text())
    doc['/**']['ros__parameters']['cmd_vel'] = {'type': 'twist_stamped'}
    params = tmp_path / 'stamped.yaml'
    params.write_text(yaml.safe_dump(doc))
    source = doc['/**']['ros__parameters']['source']['start']
    out = tmp_path / 'run'
    done = _run([sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(params),
                 '--rtf', '10', '--duration', '400', '--out', str(out)], ros_env, 300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ended'] == 'converged', summary
    assert math.dist(summary['final_estimate'], source) < 1.0
    assert summary['final_distance_m'] < 3.0
    with AnyReader([out / 'bag']) as reader:
        conns = [c for c in reader.connections if c.topic == '/cmd_vel']
        assert [c.msgtype for c in conns] == ['geometry_msgs/msg/TwistStamped']
        cmds = [reader.deserialize(raw, c.msgtype)
                for c, _, raw in reader.messages(connections=conns)]
    assert len(cmds) > 100
    assert {c.header.frame_id for c in cmds} == {'base_link'}
    stamps = [c.header.stamp.sec * 10 ** 9 + c.header.stamp.nanosec for c in cmds]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), 'command stamps go back'
    moving = [c for c in cmds if c.twist.linear.x != 0.0]
    assert moving and all(abs(c.twist.linear.x - 0.6) < 1e-9 for c in moving)
    assert (cmds[-1].twist.linear.x, cmds[-1].twist.angular.z) == (0.0, 0.0)


class StandInDrivers:
    """A base (TwistStamped in, odometry out) and a light sensor, as SensorDataQoS drivers."""

    def __init__(self, node, field: GaussianField):
        """Publish best effort on the robot's own names; count incompatible QoS requests."""
        self.node, self.field = node, field
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.cmd = (0.0, 0.0)
        self.cmd_count = 0
        self.incompatible = []
        events = PublisherEventCallbacks(incompatible_qos=self._incompatible)
        self.odom_pub = node.create_publisher(Odometry, '/wheel/odometry',
                                              qos_profile_sensor_data, event_callbacks=events)
        self.light_pub = node.create_publisher(sensor_class(SENSOR_TYPES['illuminance']),
                                               '/light/illuminance', qos_profile_sensor_data,
                                               event_callbacks=events)
        node.create_subscription(TwistStamped, '/diff_drive_controller/cmd_vel', self._on_cmd,
                                 10)
        self.last_ns = node.get_clock().now().nanoseconds
        self.ticks = 0
        node.create_timer(0.05, self._tick)

    def _incompatible(self, event) -> None:
        self.incompatible.append(event.last_policy_kind)

    def _on_cmd(self, msg: TwistStamped) -> None:
        self.cmd = unicycle_command(msg)
        self.cmd_count += 1

    def _tick(self) -> None:
        now = self.node.get_clock().now().nanoseconds
        self.pose = propagate(self.pose, self.cmd[0], self.cmd[1], (now - self.last_ns) * 1e-9)
        self.last_ns = now
        stamp = stamp_from_ns(now)
        self.odom_pub.publish(odometry_msg(stamp, self.pose, *self.cmd, 'odom', 'base_link'))
        self.ticks += 1
        if self.ticks % 2 == 0:
            z = self.field.sample(self.pose.xy, SOURCE, np.random.default_rng(self.ticks))
            self.light_pub.publish(scalar_msg(SENSOR_TYPES['illuminance'], stamp, z, 0.01,
                                              'base_link'))


def test_robot_run_against_best_effort_drivers_analyses_alone(driver, ros_env,  # noqa: F811
                                                              tmp_path):
    """``robot`` on wall time vs SensorDataQoS stand-ins; then ``analyze BAG`` alone."""
    node, ex = driver
    doc = yaml.safe_load((ROOT / 'config' / 'robot_example.yaml').read_text())
    core = doc['/**']['ros__parameters']
    core['sensor']['type'] = 'illuminance'
    core['cmd_vel']['type'] = 'twist_stamped'
    core['agent'].update(speed=1.0, turn_rate=1.0)
    core['estimator'].update(initial_estimate=[3.0, 3.0])
    doc['guidance']['ros__parameters']['guidance'].update(max_speed=1.0, max_turn_rate=1.0)
    doc['robot_bringup']['ros__parameters']['robot']['remaps'] = [
        'odom:=/wheel/odometry', 'cmd_vel:=/diff_drive_controller/cmd_vel',
        'measurement:=/light/illuminance']
    params = tmp_path / 'robot.yaml'
    params.write_text(yaml.safe_dump(doc))
    drivers = StandInDrivers(node, GaussianField(12.0, 14.0, 0.01, 0.0))
    out = tmp_path / 'run'
    proc = subprocess.Popen([sys.executable, '-m', 'srcseek_ros', 'robot', '--params',
                             str(params), '--out', str(out), '--duration', '25'],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=str(ROOT))
    try:
        spin_until(ex, lambda: proc.poll() is not None, 180.0)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr[-3000:]
    assert drivers.cmd_count > 50, 'the base got no TwistStamped commands'
    assert drivers.incompatible == [], 'a subscriber requested incompatible QoS'
    done = _run([sys.executable, '-m', 'srcseek_ros', 'analyze', str(out / 'bag')],
                ros_env, 180)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / 'bag_analysis' / 'summary.json').read_text())
    names = summary['topic_names']
    assert names['odom'] == '/wheel/odometry'
    assert names['measurement'] == '/light/illuminance'
    assert names['cmd_vel'] == '/diff_drive_controller/cmd_vel'
    assert summary['topics']['/light/illuminance']['type'] == 'sensor_msgs/msg/Illuminance'
    m = summary['metrics']
    assert m['measurements'] > 100 and m['estimates'] > 100, m
    assert m['path_length_m'] > 10.0, m
