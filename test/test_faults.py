"""
Faults in the field: lost measurements, lost odometry, estimator restart, a node dying.

The guidance tests run the node in process against the test's deterministic clock (as
``test_guidance_node.py`` does); the others run real node processes over DDS.
"""

import json
import math
import os
from pathlib import Path
import signal
import sys
import time

from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry
import pytest
from rclpy.executors import SingleThreadedExecutor
from ros_harness import (child_by_executable, DiagnosticsWatch, driver,  # noqa: F401
                         kill_group, node_process, ROOT, spin_until, start_sim_past,
                         stop_process)
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature
from std_msgs.msg import String
from test_guidance_node import _guidance, _spin_until, _step, CLOCK_STEP, Driver
import yaml

from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import (ns_from_sec, ns_from_stamp, odometry_msg,
                                            stamp_from_ns, temperature_msg)


pytestmark = pytest.mark.ros
PRESET = ROOT / 'config' / 'paper_stationary.yaml'


class Loop:
    """Step the in-process guidance against the test's plant, one clock step at a time."""

    def __init__(self, ctx, **params):
        """Start the guidance node and the test driver in one executor."""
        self.g = _guidance(ctx, **params)
        self.d = Driver(ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.g)
        self.ex.add_node(self.d.node)
        assert _spin_until(self.ex, lambda: self.g.cmd_pub.get_subscription_count() > 0
                           and self.d.clock_pub.get_subscription_count() > 0
                           and self.d.odom_pub.get_subscription_count() > 0
                           and self.d.meas_pub.get_subscription_count() > 0
                           and self.d.est_pub.get_subscription_count() > 0)
        self.d.clock()
        # timer ticks: run the clock until the timer has ticked once (waiting, no inputs),
        # so that each step after knows when the next tick is due
        for _ in range(10):
            if self.g._on_odometry or self.g.counters['ticks']:
                break
            self.d.t += CLOCK_STEP
            self.d.clock()
            _spin_until(self.ex, lambda: self.g.get_clock().now().nanoseconds
                        >= int(self.d.t * 1e9) - 1 and self.g.counters['ticks'] > 0,
                        limit=50)

    def step(self, odom=True, measurement=True, estimate=True):
        """Publish the chosen inputs, let the due tick run, apply the command (``_step``)."""
        d = self.d

        def publish():
            if measurement:
                d.measurement()
            if estimate:
                d.estimate()
            if odom:
                d.odom()
        _step(self.ex, self.g, d, publish, odom=odom)

    def run(self, seconds, **inputs):
        """Step for ``seconds`` of simulated time."""
        for _ in range(int(round(seconds / CLOCK_STEP))):
            self.step(**inputs)

    def close(self):
        """Destroy the nodes."""
        self.ex.shutdown()
        self.g.destroy_node()
        self.d.node.destroy_node()


def _cmd(c):
    return (c.linear.x, c.angular.z)


def _moving(c):
    """Forward at agent.speed, turning at most agent.turn_rate (less in a split tick)."""
    return c.linear.x == pytest.approx(1.0) and abs(c.angular.z) <= 2.0 + 1e-9


def test_no_measurements_stop_hold_and_resume(ros_context):
    """No measurement for measurement_timeout: holding, zero Twist, the loop resumes."""
    loop = Loop(ros_context, **{'guidance.measurement_timeout': 1.0})
    g, d = loop.g, loop.d
    try:
        loop.run(3.0)
        assert g.state == 'initial_loop'
        loop.run(2.0, measurement=False)
        assert g.state == 'holding' and g.counters['measurements_lost'] == 1
        held = d.cmds[-10:]
        assert all(_cmd(c) == (0.0, 0.0) for c in held)
        rest = d.pose
        loop.run(1.0, measurement=False)
        assert d.pose == rest, 'the agent holds still while holding'
        g._publish_diagnostics()
        loop.run(0.5)
        assert g.state in ('initial_loop', 'seeking')
        assert _moving(d.cmds[-1])
        assert g.counters['restarts'] == 0, 'stop mode resumes the loop in progress'
        loop.run(10.0)
        assert g.counters['switches'] >= 1
    finally:
        loop.close()


