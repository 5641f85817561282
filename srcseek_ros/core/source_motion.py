"""Source motions of the paper's scenarios (eq. 1): stationary, straight line, circular."""

from dataclasses import dataclass
import math

import numpy as np

MOTIONS = ('stationary', 'straight', 'circular')


@dataclass(frozen=True)
class SourceMotion:
    """
    Deterministic source trajectory ``s(t)``.

    ``circular``: the source starts at ``start`` moving along ``heading`` at ``speed`` and
    turns at ``turn_rate`` (positive = counter-clockwise), so the circle has radius
    ``speed / |turn_rate|`` and its centre lies to the left of the initial heading for a
    counter-clockwise turn.  The paper states neither centre nor sense; these are our
    documented parameters.
    """

    motion: str = 'stationary'
    start: tuple = (23.0, 23.0)
    speed: float = 0.0
    heading: float = 0.0
    turn_rate: float = 0.0

    def __post_init__(self):
        if self.motion not in MOTIONS:
            raise ValueError(f'source motion must be one of {MOTIONS}, got {self.motion!r}')
        if self.speed < 0.0 or not math.isfinite(self.speed):
            raise ValueError(f'source speed must be finite and >= 0, got {self.speed}')
        if self.motion == 'circular' and self.turn_rate == 0.0:
            raise ValueError('circular source motion needs a non-zero turn_rate')
        # Derived once for position_xy (not fields: equality, repr and replace see only the
        # parameters): the same factors its expressions compute at every call.
        sin_h, cos_h = math.sin(self.heading), math.cos(self.heading)
        object.__setattr__(self, '_still', self.motion == 'stationary' or self.speed == 0.0)
        object.__setattr__(self, '_sin_h', sin_h)
        object.__setattr__(self, '_cos_h', cos_h)
        object.__setattr__(self, '_vx', self.speed * cos_h)
        object.__setattr__(self, '_vy', self.speed * sin_h)
        object.__setattr__(self, '_r', self.speed / self.turn_rate
                           if self.motion == 'circular' else 0.0)

    def position(self, t: float) -> np.ndarray:
        """Source position at time ``t`` (s)."""
        return np.array(self.position_xy(t), dtype=float)

    def position_xy(self, t: float) -> tuple:
        """Source position at time ``t`` (s) as plain floats (the loop's cheap form)."""
        x0, y0 = self.start
        if self._still:
            return (float(x0), float(y0))
        if self.motion == 'straight':
            # speed cos(heading) t, as (speed cos(heading)) t
            return (x0 + self._vx * t, y0 + self._vy * t)
        r = self._r
        th = self.heading + self.turn_rate * t
        return (x0 + r * (math.sin(th) - self._sin_h),
                y0 - r * (math.cos(th) - self._cos_h))

    def velocity(self, t: float) -> np.ndarray:
        """Source velocity at time ``t`` (m/s)."""
        if self.motion == 'stationary':
            return np.zeros(2)
        th = self.heading + (self.turn_rate * t if self.motion == 'circular' else 0.0)
        return np.array([self.speed * math.cos(th), self.speed * math.sin(th)])
