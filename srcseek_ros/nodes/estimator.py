"""
``estimator``: the source-position filter (``estimator.filter``: EKF, UKF or particle filter).

The filter is the core's (:func:`srcseek_ros.core.estimators.make_estimator`), as in the
batch simulator.

Odometry goes into a :class:`PoseBuffer`; each ``measurement`` is paired with the agent
pose *at the measurement's stamp* (interpolated between the neighbouring odometry
samples), the filter predicts by the stamp difference to the previous fused measurement
and then updates, exactly as the batch loop does.  Every fused measurement - accepted,
skipped as weak or gated - publishes the filter's state after it (what the batch hands
guidance after every measurement; out of signal range that is the prior, predicted, which
guidance explores from), all stamped with the measurement's stamp: ``estimate``
(PoseWithCovarianceStamped), the field parameters ``estimate/field`` and their standard
deviations ``estimate/field_sd`` (Vector3Stamped: x = amplitude, y = sigma, z =
background; sd 0 for a known parameter), the spread's shape
``estimate/field_shape`` and its sds ``estimate/field_shape_sd`` (x, y = anisotropy e1,
e2; z = the major axis' orientation; zeros while ``estimator.anisotropy`` is known), the
source velocity ``estimate/velocity``
(TwistWithCovarianceStamped; zero for a random-walk model), ``estimate/signal``
(Vector3Stamped: x = readings above the noise in the monitor's window, y = readings in
it, z = the motion bank's stationary probability or NaN;
:func:`srcseek_ros.core.signal_monitor.to_vector`), so guidance's ``on_no_signal`` and
``stop_rule: auto`` act over DDS as in the batch, and, at most every
``estimator.marker_period``, ``estimate/markers``.

Field model and signal.  With ``estimator.<amplitude|sigma|background>.mode: estimated``
the range check follows the current field estimate (no upper bound while the amplitude
is estimated, :func:`srcseek_ros.core.pairing.plausible_range`).  A parameter estimate
that leaves its plausible range is reset to its prior by the core, and counted and
warned here (``reset_amplitude``, ``reset_sigma``, ``reset_background``), and so is a
position estimate farther from the agent than the readings' signal allows, restarted from
the prior at the agent (``reset_position``, ``estimator.position_reset_sigmas``,
:mod:`srcseek_ros.core.position_check`).  The diagnostics carry ``signal`` (none / weak /
ok, the core's ``signal_state()``) and, with ``signal`` none, level WARN and the message
"no signal above noise".

Pairing (:class:`srcseek_ros.core.pairing.Pairing`, shared with ``reestimate``).  A
measurement newer than the newest odometry waits in a small FIFO until odometry passes
its stamp.  It stops waiting when a message ``estimator.pair_timeout`` newer (in stamp
time, measurement or odometry) has arrived, or when the queue holds more than
``estimator.pending_depth``; it is then paired by extrapolating the last odometry motion
at most ``estimator.max_extrapolation`` seconds, or dropped as unpaired.  A measurement
older than the whole buffer is dropped too.

Rejections (each counted, warned at most every 2 s per reason, reported on
``/diagnostics``): non-finite value (``non_finite``), a value the field model cannot
produce (``out_of_range``: outside ``[mu_v - k sd, A + mu_v + k sd]``, k =
``estimator.range_sigma``), bad variance, a stamp further than
``estimator.max_stamp_skew`` from the node clock (``stamp_in_future`` /
``stamp_too_old``, measurements and odometry), a stamp not newer than the previous
measurement (``duplicate_stamp``, ``out_of_order``), unpairable (``unpaired``), bad or
out-of-order odometry, innovations outside the core's gate (``gated``, ``estimator.gate_sigma``)
and samples skipped as uninformative (``weak_signal``, ``estimator.weak_signal_sigma``).

Variance.  By default the filter uses the configured ``field.noise_variance`` (the
paper's known R), and a message variance is only checked for sanity (finite, >= 0; 0 is
"unknown" in sensor_msgs).  With ``estimator.use_message_variance`` each update uses the
message's own variance instead, which must then be > 0 - the choice for a real sensor
driver that reports its noise per sample.
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, \
    Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from srcseek_ros.core import pairing
from srcseek_ros.core import pose_buffer as pb
from srcseek_ros.core import signal_monitor
from srcseek_ros.core.estimators import make_estimator, reset_counts
from srcseek_ros.core.interfaces import SENSOR_TYPE
from srcseek_ros.core.params import PARAMS as CORE_SCHEMA, ParamSpec
from srcseek_ros.core.scenario import estimator_config_from, field_from
from srcseek_ros.core.shape_selection import ShapeSelection
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import (run_node, StartupError, subscribe_sensor, take_delivered,
                                       ValidatedParams)
from srcseek_ros.nodes._conversions import (color, covariance_ellipse, diagnostic_array,
                                            estimate_msg, field_msgs, field_shape_msgs,
                                            marker, ns_from_sec,
                                            ns_from_stamp, pose2d_from_odometry, Rejections,
                                            scalar_value, sensor_class, sensor_from_key,
                                            stamp_from_ns, velocity_msg)
from srcseek_ros.nodes.readiness import MatchReport

NODE_NAME = 'estimator'
# Every field and estimator parameter of the core schema (new core options arrive by themselves).
CORE_PARAMS = tuple(n for n in CORE_SCHEMA if n.startswith(('field.', 'estimator.')))
PARAMS = (
    ParamSpec('estimator.use_message_variance', False,
              'Use the variance of each measurement as R (must be > 0) instead of the '
              'configured field.noise_variance.'),
    *pairing.PARAMS,
    ParamSpec('estimator.max_stamp_skew', 10.0,
              'Largest distance (s) of a measurement or odometry stamp from the node clock, '
              'into the future or the past; 0 = no bound (not checked before the clock '
              'runs).', minimum=0.0, maximum=1e9),
    ParamSpec('estimator.range_sigma', 20.0,
              'Reject a measurement outside [mu_v + b - k sd, A + b + mu_v + k sd] of the '
              'current field estimate (k = this, sd = sqrt(field.noise_variance + sd_b^2); '
              'no upper bound while A is estimated); 0 = no bound.',
              minimum=0.0, maximum=1e9),
    ParamSpec('estimator.marker_period', 0.5,
              'Least stamp time (s) between estimate/markers; 0 = with every estimate.',
              minimum=0.0, maximum=3600.0),
    ParamSpec('estimator.marker_sigma', 2.0,
              'Size of the covariance ellipse marker in standard deviations.',
              minimum=0.1, maximum=10.0),
    ParamSpec('estimator.diagnostics_period', 1.0,
              'Wall seconds between /diagnostics reports; 0 = none.',
              minimum=0.0, maximum=3600.0),
    SENSOR_TYPE,
)
LIVE = ('estimator.use_message_variance', 'estimator.pair_timeout',
        'estimator.max_extrapolation', 'estimator.pending_depth', 'estimator.marker_period',
        'estimator.marker_sigma', 'estimator.diagnostics_period', 'estimator.max_stamp_skew',
        'estimator.range_sigma')


@dataclass(frozen=True)
class _Pending:
    ns: int
    z: float
    variance: float


# Sensor streams subscribed through subscribe_sensor (qos_overrides parameters).
SENSOR_INPUTS = (topics.ODOM, topics.MEASUREMENT)


class EstimatorNode(Node):
    """EKF node: odom and measurement in, estimate and markers out."""

    def __init__(self, **kwargs):
        """Build the core estimator and the pose buffer, subscribe; ``kwargs`` go to ``Node``."""
        super().__init__(NODE_NAME, **kwargs)
        self._p = ValidatedParams(self, CORE_PARAMS, extra=PARAMS, on_change=self._on_change)
        p = self._p.values
        try:
            self._field = field_from(p)
            self._ekf = make_estimator(self._field, estimator_config_from(p))
        except ValueError as e:
            raise StartupError(str(e)) from None
        self._pairing = pairing.Pairing.from_params(p)
        self._poses = self._pairing.poses
        self._reject = Rejections(self.get_logger())
        self._frame = topics.ODOM_FRAME
        self._counts: Dict[str, int] = {}
        self.reset()
        self._est_pub = self.create_publisher(PoseWithCovarianceStamped, topics.ESTIMATE,
                                              qos.STREAM)
        self._field_pub = self.create_publisher(Vector3Stamped, topics.ESTIMATE_FIELD,
                                                qos.STREAM)
        self._field_sd_pub = self.create_publisher(Vector3Stamped, topics.ESTIMATE_FIELD_SD,
                                                   qos.STREAM)
        self._shape_pub = self.create_publisher(Vector3Stamped, topics.ESTIMATE_FIELD_SHAPE,
                                                qos.STREAM)
        self._shape_sd_pub = self.create_publisher(
            Vector3Stamped, topics.ESTIMATE_FIELD_SHAPE_SD, qos.STREAM)
        self._velocity_pub = self.create_publisher(TwistWithCovarianceStamped,
                                                   topics.ESTIMATE_VELOCITY, qos.STREAM)
        self._signal_pub = self.create_publisher(Vector3Stamped, topics.ESTIMATE_SIGNAL,
                                                 qos.STREAM)
        self._marker_pub = self.create_publisher(MarkerArray, topics.ESTIMATE_MARKERS,
                                                 qos.LATCHED)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._odom_sub = subscribe_sensor(self, Odometry, topics.ODOM, self._on_odom)
        self._sensor = sensor_from_key(p['sensor.type'])
        subscribe_sensor(self, sensor_class(self._sensor), topics.MEASUREMENT,
                         self._on_measurement)
        self._matched = MatchReport(self)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_timer = None
        self._make_diag_timer()
        cfg = self._ekf.config
        self.get_logger().info(
            f'{cfg.filter_type} filter, {cfg.model} model, measurement as '
            f'{self._sensor.type_name}, from '
            f'{tuple(cfg.initial_estimate)}, P0={cfg.initial_variance} I; R from '
            + ('each message' if p['estimator.use_message_variance']
               else f'field.noise_variance={self._field.noise_variance}'))

    # -- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Return the filter to its prior and forget odometry, queue and stamps."""
        self._ekf.reset()
        self._pairing.clear()
        self._last_meas_ns: Optional[int] = None
        self._last_fused_ns: Optional[int] = None
        self._last_marker_ns: Optional[int] = None
        self._counts.update(odom=0, measurements=0, estimates=0, interpolated=0,
                            exact=0, extrapolated=0, weak_signal=0)
        self._resets_seen = dict(self._ekf.parameter_resets)
        self._position_resets_seen = self._ekf.position_resets
        self._reject.counts.clear()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self.reset()
        self.get_logger().info('reset to the prior')
        response.success = True
        response.message = 'estimator reset to the prior'
        return response

    def _on_change(self, changed: Dict[str, object]) -> Optional[str]:
        fixed = sorted(set(changed) - set(LIVE))
        if fixed:
            return f'{", ".join(fixed)} read at start-up only; restart the node to change'
        self._p.values.update(changed)
        self._pairing.configure(changed.get('estimator.pair_timeout'),
                                changed.get('estimator.max_extrapolation'),
                                changed.get('estimator.pending_depth'))
        if 'estimator.diagnostics_period' in changed:
            self._make_diag_timer()
        return None

    # -- inputs --------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry, drain: bool = True) -> None:
        try:
            pose = pose2d_from_odometry(msg)
        except ValueError as e:
            self._reject('bad_odometry', f'odom rejected: {e}')
            return
        ns = ns_from_stamp(msg.header.stamp)
        if not self._stamp_ok(ns, 'odom'):
            return
        result = self._pairing.add_odometry(ns, pose)
        if result == pb.OUT_OF_ORDER:
            self._reject('odom_out_of_order', f'odom rejected: stamp {ns * 1e-9:.3f} s is '
                         f'older than the newest {self._poses.newest_time:.3f} s')
            return
        if msg.header.frame_id:
            self._frame = msg.header.frame_id
        self._counts['odom'] += 1
        if drain:
            self._drain()

    def _take_delivered_odometry(self, until_ns: int, limit: int = 10000) -> None:
        """
        Handle the odometry already delivered but not yet taken, up to a measurement's stamp.

        The executor takes one message per ready subscription per round, and a
        measurement covers two odometry periods: with both queues backlogged (a starved
        process) the measurements would run ahead of odometry in handling order, and the
        stamp-time pair_timeout would drop them as unpaired although their odometry is
        waiting in the queue.  Taking that odometry first pairs them exactly.  It stops at
        the first sample at or after ``until_ns`` (the one the measurement interpolates
        to): taking the whole backlog would push the poses of the measurements still queued
        behind this one out of the pose buffer, and they would be dropped as unpaired.
        """
        newest = self._poses.newest_time  # seconds, as the buffer stores ns / NS_PER_S
        if newest is not None and newest >= until_ns / pairing.NS_PER_S:
            return
        for msg, _ in take_delivered(self._odom_sub, limit):
            self._on_odom(msg, drain=False)
            if ns_from_stamp(msg.header.stamp) >= until_ns:
                return

    def _on_measurement(self, msg) -> None:
        ns = ns_from_stamp(msg.header.stamp)
        self._take_delivered_odometry(ns)
        z, var = scalar_value(self._sensor, msg)
        t = ns * 1e-9
        if not math.isfinite(z):
            self._reject('non_finite', f'measurement at {t:.3f} s rejected: value {z}')
            return
        lo, hi = pairing.plausible_range(self._field, self._p['estimator.range_sigma'],
                                         self._ekf.field_estimate())
        if not lo <= z <= hi:
            self._reject('out_of_range', f'measurement at {t:.3f} s rejected: value {z:.6g} '
                         f'outside [{lo:.6g}, {hi:.6g}] of the field estimate '
                         '(estimator.range_sigma)')
            return
        use_var = self._p['estimator.use_message_variance']
        if not math.isfinite(var) or var < 0.0 or (use_var and var <= 0.0):
            self._reject('bad_variance', f'measurement at {t:.3f} s rejected: variance {var}'
                         + (' (must be > 0 with estimator.use_message_variance)'
                            if use_var else ''))
            return
        if not self._stamp_ok(ns, 'measurement'):
            return
        last = self._last_meas_ns
        if last is not None and ns <= last:
            reason = 'duplicate_stamp' if ns == last else 'out_of_order'
            self._reject(reason, f'measurement at {t:.3f} s rejected: not newer than the '
                         f'previous one at {last * 1e-9:.3f} s')
            return
        self._last_meas_ns = ns
        self._counts['measurements'] += 1
        self._pairing.add_measurement(ns, _Pending(ns, z, var))
        self._drain()

    def _stamp_ok(self, ns: int, what: str) -> bool:
        """Check a stamp against the node clock (``estimator.max_stamp_skew``)."""
        bound = self._p['estimator.max_stamp_skew']
        now = self.get_clock().now().nanoseconds
        if bound <= 0.0 or now <= 0:
            return True
        skew = (ns - now) * 1e-9
        if abs(skew) <= bound:
            return True
        reason = 'stamp_in_future' if skew > 0 else 'stamp_too_old'
        self._reject(reason, f'{what} stamped {ns * 1e-9:.3f} s rejected: {abs(skew):.3f} s '
                     f'{"ahead of" if skew > 0 else "behind"} the node clock '
                     f'({now * 1e-9:.3f} s; estimator.max_stamp_skew {bound} s)')
        return False

    # -- pairing and fusion --------------------------------------------------------------
    def _drain(self) -> None:
        """Fuse waiting measurements, oldest first, as far as odometry allows."""
        for out in self._pairing.drain():
            if out.paired:
                self._fuse(out.item, out.pose, out.status)
            else:
                self._reject('unpaired', f'measurement at {out.ns * 1e-9:.3f} s dropped: '
                             f'{out.detail}')

    def _fuse(self, m: _Pending, pose: Pose2D, how: str) -> None:
        self._counts[how] += 1
        ekf = self._ekf
        if self._last_fused_ns is not None:
            ekf.predict((m.ns - self._last_fused_ns) * 1e-9)
        self._last_fused_ns = m.ns
        r = m.variance if self._p['estimator.use_message_variance'] else None
        try:
            result = self._update(m.z, pose.xy, r)
        except ValueError as e:
            self._reject('ekf_error', f'measurement at {m.ns * 1e-9:.3f} s not fused: {e}')
            return
        self._report_parameter_resets(m.ns)
        if not result.accepted and result.uninformative:
            self._counts['weak_signal'] += 1
        elif not result.accepted:
            self._reject('gated', f'measurement at {m.ns * 1e-9:.3f} s outside the '
                         f'innovation gate (NIS {result.nis:.1f})')
        # Published whether or not the update was accepted: the batch hands guidance the
        # filter's state after every measurement, and a robot out of signal range must
        # still get the (predicted) estimate to explore from instead of waiting for one.
        self._counts['estimates'] += 1
        stamp = stamp_from_ns(m.ns)
        position = ekf.position
        cov = ekf.position_covariance
        self._est_pub.publish(estimate_msg(stamp, position, cov, self._frame))
        # estimate first (the measurement -> estimate hop); guidance takes the newest
        # signal whenever it comes, so the order of the topics does not matter to it
        self._publish_signal(m.ns)
        fe = ekf.field_estimate()
        field, field_sd = field_msgs(stamp, fe, self._frame)
        self._field_pub.publish(field)
        self._field_sd_pub.publish(field_sd)
        shape, shape_sd = field_shape_msgs(stamp, fe, self._frame)
        self._shape_pub.publish(shape)
        self._shape_sd_pub.publish(shape_sd)
        self._velocity_pub.publish(velocity_msg(stamp, ekf.velocity(),
                                                ekf.velocity_covariance(), self._frame))
        period = ns_from_sec(self._p['estimator.marker_period'])
        if self._last_marker_ns is None or m.ns - self._last_marker_ns >= period:
            self._last_marker_ns = m.ns
            self._marker_pub.publish(self._markers(stamp, position, cov))

    def _publish_signal(self, ns: int) -> None:
        """Publish ``estimate/signal`` for the measurement stamped ``ns``."""
        x, y, z = signal_monitor.to_vector(self._ekf.observability(),
                                           self._ekf.stationary_probability())
        msg = Vector3Stamped()
        msg.header.stamp = stamp_from_ns(ns)
        msg.header.frame_id = self._frame
        msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
        self._signal_pub.publish(msg)

    def _report_parameter_resets(self, ns: int) -> None:
        """Warn and count each field parameter (and position) the core reset to its prior."""
        now = dict(self._ekf.parameter_resets)
        for name, count in now.items():
            for _ in range(count - self._resets_seen.get(name, 0)):
                self._reject(f'reset_{name}', f'{name} estimate left its plausible range at '
                             f'{ns * 1e-9:.3f} s: reset to its prior')
        self._resets_seen = now
        position = self._ekf.position_resets
        for _ in range(position - self._position_resets_seen):
            self._reject('reset_position', f'position estimate farther from the agent than '
                         f'the readings allow at {ns * 1e-9:.3f} s: restarted from the prior '
                         'at the agent (estimator.position_reset_sigmas)')
        self._position_resets_seen = position

    def _update(self, z: float, xy, variance: Optional[float]):
        """Core update, with this measurement's variance as R when one is given."""
        ekf = self._ekf
        if variance is None or variance == ekf.field.noise_variance:
            return ekf.update(z, xy)
        return ekf.update(z, xy, variance=variance)

    def _markers(self, stamp, position, cov) -> MarkerArray:
        frame = self._frame
        out = [
            marker(stamp, frame, 'estimate', 0, Marker.SPHERE, color(1.0, 0.5, 0.0),
                   (0.6, 0.6, 0.6), position=position),
            marker(stamp, frame, 'estimate', 1, Marker.LINE_STRIP, color(1.0, 0.5, 0.0, 0.8),
                   (0.05, 0.0, 0.0), points=covariance_ellipse(
                       position, cov, self._p['estimator.marker_sigma'])),
        ]
        velocity = self._ekf.velocity()
        if self._ekf.config.model != 'random_walk':
            tip = position + velocity * 10.0
            out.append(marker(stamp, frame, 'estimate', 2, Marker.ARROW,
                              color(1.0, 0.5, 0.0), (0.08, 0.2, 0.2),
                              points=[position, tip]))
        return MarkerArray(markers=out)

    # -- diagnostics ---------------------------------------------------------------------
    def _make_diag_timer(self) -> None:
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = None
        period = self._p['estimator.diagnostics_period']
        if period > 0.0:
            self._diag_timer = self.create_timer(
                period, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _publish_diagnostics(self) -> None:
        ekf = self._ekf
        signal = ekf.signal_state()
        level, message = DiagnosticStatus.OK, 'estimating'
        if self._counts['estimates'] == 0:
            level, message = DiagnosticStatus.WARN, 'no estimate yet'
        elif signal == 'none':
            # Readings are noise: nothing about the source is observable (guidance acts on
            # the core's signal_state(); this says so to the operator).
            level, message = DiagnosticStatus.WARN, 'no signal above noise'
        x, y = ekf.position
        fe = ekf.field_estimate()
        values = {**self._counts, **self._reject.counts, 'pending': len(self._pairing),
                  'pose_buffer': len(self._poses), 'x': f'{x:.4f}', 'y': f'{y:.4f}',
                  'trace_p': f'{ekf.trace_position_covariance():.6g}',
                  'filter': ekf.config.filter_type, 'model': ekf.config.model,
                  'signal': signal, 'amplitude': f'{fe.amplitude:.6g}',
                  'sigma': f'{fe.sigma:.6g}', 'background': f'{fe.background:.6g}',
                  **reset_counts(ekf)}
        p_stationary = ekf.stationary_probability()
        if p_stationary is not None:
            values['stationary_probability'] = f'{p_stationary:.4f}'
        if isinstance(ekf, ShapeSelection):   # estimator.anisotropy.mode: selected
            values['shape_model'] = ekf.shape_model
            values['shape_log_likelihood_ratio'] = f'{ekf.log_likelihood_ratio:.3f}'
            values['shape_selections'] = ekf.selections
            values['shape_gate_blocks'] = ekf.gate_blocks
        if self._ekf.config.filter_type == 'particle':
            # A cloud that keeps collapsing (resampled on most updates, effective size far
            # below the count) needs more particles or more process noise.
            values['resamples'] = self._ekf.resamples
            values['effective_sample_size'] = f'{self._ekf.effective_sample_size:.1f}'
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: estimator',
            self._frame, level, message, values))


def main(argv=None) -> int:
    """Run the estimator node until interrupted."""
    return run_node(EstimatorNode, argv)
