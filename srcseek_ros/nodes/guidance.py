"""
The ``guidance`` node: a guidance method (``guidance.method``) driving ``cmd_vel``.

A thin wrapper over the method :func:`~srcseek_ros.core.methods.make_method` builds (the
paper's :class:`~srcseek_ros.core.guidance.LoopSwitchingGuidance` by default, or a peer
seeker: ``mts``, ``gdts``, ``esc``, ``fim_gradient``), driven the
way the batch simulator drives it (``core/closed_loop.py``): every control tick calls
``step(t, pose, dt)`` with the latest odometry pose, each measurement is passed to
``observe(z, stamp)`` and each estimate to ``set_estimate(position, tr P, ...)`` together with the
latest field estimate (``estimate/field`` and ``estimate/field_sd``: the believed field's
spread sets the scale of the scale-free settings, and amplitude and background the
measurement range check) and source velocity (``estimate/velocity``: stop rule ``auto``).
Without them (an estimator that publishes neither) guidance works as before.

Ticks (``guidance.tick_source``).  ``odometry`` (the default of ``sim``): the first
odometry message stamped in each new control period (``guidance.control_period`` on the
odometry stamps' grid, ``floor(stamp / period)``) runs the tick at its stamp with its
pose.  Each odometry callback takes the subscription's whole queue, in stamp order, so a
node that lags its odometry still ticks every period odometry reached (one executor round
per message lost 19-33 % of the odometry to queue overflow at 10x, docs/SOAK.md), and
the pose is exact at the tick.  A period with no odometry at all (odometry slower than
the control period, or lost) is counted in ``merged_ticks`` on ``/diagnostics``; the core
still steps through it on the pose carried forward along the commands sent
(``missed_steps``), so a switching point due in it is placed where the robot reached it
rather than a period late, but no command goes out for a period already over.  A
watchdog timer on the node clock still runs the tick when odometry goes stale or time
jumps back, so every safety stop below holds without odometry.  ``timer`` (the node's
default): a node-clock timer every control period (sim time under ``use_sim_time``; ticks
merge when the node lags the clock); odometry lags that tick by up to one odometry period
plus transport, so the pose handed to the core is the latest odometry pose carried
forward to the tick time along the commands this node has sent since (exact unicycle
arcs; ``guidance.extrapolate_pose``), which keeps the geometric switching of the core
exact to within the plant's own delay.  An odometry stamp of exactly 0 on the wall clock
is a driver that does not stamp and reads as "now"; on sim time (``use_sim_time``) it is the
start of time, e.g. the simulated plant's start pose, and ticks period 0.

Safety (``docs/SAFETY.md``): ``agent.speed`` / ``agent.turn_rate`` must be within
``guidance.max_speed`` / ``guidance.max_turn_rate`` (checked at start, and every command is
clamped to them); a zero Twist is sent when odometry goes stale (``guidance.pose_timeout``),
on convergence and on shutdown.  Commands go out as Twist or, with ``cmd_vel.type:
twist_stamped``, as TwistStamped stamped with the control tick's time in
``cmd_vel.frame_id`` (every zero command too); measurements are read as ``sensor.type``
says (``core/interfaces.py``).  No measurement for ``guidance.measurement_timeout``: state
``holding``, and by ``guidance.on_measurement_timeout`` either stop (zero Twist; the loop
resumes where it stopped) or circle in place on the current turn (bounded excursion: a
circle of radius u/omega; a new initial loop starts when measurements return).  No
estimate for ``guidance.estimate_timeout`` while measurements arrive (the estimator died
or restarted): state ``waiting``, zero Twist, until a fresh estimate arrives; then the loop
resumes.  Bad input (non-finite values, a bad quaternion, out-of-order odometry, a
measurement outside the field model's range or not newer than the last, stamps further
than ``guidance.max_stamp_skew`` from the node clock) is rejected, counted per reason,
warned at most every 2 s per reason and reported on ``/diagnostics``, never fatal.

Methods without an estimate (``mts``, ``gdts``, ``esc``) do not wait for one and have no
estimate timeout; switching-point topics are published only by methods with switching
points (``switched_turn``, ``mts``, ``gdts``; ``guidance/lambda`` by ``switched_turn``).

Run-time ``set_parameters`` of the switched-turn strategy settings (``guidance.strategy``,
``lambda_mode``, ``lambda_c``, ``switching``, ``min_turn_deg``, ``zigzag_angle_deg``,
``stop_rule``, ``stop_patience`` and the scale-free ones of ``STRATEGY_FIELDS``) are
validated and take effect at the next switching point: the loop in progress keeps its
planned turn; nothing else of the state is lost.
"""

from dataclasses import replace
import math
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (Point, PoseStamped, PoseWithCovarianceStamped, Quaternion,
                               TwistWithCovarianceStamped, Vector3Stamped)
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import ColorRGBA, Float64, String
from visualization_msgs.msg import Marker, MarkerArray

from srcseek_ros.core import signal_monitor
from srcseek_ros.core.guidance import FieldParameters, measurement_range, SwitchEvent
from srcseek_ros.core.interfaces import CMD_VEL_FRAME, CMD_VEL_TYPE, SENSOR_TYPE
from srcseek_ros.core.methods import has_switching_points, make_method, uses_estimate
from srcseek_ros.core.params import PARAMS, ParamSpec
from srcseek_ros.core.scenario import field_from, guidance_from, peers_from
from srcseek_ros.core.stamped import StampedHistory
from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import (run_node, StartupError, subscribe_sensor,
                                       take_delivered, ValidatedParams)
from srcseek_ros.nodes._conversions import (cmd_vel_class, command_msg, ns_from_stamp,
                                            quaternion_to_yaw, Rejections, scalar_value,
                                            sec_from_stamp, sensor_class, sensor_from_key,
                                            stamp_from_sec, yaw_to_quaternion)
from srcseek_ros.nodes.readiness import MatchReport
from srcseek_ros.nodes.timer_periods import TimerPeriods

WAITING = 'waiting'
HOLDING = 'holding'
NODE_NAME = 'guidance'

