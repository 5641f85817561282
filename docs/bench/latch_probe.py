"""
Session 22: where ``slope_width_near: latched`` latches, one part 6 run at a time.

Runs seeds of one cell and motion of ``bench --parts 6`` with ``config/unknown_field.yaml``
(the EKF bank) and overrides, and prints per seed the final distance, whether the stop rule
stopped the run, the first time within 2 m, the position resets, the time, signal state
and agent position of the loop that first set the latch (none: it never fell), and over the
loops after it how often guidance judged the source stationary and the bank's stationary
probability (largest, median).

    PYTHONPATH=. python docs/bench/latch_probe.py MOTION CELL SEEDS [--set NAME=VALUE ...]

``SEEDS`` comma-separated, e.g. ``0,8,16``; ``CELL`` a part 6 cell, e.g. ``sigma_x0.5``.
"""

import argparse
from pathlib import Path
import statistics

from srcseek_ros.batch import parse_overrides
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.guidance import LoopSwitchingGuidance
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]


def run_logging_latch(sc, seed: int) -> tuple:
    """
    Run ``closed_loop.run(sc, seed)``; return it, the latch and the loops after it.

    The latch: ``(t, signal, (x, y))`` of the loop that set it; after it, one
    ``(judged stationary, stationary probability)`` per loop.
    """
    latch = []
    after = []
    now = {}
    step, bearing = LoopSwitchingGuidance.step, LoopSwitchingGuidance.slope_bearing

    def logged_step(self, t, pose, dt):
        now['t'], now['pose'] = t, pose
        return step(self, t, pose, dt)

    def logged_bearing(self, direction):
        before = self._near_seen
        if before:
            after.append((self.judged_stationary(), self.stationary_probability))
        out = bearing(self, direction)
        if self._near_seen and not before:
            p = now['pose']
            latch.append((round(now['t'], 1), self.signal, (round(p.x, 1), round(p.y, 1))))
        return out

    LoopSwitchingGuidance.step, LoopSwitchingGuidance.slope_bearing = (logged_step,
                                                                       logged_bearing)
    try:
        return closed_loop.run(sc, seed=seed), latch, after
    finally:
        LoopSwitchingGuidance.step, LoopSwitchingGuidance.slope_bearing = step, bearing


def main() -> None:
    """Print one line per seed."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('motion')
    ap.add_argument('cell')
    ap.add_argument('seeds')
    ap.add_argument('--config', default=str(ROOT / 'config' / 'unknown_field.yaml'))
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    args = ap.parse_args()
    cell = mismatch.select_cells([args.cell])[0]
    p = mismatch.cell_params(ROOT / 'config', args.config, args.motion, cell, 'extended')
    p.update(parse_overrides(args.set))
    sc = scenario_from(p)
    for seed in (int(s) for s in args.seeds.split(',')):
        r, latch, after = run_logging_latch(sc, seed)
        probs = sorted(p for _, p in after if p is not None)
        judged = (f', after it {len(after)} loops, judged stationary in '
                  f'{sum(j for j, _ in after)}, stationary probability largest '
                  f'{probs[-1]:.2f} median {statistics.median(probs):.2f}' if probs else '')
        print(f'{args.motion} {args.cell} seed {seed}: final distance '
              f'{r["final_distance_m"]:.2f} m, stopped {r["stopped_early"]}, first within 2 m '
              f'{r["time_to_2m_s"]}, position resets {r["position_resets"]}, latch '
              f'{latch[0] if latch else "none"}{judged}', flush=True)


if __name__ == '__main__':
    main()
