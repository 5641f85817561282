"""The estimator node as a real process over DDS, fed a synthetic stream from the core."""

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import driver, node_process, spin_for, spin_until  # noqa: F401
from sensor_msgs.msg import Temperature
from std_srvs.srv import Trigger

from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.pose_buffer import interpolate
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import sensor_reliable_overrides
from srcseek_ros.nodes._conversions import (estimate_from_msg, ns_from_sec, ns_from_stamp,
                                            odometry_msg, stamp_from_ns, temperature_msg)
from srcseek_ros.nodes.estimator import EstimatorNode

pytestmark = pytest.mark.ros
SOURCE = (23.0, 23.0)


def _circle(t):
    """Agent on a circle of radius 8 about the source, 0.25 rad/s (2 m/s)."""
    a = 0.25 * t
    return Pose2D(SOURCE[0] + 8.0 * math.cos(a), SOURCE[1] + 8.0 * math.sin(a),
                  a + math.pi / 2)


class Harness:
    """Publishers and collectors of one estimator test."""

    def __init__(self, node, ex):
        """Create the test side of the estimator's topics."""
        self.node, self.ex = node, ex
        self.estimates = {}
        self.diag = {}
        node.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self._on_est,
                                 qos.STREAM)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 10)
        self.odom_pub = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
        self.meas_pub = node.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)

    def _on_est(self, msg):
        self.estimates[ns_from_stamp(msg.header.stamp)] = msg

    def _on_diag(self, msg):
        for s in msg.status:
            if s.name.endswith('estimator'):
                self.diag = {kv.key: kv.value for kv in s.values}

    def ready(self, proc, timeout=20.0):
        """Wait until the estimator's subscriptions and publisher are matched."""
        return spin_until(self.ex, lambda: self.odom_pub.get_subscription_count() > 0
                          and self.meas_pub.get_subscription_count() > 0
                          and self.node.count_publishers(topics.ESTIMATE) > 0, timeout, proc)

    def odom(self, ns, pose):
        """Publish one odometry sample."""
        self.odom_pub.publish(odometry_msg(stamp_from_ns(ns), pose, 2.0, 0.25, 'odom',
                                           'base_link'))

    def meas(self, ns, z, variance=0.01):
        """Publish one measurement."""
        self.meas_pub.publish(temperature_msg(stamp_from_ns(ns), z, variance, 'base_link'))

    def wait_estimate(self, ns, proc, timeout=3.0):
        """Spin until the estimate stamped ``ns`` arrives."""
        return spin_until(self.ex, lambda: ns in self.estimates, timeout, proc)

    def wait_diag(self, want, proc, timeout=10.0):
        """Spin until the diagnostics report at least the counts in ``want``."""
        def ok():
            return all(int(self.diag.get(k, -1)) >= v for k, v in want.items())
        return spin_until(self.ex, ok, timeout, proc)


def _stream(h, proc, field, rng, n, variance=0.01, t0=0.0):
    """Odometry every 0.1 s, a measurement midway between two samples (lockstep)."""
    sent = []
    h.odom(ns_from_sec(t0), _circle(t0))
    for k in range(n):
        ta, tb = t0 + 0.1 * k, t0 + 0.1 * (k + 1)
        mid_ns = ns_from_sec(ta + 0.05)
        mid = interpolate(_circle(ta), _circle(tb), 0.5)
        z = field.sample(mid.xy, SOURCE, rng)
        h.meas(mid_ns, z, variance)  # newer than the newest odometry: must wait for it
        h.odom(ns_from_sec(tb), _circle(tb))
        h.wait_estimate(mid_ns, proc)
        sent.append((mid_ns, z, mid))
    # every fused measurement gives an estimate: one late under load must be in before a
    # replay compares them (the replay takes a missing one for one not fused); the
    # callers check how many there are
    spin_until(h.ex, lambda: all(ns in h.estimates for ns, _, _ in sent), 10.0, proc)
    return sent


