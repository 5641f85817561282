"""
The coordinated turn of known rate: the motion of the motion bank's turning members.

A constant-velocity state whose velocity turns at ``turn_rate`` (rad/s): over ``dt`` the
position moves by ``[[a, -b], [b, a]] v`` and the velocity becomes ``[[c, -s], [s, c]] v``.
One place for the arithmetic that the float EKF, filterpy's ``F``, the UKF's ``fx`` and
the particles all use.
"""

import math


def turn_coefficients(turn_rate: float, dt: float) -> tuple:
    """
    Return ``(a, b, c, s)`` of a coordinated turn at ``turn_rate`` (rad/s) over ``dt``.

    ``s, c`` are the sine and cosine of ``turn_rate dt``, ``a = s / turn_rate`` and
    ``b = (1 - c) / turn_rate`` (``a = dt``, ``b = 0`` at rate 0: constant velocity).
    """
    if turn_rate == 0.0:
        return dt, 0.0, 1.0, 0.0
    angle = turn_rate * dt
    s, c = math.sin(angle), math.cos(angle)
    return s / turn_rate, (1.0 - c) / turn_rate, c, s


def turned(vx, vy, coefficients: tuple) -> tuple:
    """
    Return ``(dx, dy, vx', vy')``: the position's move and the new velocity of a turn.

    ``vx``, ``vy`` are floats or arrays (a particle cloud); ``coefficients`` are
    :func:`turn_coefficients`'.
    """
    a, b, c, s = coefficients
    return a * vx - b * vy, b * vx + a * vy, c * vx - s * vy, s * vx + c * vy
