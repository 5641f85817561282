"""
Session 6 measurements (docs/BENCHMARKS.md part 6, "Session 6: weak amplitude").

``cells``: success / median terminal error / median time to 2 m over the straight-line
time of ``config/unknown_field.yaml`` in part 6's world (``mismatch.cell_params``, the
runs of ``bench --parts 6 --mismatch-filters extended``), one line per cell and motion,
with ``NAME=VALUE`` overrides.  ``trace``: one run's estimate after each reading (every
``--every``-th row): position error, closest approach, tr P, A, sigma, b, their log sds,
the innovation and the bank's model probabilities (with ``estimator.anisotropy=estimated``
also the estimated ellipse: major and minor spread, orientation in degrees).

    python docs/bench/weak_field.py cells amplitude_x0.5 stationary,straight,circular 5 \
        estimator.consistency_sigma=4
    python docs/bench/weak_field.py trace amplitude_x0.5 stationary 0 estimator.iterations=10

``shares`` (Session 9): per seed the final distance and the share of the time after first
reaching 2 m spent within 3 m, and the median terminal error (seeds ``--first``..N-1):

    python docs/bench/weak_field.py shares amplitude_x0.25 straight 10 \
        guidance.refuted_estimate=readings
"""

import argparse
import math
from pathlib import Path
import statistics

from estimate_trace import run_logging_updates   # beside this script

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.scenario import scenario_from

CONFIG = 'config/unknown_field.yaml'


def _params(cell_key: str, motion: str, overrides: list) -> dict:
    cell = next(c for c in mismatch.CELLS if c.key == cell_key)
    p = mismatch.cell_params(Path('config'), CONFIG, motion, cell, 'extended')
    for item in overrides:
        name, value = item.split('=', 1)
        p[name] = type(p[name])(float(value)) if isinstance(p[name], (int, float)) else value
    return p


def _fmt(v) -> str:
    return '-' if v is None else f'{v:.2f}'


def cells(args) -> None:
    """Print one summary line per cell and motion."""
    for key in args.cells.split(','):
        for motion in args.motions.split(','):
            p = _params(key, motion, args.set)
            runs = [mismatch.run_cell(mismatch.MismatchTask('u', motion, key, 'extended', s, p))
                    for s in range(args.seeds)]
            sm = mismatch.summarize(runs)
            final = ' / '.join(f'{r["final_distance_m"]:.1f}' for r in runs)
            print(f'{key} {motion}: {100 * sm["success_rate"]:.0f} % / '
                  f'{_fmt(sm["terminal_error_m"]["median"])} m / '
                  f'{_fmt(sm["time_to_2m_ratio"]["median"])}x; final distances {final} m',
                  flush=True)


def shares(args) -> None:
    """Print one line per cell and motion: successes, final distances, time shares."""
    for key in args.cells.split(','):
        for motion in args.motions.split(','):
            sc = scenario_from(_params(key, motion, args.set))
            runs = [closed_loop.run(sc, seed=s) for s in range(args.first, args.seeds)]
            ok = sum(r['final_distance_m'] <= mismatch.SUCCESS_DISTANCE_M for r in runs)
            share = ' '.join('-' if r['stay_within_3m_share'] is None
                             else f'{r["stay_within_3m_share"]:.2f}' for r in runs)
            print(f'{key} {motion}: {ok}/{len(runs)}; final '
                  + ' '.join(f'{r["final_distance_m"]:.1f}' for r in runs)
                  + f' | within 3 m {share} | median terminal error '
                  f'{statistics.median(r["terminal_error_m"] for r in runs):.2f} m', flush=True)


def _shape(fe, sc) -> str:
    """Return the estimated ellipse's trace columns (empty while the shape is known)."""
    if not sc.estimator.field_model.anisotropy.estimated:
        return ''
    major, minor, theta = fe.ellipse
    return f' {major:.1f} {minor:.1f} {math.degrees(theta):.0f}'


def trace(args) -> None:
    """Print the estimate after every ``--every``-th reading of one run."""
    sc = scenario_from(_params(args.cells, args.motions, args.set))
    rows = []

    def record(est, z, xy, r):
        rows.append((xy, z, est.position_xy(), est.trace_position_covariance(),
                     est.field_estimate(), r, list(getattr(est, 'probabilities', []))))

    out = run_logging_updates(sc, args.seeds, record)
    print(f'final distance {out["final_distance_m"]:.2f} m, estimate error '
          f'{out["terminal_error_m"]:.2f} m, {out["sim_time_s"]:.0f} s')
    print('t  agent  z  estimate  err  closest  trP  A  sigma  b  sd(logA)  sd(logs)  innov  p'
          + ('  major  minor  deg' if sc.estimator.field_model.anisotropy.estimated else ''))
    closest = math.inf
    period = sc.measurement_period
    for i, (xy, z, e, trp, fe, r, p) in enumerate(rows):
        src = sc.source.position_xy(i * period)
        closest = min(closest, math.dist(xy, src))
        if i % args.every == 0 or i == len(rows) - 1:
            print(f'{i * period:5.1f} ({xy[0]:.1f}, {xy[1]:.1f}) {z:.2f} ({e[0]:.1f}, '
                  f'{e[1]:.1f}) {math.dist(e, src):.1f} {closest:.1f} {trp:.1f} '
                  f'{fe.amplitude:.1f} {fe.sigma:.1f} {fe.background:.2f} '
                  f'{fe.log_amplitude_sd:.2f} {fe.log_sigma_sd:.2f} {r.innovation:.2f} '
                  + ' '.join(f'{v:.2f}' for v in p) + _shape(fe, sc))


def main() -> None:
    """Parse the command line and run ``cells`` or ``trace``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('what', choices=('cells', 'trace', 'shares'))
    ap.add_argument('cells', help='cell key(s), comma-separated (trace: one)')
    ap.add_argument('motions', help='motion(s), comma-separated (trace: one)')
    ap.add_argument('seeds', type=int, help='cells: seeds 0..N-1; trace: the seed')
    ap.add_argument('set', nargs='*', help='NAME=VALUE parameter overrides')
    ap.add_argument('--every', type=int, default=50, help='trace: print every N-th reading')
    ap.add_argument('--first', type=int, default=0, help='shares: the first seed')
    args = ap.parse_args()
    {'cells': cells, 'trace': trace, 'shares': shares}[args.what](args)


if __name__ == '__main__':
    main()