def _replay(sent, stamps, field, config=EstimatorConfig()):
    """Run the core estimator over the measurements the node fused, in order."""
    return _replay_with(make_estimator(field, config), sent, stamps)


def _replay_with(ekf, sent, stamps):
    """:func:`_replay` with the estimator given (the caller reads its counts after)."""
    ekf.reset()  # as the node does on start-up (a particle filter draws a fresh cloud)
    out, last = {}, None
    for ns, z, pose in sent:
        if ns not in stamps:
            continue
        if last is not None:
            ekf.predict((ns - last) * 1e-9)
        ekf.update(z, pose.xy)
        last = ns
        out[ns] = (ekf.position, ekf.position_covariance)
    return out


def _assert_same_estimates(got, want):
    """Check that the node's estimates are the core's: stamps, positions, covariances."""
    assert set(want) == set(got)
    for ns, (xy, cov) in want.items():
        got_xy, got_cov = estimate_from_msg(got[ns])
        assert got_xy == pytest.approx(xy, abs=1e-6)
        assert got_cov == pytest.approx(cov, abs=1e-9)


PARAMS = {'estimator.pose_buffer_length': 50, 'estimator.diagnostics_period': 0.2,
          'estimator.max_stamp_skew': 0.0,  # wall clock against stamps near 0
          'estimator.pair_timeout': 0.25, 'estimator.max_extrapolation': 0.1,
          # reliable inputs, as the simulated graph asks: a best-effort reader loses an
          # odometry sample when its process falls behind, and pairs across the gap
          **sensor_reliable_overrides('', {topics.ODOM: 200, topics.MEASUREMENT: 200})}


def test_estimator_interpolates_converges_and_rejects_bad_input(driver, ros_env,  # noqa: F811
                                                                tmp_path):
    """Estimates equal the core EKF on interpolated poses; bad input is counted, not fatal."""
    node, ex = driver
    h = Harness(node, ex)
    field = GaussianField()
    with node_process('estimator', ros_env, PARAMS, tmp_path) as proc:
        assert h.ready(proc)
        sent = _stream(h, proc, field, np.random.default_rng(3), 250)
        assert len(h.estimates) >= 240, 'almost every measurement gives an estimate'
        want = _replay(sent, h.estimates, field)
        _assert_same_estimates(h.estimates, want)
        for msg in h.estimates.values():
            assert msg.header.frame_id == 'odom'
            assert msg.pose.covariance[14] == 0.0 and msg.pose.covariance[35] == 0.0
        final = estimate_from_msg(h.estimates[max(h.estimates)])
        assert math.dist(final[0], SOURCE) < 0.5
        assert np.trace(final[1]) < 0.1
        assert h.wait_diag({'interpolated': len(want)}, proc)

        # Bad input, each counted; the node stays alive.
        T = 25.0
        last = max(h.estimates)
        h.meas(ns_from_sec(T + 0.01), math.nan)
        h.meas(ns_from_sec(T + 0.02), 1.0, variance=-1.0)
        h.meas(last, 1.0)
        h.meas(last - ns_from_sec(0.5), 1.0)
        bad = Odometry()
        bad.header.stamp = stamp_from_ns(ns_from_sec(T + 0.1))
        bad.pose.pose.position.x = math.nan
        bad.pose.pose.orientation.w = 1.0
        h.odom_pub.publish(bad)
        h.odom(ns_from_sec(T - 1.0), _circle(T - 1.0))
        # Newer than the newest odometry (T): waits, then is extrapolated 0.05 s.
        ext_ns = ns_from_sec(T + 0.05)
        h.meas(ext_ns, field.value(_circle(T + 0.05).xy, SOURCE))
        spin_for(ex, 0.2)
        assert ext_ns not in h.estimates, 'must wait for odometry first'
        h.meas(ns_from_sec(T + 0.4), 1.0)
        assert h.wait_estimate(ext_ns, proc)
        # T + 0.4 cannot be paired within 0.1 s of extrapolation once T + 1.0 ages it out.
        h.meas(ns_from_sec(T + 1.0), 1.0)
        for k in range(1, 61):
            h.odom(ns_from_sec(T + 0.1 * k), _circle(T + 0.1 * k))
            spin_for(ex, 0.005)
        # Older than the 50-sample buffer now holds: unpaired.
        h.meas(ns_from_sec(T + 1.05), 1.0)
        alive_ns = ns_from_sec(T + 5.95)
        h.meas(alive_ns, field.value(_circle(T + 5.95).xy, SOURCE))
        assert h.wait_estimate(alive_ns, proc)
        assert h.wait_diag({'non_finite': 1, 'bad_variance': 1, 'duplicate_stamp': 1,
                            'out_of_order': 1, 'bad_odometry': 1, 'odom_out_of_order': 1,
                            'unpaired': 2, 'extrapolated': 1,
                            # the filter's safety resets, reported even when none
                            'parameter_resets': 0, 'consistency_resets': 0,
                            'speed_resets': 0, 'position_resets': 0}, proc), h.diag
        assert proc.poll() is None
    assert proc.returncode == 0


