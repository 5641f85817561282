"""
Loop-switching guidance: the paper's switched-turn state machine (Section III-A).

The agent turns at a constant rate; at each switching point a direction ``d`` is chosen
(``est``/``info``/``joint``), the turn is reversed and the next switching point is where the
trajectory crosses the ray from that point along ``d``.  Switching is computed from the
geometry, never by watching for a sign change: on a circle turning towards ``d`` the
crossing comes after a turn of exactly ``2|alpha|`` (``alpha`` = angle from heading to
``d``), and after a full turn if the circle bends away.  A control tick that contains a
switch is split at the crossing and commanded with the time-averaged turn rate, so the
heading after the tick is exact and ``|alpha|`` does not drift loop after loop.

Switching modes:

- ``literal``: the paper's rule, always reverse (``min_turn_deg`` optionally bounds the
  planned arc from below so a direction along the heading cannot make it chatter);
- ``zigzag``: turn towards ``d`` and switch once the heading has passed ``d`` by
  ``zigzag_angle_deg`` (a bounded zigzag of guaranteed curvature per loop).

Stopping rules: ``paper`` (stop when the measurement at a switching point is lower than at
the previous one), ``robust`` (stop when the loop-mean measurement has not set a new best
for ``stop_patience`` loops) and ``never`` (tracking).

Loops by stamps.  A measurement given with its stamp (``observe(z, t)``) belongs to the loop
whose stamped boundaries enclose it: loop k holds the samples stamped in ``[t_{k-1}, t_k)``,
``t_k`` the time of its switching point, whatever order or delay they arrive with.  The
stopping rule of a switching point is therefore decided once its loop is complete, when
the first sample stamped at or after ``t_k`` arrives; if it fires, the run converged at
``t_k`` (:attr:`converged_time`, :attr:`converging_event`).  The batch simulator and the
guidance node both feed stamps, so both apply this one rule.  Without stamps
(``observe(z)``) a sample belongs to the loop in progress and the rule is decided at the
switch.
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence

import numpy as np

from srcseek_ros.core.directions import choose_direction, LAMBDA_MODES, STRATEGIES
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.unicycle import Pose2D, propagate, wrap_angle

SWITCHING_MODES = ('literal', 'zigzag')
STOP_RULES = ('paper', 'robust', 'never')
TWO_PI = 2.0 * math.pi

INITIAL_LOOP = 'initial_loop'
SEEKING = 'seeking'
CONVERGED = 'converged'


@dataclass(frozen=True)
class GuidanceConfig:
    """Guidance settings (every one is a parameter in ``config/``)."""

    strategy: str = 'joint'
    lambda_mode: str = 'paper'
    lambda_c: float = 1.0
    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    switching: str = 'literal'
    min_turn_deg: float = 0.0
    zigzag_angle_deg: float = 60.0
    stop_rule: str = 'paper'
    stop_patience: int = 5
    max_switches_per_tick: int = 4

    def __post_init__(self):
        checks = [
            (self.strategy in STRATEGIES, f'strategy must be one of {STRATEGIES}'),
            (self.lambda_mode in LAMBDA_MODES, f'lambda_mode must be one of {LAMBDA_MODES}'),
            (self.switching in SWITCHING_MODES,
             f'switching must be one of {SWITCHING_MODES}'),
            (self.stop_rule in STOP_RULES, f'stop_rule must be one of {STOP_RULES}'),
            (math.isfinite(self.lambda_c) and self.lambda_c > 0.0, 'lambda_c must be > 0'),
            (math.isfinite(self.speed) and self.speed > 0.0, 'speed must be > 0'),
            (math.isfinite(self.turn_rate) and self.turn_rate > 0.0, 'turn_rate must be > 0'),
            (self.initial_turn in (1, -1), 'initial_turn must be +1 (left) or -1 (right)'),
            (0.0 <= self.min_turn_deg < 360.0, 'min_turn_deg must be in [0, 360)'),
            (0.0 < self.zigzag_angle_deg < 180.0, 'zigzag_angle_deg must be in (0, 180)'),
            (self.stop_patience >= 1, 'stop_patience must be >= 1'),
            (self.max_switches_per_tick >= 1, 'max_switches_per_tick must be >= 1'),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f'guidance {message}')


@dataclass(frozen=True)
class SwitchEvent:
    """One switching point: where, which direction was chosen, and why."""

    time: float
    loop: int
    position: tuple
    heading: float
    direction: tuple
    lam: float
    alpha: float
    planned_turn: float
    turn_sign: int
    measurement: float
    estimate: tuple
    trace_p: float
    fallback: bool


@dataclass
class Command:
    """Velocity command for the next control tick."""

    v: float
    omega: float
    events: Sequence[SwitchEvent] = ()


class LoopSwitchingGuidance:
    """The switched-turn state machine; feed it poses, measurements and estimates."""

    def __init__(self, field: GaussianField, config: GuidanceConfig = GuidanceConfig()):
        self.field = field
        self.config = config
        self._stamped = False  # measurements come with stamps (kept across reset)
        self.reset()

    def reset(self) -> None:
        """Start over with the initial loop."""
        self.state = INITIAL_LOOP
        self.loop = 0
        self.turn_sign = self.config.initial_turn
        self.planned_turn = math.inf
        self.direction: Optional[np.ndarray] = None
        self.origin: Optional[tuple] = None
        self.estimate = None
        self.trace_p = math.inf
        self.last_z = math.nan
        self.last_event: Optional[SwitchEvent] = None
        self.stop_reason = ''
        self._yaw_unwrapped = None
        self._last_yaw = None
        self._yaw_ref = 0.0
        self._max_z = -math.inf
        self._max_turn = 0.0
        self._loop_sum = 0.0
        self._loop_n = 0
        self._best_loop_mean = -math.inf
        self._no_improve = 0
        self._prev_switch_z = None
        self._open: List[SwitchEvent] = []  # switching points whose loop is not complete
        self._last_t = -math.inf
        self.converged_time: Optional[float] = None
        self.converging_event: Optional[SwitchEvent] = None

    # -- inputs --------------------------------------------------------------------------
    def set_estimate(self, position: tuple, trace_p: float) -> None:
        """Latest source estimate ``(x, y)`` and ``tr(P)`` of its position block."""
        self.estimate = position
        self.trace_p = trace_p

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """
        Take in a measurement made at the latest pose given to :meth:`step`.

        ``t`` is the measurement's stamp: it assigns the sample to its loop (module
        docstring); samples must come in stamp order (one older than the previous is
        ignored by the stopping rule).
        """
        if not math.isfinite(z):
            return
        if t is not None:
            self._stamped = True
            if t < self._last_t:
                return
            self._last_t = t
            while self._open and t >= self._open[0].time:
                self._close_loop(self._open.pop(0))
                if self.state == CONVERGED:
                    return
        self.last_z = z
        self._loop_sum += z
        self._loop_n += 1
        if self.state == INITIAL_LOOP and self._yaw_unwrapped is not None:
            turned = self._turned()
            if turned <= TWO_PI and z > self._max_z:
                self._max_z = z
                self._max_turn = max(turned, 0.0)
                self.planned_turn = TWO_PI + self._max_turn

    def reconfigure(self, config: GuidanceConfig) -> None:
        """
        Adopt new settings from the next switching point on.

        The loop in progress keeps its planned turn; loop speed, turn rate and the initial
        turn sense cannot change while running (they shape the loop being driven).
        """
        if (config.speed, config.turn_rate, config.initial_turn) != (
                self.config.speed, self.config.turn_rate, self.config.initial_turn):
            raise ValueError('guidance speed, turn_rate and initial_turn cannot change '
                             'while running')
        self.config = config

    @property
    def converged(self) -> bool:
        """Whether the stopping rule has fired."""
        return self.state == CONVERGED

    # -- the tick ------------------------------------------------------------------------
    def _turned(self) -> float:
        return self.turn_sign * (self._yaw_unwrapped - self._yaw_ref)

    def _track_yaw(self, yaw: float) -> None:
        if self._yaw_unwrapped is None:
            self._yaw_unwrapped = yaw
            self._yaw_ref = yaw
        else:
            self._yaw_unwrapped += wrap_angle(yaw - self._last_yaw)
        self._last_yaw = yaw

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds, starting at ``pose`` at time ``t``."""
        if self.state == CONVERGED:
            return Command(0.0, 0.0)
        self._track_yaw(pose.yaw)
        if self.state == INITIAL_LOOP and self.origin is None:
            self.origin = pose.xy
            if self.planned_turn == math.inf:
                self.planned_turn = TWO_PI
        cfg = self.config
        w = cfg.turn_rate
        events: list = []
        left = dt
        turn_integral = 0.0
        virtual = pose
        yaw_virtual = self._yaw_unwrapped
        turned = self._turned()
        while left > 0.0:
            needed = (self.planned_turn - turned) / w
            if needed >= left or len(events) >= cfg.max_switches_per_tick:
                turn_integral += self.turn_sign * left
                break
            needed = max(needed, 0.0)
            virtual = propagate(virtual, cfg.speed, self.turn_sign * w, needed)
            yaw_virtual += self.turn_sign * w * needed
            turn_integral += self.turn_sign * needed
            left -= needed
            event = self._switch(t + dt - left, virtual, yaw_virtual)
            events.append(event)
            if self.state == CONVERGED:
                return Command(0.0, 0.0, events)
            turned = 0.0
        return Command(cfg.speed, w * turn_integral / dt if dt > 0 else 0.0, events)

    # -- switching -----------------------------------------------------------------------
    def _close_loop(self, event: SwitchEvent) -> None:
        """Decide the stop rule of the loop ending at switching point ``event`` (complete)."""
        stop = self._stop_check()
        self._loop_sum = 0.0
        self._loop_n = 0
        if stop:
            self.state = CONVERGED
            self.converged_time = event.time
            self.converging_event = event
            self._open.clear()

    def _stop_check(self) -> bool:
        rule = self.config.stop_rule
        if rule == 'paper':
            z = self.last_z
            prev = self._prev_switch_z
            self._prev_switch_z = z
            if prev is not None and z < prev:
                self.stop_reason = f'measurement at switching point fell ({z:.3f} < {prev:.3f})'
                return True
            return False
        if rule == 'robust':
            if self._loop_n == 0:
                return False
            mean = self._loop_sum / self._loop_n
            if mean > self._best_loop_mean:
                self._best_loop_mean = mean
                self._no_improve = 0
            else:
                self._no_improve += 1
            if self._no_improve >= self.config.stop_patience:
                self.stop_reason = (f'loop-mean measurement set no new best for '
                                    f'{self._no_improve} loops')
                return True
        return False

    def _switch(self, t: float, at: Pose2D, yaw_unwrapped: float) -> SwitchEvent:
        cfg = self.config
        self.loop += 1
        estimate = self.estimate if self.estimate is not None else at.xy
        trace_p = self.trace_p if math.isfinite(self.trace_p) else 0.0
        chosen = choose_direction(cfg.strategy, self.field, at.xy, estimate, trace_p,
                                  cfg.lambda_c, cfg.lambda_mode, at.yaw)
        d = chosen.vector
        alpha = wrap_angle(math.atan2(d[1], d[0]) - at.yaw)
        if cfg.switching == 'literal':
            sign = -self.turn_sign
            toward = alpha * sign > 0.0
            planned = 2.0 * abs(alpha) if toward else TWO_PI
            planned = max(planned, math.radians(cfg.min_turn_deg))
        else:
            sign = (1 if alpha > 0.0 else -1) if alpha != 0.0 else -self.turn_sign
            planned = abs(alpha) + math.radians(cfg.zigzag_angle_deg)
        event = SwitchEvent(t, self.loop, at.xy, at.yaw, (float(d[0]), float(d[1])),
                            chosen.lam, alpha, planned, sign, self.last_z,
                            tuple(estimate), trace_p, chosen.fallback)
        self.last_event = event
        if self._stamped:
            self._open.append(event)  # decided once the loop's last sample is in
        else:
            self._close_loop(event)
            if self.state == CONVERGED:
                return event
        self.state = SEEKING
        self.turn_sign = sign
        self.planned_turn = planned
        self.direction = d
        self.origin = at.xy
        self._yaw_ref = yaw_unwrapped
        return event
