"""Unicycle kinematics (paper eq. 3), integrated exactly over a constant command."""

from dataclasses import dataclass
import math

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """Wrap an angle to ``[-pi, pi)``."""
    return (a + _PI) % _TWO_PI - _PI


@dataclass(frozen=True)
class Pose2D:
    """Planar pose: position (m) and heading (rad)."""

    x: float
    y: float
    yaw: float

    @property
    def xy(self) -> tuple:
        """Position as an ``(x, y)`` tuple."""
        return (self.x, self.y)


_object_new = object.__new__


def _pose(x: float, y: float, yaw: float) -> Pose2D:
    """
    ``Pose2D(x, y, yaw)`` without the frozen dataclass's ``__init__``.

    The same object (fields in its ``__dict__``, equal, hashed and printed alike) at a third
    of the cost: the frozen ``__init__`` sets each field through ``object.__setattr__``, and
    ``propagate`` makes one pose per control tick.
    """
    p = _object_new(Pose2D)
    d = p.__dict__
    d['x'] = x
    d['y'] = y
    d['yaw'] = yaw
    return p


def propagate(pose: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """Pose after ``dt`` seconds at forward speed ``v`` and turn rate ``omega`` (exact arc)."""
    th = pose.yaw
    if abs(omega) < 1e-9:
        return _pose(pose.x + v * math.cos(th) * dt, pose.y + v * math.sin(th) * dt, th)
    th1 = th + omega * dt
    r = v / omega
    return _pose(pose.x + r * (math.sin(th1) - math.sin(th)),
                 pose.y - r * (math.cos(th1) - math.cos(th)),
                 (th1 + _PI) % _TWO_PI - _PI)
