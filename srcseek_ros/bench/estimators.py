"""
Part 5 - the estimator: the paper's EKF against the UKF and the particle filter.

The recommended set-up (config/ as it stands) with strategy ``est`` (``joint`` is ``est``
in this field, part 1), the same seeds for every filter (``estimator.filter``), so runs pair up
seed by seed against the EKF.
Closed-loop figures as in part 1, bounds and consistency as in part 2, and the wall time
of a control step in the benchmark's worker processes.
"""

from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from srcseek_ros.bench.common import (MOTIONS, preset_params, quantiles, rate, run_tasks,
                                      Workers)
from srcseek_ros.bench.table import run_one, RunTask, summarize_group, summarize_limits
from srcseek_ros.core.ekf import FILTERS

STRATEGY = 'est'


def _paired(ekf: List[dict], other: List[dict]) -> dict:
    """Seed-by-seed comparison of another filter's runs with the EKF's."""
    by_seed = {r['seed']: r for r in ekf}
    pairs = [(by_seed[r['seed']], r) for r in other if r['seed'] in by_seed]
    both = [(e['time_to_2m_s'], u['time_to_2m_s']) for e, u in pairs
            if e['time_to_2m_s'] is not None and u['time_to_2m_s'] is not None]
    return {
        'pairs': len(pairs),
        'time_to_2m_over_ekf': quantiles(u / e for e, u in both if e > 0),
        'reaches_2m_sooner_rate': rate(u < e for e, u in both),
        'terminal_error_minus_ekf_m': quantiles(
            u['terminal_error_m'] - e['terminal_error_m'] for e, u in pairs
            if e['terminal_error_m'] is not None and u['terminal_error_m'] is not None),
        'nees_median_over_ekf': quantiles(
            u['limits']['nees_median'] / e['limits']['nees_median'] for e, u in pairs
            if e.get('limits') and u.get('limits') and e['limits']['nees_median'] > 0),
    }


def run_part(config_dir: Path, seeds: List[int], workers: Workers,
             duration: Optional[float] = None, motions: Sequence[str] = MOTIONS) -> dict:
    """Run both filters on every motion; return per-filter summaries and the pairing."""
    tasks = []
    params: Dict[tuple, dict] = {}
    for motion in motions:
        for kind in FILTERS:
            p = preset_params(config_dir, motion, 'recommended', {'estimator.filter': kind},
                              duration)
            params[motion, kind] = p
            tasks += [RunTask(motion, kind, STRATEGY, seed, p, True) for seed in seeds]
    runs = run_tasks(run_one, tasks, workers, 'part 5 runs')
    rows = []
    paired = {}
    for motion in motions:
        groups = {kind: [r for r in runs if r['motion'] == motion and r['preset'] == kind]
                  for kind in FILTERS}
        for kind, group in groups.items():
            dt = params[motion, kind]['guidance.control_period']
            steps = sum(r['sim_time_s'] for r in group) / dt
            wall = sum(r['wall_time_s'] for r in group)
            rows.append({'motion': motion, 'filter': kind, 'strategy': STRATEGY,
                         **summarize_group(group), 'limits': summarize_limits(group),
                         'us_per_step': float(1e6 * wall / steps) if steps else None})
        paired[motion] = {kind: _paired(groups['extended'], groups[kind])
                          for kind in FILTERS if kind != 'extended'}
    return {'seeds': list(seeds), 'strategy': STRATEGY, 'rows': rows, 'paired': paired,
            'filters': list(FILTERS), 'motions': list(motions)}


def cost_ratio(part: dict, kind: str) -> Optional[float]:
    """Median over motions of filter ``kind``'s step time over the EKF's."""
    ratios = []
    for motion in part['motions']:
        t = {r['filter']: r['us_per_step'] for r in part['rows'] if r['motion'] == motion}
        if t.get('extended') and t.get(kind):
            ratios.append(t[kind] / t['extended'])
    return float(np.median(ratios)) if ratios else None
