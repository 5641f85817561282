"""
MTS, Maxima Turn Switching (upasana2019maxima), as the seed paper describes it.

Taken from the seed paper (introduction and Section III; the MTS paper itself was not
available): the agent drives constant-curvature loops (``agent.speed`` at
``agent.turn_rate``) and "the turn switching event [is] passage through the maximum
signal point of the loop"; the paper's own initial loop is this rule once.

Choices the description leaves open, made the way the idea implies:

- a loop is one full turn (360 deg) of the current circle: only then is its maximum known;
  the agent keeps turning and switches the turn sense as it passes that point again
  (after ``2 pi + theta_max`` of turn; on a circle the same turn angle is the same point),
  at the exact crossing inside the control tick (the tick's turn rate is the time average,
  as in the switched-turn core);
- the maximum is taken over a centred moving average of ``mts.smoothing_samples``
  readings (1 = the raw readings), because a single noisy reading is a poor maximum;
- stopping: when ``mts.stop_patience`` loops in a row set no new best loop maximum
  (0 = never stop: tracking).  The agent then stops on a loop's maximum point.
- readings by stamp: a reading belongs to the loop whose stamped boundaries enclose its
  stamp, at the turn the agent had at that stamp, and enters the rule ``mts.reading_lag``
  seconds after it (:class:`~srcseek_ros.core.methods._loops.StampedReadings`): any
  transport delay up to that lag gives the batch's switching points.  The loop's maximum
  is known once the smoothed reading centred past the full circle is in; if the agent
  has passed the maximum's point again by then, it goes round once more (the switch is
  always at the point, never after it).

No field model and no estimate are used.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Deque, Optional, Tuple

from srcseek_ros.core.guidance import (Command, CONVERGED, INITIAL_LOOP, SEEKING, SwitchEvent,
                                       turn_tick)
from srcseek_ros.core.methods._loops import check, motion_checks, StampedReadings, YawTracker
from srcseek_ros.core.unicycle import Pose2D

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class MtsConfig:
    """MTS settings: the shared unicycle bounds and the method's own parameters."""

    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    smoothing_samples: int = 11
    stop_patience: int = 5
    reading_lag: float = 0.5

    def __post_init__(self):
        check('mts', motion_checks(self.speed, self.turn_rate, self.initial_turn) + [
            (1 <= self.smoothing_samples <= 1001, 'smoothing_samples must be in [1, 1001]'),
            (self.stop_patience >= 0, 'stop_patience must be >= 0 (0 = never stop)'),
            (math.isfinite(self.reading_lag) and 0.0 <= self.reading_lag <= 60.0,
             'reading_lag must be in [0, 60] s')])


class MaximaTurnSwitching:
    """Loops switched at the point of the highest (smoothed) reading of each loop."""

    uses_estimate = False

    def __init__(self, config: MtsConfig = MtsConfig()):
        """Start with a first loop at the first pose given to :meth:`step`."""
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Start over with a first loop at the current pose."""
        self.state = INITIAL_LOOP
        self.loop = 0
        self.turn_sign = self.config.initial_turn
        self.stop_reason = ''
        self.last_event: Optional[SwitchEvent] = None
        self.converged_time: Optional[float] = None
        self.converging_event: Optional[SwitchEvent] = None
        self.extra_rounds = 0   # loops the maximum came in too late for (went round again)
        self._yaw = YawTracker()
        self._readings = StampedReadings(self.config.reading_lag)
        self._loop_start: Optional[float] = None
        self._best = -math.inf
        self._no_improve = 0
        self._new_loop()

    def _new_loop(self) -> None:
        self.planned_turn = math.inf
        self._window: Deque[Tuple[float, float]] = deque(maxlen=self.config.smoothing_samples)
        self._max_z = -math.inf
        self._max_turn = 0.0

    @property
    def converged(self) -> bool:
        """Whether the stopping rule has fired."""
        return self.state == CONVERGED

    def set_estimate(self, position, trace_p: float, **_more) -> None:
        """MTS uses no estimate (accepted and ignored, so any method can be fed alike)."""

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """Take in a reading stamped ``t`` (``None``: made at the latest pose given to step)."""
        if math.isfinite(z) and not self.converged:
            self._readings.add(z, t)

    def _take(self, stamp: float, z: float, yaw: float, turned_now: float) -> None:
        """Add a due reading (heading ``yaw`` at its stamp) to the loop it belongs to."""
        if stamp < self._loop_start or self.planned_turn != math.inf:
            return   # a finished loop's reading, or the loop's maximum is already known
        self._window.append((self.turn_sign * (yaw - self._yaw.ref), z))
        k = self.config.smoothing_samples
        if len(self._window) < k:
            return
        centre = self._window[k // 2][0]
        if centre < TWO_PI:
            mean = sum(v for _, v in self._window) / k
            if mean > self._max_z:
                self._max_z = mean
                self._max_turn = max(centre, 0.0)
            return
        # One full circle seen: switch as the agent passes its maximum again.
        self.planned_turn = TWO_PI + self._max_turn
        while self.planned_turn < turned_now:
            self.planned_turn += TWO_PI
            self.extra_rounds += 1

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds from ``pose`` at time ``t``."""
        if self.converged:
            return Command(0.0, 0.0)
        cfg = self.config
        yaw = self._yaw.update(pose.yaw)
        if self._loop_start is None:
            self._loop_start = t
        self._readings.tick(t, pose.x, pose.y, yaw)
        turned = self._yaw.turned(self.turn_sign)
        for stamp, z, _, _, yaw_s in self._readings.release(t, dt):
            self._take(stamp, z, yaw_s, turned)
        return turn_tick(self, t, pose, dt, cfg.speed, cfg.turn_rate, yaw, turned)

    def _switch(self, t: float, at: Pose2D, yaw_unwrapped: float) -> SwitchEvent:
        self.loop += 1
        z = self._max_z
        if z > self._best:
            self._best, self._no_improve = z, 0
        else:
            self._no_improve += 1
        event = SwitchEvent(t, self.loop, at.xy, at.yaw, (math.cos(at.yaw), math.sin(at.yaw)),
                            0.0, 0.0, TWO_PI, -self.turn_sign, z, None, 0.0, False)
        self.last_event = event
        patience = self.config.stop_patience
        if patience and self._no_improve >= patience:
            self.state = CONVERGED
            self.converged_time, self.converging_event = t, event
            self.stop_reason = f'loop maximum set no new best for {self._no_improve} loops'
            return event
        self.state = SEEKING
        self.turn_sign = -self.turn_sign
        self._yaw.ref = yaw_unwrapped
        self._loop_start = t
        self._new_loop()
        return event
