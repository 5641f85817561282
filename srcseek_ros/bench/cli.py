"""
``bench``: the project's benchmark, to a Markdown report with figures and a JSON.

    python -m srcseek_ros bench [--quick] [--seeds N] [--out DIR] [--parts 1,2,3,4,5,6,7]

Part 1: the paper's table over N seeds (three source motions x three strategies, the
paper read literally and the recommended preset).  Part 2: each run against the
Cramer-Rao bound of its own measurements, and EKF consistency (NEES).  Part 3: compute
cost (core; and the ROS graph if it can run here, with per-hop latency from a probe).
Part 4: sensitivity sweeps and start poses.  Part 5: the estimator, EKF against UKF.
Part 6 (only when asked for: about an hour): the mismatch matrix, truth against model.
Part 7: the paper's method against its peers (MTS, GDTS, ESC, FIM gradient).  Progress
goes to stderr.
"""

import argparse
import datetime
import json
import math
import os
from pathlib import Path
import platform
import shlex
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

from srcseek_ros.bench import (cost, estimators, figures, mismatch, peers, report, ros_cost,
                               sensitivity, table)
from srcseek_ros.bench.common import default_config_dir, MAX_WORKERS, MOTIONS, scenario_file
from srcseek_ros.bench.limits import NEES_HI, NEES_LO
from srcseek_ros.core.ekf import FILTERS
from srcseek_ros.montecarlo import ClusterError, Engine

PARTS = (1, 2, 3, 4, 5, 7)  # the default parts
ALL_PARTS = (1, 2, 3, 4, 5, 6, 7)  # part 6 (about an hour) only on request


def _machine() -> dict:
    import filterpy
    import numpy
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = ' '.join(f'{v:.2f}' for v in os.getloadavg())
    except OSError:
        load = 'n/a'
    return {'cpu': cpu, 'cores': os.cpu_count(), 'platform': platform.platform(),
            'python': platform.python_version(), 'numpy': numpy.__version__,
            'filterpy': filterpy.__version__, 'loadavg_start': load}


def _parts(text: str) -> List[int]:
    try:
        parts = sorted({int(p) for p in text.split(',') if p.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f'--parts expects e.g. 1,2,3,4, got {text!r}') from None
    if not parts or any(p not in ALL_PARTS for p in parts):
        raise argparse.ArgumentTypeError(f'--parts: each part is one of {ALL_PARTS}, '
                                         f'got {text!r}')
    return parts


def _motions(text: str) -> List[str]:
    vals = [v.strip() for v in text.split(',') if v.strip()]
    if not vals or any(v not in MOTIONS for v in vals):
        raise argparse.ArgumentTypeError(f'expected motions from {MOTIONS}, got {text!r}')
    return vals


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f'expected a seed, an integer >= 0, got {text!r}')
    return value


def _names(text: str) -> List[str]:
    vals = [v.strip() for v in text.split(',') if v.strip()]
    if not vals:
        raise argparse.ArgumentTypeError(f'expected a comma-separated list, got {text!r}')
    return vals


def _filters(text: str) -> List[str]:
    vals = _names(text)
    if any(v not in FILTERS for v in vals):
        raise argparse.ArgumentTypeError(f'expected filters from {FILTERS}, got {text!r}')
    return vals


def _bringups(text: str) -> List[str]:
    names = [t.strip() for t in text.split(',') if t.strip()]
    bad = [n for n in names if n not in ros_cost.BRINGUPS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f'bring-ups {",".join(bad) or "(none)"}: each one of {", ".join(ros_cost.BRINGUPS)}')
    return names


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected at least 1, got {value}')
    return value


def _floats(text: str) -> List[float]:
    try:
        vals = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected numbers like 1,5,10, got {text!r}') from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f'expected positive numbers, got {text!r}')
    return vals


