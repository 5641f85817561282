"""
Fisher information of one measurement and the D-optimal direction (REAL_FIELDS.md).

The information a measurement at agent position ``x`` adds to an estimate with covariance
``P`` is, in log-determinant terms (D-optimal design),
``log det(P^-1 + J(x)) = log det P^-1 + log(1 + H P H^T / R)`` (matrix determinant lemma,
``J = H^T R^-1 H``, ``H = dh/dtheta`` the 1 x n measurement Jacobian with respect to the
estimated state ``theta``).  Its gradient in ``x`` is the direction the next loop gains
most information along.  For an isotropic ``P`` it is radial (like the paper's
``grad tr J``); for an elongated ``P`` it turns towards ``P``'s major axis, and with an
estimated amplitude, spread and background the state grows and the direction moves off
``d_est``.

State: the source position ``(sx, sy)``, followed - when a field estimate with standard
deviations is given - by the amplitude ``A``, the spread ``sigma`` and the background
``b`` (linear units, block-diagonal covariance: the cross terms are not published).
Everything here is analytic; the tests check it against a numeric gradient.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class FieldModel:
    """What guidance believes of the field: ``b + A exp(-|x - s|^2 / (2 sigma^2))``."""

    amplitude: float
    sigma: float
    noise_variance: float
    background: float = 0.0
    amplitude_sd: float = 0.0
    sigma_sd: float = 0.0
    background_sd: float = 0.0

    def __post_init__(self):
        for name in ('amplitude', 'sigma', 'noise_variance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'field model {name} must be finite and > 0, got {value}')
        for name in ('background', 'amplitude_sd', 'sigma_sd', 'background_sd'):
            value = getattr(self, name)
            if not math.isfinite(value) or (name.endswith('_sd') and value < 0.0):
                raise ValueError(f'field model {name} must be finite (and >= 0 for a '
                                 f'standard deviation), got {value}')

    @property
    def parameter_variances(self) -> np.ndarray:
        """Variances of the estimated field parameters (A, sigma, b), those > 0 only."""
        sds = (self.amplitude_sd, self.sigma_sd, self.background_sd)
        return np.array([sd * sd for sd in sds if sd > 0.0])

    def _mask(self):
        return [sd > 0.0 for sd in (self.amplitude_sd, self.sigma_sd, self.background_sd)]

    def jacobian(self, x, s) -> np.ndarray:
        """``H`` (length n): dh/d(sx, sy), then dh/dA, dh/dsigma, dh/db where estimated."""
        rx, ry = x[0] - s[0], x[1] - s[1]
        r2 = rx * rx + ry * ry
        s2 = self.sigma ** 2
        h = self.amplitude * math.exp(-r2 / (2.0 * s2))
        full = [h * rx / s2, h * ry / s2, h / self.amplitude, h * r2 / (s2 * self.sigma), 1.0]
        return np.array(full[:2] + [v for v, m in zip(full[2:], self._mask()) if m])

    def jacobian_gradient_x(self, x, s) -> np.ndarray:
        """``dH_i / dx`` as an n x 2 matrix (row i: gradient of ``H_i`` in ``x``)."""
        r = np.array([x[0] - s[0], x[1] - s[1]], dtype=float)
        r2 = float(r @ r)
        s2 = self.sigma ** 2
        h = self.amplitude * math.exp(-r2 / (2.0 * s2))
        d_pos = (h / s2) * (np.eye(2) - np.outer(r, r) / s2)
        rows = [d_pos[0], d_pos[1],
                -h * r / (s2 * self.amplitude),
                (h / (s2 * self.sigma)) * (2.0 - r2 / s2) * r,
                np.zeros(2)]
        return np.array(rows[:2] + [v for v, m in zip(rows[2:], self._mask()) if m])


def state_covariance(position_covariance, model: FieldModel) -> np.ndarray:
    """Block-diagonal covariance of the state: position block, then the field parameters."""
    p = np.asarray(position_covariance, dtype=float).reshape(2, 2)
    extra = model.parameter_variances
    n = 2 + len(extra)
    out = np.zeros((n, n))
    out[:2, :2] = p
    out[2:, 2:] = np.diag(extra)
    return out


def information_gain(model: FieldModel, x, s, covariance) -> float:
    """``log(1 + H P H^T / R)``: how much one measurement at ``x`` shrinks ``det P``."""
    p = np.asarray(covariance, dtype=float)
    hv = model.jacobian(x, s)
    return math.log1p(float(hv @ p @ hv) / model.noise_variance)


def information_gain_gradient_x(model: FieldModel, x, s, covariance) -> np.ndarray:
    """Analytic ``grad_x log(1 + H P H^T / R)``."""
    p = np.asarray(covariance, dtype=float)
    hv = model.jacobian(x, s)
    dh = model.jacobian_gradient_x(x, s)
    g = float(hv @ p @ hv) / model.noise_variance
    return (2.0 / model.noise_variance) * (dh.T @ (p @ hv)) / (1.0 + g)


def d_optimal(model: FieldModel, x, s_hat, covariance) -> Optional[np.ndarray]:
    """Return the unit D-optimal direction at ``x`` (``None`` where the gradient vanishes)."""
    grad = information_gain_gradient_x(model, x, s_hat, covariance)
    n = math.hypot(grad[0], grad[1])
    if not math.isfinite(n) or n < 1e-12:
        return None
    return grad / n
