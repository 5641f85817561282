"""
Where the estimate and the agent sit against a moving source, per seed, from 200 s on.

Session 9 (docs/BENCHMARKS.md part 6, "Session 9: spread and far start").

Along = along the source's velocity (negative: behind it), left = to its left (the
circular source turns left, so negative is outside the turn).  Per bank member (stationary,
random walk, constant velocity) the along-track offset, the bank's speed (the mixture's:
the members without a velocity count zero), the velocity's direction against the truth's,
the mean model probabilities and the share of the time the agent is beyond 3 m.  The world
is part 6's (``weak_field.py``'s ``mismatch.cell_params``), with ``NAME=VALUE`` overrides.

    PYTHONPATH=. python docs/bench/track_lag.py sigma_x2 circular 0-5
    PYTHONPATH=. python docs/bench/track_lag.py sigma_x2 circular 5-6 estimator.bank_cv_noise=1e-4
"""

import math
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))

import weak_field  # noqa: E402  (this folder's script: part 6's world and its overrides)

from srcseek_ros.core.scenario import scenario_from  # noqa: E402

START_S = 200.0


def _mean(v: list) -> float:
    return sum(v) / len(v)


def one(cell: str, motion: str, seed: int, overrides: list) -> str:
    """Return one seed's summary line."""
    sc = scenario_from(weak_field._params(cell, motion, overrides))
    rows = []

    def record(est, z, xy, r):
        members = [tuple(m.position) for m in getattr(est, 'members', [])]
        rows.append((xy, members, tuple(est.position), tuple(est.velocity()),
                     list(getattr(est, 'probabilities', []))))

    out = weak_field.run_recorded(sc, seed, record)
    period = sc.measurement_period
    acc = {k: [] for k in ('est', 'est_left', 'agent', 'agent_est', 'far', 'speed', 'vdir')}
    members, probs = [], []
    for i, (xy, mem, est, v, p) in enumerate(rows):
        t = i * period
        if t < START_S:
            continue
        s = sc.source.position_xy(t)
        s2 = sc.source.position_xy(t + period)
        ux, uy = s2[0] - s[0], s2[1] - s[1]
        n = math.hypot(ux, uy) or 1.0
        ux, uy = ux / n, uy / n

        def along(e, s=s, ux=ux, uy=uy):
            return (e[0] - s[0]) * ux + (e[1] - s[1]) * uy

        acc['est'].append(along(est))
        acc['est_left'].append(-(est[0] - s[0]) * uy + (est[1] - s[1]) * ux)
        acc['agent'].append(along(xy))
        acc['agent_est'].append(math.dist(xy, est))
        acc['far'].append(math.dist(xy, s) > 3.0)
        acc['speed'].append(math.hypot(*v))
        d = math.degrees(math.atan2(v[1], v[0]) - math.atan2(uy, ux))
        acc['vdir'].append((d + 180.0) % 360.0 - 180.0)
        members.append([along(m) for m in mem])
        probs.append(p)
    line = (f'seed {seed}: final {out["final_distance_m"]:.2f} m, estimate error '
            f'{out["terminal_error_m"]:.2f} m | estimate along {_mean(acc["est"]):+.2f} left '
            f'{_mean(acc["est_left"]):+.2f} | agent along {_mean(acc["agent"]):+.2f}, from the '
            f'estimate {_mean(acc["agent_est"]):.2f}, beyond 3 m {_mean(acc["far"]):.2f} | '
            f'speed {_mean(acc["speed"]):.3f} m/s, direction {_mean(acc["vdir"]):+.1f} deg')
    if members and members[0]:
        cols = list(zip(*members))
        line += ' | members along ' + ' '.join(f'{_mean(c):+.2f}' for c in cols)
        line += ', p ' + ' '.join(f'{_mean(c):.2f}' for c in zip(*probs))
    return line


def main() -> None:
    """Parse ``CELL MOTION LO-HI [NAME=VALUE ...]`` and print a line a seed."""
    cell, motion, seeds = sys.argv[1:4]
    lo, hi = (int(x) for x in seeds.split('-'))
    for seed in range(lo, hi + 1):
        print(one(cell, motion, seed, sys.argv[4:]), flush=True)


if __name__ == '__main__':
    main()
