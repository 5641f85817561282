"""
``batch``: seeded Monte Carlo runs of the closed loop, to a JSON report.

Example: ``python -m srcseek_ros batch --params config/paper_stationary.yaml
--strategy est --seeds 20 --json out.json``; ``--method esc`` (or ``--set
guidance.method=esc``) runs a peer seeker instead of the paper's switched turns.  The seeds
run in this process by default, on a local Dask cluster with ``--workers N``, or on a
running one with ``--cluster tcp://HOST:8786`` (:mod:`srcseek_ros.montecarlo`); the runs
are the same either way.
"""

import argparse
import functools
import json
import os
import platform
import sys
import time
from typing import Dict, List, Optional, Sequence


from srcseek_ros.core import closed_loop
from srcseek_ros.core.directions import STRATEGIES
from srcseek_ros.core.methods import METHODS
from srcseek_ros.core.metrics import summarize_runs
from srcseek_ros.core.params import (load_yaml, ParamError, PARAMS, read_params_file,
                                     refuse_renamed, resolve)
from srcseek_ros.core.scenario import Scenario, scenario_from
from srcseek_ros.montecarlo import ClusterError, Engine


def parse_overrides(items: Sequence[str]) -> Dict[str, object]:
    """``NAME=VALUE`` pairs (VALUE parsed as YAML) into a dict; unknown names are errors."""
    out = {}
    for item in items:
        name, sep, raw = item.partition('=')
        if not sep:
            raise ParamError(f'--set expects NAME=VALUE, got {item!r}')
        refuse_renamed([name])
        if name not in PARAMS:
            raise ParamError(f'--set: unknown parameter {name!r}')
        out[name] = load_yaml(raw)
    return out


def load_scenario_params(path: str, overrides: Dict[str, object]) -> Dict[str, object]:
    """Params file plus overrides, every value checked against the schema."""
    values = read_params_file(path)
    values.update(overrides)
    return resolve(values, strict=False)


def run_seed(sc: Scenario, seed: int) -> dict:
    """One closed-loop run (module level, so Dask and process pools can pickle it)."""
    return closed_loop.run(sc, seed=seed)


def run_batch(p: Dict[str, object], seeds: List[int], progress=None,
              engine: Optional[Engine] = None) -> dict:
    """Run the closed loop once per seed on ``engine`` (default in process); runs, summary."""
    sc = scenario_from(p)
    engine = engine or Engine()
    wall0 = time.perf_counter()
    runs = engine.map_tasks(functools.partial(run_seed, sc), seeds, progress)
    wall = time.perf_counter() - wall0
    sim = sum(r['sim_time_s'] for r in runs)
    summary = summarize_runs(runs)
    summary['sim_time_total_s'] = sim
    summary['wall_time_total_s'] = wall
    summary['realtime_factor'] = sim / wall if wall > 0 else None
    summary['engine'] = engine.describe()
    return {'runs': runs, 'summary': summary}


def _m(v) -> str:
    return 'n/a' if v is None else f'{v:.2f} m'


def _progress(done: int, total: int, run: dict) -> None:
    err = run['terminal_error_m']
    dist = run['final_distance_m']
    print(f'\r[{done}/{total}] seed {run["seed"]}: error {_m(err)}, distance {_m(dist)}, '
          f'{run["loops"]} loops, {run["realtime_factor"]:.0f}x real time   ',
          end='' if done < total else '\n', file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    """Build the command line parser."""
    ap = argparse.ArgumentParser(prog='srcseek_ros batch',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('--params', required=True, help='ROS 2 params YAML (config/paper_*.yaml)')
    ap.add_argument('--strategy', choices=STRATEGIES, help='override guidance.strategy')
    ap.add_argument('--method', choices=METHODS, help='override guidance.method')
    ap.add_argument('--seeds', type=int, default=1, help='number of seeded runs (default 1)')
    ap.add_argument('--seed-start', type=int, default=0, help='first seed (default 0)')
    ap.add_argument('--duration', type=float, help='override sim.duration (s)')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='override any parameter, e.g. --set guidance.switching=literal')
    ap.add_argument('--json', help='write runs and summary to this JSON file')
    ap.add_argument('--quiet', action='store_true', help='no progress output')
    where = ap.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, metavar='N',
                       help='run the seeds on a local Dask cluster of N worker processes '
                            '(default: in this process, no scheduler)')
    where.add_argument('--cluster', metavar='tcp://HOST:PORT',
                       help='run the seeds on a running Dask scheduler (see README)')
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``batch``."""
    args = build_parser().parse_args(argv)
    if args.seeds < 1:
        print('error: --seeds must be >= 1', file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print('error: --workers must be >= 1', file=sys.stderr)
        return 2
    try:
        engine = Engine.from_options(args.workers, args.cluster)
    except ClusterError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    with engine:
        return _run(args, engine)


def _run(args: argparse.Namespace, engine: Engine) -> int:
    """Run the batch of ``args`` on ``engine`` and report it."""
    try:
        overrides = parse_overrides(args.set)
        if args.strategy:
            overrides['guidance.strategy'] = args.strategy
        if args.method:
            overrides['guidance.method'] = args.method
        if args.duration is not None:
            overrides['sim.duration'] = args.duration
        p = load_scenario_params(args.params, overrides)
        seeds = list(range(args.seed_start, args.seed_start + args.seeds))
        if engine.mode in ('local', 'address'):
            engine.client()  # connect (or start the cluster) outside the timed batch
        result = run_batch(p, seeds, None if args.quiet else _progress, engine)
    except (ParamError, ValueError, ClusterError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    result['params_file'] = os.path.abspath(args.params)
    result['parameters'] = p
    result['machine'] = {'python': platform.python_version(), 'platform': platform.platform(),
                         'processor': platform.processor() or platform.machine()}
    s = result['summary']
    method = p['guidance.method']
    what = (f'strategy {p["guidance.strategy"]}' if method == 'switched_turn'
            else f'method {method}')
    err = s['terminal_error_m']['median']
    print(f'{args.params}: {what}, {s["runs"]} run(s): median '
          f'terminal error {"n/a" if err is None else f"{err:.3f} m"}, median final distance '
          f'{s["final_distance_m"]["median"]:.2f} m, success {100 * s["success_rate"]:.0f}% '
          f'(final distance <= 3 m), {s["realtime_factor"]:.0f}x real time '
          f'({s["wall_time_total_s"]:.1f} s wall, {s["engine"]})')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(result, f, indent=1)
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
