"""
The guidance node over real DDS, with the test as its plant, sensor, estimator and clock.

The test publishes ``/clock`` itself and advances it only once the node has answered the
previous tick, so the closed loop is deterministic however slow the machine is.
"""

from contextlib import contextmanager
import math
import subprocess
import sys

from geometry_msgs.msg import (PoseStamped, PoseWithCovarianceStamped, Twist, TwistStamped,
                               Vector3Stamped)
from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature
from std_msgs.msg import Float64, String
from visualization_msgs.msg import Marker, MarkerArray

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import StartupError
from srcseek_ros.nodes._conversions import stamp_from_sec as stamp_from_seconds
from srcseek_ros.nodes._conversions import yaw_to_quaternion
from srcseek_ros.nodes.guidance import CommandHistory, GuidanceNode, yaw_from_quaternion

CLOCK_STEP = 0.05
SPEED, TURN_RATE = 1.0, 2.0
MAX_SPEED, MAX_TURN = 1.2, 2.5
ESTIMATE = (10.0, 5.0)


def test_yaw_quaternion_round_trip_and_rejection():
    """Yaw survives the round trip; a zero or non-finite quaternion is refused."""
    for yaw in (-3.0, -1.0, 0.0, 0.5, 3.1):
        q = yaw_to_quaternion(yaw)
        assert yaw_from_quaternion(q.x, q.y, q.z, q.w) == pytest.approx(yaw, abs=1e-12)
    assert yaw_from_quaternion(0.0, 0.0, 0.0, 0.0) is None
    assert yaw_from_quaternion(0.0, 0.0, math.nan, 1.0) is None
    assert yaw_from_quaternion(0.0, 0.0, 0.0, 1.05) == pytest.approx(0.0)


def test_command_history_carries_pose_along_the_commanded_arcs():
    """A pose stamped mid-command is moved along that command, then the next one."""
    h = CommandHistory()
    h.add(0.0, 1.0, 0.5, 10.0)
    h.add(1.0, 0.5, -1.0, 10.0)
    p0 = Pose2D(1.0, 2.0, 0.3)
    got = h.carry(p0, 0.4, 1.7)
    want = propagate(propagate(p0, 1.0, 0.5, 0.6), 0.5, -1.0, 0.7)
    assert (got.x, got.y, got.yaw) == pytest.approx((want.x, want.y, want.yaw), abs=1e-12)
    assert h.carry(p0, 2.0, 1.0) == p0


def _guidance(ctx, **overrides):
    values = {'use_sim_time': True, 'agent.speed': SPEED, 'agent.turn_rate': TURN_RATE,
              'guidance.max_speed': MAX_SPEED, 'guidance.max_turn_rate': MAX_TURN,
              'guidance.strategy': 'est', 'guidance.switching': 'zigzag',
              'guidance.stop_rule': 'never'}
    values.update(overrides)
    return GuidanceNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in values.items()])


@contextmanager
def _running(ctx, cmd_type=TwistStamped, **overrides):
    """Guidance (``overrides``) and a driver on one executor; destroyed on the way out."""
    g = _guidance(ctx, **overrides)
    d = Driver(ctx, cmd_type=cmd_type)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d.node)
    try:
        yield g, d, ex
    finally:
        ex.shutdown()
        g.destroy_node()
        d.node.destroy_node()


@pytest.mark.ros
def test_refuses_to_start_above_limits(ros_context):
    """agent.speed or agent.turn_rate above the node's limits: a clear StartupError."""
    with pytest.raises(StartupError, match=r'agent\.speed=1\.5 m/s exceeds guidance\.max_speed'):
        _guidance(ros_context, **{'agent.speed': 1.5})
    with pytest.raises(StartupError, match=r'agent\.turn_rate=.*exceeds guidance\.max_turn'):
        _guidance(ros_context, **{'agent.turn_rate': 3.0})
    with pytest.raises(StartupError, match='guidance.strategy'):
        _guidance(ros_context, **{'guidance.strategy': 'nearest'})


