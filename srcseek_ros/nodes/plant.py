"""
``plant``: the simulated unicycle base, and in simulation the graph's clock.

Subscribes ``cmd_vel`` (Twist, or TwistStamped by ``cmd_vel.type``: linear.x = v,
angular.z = omega), integrates the core
unicycle exactly (:func:`srcseek_ros.core.unicycle.propagate`) and publishes ``odom``.
Like a real base it stops when commands stop: a command older than ``plant.cmd_timeout``
is no longer applied, and the integration is split at the instant it expires.

Two ways to run:

- ``plant.publish_clock: true`` (simulation): the plant *is* the clock.  A wall-clock
  timer fires every ``clock_period / real_time_factor`` wall seconds; each callback
  advances simulated time by as many whole steps of ``clock_period`` as the wall time since
  time started owes (``real_time_factor`` x wall), each with the latest command, publishing
  ``odom`` for every ``odom_period`` it passes (each stamped at its own step) and then
  ``/clock`` once (the newest multiple of ``clock_publish_period`` reached, by default every
  step).  An rcl timer that fires late skips the periods it missed, so one step per
  callback lost simulated time on a busy host; catching up keeps simulated time on
  ``rtf x wall``.  A callback advances at most ``plant.max_catch_up_steps`` steps: a longer
  stall is forgotten (simulated time then runs behind, ``skipped_steps`` on /diagnostics)
  rather than replayed as a burst; ``catch_up_steps`` counts the steps beyond one per
  callback.  The integration is the same step by step whatever the grouping.  With
  ``plant.max_estimate_lag`` the plant also holds time while the newest ``estimate`` is
  stamped more than that behind it (a hold lasts at most ``plant.max_hold`` wall s): an
  estimator behind the clock then slows the clock instead of losing measurements from its
  queue.  Odometry is
  stamped with the simulated
  time the plant itself publishes, so the plant keeps ``use_sim_time`` false (it is
  switched off if given: following its own ``/clock`` would only add a DDS round trip and
  CPU per tick).  Time does not start until ``plant.start_delay`` wall seconds have
  passed, ``odom`` has ``plant.wait_for_subscribers`` subscribers and every endpoint pair
  listed in ``plant.wait_for_matched`` is matched (:mod:`srcseek_ros.nodes.readiness`);
  until then the start pose is published at time 0 every 0.1 wall s, so every subscriber
  has an initial pose.
- ``plant.publish_clock: false``: the plant follows the node clock (wall time, or an
  external ``/clock`` with ``use_sim_time``) and integrates over the elapsed time every
  ``odom_period``.
"""

import math
import time
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg

from srcseek_ros.core.interfaces import CMD_VEL_TYPE
from srcseek_ros.core.params import ParamSpec
from srcseek_ros.core.scenario import start_pose_from
from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import run_node, StartupError, ValidatedParams
from srcseek_ros.nodes._conversions import (clock_msg, cmd_vel_class, diagnostic_array,
                                            ns_from_sec, ns_from_stamp, odometry_msg, Rejections,
                                            stamp_from_ns, twist_is_planar, unicycle_command)
from srcseek_ros.nodes.readiness import (matched_counts, MatchTable, parse_pairs,
                                         ReadinessError)
from srcseek_ros.nodes.timer_periods import TimerPeriods

