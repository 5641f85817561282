"""
The field's gradient across the agent's recent loops, from the readings alone (no model).

Near the peak of a smooth field the readings of a loop show no slope: a plane
``z = c + g . (p - p_mean)`` fitted by least squares to readings ``z`` taken at positions
``p`` has ``g`` near zero.  Some metres out they do: a Gaussian of amplitude ``A`` and spread
``sigma`` has slope ``A d / sigma^2 exp(-d^2 / (2 sigma^2))`` at distance ``d`` from its
peak, and its log has slope ``d / sigma^2`` whatever ``A``.  :class:`PlaneFit` keeps the
sums of such a fit (loops are merged by adding them); :func:`refutes_peak` says whether a
fit shows a slope that is both significant against the noise and, against the readings'
own level, implies a peak farther than ``radius``.  Why: the
estimate a filter converges to can be wrong and consistent with the agent that follows it
(the agent circles the estimate, so the estimate is where the agent is); the slope of the
readings is what tells the two apart (docs/BENCHMARKS.md part 6, "Session 7").
"""

import math
from typing import Optional, Tuple


class PlaneFit:
    """Sums of a least-squares plane through readings ``(x, y, z)``; add, merge, solve."""

    __slots__ = ('n', 'sx', 'sy', 'sz', 'sxx', 'sxy', 'syy', 'sxz', 'syz', 'ox', 'oy')

    def __init__(self, origin: Tuple[float, float] = (0.0, 0.0)):
        """Start empty; positions are taken relative to ``origin`` (m), for rounding."""
        self.ox, self.oy = float(origin[0]), float(origin[1])
        self.n = 0
        self.sx = self.sy = self.sz = 0.0
        self.sxx = self.sxy = self.syy = self.sxz = self.syz = 0.0

    def add(self, x: float, y: float, z: float) -> None:
        """Add one reading ``z`` taken at ``(x, y)``."""
        x -= self.ox
        y -= self.oy
        self.n += 1
        self.sx += x
        self.sy += y
        self.sz += z
        self.sxx += x * x
        self.sxy += x * y
        self.syy += y * y
        self.sxz += x * z
        self.syz += y * z

    def merge(self, other: 'PlaneFit') -> None:
        """Add every reading of ``other`` (same origin)."""
        if (other.ox, other.oy) != (self.ox, self.oy):
            raise ValueError('plane fits with different origins cannot be merged')
        for name in ('n', 'sx', 'sy', 'sz', 'sxx', 'sxy', 'syy', 'sxz', 'syz'):
            setattr(self, name, getattr(self, name) + getattr(other, name))

    def solve(self) -> Optional[Tuple[float, float, float, float, float]]:
        """
        Return ``(gx, gy, cxx, cxy, cyy)``: the slope and ``(X^T X)^-1`` of the centred fit.

        ``None`` with fewer than 3 readings or positions on one line (no 2-D slope).
        """
        n = self.n
        if n < 3:
            return None
        mx, my, mz = self.sx / n, self.sy / n, self.sz / n
        a = self.sxx - n * mx * mx
        b = self.sxy - n * mx * my
        d = self.syy - n * my * my
        u = self.sxz - n * mx * mz
        v = self.syz - n * my * mz
        det = a * d - b * b
        if not (det > 1e-9 * max(a * d, 1e-12)):
            return None
        cxx, cxy, cyy = d / det, -b / det, a / det
        return cxx * u + cxy * v, cxy * u + cyy * v, cxx, cxy, cyy

    def centroid(self) -> Optional[Tuple[float, float]]:
        """Return the mean position of the readings (m), ``None`` when empty."""
        if self.n == 0:
            return None
        return self.ox + self.sx / self.n, self.oy + self.sy / self.n


def slope_statistic(fit: PlaneFit, noise_variance: float) -> Optional[Tuple[float, float]]:
    """
    Return ``(|g|, g^T C^-1 g)``: the fitted slope and its chi-square (2 dof), or ``None``.

    ``C = R (X^T X)^-1`` is the slope's covariance with readings of noise variance ``R``.
    """
    s = fit.solve()
    if s is None:
        return None
    gx, gy, cxx, cxy, cyy = s
    det = cxx * cyy - cxy * cxy
    m2 = (cyy * gx * gx - 2.0 * cxy * gx * gy + cxx * gy * gy) / det / noise_variance
    return math.hypot(gx, gy), m2