@pytest.mark.parametrize('kind', ['unscented', 'particle'])
def test_estimator_runs_the_filter_asked_for(driver, ros_env, tmp_path, kind):  # noqa: F811
    """``estimator.filter``: the node's estimates are the core UKF's / PF's, exactly."""
    node, ex = driver
    h = Harness(node, ex)
    field = GaussianField()
    params = dict(PARAMS, **{'estimator.filter': kind})
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        sent = _stream(h, proc, field, np.random.default_rng(5), 80)
        assert len(h.estimates) >= 75
        want = _replay(sent, h.estimates, field, EstimatorConfig(filter_type=kind))
        extended = _replay(sent, h.estimates, field)
        _assert_same_estimates(h.estimates, want)
        last = max(want)
        assert math.dist(want[last][0], extended[last][0]) > 1e-4  # not the EKF's answer
        # a status issued after the whole stream (one from before it may still be the last)
        assert h.wait_diag({'estimates': len(want)}, proc), h.diag
        assert h.diag['filter'] == kind
        if kind == 'particle':
            assert int(h.diag['resamples']) > 0, h.diag
            assert 1.0 <= float(h.diag['effective_sample_size']) <= 2000.0
    assert proc.returncode == 0


def test_estimator_selects_the_shape_by_the_readings(driver, ros_env, tmp_path):  # noqa: F811
    """``estimator.anisotropy.mode: selected``: the core's selection, its choice on diagnostics."""
    from srcseek_ros.core.field_model import AnisotropyPrior, FieldModelConfig
    from srcseek_ros.core.shape_selection import ShapeSelection
    node, ex = driver
    h = Harness(node, ex)
    field = GaussianField()
    # a short memory and a low bar, so 80 readings can move the choice either way
    params = dict(PARAMS, **{'estimator.anisotropy.mode': 'selected',
                             'estimator.anisotropy.select_tau': 2.0,
                             'estimator.anisotropy.select_nats': 0.5})
    config = EstimatorConfig(field_model=FieldModelConfig(
        anisotropy=AnisotropyPrior('selected', select_tau=2.0, select_nats=0.5)))
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        sent = _stream(h, proc, field, np.random.default_rng(5), 80)
        assert len(h.estimates) >= 75
        core = make_estimator(field, config)
        assert isinstance(core, ShapeSelection)
        want = _replay_with(core, sent, h.estimates)
        _assert_same_estimates(h.estimates, want)
        assert h.wait_diag({'estimates': len(want)}, proc), h.diag
        assert h.diag['shape_model'] == core.shape_model
        assert int(h.diag['shape_selections']) == core.selections
        assert int(h.diag['shape_gate_blocks']) == core.gate_blocks
        assert float(h.diag['shape_log_likelihood_ratio']) == pytest.approx(
            core.log_likelihood_ratio, abs=1e-3)
    assert proc.returncode == 0