@pytest.mark.ros
def test_main_exits_2_with_a_message_on_a_bad_limit(ros_env):
    """The executable refuses to start, one line on stderr, exit code 2."""
    out = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'guidance', '--ros-args',
                          '-p', 'agent.speed:=2.0', '-p', 'guidance.max_speed:=1.0'],
                         env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert 'agent.speed=2.0 m/s exceeds guidance.max_speed=1.0 m/s' in out.stderr


class Driver:
    """The test side: clock, unicycle plant, noise-free sensor, fixed estimate."""

    def __init__(self, ctx, cmd_type=Twist):
        """Create the driver node with its publishers and recording subscriptions."""
        self.node = rclpy.create_node('guidance_test_driver', context=ctx)
        n = self.node
        self.clock_pub = n.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.odom_pub = n.create_publisher(Odometry, topics.ODOM, qos.STREAM)
        self.meas_pub = n.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)
        self.est_pub = n.create_publisher(PoseWithCovarianceStamped, topics.ESTIMATE,
                                          qos.STREAM)
        self.cmds, self.states, self.switches, self.dirs, self.lams = [], [], [], [], []
        self.markers = None
        n.create_subscription(cmd_type, topics.CMD_VEL, self.cmds.append, qos.COMMAND)
        n.create_subscription(String, topics.STATE, lambda m: self.states.append(m.data),
                              qos.STATE)
        n.create_subscription(PoseStamped, topics.SWITCH_POINT, self.switches.append,
                              qos.STREAM)
        n.create_subscription(Vector3Stamped, topics.DIRECTION, self.dirs.append, qos.STREAM)
        n.create_subscription(Float64, topics.LAMBDA, lambda m: self.lams.append(m.data),
                              qos.STREAM)
        n.create_subscription(MarkerArray, topics.GUIDANCE_MARKERS, self._on_markers,
                              qos.LATCHED)
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.t = 0.0
        self.field = GaussianField()

    def _on_markers(self, msg):
        self.markers = msg

    def odom(self, pose=None, quat=None):
        """Publish odometry of the plant (or of ``pose``/``quat``) at the current time."""
        msg = Odometry()
        msg.header.stamp = stamp_from_seconds(self.t)
        msg.header.frame_id, msg.child_frame_id = topics.ODOM_FRAME, topics.BASE_FRAME
        pose = self.pose if pose is None else pose
        msg.pose.pose.position.x, msg.pose.pose.position.y = pose.x, pose.y
        q = msg.pose.pose.orientation
        if quat is None:
            msg.pose.pose.orientation = yaw_to_quaternion(pose.yaw)
        else:
            q.x, q.y, q.z, q.w = quat
        self.odom_pub.publish(msg)

    def measurement(self, z=None):
        """Publish the noise-free field at the plant (or ``z``)."""
        msg = Temperature()
        msg.header.stamp = stamp_from_seconds(self.t)
        msg.temperature = self.field.value(self.pose.xy, (23.0, 23.0)) if z is None else z
        msg.variance = 0.01
        self.meas_pub.publish(msg)

    def estimate(self, xy=ESTIMATE, trace=2.0):
        """Publish a fixed estimate with ``tr P = trace``."""
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = stamp_from_seconds(self.t)
        msg.header.frame_id = topics.ODOM_FRAME
        msg.pose.pose.position.x, msg.pose.pose.position.y = xy
        msg.pose.pose.orientation.w = 1.0
        msg.pose.covariance[0] = msg.pose.covariance[7] = trace / 2.0
        self.est_pub.publish(msg)

    def clock(self):
        """Publish the current sim time on /clock."""
        self.clock_pub.publish(Clock(clock=stamp_from_seconds(self.t)))


def _spin_until(executor, cond, limit=400):
    for _ in range(limit):
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


def _connected(ex, g, d, estimates=True, cmd_subscribers=1):
    """Spin until guidance and the driver see each other and guidance reports waiting."""
    return _spin_until(ex, lambda: g.cmd_pub.get_subscription_count() >= cmd_subscribers
                       and d.clock_pub.get_subscription_count() > 0
                       and d.odom_pub.get_subscription_count() > 0
                       and (not estimates or d.est_pub.get_subscription_count() > 0)
                       and d.states == ['waiting'])


