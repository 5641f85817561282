"""
Session 16: how far a moving source's estimate lags, and whose lag it is.

Runs seeds of one cell and motion of ``bench --parts 6`` with a configuration (default
``config/unknown_field.yaml``, the EKF) and prints, per seed, averages over ``--start`` to
``--end`` (default the second half of the run; a run the stop rule ended earlier says
so): the estimate's error along the source's motion (lag, positive = behind) and across
it, the agent's distances from the estimate and from the source, the share of
measurements with the agent within 3 m, the estimated spread, and for a motion bank every
member's weight and lag.  The trailing runs of part 6
(the seven cells below 95 %) are runs whose estimate lags: this says by how much, and
whether the mixture or its members lag.

    PYTHONPATH=. python docs/bench/tracking_lag.py MOTION CELL SEEDS [--config FILE]
        [--set NAME=VALUE ...] [--start S] [--end S]

SEEDS: comma-separated, e.g. 0,1,31.
"""

import argparse
import math
from pathlib import Path
from typing import Dict, List

from estimate_trace import run_logging_updates   # beside this script

import numpy as np

from srcseek_ros.batch import parse_overrides
from srcseek_ros.bench import mismatch
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


def _along_across(error: np.ndarray, velocity: np.ndarray) -> tuple:
    """Return the error behind the source along its motion, and across it (left +)."""
    speed = float(np.hypot(*velocity))
    if speed == 0.0:
        return 0.0, float(np.hypot(*error))
    u = velocity / speed
    return float(-error @ u), float(u[0] * error[1] - u[1] * error[0])


def lag_of_run(params: Dict[str, object], seed: int, start: float, end: float) -> dict:
    """Run one seed and return its averages over ``start`` <= t <= ``end``."""
    sc = scenario_from(params)
    rows: List[tuple] = []

    def log(est, z, xy, _result):
        members = getattr(est, 'members', None)
        rows.append((tuple(xy), tuple(est.position), est.field_estimate().sigma,
                     None if members is None else
                     ([tuple(m.position) for m in members], est.model_probabilities())))

    result = run_logging_updates(sc, seed, log)
    acc: Dict[str, list] = {k: [] for k in ('lag', 'across', 'agent_estimate',
                                            'agent_source', 'sigma')}
    member_lag: Dict[str, list] = {}
    weight: Dict[str, list] = {}
    for i, (xy, est, sigma, bank) in enumerate(rows):
        t = i * sc.measurement_period
        if not start <= t <= end:
            continue
        src = np.array(sc.source.position_xy(t))
        v = sc.source.velocity(t)
        lag, across = _along_across(np.array(est) - src, v)
        for k, x in (('lag', lag), ('across', across), ('sigma', sigma),
                     ('agent_estimate', math.dist(xy, est)),
                     ('agent_source', math.dist(xy, src))):
            acc[k].append(x)
        if bank is not None:
            positions, probabilities = bank
            for (name, p), pos in zip(probabilities.items(), positions):
                weight.setdefault(name, []).append(p)
                member_lag.setdefault(name, []).append(
                    _along_across(np.array(pos) - src, v)[0])
    out = {'final_distance_m': result['final_distance_m'],
           'terminal_error_m': result['terminal_error_m'],
           'sim_time_s': result['sim_time_s'], 'stop_reason': result['stop_reason']}
    if not acc['lag']:   # the stop rule ended the run before the window
        return out
    out.update({k: float(np.mean(x)) for k, x in acc.items()})
    out['within_3m'] = float(np.mean(np.array(acc['agent_source']) <= SUCCESS_DISTANCE_M))
    out['members'] = {name: (float(np.mean(weight[name])), float(np.mean(member_lag[name])))
                      for name in weight}
    return out


def main() -> None:
    """Print one line per seed."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('motion')
    ap.add_argument('cell')
    ap.add_argument('seeds', help='comma-separated seeds')
    ap.add_argument('--config', default=str(ROOT / 'config' / 'unknown_field.yaml'))
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--start', type=float, help='first time averaged (s; default: half the run)')
    ap.add_argument('--end', type=float, default=math.inf, help='last time averaged (s)')
    args = ap.parse_args()
    cell = mismatch.select_cells([args.cell])[0]
    params = mismatch.cell_params(ROOT / 'config', args.config, args.motion, cell, 'extended')
    params.update(parse_overrides(args.set))
    start = args.start if args.start is not None else 0.5 * float(params['sim.duration'])
    for seed in (int(s) for s in args.seeds.split(',')):
        r = lag_of_run(params, seed, start, args.end)
        if 'lag' not in r:
            print(f"seed {seed}: final {r['final_distance_m']:.2f} m, terminal error "
                  f"{r['terminal_error_m']:.2f} m | stopped at {r['sim_time_s']:.1f} s "
                  f"({r['stop_reason']}), before {start} s: nothing to average")
            continue
        members = '  '.join(f'{name} {w:.2f} lag {lag:.2f}'
                            for name, (w, lag) in r['members'].items())
        print(f"seed {seed}: final {r['final_distance_m']:.2f} m, terminal error "
              f"{r['terminal_error_m']:.2f} m | lag {r['lag']:.2f} across {r['across']:.2f} "
              f"agent-estimate {r['agent_estimate']:.2f} agent-source {r['agent_source']:.2f} "
              f"within 3 m {100 * r['within_3m']:.0f} % sigma {r['sigma']:.1f}"
              + (f' | {members}' if members else ''))


if __name__ == '__main__':
    main()