def build_parser() -> argparse.ArgumentParser:
    """Build the command line."""
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros bench',
                                 description=__doc__.split('\n\n')[0])
    ap.add_argument('--quick', action='store_true',
                    help='10 seeds (unless --seeds), 3 per sensitivity point, short ROS runs')
    ap.add_argument('--seeds', type=int, help='seeds per cell of parts 1-2, 5 and 7, and of '
                    'part 6 with the default filter (others: a fifth) (default 100)')
    ap.add_argument('--sens-seeds', type=int, help='seeds per sensitivity point (default 10)')
    ap.add_argument('--pose-seeds', type=int, help='seeds per start pose (default 2)')
    ap.add_argument('--out', type=Path, default=Path('bench_out'), help='output directory')
    ap.add_argument('--report', type=Path, help='Markdown report path (default OUT/report.md)')
    ap.add_argument('--parts', type=_parts, default=list(PARTS),
                    help='e.g. 1,2 (default 1-5 and 7; part 6, the mismatch matrix, on '
                    'request)')
    ap.add_argument('--mismatch-configs', type=_names,
                    help='part 6: configurations, "paper" (the paper_<motion>.yaml files) '
                    'or params files (default paper, and CONFIG_DIR/unknown_field.yaml if '
                    'it exists)')
    ap.add_argument('--mismatch-cells', type=_names,
                    help='part 6: cells or groups to run, e.g. amplitude,far_start or '
                    'sigma_x0.7 (default all)')
    ap.add_argument('--mismatch-motions', type=_motions, default=list(MOTIONS),
                    help='part 6: source motions (default all three)')
    ap.add_argument('--mismatch-filters', type=_filters, default=list(FILTERS),
                    help='part 6: filters (default extended,unscented,particle)')
    ap.add_argument('--mismatch-seed-start', type=_seed, default=0,
                    help="part 6: each cell's first seed (default 0): a matrix split into "
                    'seed ranges, e.g. --seeds 50 --mismatch-seed-start 50 for seeds 50-99')
    ap.add_argument('--update', action='store_true',
                    help='rerun only --parts, merge them into the existing OUT/bench.json and '
                    'rewrite only their sections of the report (the others keep their text; '
                    'within a rewritten section, ### subsections it does not generate stay)')
    ap.add_argument('--duration', type=float,
                    help='override sim.duration of every run (s); for smoke tests')
    ap.add_argument('--workers', type=int, default=MAX_WORKERS,
                    help=f'worker processes (pool: at most {MAX_WORKERS}; --dask: any)')
    where = ap.add_mutually_exclusive_group()
    where.add_argument('--dask', action='store_true',
                       help='run the seeds on a local Dask cluster of --workers processes '
                            'instead of the multiprocessing pool')
    where.add_argument('--cluster', metavar='tcp://HOST:PORT',
                       help='run the seeds on a running Dask scheduler (see README)')
    ap.add_argument('--config-dir', type=Path, default=default_config_dir(),
                    help='directory with paper_{stationary,straight,circular}.yaml')
    ap.add_argument('--sweep-motions', type=_motions, default=list(sensitivity.SWEEP_MOTIONS),
                    help='source motions of part 4 (default stationary,circular)')
    ap.add_argument('--rewrite-report', action='store_true',
                    help='only rewrite the Markdown report from OUT/bench.json (no runs)')
    ap.add_argument('--no-ros', action='store_true', help='skip part 3b (the ROS graph)')
    ap.add_argument('--ros-rtf', type=_floats, help='real-time factors to try '
                    '(default 1,5,10,20,40; --quick 5)')
    ap.add_argument('--ros-duration', type=float, help='sim seconds per ROS run (default 30)')
    ap.add_argument('--latency-only', action='store_true',
                    help='of part 3 run only 3c, the latency probe (with --update: merged)')
    ap.add_argument('--latency-rtf', type=_floats,
                    help='real-time factors of part 3c, the latency probe (default 1,10,20)')
    ap.add_argument('--latency-duration', type=float,
                    help='sim seconds per latency run (default 20; --quick 10)')
    ap.add_argument('--latency-repeats', type=_positive_int, default=1,
                    help='run the sweep of part 3c this many times in turn and count the repeats '
                    'that meet the 5 ms p99 goals (default 1)')
    ap.add_argument('--latency-bringup', type=_bringups,
                    default=list(ros_cost.LATENCY_BRINGUPS),
                    help='bring-ups of part 3c, comma-separated, each at every RTF (default '
                    f'{",".join(ros_cost.LATENCY_BRINGUPS)}; of {",".join(ros_cost.BRINGUPS)})')
    ap.add_argument('--ros-dir', type=Path,
                    help='where the ROS runs (bags, logs) go (default: a new temp directory)')
    return ap


