"""
Session 20: the spread's shape estimated, but learned only near the estimate (a probe).

Runs part 6 cells with ``config/unknown_field.yaml`` and ``estimator.anisotropy.mode:
estimated`` (EKF bank, fast backend), the shape states ``(e1, e2)`` made Schmidt "consider"
states for every reading taken farther than RADIUS m from the member's position estimate:
no gain on them, so the approach cannot teach the shape a misfit of A or sigma; their
uncertainty still enters the innovation variance and the cross-covariances, and the Joseph
form keeps P right for the reduced gain.  Not in the package: the update is patched here
(``ScalarEKF.update``, ``SourceEstimator._update``).  Prints one JSON line per run.

    PYTHONPATH=. python docs/bench/shape_consider_probe.py RADIUS SEEDS MOTION:CELL[,...]
        # e.g. 5.0 20 circular:amplitude_x0.5,circular:anisotropic
"""

import argparse
import json
import math
from pathlib import Path

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop, ekf, scalar_ekf
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parents[2]
_CONSIDER = [None]   # index of e1 while a reading is taken far from the estimate


def _consider_update(original):
    def update(self, h, y, r, projected=None):
        c = _CONSIDER[0]
        if c is None or self.n <= c + 1:
            return original(self, h, y, r, projected)
        u, s = self.project(h, r) if projected is None else projected
        k = [ui / s for ui in u]
        k[c] = k[c + 1] = 0.0
        self.x = [xi + ki * y for xi, ki in zip(self.x, k)]
        p, n = self.p, self.n
        self.p = [[p[i][j] - k[i] * u[j] - u[i] * k[j] + s * k[i] * k[j] for j in range(n)]
                  for i in range(n)]
    return update


def _far_reading(original, radius: float):
    def update(self, z, agent_xy, variance=None):
        if self._ie is not None and self._fast:
            ex, ey = self.position_xy()
            far = math.hypot(agent_xy[0] - ex, agent_xy[1] - ey) > radius
            _CONSIDER[0] = self._ie if far else None
        try:
            return original(self, z, agent_xy, variance)
        finally:
            _CONSIDER[0] = None
    return update


def main() -> None:
    """Run the cells; one JSON line per run."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('radius', type=float, help='shape learned within this distance (m)')
    ap.add_argument('seeds', type=int, help='seeds 0..N-1 per cell')
    ap.add_argument('cells', help='MOTION:CELL, comma-separated')
    args = ap.parse_args()
    scalar_ekf.ScalarEKF.update = _consider_update(scalar_ekf.ScalarEKF.update)
    ekf.SourceEstimator._update = _far_reading(ekf.SourceEstimator._update, args.radius)
    for motion, cell in (item.split(':') for item in args.cells.split(',')):
        p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                                 motion, mismatch.select_cells([cell])[0], 'extended')
        p['estimator.anisotropy.mode'] = 'estimated'
        sc = scenario_from(p)
        for seed in range(args.seeds):
            r = closed_loop.run(sc, seed=seed)
            print(json.dumps({'motion': motion, 'cell': cell, 'seed': seed,
                              'final_distance_m': r['final_distance_m'],
                              'terminal_error_m': r['terminal_error_m']}), flush=True)


if __name__ == '__main__':
    main()