def test_no_measurements_circle_is_bounded_then_new_initial_loop(ros_context):
    """circle: the agent keeps turning in place (within 2 u/omega), then starts over."""
    loop = Loop(ros_context, **{'guidance.measurement_timeout': 1.0,
                                'guidance.on_measurement_timeout': 'circle'})
    g, d = loop.g, loop.d
    try:
        loop.run(2.0)
        loop.run(1.2, measurement=False)
        assert g.state == 'holding'
        start = d.pose
        far = 0.0
        for _ in range(int(10.0 / CLOCK_STEP)):
            loop.step(measurement=False)
            far = max(far, math.hypot(d.pose.x - start.x, d.pose.y - start.y))
            assert abs(d.cmds[-1].linear.x) == pytest.approx(1.0)
            assert abs(d.cmds[-1].angular.z) == pytest.approx(2.0)
        assert 0.5 < far <= 2.0 * 1.0 / 2.0 + 1e-6, far  # diameter 2 u / omega = 1 m
        loop.run(0.5)
        assert g.state == 'initial_loop' and g.counters['restarts'] == 1
    finally:
        loop.close()


def _run_to_stop(loop, seconds=120.0):
    """Step the loop until guidance stops (at most ``seconds``)."""
    for _ in range(int(seconds / CLOCK_STEP)):
        loop.step()
        if loop.g.core.converged:
            break


def test_a_watched_stop_seeks_again_where_the_readings_fall(ros_context):
    """guidance.resume_sigma: held still, the readings fall (the source left): it seeks."""
    loop = Loop(ros_context, **{'guidance.stop_rule': 'robust', 'guidance.stop_patience': 1,
                                'guidance.resume_sigma': 5.0, 'guidance.resume_window': 5})
    g, d = loop.g, loop.d
    try:
        _run_to_stop(loop)
        assert g.core.converged and g.counters['restarts'] == 0
        loop.run(3.0)   # held still at one level: the stop holds
        assert g.core.converged and _cmd(d.cmds[-1]) == (0.0, 0.0)
        level = d.field.value(d.pose.xy, (23.0, 23.0))

        def publish_low():
            d.measurement(level - 1.0)   # 1.0 below: 16 standard errors of a difference
            d.estimate()
            d.odom()
        for _ in range(int(3.0 / CLOCK_STEP)):
            _step(loop.ex, g, d, publish_low)
            if not g.core.converged:
                break
        assert g.core.resumes == 1 and g.counters['restarts'] == 1
        assert g.core.state in ('initial_loop', 'seeking')
        loop.step()
        assert _moving(d.cmds[-1])
        g._publish_diagnostics()
    finally:
        loop.close()


def test_a_stop_outlives_lost_measurements(ros_context):
    """Stopped, the measurements lapse (holding) and come back: converged again, still held."""
    loop = Loop(ros_context, **{'guidance.stop_rule': 'robust', 'guidance.stop_patience': 1,
                                'guidance.measurement_timeout': 1.0})
    g, d = loop.g, loop.d
    try:
        _run_to_stop(loop)
        assert g.core.converged and g.state == 'converged'
        loop.run(2.0, measurement=False)
        assert g.state == 'holding' and g.counters['measurements_lost'] == 1
        rest = d.pose
        loop.run(1.0)
        assert g.state == 'converged', 'the stop is reported again once readings are back'
        assert d.pose == rest and _cmd(d.cmds[-1]) == (0.0, 0.0)
        assert g.counters['restarts'] == 0
    finally:
        loop.close()


