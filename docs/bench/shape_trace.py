"""
Session 23: ``estimator.anisotropy.mode: selected`` traced, the two filters side by side.

Runs one part 6 cell with ``config/unknown_field.yaml`` and the shape selected (the batch
simulator's closed loop) and prints, every EVERY s of sim time, the published filter, the
log-likelihood ratio, each filter's position and sigma, the shaped filter's amplitude and
shape (e1, e2), and the agent; then the run's final distance, terminal error, the time the
shaped filter was published, how often the ratio's choice changed and on how many readings
the gate withheld it (``--gate SIGMAS`` sets ``select_gate_sigmas``; 0 = Session 23's runs).

    PYTHONPATH=. python docs/bench/shape_trace.py MOTION CELL SEED [--every 20] [--duration 600]
        # e.g. stationary amplitude_x1 18  (BENCHMARKS part 6, Session 23)
"""

import argparse
from pathlib import Path
from typing import Callable, Optional

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


def cell_params(motion: str, cell: str, gate: Optional[float] = None) -> dict:
    """Return the file's parameters on the part 6 cell, the shape selected (``gate``: its gate)."""
    p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                             motion, mismatch.select_cells([cell])[0], 'extended')
    p['estimator.anisotropy.mode'] = 'selected'
    if gate is not None:
        p['estimator.anisotropy.select_gate_sigmas'] = gate
    return p


def run_traced(p: dict, seed: int, on_update: Callable) -> tuple:
    """
    Run the closed loop once; return its result and the selection.

    ``on_update(selection, sim_time_s, agent_xy)`` is called after every reading it fuses.
    """
    made, clock = [], [0.0]

    def make(field, config, s=None):
        sel = make_estimator(field, config, s)
        predict, update = sel.predict, sel.update

        def traced_predict(dt):
            clock[0] += dt
            predict(dt)

        def traced_update(z, agent_xy, variance=None):
            result = update(z, agent_xy, variance)
            on_update(sel, clock[0], agent_xy)
            return result

        sel.predict, sel.update = traced_predict, traced_update
        made.append(sel)
        return sel

    original = closed_loop.make_estimator
    closed_loop.make_estimator = make
    try:
        r = closed_loop.run(scenario_from(p), seed=seed)
    finally:
        closed_loop.make_estimator = original
    return r, made[0]


def main() -> None:
    """Run the cell once and print the trace."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('motion')
    ap.add_argument('cell')
    ap.add_argument('seed', type=int)
    ap.add_argument('--every', type=float, default=20.0, help='sim s between rows')
    ap.add_argument('--duration', type=float, default=600.0)
    ap.add_argument('--gate', type=float, default=None,
                    help='select_gate_sigmas (default: the parameter default)')
    args = ap.parse_args()
    p = cell_params(args.motion, args.cell, args.gate)
    p['sim.duration'] = args.duration
    next_row = [0.0]

    def row(sel, t, agent_xy):
        if t >= next_row[0] - 1e-9:
            next_row[0] += args.every
            fi, fs = sel.isotropic.field_estimate(), sel.shaped.field_estimate()
            xi, xs = sel.isotropic.position_xy(), sel.shaped.position_xy()
            print(f't {t:6.1f} s  {sel.shape_model:9s} ratio '
                  f'{sel.log_likelihood_ratio:7.2f}  isotropic ({xi[0]:6.1f}, {xi[1]:6.1f})'
                  f' sigma {fi.sigma:5.1f}  shaped ({xs[0]:6.1f}, {xs[1]:6.1f}) sigma '
                  f'{fs.sigma:5.1f} A {fs.amplitude:5.1f} e ({fs.anisotropy[0]:5.2f}, '
                  f'{fs.anisotropy[1]:5.2f})  agent ({agent_xy[0]:6.1f}, '
                  f'{agent_xy[1]:6.1f})', flush=True)

    r, sel = run_traced(p, args.seed, row)
    print(f'final distance {r["final_distance_m"]:.2f} m, terminal error '
          f'{r["terminal_error_m"]:.2f} m, shaped published {sel.shaped_time_s:.0f} s, '
          f'{sel.selections} changes, {sel.gate_blocks} readings gated, now {sel.shape_model}')


if __name__ == '__main__':
    main()
