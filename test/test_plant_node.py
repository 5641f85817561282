"""The plant node as a real process over DDS: start gating, exact unicycle, limits, timeout."""

import math

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import driver, node_process, spin_for, spin_until  # noqa: F401
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature

from srcseek_ros.core.unicycle import Pose2D, propagate, wrap_angle
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import (ns_from_stamp, pose2d_from_odometry, twist_msg,
                                            unicycle_command)

pytestmark = pytest.mark.ros


PLANT = {'agent.start': [1.0, 2.0, 0.5], 'plant.real_time_factor': 5.0,
         'plant.cmd_timeout': 0.5, 'plant.max_speed': 1.0, 'plant.max_turn_rate': 1.0,
         'plant.wait_for_subscribers': 2}


def test_plant_gates_start_integrates_exactly_limits_and_stops(driver, ros_env,  # noqa: F811
                                                               tmp_path):
    """Time waits for subscribers; constant Twist gives the exact circle; limits; timeout."""
    node, ex = driver
    odoms, clocks = [], []
    node.create_subscription(Odometry, topics.ODOM, odoms.append, qos.SENSOR_IN)
    node.create_subscription(Clock, topics.CLOCK, clocks.append, qos.CLOCK)
    cmd = node.create_publisher(Twist, topics.CMD_VEL, qos.COMMAND)
    with node_process('plant', ros_env, PLANT, tmp_path) as proc:
        # One odom subscriber of the two required: time must stay at 0, pose at the start.
        assert spin_until(ex, lambda: len(odoms) >= 5, 60.0, proc), 'no time-0 odometry'
        spin_for(ex, 0.5)
        assert all(ns_from_stamp(m.header.stamp) == 0 for m in odoms)
        assert all(ns_from_stamp(c.clock) == 0 for c in clocks)
        start = pose2d_from_odometry(odoms[0])
        assert (start.x, start.y, start.yaw) == pytest.approx((1.0, 2.0, 0.5), abs=1e-12)
        assert odoms[0].header.frame_id == 'odom' and odoms[0].child_frame_id == 'base_link'

        # A second subscriber starts time; drive a constant command (fresh every odom).
        node.create_subscription(Odometry, topics.ODOM, lambda m: None, qos.SENSOR_IN)
        v, w = 0.5, 0.4
        moving = []

        def on_odom(m):
            moving.append(m)
            cmd.publish(twist_msg(v, w))
        node.create_subscription(Odometry, topics.ODOM, on_odom, qos.SENSOR_IN)
        assert spin_until(ex, lambda: len(moving) > 10 and ns_from_stamp(
            moving[-1].header.stamp) > 4_000_000_000, 30.0, proc)
        steps = 0
        for a, b in zip(moving, moving[1:]):
            if unicycle_command(a.twist.twist) != (v, w) or \
                    unicycle_command(b.twist.twist) != (v, w):
                continue
            dt = (ns_from_stamp(b.header.stamp) - ns_from_stamp(a.header.stamp)) * 1e-9
            if dt <= 0.0:
                continue
            want = propagate(pose2d_from_odometry(a), v, w, dt)
            got = pose2d_from_odometry(b)
            assert math.hypot(got.x - want.x, got.y - want.y) < 1e-9
            assert abs(wrap_angle(got.yaw - want.yaw)) < 1e-9
            steps += 1
        assert steps > 40
        # All moving poses lie on the circle of radius v / w.
        p0 = next(pose2d_from_odometry(m) for m in moving
                  if unicycle_command(m.twist.twist) == (v, w))
        r = v / w
        cx, cy = p0.x - r * math.sin(p0.yaw), p0.y + r * math.cos(p0.yaw)
        for m in moving[-20:]:
            p = pose2d_from_odometry(m)
            assert math.hypot(p.x - cx, p.y - cy) == pytest.approx(r, abs=1e-9)
        # /clock advances in whole clock periods; odometry in whole odom periods.
        ticks = [ns_from_stamp(c.clock) for c in clocks]
        assert max(ticks) >= 3_900_000_000  # odometry past 4 s; /clock may trail by a tick
        assert all(t % 50_000_000 == 0 for t in ticks)
        assert all(b >= a for a, b in zip(ticks, ticks[1:]))
        assert all(ns_from_stamp(m.header.stamp) % 50_000_000 == 0 for m in moving)

        # Bad commands: non-finite rejected (motion continues), excessive clipped.
        bad = Twist()
        bad.linear.x = math.nan
        bad.angular.z = 0.4
        v, w = 3.0, 0.4  # clipped to max_speed 1.0
        for _ in range(3):
            cmd.publish(bad)
        n = len(moving)
        # The clipped command shows up (how soon depends on the test's own loop), and no
        # applied command ever exceeds the limit.
        assert spin_until(ex, lambda: any(unicycle_command(m.twist.twist) == (1.0, 0.4)
                                          for m in moving[n:]), 30.0, proc)
        assert all(abs(unicycle_command(m.twist.twist)[0]) <= 1.0 for m in moving)
        assert all(math.isfinite(pose2d_from_odometry(m).x) for m in moving)

        # Live parameter change: reject mode ignores excessive commands (last valid holds
        # only until the timeout, so the plant comes to rest); a bad value is refused.
        client = AsyncParameterClient(node, 'plant')
        assert client.wait_for_services(10.0)
        fut = client.set_parameters([Parameter('plant.limit_mode', value='reject'),
                                     Parameter('plant.max_speed', value=-1.0)])
        assert spin_until(ex, fut.done, 10.0, proc)
        ok, refused = fut.result().results
        assert ok.successful and not refused.successful and 'plant.max_speed' in refused.reason

        # Stop commanding: after cmd_timeout the plant stops and stays put.
        v, w = 3.0, 0.4  # now rejected: the last valid command ages out
        last_clock = ns_from_stamp(clocks[-1].clock)

        def stopped():
            tail = moving[-5:]
            return len(tail) == 5 and all(unicycle_command(m.twist.twist) == (0.0, 0.0)
                                          for m in tail)
        assert spin_until(ex, stopped, 20.0, proc)
        rest = pose2d_from_odometry(moving[-1])
        n = len(moving)
        assert spin_until(ex, lambda: len(moving) > n + 10, 20.0, proc)
        for m in moving[n:]:
            assert pose2d_from_odometry(m) == rest
        first_still = next(m for m in moving if ns_from_stamp(m.header.stamp) > last_clock
                           and unicycle_command(m.twist.twist) == (0.0, 0.0))
        assert ns_from_stamp(first_still.header.stamp) >= last_clock + 500_000_000 - 50_000_000
        assert proc.poll() is None
    assert proc.returncode == 0
    logtext = (tmp_path / 'plant.log').read_text()
    assert 'non_finite' in logtext and 'clipped' in logtext and 'excessive' in logtext


