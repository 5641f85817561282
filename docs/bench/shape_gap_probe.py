"""
Session 24: how far apart the two filters of ``anisotropy.mode: selected`` run, per run.

Runs part 6 cells with ``config/unknown_field.yaml`` and the shape selected, the gate off
(``select_gate_sigmas: 0``, Session 23's runs; ``--gate`` sets it), and writes one JSON
line a run: the largest distance between the isotropic and the shaped position in
configured spreads (14 m), overall and while the shaped filter is published, the first
sim time it passed 0.5-3 spreads, the distance at the end and which filter was published
then, and the run's final distance and terminal error.  The gate's default (2 spreads)
was chosen from these lines (BENCHMARKS part 6, Session 24).

    PYTHONPATH=. python docs/bench/shape_gap_probe.py OUT.jsonl MOTION:CELL:FIRST:LAST ...
        # e.g. stationary:amplitude_x1:0:100 straight:anisotropic:0:100  (seeds FIRST..LAST-1)
"""

import argparse
import json
import math
from multiprocessing import Pool
from pathlib import Path

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]
SPREAD_M = 14.0
MARKS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def run_one(task: tuple) -> dict:
    """Run one seed of one cell; return its line."""
    motion, cell, seed, gate = task
    p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                             motion, mismatch.select_cells([cell])[0], 'extended')
    p['estimator.anisotropy.mode'] = 'selected'
    p['estimator.anisotropy.select_gate_sigmas'] = gate
    line = {'motion': motion, 'cell': cell, 'seed': seed, 'max_d': 0.0, 'max_d_active': 0.0,
            'first': {}, 'first_active': {}}
    clock, made = [0.0], []

    def make(field, config, s=None):
        sel = make_estimator(field, config, s)
        predict, update = sel.predict, sel.update

        def traced_predict(dt):
            clock[0] += dt
            predict(dt)

        def traced_update(z, agent_xy, variance=None):
            result = update(z, agent_xy, variance)
            d = math.dist(sel.isotropic.position_xy(), sel.shaped.position_xy()) / SPREAD_M
            shaped = sel.shape_model == 'shaped'
            line['max_d'] = max(line['max_d'], d)
            if shaped:
                line['max_d_active'] = max(line['max_d_active'], d)
            for mark in MARKS:
                if d > mark:
                    line['first'].setdefault(str(mark), round(clock[0], 1))
                    if shaped:
                        line['first_active'].setdefault(str(mark), round(clock[0], 1))
            return result

        sel.predict, sel.update = traced_predict, traced_update
        made.append(sel)
        return sel

    closed_loop.make_estimator = make
    r = closed_loop.run(scenario_from(p), seed=seed)
    sel = made[0]
    line.update(final_d=math.dist(sel.isotropic.position_xy(), sel.shaped.position_xy())
                / SPREAD_M, final_model=sel.shape_model, shaped_s=round(sel.shaped_time_s),
                final_distance_m=r['final_distance_m'], terminal_error_m=r['terminal_error_m'])
    return line


def main() -> None:
    """Run the cells on two processes; write the lines as they come."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('out')
    ap.add_argument('cells', nargs='+', help='MOTION:CELL:FIRST:LAST')
    ap.add_argument('--gate', type=float, default=0.0, help='select_gate_sigmas (0 = off)')
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args()
    tasks = []
    for spec in args.cells:
        motion, cell, first, last = spec.split(':')
        tasks += [(motion, cell, s, args.gate) for s in range(int(first), int(last))]
    with Pool(args.workers) as pool, open(args.out, 'w') as out:
        for line in pool.imap_unordered(run_one, tasks):
            out.write(json.dumps(line) + '\n')
            out.flush()


if __name__ == '__main__':
    main()
