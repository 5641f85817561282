"""
The guidance node takes the estimator's field and velocity estimates over real DDS.

A published ``estimate/field`` sets the scale of ``lambda_mode: scaled`` (the lambda of the
first switching point) and widens the measurement range check to the estimated amplitude;
``estimate/velocity`` reaches the core for ``stop_rule: auto``; bad ones are counted.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped, \
    TwistWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature
from std_msgs.msg import Float64

from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import StartupError
from srcseek_ros.nodes._conversions import stamp_from_sec, yaw_to_quaternion
from srcseek_ros.nodes.guidance import GuidanceNode

pytestmark = pytest.mark.ros


def _spin_until(executor, cond, limit=1000):
    for _ in range(limit):
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


def _vector(t, x, y, z):
    msg = Vector3Stamped()
    msg.header.stamp = stamp_from_sec(t)
    msg.header.frame_id = topics.ODOM_FRAME
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    return msg


def test_guidance_uses_a_published_field_and_velocity_estimate(ros_context):
    ctx = ros_context
    g = GuidanceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'use_sim_time': True, 'guidance.strategy': 'joint', 'guidance.lambda_mode': 'scaled',
        'guidance.lambda_c': 1.0, 'guidance.switching': 'zigzag',
        'guidance.initial_loop': 'arc', 'guidance.initial_arc_deg': 0.0,
        'guidance.stop_rule': 'auto', 'guidance.measurement_timeout': 0.0}.items()])
    d = rclpy.create_node('guidance_field_driver', context=ctx)
    pubs = {name: d.create_publisher(kind, name, qos.CLOCK if name == topics.CLOCK
                                     else qos.STREAM)
            for name, kind in ((topics.CLOCK, Clock), (topics.ODOM, Odometry),
                               (topics.MEASUREMENT, Temperature),
                               (topics.ESTIMATE, PoseWithCovarianceStamped),
                               (topics.ESTIMATE_FIELD, Vector3Stamped),
                               (topics.ESTIMATE_FIELD_SD, Vector3Stamped),
                               (topics.ESTIMATE_FIELD_SHAPE, Vector3Stamped),
                               (topics.ESTIMATE_FIELD_SHAPE_SD, Vector3Stamped),
                               (topics.ESTIMATE_VELOCITY, TwistWithCovarianceStamped))}
    lams = []
    d.create_subscription(Float64, topics.LAMBDA, lambda m: lams.append(m.data), qos.STREAM)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d)
    t = 1.0

    def measurement(z):
        msg = Temperature()
        msg.header.stamp = stamp_from_sec(t)
        msg.temperature, msg.variance = z, 0.01
        pubs[topics.MEASUREMENT].publish(msg)

    try:
        assert _spin_until(ex, lambda: all(p.get_subscription_count() > 0
                                           for p in pubs.values()))
        pubs[topics.CLOCK].publish(Clock(clock=stamp_from_sec(t)))
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds == int(t * 1e9))
        # before any field estimate: a reading of 40 is above the configured A = 12
        measurement(40.0)
        assert _spin_until(ex, lambda: g.rejections.counts.get('measurement_out_of_range'))
        assert g.counters['measurements'] == 0

        # a bad field estimate is counted and ignored; a good one is taken
        pubs[topics.ESTIMATE_FIELD].publish(_vector(t, 50.0, -1.0, 1.0))
        assert _spin_until(ex, lambda: g.rejections.counts.get('field_estimate_invalid'))
        pubs[topics.ESTIMATE_FIELD].publish(_vector(t, 50.0, 5.0, 1.0))
        pubs[topics.ESTIMATE_FIELD_SD].publish(_vector(t, 2.0, 0.5, 0.1))
        vel = TwistWithCovarianceStamped()
        vel.header.stamp = stamp_from_sec(t)
        vel.twist.twist.linear.x = 0.1
        vel.twist.covariance[0] = vel.twist.covariance[7] = 1e-4
        pubs[topics.ESTIMATE_VELOCITY].publish(vel)
        assert _spin_until(ex, lambda: g.counters['field_estimates'] == 1
                           and (g.field_estimate().amplitude_sd, g.field_estimate().sigma_sd,
                                g.field_estimate().background_sd) == (2.0, 0.5, 0.1)
                           and g.counters['velocity_estimates'] == 1)
        # the spread's shape: a non-finite one is counted and ignored, a good one taken
        pubs[topics.ESTIMATE_FIELD_SHAPE].publish(_vector(t, math.nan, 0.0, 0.0))
        assert _spin_until(ex, lambda: g.rejections.counts.get('field_shape_invalid'))
        pubs[topics.ESTIMATE_FIELD_SHAPE_SD].publish(_vector(t, -0.1, 0.2, 0.0))
        assert _spin_until(ex, lambda: g.rejections.counts.get('field_shape_sd_invalid'))
        pubs[topics.ESTIMATE_FIELD_SHAPE].publish(_vector(t, 0.3, -0.2, 0.0))
        pubs[topics.ESTIMATE_FIELD_SHAPE_SD].publish(_vector(t, 0.1, 0.2, 0.0))
        assert _spin_until(ex, lambda: g.field_estimate().anisotropy == (0.3, -0.2)
                           and g.field_estimate().anisotropy_sd == (0.1, 0.2))
        assert g.field_estimate().anisotropy == (0.3, -0.2)
        assert g.field_estimate().anisotropy_sd == (0.1, 0.2)

        # ... so 40 is now a plausible reading (A_hat 50)
        t += 0.1
        measurement(40.0)
        assert _spin_until(ex, lambda: g.counters['measurements'] == 1)

        odom = Odometry()
        odom.header.stamp = stamp_from_sec(t)
        odom.header.frame_id = topics.ODOM_FRAME
        odom.pose.pose.orientation = yaw_to_quaternion(0.0)
        pubs[topics.ODOM].publish(odom)
        est = PoseWithCovarianceStamped()
        est.header.stamp = stamp_from_sec(t)
        est.pose.pose.position.x, est.pose.pose.position.y = 10.0, 5.0
        est.pose.pose.orientation.w = 1.0
        est.pose.covariance[0] = est.pose.covariance[7] = 1.0   # tr P = 2
        pubs[topics.ESTIMATE].publish(est)
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        assert g.core.field_estimate.sigma == 5.0 and g.core.scale == 5.0
        assert g.core.velocity == (0.1, 0.0)
        assert not g.core.judged_stationary()   # 0.1 m/s, 10 sd: a moving source

        # the first switching point (initial arc of 0 deg) weighs d_est by c s^2/(tr P + c s^2)
        # with s the *estimated* sigma (5 m), not the configured 14 m
        for _ in range(5):   # the standing robot's odometry runs the ticks
            t += 0.1
            pubs[topics.CLOCK].publish(Clock(clock=stamp_from_sec(t)))
            odom.header.stamp = stamp_from_sec(t)
            pubs[topics.ODOM].publish(odom)
            if _spin_until(ex, lambda: lams, limit=100):
                break
        assert lams and lams[0] == pytest.approx(25.0 / 27.0)

        # the scale-free settings change at run time, validated
        ok = g.set_parameters([Parameter('guidance.zigzag_width', value='adaptive'),
                               Parameter('guidance.info_direction', value='d_optimal')])[0]
        assert ok.successful
        assert g.core.config.zigzag_width == 'adaptive'
        assert g.core.config.info_direction == 'd_optimal'
        bad = g.set_parameters([Parameter('guidance.zigzag_min_deg', value=90.0)])[0]
        assert not bad.successful and 'zigzag_min_deg' in bad.reason
        assert math.isclose(g.core.config.zigzag_min_deg, 20.0)
    finally:
        ex.shutdown()
        g.destroy_node()
        d.destroy_node()


def test_refuses_to_start_on_inconsistent_scale_free_settings(ros_context):
    """A zigzag minimum above its maximum or an unknown info direction: one-line refusal."""
    for name, value, match in (('guidance.zigzag_min_deg', 90.0, 'zigzag_min_deg'),
                               ('guidance.info_direction', 'e_optimal', 'info_direction'),
                               ('guidance.zigzag_floor', -0.1, 'zigzag_floor'),
                               ('guidance.zigzag_bearing_deg', 0.0, 'zigzag_bearing_deg'),
                               ('guidance.zigzag_width', 'wide', 'zigzag_width')):
        with pytest.raises(StartupError, match=match):
            GuidanceNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])


def test_guidance_takes_the_newest_signal_state_by_stamp(ros_context):
    """estimate/signal reaches the core (on_no_signal, stop_rule auto); order by stamp."""
    ctx = ros_context
    g = GuidanceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'use_sim_time': True, 'guidance.stop_rule': 'auto',
        'guidance.on_no_signal': 'explore', 'guidance.measurement_timeout': 0.0}.items()])
    d = rclpy.create_node('guidance_signal_driver', context=ctx)
    pubs = {name: d.create_publisher(kind, name, qos.CLOCK if name == topics.CLOCK
                                     else qos.STREAM)
            for name, kind in ((topics.CLOCK, Clock),
                               (topics.ESTIMATE, PoseWithCovarianceStamped),
                               (topics.ESTIMATE_SIGNAL, Vector3Stamped))}
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d)
    try:
        assert _spin_until(ex, lambda: all(p.get_subscription_count() > 0
                                           for p in pubs.values()))
        pubs[topics.CLOCK].publish(Clock(clock=stamp_from_sec(5.0)))
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds == 5_000_000_000)
        # before any estimate: kept, handed over with the first estimate
        pubs[topics.ESTIMATE_SIGNAL].publish(_vector(2.0, 1.0, 50.0, math.nan))
        assert _spin_until(ex, lambda: g.counters['signal_estimates'] == 1)
        est = PoseWithCovarianceStamped()
        est.header.stamp = stamp_from_sec(2.0)
        est.pose.pose.position.x, est.pose.pose.position.y = 10.0, 5.0
        est.pose.covariance[0] = est.pose.covariance[7] = 1.0
        pubs[topics.ESTIMATE].publish(est)
        assert _spin_until(ex, lambda: g.counters['estimates'] == 1)
        assert g.core.signal == 'none' and g.core.stationary_probability is None
        # a newer one (no estimate with it: readings skipped as weak) goes straight to the core
        pubs[topics.ESTIMATE_SIGNAL].publish(_vector(3.0, 40.0, 50.0, 0.95))
        assert _spin_until(ex, lambda: g.counters['signal_estimates'] == 2)
        assert g.core.signal == 'ok' and g.core.stationary_probability == 0.95
        assert g.core.judged_stationary()
        assert g.core.estimate == (10.0, 5.0)
        # an older stamp (late delivery) and nonsense are counted and change nothing
        pubs[topics.ESTIMATE_SIGNAL].publish(_vector(2.5, 0.0, 50.0, 0.1))
        assert _spin_until(ex, lambda: g.rejections.counts.get('signal_out_of_order') == 1)
        pubs[topics.ESTIMATE_SIGNAL].publish(_vector(4.0, 60.0, 50.0, 0.5))
        assert _spin_until(ex, lambda: g.rejections.counts.get('signal_invalid') == 1)
        assert g.core.signal == 'ok' and g.core.stationary_probability == 0.95
        assert g._signal[0] == 3_000_000_000
        # a later estimate keeps the newest signal state
        est.header.stamp = stamp_from_sec(3.0)
        pubs[topics.ESTIMATE].publish(est)
        assert _spin_until(ex, lambda: g.counters['estimates'] == 2)
        assert g.core.signal == 'ok' and g.core.stationary_probability == 0.95
    finally:
        ex.shutdown()
        g.destroy_node()
        d.destroy_node()


def test_guidance_diagnostics_count_refused_stops_and_climbs(ros_context):
    """/diagnostics carries the core's refused stops (slope, level), climbs and refutations."""
    ctx = ros_context
    g = GuidanceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'use_sim_time': True, 'guidance.stop_rule': 'auto', 'guidance.found_slope_chi2': 13.8,
        'guidance.slope_steering': 'climb', 'guidance.refuted_estimate': 'readings',
        'guidance.measurement_timeout': 0.0}.items()])
    d = rclpy.create_node('guidance_diag_driver', context=ctx)
    got = []
    d.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d)
    try:
        assert _spin_until(ex, lambda: g.diag_pub.get_subscription_count() > 0)
        assert g.core.config.refuted_estimate == 'readings'
        g.core.found_refusals, g.core.climbs, g.core.refutations = 4, 7, 2
        g.core.level_refusals, g.core.resumes = 3, 5
        g._publish_diagnostics()
        assert _spin_until(ex, lambda: got)
        values = {kv.key: kv.value for kv in got[-1].status[0].values}
        assert (values['found_refusals'], values['level_refusals'], values['resumes'],
                values['climbs'], values['refutations']) == ('4', '3', '5', '7', '2')
    finally:
        ex.shutdown()
        g.destroy_node()
        d.destroy_node()


