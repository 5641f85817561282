"""
Session 20: whether an insignificant velocity estimate judges a source stationary safely.

Runs seeds of one part 6 cell and motion with ``config/unknown_field.yaml`` (EKF bank) and
evaluates, after every update, ``guidance.judged_stationary`` on the bank's mixture velocity
alone (``|v|`` under 0.02 m/s and ``v^T C^-1 v`` under 5.991), the test that decides today
only for estimators without a bank.  Prints per seed the first time within 2 m of the
source and how many updates after it the test held (each a stop offered; on a moving
source a wrong one), with the stationary member's weight at the end.

    PYTHONPATH=. python docs/bench/stationary_velocity_probe.py MOTION CELL SEEDS
        # e.g. straight amplitude_x0.25 0,1,2
"""

import argparse
import math
from pathlib import Path

from estimate_trace import run_logging_updates   # beside this script
import numpy as np

from srcseek_ros.bench import mismatch
from srcseek_ros.core.guidance import judged_stationary
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


def probe(motion: str, cell: str, seed: int) -> dict:
    """Run one seed; return the arrival time and the updates at which the test held."""
    p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                             motion, mismatch.select_cells([cell])[0], 'extended')
    sc = scenario_from(p)
    rows = []
    r = run_logging_updates(sc, seed, lambda est, z, xy, _result: rows.append(
        (tuple(xy), judged_stationary(None, est.velocity(), est.velocity_covariance()),
         est.stationary_probability())))
    dt = sc.measurement_period
    arrival = next((i for i, row in enumerate(rows)
                    if math.dist(row[0], sc.source.position_xy(i * dt)) <= 2.0), None)
    held = [i for i, row in enumerate(rows) if row[1] and arrival is not None and i >= arrival]
    return {'run': r, 'arrival_s': None if arrival is None else arrival * dt,
            'held_after_arrival': len(held), 'held_s': [i * dt for i in held],
            'stationary_weight_end': rows[-1][2]}


def main() -> None:
    """Print one line per seed."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('motion')
    ap.add_argument('cell')
    ap.add_argument('seeds', help='comma-separated')
    args = ap.parse_args()
    for seed in map(int, args.seeds.split(',')):
        out = probe(args.motion, args.cell, seed)
        held = out['held_s']
        span = f'{held[0]:.1f}-{held[-1]:.1f} s' if held else '-'
        print(f"{args.motion} {args.cell} seed {seed}: arrival {out['arrival_s']} s, test held "
              f"{out['held_after_arrival']} updates after it ({span}), stationary weight at "
              f"the end {np.round(out['stationary_weight_end'], 2)}, final distance "
              f"{out['run']['final_distance_m']:.2f} m")


if __name__ == '__main__':
    main()
