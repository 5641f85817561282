"""
Time-stamped pose history, so a measurement can be paired with the pose at its stamp.

A sensor sample and the odometry come on separate streams; the estimator needs the agent
pose at the measurement's own stamp, not the latest pose.  The buffer keeps a bounded,
strictly time-ordered history and answers a lookup with the pose interpolated between the
two neighbouring samples (position linearly, yaw along the shorter arc), or says clearly
why it cannot: empty buffer, stamp before the oldest sample, or stamp after the newest
sample by more than the allowed extrapolation.  Times are in seconds (any consistent unit
works, as long as ``max_extrapolation`` uses the same one).
"""

from bisect import bisect_left
from dataclasses import dataclass
import math
from typing import List, Optional

from srcseek_ros.core.unicycle import Pose2D, wrap_angle

# Outcomes of add().
ADDED = 'added'
REPLACED = 'replaced'
OUT_OF_ORDER = 'out_of_order'
NON_FINITE = 'non_finite'

# Outcomes of lookup().
EXACT = 'exact'
INTERPOLATED = 'interpolated'
EXTRAPOLATED = 'extrapolated'
EMPTY = 'empty'
TOO_OLD = 'too_old'
TOO_NEW = 'too_new'


@dataclass(frozen=True)
class Lookup:
    """Answer to a lookup: ``pose`` is None unless ``ok``; ``gap`` is the distance outside."""

    status: str
    pose: Optional[Pose2D] = None
    gap: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether a pose was found (exact, interpolated or extrapolated)."""
        return self.pose is not None


def interpolate(p0: Pose2D, p1: Pose2D, f: float) -> Pose2D:
    """Pose a fraction ``f`` of the way from ``p0`` to ``p1`` (yaw along the shorter arc)."""
    return Pose2D(p0.x + f * (p1.x - p0.x), p0.y + f * (p1.y - p0.y),
                  wrap_angle(p0.yaw + f * wrap_angle(p1.yaw - p0.yaw)))


class PoseBuffer:
    """Bounded, strictly time-ordered pose history with interpolated lookup."""

    def __init__(self, max_length: int = 400):
        """Hold at most ``max_length`` samples (the oldest are dropped)."""
        if int(max_length) != max_length or max_length < 2:
            raise ValueError(f'pose buffer max_length must be an integer >= 2, got {max_length}')
        self.max_length = int(max_length)
        self._t: List[float] = []
        self._p: List[Pose2D] = []

    def __len__(self) -> int:
        """Return the number of samples held."""
        return len(self._t)

    @property
    def oldest_time(self) -> Optional[float]:
        """Stamp of the oldest sample, None when empty."""
        return self._t[0] if self._t else None

    @property
    def newest_time(self) -> Optional[float]:
        """Stamp of the newest sample, None when empty."""
        return self._t[-1] if self._t else None

    @property
    def newest(self) -> Optional[Pose2D]:
        """Newest pose, None when empty."""
        return self._p[-1] if self._p else None

    def clear(self) -> None:
        """Forget every sample (e.g. after a time jump)."""
        self._t.clear()
        self._p.clear()

    def add(self, t: float, pose: Pose2D) -> str:
        """
        Append a sample; returns ADDED, REPLACED (same stamp), OUT_OF_ORDER or NON_FINITE.

        A sample older than the newest is refused rather than inserted: odometry arrives
        in order, and an old one is a sign of a clock jump or a second publisher.
        """
        if not all(math.isfinite(v) for v in (t, pose.x, pose.y, pose.yaw)):
            return NON_FINITE
        if self._t:
            if t < self._t[-1]:
                return OUT_OF_ORDER
            if t == self._t[-1]:
                self._p[-1] = pose
                return REPLACED
        self._t.append(t)
        self._p.append(pose)
        if len(self._t) > self.max_length:
            del self._t[0]
            del self._p[0]
        return ADDED

    def lookup(self, t: float, max_extrapolation: float = 0.0) -> Lookup:
        """
        Pose at ``t``; beyond the newest sample only up to ``max_extrapolation``.

        Extrapolation continues the motion of the last two samples (position linearly, yaw
        at their rate); with a single sample it holds that pose.
        """
        if not math.isfinite(t):
            raise ValueError(f'lookup time must be finite, got {t}')
        if not self._t:
            return Lookup(EMPTY)
        ts = self._t
        if t < ts[0]:
            return Lookup(TOO_OLD, gap=ts[0] - t)
        if t > ts[-1]:
            gap = t - ts[-1]
            if gap > max_extrapolation:
                return Lookup(TOO_NEW, gap=gap)
            if len(ts) == 1:
                return Lookup(EXTRAPOLATED, self._p[-1], gap)
            t0, t1 = ts[-2], ts[-1]
            return Lookup(EXTRAPOLATED, interpolate(self._p[-2], self._p[-1],
                                                    (t - t0) / (t1 - t0)), gap)
        i = bisect_left(ts, t)
        if ts[i] == t:
            return Lookup(EXACT, self._p[i])
        t0, t1 = ts[i - 1], ts[i]
        return Lookup(INTERPOLATED, interpolate(self._p[i - 1], self._p[i], (t - t0) / (t1 - t0)))
