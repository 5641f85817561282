"""
Part 7 - the paper's method against its peers: MTS, GDTS, ESC and the FIM gradient.

Every method (``guidance.method``) on the same cells, seeds, unicycle bounds and sensor.
A cell is a source motion (one of the paper's three files) plus a dict of truth
overrides (``{}`` for the paper's cases; the mismatch matrix of REAL_FIELDS.md plugs in as
more cells).  The peers' own parameters are the schema defaults, tuned once on the
stationary paper case (``config/peers_tuned.yaml``, :func:`tune`) and frozen; for a
moving source every method tracks (no stop: the switched-turn config files already say
``stop_rule: never`` there).

A row may also be the paper's method run from another params file of ``config/``,
named ``switched_turn (FILE)`` (:func:`config_row`; on the command line ``--methods
unknown_field.yaml``): it runs in the world of part 6's :func:`mismatch.cell_params`
for that file (the paper's source, start, truth and sensor mean; the file's own model,
priors, estimator and guidance, its own stop rule), which is the peers' world of the
same cell (``test_bench_peers``).  :data:`UNKNOWN_FIELD_ROW` is the paper's method
with the real-fields estimator (``config/unknown_field.yaml``).

Runs can be logged one JSON line each as they finish (``--runs-log``); a later call
with the same log reuses every run whose parameters and seed are unchanged, so a
stopped measurement loses nothing.
"""

import argparse
from dataclasses import dataclass
import hashlib
import itertools
import json
import math
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.bench.common import (default_config_dir, MOTIONS, preset_params, quantiles,
                                      rate, run_tasks, straight_line_time)
from srcseek_ros.core import closed_loop
from srcseek_ros.core.methods import METHODS, uses_estimate
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.params import load_yaml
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
    # dither a w <= 0.6 rad/s = agent.turn_rate (a w > turn_rate saturates the dither
    # itself; w = 1 and 2 rad/s were worse in every point tried, docs/BENCHMARKS.md part 7)
    'esc': {'esc.reading': ['raw', 'log'], 'esc.gain': [3.0, 10.0, 30.0],
            'esc.highpass_cutoff': [0.5, 1.0], 'esc.dither_amplitude': [0.6, 1.0],
            'esc.dither_frequency': [0.5]},
    # approach_weight 0 is the pure law (the information gradient alone)
    'fim_gradient': {'fim_gradient.approach_weight': [0.0, 1.5, 3.0],
                     'fim_gradient.heading_gain': [0.3, 1.0],
                     'fim_gradient.stop_radius': [1.0]},
}


# A row that runs the paper's method from a params file of config/: 'switched_turn (FILE)'.
CONFIG_ROW_PREFIX = 'switched_turn ('
UNKNOWN_FIELD_ROW = CONFIG_ROW_PREFIX + mismatch.UNKNOWN_FIELD + ')'
# The world of a paper cell, as a part 6 cell: the matched one.
MATCHED = mismatch.Cell('amplitude', 1.0)


def config_row(name: str) -> str:
    """Return the row of the paper's method run from params file ``name`` of ``config/``."""
    return f'{CONFIG_ROW_PREFIX}{Path(name).name})'


def row_config(row: str) -> Optional[str]:
    """Return the params file of a :func:`config_row` row (``None`` for a method's own row)."""
    if row.startswith(CONFIG_ROW_PREFIX) and row.endswith(')'):
        return row[len(CONFIG_ROW_PREFIX):-1]
    return None


def row_method(row: str) -> str:
    """Return the guidance method of a row (``switched_turn`` for a config row)."""
    return 'switched_turn' if row_config(row) is not None else row


def parse_rows(text: str) -> List[str]:
    """Return the rows named in a comma-separated list (a ``*.yaml`` name is a config row)."""
    rows = []
    for name in (n.strip() for n in text.split(',')):
        if not name:
            continue
        if name.endswith('.yaml'):
            name = config_row(name)
        elif name not in METHODS and row_config(name) is None:
            raise ValueError(f'unknown method {name!r}: use one of {", ".join(METHODS)} '
                             'or a params file of config/ (e.g. unknown_field.yaml)')
        rows.append(name)
    return rows


