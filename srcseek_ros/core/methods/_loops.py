"""Shared pieces of the peer seekers: validation, headings, a unit vector, stamped readings."""

from collections import deque
import math
from typing import Deque, Iterable, List, Optional, Tuple

import numpy as np

from srcseek_ros.core.unicycle import wrap_angle

_EPS = 1e-12


def check(prefix: str, checks: Iterable[Tuple[bool, str]]) -> None:
    """Raise ``ValueError('<prefix> <message>')`` for the first failed check."""
    for ok, message in checks:
        if not ok:
            raise ValueError(f'{prefix} {message}')


def motion_checks(speed: float, turn_rate: float, initial_turn: int):
    """Return the checks of the unicycle bounds every method shares."""
    return [(math.isfinite(speed) and speed > 0.0, 'speed must be > 0'),
            (math.isfinite(turn_rate) and turn_rate > 0.0, 'turn_rate must be > 0'),
            (initial_turn in (1, -1), 'initial_turn must be +1 (left) or -1 (right)')]


def unit(v) -> Optional[np.ndarray]:
    """Return ``v`` scaled to length 1, or ``None`` if it is (nearly) zero or not finite."""
    n = math.hypot(v[0], v[1])
    if not math.isfinite(n) or n < _EPS:
        return None
    return np.array([v[0] / n, v[1] / n])


class YawTracker:
    """Unwrapped heading (rad) from a stream of wrapped yaws, and the turn since a mark."""

    def __init__(self):
        """Start with no heading."""
        self.unwrapped: Optional[float] = None
        self._last: Optional[float] = None
        self.ref = 0.0

    def update(self, yaw: float) -> float:
        """Take in the next yaw; return the unwrapped heading."""
        if self.unwrapped is None:
            self.unwrapped = yaw
            self.ref = yaw
        else:
            self.unwrapped += wrap_angle(yaw - self._last)
        self._last = yaw
        return self.unwrapped

    def turned(self, sign: int) -> float:
        """Turn (rad) in the sense ``sign`` since the mark."""
        return sign * (self.unwrapped - self.ref)


class StampedReadings:
    """
    Readings held for a fixed lag after their stamp, then given out with the pose there.

    A reading stamped ``s`` is given out at the first tick ``t`` with ``t - s >= lag +
    dt / 2``: any transport delay up to ``lag`` then hands a method the same readings at
    the same ticks, so its loops are those of the batch, where readings arrive at once.
    The pose at ``s`` is interpolated between the ticks' poses (exact at a tick's time);
    a reading given without a stamp was made at the latest tick.  Readings older than the
    latest one are ignored (counted in :attr:`ignored`).
    """

    def __init__(self, lag: float):
        """Hold readings ``lag`` seconds (0: give them out at the next tick)."""
        self.lag = lag
        self.ignored = 0
        self._pending: Deque[Tuple[float, float]] = deque()
        self._ticks: Deque[Tuple[float, float, float, float]] = deque()
        self._last = -math.inf

    def tick(self, t: float, x: float, y: float, yaw_unwrapped: float) -> None:
        """Record the pose of the tick at ``t`` (unwrapped heading)."""
        self._ticks.append((t, x, y, yaw_unwrapped))
        oldest = self._pending[0][0] if self._pending else self._last
        while len(self._ticks) > 2 and self._ticks[1][0] <= oldest:
            self._ticks.popleft()   # no reading held or to come is older

    def add(self, z: float, t: Optional[float] = None) -> bool:
        """Hold reading ``z`` stamped ``t`` (``None``: the latest tick); False if ignored."""
        if t is None:
            if not self._ticks:
                return False
            t = self._ticks[-1][0]
        if not math.isfinite(t) or t < self._last:
            self.ignored += 1
            return False
        self._last = t
        self._pending.append((t, z))
        return True

    def release(self, now: float, dt: float) -> List[Tuple[float, float, float, float, float]]:
        """Give out ``(stamp, z, x, y, yaw)`` of each reading due at the tick at ``now``."""
        out = []
        while self._pending and now - self._pending[0][0] >= self.lag + 0.5 * dt:
            s, z = self._pending.popleft()
            out.append((s, z, *self._pose_at(s)))
        return out

    def _pose_at(self, s: float) -> Tuple[float, float, float]:
        ticks = self._ticks
        while len(ticks) > 1 and ticks[1][0] <= s:   # later readings are not older
            ticks.popleft()
        t0, x0, y0, a0 = ticks[0]
        if s <= t0 or len(ticks) == 1:
            return x0, y0, a0
        t1, x1, y1, a1 = ticks[1]
        f = (s - t0) / (t1 - t0)
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0), a0 + f * (a1 - a0)
