"""
Part 7 - the paper's method against its peers: MTS, GDTS, ESC and the FIM gradient.

Every method (``guidance.method``) on the same cells, seeds, unicycle bounds and sensor.
A cell is a source motion (one of the paper's three files) plus a dict of truth
overrides (``{}`` for the paper's cases; the mismatch matrix of REAL_FIELDS.md plugs in as
more cells).  The peers' own parameters are the schema defaults, tuned once on the
stationary paper case (``config/peers_tuned.yaml``, :func:`tune`) and frozen; for a
moving source every method tracks (no stop: the switched-turn config files already say
``stop_rule: never`` there).
"""

import argparse
from dataclasses import dataclass
import itertools
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence

from srcseek_ros.bench.common import (default_config_dir, preset_params, quantiles, rate,
                                      run_tasks, straight_line_time)
from srcseek_ros.core import closed_loop
from srcseek_ros.core.methods import METHODS, uses_estimate
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.scenario import scenario_from

PAPER_CELLS = ({'name': 'stationary', 'motion': 'stationary', 'truth': {}},
               {'name': 'straight', 'motion': 'straight', 'truth': {}},
               {'name': 'circular', 'motion': 'circular', 'truth': {}})
# The stops of the peers, off for a moving source (tracking).
NO_STOP = {'mts.stop_patience': 0, 'gdts.stop_patience': 0, 'fim_gradient.stop_radius': 0.0}
# The tuning grids (stationary paper case); the chosen values are the schema defaults.
TUNING_GRIDS = {
    'mts': {'mts.smoothing_samples': [1, 5, 11], 'mts.stop_patience': [5, 10]},
    'gdts': {'gdts.min_turn_deg': [0.0, 30.0, 60.0]},
    'esc': {'esc.gain': [1.0, 3.0, 10.0], 'esc.highpass_cutoff': [0.5, 1.0],
            'esc.dither_amplitude': [1.0], 'esc.dither_frequency': [0.5]},
    'fim_gradient': {'fim_gradient.approach_weight': [1.5, 3.0],
                     'fim_gradient.heading_gain': [0.3, 1.0],
                     'fim_gradient.stop_radius': [0.0, 1.0]},
}


@dataclass(frozen=True)
class PeerTask:
    """One seeded run of one method in one cell."""

    cell: str
    method: str
    seed: int
    params: dict
    keep_trace: bool = False


def cell_params(config_dir: Path, cell: dict, method: str,
                duration: Optional[float] = None, extra: Optional[dict] = None) -> dict:
    """Resolve the parameters of ``method`` in ``cell`` (truth overrides, frozen tuning)."""
    overrides = {'guidance.method': method, **cell.get('truth', {})}
    if cell['motion'] != 'stationary':
        overrides.update(NO_STOP)
    overrides.update(extra or {})
    return preset_params(config_dir, cell['motion'], 'recommended', overrides, duration)


def run_peer(task: PeerTask) -> dict:
    """Run a task; keep the scalars the table needs (and the path, if asked)."""
    r = closed_loop.run(scenario_from(task.params), seed=task.seed,
                        keep_trace=task.keep_trace)
    t2 = r['time_to_2m_s']
    keys = ('final_distance_m', 'terminal_error_m', 'path_length_m', 'stay_within_3m_share',
            'max_abs_omega_rad_s', 'max_omega_change_rad_s', 'max_speed_change_m_s',
            'stopped_early', 'sim_time_s', 'wall_time_s', 'loops')
    out = {'cell': task.cell, 'method': task.method, 'seed': task.seed, 'time_to_2m_s': t2,
           'time_to_2m_ratio': None if t2 is None else t2 / straight_line_time(task.params),
           **{k: r[k] for k in keys}}
    if task.keep_trace:
        out['path'] = [(row[1], row[2]) for row in r['trace'][::10]]
        out['truth_path'] = [(row[4], row[5]) for row in r['trace'][::10]]
    return out


def summarize(group: List[dict], method: str) -> dict:
    """Summarise the runs of one method in one cell into the part 7 columns."""
    finals = [r['final_distance_m'] for r in group]
    return {
        'runs': len(group),
        'success_rate': rate(d is not None and d <= SUCCESS_DISTANCE_M for d in finals),
        'time_to_2m_ratio': quantiles((r['time_to_2m_ratio'] for r in group),
                                      unreached_inf=True),
        'reached_2m_rate': rate(r['time_to_2m_s'] is not None for r in group),
        'stay_within_3m_share': quantiles(r['stay_within_3m_share'] for r in group),
        'path_length_m': quantiles(r['path_length_m'] for r in group),
        'final_distance_m': quantiles(finals),
        'terminal_error_m': (quantiles(r['terminal_error_m'] for r in group)
                             if uses_estimate(method) else None),
        'max_abs_omega_rad_s': max(r['max_abs_omega_rad_s'] for r in group),
        'max_omega_change_rad_s': quantiles(r['max_omega_change_rad_s'] for r in group),
        'stopped_early_rate': rate(bool(r['stopped_early']) for r in group),
    }


