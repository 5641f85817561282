"""Shared pieces of the peer seekers: heading unwrapping, validation and a unit vector."""

import math
from typing import Iterable, Optional, Tuple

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
