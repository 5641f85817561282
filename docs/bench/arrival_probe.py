"""
Arrival of ``config/unknown_field.yaml`` on the part 6 world, per seed: the zigzag widths.

    PYTHONPATH=. python docs/bench/arrival_probe.py --motions straight --seeds 0-9 \
        --set zigzag_width=bearing --set zigzag_min_deg=20

``--set`` overrides a ``GuidanceConfig`` field (``guidance.`` dropped); the world is the
matched cell of ``bench --parts 6`` (``mismatch.cell_params``, amplitude x 1, EKF), so the
times are those of the bench (a run is deterministic per seed; ``--duration`` only cuts
it: time to 2 m is unchanged if reached).  ``--gradient MIN,POWER,NEAR`` replaces the
width by an exploratory rule that is not in the package (docs/BENCHMARKS.md part 6,
Session 6): ``MIN + (max - MIN) g^POWER``, ``g = (r / s) exp((1 - (r / s)^2) / 2)`` the
believed field's gradient at the agent over its largest (at ``r = s``), widest within
``NEAR`` s of the estimate.  Prints the time to 2 m over the straight-line time per seed
and, per motion, the bench's median (``quantiles``: the lower median, an unreached run
counted as never) and the mean of those that arrived.
"""

import argparse
import math
from pathlib import Path

import srcseek_ros
from srcseek_ros.bench.common import quantiles, straight_line_time
from srcseek_ros.bench.mismatch import Cell, cell_params
from srcseek_ros.core import closed_loop, guidance
from srcseek_ros.core.scenario import scenario_from


def gradient_width(minimum: float, power: float, near: float):
    """Return a ``zigzag_angle`` method: the exploratory gradient-strength rule."""
    def zigzag_angle(self, trace_p, agent=None, estimate=None):
        widest = self.config.zigzag_angle_deg
        if agent is None or estimate is None:
            return math.radians(widest)
        r = math.dist(agent, estimate) / self.scale
        lost = 1.0 if r < near else min((r * math.exp((1.0 - r * r) / 2.0)) ** power, 1.0)
        return math.radians(minimum + (widest - minimum) * lost)
    return zigzag_angle


def seeds(text: str):
    """``0-9`` or ``0,3,5``."""
    if '-' in text:
        lo, hi = text.split('-')
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(',')]


def main() -> None:
    """Run and print."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--motions', default='stationary,straight,circular')
    ap.add_argument('--seeds', type=seeds, default=seeds('0-9'))
    ap.add_argument('--duration', type=float, default=150.0)
    ap.add_argument('--set', action='append', default=[], metavar='FIELD=VALUE')
    ap.add_argument('--gradient', help='MIN,POWER,NEAR: the exploratory rule')
    a = ap.parse_args()
    over = {}
    for item in a.set:
        name, value = item.split('=', 1)
        try:
            over[name] = float(value)
        except ValueError:
            over[name] = value
    if a.gradient:
        guidance.LoopSwitchingGuidance.zigzag_angle = gradient_width(
            *(float(v) for v in a.gradient.split(',')))
    cfg = Path(srcseek_ros.__file__).resolve().parents[1] / 'config'
    for motion in a.motions.split(','):
        ratios = []
        for seed in a.seeds:
            p = cell_params(cfg, str(cfg / 'unknown_field.yaml'), motion,
                            Cell('amplitude', 1.0), 'extended', a.duration)
            p.update({f'guidance.{k}': v for k, v in over.items()})
            r = closed_loop.run(scenario_from(p), seed=seed)
            t2 = r['time_to_2m_s']
            ratios.append(None if t2 is None else round(t2 / straight_line_time(p), 3))
        reached = [q for q in ratios if q is not None]
        stats = quantiles(ratios, unreached_inf=True)   # the bench's median (lower)
        print(f'{motion}: {ratios} median {stats["median"]} mean {stats["mean"]:.3f} '
              f'reached {len(reached)}/{len(ratios)}', flush=True)


if __name__ == '__main__':
    main()