def _step(ex, g, d, publish, odom=True):
    """
    One clock step of the test world: ``publish()`` the inputs, run the due tick, move.

    Ticks on the timer: the inputs are stamped ``t``, then the clock moves to ``t + step``
    and the timer's tick is due once a control period has passed since the last one.
    Ticks on odometry: the clock moves to ``t`` first and the inputs follow, odometry last;
    the tick is due when that odometry is the first of a new control period.  Either way the
    step waits for exactly that tick (the ``ticks`` counter) and for its command to arrive,
    then moves the plant by the newest command.  A step without odometry (``odom`` false)
    on odometry ticks leaves the tick to the watchdog timer: the step waits for the clock,
    lets the timer run and for every command sent to arrive.
    """
    n_ticks = g.counters['ticks']
    if g._on_odometry:
        d.clock()
        tick_due = odom and (g._period is None
                             or round(d.t * 1e9) // g._period_ns > g._period)
        publish()
    else:
        publish()
        d.t += CLOCK_STEP
        d.clock()
        tick_due = g._last_tick is None or d.t - g._last_tick >= g.dt - 1e-6
    watchdog = g._on_odometry and not odom
    assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(d.t * 1e9) - 1
                       and (watchdog or g.counters['ticks'] == n_ticks + tick_due)
                       and len(d.cmds) == g.counters['commands'])
    if watchdog:
        for _ in range(5):
            ex.spin_once(timeout_sec=0.01)
        assert _spin_until(ex, lambda: len(d.cmds) == g.counters['commands'])
    cmd = d.cmds[-1] if d.cmds else Twist()
    cmd = getattr(cmd, 'twist', cmd)    # a TwistStamped's twist
    d.pose = propagate(d.pose, cmd.linear.x, cmd.angular.z, CLOCK_STEP)
    if g._on_odometry:
        d.t += CLOCK_STEP
    return tick_due


def _inputs(d, estimate=True):
    """Publish a measurement (and the estimate) at the driver's time, odometry last."""
    def publish():
        d.measurement()
        if estimate:
            d.estimate()
        d.odom()
    return publish