# Every guidance.* and field.* name of the core schema (so options the core gains are
# declared too), and the agent's loop speed, turn rate and initial turn.
CORE_PARAMS = tuple(n for n in PARAMS if n.startswith(
    ('guidance.', 'field.', 'mts.', 'gdts.', 'esc.', 'fim_gradient.'))) + (
    'agent.speed', 'agent.turn_rate', 'agent.initial_turn')

NODE_PARAMS = (
    ParamSpec('guidance.max_speed', 1.0,
              'Safety limit on |linear.x| (m/s); agent.speed above it refuses to start.',
              minimum=1e-3, maximum=100.0),
    ParamSpec('guidance.max_turn_rate', 1.0,
              'Safety limit on |angular.z| (rad/s); agent.turn_rate above it refuses to start.',
              minimum=1e-3, maximum=100.0),
    ParamSpec('guidance.stop_on_converged', True,
              'When the stopping rule fires: true = hold still (zero Twist every tick); '
              'false = start a new initial loop where the agent is and keep seeking.'),
    ParamSpec('guidance.pose_timeout', 1.0,
              'Odometry older than this (s, node clock) is stale: command zero until fresh.',
              minimum=1e-3, maximum=1e6),
    ParamSpec('guidance.extrapolate_pose', True,
              'Carry the latest odometry pose forward to the tick time along the commands '
              'sent since (true), or use it as it is (false).'),
    ParamSpec('guidance.marker_history', 200,
              'Switching points (and direction arrows) kept in guidance/markers.',
              minimum=1, maximum=100000),
    ParamSpec('guidance.frame_id', '',
              'Frame of switching points and markers; empty = the odometry header frame.'),
    ParamSpec('guidance.measurement_timeout', 2.0,
              'No measurement for this long (s, node clock): state holding, see '
              'guidance.on_measurement_timeout; 0 = never.', minimum=0.0, maximum=1e6),
    ParamSpec('guidance.on_measurement_timeout', 'stop',
              'While holding: stop = zero Twist (the loop resumes where it stopped); '
              'circle = keep turning on the current loop in place (radius u/omega), a new '
              'initial loop when measurements return.', choices=('stop', 'circle')),
    ParamSpec('guidance.estimate_timeout', 2.0,
              'No estimate for this long (s, node clock) while measurements arrive: state '
              'waiting, zero Twist, until a fresh estimate; 0 = never.',
              minimum=0.0, maximum=1e6),
    ParamSpec('guidance.max_stamp_skew', 10.0,
              'Largest distance (s) of an input stamp from the node clock, ahead or '
              'behind; 0 = no bound (not checked before the clock runs).',
              minimum=0.0, maximum=1e9),
    ParamSpec('guidance.tick_source', 'timer',
              'What runs a control tick: timer = a node-clock timer every '
              'guidance.control_period (ticks merge when the node lags the clock); odometry '
              '= the first odometry message stamped in each control period (one command per '
              'period that odometry reaches, however late; a watchdog still stops the robot '
              'when odometry goes stale; sim default, see the README).',
              choices=('timer', 'odometry')),
    ParamSpec('guidance.range_sigma', 20.0,
              'Reject a measurement outside [mu_v - k sd, A + mu_v + k sd] of the field '
              'model (k = this; A and the background from estimate/field once one arrives, '
              'widened by 3 of their sd); 0 = no bound.', minimum=0.0, maximum=1e9),
    SENSOR_TYPE, CMD_VEL_TYPE, CMD_VEL_FRAME,
)

# Changes of these take effect at the next switching point (core config field names).
STRATEGY_FIELDS = {
    'guidance.strategy': 'strategy', 'guidance.lambda_mode': 'lambda_mode',
    'guidance.lambda_c': 'lambda_c', 'guidance.switching': 'switching',
    'guidance.min_turn_deg': 'min_turn_deg', 'guidance.zigzag_angle_deg': 'zigzag_angle_deg',
    'guidance.stop_rule': 'stop_rule', 'guidance.stop_patience': 'stop_patience',
    'guidance.info_direction': 'info_direction', 'guidance.scale': 'scale',
    'guidance.zigzag_width': 'zigzag_width', 'guidance.zigzag_min_deg': 'zigzag_min_deg',
    'guidance.zigzag_c': 'zigzag_c', 'guidance.zigzag_bearing_deg': 'zigzag_bearing_deg',
    'guidance.zigzag_floor': 'zigzag_floor', 'guidance.on_no_signal': 'on_no_signal',
    'guidance.stationary_probability': 'stationary_probability',
    'guidance.stationary_speed': 'stationary_speed',
    'guidance.stationary_chi2': 'stationary_chi2', 'guidance.stop_radius': 'stop_radius',
}
# Node settings that may change at any time.
LIVE_PARAMS = ('guidance.stop_on_converged', 'guidance.pose_timeout',
               'guidance.extrapolate_pose', 'guidance.marker_history', 'guidance.frame_id',
               'guidance.measurement_timeout', 'guidance.on_measurement_timeout',
               'guidance.estimate_timeout', 'guidance.max_stamp_skew', 'guidance.range_sigma')

