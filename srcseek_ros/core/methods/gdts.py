"""
GDTS, Gradient Direction Turn Switching (sp2022gradient), as the seed paper describes it.

Taken from the seed paper (introduction and Section III; the GDTS paper itself was not
available): loops of constant curvature; the turn switching event is "crossing the local
gradient estimate direction", the gradient being estimated from the loop's readings.
The seed paper's own method keeps this loop geometry and replaces the gradient by an EKF
estimate, so GDTS runs on the same switched-turn state machine
(:class:`~srcseek_ros.core.guidance.LoopSwitchingGuidance`, the paper's literal rule:
reverse the turn at each switching point, next switching point where the path crosses
the ray from it along the direction) with the direction = the fitted gradient.

Choices the description leaves open, made the way the idea implies:

- the gradient is the slope of a least-squares plane ``z = c + g . (x - x_mean)``
  through the readings of the current loop, extended back to at least the latest
  ``gdts.min_samples`` readings (a short arc alone fixes only the slope along it);
- the first loop ends at its highest reading, as the seed paper's initial loop;
- ``gdts.min_turn_deg`` bounds a loop's planned turn from below (a gradient along the
  heading would otherwise give arcs of zero length);
- stopping: the loop-mean rule (``gdts.stop_patience`` loops without a new best loop
  mean; 0 = never stop: tracking).
- where the fit is degenerate (too few readings, collinear positions, zero slope) the
  direction is the heading (the agent keeps its course).
- readings by stamp: each reading is taken at the position (and turn) the agent had at
  its stamp, belongs to the loop whose stamped boundaries enclose that stamp, and enters
  the fit and the rules ``gdts.reading_lag`` seconds after it
  (:class:`~srcseek_ros.core.methods._loops.StampedReadings`): any transport delay up
  to that lag gives the batch's switching points.

No field model and no estimate are used.
"""

from collections import deque
from dataclasses import dataclass, replace
import math
from typing import Deque, Optional, Sequence, Tuple

import numpy as np

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import (Command, GuidanceConfig, INITIAL_LOOP,
                                       LoopSwitchingGuidance, TWO_PI)
from srcseek_ros.core.methods._loops import (check, motion_checks, StampedReadings, unit,
                                             YawTracker)
from srcseek_ros.core.unicycle import Pose2D

# The direction is handed to the state machine as a point this far along it: ``d_est``
# from anywhere within a tick's travel is then the direction to 1e-7 rad.
_FAR_M = 1e7


@dataclass(frozen=True)
class GdtsConfig:
    """GDTS settings: the shared unicycle bounds and the method's own parameters."""

    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    min_samples: int = 30
    min_turn_deg: float = 30.0
    stop_patience: int = 5
    reading_lag: float = 0.5

    def __post_init__(self):
        check('gdts', motion_checks(self.speed, self.turn_rate, self.initial_turn) + [
            (3 <= self.min_samples <= 100000, 'min_samples must be in [3, 100000]'),
            (0.0 <= self.min_turn_deg < 360.0, 'min_turn_deg must be in [0, 360)'),
            (self.stop_patience >= 0, 'stop_patience must be >= 0 (0 = never stop)'),
            (math.isfinite(self.reading_lag) and 0.0 <= self.reading_lag <= 60.0,
             'reading_lag must be in [0, 60] s')])


def fit_gradient(xy: Sequence[Tuple[float, float]], z: Sequence[float]) -> Optional[np.ndarray]:
    """Slope ``g`` of the least-squares plane through readings ``z`` at positions ``xy``."""
    if len(z) < 3:
        return None
    pts = np.asarray(xy, dtype=float)
    pts = pts - pts.mean(axis=0)
    a = np.column_stack([np.ones(len(z)), pts])
    coef, _, rank, _ = np.linalg.lstsq(a, np.asarray(z, dtype=float), rcond=None)
    if rank < 3 or not np.all(np.isfinite(coef)):
        return None
    return coef[1:]


class _PlaneSums:
    """Running sums of a least-squares plane fit (positions relative to the first one)."""

    def __init__(self):
        self.n = 0
        self.origin = (0.0, 0.0)
        self.s = [0.0] * 8   # x, y, z, xx, xy, yy, xz, yz

    def add(self, x: float, y: float, z: float) -> None:
        if self.n == 0:
            self.origin = (x, y)
        x -= self.origin[0]
        y -= self.origin[1]
        self.n += 1
        for i, v in enumerate((x, y, z, x * x, x * y, y * y, x * z, y * z)):
            self.s[i] += v

    def gradient(self) -> Optional[np.ndarray]:
        """Return the plane's slope, or ``None`` if the positions do not span the plane."""
        n = self.n
        if n < 3:
            return None
        sx, sy, sz, sxx, sxy, syy, sxz, syz = self.s
        cxx, cxy, cyy = sxx - sx * sx / n, sxy - sx * sy / n, syy - sy * sy / n
        bx, by = sxz - sx * sz / n, syz - sy * sz / n
        det = cxx * cyy - cxy * cxy
        if not det > 1e-9 * (cxx + cyy) ** 2:
            return None
        return np.array([(cyy * bx - cxy * by) / det, (cxx * by - cxy * bx) / det])


