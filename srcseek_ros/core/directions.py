"""
Switching directions at a loop boundary: ``d_est``, ``d_info`` and ``d_joint``.

``lambda`` has two readings (see ALGORITHM.md): ``paper`` is the printed formula
``tr(P) / (tr(P) + c)`` (uncertain estimate -> follow ``d_est``); ``text`` is the reading
that matches the paper's prose, ``c / (tr(P) + c)`` (uncertain -> gather information).
"""

from dataclasses import dataclass
import math

import numpy as np

from srcseek_ros.core.field import GaussianField

STRATEGIES = ('est', 'info', 'joint')
LAMBDA_MODES = ('paper', 'text')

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


def joint_lambda(trace_p: float, c: float, mode: str = 'paper') -> float:
    """Weight of ``d_est`` in the joint direction."""
    if mode == 'paper':
        return trace_p / (trace_p + c)
    if mode == 'text':
        return c / (trace_p + c)
    raise ValueError(f'lambda mode must be one of {LAMBDA_MODES}, got {mode!r}')


@dataclass(frozen=True)
class Direction:
    """A chosen direction with what it was made of."""

    vector: np.ndarray
    strategy: str
    lam: float
    fallback: bool


def choose_direction(strategy: str, field: GaussianField, x, s_hat, trace_p: float,
                     c: float = 1.0, lambda_mode: str = 'paper',
                     heading: float = 0.0) -> Direction:
    """Direction for the next loop; falls back to ``d_est`` (then the heading) if degenerate."""
    if strategy not in STRATEGIES:
        raise ValueError(f'strategy must be one of {STRATEGIES}, got {strategy!r}')
    de = d_est(x, s_hat)
    fallback = False
    lam = 1.0
    if strategy == 'est':
        d = de
    elif strategy == 'info':
        lam = 0.0
        d = d_info(field, x, s_hat)
    else:
        lam = joint_lambda(trace_p, c, lambda_mode)
        di = d_info(field, x, s_hat)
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