def test_estimator_lost_waits_for_a_fresh_estimate(ros_context):
    """Measurements but no estimate for estimate_timeout: waiting, zero Twist, resume."""
    loop = Loop(ros_context, **{'guidance.estimate_timeout': 1.0})
    g, d = loop.g, loop.d
    try:
        loop.run(3.0)
        assert g.state == 'initial_loop'
        loop.run(1.5, estimate=False)
        assert g.state == 'waiting' and g.counters['estimate_lost'] == 1
        assert all(_cmd(c) == (0.0, 0.0) for c in d.cmds[-3:])
        n = len(d.cmds)
        loop.run(1.0, estimate=False)
        assert len(d.cmds) > n and all(_cmd(c) == (0.0, 0.0) for c in d.cmds[n:])
        loop.run(0.5)
        assert g.state in ('initial_loop', 'seeking') and g.counters['restarts'] == 0
        assert _moving(d.cmds[-1])
    finally:
        loop.close()


def test_no_odometry_commands_zero(ros_context):
    """Odometry older than pose_timeout: zero Twist every tick, counted as stale ticks."""
    loop = Loop(ros_context, **{'guidance.pose_timeout': 0.5})
    g, d = loop.g, loop.d
    try:
        loop.run(2.0)
        loop.run(1.5, odom=False)
        assert g.counters['stale_ticks'] > 0
        assert all(_cmd(c) == (0.0, 0.0) for c in d.cmds[-3:])
        loop.run(0.5)
        assert _moving(d.cmds[-1])
    finally:
        loop.close()


def test_starved_estimator_pairs_its_backlog_exactly(driver, ros_env, tmp_path):  # noqa: F811
    """
    A stopped (CPU-starved) estimator catches up on queued odometry and measurements.

    With both queues backlogged the executor hands out one message per subscription per
    round, so measurements (one per two odometry periods) would run ahead of odometry;
    the estimator must still pair every one exactly, none dropped as unpaired.
    """
    node, ex = driver
    diag = DiagnosticsWatch(node)
    odom = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
    meas = node.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)
    estimates = []
    node.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE, estimates.append,
                             qos.STREAM)
    params = {'estimator.max_stamp_skew': 0.0, 'estimator.diagnostics_period': 0.2}
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert spin_until(ex, lambda: odom.get_subscription_count() > 0
                          and meas.get_subscription_count() > 0
                          and node.count_publishers(topics.ESTIMATE) > 0, 30.0, proc)
        assert spin_until(ex, lambda: 'estimator' in diag.latest, 20.0, proc)
        proc.send_signal(signal.SIGSTOP)
        try:
            for k in range(1, 41):
                ns = ns_from_sec(0.05 * k)
                pose = Pose2D(5.0 + 0.05 * k, 5.0, 0.0)
                odom.publish(odometry_msg(stamp_from_ns(ns), pose, 1.0, 0.0, 'odom',
                                          'base_link'))
                if k % 2 == 0:  # the field samples the latest odometry, every 0.1 s
                    meas.publish(temperature_msg(stamp_from_ns(ns), 5.0, 0.01, 'base_link'))
                time.sleep(0.002)
            time.sleep(0.5)
        finally:
            proc.send_signal(signal.SIGCONT)
        assert spin_until(ex, lambda: diag.count('estimator', 'measurements') >= 20
                          and diag.count('estimator', 'exact') + diag.count(
                              'estimator', 'unpaired') >= 20, 30.0, proc), diag.latest
        got = diag.latest['estimator']
        assert int(got.get('unpaired', 0)) == 0, got
        assert int(got['exact']) == 20, got
        assert spin_until(ex, lambda: len(estimates) == 20, 10.0, proc)


def _wait_clock(ex, clocks, t, proc, timeout=60.0):
    return spin_until(ex, lambda: clocks and ns_from_stamp(clocks[-1].clock) >= ns_from_sec(t),
                      timeout, proc)