_QUAT_TOLERANCE = 0.1   # |q| outside [0.9, 1.1] is not a rotation: reject
_HISTORY_S = 5.0        # commands kept beyond pose_timeout, for pose extrapolation
# The estimate's secondary topics, kept by stamp (estimate/field, its sd, the shape and its
# sd, estimate/velocity); a few per topic, as one may arrive a few estimates late.
SECONDARIES = ('field', 'field_sd', 'shape', 'shape_sd', 'velocity')
SECONDARY_DEPTH = 8


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> Optional[float]:
    """Yaw (rad) of a quaternion, or None if it is not (close to) a unit quaternion."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or abs(n - 1.0) > _QUAT_TOLERANCE:
        return None
    return quaternion_to_yaw(Quaternion(x=x, y=y, z=z, w=w))


class CommandHistory:
    """The commands sent, so a stamped pose can be carried forward to a later time."""

    def __init__(self):
        """Start with no commands."""
        self._cmds: List[Tuple[float, float, float]] = []

    def clear(self) -> None:
        """Forget every command (e.g. after a time jump)."""
        self._cmds.clear()

    def add(self, t: float, v: float, omega: float, keep_s: float) -> None:
        """Record that ``(v, omega)`` was commanded from time ``t`` on."""
        if self._cmds and t < self._cmds[-1][0]:
            self._cmds.clear()
        self._cmds.append((t, v, omega))
        while len(self._cmds) > 1 and self._cmds[1][0] < t - keep_s:
            del self._cmds[0]

    def carry(self, pose: Pose2D, t_pose: float, t: float) -> Pose2D:
        """``pose`` (true at ``t_pose``) moved to time ``t`` along the commanded arcs."""
        if t <= t_pose or not self._cmds:
            return pose
        cmds = self._cmds
        for i, (t0, v, w) in enumerate(cmds):
            t1 = cmds[i + 1][0] if i + 1 < len(cmds) else math.inf
            a, b = max(t0, t_pose), min(t1, t)
            if b > a:
                pose = propagate(pose, v, w, b - a)
        return pose


# Sensor streams subscribed through subscribe_sensor (qos_overrides parameters).
SENSOR_INPUTS = (topics.ODOM, topics.MEASUREMENT)


class GuidanceNode(Node):
    """Loop-switching guidance: odometry, measurements and estimates in, ``cmd_vel`` out."""

    def __init__(self, **kwargs):
        """Declare parameters, check limits, build the core; ``kwargs`` go to ``Node``."""
        super().__init__(NODE_NAME, **kwargs)
        self.params = ValidatedParams(self, CORE_PARAMS, NODE_PARAMS, on_change=self._on_change)
        p = self.params
        for value, limit, unit in (('agent.speed', 'guidance.max_speed', 'm/s'),
                                   ('agent.turn_rate', 'guidance.max_turn_rate', 'rad/s')):
            if p[value] > p[limit]:
                raise StartupError(f'{value}={p[value]} {unit} exceeds {limit}={p[limit]} '
                                   f'{unit}: lower {value} or raise the limit')
        try:
            self._field = field_from(p.values)
            self.method = p['guidance.method']
            self.core = make_method(self.method, self._field, guidance_from(p.values),
                                    peers_from(p.values))
        except ValueError as e:
            raise StartupError(str(e)) from None
        self.dt = p['guidance.control_period']
        self.counters: Dict[str, int] = dict.fromkeys(
            ('rejected_odom', 'rejected_measurement', 'rejected_estimate', 'stale_ticks',
             'clamped_commands', 'switches', 'restarts', 'commands', 'measurements',
             'estimates', 'holding_ticks', 'estimate_lost', 'measurements_lost',
             'field_estimates', 'velocity_estimates', 'signal_estimates', 'ticks',
             'merged_ticks', 'watchdog_ticks', 'missed_steps', 'early_timer_calls'), 0)
        self._tick_time = math.nan   # time of the last control tick (odometry stamp)
        self.rejections = Rejections(self.get_logger())
        self._meas_t = self._now()
        self._meas_stamp: Optional[int] = None
        self._est_t = self._now()
        self._resumed_t = -math.inf
        self._circled = False
        self.state = ''
        self._pose: Optional[Pose2D] = None
        self._pose_t = -math.inf
        self._odom_frame = topics.ODOM_FRAME
        self._have_estimate = False
        self._needs_estimate = uses_estimate(self.method)
        self._estimate: Optional[Tuple[float, float, float]] = None
        self._estimate_inputs: dict = {}
        self._estimate_ns: Optional[int] = None     # stamp of the estimate the core holds
        # The estimate's secondary topics, by stamp: the estimate stamped t is handed to the
        # core with the field, shape, velocity (and sds) stamped at or before t, whatever
        # order DDS delivers the topics in (core/stamped.py).
        self._secondary: Dict[str, StampedHistory] = {
            name: StampedHistory(SECONDARY_DEPTH) for name in SECONDARIES}
        # estimate/signal: (stamp ns, signal state, stationary probability), newest stamp
        self._signal: Optional[Tuple[int, str, Optional[float]]] = None
        self._history = CommandHistory()
        self._last_command_t = -math.inf   # stamp (s) of the last command sent
        self._last_tick: Optional[float] = None       # node-clock time of the last tick
        self._on_odometry = p['guidance.tick_source'] == 'odometry'
        self._period_ns = max(1, round(self.dt * 1e9))
        self._period: Optional[int] = None            # control period of the last tick
        self._stepped = False                         # the last tick stepped the core
        self._events: List[SwitchEvent] = []
        self._converged_reported = False

        self._cmd_type = p['cmd_vel.type']
        self._cmd_frame = p['cmd_vel.frame_id']
        self._sensor = sensor_from_key(p['sensor.type'])
        self.cmd_pub = self.create_publisher(cmd_vel_class(self._cmd_type), topics.CMD_VEL,
                                             qos.COMMAND)
        self.switch_pub = self.create_publisher(PoseStamped, topics.SWITCH_POINT, qos.STREAM)
        self.direction_pub = self.create_publisher(Vector3Stamped, topics.DIRECTION, qos.STREAM)
        self.lambda_pub = self.create_publisher(Float64, topics.LAMBDA, qos.STREAM)
        self.state_pub = self.create_publisher(String, topics.STATE, qos.STATE)
        self.converged_pub = self.create_publisher(PoseStamped, topics.CONVERGED, qos.STATE)
        self.marker_pub = self.create_publisher(MarkerArray, topics.GUIDANCE_MARKERS,
                                                qos.LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._odom_sub = subscribe_sensor(self, Odometry, topics.ODOM, self._on_odom)
        self._meas_sub = subscribe_sensor(self, sensor_class(self._sensor),
                                          topics.MEASUREMENT, self._on_measurement)
        self.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE,
                                 self._on_estimate, qos.LATEST)
        self.create_subscription(Vector3Stamped, topics.ESTIMATE_FIELD, self._on_field,
                                 qos.LATEST)
        self.create_subscription(Vector3Stamped, topics.ESTIMATE_FIELD_SD, self._on_field_sd,
                                 qos.LATEST)
        self.create_subscription(Vector3Stamped, topics.ESTIMATE_FIELD_SHAPE, self._on_shape,
                                 qos.LATEST)
        self.create_subscription(Vector3Stamped, topics.ESTIMATE_FIELD_SHAPE_SD,
                                 self._on_shape_sd, qos.LATEST)
        self.create_subscription(TwistWithCovarianceStamped, topics.ESTIMATE_VELOCITY,
                                 self._on_velocity, qos.LATEST)
        self.create_subscription(Vector3Stamped, topics.ESTIMATE_SIGNAL, self._on_signal,
                                 qos.LATEST)
        self._matched = MatchReport(self)
        self._set_state(WAITING)
        # With ticks on odometry the timer is the watchdog: it runs a tick only when
        # odometry is stale (or time jumped back), so the safety stops need no odometry.
        self.timer = self.create_timer(self.dt, self._watchdog if self._on_odometry
                                       else self._tick)
        self._timer_periods = (None if self._on_odometry
                               else TimerPeriods(self.timer, self.get_clock()))
        self.diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        cfg = self.core.config
        how = (f'strategy={cfg.strategy} switching={cfg.switching} stop_rule={cfg.stop_rule}'
               if self.method == 'switched_turn' else f'method={self.method}')
        self.get_logger().info(
            f'guidance: {how} u={cfg.speed} m/s omega={cfg.turn_rate} rad/s every {self.dt} '
            f's (ticks on {p["guidance.tick_source"]}); cmd_vel as {self._cmd_type}, '
            f'measurement as {self._sensor.type_name}; '
            f'waiting for odometry{" and an estimate" if self._needs_estimate else ""}')

    # -- inputs --------------------------------------------------------------------------
    def _reject(self, counter: str, why: str, reason: str = '') -> None:
        """Count under ``counter`` (odom/measurement/estimate) and per ``reason``; warn."""
        self.counters[counter] += 1
        self.rejections(reason or counter, f'{why} (rejected)')

    def _stamp_ok(self, stamp, counter: str, what: str) -> bool:
        """Check a stamp against the node clock (``guidance.max_stamp_skew``)."""
        bound = self.params['guidance.max_stamp_skew']
        now = self.get_clock().now().nanoseconds
        if bound <= 0.0 or now <= 0:
            return True
        skew = (stamp.sec * 1_000_000_000 + stamp.nanosec - now) * 1e-9
        if abs(skew) <= bound:
            return True
        ahead = skew > 0
        self._reject(counter, f'{what} stamped {abs(skew):.3f} s '
                     f'{"ahead of" if ahead else "behind"} the node clock '
                     f'(guidance.max_stamp_skew {bound} s)',
                     f'{what}_stamp_in_future' if ahead else f'{what}_stamp_too_old')
        return False

    def _on_odom(self, msg: Odometry) -> None:
        """
        Take odometry, and every message queued behind this one, in stamp order.

        The executor hands a subscription one message per round of all the node's
        callbacks; a guidance that falls behind (at 10x real time one round costs about
        as much as the period between two odometry messages) would let the reader's queue
        overflow and, with ticks on odometry, lose whole control periods, or, with the
        timer, act on a pose from the back of a deep queue.  Taking the queue empty here
        sees every period odometry reached and ends on the newest pose, whatever the lag.

        The measurements already delivered are taken with it, in stamp order (a measurement
        before every odometry message stamped after it): otherwise a guidance whose
        measurement queue lags its odometry (one message per round, while odometry is taken
        whole) would tick and switch on poses whose readings it has not observed yet, and
        decide convergence loops late.  Measured (``sim --params
        config/paper_stationary.yaml --rtf 10``, load 5-7 from other jobs): the plant
        catching up, guidance observed 1,617 of 1,810 readings and declared the converging
        switching point four loops after it.
        """
        odoms = [msg] + [queued for queued, _ in take_delivered(self._odom_sub)]
        readings = [queued for queued, _ in take_delivered(self._meas_sub)]
        i = 0
        for odom in odoms:
            ns = ns_from_stamp(odom.header.stamp)
            while i < len(readings) and ns_from_stamp(readings[i].header.stamp) < ns:
                self._on_measurement(readings[i])
                i += 1
            self._take_odom(odom)
        for reading in readings[i:]:
            self._on_measurement(reading)

    def _take_odom(self, msg: Odometry) -> None:
        """Check one odometry message and keep its pose; the first of a period ticks."""
        pos = msg.pose.pose.position
        q = msg.pose.pose.orientation
        yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        if yaw is None or not (math.isfinite(pos.x) and math.isfinite(pos.y)):
            self._reject('rejected_odom', 'odometry with a non-finite position or a '
                         'non-unit quaternion', 'odom_non_finite')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_odom', 'odom'):
            return
        t = sec_from_stamp(msg.header.stamp)
        if t == 0.0 and not self.get_clock().ros_time_is_active:
            t = self._now()     # a driver that does not stamp; on sim time 0 is a time
        if t < self._pose_t:
            self._reject('rejected_odom', f'odometry out of order ({t:.3f} s after '
                         f'{self._pose_t:.3f} s)', 'odom_out_of_order')
            return
        if msg.header.frame_id:
            self._odom_frame = msg.header.frame_id
        period = round(t * 1e9) // self._period_ns
        tick = self._on_odometry and (self._period is None or period > self._period)
        if tick and self._period is not None and period > self._period + 1:
            self._step_missed_periods(period)
        self._pose = Pose2D(pos.x, pos.y, yaw)
        self._pose_t = t
        if tick:
            self._period = period
            self._tick(t)

    def _on_measurement(self, msg) -> None:
        z, _ = scalar_value(self._sensor, msg)
        if not math.isfinite(z):
            self._reject('rejected_measurement', f'measurement {z!r} is not finite',
                         'measurement_non_finite')
            return
        lo, hi = measurement_range(self._field, self.field_estimate(),
                                   self.params['guidance.range_sigma'])
        if not lo <= z <= hi:
            self._reject('rejected_measurement', f'measurement {z:.6g} outside [{lo:.6g}, '
                         f'{hi:.6g}] of the field model (guidance.range_sigma)',
                         'measurement_out_of_range')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_measurement', 'measurement'):
            return
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._meas_stamp is not None and ns <= self._meas_stamp:
            self._reject('rejected_measurement', f'measurement stamp {ns * 1e-9:.3f} s not '
                         f'newer than the previous {self._meas_stamp * 1e-9:.3f} s',
                         'measurement_duplicate_stamp' if ns == self._meas_stamp
                         else 'measurement_out_of_order')
            return
        self._meas_stamp = ns
        self._meas_t = self._now()
        self.counters['measurements'] += 1
        self.core.observe(z, ns * 1e-9)
        self._report_convergence()

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        pos = msg.pose.pose.position
        cov = msg.pose.covariance
        trace_p = cov[0] + cov[7]
        if not (math.isfinite(pos.x) and math.isfinite(pos.y) and math.isfinite(trace_p)
                and trace_p >= 0.0):
            self._reject('rejected_estimate', 'estimate with a non-finite position or an '
                         'invalid covariance', 'estimate_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'estimate'):
            return
        if self._estimate is None and self.counters['estimates']:
            self.get_logger().info('fresh estimate: resuming')
            self._resumed_t = self._now()
        self._estimate = (pos.x, pos.y, trace_p)
        self._est_t = self._now()
        self.counters['estimates'] += 1
        self._estimate_ns = ns_from_stamp(msg.header.stamp)
        self._estimate_inputs = {
            'position': (pos.x, pos.y), 'trace_p': trace_p,
            'covariance': ((cov[0], cov[1]), (cov[6], cov[7])), **self._signal_inputs()}
        self._hand_estimate()

    def _hand_estimate(self) -> None:
        """Give the core the estimate with its secondaries stamped at or before it."""
        ns = self._estimate_ns
        velocity = self._secondary['velocity'].at(ns)
        velocity, velocity_cov = velocity if velocity is not None else (None, None)
        self._estimate_inputs.update(field=self.field_estimate(ns), velocity=velocity,
                                     velocity_cov=velocity_cov)
        self.core.set_estimate(**self._estimate_inputs)

    def _take_secondary(self, name: str, stamp, value) -> bool:
        """
        Keep a secondary estimate by its stamp; hand it on if it belongs to the estimate held.

        One arriving after its estimate (another topic, so any order) updates the core at
        once; a stamp already taken, or older than all ``SECONDARY_DEPTH`` kept, is counted
        (``<name>_out_of_order``) and dropped.
        """
        ns = ns_from_stamp(stamp)
        if not self._secondary[name].put(ns, value):
            self._reject('rejected_estimate', f'{name} estimate stamped {ns * 1e-9:.3f} s '
                         'already taken or older than those kept', f'{name}_out_of_order')
            return False
        if self._estimate_inputs and ns == self._estimate_ns:
            self._hand_estimate()
        return True

    def _signal_inputs(self) -> dict:
        """``signal`` and ``stationary_probability`` of the newest estimate/signal."""
        if self._signal is None:
            return {}
        return {'signal': self._signal[1], 'stationary_probability': self._signal[2]}

    def _on_signal(self, msg: Vector3Stamped) -> None:
        """
        Take the estimator's signal state and stationary probability (``estimate/signal``).

        The newest by stamp wins (an older or equal stamp is counted and dropped, whatever
        the delivery order); it goes to the core at once, with the latest estimate, as the
        batch hands ``estimator_inputs`` after every measurement - also while no estimate
        is published because the readings carry no signal.
        """
        v = msg.vector
        try:
            signal, p_stationary = signal_monitor.from_vector(v.x, v.y, v.z)
        except ValueError as e:
            self._reject('rejected_estimate', f'signal estimate: {e}', 'signal_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'signal'):
            return
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._signal is not None and ns <= self._signal[0]:
            self._reject('rejected_estimate', f'signal estimate stamped {ns * 1e-9:.3f} s not '
                         f'newer than {self._signal[0] * 1e-9:.3f} s', 'signal_out_of_order')
            return
        self._signal = (ns, signal, p_stationary)
        self.counters['signal_estimates'] += 1
        if self._estimate_inputs:
            self._estimate_inputs.update(self._signal_inputs())
            self.core.set_estimate(**self._estimate_inputs)

    def field_estimate(self, ns: Optional[int] = None) -> Optional[FieldParameters]:
        """
        Return estimate/field with its sd and shape: the newest, or stamped at or before ``ns``.

        sds 0 and an isotropic shape until those topics arrive; None before any field.
        """
        newest = ns is None
        got = {name: (h.newest() if newest else h.at(ns)) for name, h in self._secondary.items()
               if name != 'velocity'}
        if newest:
            got = {name: None if v is None else v[1] for name, v in got.items()}
        if got['field'] is None:
            return None
        return FieldParameters(*got['field'], *(got['field_sd'] or (0.0, 0.0, 0.0)),
                               got['shape'] or (0.0, 0.0), got['shape_sd'] or (0.0, 0.0))

    def _on_field(self, msg: Vector3Stamped) -> None:
        a, sigma, b = msg.vector.x, msg.vector.y, msg.vector.z
        if not (math.isfinite(a) and math.isfinite(sigma) and math.isfinite(b)
                and a > 0.0 and sigma > 0.0):
            self._reject('rejected_estimate', f'field estimate (A {a!r}, sigma {sigma!r}, '
                         f'b {b!r}) not finite and positive', 'field_estimate_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'field_estimate'):
            return
        if self._take_secondary('field', msg.header.stamp, (a, sigma, b)):
            self.counters['field_estimates'] += 1

    def _on_shape(self, msg: Vector3Stamped) -> None:
        shape = (msg.vector.x, msg.vector.y)
        if not all(math.isfinite(v) for v in shape):
            self._reject('rejected_estimate', f'field shape {shape!r} not finite',
                         'field_shape_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'field_shape'):
            return
        self._take_secondary('shape', msg.header.stamp, shape)

    def _on_shape_sd(self, msg: Vector3Stamped) -> None:
        sd = (msg.vector.x, msg.vector.y)
        if not all(math.isfinite(v) and v >= 0.0 for v in sd):
            self._reject('rejected_estimate', f'field shape sd {sd!r} not finite and >= 0',
                         'field_shape_sd_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'field_shape_sd'):
            return
        self._take_secondary('shape_sd', msg.header.stamp, sd)

    def _on_field_sd(self, msg: Vector3Stamped) -> None:
        sd = (msg.vector.x, msg.vector.y, msg.vector.z)
        if not all(math.isfinite(v) and v >= 0.0 for v in sd):
            self._reject('rejected_estimate', f'field estimate sd {sd!r} not finite and >= 0',
                         'field_sd_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'field_sd'):
            return
        self._take_secondary('field_sd', msg.header.stamp, sd)

    def _on_velocity(self, msg: TwistWithCovarianceStamped) -> None:
        v = (msg.twist.twist.linear.x, msg.twist.twist.linear.y)
        c = msg.twist.covariance
        cov = ((c[0], c[1]), (c[6], c[7]))
        if not (all(math.isfinite(x) for x in v + cov[0] + cov[1]) and c[0] >= 0.0
                and c[7] >= 0.0):
            self._reject('rejected_estimate', 'velocity estimate with a non-finite value or '
                         'a negative variance', 'velocity_estimate_invalid')
            return
        if not self._stamp_ok(msg.header.stamp, 'rejected_estimate', 'velocity_estimate'):
            return
        if self._take_secondary('velocity', msg.header.stamp, (v, cov)):
            self.counters['velocity_estimates'] += 1

    # -- the tick ------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _watchdog(self) -> None:
        """With ticks on odometry: tick on the node clock when odometry is stale."""
        now = self._now()
        jumped = self._last_tick is not None and now < self._last_tick
        if jumped or now - self._pose_t > self.params['guidance.pose_timeout']:
            self.counters['watchdog_ticks'] += 1
            self._tick(watchdog=True)

    def _step_missed_periods(self, period: int) -> None:
        """
        With ticks on odometry: step the core through the periods no odometry reached.

        Periods ``self._period + 1 .. period - 1`` had no odometry (lost, or odometry
        slower than the control period); each is counted in ``merged_ticks``.  The core
        still steps through each at its start time, on the latest pose carried forward
        along the commands sent (``guidance.extrapolate_pose``), as the batch steps it
        every period: a switching point due in a merged period is placed where the robot
        reached it, not a period later at the next odometry.  No command goes out for
        these periods (they are over); the next tick's, on the new odometry, does.  Only
        while the core was being stepped (not waiting, holding or converged) and the pose
        is not stale (``guidance.pose_timeout``).
        """
        for k in range(self._period + 1, period):
            self.counters['merged_ticks'] += 1
            t = k * self._period_ns * 1e-9
            if (not self._stepped or self.core.converged
                    or t - self._pose_t > self.params['guidance.pose_timeout']):
                continue
            pose = self._pose
            if self.params['guidance.extrapolate_pose']:
                pose = self._history.carry(pose, self._pose_t, t)
            self.counters['missed_steps'] += 1
            self._publish_events(self.core.step(t, pose, self.dt))
            self._report_convergence()

    def _timer_period_due(self) -> bool:
        """
        With ticks on the timer: count the periods a late call merged; False for an early one.

        ``timer_periods`` reads both from rcl's schedule; an early call (the
        ``EventsExecutor``'s duplicate dispatch) is counted in ``early_timer_calls`` and
        runs no tick, and the period it took counts merged at the next call.
        """
        if self._timer_periods is None:
            return True
        missed = self._timer_periods.call()
        if missed is None:
            self.counters['early_timer_calls'] += 1
            return False
        self.counters['merged_ticks'] += missed
        return True

    def _tick(self, t: Optional[float] = None, watchdog: bool = False) -> None:
        """
        Run one control tick at ``t`` (an odometry stamp; default the node clock).

        ``ticks`` counts the control ticks (odometry's or the timer's), not the watchdog's:
        on either source, ``ticks + merged_ticks`` is the number of control periods up to
        ``tick_time``, exactly: from the first tick on odometry, from the timer's start on
        the timer.
        """
        now = self._now()
        self._stepped = False
        if self._last_tick is not None and now < self._last_tick:
            self.get_logger().warning(f'time jumped back ({self._last_tick:.3f} -> {now:.3f} '
                                      's): dropping odometry and command history')
            self._history.clear()
            self._last_command_t = -math.inf
            self._pose, self._pose_t = None, -math.inf
            self._period = None
            self._meas_t = self._est_t = now
            self._meas_stamp = None
            self._last_tick = None
            if self._timer_periods is not None:
                self._timer_periods.restart()
            # the estimates' stamps restart too: take the new ones, not refuse them as old
            for name in SECONDARIES:
                self._secondary[name] = StampedHistory(SECONDARY_DEPTH)
            self._signal = None
        if not watchdog and not self._timer_period_due():
            return
        self._last_tick = now
        t = now if t is None else t
        if not watchdog:
            self.counters['ticks'] += 1
            self._tick_time = t
        if self._pose is None or (self._estimate is None and self._needs_estimate):
            self._set_state(WAITING)
            if self.counters['commands']:
                self._command(t, 0.0, 0.0)  # had moved: hold still while waiting
            return
        if self._inputs_lost(now, t):
            return
        if self.core.converged:
            if getattr(self.core, 'resume_due', False):   # guidance.resume_sigma
                self._restart('the readings fell while held still at the stop (the source '
                              'moves): seeking again', resume=True)
            elif self.params['guidance.stop_on_converged']:
                self._set_state(self.core.state)   # converged again after a hold
                self._command(t, 0.0, 0.0)
                return
            else:
                self._restart()
        age = t - self._pose_t
        if age > self.params['guidance.pose_timeout']:
            self.counters['stale_ticks'] += 1
            self.get_logger().warning(f'odometry is {age:.2f} s old: commanding zero',
                                      throttle_duration_sec=5.0)
            self._command(t, 0.0, 0.0)
            return
        pose = self._pose
        if self.params['guidance.extrapolate_pose']:
            pose = self._history.carry(pose, self._pose_t, t)
        command = self.core.step(t, pose, self.dt)
        self._stepped = True
        self._command(t, command.v, command.omega)
        self._publish_events(command)   # after the command: a switch does not delay it
        if not self._report_convergence():
            self._set_state(self.core.state)

    def _publish_events(self, command) -> None:
        """Publish the switching points of one core step (methods that have them)."""
        if has_switching_points(self.method):
            for event in command.events:
                self._publish_event(event)

    def _report_convergence(self) -> bool:
        """Once per convergence: publish ``guidance/converged`` and the state; True if so."""
        if not self.core.converged or self._converged_reported:
            return False
        self._converged_reported = True
        # A peer method without stamped loops converges at the tick that stops it.
        ev = getattr(self.core, 'converging_event', None)
        t_conv = getattr(self.core, 'converged_time', None)
        if t_conv is None:
            t_conv = self._now()
        msg = PoseStamped()
        msg.header.stamp = stamp_from_sec(t_conv)
        msg.header.frame_id = self._frame()
        if ev is not None:
            msg.pose.position.x, msg.pose.position.y = float(ev.position[0]), float(ev.position[1])
            msg.pose.orientation = yaw_to_quaternion(math.atan2(ev.direction[1], ev.direction[0]))
        self.converged_pub.publish(msg)
        self._set_state(self.core.state)
        self.get_logger().info(f'converged at switching point {ev.loop if ev else "?"} '
                               f'(t = {t_conv:.3f} s): {self.core.stop_reason}')
        return True

    def _inputs_lost(self, now: float, t: float) -> bool:
        """
        Hold (no measurements) or wait (no estimate); True if this tick is handled.

        Timeouts are judged on the node clock (``now``); commands carry the tick time ``t``.
        """
        p = self.params
        m_timeout = p['guidance.measurement_timeout']
        if m_timeout > 0.0 and now - self._meas_t > m_timeout:
            if self.state != HOLDING:
                self.counters['measurements_lost'] += 1
                self.get_logger().warning(
                    f'no measurement for {now - self._meas_t:.2f} s: holding '
                    f'({p["guidance.on_measurement_timeout"]})')
            self._set_state(HOLDING)
            self.counters['holding_ticks'] += 1
            if p['guidance.on_measurement_timeout'] == 'circle' and not self.core.converged:
                self._circled = True
                cfg = self.core.config
                self._command(t, cfg.speed, self.core.turn_sign * cfg.turn_rate)
            else:
                self._command(t, 0.0, 0.0)
            return True
        if self.state == HOLDING:
            self.get_logger().info('measurements are back: resuming')
            self._resumed_t = now
            if self._circled:
                self._circled = False
                self._restart('measurements are back after circling: starting a new '
                              'initial loop')
        e_timeout = p['guidance.estimate_timeout'] if self._needs_estimate else 0.0
        if e_timeout > 0.0 and now - max(self._est_t, self._resumed_t) > e_timeout:
            self.counters['estimate_lost'] += 1
            self.get_logger().warning(f'no estimate for {now - self._est_t:.2f} s while '
                                      'measurements arrive (estimator down?): waiting for '
                                      'a fresh estimate')
            self._estimate = None
            self._set_state(WAITING)
            self._command(t, 0.0, 0.0)
            return True
        return False

    def _restart(self, why: str = '', resume: bool = False) -> None:
        """Start a new initial loop where the agent is, keeping the estimate."""
        self.counters['restarts'] += 1
        if resume:
            self.core.resume()   # counts the core's resumes
        else:
            self.core.reset()
        self._converged_reported = False
        if self._estimate is not None:
            self.core.set_estimate(**self._estimate_inputs)
        self.get_logger().info(why or 'converged, guidance.stop_on_converged is false: '
                               'starting a new initial loop')

    def _command(self, now: float, v: float, omega: float) -> None:
        p = self.params
        vmax, wmax = p['guidance.max_speed'], p['guidance.max_turn_rate']
        cv, cw = min(max(v, -vmax), vmax), min(max(omega, -wmax), wmax)
        if (cv, cw) != (v, omega) or not (math.isfinite(v) and math.isfinite(omega)):
            self.counters['clamped_commands'] += 1
            if not (math.isfinite(v) and math.isfinite(omega)):
                cv = cw = 0.0
            self.get_logger().warning(f'command ({v}, {omega}) clamped to ({cv}, {cw})',
                                      throttle_duration_sec=5.0)
        self.cmd_pub.publish(self._command_msg(cv, cw, now))
        self._last_command_t = now
        self.counters['commands'] += 1
        self._history.add(now, cv, cw, p['guidance.pose_timeout'] + _HISTORY_S)

    def _command_msg(self, v: float, omega: float, now: Optional[float] = None):
        """Build a command in the configured type (a TwistStamped on the tick time)."""
        stamp = self.get_clock().now().to_msg() if now is None else stamp_from_sec(now)
        return command_msg(self._cmd_type, v, omega, stamp, self._cmd_frame)

    def _set_state(self, state: str) -> None:
        if state != self.state:
            self.state = state
            self.state_pub.publish(String(data=state))
            self.get_logger().info(f'state: {state}')

    # -- switching points ----------------------------------------------------------------
    def _frame(self) -> str:
        return self.params['guidance.frame_id'] or self._odom_frame

    def _publish_event(self, ev: SwitchEvent) -> None:
        self.counters['switches'] += 1
        stamp = stamp_from_sec(ev.time)
        frame = self._frame()
        sp = PoseStamped()
        sp.header.stamp = stamp
        sp.header.frame_id = frame
        sp.pose.position.x, sp.pose.position.y = float(ev.position[0]), float(ev.position[1])
        sp.pose.orientation = yaw_to_quaternion(math.atan2(ev.direction[1], ev.direction[0]))
        self.switch_pub.publish(sp)
        d = Vector3Stamped()
        d.header = sp.header
        d.vector.x, d.vector.y = float(ev.direction[0]), float(ev.direction[1])
        self.direction_pub.publish(d)
        if self.method == 'switched_turn':
            self.lambda_pub.publish(Float64(data=float(ev.lam)))
        self._events.append(ev)
        del self._events[:-self.params['guidance.marker_history']]
        self.marker_pub.publish(self._markers(stamp, frame))

    def _markers(self, stamp, frame: str) -> MarkerArray:
        """Every kept switching point (a sphere list) and its direction (an arrow)."""
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = frame
        points = Marker(ns='switch_points', id=0, type=Marker.SPHERE_LIST, action=Marker.ADD)
        points.header.stamp, points.header.frame_id = stamp, frame
        points.pose.orientation.w = 1.0
        points.scale.x = points.scale.y = points.scale.z = 0.3
        points.color = ColorRGBA(r=1.0, g=0.6, b=0.0, a=1.0)
        length = 2.0 * self.core.config.speed / self.core.config.turn_rate
        out = [clear, points]
        for i, ev in enumerate(self._events):
            start = Point(x=float(ev.position[0]), y=float(ev.position[1]))
            points.points.append(start)
            arrow = Marker(ns='directions', id=i, type=Marker.ARROW, action=Marker.ADD)
            arrow.header.stamp, arrow.header.frame_id = stamp, frame
            arrow.pose.orientation.w = 1.0
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.08, 0.2, 0.25
            arrow.color = ColorRGBA(r=0.1, g=0.5, b=1.0, a=0.9)
            arrow.points = [start, Point(x=start.x + length * ev.direction[0],
                                         y=start.y + length * ev.direction[1])]
            out.append(arrow)
        return MarkerArray(markers=out)

    # -- parameters, diagnostics, shutdown -----------------------------------------------
    def _on_change(self, changed: Dict[str, object]) -> Optional[str]:
        """Accept strategy and live settings at run time; refuse the rest with a reason."""
        fixed = sorted(n for n in changed if n not in STRATEGY_FIELDS and n not in LIVE_PARAMS)
        if fixed:
            return (f'{", ".join(fixed)} cannot change while guidance runs '
                    f'(restart the node with the new value)')
        if self.method != 'switched_turn' and any(n in STRATEGY_FIELDS for n in changed):
            return (f'guidance.method is {self.method}: the switched-turn settings do not '
                    'apply to it')
        strategy = {STRATEGY_FIELDS[n]: v for n, v in changed.items() if n in STRATEGY_FIELDS}
        if strategy:
            try:
                config = replace(self.core.config, **strategy)
            except ValueError as e:
                return str(e)
            # The core reads its config only at switching points (direction, planned turn,
            # stopping rule) and for u and omega, which cannot change here: the new values
            # take effect at the next switching point, the loop in progress is kept.
            self.core.reconfigure(config)
            self.get_logger().info(f'from the next switching point: {strategy}')
        return None

    def _publish_diagnostics(self) -> None:
        c = self.counters
        bad = c['rejected_odom'] + c['rejected_measurement'] + c['rejected_estimate']
        status = DiagnosticStatus(name=f'{self.get_fully_qualified_name()}: guidance',
                                  hardware_id='srcseek_ros')
        now = self._now()
        problems = []
        if self.state == HOLDING:
            problems.append(f'no measurement for {now - self._meas_t:.1f} s')
        elif self.state == WAITING and c['estimate_lost']:
            problems.append('waiting for a fresh estimate')
        if bad:
            problems.append(f'{bad} inputs rejected')
        if c['stale_ticks']:
            problems.append(f'{c["stale_ticks"]} stale ticks')
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = '; '.join([self.state] + problems)
        status.values = [KeyValue(key='state', value=self.state),
                         KeyValue(key='loop', value=str(self.core.loop)),
                         KeyValue(key='method', value=self.method),
                         KeyValue(key='strategy', value=str(getattr(self.core.config,
                                                                    'strategy', ''))),
                         KeyValue(key='lambda_c', value=str(getattr(self.core.config,
                                                                    'lambda_c', ''))),
                         KeyValue(key='measurement_age_s', value=f'{now - self._meas_t:.3f}'),
                         KeyValue(key='tick_time', value=f'{self._tick_time:.9f}'),
                         KeyValue(key='estimate_age_s', value=f'{now - self._est_t:.3f}')]
        status.values += [KeyValue(key=k, value=str(v)) for k, v in c.items()]
        status.values += [KeyValue(key=k, value=str(v))
                          for k, v in self.rejections.counts.items()]
        # the found tests' refused stops (slope, level), the loops steered up the readings'
        # slope and to their peak (guidance.found_slope_chi2 / found_level_sigma /
        # slope_steering / refuted_estimate; the peers have none)
        status.values += [KeyValue(key=k, value=str(getattr(self.core, k)))
                          for k in ('found_refusals', 'level_refusals', 'resumes', 'climbs',
                                    'refutations')
                          if hasattr(self.core, k)]
        if self._signal is not None:   # the newest estimate/signal taken, by its stamp
            ns, signal, p_stationary = self._signal
            status.values += [KeyValue(key='signal', value=signal),
                              KeyValue(key='signal_stamp_ns', value=str(ns)),
                              KeyValue(key='stationary_probability', value=str(p_stationary))]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def on_shutdown(self) -> None:
        """Send a zero command (the context is still valid here) and wait for it to arrive."""
        self.timer.cancel()
        self._on_odometry = False   # no more ticks: the zero below is the last command
        # Stamped no earlier than the last command: ticks on odometry stamp their commands
        # with the odometry's time, which a catching-up plant puts ahead of /clock.
        self.cmd_pub.publish(self._command_msg(0.0, 0.0, max(self._now(),
                                                             self._last_command_t)))
        self.cmd_pub.wait_for_all_acked(Duration(seconds=1.0))
        self.get_logger().info(f'shutdown: zero {self._cmd_type} command sent')


def main(argv=None) -> int:
    """Run the guidance node."""
    return run_node(GuidanceNode, argv)