def test_guidance_pairs_an_estimate_with_the_secondaries_of_its_stamp(ros_context):
    """The field and velocity stamped t go with the estimate stamped t, in any order."""
    ctx = ros_context
    g = GuidanceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'use_sim_time': True, 'guidance.measurement_timeout': 0.0}.items()])
    d = rclpy.create_node('guidance_pairing_driver', context=ctx)
    pubs = {name: d.create_publisher(kind, name, qos.CLOCK if name == topics.CLOCK
                                     else qos.STREAM)
            for name, kind in ((topics.CLOCK, Clock),
                               (topics.ESTIMATE, PoseWithCovarianceStamped),
                               (topics.ESTIMATE_FIELD, Vector3Stamped),
                               (topics.ESTIMATE_VELOCITY, TwistWithCovarianceStamped))}
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d)

    def estimate(t):
        est = PoseWithCovarianceStamped()
        est.header.stamp = stamp_from_sec(t)
        est.pose.pose.position.x, est.pose.pose.position.y = 10.0 + t, 5.0
        est.pose.covariance[0] = est.pose.covariance[7] = 1.0
        n = g.counters['estimates']
        pubs[topics.ESTIMATE].publish(est)
        assert _spin_until(ex, lambda: g.counters['estimates'] == n + 1)

    def field(t, sigma):
        n = g.counters['field_estimates']
        pubs[topics.ESTIMATE_FIELD].publish(_vector(t, 12.0, sigma, 0.0))
        assert _spin_until(ex, lambda: g.counters['field_estimates'] == n + 1)

    try:
        assert _spin_until(ex, lambda: all(p.get_subscription_count() > 0
                                           for p in pubs.values()))
        pubs[topics.CLOCK].publish(Clock(clock=stamp_from_sec(5.0)))
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds == 5_000_000_000)
        estimate(2.0)
        assert g.core.field_estimate is None
        field(2.0, 6.0)     # after its estimate: handed over at once
        assert g.core.field_estimate.sigma == 6.0
        field(3.0, 7.0)     # before its estimate: kept for it, the core keeps t = 2's
        vel = TwistWithCovarianceStamped()
        vel.header.stamp = stamp_from_sec(3.0)
        vel.twist.twist.linear.x = 0.1
        vel.twist.covariance[0] = vel.twist.covariance[7] = 1e-4
        pubs[topics.ESTIMATE_VELOCITY].publish(vel)
        assert _spin_until(ex, lambda: g.counters['velocity_estimates'] == 1)
        assert g.core.field_estimate.sigma == 6.0 and g.core.velocity is None
        estimate(3.0)
        assert g.core.estimate == (13.0, 5.0)
        assert g.core.field_estimate.sigma == 7.0 and g.core.velocity == (0.1, 0.0)
        field(2.5, 9.0)     # late, for an older estimate: kept, the core unchanged
        assert g.core.field_estimate.sigma == 7.0
        assert g.field_estimate(2_600_000_000).sigma == 9.0
        pubs[topics.ESTIMATE_FIELD].publish(_vector(3.0, 12.0, 8.0, 0.0))   # stamp taken
        assert _spin_until(ex, lambda: g.rejections.counts.get('field_out_of_order') == 1)
        assert g.core.field_estimate.sigma == 7.0 and g.counters['field_estimates'] == 3
        # time jumps back (a restarted simulation): the old stamps are forgotten, so the
        # new, smaller ones are taken instead of refused as old
        g._tick()
        pubs[topics.CLOCK].publish(Clock(clock=stamp_from_sec(1.0)))
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds == 1_000_000_000)
        g._tick()
        assert g.field_estimate() is None
        field(0.5, 5.0)
        assert g.field_estimate().sigma == 5.0
    finally:
        ex.shutdown()
        g.destroy_node()
        d.destroy_node()