@pytest.mark.ros
@pytest.mark.parametrize('tick_source', ['odometry', 'timer'])
def test_closed_loop_switching_limits_bad_input_and_shutdown(ros_context, tick_source):
    """
    Against a unicycle plant: states, switching points, limits, rejections, zero stop.

    With ``est`` towards a fixed estimate the node must turn one full initial loop, then
    zigzag towards the estimate; every command stays within the limits; bad inputs are
    counted, not fatal; a strategy change takes effect at the next switching point;
    shutdown sends a zero Twist.  Both tick sources.
    """
    g = _guidance(ros_context, **{'guidance.tick_source': tick_source})
    d = Driver(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(g)
    ex.add_node(d.node)
    try:
        assert _connected(ex, g, d)
        d.clock()
        # no odometry / estimate yet: no command, state stays waiting
        for _ in range(3):
            d.t += CLOCK_STEP
            d.clock()
            _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(d.t * 1e9) - 1)
        assert d.cmds == [] and g.state == 'waiting'

        # bad inputs are rejected and counted
        d.odom(pose=Pose2D(math.nan, 0.0, 0.0))
        d.odom(quat=(0.0, 0.0, 0.0, 0.0))
        d.measurement(z=math.inf)
        d.estimate(xy=(math.nan, 1.0))
        assert _spin_until(ex, lambda: (g.counters['rejected_odom'], g.counters[
            'rejected_measurement'], g.counters['rejected_estimate']) == (2, 1, 1))

        strategy_changed_at = None
        for k in range(int(16.0 / CLOCK_STEP)):
            _step(ex, g, d, _inputs(d))
            if strategy_changed_at is None and len(d.switches) >= 3:
                loop = g.core.loop
                ok = g.set_parameters([Parameter('guidance.strategy', value='info')])[0]
                assert ok.successful
                assert g.core.loop == loop and g.core.config.strategy == 'info'
                strategy_changed_at = len(d.lams)
        assert _spin_until(ex, lambda: len(d.lams) == len(d.switches) == len(d.dirs)
                           == g.counters['switches'])
        assert d.states[:3] == ['waiting', 'initial_loop', 'seeking']
        # a subscriber that matches late still receives the start-up transitions, in order
        late = []
        d.node.create_subscription(String, topics.STATE, lambda m: late.append(m.data),
                                   qos.STATE)
        assert _spin_until(ex, lambda: late == d.states)
        assert all(abs(c.linear.x) <= MAX_SPEED + 1e-9 and abs(c.angular.z) <= MAX_TURN + 1e-9
                   for c in d.cmds)
        assert all(c.linear.x == pytest.approx(SPEED) for c in d.cmds)
        first = d.switches[0].header.stamp
        t_first = first.sec + first.nanosec * 1e-9
        assert 2.0 * math.pi / TURN_RATE <= t_first + 0.15 <= 4.0 * math.pi / TURN_RATE + 1.0
        assert len(d.switches) >= 5
        for sp, dv in zip(d.switches, d.dirs):
            assert sp.header.stamp == dv.header.stamp
            assert math.hypot(dv.vector.x, dv.vector.y) == pytest.approx(1.0)
            q = sp.pose.orientation
            assert yaw_from_quaternion(q.x, q.y, q.z, q.w) == pytest.approx(
                math.atan2(dv.vector.y, dv.vector.x), abs=1e-9)
        # est uses lambda = 1; after the change to info every new switch has lambda = 0
        assert all(lam == 1.0 for lam in d.lams[:strategy_changed_at])
        assert d.lams[strategy_changed_at:] and all(
            lam == 0.0 for lam in d.lams[strategy_changed_at:])
        # est steered the agent towards the estimate before the change
        k = strategy_changed_at - 1
        sp = d.switches[k].pose.position
        assert math.hypot(sp.x - ESTIMATE[0], sp.y - ESTIMATE[1]) < math.hypot(*ESTIMATE) - 2.0
        spheres = [m for m in d.markers.markers if m.type == Marker.SPHERE_LIST]
        assert len(spheres) == 1 and len(spheres[0].points) == len(d.switches)
        assert sum(m.type == Marker.ARROW and m.action == Marker.ADD
                   for m in d.markers.markers) == len(d.switches)

        # run-time changes: invalid values and fixed parameters are refused with a reason
        bad = g.set_parameters([Parameter('guidance.lambda_c', value=-1.0)])[0]
        assert not bad.successful and 'lambda_c' in bad.reason
        fixed = g.set_parameters([Parameter('agent.speed', value=0.5)])[0]
        assert not fixed.successful and 'cannot change while guidance runs' in fixed.reason
        assert g.core.config.speed == SPEED

        # shutdown: a zero Twist reaches the subscriber
        n = len(d.cmds)
        g.on_shutdown()
        assert _spin_until(ex, lambda: len(d.cmds) > n)
        assert d.cmds[-1].linear.x == 0.0 and d.cmds[-1].angular.z == 0.0
    finally:
        ex.shutdown()
        g.destroy_node()
        d.node.destroy_node()


@pytest.mark.ros
def test_peer_method_drives_without_an_estimate_and_without_switching_topics(ros_context):
    """
    A peer method (``esc``) through the same node, within the same bounds.

    No estimate needed, every command at agent.speed within the turn-rate bound, no
    switching-point topics, the switched-turn settings refused at run time; a bad ESC
    parameter refuses to start.
    """
    with pytest.raises(StartupError, match='esc.gain'):
        _guidance(ros_context, **{'guidance.method': 'esc', 'esc.gain': -1.0})
    g = _guidance(ros_context, **{'guidance.method': 'esc'})
    d = Driver(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(g)
    ex.add_node(d.node)
    try:
        assert _connected(ex, g, d, estimates=False)
        d.clock()
        for _ in range(3):   # the timer runs (no odometry yet: no command)
            d.t += CLOCK_STEP
            d.clock()
            _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(d.t * 1e9) - 1)
        assert d.cmds == []
        for _ in range(int(8.0 / CLOCK_STEP)):
            _step(ex, g, d, _inputs(d, estimate=False))
        assert len(d.cmds) >= 50
        assert all(c.linear.x == pytest.approx(SPEED) for c in d.cmds)
        assert all(abs(c.angular.z) <= TURN_RATE + 1e-9 for c in d.cmds)
        assert len({round(c.angular.z, 6) for c in d.cmds}) > 10     # the dither
        assert d.switches == [] and d.lams == [] and g.counters['switches'] == 0
        assert g.state == 'seeking'
        res = g.set_parameters([Parameter('guidance.strategy', value='info')])[0]
        assert not res.successful and 'guidance.method is esc' in res.reason
    finally:
        g.destroy_node()
        d.node.destroy_node()