def test_estimator_restart_mid_run(driver, ros_env, tmp_path):  # noqa: F811
    """Kill the estimator of a running graph: guidance waits (zero Twist), then resumes."""
    node, ex = driver
    states, cmds, clocks = [], [], []
    node.create_subscription(String, topics.STATE, lambda m: states.append(m.data),
                             qos.STATE)
    node.create_subscription(Twist, topics.CMD_VEL, cmds.append, qos.COMMAND)
    node.create_subscription(Clock, topics.CLOCK, clocks.append, qos.CLOCK)
    base = yaml.safe_load(PRESET.read_text())['/**']['ros__parameters']
    from ros_harness import nested  # noqa: F401 - nested params, flattened below
    from srcseek_ros.core.params import flatten
    common = dict(flatten(base), use_sim_time=True)
    plant = dict(flatten(base), **{'plant.real_time_factor': 2.0,
                                   'plant.wait_for_subscribers': 3, 'plant.cmd_timeout': 1.0})
    guidance = dict(common, **{'guidance.estimate_timeout': 2.0,
                               'guidance.pose_timeout': 2.0})
    with node_process('plant', ros_env, plant, tmp_path) as plant_p, \
            node_process('field', ros_env, common, tmp_path) as field_p, \
            node_process('guidance', ros_env, guidance, tmp_path) as guid_p:
        with node_process('estimator', ros_env, common, tmp_path, tag='estimator1') as est:
            assert spin_until(ex, lambda: 'initial_loop' in states, 90.0, guid_p), states
            t_kill = None
            assert _wait_clock(ex, clocks, 4.0, plant_p)
            est.send_signal(signal.SIGKILL)
            est.wait(10)
            t_kill = ns_from_stamp(clocks[-1].clock) * 1e-9
        assert spin_until(ex, lambda: states[-1] == 'waiting', 60.0, guid_p), states
        n = len(cmds)
        assert spin_until(ex, lambda: len(cmds) > n + 3, 30.0, guid_p)
        assert all((c.linear.x, c.angular.z) == (0.0, 0.0) for c in cmds[n:])
        with node_process('estimator', ros_env, common, tmp_path, tag='estimator2') as est2:
            k = len(states)
            assert spin_until(ex, lambda: any(s in ('initial_loop', 'seeking')
                                              for s in states[k:]), 90.0, est2), states
            n = len(cmds)
            assert spin_until(ex, lambda: len(cmds) > n + 3, 30.0, guid_p)
            assert all(c.linear.x > 0.0 for c in cmds[-3:])
        for p in (plant_p, field_p, guid_p):
            assert p.poll() is None
    assert t_kill is not None


def _bag_counts(bag: Path):
    counts = {}
    with AnyReader([bag]) as reader:
        for con, _, _ in reader.messages():
            counts[con.topic] = counts.get(con.topic, 0) + 1
    return counts


def _metadata_counts(bag: Path):
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count'] if t['message_count']}


def test_node_death_during_sim_stops_the_graph_and_keeps_the_bag(tmp_path, ros_env,
                                                                in_process_ros, driver):  # noqa
    """SIGKILL the field of a running sim: named, rest stopped in order, bag final, exit 1."""
    node, ex = driver
    out = tmp_path / 'run'
    cmds = []
    node.create_subscription(Twist, topics.CMD_VEL, cmds.append, qos.COMMAND)
    argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET), '--rtf', '5',
            '--duration', '300', '--out', str(out), '--domain-id', str(in_process_ros)]
    # A running graph: guidance commanding (not only sim time past 5 s; see start_sim_past).
    proc = start_sim_past(ex, node, argv, ros_env, 5.0, until=lambda: len(cmds) >= 20)
    try:
        field_pid = child_by_executable(proc.pid, 'field')
        assert field_pid is not None
        os.kill(field_pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            stop_process(proc, signal.SIGINT, 60.0)
        kill_group(proc)
    assert proc.returncode == 1, stderr[-3000:]
    assert 'field exited early with code -9' in stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ended'] == 'node_died' and summary['died'] == ['field']
    others = {n: c for n, c in summary['exit_codes'].items() if n != 'field'}
    assert all(c == 0 for c in others.values()), summary['exit_codes']
    bag = out / 'bag'
    assert _bag_counts(bag) == _metadata_counts(bag)
    assert _bag_counts(bag)['/cmd_vel'] > 10
