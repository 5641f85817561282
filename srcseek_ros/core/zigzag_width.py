"""
The zigzag's width: how far the heading passes the direction ``d`` before switching.

A loop that turns through ``2 theta`` on a circle of radius ``r = u / omega`` advances
``2 r sin(theta)`` along ``d`` in ``2 r theta / u`` seconds, so a zigzag of overshoot
``theta`` advances at ``sin(theta) / theta`` of the speed (60 deg: 0.83, 30 deg: 0.95), and
sweeps ``r (1 - cos(theta))`` across the line of sight: the lateral excitation from which
the estimator learns the bearing.  A wide zigzag is what a lost agent needs and what a
confident one pays for.  Width rules (``guidance.zigzag_width``), each from
``zigzag_min_deg`` (confident) to ``zigzag_angle_deg`` (lost):

- ``fixed``: always ``zigzag_angle_deg``;
- ``adaptive``: by ``tr(P) / (tr(P) + c s^2)`` (``c`` = ``zigzag_c``, ``s`` the scale);
  suits a filter whose ``P`` is honest (the particle filter), not the EKF, whose ``P``
  collapses within seconds while the estimate is still metres off;
- ``bearing``: by ``min(1, (b / b_wide)^2)``, ``b`` the standard deviation of the bearing
  of the estimate seen from the agent (:func:`bearing_sd`), ``b_wide`` =
  ``zigzag_bearing_deg`` (the bearing sd from which the zigzag is at its widest).  Only
  the spread across the line of sight counts, over the distance: far out and confident
  the zigzag narrows, near the source it widens.  The spread is floored at
  ``zigzag_floor x s`` so an over-confident ``P`` (the EKF's) cannot read "confident" near
  the source: with ``zigzag_bearing_deg = zigzag_floor`` rad the zigzag is at its widest
  within ``s`` of the estimate, whatever ``P`` says.  The readings' gradient, and with it
  what a loop can learn of the bearing, is strongest near ``r = s``; far out a heading
  error of a few degrees costs little (its cosine), so that is where narrowing pays.
- ``slope``: by ``min(1, (b / b_wide)^2)`` as ``bearing``, but ``b`` is the heading error
  against the readings' own plane slope over the last ``slope_window_loops`` loops
  (:mod:`~srcseek_ros.core.loop_gradient`): the slope's bearing sd
  (:func:`slope_bearing_sd`) and the angle from it to the steering direction in
  quadrature (:func:`slope_heading_error`), where that slope passes the found test
  (significant, a peak farther than ``found_radius``); elsewhere the widest.  No model
  enters but the noise variance: an estimate whose bearing is biased (the EKF bank's on
  a moving source, docs/BENCHMARKS.md part 6, Session 6) cannot narrow it, and it
  regulates itself: a narrower loop spreads its readings less across the slope, so its
  sd grows and the next loop widens.  Near the peak the slope test fails and the zigzag
  is at its widest, the excitation the terminal estimate needs.  Over two loops the
  slope's direction is too uncertain at a narrow width to pay (docs/BENCHMARKS.md part 6,
  "Session 8"); over four it does, far out where it changes slowly along the path.
"""

import math
from typing import Optional

import numpy as np

ZIGZAG_WIDTHS = ('fixed', 'adaptive', 'bearing', 'slope')