def cell_of(cell: dict) -> mismatch.Cell:
    """Return the part 6 cell whose world ``cell`` is (a paper cell: the matched one)."""
    key = cell.get('key')
    if key is None:
        if cell.get('truth'):
            raise ValueError(f'cell {cell["name"]!r} has truth overrides but no part 6 key')
        return MATCHED
    return mismatch.select_cells([key])[0]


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
    """
    Resolve the parameters of row ``method`` in ``cell`` (truth overrides, frozen tuning).

    A :func:`config_row` resolves to part 6's :func:`mismatch.cell_params` of its file in
    the cell's world, with its own filter, for the paper file's duration (unless given).
    """
    config = row_config(method)
    if config is not None:
        path = str(Path(config_dir) / config)
        if duration is None:
            duration = float(preset_params(config_dir, cell['motion'], 'recommended')
                             ['sim.duration'])
        kind = str(load_scenario_params(path, {})['estimator.filter'])
        p = mismatch.cell_params(config_dir, path, cell['motion'], cell_of(cell), kind,
                                 duration)
        if p['guidance.method'] != 'switched_turn' or extra:
            p = load_scenario_params(path, {**p, 'guidance.method': 'switched_turn',
                                            **(extra or {})})
        return p
    overrides = {'guidance.method': method, **cell.get('truth', {})}
    if cell['motion'] != 'stationary':
        overrides.update(NO_STOP)
    overrides.update(extra or {})
    return preset_params(config_dir, cell['motion'], 'recommended', overrides, duration)


def mismatch_cells(config_dir: Path, motions: Sequence[str] = ('stationary',),
                   keys: Optional[Sequence[str]] = None) -> List[dict]:
    """
    Return the mismatch matrix of part 6 (``bench/mismatch.py``) as part 7 cells.

    The cell definitions are part 6's (:data:`~srcseek_ros.bench.mismatch.CELLS`,
    :func:`~srcseek_ros.bench.mismatch.world_overrides`); the matched world (amplitude x1,
    sigma x1, background 0 %) is left out: it is the paper cell of the same motion.
    """
    out = []
    for motion in motions:
        paper = preset_params(config_dir, motion, 'recommended')
        for cell in mismatch.select_cells(keys):
            truth = mismatch.world_overrides(paper, cell)
            if cell.group in ('amplitude', 'sigma', 'background') and \
                    cell.value == (0.0 if cell.group == 'background' else 1.0):
                continue
            out.append({'name': cell.key if motion == 'stationary' else f'{motion} {cell.key}',
                        'motion': motion, 'truth': truth, 'label': cell.label,
                        'key': cell.key})
    return out


def orbit(config_dir: Path, method: str, seeds: List[int], last_s: float = 200.0,
          extra: Optional[dict] = None) -> dict:
    """
    Measure where ``method`` ends up on the stationary paper case: its terminal orbit.

    Per seed, over the last ``last_s`` seconds: the smallest, median and largest distance
    to the source and (methods with an estimate) the median estimation error; and over
    the whole run the median |sin| of the angle between the heading and the line to the
    estimate (0 = the agent moves straight at or away from its estimate: readings along
    one line, no cross-track information).  Medians over seeds.
    """
    p = cell_params(config_dir, PAPER_CELLS[0], method, extra=extra)
    dt = float(p['guidance.control_period'])
    rows = []
    for seed in seeds:
        tr = closed_loop.run(scenario_from(p), seed=seed, keep_trace=True)['trace']
        tail = tr[-max(2, int(round(last_s / dt))):]
        d = np.array([math.hypot(r[1] - r[4], r[2] - r[5]) for r in tail])
        row = {'seed': seed, 'min_m': float(d.min()), 'median_m': float(np.median(d)),
               'max_m': float(d.max())}
        if uses_estimate(row_method(method)):
            row['error_m'] = float(np.median([math.hypot(r[6] - r[4], r[7] - r[5])
                                              for r in tail]))
            cross = [abs(math.sin(math.atan2(r[7] - r[2], r[6] - r[1]) - r[3])) for r in tr]
            row['cross_track'] = float(np.median([c for c in cross if math.isfinite(c)]))
        rows.append(row)
    keys = [k for k in rows[0] if k != 'seed']
    return {'method': method, 'last_s': last_s, 'seeds': list(seeds), 'runs': rows,
            'median': {k: float(np.median([r[k] for r in rows])) for k in keys}}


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
                             if uses_estimate(row_method(method)) else None),
        'max_abs_omega_rad_s': max(r['max_abs_omega_rad_s'] for r in group),
        'max_omega_change_rad_s': quantiles(r['max_omega_change_rad_s'] for r in group),
        'stopped_early_rate': rate(bool(r['stopped_early']) for r in group),
    }