def peak_distance_bound(fit: PlaneFit, noise_variance: float, offset: float, sigma: float,
                        chi2: float,
                        anisotropy: Tuple[float, float] = (0.0, 0.0)) -> Optional[float]:
    """
    Return the farthest distance (m) from the fit's centroid a peak can lie, by its readings.

    A Gaussian peak ``d`` away has log-slope ``d / sigma^2`` (:func:`implied_distance`), so
    a peak farther than ``sigma^2 e^rho g_max / (z_mean - offset)`` would show a slope
    steeper than ``g_max = |g| + sqrt(chi2 R lambda_max((X^T X)^-1))``, the largest the
    fit allows at chi-square ``chi2`` (``e^rho`` the longest axis of ``exp(-D)``, 1 for an
    isotropic field).  ``None`` with no slope to fit, or readings whose level is not above
    ``offset`` by more than ``chi2`` (1 dof: ``level^2 n / R``): then nothing is bounded.
    """
    s = fit.solve()
    if s is None:
        return None
    level = fit.sz / fit.n - offset
    if level <= 0.0 or level * level * fit.n / noise_variance <= chi2:
        return None
    gx, gy, cxx, cxy, cyy = s
    lam = 0.5 * (cxx + cyy) + math.hypot(0.5 * (cxx - cyy), cxy)
    g_max = math.hypot(gx, gy) + math.sqrt(chi2 * noise_variance * lam)
    stretch = math.exp(math.hypot(float(anisotropy[0]), float(anisotropy[1])))
    return sigma * sigma * stretch * g_max / level


def implied_distance(fit: PlaneFit, offset: float, sigma: float,
                     anisotropy: Tuple[float, float] = (0.0, 0.0)) -> Optional[float]:
    """
    Return the distance (m) from the peak of a Gaussian of spread ``sigma`` the fit implies.

    The log of a Gaussian has gradient ``-(p - p_source) / sigma^2``, whatever its
    amplitude, so ``d = sigma^2 |g| / (z_mean - offset)``, ``offset`` the background and
    the sensor bias: the readings' own level, not an estimated amplitude (which runs away
    when the estimate does).  ``inf`` when the readings do not rise above ``offset``;
    ``None`` when the fit has no slope (too few readings).  An anisotropic field
    (``anisotropy`` = ``(e1, e2)``, :mod:`~srcseek_ros.core.field_model`): the gradient is
    ``-M (p - p_source)``, so the offset is ``sigma^2 exp(-D) g / (z_mean - offset)``.
    """
    s = fit.solve()
    if s is None:
        return None
    level = fit.sz / fit.n - offset
    if level <= 0.0:
        return math.inf
    return sigma * sigma * math.hypot(*_unshaped(s[0], s[1], anisotropy)) / level


def _unshaped(gx: float, gy: float, anisotropy: Tuple[float, float]) -> Tuple[float, float]:
    """Return ``exp(-D) g`` (``g`` itself for an isotropic field, ``D`` = 0)."""
    e1, e2 = float(anisotropy[0]), float(anisotropy[1])
    if e1 == 0.0 and e2 == 0.0:
        return gx, gy
    # exp(-D) = cosh(rho) I - sinh(rho) / rho D
    rho = math.hypot(e1, e2)
    c, sh = math.cosh(rho), math.sinh(rho) / rho
    return (c - sh * e1) * gx - sh * e2 * gy, -sh * e2 * gx + (c + sh * e1) * gy


def implied_offset(fit: PlaneFit, offset: float, sigma: float,
                   anisotropy: Tuple[float, float] = (0.0, 0.0)) -> Optional[Tuple[float, float]]:
    """
    Return the vector (m) from the fit's centroid to the peak its readings imply.

    ``sigma^2 exp(-D) g / (z_mean - offset)`` (:func:`implied_distance` is its length):
    the peak of a Gaussian of spread ``sigma`` (and shape ``anisotropy``) whose log has
    the fitted slope at the centroid.  ``None`` with no slope to fit or readings not above
    ``offset``.
    """
    s = fit.solve()
    level = fit.sz / fit.n - offset if fit.n else 0.0
    if s is None or level <= 0.0:
        return None
    gx, gy = _unshaped(s[0], s[1], anisotropy)
    k = sigma * sigma / level
    return k * gx, k * gy


def refutes_peak(fit: PlaneFit, noise_variance: float, offset: float, sigma: float,
                 radius: float, chi2: float,
                 anisotropy: Tuple[float, float] = (0.0, 0.0)) -> bool:
    """
    Whether the readings show the agent is not within ``radius`` (m) of the field's peak.

    True when the fitted slope is significant (its chi-square above ``chi2``) and the
    distance it implies (:func:`implied_distance`, a Gaussian of spread ``sigma`` above
    ``offset``) exceeds ``radius``.  False when nothing can be said (too few readings).
    """
    stat = slope_statistic(fit, noise_variance)
    if stat is None:
        return False
    return stat[1] > chi2 and implied_distance(fit, offset, sigma, anisotropy) > radius
