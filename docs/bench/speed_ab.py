"""
Core speed of one code tree, robust to load: the minimum over repeats of us per 0.1 s step.

    PYTHONPATH=<tree> python docs/bench/speed_ab.py LABEL

The recommended preset, joint, stop rule never; the EKF (fast backend) over 5 runs of
600 s and the particle filter (2,000 particles) over 3 runs of 120 s per source, then
predict + update alone.  Prints one JSON line; run two trees alternately to compare them.
"""

import json
import os
from pathlib import Path
import sys

import srcseek_ros
from srcseek_ros.bench import cost
from srcseek_ros.bench.common import preset_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.scenario import scenario_from


def main() -> None:
    """Measure and print."""
    cfg = Path(srcseek_ros.__file__).resolve().parents[1] / 'config'
    out = {'label': sys.argv[1], 'load': os.getloadavg()}
    for kind, dur, reps in (('ekf_fast', 600.0, 5), ('pf', 120.0, 3)):
        for motion in ('stationary', 'straight', 'circular'):
            p = preset_params(cfg, motion, 'recommended', {'guidance.stop_rule': 'never'}, dur)
            sc = cost.with_estimator(scenario_from(p), kind)
            best = min(closed_loop.run(sc, seed=s % 3, strategy='joint')['wall_time_s']
                       for s in range(reps))
            out[f'{kind}/{motion}'] = best / (dur / 0.1) * 1e6
    sc = scenario_from(preset_params(cfg, 'stationary', 'recommended'))
    for kind in ('ekf_fast', 'pf'):
        out[f'{kind}/predict+update'] = cost.ekf_update_us(
            cost.with_estimator(sc, kind), 1000 if kind == 'pf' else 5000)['min_us']
    out['load_end'] = os.getloadavg()
    print(json.dumps(out))


if __name__ == '__main__':
    main()
