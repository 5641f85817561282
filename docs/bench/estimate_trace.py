"""
Session 15: one part 6 run's estimate, measurement by measurement.

Runs one seed of one cell and motion of ``bench --parts 6`` with a configuration (default
``config/unknown_field.yaml``; ``paper``: the paper's file of the motion) and filter
(default the EKF) and prints, every N measurements, the time, the reading, the agent's
distance from the source, the estimate's distance from the agent and from the source, the
trace of the position covariance, the field estimate (A, sigma, b), the signal state and
the position resets so far: how a position estimate runs away while the agent, steered by
the readings, finds the source.

    PYTHONPATH=. python docs/bench/estimate_trace.py MOTION CELL SEED [--every N]
        [--config FILE|paper] [--filter KIND] [--set NAME=VALUE ...] [--start S] [--end S]
"""

import argparse
import math
from pathlib import Path

from srcseek_ros.batch import parse_overrides
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.ekf import FILTERS
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


def run_logging_updates(sc, seed: int, log) -> dict:
    """
    Run ``closed_loop.run(sc, seed)``; ``log(estimator, z, xy, result)`` after every update.

    The batch's own loop, its estimator wrapped as it is built: what a trace reads is what
    the run did.
    """
    make = closed_loop.make_estimator

    def traced(*a, **k):
        est = make(*a, **k)
        update = est.update

        def update_and_log(z, xy, *rest, **kw):
            result = update(z, xy, *rest, **kw)
            log(est, z, xy, result)
            return result
        est.update = update_and_log
        return est

    closed_loop.make_estimator = traced
    try:
        return closed_loop.run(sc, seed=seed)
    finally:
        closed_loop.make_estimator = make


def main() -> None:
    """Print the trace of one run."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('motion')
    ap.add_argument('cell')
    ap.add_argument('seed', type=int)
    ap.add_argument('--every', type=int, default=20, help='print every N measurements')
    ap.add_argument('--config', default=str(ROOT / 'config' / 'unknown_field.yaml'))
    ap.add_argument('--filter', default='extended', choices=FILTERS)
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--start', type=float, default=0.0, help='first time printed (s)')
    ap.add_argument('--end', type=float, default=math.inf, help='last time printed (s)')
    args = ap.parse_args()
    cell = mismatch.select_cells([args.cell])[0]
    p = mismatch.cell_params(ROOT / 'config', args.config, args.motion, cell, args.filter)
    p.update(parse_overrides(args.set))
    sc = scenario_from(p)
    rows = []
    r = run_logging_updates(sc, args.seed, lambda est, z, xy, _result: rows.append(
        (z, tuple(xy), tuple(est.position), est.trace_position_covariance(),
         est.field_estimate(), est.signal_state(), est.position_resets)))
    dt = sc.measurement_period
    for i in range(0, len(rows), args.every):
        t = i * dt
        if not args.start <= t <= args.end:
            continue
        z, xy, est, tr_p, fe, signal, resets = rows[i]
        src = sc.source.position_xy(t)
        print(f'{t:6.1f} s  z {z:8.3f}  agent-source {math.dist(xy, src):6.2f} m  '
              f'estimate-agent {math.dist(est, xy):9.2f} m  estimate-source '
              f'{math.dist(est, src):9.2f} m  tr P {tr_p:9.3g}  A {fe.amplitude:9.3g}  '
              f'sigma {fe.sigma:8.3g}  b {fe.background:7.2f}  {signal:4s}  resets {resets}')
    print(f"final distance {r['final_distance_m']:.2f} m, terminal error "
          f"{r['terminal_error_m']:.2f} m, position resets {r['position_resets']}")


if __name__ == '__main__':
    main()
