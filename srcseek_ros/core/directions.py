"""
Switching directions at a loop boundary: ``d_est``, ``d_info`` and ``d_joint``.

``lambda`` has two readings (see ALGORITHM.md): ``paper`` is the printed formula
``tr(P) / (tr(P) + c)`` (uncertain estimate -> follow ``d_est``); ``text`` is the reading
that matches the paper's prose, ``c / (tr(P) + c)`` (uncertain -> gather information);
``scaled`` is the text reading made scale-free, ``c s^2 / (tr(P) + c s^2)`` with ``c``
dimensionless and ``s`` the problem's own length (the estimated spread or the loop radius),
so one ``c`` serves a prior of 30 m^2 and one of 400 m^2 alike.

``d_info`` has two readings, ``info_direction``: ``paper`` is ``grad tr J`` (radial for any
isotropic field); ``d_optimal`` is the gradient of ``log det(P^-1 + J(x))``
(:mod:`srcseek_ros.core.information`), which follows the covariance's shape and, with an
estimated field, the full Fisher information of the estimated state.
"""

from dataclasses import dataclass
import math

import numpy as np

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.information import d_optimal, FieldModel, state_covariance

STRATEGIES = ('est', 'info', 'joint')
LAMBDA_MODES = ('paper', 'text', 'scaled')
INFO_DIRECTIONS = ('paper', 'd_optimal')

_EPS = 1e-9


def _unit(v: np.ndarray):
    n = math.hypot(v[0], v[1])
    if not math.isfinite(n) or n < _EPS:
        return None
    return np.array([v[0] / n, v[1] / n])


def d_est(x, s_hat):
    """Return the unit vector from agent to estimate (``None`` if they coincide)."""
    return _unit(np.array([s_hat[0] - x[0], s_hat[1] - x[1]], dtype=float))


def d_info(field: GaussianField, x, s_hat):
    """Return the unit gradient of ``tr J`` at the agent (``None`` where it vanishes)."""
    return _unit(field.fisher_trace_gradient_x(x, s_hat))


def joint_lambda(trace_p: float, c: float, mode: str = 'paper', scale: float = 1.0) -> float:
    """Weight of ``d_est`` in the joint direction (``scale``: the length ``s``, scaled only)."""
    if mode == 'paper':
        return trace_p / (trace_p + c)
    if mode == 'text':
        return c / (trace_p + c)
    if mode == 'scaled':
        cs2 = c * scale * scale
        return cs2 / (trace_p + cs2)
    raise ValueError(f'lambda mode must be one of {LAMBDA_MODES}, got {mode!r}')


@dataclass(frozen=True)
class Direction:
    """A chosen direction with what it was made of."""

    vector: np.ndarray
    strategy: str
    lam: float
    fallback: bool


def information_direction(info_direction: str, field: GaussianField, x, s_hat,
                          trace_p: float, covariance=None, model: FieldModel = None):
    """
    ``d_info`` by ``info_direction``: ``paper`` (``grad tr J``) or ``d_optimal``.

    ``d_optimal`` uses ``covariance`` (2x2 position block; ``tr(P)/2 I`` if absent) and the
    field ``model`` (with standard deviations: the augmented state; absent: ``field``).
    """
    if info_direction == 'paper':
        return d_info(field, x, s_hat)
    if info_direction != 'd_optimal':
        raise ValueError(f'info_direction must be one of {INFO_DIRECTIONS}, '
                         f'got {info_direction!r}')
    if model is None:
        model = FieldModel(field.amplitude, field.sigma, field.noise_variance)
    if covariance is None:
        covariance = np.eye(2) * (max(trace_p, 0.0) / 2.0)
    return d_optimal(model, x, s_hat, state_covariance(covariance, model))


def choose_direction(strategy: str, field: GaussianField, x, s_hat, trace_p: float,
                     c: float = 1.0, lambda_mode: str = 'paper',
                     heading: float = 0.0, info_direction: str = 'paper',
                     covariance=None, model: FieldModel = None,
                     scale: float = 1.0) -> Direction:
    """Direction for the next loop; falls back to ``d_est`` (then the heading) if degenerate."""
    if strategy not in STRATEGIES:
        raise ValueError(f'strategy must be one of {STRATEGIES}, got {strategy!r}')
    de = d_est(x, s_hat)
    fallback = False
    lam = 1.0

    def info():
        return information_direction(info_direction, field, x, s_hat, trace_p, covariance,
                                     model)

    if strategy == 'est':
        d = de
    elif strategy == 'info':
        lam = 0.0
        d = info()
    else:
        lam = joint_lambda(trace_p, c, lambda_mode, scale)
        di = info()
        if di is None:
            d = de
            fallback = True
        elif de is None:
            d = di
        else:
            d = _unit((1.0 - lam) * di + lam * de)
    if d is None:
        d = de
        fallback = True
    if d is None:
        d = np.array([math.cos(heading), math.sin(heading)])
        fallback = True
    return Direction(d, strategy, lam, fallback)