NODE_NAME = 'plant'
CORE_PARAMS = ('agent.start',)
PARAMS = (
    ParamSpec('plant.publish_clock', True,
              'Publish /clock and pace simulated time on the wall clock (simulation); '
              'false = follow the node clock.'),
    ParamSpec('plant.clock_period', 0.05,
              'Simulated time advanced per /clock tick (s); also the integration step.',
              minimum=1e-4, maximum=1.0),
    ParamSpec('plant.clock_publish_period', 0.0,
              'Simulated time between /clock messages (s), rounded to whole clock ticks; '
              '0 = every tick.  Odometry and the integration keep plant.clock_period; a '
              'coarser /clock costs every use_sim_time node less CPU (the sim bring-up sets '
              "guidance's control period, the resolution its timer needs).",
              minimum=0.0, maximum=10.0),
    ParamSpec('plant.real_time_factor', 1.0,
              'Simulated seconds per wall second when publishing /clock.',
              minimum=0.01, maximum=1000.0),
    ParamSpec('plant.max_catch_up_steps', 10,
              'Most clock steps one late wall-timer callback advances to catch up with '
              'real_time_factor x wall time; a longer stall is not replayed (simulated time '
              'falls behind).  1 = one step per callback, never catching up.',
              minimum=1, maximum=1000),
    ParamSpec('plant.max_estimate_lag', 0.0,
              'Hold simulated time while the newest estimate (estimate topic) is stamped more '
              'than this behind it (s, simulated; 0 = never hold): an estimator that falls '
              'behind the clock then slows the clock instead of losing measurements from '
              'its queue.  A hold ends after plant.max_hold wall s whatever the estimate '
              '(an estimator refusing readings publishes none), and time then runs until '
              'an estimate is within the bound again.  Publishing /clock only.',
              minimum=0.0, maximum=3600.0),
    ParamSpec('plant.max_hold', 1.0,
              'Longest one hold of plant.max_estimate_lag lasts (wall s).',
              minimum=0.0, maximum=60.0),
    ParamSpec('plant.odom_period', 0.05,
              'Odometry period (s, simulated time); rounded up to whole clock ticks.',
              minimum=1e-4, maximum=10.0),
    ParamSpec('plant.cmd_timeout', 0.5,
              'A command older than this (s) is no longer applied: the agent stops. '
              '0 = hold the last command forever.', minimum=0.0, maximum=3600.0),
    ParamSpec('plant.max_speed', 2.0, 'Largest |linear.x| accepted (m/s).',
              minimum=0.0, maximum=100.0),
    ParamSpec('plant.max_turn_rate', 2.0, 'Largest |angular.z| accepted (rad/s).',
              minimum=0.0, maximum=100.0),
    ParamSpec('plant.limit_mode', 'clip',
              'Excessive command: clip = saturate to the limits (as real bases do), '
              'reject = ignore the command.', choices=('clip', 'reject')),
    ParamSpec('plant.start_delay', 0.0,
              'Wall seconds to wait before simulated time starts.', minimum=0.0,
              maximum=3600.0),
    ParamSpec('plant.wait_for_subscribers', 0,
              'Start only once odom has at least this many subscribers (bring-up waits '
              'for field, estimator, guidance, recorder).', minimum=0, maximum=1000),
    ParamSpec('plant.wait_for_matched', '',
              'Start only once every TOPIC>NODE pair listed (comma-separated, e.g. '
              'measurement>estimator,odom>field) reports a matched publisher on graph/matched '
              '(the sim bring-up lists every pair of the graph); empty = do not wait.'),
    ParamSpec('plant.odom_frame', topics.ODOM_FRAME, 'Frame of the odometry pose.'),
    ParamSpec('plant.base_frame', topics.BASE_FRAME, 'Child frame of the odometry (the body).'),
    ParamSpec('plant.diagnostics_period', 1.0,
              'Wall seconds between /diagnostics reports; 0 = none.', minimum=0.0,
              maximum=3600.0),
    CMD_VEL_TYPE,
)
# Parameters that may change while the node runs; the others are read once at start-up.
LIVE = ('plant.real_time_factor', 'plant.cmd_timeout', 'plant.max_speed',
        'plant.max_turn_rate', 'plant.limit_mode', 'plant.diagnostics_period')
WAIT_PERIOD = 0.1  # wall s between start-condition checks (and time-0 odometry)