@pytest.mark.ros
def test_odometry_ticks_one_command_per_period_and_a_watchdog_without_odometry(ros_context):
    """
    Ticks on odometry: one command per control period odometry reaches, none merged.

    Odometry every 0.05 s and a 0.1 s control period: every second odometry message is the
    first of its period and runs the tick at its stamp (the commands' count is the periods
    elapsed, exactly).  Odometry that skips three periods is counted as three merged ticks.
    Odometry that stops: the watchdog commands zero once it is older than
    ``guidance.pose_timeout`` although no odometry arrives to run a tick.
    """
    g = _guidance(ros_context, **{'cmd_vel.type': 'twist_stamped', 'guidance.pose_timeout': 0.5,
                                  'guidance.tick_source': 'odometry'})
    d = Driver(ros_context, cmd_type=TwistStamped)
    stamped = d.cmds
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(g)
    ex.add_node(d.node)
    try:
        assert _connected(ex, g, d)
        d.estimate()
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        steps = 80
        for _ in range(steps):
            _step(ex, g, d, _inputs(d))
        periods = steps // 2                        # t = 0, 0.05, ..., 3.95 s
        assert g.counters['ticks'] == g.counters['commands'] == len(stamped) == periods
        assert g.counters['merged_ticks'] == 0
        # each command is stamped with its period's first odometry stamp: 0, 0.1, 0.2, ...
        ticks = [c.header.stamp.sec + c.header.stamp.nanosec * 1e-9 for c in stamped]
        assert ticks == pytest.approx([0.1 * k for k in range(periods)], abs=1e-9)

        # odometry skips three control periods (4.0, 4.1 and 4.2 s): three merged ticks
        d.t += 0.3
        _step(ex, g, d, _inputs(d))
        assert g.counters['merged_ticks'] == 3
        assert g.counters['ticks'] == g.counters['commands'] == periods + 1

        # odometry stops, the clock runs on: zero commands from the watchdog
        n = g.counters['commands']
        for _ in range(30):
            d.t += CLOCK_STEP
            d.clock()
            d.measurement()
            d.estimate()
            _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(d.t * 1e9) - 1,
                        limit=50)
        assert _spin_until(ex, lambda: g.counters['stale_ticks'] > 0
                           and len(stamped) == g.counters['commands'] > n)
        assert stamped[-1].twist.linear.x == 0.0 and stamped[-1].twist.angular.z == 0.0
    finally:
        ex.shutdown()
        g.destroy_node()
        d.node.destroy_node()


@pytest.mark.ros
def test_timer_ticks_count_only_the_periods_rcl_skipped(ros_context):
    """
    Ticks on the timer: ``merged_ticks`` counts the periods the timer skipped, no more.

    Sim time jumps the clock past due times.  The timer starts at time 0, its first call
    due at 0.1 s; the first tick comes at 0.25 s, the 0.2 s period merged into it.  A tick
    0.6 periods late followed by one on time merges nothing (counted from the time between
    ticks it was one merge each time: 4 too many of 13 in a CI run); a tick 2.5 periods
    late skips the two periods that passed meanwhile.  So ``ticks + merged_ticks`` is the
    periods elapsed, exactly.
    """
    with _running(ros_context, **{'cmd_vel.type': 'twist_stamped',
                                  'guidance.tick_source': 'timer'}) as (g, d, ex):
        assert _connected(ex, g, d)
        for ticks, (t, merged) in enumerate([(0.25, 1), (0.3, 1), (0.46, 1), (0.5, 1),
                                             (0.85, 3), (0.9, 3)], start=1):
            d.t = t
            d.clock()
            assert _spin_until(ex, lambda: g.counters['ticks'] == ticks), (t, g.counters)
            assert g.counters['merged_ticks'] == merged, t
        assert g.counters['ticks'] + g.counters['merged_ticks'] == 9  # 0.1, 0.2, ..., 0.9 s
        assert g.counters['early_timer_calls'] == 0


