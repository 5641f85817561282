"""
The position estimate against the readings (``estimator.position_reset_sigmas``).

A filter that estimates the field can explain the readings with a source that is not
there, and then publishes a finite position hundreds of metres or kilometres off while
the agent, steered by the readings, sits on the source (docs/BENCHMARKS.md part 6,
"Session 15": 127 of the 3,900 runs of ``unknown_field.yaml`` ended more than 100 m off,
104 of them within 3 m of the source).  Two ways were traced: the estimated background
climbs to the readings near the peak and the source, no longer needed, drifts away with a
small bump (amplitude x 4: background 48 against a prior of 0 +- 1); or the spread runs
to a plateau hundreds of metres wide centred far off (amplitude x 0.25: sigma 70-210 m).

The rule uses only what the readings themselves show.  The readings show a signal when
the mean of the last :data:`WINDOW` lies more than :data:`SIGNAL_SDS` noise standard
deviations above the lowest such mean so far: the field is positive, so that is the level
above the background and the sensor's bias, whatever the filter believes them to be.  A
source whose signal the agent reads lies within a few spreads of it, so an estimate
farther than ``position_reset_sigmas`` configured spreads (the spread prior's mean, or
``field.sigma`` where the spread is known; not the estimated spread, which runs away with
the position) from the agent is implausible: the estimator goes back to its prior centred
on the agent, an estimated amplitude starting at the readings' level and an estimated
background at their lowest mean, so that it predicts what the agent reads (``recentre``
of each filter and of the bank), and counts it (``position_resets``, on ``/diagnostics``).
Until it fires the check only watches: a run in which it never fires is the same, bit for
bit, as without it.
"""

from collections import deque
import math
from typing import Deque, Optional

# Readings per mean (1 s at the 10 Hz sensor of the paper's files).
WINDOW = 10
# A mean this many noise sds above the lowest mean so far shows a signal.
SIGNAL_SDS = 3.0


class PositionCheck:
    """Says when a position estimate lies farther from the agent than its readings allow."""

    def __init__(self, sigmas: float, spread: float, noise_variance: float):
        """``sigmas`` spreads ``spread`` (m) from the agent; readings' noise variance."""
        if not (math.isfinite(sigmas) and sigmas > 0.0):
            raise ValueError(f'position_reset_sigmas must be finite and > 0, got {sigmas}')
        if not (math.isfinite(spread) and spread > 0.0):
            raise ValueError(f'the spread must be finite and > 0, got {spread}')
        self.distance = sigmas * spread
        self._threshold = SIGNAL_SDS * math.sqrt(noise_variance)
        self._window: Deque[float] = deque(maxlen=WINDOW)
        self._sum = 0.0
        self.lowest = math.inf
        self.level = 0.0

    def observe(self, z: float) -> bool:
        """Take one reading; return whether the readings now show a signal."""
        window = self._window
        if len(window) == WINDOW:
            self._sum -= window[0]
        window.append(z)
        self._sum += z
        if len(window) < WINDOW:
            return False
        mean = self._sum / WINDOW
        if mean < self.lowest:
            self.lowest = mean
        self.level = mean - self.lowest
        return self.level > self._threshold

    def clear(self) -> None:
        """Forget the readings (a new run)."""
        self._window.clear()
        self._sum = 0.0
        self.lowest = math.inf
        self.level = 0.0

    def too_far(self, agent_xy, position) -> bool:
        """Whether ``position`` lies farther from ``agent_xy`` than a signal allows."""
        d = math.hypot(float(position[0]) - float(agent_xy[0]),
                       float(position[1]) - float(agent_xy[1]))
        # not d <= distance: a non-finite position is implausible too
        return not d <= self.distance


def position_check_for(field, config) -> Optional[PositionCheck]:
    """Return the check ``config`` (an EstimatorConfig) asks for, with ``field``'s noise."""
    sigmas = config.position_reset_sigmas
    if sigmas <= 0.0:
        return None
    spread = config.field_model.configured_spread(field.sigma)
    return PositionCheck(sigmas, spread, field.noise_variance)


class PositionResets:
    """
    ``update`` of a filter or a bank: its own ``_update``, then the position check.

    The class sets ``_position_check`` (:func:`position_check_for`) and
    ``position_resets`` when built (its ``reset``), and offers ``_update``, ``position`` and
    ``recentre(xy, level, floor)``.
    """

    _position_check: Optional[PositionCheck]
    position_resets: int

    def update(self, z: float, agent_xy, variance: Optional[float] = None):
        """Fuse ``z`` taken at ``agent_xy`` (``variance`` overrides R once); check."""
        result = self._update(z, agent_xy, variance)
        check = self._position_check
        if check is not None and check.observe(z) and check.too_far(agent_xy, self.position):
            self.position_resets += 1
            self.recentre(agent_xy, check.level, check.lowest)
        return result
