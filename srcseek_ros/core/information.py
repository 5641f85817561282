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
``b`` (linear units, block-diagonal covariance: the cross terms are not published), and
the anisotropy ``(e1, e2)`` (``estimator.anisotropy``, the field then
:func:`~srcseek_ros.core.field_model.shaped_gaussian`).  The anisotropy joins the
information state like the other parameters (its elements where their sd is > 0): a loop
that tells the shape apart is worth as much as one that tells the amplitude apart, and
with the shape's uncertainty left out the direction would favour the position alone.  A
model with no anisotropy computes exactly the isotropic expressions of before.
Everything here is analytic; the tests check it against a numeric gradient.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

from srcseek_ros.core.field_model import shaped_gaussian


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
    anisotropy: tuple = (0.0, 0.0)
    anisotropy_sd: tuple = (0.0, 0.0)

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
        for name in ('anisotropy', 'anisotropy_sd'):
            value = getattr(self, name)
            if len(value) != 2 or not all(math.isfinite(v) for v in value) \
                    or (name.endswith('_sd') and min(value) < 0.0):
                raise ValueError(f'field model {name} must be two finite numbers (>= 0 for '
                                 f'standard deviations), got {value!r}')

    @property
    def shaped(self) -> bool:
        """Whether the field is anisotropic or its shape uncertain (the general expressions)."""
        return any(v != 0.0 for v in self.anisotropy + self.anisotropy_sd)

    @property
    def parameter_variances(self) -> np.ndarray:
        """Variances of the estimated field parameters (A, sigma, b), those > 0 only."""
        sds = (self.amplitude_sd, self.sigma_sd, self.background_sd) + tuple(self.anisotropy_sd)
        return np.array([sd * sd for sd in sds if sd > 0.0])

    def _mask(self):
        return [sd > 0.0 for sd in (self.amplitude_sd, self.sigma_sd, self.background_sd)
                + tuple(self.anisotropy_sd)]

    def _shaped(self, x, s):
        rx, ry = float(x[0] - s[0]), float(x[1] - s[1])
        return rx, ry, shaped_gaussian(rx, ry, self.amplitude, self.sigma ** 2,
                                       float(self.anisotropy[0]), float(self.anisotropy[1]))

    def jacobian(self, x, s) -> np.ndarray:
        """``H`` (length n): dh/d(sx, sy), then dh/dA, dh/dsigma, dh/db, dh/de where estimated."""
        if self.shaped:
            _, _, f = self._shaped(x, s)
            g = f.g
            full = [g * f.mr[0], g * f.mr[1], g / self.amplitude, g * f.q / self.sigma, 1.0,
                    -0.5 * g * f.dq[0], -0.5 * g * f.dq[1]]
            return np.array(full[:2] + [v for v, m in zip(full[2:], self._mask()) if m])
        rx, ry = x[0] - s[0], x[1] - s[1]
        r2 = rx * rx + ry * ry
        s2 = self.sigma ** 2
        h = self.amplitude * math.exp(-r2 / (2.0 * s2))
        full = [h * rx / s2, h * ry / s2, h / self.amplitude, h * r2 / (s2 * self.sigma), 1.0]
        return np.array(full[:2] + [v for v, m in zip(full[2:], self._mask()) if m])

    def jacobian_gradient_x(self, x, s) -> np.ndarray:
        """``dH_i / dx`` as an n x 2 matrix (row i: gradient of ``H_i`` in ``x``)."""
        if self.shaped:
            return self._shaped_gradient_x(x, s)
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

    def _shaped_gradient_x(self, x, s) -> np.ndarray:
        """
        :meth:`jacobian_gradient_x` of the anisotropic field.

        With ``g' = -g M r``: ``d(g M r) = g M - g (M r)(M r)^T``, ``d(g / A) = -g M r / A``,
        ``d(g q / sigma) = g (2 - q) M r / sigma``, ``d(-g dq_k / 2) = g dq_k M r / 2 -
        g N_k r / sigma^2``.
        """
        _, _, f = self._shaped(x, s)
        g = f.g
        mr = np.array(f.mr)
        m = self._inverse_shape()
        d_pos = g * m - g * np.outer(mr, mr)
        rows = [d_pos[0], d_pos[1], -g * mr / self.amplitude,
                g * (2.0 - f.q) * mr / self.sigma, np.zeros(2),
                0.5 * g * f.dq[0] * mr - g * np.array(f.nr[0]),
                0.5 * g * f.dq[1] * mr - g * np.array(f.nr[1])]
        return np.array(rows[:2] + [v for v, k in zip(rows[2:], self._mask()) if k])

    def _inverse_shape(self) -> np.ndarray:
        """``M = exp(D) / sigma^2`` as a 2x2 array (M r of unit offsets, by shaped_gaussian)."""
        s2 = self.sigma ** 2
        e1, e2 = float(self.anisotropy[0]), float(self.anisotropy[1])
        cx = shaped_gaussian(1.0, 0.0, 1.0, s2, e1, e2).mr
        cy = shaped_gaussian(0.0, 1.0, 1.0, s2, e1, e2).mr
        return np.array([[cx[0], cy[0]], [cx[1], cy[1]]])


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