class GradientDirectionTurnSwitching:
    """Switched-turn loops whose direction is the loop's least-squares field gradient."""

    uses_estimate = False

    def __init__(self, config: GdtsConfig = GdtsConfig(), field: Optional[GaussianField] = None):
        self.config = config
        # The state machine needs a field object only for d_info, which 'est' never uses.
        self._core = LoopSwitchingGuidance(field or GaussianField(), GuidanceConfig(
            strategy='est', switching='literal', min_turn_deg=config.min_turn_deg,
            stop_rule='robust' if config.stop_patience else 'never',
            stop_patience=max(config.stop_patience, 1), speed=config.speed,
            turn_rate=config.turn_rate, initial_turn=config.initial_turn))
        self.reset()

    def reset(self) -> None:
        """Start over with a first loop at the current pose."""
        self._core.reset()
        self._loop = _PlaneSums()
        self._recent: Deque[Tuple[float, float, float]] = deque(maxlen=self.config.min_samples)
        self._readings = StampedReadings(self.config.reading_lag)
        self._yaw = YawTracker()
        self._loop_start: Optional[float] = None
        self._first_max = -math.inf   # the initial loop's highest reading so far, its turn
        self._first_turn = 0.0
        self.gradient: Optional[np.ndarray] = None

    # The state the node and the batch read, from the state machine.
    state = property(lambda self: self._core.state)
    loop = property(lambda self: self._core.loop)
    turn_sign = property(lambda self: self._core.turn_sign)
    stop_reason = property(lambda self: self._core.stop_reason)
    converged = property(lambda self: self._core.converged)
    converged_time = property(lambda self: self._core.converged_time)
    converging_event = property(lambda self: self._core.converging_event)

    def set_estimate(self, position, trace_p: float, **_more) -> None:
        """GDTS uses no estimate (accepted and ignored, so any method can be fed alike)."""

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """Take in a reading stamped ``t`` (``None``: made at the latest pose given to step)."""
        if math.isfinite(z) and not self.converged:
            self._readings.add(z, t)

    def _take(self, stamp: float, z: float, x: float, y: float, yaw: float) -> None:
        """Add a due reading (pose at its stamp) to the fit, its loop and the stop rule."""
        core = self._core
        core.observe(z, stamp)
        if core.state == INITIAL_LOOP:
            # The first loop ends at its highest reading: its turn at the reading's stamp.
            turned = core.turn_sign * (yaw - self._yaw.ref)
            if turned <= TWO_PI and z > self._first_max:
                self._first_max, self._first_turn = z, max(turned, 0.0)
            if self._first_max > -math.inf:
                core.planned_turn = TWO_PI + self._first_turn
        if stamp >= self._loop_start:
            self._loop.add(x, y, z)
        self._recent.append((x, y, z))

    def _fit(self) -> Optional[np.ndarray]:
        if self._loop.n >= self.config.min_samples:
            return self._loop.gradient()
        return fit_gradient([(x, y) for x, y, _ in self._recent],
                            [z for _, _, z in self._recent])

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds from ``pose`` at time ``t``."""
        yaw = self._yaw.update(pose.yaw)
        if self._loop_start is None:
            self._loop_start = t
        self._readings.tick(t, pose.x, pose.y, yaw)
        for reading in self._readings.release(t, dt):
            self._take(*reading)
        if self.converged:
            return Command(0.0, 0.0)
        g = self._fit()
        d = unit(g) if g is not None else None
        self.gradient = d
        if d is None:
            d = np.array([math.cos(pose.yaw), math.sin(pose.yaw)])
        self._core.set_estimate((pose.x + _FAR_M * d[0], pose.y + _FAR_M * d[1]), 0.0)
        command = self._core.step(t, pose, dt)
        if command.events:
            self._loop = _PlaneSums()
            self._loop_start = command.events[-1].time
            command.events = [replace(ev, estimate=None, lam=0.0) for ev in command.events]
        return command

    @property
    def last_event(self):
        """Return the latest switching point."""
        return self._core.last_event
