"""
Session 8 traces (docs/BENCHMARKS.md part 6, "Session 8: arrival on moving sources").

Per switching point of ``config/unknown_field.yaml`` in part 6's matched world
(``mismatch.cell_params``, amplitude x 1, EKF): the range to the source, the error of the
chosen direction and of the estimate's bearing against the true bearing (deg), whether
the loop climbed the readings' slope, the overshoot (deg), the estimate error and the
heading error against the slope that ``zigzag_width: slope`` would use (deg, -1: none).
One summary line a seed: time to 2 m, loops and climbs before it, mean direction and
estimate bearing errors, climbs after it, the median estimate error over the switching
points from 60 s after arrival to the end ("track-err"), terminal error, final distance.

    PYTHONPATH=. python docs/bench/arrival_trace.py straight 0,1,2 600
    PYTHONPATH=. python docs/bench/arrival_trace.py straight 1 120 v=1 zigzag_angle_deg=40
"""

import math
from pathlib import Path
import sys

import srcseek_ros
from srcseek_ros.bench.common import straight_line_time
from srcseek_ros.bench.mismatch import Cell, cell_params
from srcseek_ros.core import closed_loop, guidance
from srcseek_ros.core.scenario import scenario_from


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def trace_seed(motion: str, seed: int, duration: float, over: dict, verbose: bool) -> None:
    """Run one seed with every switching point logged; print the summary (and rows)."""
    cfg = Path(srcseek_ros.__file__).resolve().parents[1] / 'config'
    p = cell_params(cfg, str(cfg / 'unknown_field.yaml'), motion, Cell('amplitude', 1.0),
                    'extended', duration)
    p.update({f'guidance.{k}': _value(v) for k, v in over.items()})
    sc = scenario_from(p)
    rows = []
    switch = guidance.LoopSwitchingGuidance._switch

    def logged(self, t, at, yaw):
        climbs = self.climbs
        ev = switch(self, t, at, yaw)
        src = sc.source.position_xy(t)
        true = math.atan2(src[1] - at.y, src[0] - at.x)
        chosen = math.atan2(ev.direction[1], ev.direction[0])
        est = math.atan2(ev.estimate[1] - at.y, ev.estimate[0] - at.x)
        b = self.slope_bearing(ev.direction) if self.config.found_slope_chi2 > 0 else None
        rows.append((t, math.dist(at.xy, src),
                     math.degrees(guidance.wrap_angle(chosen - true)),
                     math.degrees(guidance.wrap_angle(est - true)), self.climbs > climbs,
                     math.degrees(ev.planned_turn - abs(ev.alpha)),
                     math.dist(ev.estimate, src), -1.0 if b is None else math.degrees(b)))
        return ev

    guidance.LoopSwitchingGuidance._switch = logged
    try:
        r = closed_loop.run(sc, seed=seed)
    finally:
        guidance.LoopSwitchingGuidance._switch = switch
    t2 = r['time_to_2m_s']
    pre = [x for x in rows if t2 is None or x[0] <= t2]
    post = [x for x in rows if t2 is not None and x[0] > t2]
    track = sorted(x[6] for x in post if x[0] > t2 + 60.0)
    n = max(len(pre), 1)
    ratio = '-' if t2 is None else f'{t2 / straight_line_time(p):.3f}'
    print(f'{motion} seed {seed}: t2 {t2} ratio {ratio} loops_pre {len(pre)} climbs_pre '
          f'{sum(1 for x in pre if x[4])} |d-err| {sum(abs(x[2]) for x in pre) / n:.1f} '
          f'|est-bearing-err| {sum(abs(x[3]) for x in pre) / n:.1f} deg mean past '
          f'{sum(x[5] for x in pre) / n:.1f}; post climbs {sum(1 for x in post if x[4])}/'
          f'{len(post)} track-err '
          f'{track[len(track) // 2] if track else math.nan:.2f} term '
          f'{r["terminal_error_m"]:.2f} final {r["final_distance_m"]:.2f}', flush=True)
    if verbose:
        for x in rows:
            print('  t %.1f range %.1f d-err %.1f est-err %.1f climb %d past %.0f '
                  'esterr %.2f slope-b %.1f' % x)


def main() -> None:
    """``MOTION SEEDS DURATION [v=1] [FIELD=VALUE ...]`` (``FIELD``: guidance's, no prefix)."""
    motion, seeds, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
    over = dict(a.split('=', 1) for a in sys.argv[4:])
    verbose = over.pop('v', '0') == '1'
    for seed in (int(s) for s in seeds.split(',')):
        trace_seed(motion, seed, duration, over, verbose)


if __name__ == '__main__':
    main()
