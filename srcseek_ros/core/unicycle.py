"""Unicycle kinematics (paper eq. 3), integrated exactly over a constant command."""

from dataclasses import dataclass
import math


def wrap_angle(a: float) -> float:
    """Wrap an angle to ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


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


def propagate(pose: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """Pose after ``dt`` seconds at forward speed ``v`` and turn rate ``omega`` (exact arc)."""
    th = pose.yaw
    if abs(omega) < 1e-9:
        return Pose2D(pose.x + v * math.cos(th) * dt, pose.y + v * math.sin(th) * dt, th)
    th1 = th + omega * dt
    r = v / omega
    return Pose2D(pose.x + r * (math.sin(th1) - math.sin(th)),
                  pose.y - r * (math.cos(th1) - math.cos(th)),
                  wrap_angle(th1))
