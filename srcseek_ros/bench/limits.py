"""
Part 2 - against the limit: Cramer-Rao bounds of the measurements a run took, and NEES.

The bound is built from the run's own trajectory (``closed_loop.run(keep_trace=True)``):
at every measurement the single-measurement Fisher information
``GaussianField.fisher(x_k, s_k)`` at the agent position ``x_k`` and the *true* source
``s_k`` is accumulated on top of the prior ``P0^-1``.

- ``static``: ``(P0^-1 + sum_k J_k)^-1``, no process noise.  The bound for a stationary
  source (and for a moving one whose motion were known exactly).
- ``rw``: the posterior CRB of the filter's own random-walk model, the recursion
  ``I_0 = P0^-1 + J_0``, ``I_k = (I_{k-1}^-1 + Q)^-1 + J_k`` with ``Q = q dt I``, as the
  EKF predicts.  The bound of any estimator that believes the source random-walks with
  that ``Q``; the true moving sources are deterministic, so for them it is a reference,
  not a strict bound.

The NEES uses the position covariance the trace records after each step.
"""

import math
from typing import Dict, List, Sequence

import numpy as np
from scipy.stats import chi2

from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.scenario import Scenario

NEES_DOF = 2
NEES_LO, NEES_HI = (float(chi2.ppf(0.025, NEES_DOF)), float(chi2.ppf(0.975, NEES_DOF)))


def _inv2(a: float, b: float, c: float) -> tuple:
    """Inverse of the symmetric 2x2 ``[[a, b], [b, c]]`` as ``(a', b', c')``."""
    det = a * c - b * b
    return c / det, -b / det, a / det


def information_bounds(field: GaussianField, trace: Sequence[tuple], p0_var: float,
                       q_step: float) -> Dict[str, List[float]]:
    """``tr`` of the static and random-walk CRBs after each trace row's measurement."""
    sa = sc = ra = rc = 1.0 / p0_var
    sb = rb = 0.0
    out_static: List[float] = []
    out_rw: List[float] = []
    for k, row in enumerate(trace):
        j = field.fisher((row[1], row[2]), (row[4], row[5]))
        ja, jb, jc = float(j[0, 0]), float(j[0, 1]), float(j[1, 1])
        sa, sb, sc = sa + ja, sb + jb, sc + jc
        if k > 0 and q_step > 0.0:
            pa, pb, pc = _inv2(ra, rb, rc)
            ra, rb, rc = _inv2(pa + q_step, pb, pc + q_step)
        ra, rb, rc = ra + ja, rb + jb, rc + jc
        ia, _, ic = _inv2(sa, sb, sc)
        out_static.append(ia + ic)
        ia, _, ic = _inv2(ra, rb, rc)
        out_rw.append(ia + ic)
    return {'static': out_static, 'rw': out_rw}


def nees_series(trace: Sequence[tuple], covariances: Sequence[tuple]) -> List[float]:
    """``e^T P^-1 e`` per trace row, ``e`` = estimate - truth."""
    out = []
    for row, (a, b, c) in zip(trace, covariances):
        ex = row[6] - row[4]
        ey = row[7] - row[5]
        ia, ib, ic = _inv2(a, b, c)
        out.append(ia * ex * ex + 2.0 * ib * ex * ey + ic * ey * ey)
    return out


def run_with_limits(sc: Scenario, seed: int, strategy: str, sample_every: int = 50) -> dict:
    """One closed-loop run and its bound and consistency figures."""
    if abs(sc.measurement_period - sc.control_period) > 1e-12:
        raise ValueError('limits need one measurement per control step '
                         '(sim.measurement_period == guidance.control_period)')
    result = closed_loop.run(sc, seed=seed, strategy=strategy, keep_trace=True)
    trace = result.pop('trace')
    covs = [tuple(row[9:12]) for row in trace]
    est = sc.estimator
    q_step = est.process_noise * sc.measurement_period if est.model == 'random_walk' else 0.0
    bounds = information_bounds(sc.field, trace, sc.estimator.initial_variance, q_step)
    nees = nees_series(trace, covs)
    errors = [math.hypot(r[6] - r[4], r[7] - r[5]) for r in trace]
    inside = [NEES_LO <= v <= NEES_HI for v in nees]
    idx = list(range(0, len(trace), sample_every))
    if trace and idx[-1] != len(trace) - 1:
        idx.append(len(trace) - 1)
    limits = {
        'final_error_m': errors[-1] if errors else None,
        'crb_static_tr_m2': bounds['static'][-1] if trace else None,
        'crb_rw_tr_m2': bounds['rw'][-1] if trace else None,
        'nees_mean': sum(nees) / len(nees) if nees else None,
        'nees_median': float(np.median(nees)) if nees else None,
        'nees_in_band_frac': sum(inside) / len(inside) if inside else None,
        'final_nees': nees[-1] if nees else None,
        'series': {
            't': [trace[i][0] for i in idx],
            'error_m': [errors[i] for i in idx],
            'crb_static_tr_m2': [bounds['static'][i] for i in idx],
            'crb_rw_tr_m2': [bounds['rw'][i] for i in idx],
            'nees': [nees[i] for i in idx],
        },
    }
    result['limits'] = limits
    return result
