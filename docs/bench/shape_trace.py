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

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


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
    p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                             args.motion, mismatch.select_cells([args.cell])[0], 'extended')
    p['estimator.anisotropy.mode'] = 'selected'
    p['sim.duration'] = args.duration
    if args.gate is not None:
        p['estimator.anisotropy.select_gate_sigmas'] = args.gate
    made, clock, next_row = [], [0.0], [0.0]

    def make(field, config, seed=None):
        sel = make_estimator(field, config, seed)
        predict, update = sel.predict, sel.update

        def traced_predict(dt):
            clock[0] += dt
            predict(dt)

        def traced_update(z, agent_xy, variance=None):
            result = update(z, agent_xy, variance)
            if clock[0] >= next_row[0] - 1e-9:
                next_row[0] += args.every
                fi, fs = sel.isotropic.field_estimate(), sel.shaped.field_estimate()
                xi, xs = sel.isotropic.position_xy(), sel.shaped.position_xy()
                print(f't {clock[0]:6.1f} s  {sel.shape_model:9s} ratio '
                      f'{sel.log_likelihood_ratio:7.2f}  isotropic ({xi[0]:6.1f}, {xi[1]:6.1f})'
                      f' sigma {fi.sigma:5.1f}  shaped ({xs[0]:6.1f}, {xs[1]:6.1f}) sigma '
                      f'{fs.sigma:5.1f} A {fs.amplitude:5.1f} e ({fs.anisotropy[0]:5.2f}, '
                      f'{fs.anisotropy[1]:5.2f})  agent ({agent_xy[0]:6.1f}, '
                      f'{agent_xy[1]:6.1f})', flush=True)
            return result

        sel.predict, sel.update = traced_predict, traced_update
        made.append(sel)
        return sel

    closed_loop.make_estimator = make
    r = closed_loop.run(scenario_from(p), seed=args.seed)
    sel = made[0]
    print(f'final distance {r["final_distance_m"]:.2f} m, terminal error '
          f'{r["terminal_error_m"]:.2f} m, shaped published {sel.shaped_time_s:.0f} s, '
          f'{sel.selections} changes, {sel.gate_blocks} readings gated, now {sel.shape_model}')


if __name__ == '__main__':
    main()