def test_plant_refuses_a_bad_parameter_file(ros_env, tmp_path):
    """An out-of-range parameter ends the node at start-up with exit code 2 and one line."""
    with node_process('plant', ros_env, {'plant.clock_period': -1.0}, tmp_path) as proc:
        assert proc.wait(30) == 2
    assert 'plant.clock_period' in (tmp_path / 'plant.log').read_text()


def test_pose2d_type_is_the_core_one():
    """The conversions return the core Pose2D (what propagate takes)."""
    msg = Odometry()
    msg.pose.pose.orientation.w = 1.0
    assert isinstance(pose2d_from_odometry(msg), Pose2D)


def test_time_waits_for_matched_pairs_and_names_the_missing(driver, ros_env,  # noqa: F811
                                                            tmp_path):
    """
    ``plant.wait_for_matched``: time stays at 0 until the estimator reports its inputs.

    Until then the plant's log names the pair it waits for; once a real estimator's odom
    and measurement subscriptions are matched (a test-side publisher stands in for the
    field), time starts.
    """
    node, ex = driver
    clocks = []
    node.create_subscription(Clock, topics.CLOCK, clocks.append, qos.CLOCK)
    meas = node.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)  # noqa: F841
    params = dict(PLANT, **{'plant.wait_for_subscribers': 0,
                            'plant.wait_for_matched': 'measurement>estimator,odom>estimator'})
    with node_process('plant', ros_env, params, tmp_path) as proc:
        assert spin_until(ex, lambda: len(clocks) >= 5, 20.0, proc), 'no /clock at time 0'
        spin_for(ex, 6.0)
        assert all(ns_from_stamp(c.clock) == 0 for c in clocks)
        log = (tmp_path / 'plant.log').read_text()
        assert 'time waits for matched endpoints: measurement -> estimator (no report from ' \
               'estimator), odom -> estimator (no report from estimator)' in log, log
        with node_process('estimator', ros_env, {}, tmp_path):
            assert spin_until(ex, lambda: ns_from_stamp(clocks[-1].clock) > 0, 30.0, proc), \
                'time did not start once the estimator matched its inputs'