@pytest.mark.ros
def test_an_early_timer_call_runs_no_tick_and_its_period_counts_merged(ros_context):
    """
    A timer call before its period runs no tick, and that period counts merged.

    rclpy Jazzy's EventsExecutor dispatches a ready timer twice when two updates of it
    queue up: ``early_timer_calls`` counts the second, and the period it took from the
    timer is merged at the next call.  Here the duplicate is made as the executor makes
    it: rcl's timer call, then the callback.
    """
    with _running(ros_context, **{'cmd_vel.type': 'twist_stamped',
                                  'guidance.tick_source': 'timer'}) as (g, d, ex):
        assert _connected(ex, g, d)
        d.t = 0.1
        d.clock()
        assert _spin_until(ex, lambda: g.counters['ticks'] == 1)
        g.timer.handle.call_timer()     # the duplicate dispatch at 0.1 s: due 0.2 s, early
        g.timer.callback()
        assert g.counters['early_timer_calls'] == 1 and g.counters['ticks'] == 1
        for t in (0.2, 0.25):           # its period (0.2 s) was taken: no call until 0.3 s
            d.t = t
            d.clock()
            assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(t * 1e9))
        for _ in range(5):
            ex.spin_once(timeout_sec=0.01)
        assert g.counters['ticks'] == 1
        d.t = 0.3
        d.clock()
        assert _spin_until(ex, lambda: g.counters['ticks'] == 2)
        assert g.counters['merged_ticks'] == 1 and g.counters['early_timer_calls'] == 1
        assert g.counters['ticks'] + g.counters['merged_ticks'] == 3  # 0.1, 0.2, 0.3 s


def _stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.ros
def test_odometry_ticks_every_period_while_guidance_lags_its_odometry(ros_context):
    """
    A guidance behind its odometry (a backlog queued) still ticks every control period.

    The executor hands a subscription one message per round of the node's callbacks; a
    guidance lagging the graph (measured in ``sim`` at 10x: 0.55 s of sim time behind,
    a fifth of the odometry lost from its queue) got one round per several odometry
    messages and lost periods when its queue overflowed.  Here odometry comes in bursts of
    8 (four control periods) into a queue 10 deep, one odometry callback per burst:
    every period still gets exactly one tick and one command, stamped at its start.
    """
    g = _guidance(ros_context, **{
        'cmd_vel.type': 'twist_stamped', 'guidance.tick_source': 'odometry',
        'qos_overrides./odom.subscription.reliability': 'reliable',
        'qos_overrides./odom.subscription.depth': 10})
    d = Driver(ros_context, cmd_type=TwistStamped)
    every = []          # every command (the driver's plant keeps only the newest)
    d.node.create_subscription(TwistStamped, topics.CMD_VEL, every.append, qos.STREAM)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(g)
    ex.add_node(d.node)
    try:
        assert _connected(ex, g, d, cmd_subscribers=2)
        d.estimate()
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        d.t = 0.1
        bursts, per_burst = 6, 8
        for _ in range(bursts):
            before = g._pose_t
            for _ in range(per_burst):
                d.measurement()
                d.estimate()
                d.odom()
                d.t += CLOCK_STEP
            d.clock()      # the node clock runs ahead of the odometry it has handled
            assert _spin_until(ex, lambda: g._pose_t > before)   # one odometry callback
            cmd = d.cmds[-1].twist if d.cmds else Twist()
            d.pose = propagate(d.pose, cmd.linear.x, cmd.angular.z, per_burst * CLOCK_STEP)
        last = d.t - CLOCK_STEP
        assert _spin_until(ex, lambda: g._pose_t == pytest.approx(last)
                           and len(every) == g.counters['commands'])
        periods = bursts * per_burst // 2            # 0.1, 0.2, ..., 2.4 s
        assert g.counters['merged_ticks'] == 0
        assert g.counters['ticks'] == g.counters['commands'] == len(every) == periods
        assert g.counters['estimate_lost'] == 0 and g.state == 'initial_loop'
        assert [_stamp_s(c) for c in every] == pytest.approx(
            [0.1 * (k + 1) for k in range(periods)], abs=1e-9)
    finally:
        ex.shutdown()
        g.destroy_node()
        d.node.destroy_node()