def test_estimator_predicts_with_a_known_velocity(driver, ros_env, tmp_path):  # noqa: F811
    """``estimator.known_velocity``: the core's drifting estimates, the velocity published."""
    from geometry_msgs.msg import TwistWithCovarianceStamped
    node, ex = driver
    h = Harness(node, ex)
    velocities = {}
    node.create_subscription(TwistWithCovarianceStamped, topics.ESTIMATE_VELOCITY,
                             lambda m: velocities.__setitem__(ns_from_stamp(m.header.stamp), m),
                             qos.STREAM)
    field = GaussianField()
    params = dict(PARAMS, **{'estimator.known_velocity': [0.1, 0.0]})
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        sent = _stream(h, proc, field, np.random.default_rng(5), 60)
        assert len(h.estimates) >= 55
        want = _replay(sent, h.estimates, field, EstimatorConfig(known_velocity=(0.1, 0.0)))
        still = _replay(sent, h.estimates, field)
        _assert_same_estimates(h.estimates, want)
        last = max(want)
        assert math.dist(want[last][0], still[last][0]) > 1e-3   # not the random walk's
        assert spin_until(ex, lambda: set(h.estimates) <= set(velocities), 10.0, proc)
        for ns in h.estimates:
            v = velocities[ns].twist
            assert (v.twist.linear.x, v.twist.linear.y) == (0.1, 0.0)
            assert list(v.covariance) == [0.0] * 36
    assert proc.returncode == 0


def test_estimator_message_variance_and_reset(driver, ros_env, tmp_path):  # noqa: F811
    """With use_message_variance each update uses the message's R; reset restores the prior."""
    node, ex = driver
    h = Harness(node, ex)
    params = dict(PARAMS, **{'estimator.use_message_variance': True})
    noisy = GaussianField(noise_variance=1.0)
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        sent = _stream(h, proc, noisy, np.random.default_rng(5), 20, variance=1.0)
        want = _replay(sent, h.estimates, noisy)
        assert len(want) >= 18
        for ns, (xy, cov) in want.items():
            got_xy, got_cov = estimate_from_msg(h.estimates[ns])
            assert got_xy == pytest.approx(xy, abs=1e-6)
            assert got_cov == pytest.approx(cov, abs=1e-9)
        # With R = 1 the covariance shrinks far less than the configured R = 0.01 would give.
        strict = _replay(sent, h.estimates, GaussianField())
        last = max(want)
        assert np.trace(want[last][1]) > 5 * np.trace(strict[last][1])
        h.meas(ns_from_sec(2.5), 1.0, variance=0.0)
        assert h.wait_diag({'bad_variance': 1}, proc), h.diag

        client = node.create_client(Trigger, '/estimator/reset')
        assert client.wait_for_service(10.0)
        fut = client.call_async(Trigger.Request())
        assert spin_until(ex, fut.done, 10.0, proc) and fut.result().success
        h.estimates.clear()
        again = _stream(h, proc, noisy, np.random.default_rng(6), 3, variance=1.0)
        first = again[0][0]
        assert first in h.estimates, 'time restarting at 0 is accepted after a reset'
        want = _replay(again[:1], {first}, noisy)
        assert estimate_from_msg(h.estimates[first])[0] == pytest.approx(want[first][0],
                                                                         abs=1e-6)
    assert proc.returncode == 0