DELAYED = {'plant.real_time_factor': 10.0, 'plant.clock_period': 0.05,
           'plant.odom_period': 0.1, 'plant.clock_publish_period': 0.1,
           'plant.diagnostics_period': 0.0}


def test_late_timer_callbacks_catch_up_with_rtf_times_wall(ros_context):
    """
    A blocked executor delays the plant's 5 ms wall timer; simulated time still follows it.

    A second node's timer sleeps 30 ms of every 50 ms on the plant's executor, so most of
    the plant's timer periods pass while it cannot run (an rcl timer skips the periods it
    missed).  Each plant callback then advances every step the wall time owes, up to
    ``plant.max_catch_up_steps`` (10 steps = 50 ms at 10x, more than the 30 ms blocked):
    simulated time stays within a few steps of ``rtf x wall``, and odometry is stamped at
    every odometry period, in order, with no gap (counted from the stamps).  With one step
    per callback (``plant.max_catch_up_steps: 1``, the behaviour before catching up) the
    same run reaches about half the factor and this test fails.
    """
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from srcseek_ros.nodes.plant import PlantNode

    params = dict(DELAYED, **{'plant.max_catch_up_steps': 10})
    plant = PlantNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    other = Node('blocker', context=ros_context)
    odoms, clocks = [], []
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
    other.create_subscription(Odometry, topics.ODOM, odoms.append, deep)
    other.create_subscription(Clock, topics.CLOCK, clocks.append, deep)
    other.create_timer(0.05, lambda: time.sleep(0.03))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(plant)
    ex.add_node(other)
    try:
        assert spin_until(ex, lambda: plant.achieved_real_time_factor() > 0.0, 10.0)
        spin_for(ex, 3.0)
        rtf = plant.achieved_real_time_factor()
        counts = dict(plant._counts)
        spin_for(ex, 0.3)  # the last odometry reaches the subscriber
    finally:
        ex.shutdown()
        plant.destroy_node()
        other.destroy_node()
    # Within 10 %: a correct pacing misses at most the steps owed since its last callback
    # (30 ms blocked = 6 steps = 0.3 s of about 30 s simulated) and any stall beyond 50 ms.
    assert rtf >= 0.9 * DELAYED['plant.real_time_factor'], (rtf, counts)
    assert counts['catch_up_steps'] > 0
    moving = sorted({ns_from_stamp(m.header.stamp) for m in odoms} - {0})
    assert len(moving) > 200
    assert moving[0] == 100_000_000
    assert all(b - a == 100_000_000 for a, b in zip(moving, moving[1:])), 'odometry gap'
    assert all(ns_from_stamp(c.clock) % 100_000_000 == 0 for c in clocks)
    ticks = [ns_from_stamp(c.clock) for c in clocks]
    assert all(b >= a for a, b in zip(ticks, ticks[1:]))