def bearing_sd(agent, estimate, covariance=None, trace_p: float = 0.0,
               floor_m: float = 0.0) -> float:
    """
    Return the standard deviation (rad) of the bearing from ``agent`` to ``estimate``.

    ``sqrt(n^T P n + floor_m^2) / dist``: ``n`` the unit normal to the line of sight,
    ``P`` the 2x2 position ``covariance`` (``tr(P) / 2 I`` when absent), ``floor_m`` a
    least spread (m) across the line of sight.  ``inf`` where the agent is on the
    estimate or the inputs are not finite (nothing is known of the bearing).
    """
    dx = float(estimate[0]) - float(agent[0])
    dy = float(estimate[1]) - float(agent[1])
    dist = math.hypot(dx, dy)
    if not math.isfinite(dist) or dist <= 0.0:
        return math.inf
    nx, ny = -dy / dist, dx / dist
    if covariance is None:
        var_n = max(float(trace_p), 0.0) / 2.0
    else:
        c = np.asarray(covariance, dtype=float)
        cxx, cxy, cyx, cyy = (float(c[0, 0]), float(c[0, 1]), float(c[1, 0]),
                              float(c[1, 1]))
        if not all(math.isfinite(v) for v in (cxx, cxy, cyx, cyy)):
            return math.inf
        var_n = nx * nx * cxx + nx * ny * (cxy + cyx) + ny * ny * cyy
    var_n = max(var_n, 0.0) + floor_m * floor_m
    if not math.isfinite(var_n):
        return math.inf
    return math.sqrt(var_n) / dist


def slope_bearing_sd(gx: float, gy: float, cxx: float, cxy: float, cyy: float,
                     noise_variance: float) -> float:
    """
    Return the standard deviation (rad) of the bearing of a fitted plane slope ``(gx, gy)``.

    The slope's covariance is ``R (X^T X)^-1`` (``cxx, cxy, cyy``, as
    :meth:`~srcseek_ros.core.loop_gradient.PlaneFit.solve` returns them; ``R`` =
    ``noise_variance``); its bearing moves with the part across the slope, so the sd is
    ``sqrt(R n^T (X^T X)^-1 n) / |g|``, ``n`` the unit normal to ``g``.  ``inf`` for a
    zero slope or inputs that are not finite.
    """
    values = (gx, gy, cxx, cxy, cyy, noise_variance)
    if not all(math.isfinite(v) for v in values) or noise_variance <= 0.0:
        return math.inf
    norm = math.hypot(gx, gy)
    if norm <= 0.0:
        return math.inf
    nx, ny = -gy / norm, gx / norm
    var_n = noise_variance * (nx * nx * cxx + 2.0 * nx * ny * cxy + ny * ny * cyy)
    return math.sqrt(max(var_n, 0.0)) / norm


def slope_heading_error(direction, slope, bearing: float) -> float:
    """
    Return the heading error (rad) of ``direction`` against the fitted ``slope``.

    The angle between them and the slope's own bearing sd ``bearing`` in quadrature:
    steering along a well-known slope is confident, along a poorly known one or away
    from it is not.  ``inf`` when ``bearing`` is not finite.
    """
    if not math.isfinite(bearing):
        return math.inf
    a = math.atan2(float(direction[1]), float(direction[0]))
    b = math.atan2(float(slope[1]), float(slope[0]))
    diff = abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)
    return math.hypot(bearing, diff)


def lost_share(width: str, trace_p: float = 0.0, scale: float = 1.0, c: float = 1.0,
               bearing: Optional[float] = None, bearing_wide: float = 1.0) -> float:
    """
    Return how lost the agent is, in ``[0, 1]``: 0 = confident (narrowest), 1 = lost.

    ``fixed`` 1; ``adaptive`` ``tr(P) / (tr(P) + c s^2)``; ``bearing``
    and ``slope`` ``min(1, (b / bearing_wide)^2)`` with ``b`` = ``bearing`` (rad; ``None``
    or infinite: lost).
    """
    if width == 'fixed':
        return 1.0
    if width == 'adaptive':
        cs2 = c * scale * scale
        return trace_p / (trace_p + cs2) if math.isfinite(trace_p) else 1.0
    if width in ('bearing', 'slope'):
        if bearing is None or not math.isfinite(bearing):
            return 1.0
        return min((bearing / bearing_wide) ** 2, 1.0)
    raise ValueError(f'zigzag_width must be one of {ZIGZAG_WIDTHS}, got {width!r}')


def overshoot(min_deg: float, max_deg: float, lost: float) -> float:
    """Return the zigzag's overshoot in rad: ``min_deg`` at ``lost`` 0 to ``max_deg`` at 1."""
    lost = min(max(lost, 0.0), 1.0)
    return math.radians(min_deg + (max_deg - min_deg) * lost)