def test_estimator_publishes_the_field_estimate_and_velocity(driver, ros_env,  # noqa: F811
                                                             tmp_path):
    """Estimated field: estimate/field, /field_sd, /field_shape(_sd), /velocity: the core's."""
    from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
    from srcseek_ros.core.field_model import AnisotropyPrior, FieldModelConfig, ParameterPrior
    node, ex = driver
    h = Harness(node, ex)
    got = {'field': {}, 'field_sd': {}, 'velocity': {}, 'signal': {}, 'shape': {},
           'shape_sd': {}}
    for key, topic, kind in (('signal', topics.ESTIMATE_SIGNAL, Vector3Stamped),
                             ('shape', topics.ESTIMATE_FIELD_SHAPE, Vector3Stamped),
                             ('shape_sd', topics.ESTIMATE_FIELD_SHAPE_SD, Vector3Stamped),
                             ('field', topics.ESTIMATE_FIELD, Vector3Stamped),
                             ('field_sd', topics.ESTIMATE_FIELD_SD, Vector3Stamped),
                             ('velocity', topics.ESTIMATE_VELOCITY, TwistWithCovarianceStamped)):
        node.create_subscription(kind, topic, lambda m, k=key: got[k].__setitem__(
            ns_from_stamp(m.header.stamp), m), qos.STREAM)
    params = dict(PARAMS, **{'estimator.amplitude.mode': 'estimated',
                             'estimator.sigma.mode': 'estimated',
                             'estimator.background.mode': 'estimated',
                             'estimator.anisotropy.mode': 'estimated'})
    truth = GaussianField(amplitude=20.0)  # stronger than the prior mean 12: never refused
    config = EstimatorConfig(field_model=FieldModelConfig(
        ParameterPrior('estimated', 12.0, 1.0), ParameterPrior('estimated', 14.0, 0.5),
        ParameterPrior('estimated', 0.0, 1.0), AnisotropyPrior('estimated', 0.5, 1e-5)))
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc, 120.0)  # a loaded host imports scipy slowly
        assert spin_until(ex, lambda: all(node.count_publishers(t) > 0 for t in (
            topics.ESTIMATE_FIELD, topics.ESTIMATE_FIELD_SD, topics.ESTIMATE_VELOCITY)),
            20.0, proc)
        sent = _stream(h, proc, truth, np.random.default_rng(7), 120)
        assert len(h.estimates) >= 115
        assert spin_until(ex, lambda: all(set(h.estimates) <= set(v) for v in got.values()),
                          10.0, proc)
        ekf = make_estimator(GaussianField(), config)
        ekf.reset()
        last, want = None, {}
        for ns, z, pose in sent:
            if ns not in h.estimates:
                continue
            if last is not None:
                ekf.predict((ns - last) * 1e-9)
            ekf.update(z, pose.xy)
            last = ns
            want[ns] = (ekf.position, ekf.position_covariance)
            fe = ekf.field_estimate()
            f, sd, v = got['field'][ns], got['field_sd'][ns], got['velocity'][ns]
            assert f.header.frame_id == 'odom' and sd.header.frame_id == 'odom'
            assert (f.vector.x, f.vector.y, f.vector.z) == pytest.approx(
                (fe.amplitude, fe.sigma, fe.background), abs=1e-9)
            assert (sd.vector.x, sd.vector.y, sd.vector.z) == pytest.approx(
                (fe.amplitude_sd, fe.sigma_sd, fe.background_sd), abs=1e-9)
            shape, shape_sd = got['shape'][ns].vector, got['shape_sd'][ns].vector
            assert (shape.x, shape.y, shape.z) == pytest.approx(
                (*fe.anisotropy, fe.ellipse[2]), abs=1e-9)
            assert (shape_sd.x, shape_sd.y, shape_sd.z) == pytest.approx(
                (*fe.anisotropy_sd, 0.0), abs=1e-9)
            assert 0.0 < fe.anisotropy_sd[0] <= 0.5 + 1e-6
            assert (v.twist.twist.linear.x, v.twist.twist.linear.y) == (0.0, 0.0)
            assert list(v.twist.covariance) == [0.0] * 36
            # estimate/signal: the core's monitor counts; no motion bank, so z is NaN
            sig = got['signal'][ns].vector
            obs = ekf.observability()
            assert (sig.x, sig.y) == (obs.above_noise, obs.samples)
            assert math.isnan(sig.z) and ekf.stationary_probability() is None
        _assert_same_estimates(h.estimates, want)
        assert got['field'][last].vector.x > 15.0  # learning the stronger field
        assert h.wait_diag({'estimates': len(h.estimates)}, proc), h.diag
        assert h.diag['signal'] == 'ok' and h.diag.get('out_of_range') is None, h.diag
        assert float(h.diag['amplitude']) == pytest.approx(got['field'][last].vector.x,
                                                           rel=1e-4)
    assert proc.returncode == 0