def run_part(config_dir: Path, seeds: List[int], workers,
             duration: Optional[float] = None, cells: Sequence[dict] = PAPER_CELLS,
             methods: Sequence[str] = METHODS, figure_seed: Optional[int] = None) -> dict:
    """Every method in every cell over ``seeds``; rows, and one path per method."""
    figure_seed = seeds[0] if figure_seed is None else figure_seed
    tasks = []
    for cell in cells:
        for method in methods:
            p = cell_params(config_dir, cell, method, duration)
            tasks += [PeerTask(cell['name'], method, s, p,
                               s == figure_seed and cell is cells[0]) for s in seeds]
    runs = run_tasks(run_peer, tasks, workers, 'part 7 runs')
    rows, paths = [], {}
    for cell in cells:
        for method in methods:
            group = [r for r in runs if r['cell'] == cell['name'] and r['method'] == method]
            rows.append({'cell': cell['name'], 'motion': cell['motion'],
                         'truth': cell.get('truth', {}), 'method': method,
                         **summarize(group, method)})
            for r in group:
                if 'path' in r:
                    paths[method] = {'path': r['path'], 'truth_path': r['truth_path'],
                                     'seed': r['seed'], 'cell': cell['name']}
    return {'seeds': list(seeds), 'methods': list(methods), 'cells': [dict(c) for c in cells],
            'rows': rows, 'paths': paths, 'figure_seed': figure_seed,
            'tuning': {m: {k: v for k, v in cell_params(config_dir, cells[0], m).items()
                           if k.startswith(m + '.')} for m in methods if m != 'switched_turn'}}


def plot(part: dict, path: Path) -> None:
    """One trajectory per method on the same seed, and success per method and cell."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.2))
    for method, pr in part['paths'].items():
        xy = list(zip(*pr['path'])) if pr['path'] else ([], [])
        ax.plot(xy[0], xy[1], lw=1.0, label=method)
    for pr in part['paths'].values():
        tx, ty = zip(*pr['truth_path'])
        ax.plot(tx, ty, 'k*', ms=10)
        ax.set_title(f'{pr["cell"]}, seed {pr["seed"]}: one path per method')
        break
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.legend(fontsize=8)
    cells = [c['name'] for c in part['cells']]
    width = 0.8 / max(len(part['methods']), 1)
    for i, method in enumerate(part['methods']):
        vals = [next((r['success_rate'] or 0.0) for r in part['rows']
                     if r['cell'] == c and r['method'] == method) for c in cells]
        bx.bar([k + i * width for k in range(len(cells))], [100 * v for v in vals], width,
               label=method)
    bx.set_xticks([k + 0.4 - width / 2 for k in range(len(cells))])
    bx.set_xticklabels(cells)
    bx.set_ylabel('success (final distance <= 3 m), %')
    bx.set_title(f'success per method, {len(part["seeds"])} seeds')
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tune(config_dir: Path, method: str, seeds: List[int], workers: int,
         grid: Optional[Dict[str, list]] = None) -> List[dict]:
    """Each grid point of ``method`` on the stationary paper case: success and time to 2 m."""
    grid = grid or TUNING_GRIDS[method]
    names = list(grid)
    points = [dict(zip(names, vals)) for vals in itertools.product(*grid.values())]
    tasks = [PeerTask('stationary', method, s,
                      cell_params(config_dir, PAPER_CELLS[0], method, extra=pt))
             for pt in points for s in seeds]
    runs = run_tasks(run_peer, tasks, workers, f'tune {method}')
    out = []
    for i, pt in enumerate(points):
        group = runs[i * len(seeds):(i + 1) * len(seeds)]
        s = summarize(group, method)
        out.append({'params': pt, 'success_rate': s['success_rate'],
                    'time_to_2m_ratio_median': s['time_to_2m_ratio']['median'],
                    'final_distance_median_m': s['final_distance_m']['median']})
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m srcseek_ros.bench.peers --tune METHOD``: print the tuning grid."""
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros.bench.peers')
    ap.add_argument('--tune', choices=sorted(TUNING_GRIDS), required=True)
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args(argv)
    for row in tune(default_config_dir(), args.tune, list(range(args.seeds)), args.workers):
        print(row, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