def joint_equals_est(runs: List[dict]) -> Dict[str, float]:
    """Per cell: fraction of seeds where joint and est ended identically (1e-6 m)."""
    out = {}
    by = {(r['motion'], r['preset'], r['strategy'], r['seed']): r for r in runs}
    for motion, preset in table.CELLS:
        pairs = [(by.get((motion, preset, 'joint', s)), by.get((motion, preset, 'est', s)))
                 for (m, p, st, s) in by if (m, p, st) == (motion, preset, 'est')]
        pairs = [(a, b) for a, b in pairs if a and b]
        if not pairs:
            continue
        same = [abs(a['terminal_error_m'] - b['terminal_error_m']) < 1e-6
                and abs(a['final_distance_m'] - b['final_distance_m']) < 1e-6
                for a, b in pairs]
        out[table.cell_key(motion, preset)] = sum(same) / len(same)
    return out


def _run_scalars(runs: List[dict]) -> List[dict]:
    keys = ('motion', 'preset', 'strategy', 'seed', 'terminal_error_m', 'final_distance_m',
            'time_to_2m_s', 'time_to_2m_ratio', 'loops', 'stopped_early', 'sim_time_s')
    out = []
    for r in runs:
        row = {k: r[k] for k in keys}
        lim = r.get('limits')
        if lim:
            row.update({k: v for k, v in lim.items() if k != 'series'})
        out.append(row)
    return out


def _figures(res: dict, runs: List[dict], out: Path, loops: bool = True) -> None:
    """Draw the figures of the parts in ``res``; ``loops=False`` keeps parts 1-2's as they are."""
    figs: Dict[str, Dict[str, str]] = res.get('figures') or {}
    curves: Dict[str, dict] = res.get('curves') or {}
    for name in ('loops', 'limits', 'sweeps'):
        figs.setdefault(name, {})
    for name in ('loops', 'limits'):
        curves.setdefault(name, {})
    if loops and 'part1' in res:
        for motion, preset in table.CELLS:
            key = table.cell_key(motion, preset)
            group = [r for r in runs if r['motion'] == motion and r['preset'] == preset]
            c = figures.loop_curves(group)
            curves['loops'][key] = c
            if 1 in res['parts']:
                path = out / f'loops_{motion}_{preset}.png'
                figures.plot_loops(c, f'{motion}, {preset}', path)
                figs['loops'][key] = str(path)
            if 2 in res['parts']:
                lc = figures.limit_curves(group)
                curves['limits'][key] = lc
                band = res['part1']['cells'][key]['strategies']['est']['limits'][
                    'final_nees_band_95']
                path = out / f'limits_{motion}_{preset}.png'
                figures.plot_limits(lc, f'{motion}, {preset}: error vs CRB; NEES', path,
                                    tuple(band))
                figs['limits'][key] = str(path)
    if 'part6' in res:
        figs['mismatch'] = {}
        p6 = res['part6']
        for config in p6['configs']:
            path = out / f'mismatch_{config}.png'
            figures.plot_mismatch([r for r in p6['rows'] if r['config'] == config],
                                  p6['cells'], f'{config}: success against the mismatch',
                                  path)
            figs['mismatch'][config] = str(path)
    if 'part4' in res:
        for sweep in res['part4']['sweeps']:
            rows = [r for r in res['part4']['rows'] if r['sweep'] == sweep['name']]
            path = out / f'sweep_{sweep["name"]}.png'
            figures.plot_sweep(rows, sweep['name'], sweep['label'], path, sweep['logx'])
            figs['sweeps'][sweep['name']] = str(path)
    res['figures'] = figs
    res['curves'] = curves


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``bench``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    seeds = args.seeds if args.seeds is not None else (10 if args.quick else 100)
    sens_seeds = args.sens_seeds if args.sens_seeds is not None else (3 if args.quick else 10)
    pose_seeds = args.pose_seeds if args.pose_seeds is not None else (1 if args.quick else 2)
    if min(seeds, sens_seeds, pose_seeds) < 1:
        print('error: seed counts must be >= 1', file=sys.stderr)
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print('error: --duration must be > 0', file=sys.stderr)
        return 2
    for motion in ('stationary', 'straight', 'circular'):
        if not scenario_file(args.config_dir, motion).exists():
            print(f'error: {scenario_file(args.config_dir, motion)} not found', file=sys.stderr)
            return 2
    try:
        p6_cells = mismatch.select_cells(args.mismatch_cells)
        p6_configs = [c if c == mismatch.PAPER else str(Path(c).resolve()) for c in
                      args.mismatch_configs or mismatch.default_configs(args.config_dir)]
        for c in p6_configs:
            if c != mismatch.PAPER and not Path(c).is_file():
                raise ValueError(f'--mismatch-configs: {c} not found')
    except ValueError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    report_path = (args.report or out / 'report.md').resolve()
    report_path.parent.mkdir(parents=True, exist_ok=True)
    if args.rewrite_report:
        res = json.loads((out / 'bench.json').read_text(encoding='utf-8'))
        res['json_name'] = os.path.relpath(out / 'bench.json', report_path.parent)
        report.write_report(res, report_path)
        print(f'rewrote {report_path} from {out / "bench.json"}', file=sys.stderr)
        return 0
    if args.workers < 1:
        print('error: --workers must be >= 1', file=sys.stderr)
        return 2
    try:
        engine = (Engine('address', address=args.cluster) if args.cluster else
                  Engine('local', workers=args.workers) if args.dask else
                  Engine('pool', workers=min(args.workers, MAX_WORKERS)))
        if engine.mode != 'pool' and set(args.parts) - {3}:
            engine.client()  # fail fast on a bad address; start-up outside the parts
    except ClusterError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    with engine:
        try:
            return _run(args, argv, engine, out, report_path, seeds, sens_seeds, pose_seeds,
                        (p6_configs, p6_cells))
        except ClusterError as e:
            print(f'error: {e}', file=sys.stderr)
            return 2