def test_a_position_the_readings_refute_is_restarted_counted_and_warned(driver,  # noqa: F811
                                                                        ros_env, tmp_path):
    """
    ``estimator.position_reset_sigmas``: an estimate 400 m from an agent that reads a signal.

    The node restarts the filter from its prior at the agent as the core does (the same
    estimates, stamp by stamp), counts it on ``/diagnostics`` and as a ``reset_position``;
    a field parameter's reset is counted as ``reset_<name>``.
    """
    from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
    node, ex = driver
    h = Harness(node, ex)
    estimated = {f'estimator.{name}.mode': 'estimated'
                 for name in ('amplitude', 'sigma', 'background')}
    params = dict(PARAMS, **estimated, **{'estimator.initial_estimate': [300.0, 300.0],
                                          'estimator.initial_variance': 1.0,
                                          'estimator.position_reset_sigmas': 5.0})
    config = EstimatorConfig(initial_estimate=(300.0, 300.0), initial_variance=1.0,
                             position_reset_sigmas=5.0, field_model=FieldModelConfig(
                                 ParameterPrior('estimated', 12.0, 1.0),
                                 ParameterPrior('estimated', 14.0, 0.5),
                                 ParameterPrior('estimated', 0.0, 1.0)))
    n = 20
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        # first the sensor's floor (no signal), then the field on the circle about the source
        sent = []
        h.odom(ns_from_sec(0.0), _circle(0.0))
        for k in range(n):
            ta, tb = 0.1 * k, 0.1 * (k + 1)
            mid_ns = ns_from_sec(ta + 0.05)
            h.meas(mid_ns, 0.05)
            h.odom(ns_from_sec(tb), _circle(tb))
            assert h.wait_estimate(mid_ns, proc), h.diag
            sent.append((mid_ns, 0.05, interpolate(_circle(ta), _circle(tb), 0.5)))
        sent += _stream(h, proc, GaussianField(), np.random.default_rng(5), 60, t0=0.1 * n)
        assert len(h.estimates) >= 75
        ekf = make_estimator(GaussianField(), config)
        want = _replay_with(ekf, sent, h.estimates)
        _assert_same_estimates(h.estimates, want)
        assert ekf.position_resets >= 1
        final = estimate_from_msg(h.estimates[max(h.estimates)])[0]
        assert math.dist(final, SOURCE) < 70.0      # no longer 400 m out
        assert h.wait_diag({'position_resets': ekf.position_resets,
                            'reset_position': ekf.position_resets}, proc), h.diag
        assert int(h.diag['position_resets']) == ekf.position_resets, h.diag
        # a sensor fault no check stops (the range has no upper bound while A is
        # estimated): the amplitude leaves its plausible range and goes back to its prior
        t = 0.1 * (n + 60)
        h.meas(ns_from_sec(t + 0.05), 1e9)
        h.odom(ns_from_sec(t + 0.1), _circle(t + 0.1))
        assert h.wait_estimate(ns_from_sec(t + 0.05), proc), h.diag
        assert h.wait_diag({'reset_amplitude': 1, 'parameter_resets': 1}, proc), h.diag
        assert proc.poll() is None
    assert proc.returncode == 0