def test_time_holds_while_the_estimate_lags_and_a_hold_ends_at_max_hold(ros_context):
    """
    ``plant.max_estimate_lag``: simulated time stops where the newest estimate lags it so.

    No estimate yet: time runs.  An estimate far behind: time holds (not a step), until
    ``plant.max_hold`` wall s have passed; then it runs again (a timeout counted).  A fresh
    estimate restores the bound: time runs to that estimate's stamp plus the lag and holds.
    """
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from srcseek_ros.nodes._conversions import stamp_from_ns
    from srcseek_ros.nodes.plant import PlantNode

    lag_ns, dt_ns = 1_000_000_000, 50_000_000
    plant = PlantNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(DELAYED, **{
            'plant.max_estimate_lag': 1.0, 'plant.max_hold': 1.0}).items()])
    other = Node('estimator_stand_in', context=ros_context)
    pub = other.create_publisher(PoseWithCovarianceStamped, topics.ESTIMATE, qos.STREAM)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(plant)
    ex.add_node(other)

    def estimate(ns):
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = stamp_from_ns(ns)
        pub.publish(msg)
        assert spin_until(ex, lambda: plant._newest_estimate_ns == ns, 5.0)

    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
        assert spin_until(ex, lambda: plant._now_ns >= 3 * lag_ns, 10.0)  # no bound yet
        estimate(lag_ns)  # 2 s and more behind: held at once
        held_at = plant._now_ns
        spin_for(ex, 0.3)
        assert plant._now_ns == held_at and plant._counts['held_callbacks'] > 0
        assert spin_until(ex, lambda: plant._now_ns > held_at + lag_ns, 5.0)  # max_hold
        assert plant._counts['hold_timeouts'] == 1
        fresh = plant._now_ns
        estimate(fresh)
        spin_for(ex, 0.5)  # 5 s owed at 10x: runs to fresh + lag, then holds
        assert fresh + lag_ns - dt_ns <= plant._now_ns <= fresh + lag_ns
        assert plant._counts['hold_timeouts'] == 1
    finally:
        ex.shutdown()
        plant.destroy_node()
        other.destroy_node()


def test_following_a_clock_an_early_timer_call_steps_nothing(ros_context):
    """
    Following an external ``/clock``, a duplicate timer dispatch publishes no second odometry.

    rclpy Jazzy's ``EventsExecutor`` can call a ready sim-time timer twice; the plant (with
    ``plant.publish_clock: false`` it follows the node clock) counts the early call in
    ``early_timer_calls`` and does nothing, so no odometry stamp repeats.  The duplicate
    is made as the executor makes it: rcl's timer call, then the callback.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from srcseek_ros.nodes.plant import PlantNode

    params = {'plant.publish_clock': False, 'use_sim_time': True, 'plant.odom_period': 0.1,
              'plant.wait_for_subscribers': 1, 'agent.start': [0.0, 0.0, 0.0]}
    plant = PlantNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    other = Node('clock_source', context=ros_context)
    odoms = []
    deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
    other.create_subscription(Odometry, topics.ODOM, odoms.append, deep)
    clock = other.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(plant)
    ex.add_node(other)

    def at(t_s):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(t_s), round((t_s % 1) * 1e9)
        clock.publish(msg)
        assert spin_until(ex, lambda: plant.get_clock().now().nanoseconds
                          >= round(t_s * 1e9), 10.0)
        spin_for(ex, 0.05)

    try:
        assert spin_until(ex, lambda: plant._started, 10.0)
        for t in (0.1, 0.2):
            at(t)
        assert spin_until(ex, lambda: any(ns_from_stamp(m.header.stamp) == 200_000_000
                                          for m in odoms), 10.0)
        plant._tick_timer.handle.call_timer()   # the duplicate dispatch at 0.2 s
        plant._tick_timer.callback()
        assert plant._counts['early_timer_calls'] == 1
        for t in (0.3, 0.4):                    # 0.3 s was the early call's period
            at(t)
        assert spin_until(ex, lambda: any(ns_from_stamp(m.header.stamp) == 400_000_000
                                          for m in odoms), 10.0)
        spin_for(ex, 0.2)
    finally:
        ex.shutdown()
        plant.destroy_node()
        other.destroy_node()
    stamps = [ns_from_stamp(m.header.stamp) for m in odoms]
    moving = [s for s in stamps if s >= 100_000_000]
    assert moving == sorted(set(moving)), stamps     # no stamp twice, in order
    assert 200_000_000 in moving and 400_000_000 in moving
    assert 300_000_000 not in moving                 # the early call took that period
    assert plant._counts['early_timer_calls'] == 1
