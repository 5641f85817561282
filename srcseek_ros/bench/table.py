"""
Part 1 - the paper's table, statistically; the runs also feed part 2 (limits).

Cells: each source motion under the paper read literally (``paper``; for the stationary
source also ``paper_nostop``) and under the project's recommended preset (config/ as it
stands), each with the three strategies, N seeds each.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from srcseek_ros.bench.common import (finite, preset_params, quantiles, rate, run_tasks,
                                      straight_line_time, STRATEGIES, Workers)
from srcseek_ros.bench.limits import NEES_DOF, run_with_limits
from srcseek_ros.core import closed_loop
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.scenario import scenario_from

# The paper's Table I (terminal estimation error, m; single runs, settings unstated),
# transcribed in /work/shared/design/ALGORITHM.md.
PAPER_TABLE_I = {
    'stationary': {'info': 1.569, 'est': 0.457, 'joint': 0.366},
    'straight': {'info': 1.507, 'est': 2.033, 'joint': 0.265},
    'circular': {'info': 4.761, 'est': 2.946, 'joint': 1.010},
}

CELLS = (('stationary', 'paper'), ('stationary', 'paper_nostop'), ('stationary', 'recommended'),
         ('straight', 'paper'), ('straight', 'recommended'),
         ('circular', 'paper'), ('circular', 'recommended'))


@dataclass(frozen=True)
class RunTask:
    """One seeded run of one cell and strategy."""

    motion: str
    preset: str
    strategy: str
    seed: int
    params: dict
    limits: bool


def cell_key(motion: str, preset: str) -> str:
    """``motion/preset``."""
    return f'{motion}/{preset}'


def run_one(task: RunTask) -> dict:
    """Run a task; keep what the report needs (no trajectory)."""
    sc = scenario_from(task.params)
    if task.limits:
        r = run_with_limits(sc, task.seed, task.strategy)
    else:
        r = closed_loop.run(sc, seed=task.seed, strategy=task.strategy)
    t2 = r['time_to_2m_s']
    out = {
        'motion': task.motion, 'preset': task.preset, 'strategy': task.strategy,
        'seed': task.seed,
        'terminal_error_m': r['terminal_error_m'], 'final_distance_m': r['final_distance_m'],
        'time_to_2m_s': t2,
        'time_to_2m_ratio': None if t2 is None else t2 / straight_line_time(task.params),
        'loops': r['loops'], 'stopped_early': r['stopped_early'],
        'sim_time_s': r['sim_time_s'], 'wall_time_s': r['wall_time_s'],
        'loop_error_m': [s['estimation_error_m'] for s in r['switches']],
        'loop_distance_m': [s['distance_m'] for s in r['switches']],
    }
    if 'limits' in r:
        out['limits'] = r['limits']
    return out


def make_tasks(config_dir: Path, seeds: List[int], limits: bool,
               duration: Optional[float] = None) -> List[RunTask]:
    """Every cell x strategy x seed."""
    tasks = []
    for motion, preset in CELLS:
        p = preset_params(config_dir, motion, preset, duration=duration)
        for strategy in STRATEGIES:
            for seed in seeds:
                tasks.append(RunTask(motion, preset, strategy, seed, p, limits))
    return tasks


def summarize_group(runs: List[dict]) -> dict:
    """Part 1 figures of one cell and strategy."""
    return {
        'runs': len(runs),
        'terminal_error_m': quantiles(r['terminal_error_m'] for r in runs),
        'final_distance_m': quantiles(r['final_distance_m'] for r in runs),
        'success_rate': rate(r['final_distance_m'] is not None
                             and r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in runs),
        'time_to_2m_ratio': quantiles((r['time_to_2m_ratio'] for r in runs),
                                      unreached_inf=True),
        'reached_2m_rate': rate(r['time_to_2m_s'] is not None for r in runs),
        'stopped_early_rate': rate(bool(r['stopped_early']) for r in runs),
        'loops': quantiles(r['loops'] for r in runs),
    }


def _nees_band(n: int) -> tuple:
    from scipy.stats import chi2
    dof = NEES_DOF * n
    return float(chi2.ppf(0.025, dof) / n), float(chi2.ppf(0.975, dof) / n)


def summarize_limits(runs: List[dict]) -> Optional[dict]:
    """Part 2 figures of one cell and strategy: achieved error against the bounds, NEES."""
    lim = [r['limits'] for r in runs if r.get('limits')]
    if not lim:
        return None
    err = finite(x['final_error_m'] for x in lim)
    crb_s = finite(x['crb_static_tr_m2'] for x in lim)
    crb_r = finite(x['crb_rw_tr_m2'] for x in lim)
    rmse = float(np.sqrt(np.mean(err ** 2))) if err.size else None
    bound_s = float(np.sqrt(np.mean(crb_s))) if crb_s.size else None
    bound_r = float(np.sqrt(np.mean(crb_r))) if crb_r.size else None
    ratio_s = [x['final_error_m'] / math.sqrt(x['crb_static_tr_m2']) for x in lim]
    ratio_r = [x['final_error_m'] / math.sqrt(x['crb_rw_tr_m2']) for x in lim]
    final_nees = finite(x['final_nees'] for x in lim)
    lo, hi = _nees_band(len(final_nees)) if final_nees.size else (None, None)
    ens = float(np.mean(final_nees)) if final_nees.size else None
    return {
        'runs': len(lim),
        'rmse_final_error_m': rmse,
        'crb_static_rmse_m': bound_s,
        'crb_rw_rmse_m': bound_r,
        'rmse_over_crb_static': rmse / bound_s if rmse is not None and bound_s else None,
        'rmse_over_crb_rw': rmse / bound_r if rmse is not None and bound_r else None,
        'per_run_error_over_crb_static': quantiles(ratio_s),
        'per_run_error_over_crb_rw': quantiles(ratio_r),
        'nees_time_mean': quantiles(x['nees_mean'] for x in lim),
        'nees_step_median': quantiles(x['nees_median'] for x in lim),
        'nees_in_95_band_frac': quantiles(x['nees_in_band_frac'] for x in lim),
        'final_nees_ensemble_mean': ens,
        'final_nees_band_95': [lo, hi],
        'final_nees_consistent': None if ens is None else bool(lo <= ens <= hi),
    }


def run_part(config_dir: Path, seeds: List[int], workers: Workers, limits: bool,
             duration: Optional[float] = None) -> dict:
    """Run every cell; return runs and per-cell summaries."""
    tasks = make_tasks(config_dir, seeds, limits, duration)
    runs = run_tasks(run_one, tasks, workers, 'part 1/2 runs')
    cells: Dict[str, dict] = {}
    for motion, preset in CELLS:
        key = cell_key(motion, preset)
        p = preset_params(config_dir, motion, preset, duration=duration)
        entry = {'motion': motion, 'preset': preset, 'parameters': _settings(p),
                 'straight_line_time_s': straight_line_time(p), 'strategies': {}}
        for strategy in STRATEGIES:
            group = [r for r in runs if r['motion'] == motion and r['preset'] == preset
                     and r['strategy'] == strategy]
            s = summarize_group(group)
            s['paper_table_i_error_m'] = PAPER_TABLE_I[motion][strategy]
            if limits:
                s['limits'] = summarize_limits(group)
            entry['strategies'][strategy] = s
        cells[key] = entry
    return {'seeds': list(seeds), 'cells': cells, 'runs': runs}


SETTING_NAMES = ('guidance.switching', 'guidance.lambda_mode', 'guidance.lambda_c',
                 'guidance.zigzag_angle_deg', 'guidance.min_turn_deg', 'guidance.stop_rule',
                 'estimator.model', 'estimator.process_noise', 'estimator.known_velocity',
                 'sim.measurement_period', 'sim.duration')


def _settings(p: dict) -> dict:
    return {name: p[name] for name in SETTING_NAMES}