def test_estimator_publishes_its_state_for_readings_without_signal(driver, ros_env,  # noqa
                                                                   tmp_path):
    """
    Far out of signal range every reading is skipped as weak, and still publishes the state.

    The batch hands guidance the filter's state after every measurement; over DDS a robot
    that starts where the readings are noise must get that (the prior, predicted) too,
    or guidance would wait for an estimate instead of exploring (``on_no_signal``).
    """
    node, ex = driver
    h = Harness(node, ex)
    far = Pose2D(120.0, 120.0, 0.0)                # about 7 sigma from the prior mean
    config = EstimatorConfig(weak_signal_sigma=2.0)
    params = dict(PARAMS, **{'estimator.weak_signal_sigma': 2.0})
    n = 20
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert h.ready(proc)
        sent = []
        h.odom(ns_from_sec(0.0), far)
        for k in range(n):
            mid_ns = ns_from_sec(0.1 * k + 0.05)
            h.meas(mid_ns, 0.05)                   # noise only: < 2 sd (0.2) above 0
            h.odom(ns_from_sec(0.1 * (k + 1)), far)
            assert h.wait_estimate(mid_ns, proc), h.diag
            sent.append((mid_ns, 0.05, far))
        assert len(h.estimates) == n
        want = _replay(sent, h.estimates, GaussianField(), config)
        _assert_same_estimates(h.estimates, want)
        first, last = (estimate_from_msg(h.estimates[ns]) for ns in (min(want), max(want)))
        for xy, _ in (first, last):   # readings without signal leave the position alone
            assert tuple(xy) == pytest.approx(config.initial_estimate, abs=1e-12)
        assert np.trace(last[1]) > np.trace(first[1])   # predicted: the prior widens
        assert h.wait_diag({'weak_signal': n, 'estimates': n}, proc), h.diag
        assert h.diag.get('gated') is None, h.diag
    assert proc.returncode == 0


def test_a_backlog_of_odometry_is_taken_only_up_to_each_measurement(ros_context):
    """
    Queues backlogged far beyond the pose buffer: every measurement is still paired.

    A starved estimator (the graph at 20x real time) finds seconds of odometry and of
    measurements waiting.  Each measurement takes the odometry up to its own stamp; taking
    the whole backlog at the first one pushed the poses of the measurements behind it out
    of the 400-sample buffer, and they were dropped as unpaired.
    """
    ctx = ros_context
    n_odom = 1200  # 60 s of odometry at 20 Hz: three buffers' worth
    depth = n_odom + 100
    overrides = {'estimator.max_stamp_skew': 0.0,
                 **sensor_reliable_overrides('', {topics.ODOM: depth,
                                                  topics.MEASUREMENT: depth})}
    est = EstimatorNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    d = rclpy.create_node('estimator_backlog_driver', context=ctx)
    deep = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    odom_pub = d.create_publisher(Odometry, topics.ODOM, deep)
    meas_pub = d.create_publisher(Temperature, topics.MEASUREMENT, deep)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(d)
    try:
        assert spin_until(ex, lambda: odom_pub.get_subscription_count() > 0
                          and meas_pub.get_subscription_count() > 0, 20.0)
        field, rng = GaussianField(12.0, 14.0, 0.01), np.random.default_rng(7)
        sent = []
        for k in range(n_odom):  # all of it before the estimator handles any
            t = 0.05 * k
            odom_pub.publish(odometry_msg(stamp_from_ns(ns_from_sec(t)), _circle(t), 2.0,
                                          0.25, 'odom', 'base_link'))
            if k % 2 == 1:  # a measurement every 0.1 s, midway between two samples
                tm = t + 0.025
                mid = interpolate(_circle(t), _circle(t + 0.05), 0.5)
                meas_pub.publish(temperature_msg(stamp_from_ns(ns_from_sec(tm)),
                                                 field.sample(mid.xy, SOURCE, rng), 0.01,
                                                 'base_link'))
                sent.append(tm)
        assert odom_pub.wait_for_all_acked() and meas_pub.wait_for_all_acked()
        ex.add_node(est)
        handled = lambda: est._counts['estimates'] + sum(est._reject.counts.values())  # noqa
        # the last measurement waits for odometry past its stamp (pair_timeout): not fused
        assert spin_until(ex, lambda: handled() >= len(sent) - 1, 60.0)
        assert dict(est._reject.counts) == {}
        assert est._counts['estimates'] == len(sent) - 1
        assert est._counts['interpolated'] == len(sent) - 1
    finally:
        ex.shutdown()
        est.destroy_node()
        d.destroy_node()