def _run(args: argparse.Namespace, argv: List[str], engine: Engine, out: Path,
         report_path: Path, seeds: int, sens_seeds: int, pose_seeds: int,
         part6: tuple) -> int:
    """
    Run the parts of ``args``, seeds on ``engine``; write the JSON and the report.

    ``part6`` is the mismatch matrix's (configurations, cells).
    """
    wall0 = time.perf_counter()
    command = 'python -m srcseek_ros bench ' + ' '.join(shlex.quote(a) for a in argv)
    started = datetime.datetime.now().isoformat(timespec='seconds')
    if args.update:
        try:
            res = json.loads((out / 'bench.json').read_text(encoding='utf-8'))
        except (OSError, ValueError) as e:
            print(f'error: --update needs a readable {out / "bench.json"}: {e}', file=sys.stderr)
            return 2
        res.setdefault('updates', []).append({'command': command, 'started': started,
                                              'parts': args.parts, 'machine': _machine()})
        res['parts'] = sorted(set(res.get('parts', [])) | set(args.parts))
        res['updates'][-1]['engine'] = engine.describe()
        previous_wall = res.get('wall_time_s', 0.0)
    else:
        res = {
            'command': command, 'started': started,
            'machine': _machine(), 'workers': engine.workers, 'engine': engine.describe(),
            'parts': args.parts, 'duration_override_s': args.duration,
            'json_name': 'bench.json', 'nees_band_2dof': [NEES_LO, NEES_HI],
        }
        previous_wall = 0.0
    runs: List[dict] = []
    written: List[Path] = []
    if 1 in args.parts or 2 in args.parts:
        p1 = table.run_part(args.config_dir, list(range(seeds)), engine,
                            2 in args.parts, args.duration)
        runs = p1.pop('runs')
        res['part1'] = p1
        res['joint_equals_est'] = joint_equals_est(runs)
        _write_json(out / 'runs.json', _run_scalars(runs))
        _write_json(out / 'bench.json', res)
    if 4 in args.parts:
        res['part4'] = sensitivity.run_part(args.config_dir, list(range(sens_seeds)),
                                            list(range(pose_seeds)), engine,
                                            args.duration, args.sweep_motions)
        _write_json(out / 'bench.json', res)
    if 5 in args.parts:
        res['part5'] = estimators.run_part(args.config_dir, list(range(seeds)), engine,
                                           args.duration)
        _write_json(out / 'bench.json', res)
    if 6 in args.parts:
        p6_configs, p6_cells = part6
        res['part6'] = mismatch.run_part(args.config_dir, p6_configs, seeds, engine,
                                         args.duration, args.mismatch_motions, p6_cells,
                                         args.mismatch_filters, args.mismatch_seed_start)
        _write_json(out / mismatch.RUNS_FILE, res['part6'].pop('run_records'))
        written.append(out / mismatch.RUNS_FILE)
        _write_json(out / 'bench.json', res)
    if 7 in args.parts:
        res['part7'] = peers.run_part(args.config_dir, list(range(seeds)), engine,
                                      args.duration)
        path = out / 'peers.png'
        peers.plot(res['part7'], path)
        res['part7']['figure'] = str(path)
        _write_json(out / 'bench.json', res)
    if 3 in args.parts:
        engine.close()  # part 3 measures cost on a quiet machine: no workers alive
        ros_dir = args.ros_dir or Path(tempfile.mkdtemp(prefix='srcseek_bench_ros_'))
        if not args.latency_only:
            print('[part 3] compute cost ...', file=sys.stderr, flush=True)
            res['part3'] = cost.run_part(args.config_dir, args.duration, args.quick)
        if args.no_ros:
            for key in ('part3b', 'part3c'):   # an update keeps the graph's figures it has
                if not (args.update and res.get(key, {}).get('available')):
                    res[key] = {'available': False, 'reason': 'skipped (--no-ros)'}
        else:
            if not args.latency_only:
                rtfs = args.ros_rtf or ([5.0] if args.quick else [1.0, 5.0, 10.0, 20.0, 40.0])
                dur = args.ros_duration or (10.0 if args.quick else 30.0)
                res['part3b'] = ros_cost.run_part(scenario_file(args.config_dir, 'stationary'),
                                                  rtfs, dur, ros_dir)
                res['part3b']['runs_dir'] = str(ros_dir)
            res['part3c'] = ros_cost.run_latency_part(
                scenario_file(args.config_dir, 'stationary'),
                args.latency_rtf or [1.0, 10.0, 20.0],
                args.latency_duration or (10.0 if args.quick else 20.0), ros_dir,
                bringups=tuple(args.latency_bringup), repeats=args.latency_repeats)
            res['part3c']['runs_dir'] = str(ros_dir)
    # An update of parts 3/4 keeps parts 1-2's figures (their runs are not rerun).
    _figures(res, runs, out, loops=not args.update or 1 in args.parts or 2 in args.parts)
    res['recommendation'] = report.recommendation(res)
    res['engine_start_s'] = engine.start_s
    res['wall_time_s'] = previous_wall + time.perf_counter() - wall0
    # The report is written from the numbers bench.json holds (6 significant digits), so a
    # figure is rounded once: rounding the raw value to a table's digits could differ in
    # the last digit from rounding the JSON's (747.4497 -> 747.4, but 747.450 -> 747.5).
    res = _write_json(out / 'bench.json', res)
    if runs:
        _write_json(out / 'runs.json', _run_scalars(runs))
    res['json_name'] = os.path.relpath(out / 'bench.json', report_path.parent)
    report.write_report(res, report_path, update_parts=args.parts if args.update else None)
    written = [report_path, out / 'bench.json'] + ([out / 'runs.json'] if runs else []) \
        + written
    print(f'wrote {", ".join(map(str, written))} ({res["wall_time_s"]:.0f} s)',
          file=sys.stderr)
    return 0


def _clean(obj):
    """Copy ``obj``: floats to 6 significant digits, non-finite as ``None``, numpy as Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, 'item') and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float):
        return float(f'{obj:.6g}') if math.isfinite(obj) else None
    return obj


def _write_json(path: Path, obj):
    """Write ``obj`` cleaned (:func:`_clean`) atomically; return what was written."""
    clean = _clean(obj)
    tmp = path.with_suffix('.json.tmp')
    with open(tmp, 'w', encoding='utf-8') as fh:
        json.dump(clean, fh, separators=(',', ':'), allow_nan=False, default=_json_default)
    os.replace(tmp, path)
    return clean


def _json_default(o):
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f'not JSON serialisable: {type(o).__name__}')


if __name__ == '__main__':
    sys.exit(main())