@pytest.mark.ros
def test_a_lagging_guidance_observes_readings_before_the_ticks_stamped_after_them(
        ros_context):
    """
    Both queues backlogged: readings go into the core in stamp order with the ticks.

    Odometry is taken whole at each callback; measurements came one per executor round,
    so a guidance behind both streams ticked (and switched) on poses whose readings it had
    not observed, and decided convergence loops late (``sim`` at 10x under load: four
    switching points after the converging one).  Here 8 readings and 8 odometry messages
    are queued before guidance runs at all: every reading is observed before each tick
    stamped after it (stamps read from the messages, not from delivery order).
    """
    g = _guidance(ros_context, **{
        'guidance.tick_source': 'odometry',
        'qos_overrides./odom.subscription.reliability': 'reliable',
        'qos_overrides./measurement.subscription.reliability': 'reliable'})
    d = Driver(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(g)
    ex.add_node(d.node)
    order = []
    observe, tick = g.core.observe, g._tick

    def logged_observe(z, t):
        order.append(('reading', round(t, 6)))
        return observe(z, t)

    def logged_tick(t):
        order.append(('tick', round(t, 6)))
        return tick(t)
    try:
        assert _connected(ex, g, d)
        d.estimate()
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        g.core.observe, g._tick = logged_observe, logged_tick
        d.t = 0.1
        for _ in range(8):
            d.measurement()
            d.odom()
            d.t += CLOCK_STEP
        d.clock()
        assert _spin_until(ex, lambda: g.counters['measurements'] == 8
                           and g._pose_t == pytest.approx(0.45))
        ticks = [t for kind, t in order if kind == 'tick']
        readings = [t for kind, t in order if kind == 'reading']
        assert len(ticks) == 4 and len(readings) == 8
        for i, (kind, t) in enumerate(order):
            if kind == 'tick':
                seen = {r for k, r in order[:i] if k == 'reading'}
                assert {r for r in readings if r < t} <= seen, (t, order)
    finally:
        ex.shutdown()
        g.destroy_node()
        d.node.destroy_node()


@contextmanager
def _arc_90(ctx):
    """Guidance on odometry ticks with a 90 deg initial arc, connected and given an estimate."""
    with _running(ctx, **{
            'cmd_vel.type': 'twist_stamped', 'guidance.tick_source': 'odometry',
            'guidance.initial_loop': 'arc', 'guidance.initial_arc_deg': 90.0}) as (g, d, ex):
        assert _connected(ex, g, d)
        d.estimate()
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        yield g, d, ex


@pytest.mark.ros
def test_a_period_without_odometry_steps_the_core_so_its_switch_is_not_late(ros_context):
    """
    Periods no odometry reached are counted merged, and the core still steps through them.

    An initial arc of 90 deg at 2 rad/s ends at t = pi/4 s, inside the control period
    [0.7, 0.8) s; odometry stamped 0.6-0.75 s never comes.  The core steps through the two
    merged periods on the pose carried along the commands sent (the plant kept the last
    one), so the switching point is at pi/4 s on the arc, where the robot reached it, not
    at the next odometry (0.8 s) after a period's overshoot.  No command for those periods.
    """
    with _arc_90(ros_context) as (g, d, ex):

        def no_odometry():
            d.measurement()
            d.estimate()
        for k in range(20):                          # t = 0, 0.05, ..., 0.95 s
            gap = 12 <= k < 16                       # odometry 0.6, 0.65, 0.7, 0.75 s lost
            _step(ex, g, d, no_odometry if gap else _inputs(d), odom=not gap)
        assert _spin_until(ex, lambda: len(d.switches) == 1
                           and len(d.cmds) == g.counters['commands'])
        t_switch = (math.pi / 2.0) / TURN_RATE
        assert _stamp_s(d.switches[0]) == pytest.approx(t_switch, abs=1e-6)
        at = propagate(Pose2D(0.0, 0.0, 0.0), SPEED, TURN_RATE, t_switch)
        sp = d.switches[0].pose.position
        assert (sp.x, sp.y) == pytest.approx((at.x, at.y), abs=1e-6)
        assert g.counters['merged_ticks'] == 2 and g.counters['missed_steps'] == 2
        assert g.counters['ticks'] == g.counters['commands'] == len(d.cmds) == 10 - 2
        assert [_stamp_s(c) for c in d.cmds] == pytest.approx(
            [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.8, 0.9], abs=1e-9)


@pytest.mark.ros
def test_on_sim_time_an_odometry_stamp_of_zero_is_time_zero_not_now(ros_context):
    """
    On sim time a zero stamp is the start of time: the start pose ticks period 0.

    The simulated plant repeats its start pose stamped 0 s until time starts; a guidance
    whose clock has already run to 0.4 s when that pose arrives read it as "now" (meant
    for a driver that does not stamp, on the wall clock): period 0 was neither ticked nor
    counted and odometry stamped 0.05-0.35 s came out of order (a fresh-clone
    test_sim_graph run: 1,340 + 0 of 1,341 periods; docs/SOAK.md).
    """
    with _running(ros_context, **{'cmd_vel.type': 'twist_stamped',
                                  'guidance.tick_source': 'odometry'}) as (g, d, ex):
        assert _connected(ex, g, d)
        d.estimate()
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        d.t = 0.4
        d.clock()                                    # guidance's clock runs ahead ...
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds >= int(0.4e9) - 1)
        for k in range(9):                           # ... of odometry 0, 0.05, ..., 0.4 s
            d.t = CLOCK_STEP * k
            d.odom()
            assert _spin_until(ex, lambda: g._pose_t == pytest.approx(d.t)
                               and len(d.cmds) == g.counters['commands'])
        assert g.counters['rejected_odom'] == 0
        assert g.counters['merged_ticks'] == 0
        assert g.counters['ticks'] == g.counters['commands'] == len(d.cmds) == 5
        assert [_stamp_s(c) for c in d.cmds] == pytest.approx(
            [0.0, 0.1, 0.2, 0.3, 0.4], abs=1e-9)