def params_digest(params: dict) -> str:
    """
    Return a short digest of resolved parameters (a logged run is reused only if equal).

    With :data:`~srcseek_ros.core.closed_loop.FIGURES_VERSION`: a run logged before the
    figures of a run changed meaning is not reused.
    """
    text = json.dumps({'params': params, 'figures': closed_loop.FIGURES_VERSION},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class LoggedRun:
    """:func:`run_peer` that appends each result to a JSON-lines log as it finishes."""

    path: Optional[str] = None

    def __call__(self, task: PeerTask) -> dict:
        """Run ``task``; append ``{cell, method, seed, digest, result}`` to the log."""
        result = run_peer(task)
        if self.path:
            line = json.dumps({'cell': task.cell, 'method': task.method, 'seed': task.seed,
                               'digest': params_digest(task.params),
                               'keep_trace': task.keep_trace, 'result': result})
            with open(self.path, 'a') as fh:
                fh.write(line + '\n')
        return result


def read_runs_log(path: Optional[Path]) -> Dict[tuple, dict]:
    """Return the logged runs by ``(cell, method, seed, digest, keep_trace)`` (last wins)."""
    out: Dict[tuple, dict] = {}
    if path is None or not Path(path).exists():
        return out
    for line in Path(path).read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue   # a line cut short by a stop
        out[(r['cell'], r['method'], r['seed'], r['digest'], r['keep_trace'])] = r['result']
    return out


def build_tasks(config_dir: Path, seeds: List[int], cells: Sequence[dict],
                methods: Sequence[str], duration: Optional[float] = None,
                figure_seed: Optional[int] = None) -> List[PeerTask]:
    """Every row ``methods`` (methods or config rows) in every cell over ``seeds``."""
    figure_seed = seeds[0] if figure_seed is None else figure_seed
    tasks = []
    for cell in cells:
        for method in methods:
            p = cell_params(config_dir, cell, method, duration)
            tasks += [PeerTask(cell['name'], method, s, p,
                               s == figure_seed and cell is cells[0]) for s in seeds]
    return tasks


def run_part(config_dir: Path, seeds: List[int], workers,
             duration: Optional[float] = None, cells: Sequence[dict] = PAPER_CELLS,
             methods: Sequence[str] = METHODS, figure_seed: Optional[int] = None,
             runs_log: Optional[Path] = None) -> dict:
    """
    Every row in every cell over ``seeds``; rows, and one path per row.

    With ``runs_log`` every run is appended to that JSON-lines file as it finishes, and
    runs already there (same cell, row, seed and parameters) are not run again.
    """
    figure_seed = seeds[0] if figure_seed is None else figure_seed
    tasks = build_tasks(config_dir, seeds, cells, methods, duration, figure_seed)
    logged = read_runs_log(runs_log)
    keys = [(t.cell, t.method, t.seed, params_digest(t.params), t.keep_trace) for t in tasks]
    todo = [t for t, k in zip(tasks, keys) if k not in logged]
    if runs_log is not None:
        print(f'[part 7] {len(tasks) - len(todo)} of {len(tasks)} runs from {runs_log}',
              file=sys.stderr, flush=True)
    fresh = iter(run_tasks(LoggedRun(None if runs_log is None else str(runs_log)), todo,
                           workers, 'part 7 runs'))
    runs = [logged[k] if k in logged else next(fresh) for k in keys]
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
    configs = {m: config_files(config_dir, m) for m in methods if row_config(m) is not None}
    return {'seeds': list(seeds), 'methods': list(methods), 'cells': [dict(c) for c in cells],
            'rows': rows, 'paths': paths, 'figure_seed': figure_seed,
            'tuning': {m: {k: v for k, v in cell_params(config_dir, cells[0], m).items()
                           if k.startswith(m + '.')} for m in methods
                       if m != 'switched_turn' and row_config(m) is None},
            **({'config_rows': configs} if configs else {})}


def config_files(config_dir: Path, row: str) -> dict:
    """Return which version of a config row's file ran: its path and git blob hash."""
    path = Path(config_dir) / row_config(row)
    data = path.read_bytes()
    blob = hashlib.sha1(b'blob %d\0' % len(data) + data).hexdigest()
    return {'file': str(path.resolve()), 'git_blob': blob}


def plot(part: dict, path: Path) -> None:
    """One trajectory per method on the same seed, and success against mismatch per method."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.8))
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
    # success against mismatch: the paper cells, then the matrix cells (every block, a row
    # taken from the first block that has it: a row added over fewer seeds shows too)
    blocks = ([part['matrix']] if part.get('matrix') else []) + list(
        part.get('more_matrices', []))
    rows = list(part['rows']) + [r for b in blocks for r in b['rows']]
    cells = list(dict.fromkeys([c['name'] for c in part['cells']]
                               + [c['name'] for b in blocks for c in b['cells']]))
    for method in part['methods']:
        vals = [next((100 * (r['success_rate'] or 0.0) for r in rows
                      if r['cell'] == c and r['method'] == method), float('nan'))
                for c in cells]
        bx.plot(range(len(cells)), vals, 'o-', ms=4, lw=1.0, label=method)
    if blocks:
        bx.axvline(len(part['cells']) - 0.5, color='0.6', lw=0.8, ls='--')
    bx.set_xticks(range(len(cells)))
    bx.set_xticklabels(cells, rotation=60, ha='right', fontsize=7)
    bx.set_ylim(-5, 105)
    bx.set_ylabel('success (final distance <= 3 m), %')
    matrix_seeds = ' / '.join(dict.fromkeys(str(len(b['seeds'])) for b in blocks))
    bx.set_title(f'success per method: paper cells {len(part["seeds"])} seeds'
                 + (f', mismatch cells {matrix_seeds}' if matrix_seeds else ''))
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
                    'final_distance_median_m': s['final_distance_m']['median'],
                    # why a method fails: never arrives, or arrives and does not stay
                    'reached_2m_rate': s['reached_2m_rate'],
                    'stay_within_3m_share_median': s['stay_within_3m_share']['median'],
                    'terminal_error_median_m': (s['terminal_error_m'] or {}).get('median')})
    return out


def union_rows(a: Sequence[str], b: Sequence[str]) -> List[str]:
    """Return the rows of ``a`` and ``b``: the methods in :data:`METHODS` order, then the rest."""
    out = list(a) + [m for m in b if m not in a]
    return sorted(out, key=lambda m: METHODS.index(m) if m in METHODS else len(METHODS))


def merge_rows(old: dict, new: dict, order: Sequence[str] = ()) -> dict:
    """
    ``old`` with the rows of ``new`` (same seeds) in place of its rows of the same cell and row.

    Cells and rows (``methods``) are the union; cells in ``order`` (names) come first, in
    that order.  A block's seeds must match: rows over other seeds are not comparable.
    """
    if old['seeds'] != new['seeds']:
        raise ValueError(f'cannot merge rows over seeds {new["seeds"]} into rows over '
                         f'{old["seeds"]}')
    ran = {(r['cell'], r['method']) for r in new['rows']}
    rows = [r for r in old['rows'] if (r['cell'], r['method']) not in ran] + new['rows']
    names = [c['name'] for c in old['cells']]
    cells = list(old['cells']) + [c for c in new['cells'] if c['name'] not in names]
    order = list(order)
    cells.sort(key=lambda c: order.index(c['name']) if c['name'] in order else len(order))
    methods = union_rows(old.get('methods', []), new.get('methods', []))
    cell_rank = {c['name']: i for i, c in enumerate(cells)}
    rows.sort(key=lambda r: (cell_rank.get(r['cell'], len(cells)), methods.index(r['method'])
                             if r['method'] in methods else len(methods)))
    out = dict(old)
    out.update({'cells': cells, 'rows': rows})
    if 'methods' in old or 'methods' in new:
        out['methods'] = methods
    return out


def run_full(config_dir: Path, seeds: int, matrix_seeds: int, workers,
             matrix_keys: Optional[Sequence[str]] = None,
             matrix_motions: Sequence[str] = ('stationary',),
             part: Optional[dict] = None, methods: Sequence[str] = METHODS,
             paper: Optional[bool] = None, runs_log: Optional[Path] = None,
             duration: Optional[float] = None) -> dict:
    """
    Part 7 at the issue's size: the paper cells over ``seeds``, the matrix over fewer.

    Given ``part`` (an earlier result), the rows run here replace its rows of the same
    cell and row (:func:`merge_rows`); the paper cells are run only if ``paper`` (default:
    only without ``part``).  A matrix over the seeds of ``part``'s matrix joins it, one
    over other seeds joins (or starts) the entry of ``part['more_matrices']`` with its
    seeds (the report shows ``matrix`` only).
    """
    paper = part is None if paper is None else paper
    if paper:
        p = run_part(config_dir, list(range(seeds)), workers, duration, methods=methods,
                     runs_log=runs_log)
        if part is None:
            part = p
        else:
            merged = merge_rows(part, p, [c['name'] for c in PAPER_CELLS])
            for key in ('paths', 'tuning', 'config_rows'):
                both = {**part.get(key, {}), **p.get(key, {})}
                if both:
                    merged[key] = both
            part = merged
    if matrix_seeds > 0:
        cells = mismatch_cells(config_dir, matrix_motions, matrix_keys)
        m = run_part(config_dir, list(range(matrix_seeds)), workers, duration, cells=cells,
                     methods=methods, runs_log=runs_log)
        block = {'seeds': m['seeds'], 'cells': m['cells'], 'rows': m['rows']}
        order = [c['name'] for c in mismatch_cells(config_dir, MOTIONS)]
        old = part.get('matrix')
        if not old:
            part['matrix'] = block
        elif old['seeds'] == block['seeds']:
            part['matrix'] = merge_rows(old, block, order)
        else:
            more = part.setdefault('more_matrices', [])
            same = next((i for i, b in enumerate(more) if b['seeds'] == block['seeds']), None)
            if same is None:
                more.append(block)
            else:
                more[same] = merge_rows(more[same], block, order)
        if m.get('config_rows'):
            part['config_rows'] = {**part.get('config_rows', {}), **m['config_rows']}
        part['methods'] = union_rows(part.get('methods', []), methods)
    return part


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    ``python -m srcseek_ros.bench.peers``: tune a method, its terminal orbit, or part 7.

    ``--tune METHOD`` prints the tuning grid; ``--orbit METHOD`` where the method ends up
    (:func:`orbit`); ``--part7 OUT`` writes ``OUT/peers.json`` and ``OUT/peers.png``.
    """
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros.bench.peers')
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument('--tune', choices=sorted(TUNING_GRIDS))
    what.add_argument('--orbit', choices=list(METHODS))
    what.add_argument('--part7', type=Path, metavar='OUT')
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--matrix-seeds', type=int, default=20,
                    help='--part7: seeds per mismatch cell (0 = no matrix)')
    ap.add_argument('--matrix-cells', default='',
                    help='--part7: mismatch cells or groups, comma-separated (default all)')
    ap.add_argument('--matrix-motions', default='stationary',
                    help='--part7: source motions of the matrix, comma-separated')
    ap.add_argument('--grid', type=json.loads, default=None,
                    help='--tune: a JSON grid {name: [values]} in place of TUNING_GRIDS')
    ap.add_argument('--matrix-only', action='store_true',
                    help='--part7: keep the paper cells of OUT/peers.json, add the matrix')
    ap.add_argument('--merge', action='store_true',
                    help='--part7: keep OUT/peers.json; the rows run replace theirs')
    ap.add_argument('--methods', type=parse_rows, default=list(METHODS),
                    help='--part7: rows, comma-separated: methods, or params files of '
                         'config/ run as switched_turn (e.g. unknown_field.yaml); '
                         'default every method')
    ap.add_argument('--runs-log', type=Path, default=None, metavar='FILE',
                    help='--part7: append every run to FILE (JSON lines) and reuse the '
                         'runs already there')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='--orbit: a parameter override (YAML value)')
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args(argv)
    config_dir = default_config_dir()
    if args.tune:
        for row in tune(config_dir, args.tune, list(range(args.seeds)), args.workers,
                        args.grid):
            print(row, flush=True)
    elif args.orbit:
        extra = {k: load_yaml(v) for k, v in (a.split('=', 1) for a in args.set)}
        res = orbit(config_dir, args.orbit, list(range(args.seeds)), extra=extra)
        for row in res['runs']:
            print(row, flush=True)
        print('median', res['median'])
    else:
        keys = [k for k in args.matrix_cells.split(',') if k] or None
        earlier = json.loads((args.part7 / 'peers.json').read_text()) \
            if args.matrix_only or args.merge else None
        command = 'python -m srcseek_ros.bench.peers ' + ' '.join(
            sys.argv[1:] if argv is None else argv)
        part = run_full(config_dir, args.seeds, args.matrix_seeds, args.workers, keys,
                        [m for m in args.matrix_motions.split(',') if m], earlier,
                        args.methods, not args.matrix_only, args.runs_log)
        args.part7.mkdir(parents=True, exist_ok=True)
        part['commands'] = part.get('commands', []) + [command]
        plot(part, args.part7 / 'peers.png')
        part['figure'] = str(args.part7 / 'peers.png')
        (args.part7 / 'peers.json').write_text(json.dumps(part, indent=1) + '\n')
        print(f'wrote {args.part7 / "peers.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
