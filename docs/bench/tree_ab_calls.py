"""
Single calls of two code trees side by side in one process (docs/bench/tree_ab.py's pieces).

    nice -n 10 python docs/bench/tree_ab_calls.py BASE_TREE NEW_TREE

The sensor's reading, the EKF's predict and update and the source positions (circular:
the recommended preset's; straight: 0.1 m/s); four rounds alternating the trees, per call
the minimum and the median over rounds of ``timeit`` (minimum of 7 x 20,000, us).
"""

from pathlib import Path
import statistics
import sys
import timeit

import tree_ab   # (docs/bench, this script's folder, is on sys.path)

CONFIG = Path(__file__).resolve().parents[2] / 'config'
CALLS = (('measure', 'sensor.measure((20.0, 21.0), (23.0, 23.0), 1.0)'),
         ('predict', 'ekf.predict(0.1)'),
         ('update', 'ekf.update(3.0, (20.0, 21.0))'),
         ('circular_xy', 'src.position_xy(3.0)'),
         ('straight_xy', 'straight.position_xy(3.0)'))


def _objects(cost) -> dict:
    """Build the called objects from the tree just loaded."""
    from srcseek_ros.bench.common import preset_params
    from srcseek_ros.core.estimators import make_estimator
    from srcseek_ros.core.scenario import scenario_from
    from srcseek_ros.core.source_motion import SourceMotion
    p = preset_params(CONFIG, 'circular', 'recommended', {'guidance.stop_rule': 'never'}, 600.0)
    sc = cost.with_estimator(scenario_from(p), 'ekf_fast')
    return {'ekf': make_estimator(sc.field, sc.estimator, 0), 'sensor': sc.truth.sensor(0),
            'src': sc.source, 'straight': SourceMotion('straight', (23.0, 23.0), 0.1, 0.4)}


def main() -> None:
    """Alternate the trees; print per call the minima, their ratio and the medians."""
    trees = (('base', sys.argv[1]), ('new', sys.argv[2]))
    res: dict = {}
    for rep in range(4):
        for label, tree in trees if rep % 2 == 0 else trees[::-1]:
            env = _objects(tree_ab._load(tree))
            for name, stmt in CALLS:
                best = min(timeit.repeat(stmt, globals=env, number=20000, repeat=7))
                res.setdefault((name, label), []).append(best / 20000 * 1e6)
    for name, _ in CALLS:
        b, n = res[(name, 'base')], res[(name, 'new')]
        print(f'{name:12s} base {min(b):.3f} new {min(n):.3f} us, ratio {min(b) / min(n):.2f}; '
              f'medians {statistics.median(b):.3f} / {statistics.median(n):.3f}')


if __name__ == '__main__':
    main()