def test_the_shutdown_zero_is_stamped_no_earlier_than_the_last_command(ros_context):
    """Ticks on odometry stamp commands ahead of /clock; the final zero must not go back."""
    ctx = ros_context
    g = GuidanceNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'use_sim_time': True, 'cmd_vel.type': 'twist_stamped',
        'guidance.measurement_timeout': 0.0}.items()])
    d = rclpy.create_node('guidance_shutdown_driver', context=ctx)
    clock = d.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
    got = []
    d.create_subscription(TwistStamped, topics.CMD_VEL, got.append, qos.STREAM)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(g)
    ex.add_node(d)
    try:
        assert _spin_until(ex, lambda: clock.get_subscription_count() > 0
                           and g.cmd_pub.get_subscription_count() > 0)
        clock.publish(Clock(clock=stamp_from_sec(5.0)))
        assert _spin_until(ex, lambda: g.get_clock().now().nanoseconds == 5_000_000_000)
        g._command(5.5, 0.6, 0.6)   # a tick on odometry stamped ahead of /clock
        g.on_shutdown()
        assert _spin_until(ex, lambda: len(got) == 2)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
        assert stamps[1] >= stamps[0] == pytest.approx(5.5)
        assert (got[1].twist.linear.x, got[1].twist.angular.z) == (0.0, 0.0)
    finally:
        ex.shutdown()
        g.destroy_node()
        d.destroy_node()
