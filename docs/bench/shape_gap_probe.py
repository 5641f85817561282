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
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))

import shape_trace  # noqa: E402  (this folder's script: the cell and the traced loop)

SPREAD_M = 14.0
MARKS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def run_one(task: tuple) -> dict:
    """Run one seed of one cell; return its line."""
    motion, cell, seed, gate = task
    line = {'motion': motion, 'cell': cell, 'seed': seed, 'max_d': 0.0, 'max_d_active': 0.0,
            'first': {}, 'first_active': {}}

    def observe(sel, t, agent_xy):
        d = math.dist(sel.isotropic.position_xy(), sel.shaped.position_xy()) / SPREAD_M
        shaped = sel.shape_model == 'shaped'
        line['max_d'] = max(line['max_d'], d)
        if shaped:
            line['max_d_active'] = max(line['max_d_active'], d)
        for mark in MARKS:
            if d > mark:
                line['first'].setdefault(str(mark), round(t, 1))
                if shaped:
                    line['first_active'].setdefault(str(mark), round(t, 1))

    r, sel = shape_trace.run_traced(shape_trace.cell_params(motion, cell, gate), seed, observe)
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