class PlantNode(Node):
    """Unicycle plant: cmd_vel in, odom out, and /clock in simulation."""

    def __init__(self, **kwargs):
        """Declare parameters, set up topics, wait for the graph (``kwargs`` go to ``Node``)."""
        super().__init__(NODE_NAME, **kwargs)
        self._p = ValidatedParams(self, CORE_PARAMS, extra=PARAMS, on_change=self._on_change)
        p = self._p
        self._pose: Pose2D = start_pose_from(p.values)
        self._clock_mode = bool(p['plant.publish_clock'])
        self._dt_ns = ns_from_sec(p['plant.clock_period'])
        self._odom_ns = ns_from_sec(p['plant.odom_period'])
        if self._clock_mode and self._odom_ns < self._dt_ns:
            raise StartupError(f'plant.odom_period ({p["plant.odom_period"]}) must not be '
                               f'shorter than plant.clock_period ({p["plant.clock_period"]})')
        # /clock every this many ticks (at least 1).
        self._clock_every = max(1, round(p['plant.clock_publish_period']
                                         / p['plant.clock_period']))
        self._frame = p['plant.odom_frame']
        self._child = p['plant.base_frame']
        if not self._frame or not self._child:
            raise StartupError('plant.odom_frame and plant.base_frame must not be empty')
        if self._clock_mode and self.get_parameter('use_sim_time').value:
            self.get_logger().info('use_sim_time ignored: this node publishes /clock and '
                                   'stamps odom with the simulated time it publishes')
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._reject = Rejections(self.get_logger())
        self._cmd: Tuple[float, float] = (0.0, 0.0)
        self._cmd_ns: Optional[int] = None
        self._applied: Tuple[float, float] = (0.0, 0.0)
        self._counts: Dict[str, int] = {'commands': 0, 'timeouts': 0, 'ticks': 0, 'odom': 0,
                                        'callbacks': 0, 'catch_up_steps': 0,
                                        'skipped_steps': 0, 'early_timer_calls': 0}
        self._max_burst = int(p['plant.max_catch_up_steps'])
        self._pace_wall0 = 0  # monotonic ns: the wall anchor of the pacing
        self._pace_steps0 = 0  # steps done at that anchor
        self._late_max_ns = 0  # largest wall time owed at a callback beyond one period
        self._stopped_by_timeout = False
        self._now_ns = 0
        self._next_odom_ns = 0
        self._last_ns: Optional[int] = None
        self._started = False
        self._start_wall = time.monotonic()
        self._run_wall0 = 0.0
        self._tick_timer = None
        self._lag_ns = ns_from_sec(p['plant.max_estimate_lag']) if self._clock_mode else 0
        self._hold_limit_ns = ns_from_sec(p['plant.max_hold'])
        self._newest_estimate_ns: Optional[int] = None
        self._hold_since: Optional[int] = None  # monotonic ns the current hold began
        self._hold_released = False  # the current lag outlasted plant.max_hold
        self._counts.update(held_callbacks=0, hold_timeouts=0)

        self._odom_pub = self.create_publisher(Odometry, topics.ODOM, qos.STREAM)
        self._clock_pub = (self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK)
                           if self._clock_mode else None)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._cmd_sub = self.create_subscription(cmd_vel_class(p['cmd_vel.type']),
                                                 topics.CMD_VEL, self._on_cmd, qos.COMMAND)
        try:
            self._pairs = parse_pairs(p['plant.wait_for_matched'])
        except ReadinessError as e:
            raise StartupError(f'plant.wait_for_matched: {e}') from None
        self._matches = MatchTable()
        if self._pairs:
            self.create_subscription(DiagnosticStatus, topics.MATCHED, self._matches.on_status,
                                     qos.MATCHED)
        if self._lag_ns > 0:
            # best effort: the header is all the plant reads, and a reliable reader would
            # cost the estimator's publisher acknowledgements
            self.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE,
                                     self._on_estimate, qos.SENSOR_IN)
        self._waiting_logged = 0.0
        self._wait_timer = self.create_timer(WAIT_PERIOD, self._check_start, clock=self._wall)
        self._diag_timer = None
        self._make_diag_timer()
        self.get_logger().info(
            f'plant at {self._pose}; ' + (
                f'stepping {p["plant.clock_period"]} s sim, /clock every '
                f'{self._clock_every} step(s), at x'
                f'{p["plant.real_time_factor"]} real time' if self._clock_mode
                else 'following the node clock') + self._wait_text())

    # -- start-up ------------------------------------------------------------------------
    def _wait_text(self) -> str:
        p = self._p
        return (f'; starting after {p["plant.start_delay"]} s, '
                f'{p["plant.wait_for_subscribers"]} odom subscriber(s) and '
                f'{len(self._pairs)} matched endpoint pair(s)')

    def _odom_subscribers(self) -> int:
        """Count odometry subscribers on the publisher's own (remapped) topic name."""
        # count_subscribers('odom') would not apply remap rules.
        return self.count_subscribers(self._odom_pub.topic_name)

    def unmatched(self) -> List[str]:
        """Return the required endpoint pairs (``plant.wait_for_matched``) not matched yet."""
        if not self._pairs:
            return []
        self._matches.update(self.get_name(), matched_counts(self))
        return self._matches.unmatched(self._pairs)

    def _ready(self) -> bool:
        p = self._p
        if (time.monotonic() - self._start_wall < p['plant.start_delay']
                or self._odom_subscribers() < p['plant.wait_for_subscribers']):
            return False
        missing = self.unmatched()
        if missing:
            now = time.monotonic()
            if now - self._waiting_logged >= 5.0:
                self._waiting_logged = now
                self.get_logger().info('time waits for matched endpoints: '
                                       + ', '.join(missing))
            return False
        return True

    def _check_start(self) -> None:
        if self._started:
            return
        if self._clock_mode:
            self._publish_odom(0)
            self._clock_pub.publish(clock_msg(0))
        else:
            self._last_ns = self.get_clock().now().nanoseconds
            self._publish_odom(self._last_ns)
        if not self._ready():
            return
        self._started = True
        self._wait_timer.cancel()
        self.destroy_timer(self._wait_timer)
        self._run_wall0 = time.monotonic()
        self._next_odom_ns = self._odom_ns if self._clock_mode else 0
        self.get_logger().info(f'starting: {self._odom_subscribers()} odom '
                               'subscriber(s)')
        self._make_tick_timer()

    def _make_tick_timer(self) -> None:
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
        p = self._p
        if self._clock_mode:
            period = p['plant.clock_period'] / p['plant.real_time_factor']
            # Pacing restarts from here (also after a live real-time factor change).
            self._pace_wall0 = time.monotonic_ns()
            self._pace_steps0 = self._counts['ticks']
            self._tick_timer = self.create_timer(period, self._clock_tick, clock=self._wall)
        else:
            self._tick_timer = self.create_timer(p['plant.odom_period'], self._follow_tick)
            self._tick_periods = TimerPeriods(self._tick_timer, self.get_clock())

    def _make_diag_timer(self) -> None:
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = None
        period = self._p['plant.diagnostics_period']
        if period > 0.0:
            self._diag_timer = self.create_timer(period, self._publish_diagnostics,
                                                 clock=self._wall)

    def _on_change(self, changed: Dict[str, object]) -> Optional[str]:
        fixed = sorted(set(changed) - set(LIVE))
        if fixed:
            return f'{", ".join(fixed)} read at start-up only; restart the node to change'
        self._p.values.update(changed)
        if 'plant.real_time_factor' in changed and self._started and self._clock_mode:
            self._make_tick_timer()
        if 'plant.diagnostics_period' in changed:
            self._make_diag_timer()
        return None

    # -- commands ------------------------------------------------------------------------
    def _command_time_ns(self) -> int:
        return self._now_ns if self._clock_mode else self.get_clock().now().nanoseconds

    def _on_cmd(self, msg) -> None:
        v, w = unicycle_command(msg)
        if not (math.isfinite(v) and math.isfinite(w)):
            self._reject('non_finite', f'cmd_vel rejected: non-finite v={v}, omega={w}')
            return
        if not twist_is_planar(msg):
            self._reject('non_planar', 'cmd_vel: linear.y/z and angular.x/y ignored '
                         '(a unicycle has only linear.x and angular.z)')
        vmax = self._p['plant.max_speed']
        wmax = self._p['plant.max_turn_rate']
        if abs(v) > vmax or abs(w) > wmax:
            if self._p['plant.limit_mode'] == 'reject':
                self._reject('excessive', f'cmd_vel rejected: v={v}, omega={w} exceeds '
                             f'limits {vmax} m/s, {wmax} rad/s')
                return
            v = math.copysign(min(abs(v), vmax), v)
            w = math.copysign(min(abs(w), wmax), w)
            self._reject('clipped', f'cmd_vel clipped to v={v}, omega={w} (limits {vmax} '
                         f'm/s, {wmax} rad/s)')
        self._cmd = (v, w)
        self._cmd_ns = self._command_time_ns()
        self._counts['commands'] += 1
        if self._stopped_by_timeout:
            self._stopped_by_timeout = False
            self.get_logger().info('cmd_vel resumed')

    # -- integration ---------------------------------------------------------------------
    def _advance(self, t0: int, t1: int) -> None:
        """Integrate from ``t0`` to ``t1`` (ns) with the latest command, cut at its expiry."""
        v, w = self._cmd
        if self._cmd_ns is None:
            active_until = t0
        else:
            timeout = ns_from_sec(self._p['plant.cmd_timeout'])
            active_until = t1 if timeout == 0 else min(t1, self._cmd_ns + timeout)
        if active_until > t0:
            self._pose = propagate(self._pose, v, w, (active_until - t0) * 1e-9)
        if active_until >= t1 and self._cmd_ns is not None:
            self._applied = (v, w)
        else:
            self._applied = (0.0, 0.0)
            if self._cmd_ns is not None and not self._stopped_by_timeout:
                self._stopped_by_timeout = True
                self._counts['timeouts'] += 1
                self.get_logger().info(
                    f'cmd_vel older than {self._p["plant.cmd_timeout"]} s: stopping')

    def steps_owed(self, now_ns: int) -> int:
        """Return the clock steps ``rtf x`` the wall time since the pacing anchor owes now."""
        rtf = self._p['plant.real_time_factor']
        due = int((now_ns - self._pace_wall0) * rtf / self._dt_ns)
        return due - (self._counts['ticks'] - self._pace_steps0)

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        ns = ns_from_stamp(msg.header.stamp)
        if self._newest_estimate_ns is None or ns > self._newest_estimate_ns:
            self._newest_estimate_ns = ns

    def _steps_before_lag(self, now_ns: int) -> Optional[int]:
        """
        Clock steps simulated time may still advance within plant.max_estimate_lag.

        None when there is no bound now: none set, no estimate yet, or the current hold
        outlasted plant.max_hold (released until an estimate is within the bound again).
        """
        if self._lag_ns <= 0 or self._newest_estimate_ns is None:
            return None
        room = (self._newest_estimate_ns + self._lag_ns - self._now_ns) // self._dt_ns
        if room > 0:
            self._hold_since = None
            self._hold_released = False
            return room
        if self._hold_released:
            return None
        if self._hold_since is None:
            self._hold_since = now_ns
        elif now_ns - self._hold_since >= self._hold_limit_ns:
            self._hold_released = True
            self._counts['hold_timeouts'] += 1
            return None
        return 0

    def _clock_tick(self) -> None:
        """Advance the steps the wall time owes (at most max_catch_up_steps), then /clock."""
        now = time.monotonic_ns()
        owed = self.steps_owed(now)
        self._counts['callbacks'] += 1
        if owed <= 0:
            return
        room = self._steps_before_lag(now)
        if room is not None and room < owed:
            # Held: what the wall time owes beyond the room is not owed later (no burst).
            self._pace_steps0 -= owed - room
            owed = room
            if owed == 0:
                self._counts['held_callbacks'] += 1
                return
        period_ns = self._dt_ns / self._p['plant.real_time_factor']
        self._late_max_ns = max(self._late_max_ns, int((owed - 1) * period_ns))
        if owed > self._max_burst:
            # Forget the rest: move the anchor so that exactly max_burst steps are owed.
            skipped = owed - self._max_burst
            self._counts['skipped_steps'] += skipped
            self._pace_steps0 -= skipped
            owed = self._max_burst
        self._counts['catch_up_steps'] += owed - 1
        clock_ns = None
        for _ in range(owed):
            t0 = self._now_ns
            t1 = t0 + self._dt_ns
            self._advance(t0, t1)
            self._now_ns = t1
            self._counts['ticks'] += 1
            if t1 >= self._next_odom_ns:
                self._publish_odom(t1)
                while self._next_odom_ns <= t1:
                    self._next_odom_ns += self._odom_ns
            if self._counts['ticks'] % self._clock_every == 0:
                clock_ns = t1
        if clock_ns is not None:
            self._clock_pub.publish(clock_msg(clock_ns))

    def _follow_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        last = self._last_ns
        if last is not None and now < last:
            self._tick_periods.restart()
        if self._tick_periods.call() is None:
            # the EventsExecutor's duplicate dispatch: no step, no second odometry
            self._counts['early_timer_calls'] += 1
            return
        self._last_ns = now
        if last is not None and now < last:
            self._reject('time_jump', f'node clock jumped back {(last - now) * 1e-9:.3f} s; '
                         'pose kept, integration restarts')
        elif last is not None:
            self._advance(last, now)
        self._now_ns = now
        self._counts['ticks'] += 1
        self._publish_odom(now)

    def _publish_odom(self, ns: int) -> None:
        v, w = self._applied
        self._odom_pub.publish(odometry_msg(stamp_from_ns(ns), self._pose, v, w,
                                            self._frame, self._child))
        self._counts['odom'] += 1

    # -- diagnostics ---------------------------------------------------------------------
    def achieved_real_time_factor(self) -> float:
        """Return simulated seconds per wall second since time started (0 before)."""
        if not (self._started and self._clock_mode):
            return 0.0
        wall = time.monotonic() - self._run_wall0
        return self._now_ns * 1e-9 / wall if wall > 0.0 else 0.0

    def _publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, 'running'
        if not self._started:
            level, message = DiagnosticStatus.WARN, 'waiting for the graph'
        elif self._stopped_by_timeout or self._cmd_ns is None:
            message = 'stopped: no fresh cmd_vel'
        rtf = self.achieved_real_time_factor()
        target = self._p['plant.real_time_factor']
        if self._clock_mode and self._started and self._now_ns > 5 * self._dt_ns \
                and rtf < 0.8 * target:
            level, message = DiagnosticStatus.WARN, (
                f'falling behind: x{rtf:.2f} real time of x{target}')
        values = {'sim_time_s': f'{self._now_ns * 1e-9:.3f}', 'started': self._started,
                  'odom_subscribers': self._odom_subscribers(),
                  'x': f'{self._pose.x:.4f}', 'y': f'{self._pose.y:.4f}',
                  'yaw': f'{self._pose.yaw:.4f}', 'v': self._applied[0],
                  'omega': self._applied[1], 'achieved_real_time_factor': f'{rtf:.3f}',
                  'late_max_ms': f'{self._late_max_ns * 1e-6:.3f}',
                  **self._counts,
                  **self._reject.counts}
        stamp = stamp_from_ns(self._now_ns) if self._clock_mode else \
            self.get_clock().now().to_msg()
        self._diag_pub.publish(diagnostic_array(
            stamp, f'{self.get_fully_qualified_name()}: plant', self._child, level, message,
            values))


def main(argv=None) -> int:
    """Run the plant node until interrupted."""
    return run_node(PlantNode, argv)