@pytest.mark.ros
def test_on_the_wall_clock_an_odometry_stamp_of_zero_reads_as_now(ros_context):
    """A driver that does not stamp its odometry (stamp 0, no skew check): the pose is now."""
    with _running(ros_context, cmd_type=Twist, **{
            'use_sim_time': False, 'guidance.max_stamp_skew': 0.0,
            'guidance.tick_source': 'odometry'}) as (g, d, ex):
        assert _spin_until(ex, lambda: d.odom_pub.get_subscription_count() > 0)
        before = g.get_clock().now().nanoseconds * 1e-9
        d.t = 0.0
        d.odom()
        assert _spin_until(ex, lambda: g._pose_t > 0.0)
        assert before <= g._pose_t <= g.get_clock().now().nanoseconds * 1e-9
        assert g.counters['rejected_odom'] == 0


@pytest.mark.ros
def test_a_tick_that_switches_publishes_its_command_before_the_switching_point(ros_context):
    """
    The command goes out first: a switch's topics and markers do not delay it.

    Publication order inside the node (one process, one call sequence; nothing here
    depends on what DDS delivers first): the tick whose core step places the switching
    point of a 90 deg initial arc (t = pi/4 s) publishes ``cmd_vel``, then the switching
    point, its direction, lambda and the markers.
    """
    with _arc_90(ros_context) as (g, d, ex):
        calls = []
        for name in ('cmd_pub', 'switch_pub', 'direction_pub', 'lambda_pub', 'marker_pub'):
            pub = getattr(g, name)
            pub.publish = (lambda msg, _p=pub.publish, _n=name:
                           (calls.append((g.counters['ticks'], _n)), _p(msg))[1])
        for _ in range(20):                          # t = 0, 0.05, ..., 0.95 s
            _step(ex, g, d, _inputs(d))
        assert _spin_until(ex, lambda: len(d.switches) == 1)
        tick = next(t for t, n in calls if n == 'switch_pub')
        assert [n for t, n in calls if t == tick] == [
            'cmd_pub', 'switch_pub', 'direction_pub', 'lambda_pub', 'marker_pub']
        assert _stamp_s(d.switches[0]) == pytest.approx((math.pi / 2.0) / TURN_RATE, abs=1e-6)
