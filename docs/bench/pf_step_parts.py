"""
Session 22: where the particle filter's closed-loop step goes, method by method.

Runs the recommended preset's circular source (joint, stop rule never, seeds 0-2, 600 s)
with the particle filter at the config's step, each named method of
``ParticleSourceEstimator`` wrapped by a wall-clock timer, and prints the whole loop's and
each method's microseconds per 0.1 s step.  Timers nest: ``_fused_update`` includes the
``_build_powers``, ``_resample`` and ``_fused_moments`` it calls.

    PYTHONPATH=. python docs/bench/pf_step_parts.py [ziggurat|box_muller]
"""

from dataclasses import replace
import functools
from pathlib import Path
import sys
import time

from srcseek_ros.bench.common import preset_params
from srcseek_ros.bench.cost import with_estimator
from srcseek_ros.core import closed_loop
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.scenario import scenario_from

CONFIG = Path(__file__).resolve().parents[2] / 'config'
METHODS = ('_draw_noise', '_build_powers', '_fused_update', '_resample', '_fused_moments')


def main(normals: str = 'box_muller') -> None:
    """Print the loop's and each method's us per step."""
    spent = dict.fromkeys(METHODS, 0.0)
    originals = {name: getattr(ParticleSourceEstimator, name) for name in METHODS}

    def timed(name, fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapper

    p = preset_params(CONFIG, 'circular', 'recommended', {'guidance.stop_rule': 'never'})
    sc = with_estimator(scenario_from(p), 'pf')
    sc = replace(sc, estimator=replace(sc.estimator, pf_normals=normals))
    for name, fn in originals.items():
        setattr(ParticleSourceEstimator, name, timed(name, fn))
    try:
        wall = steps = 0
        for seed in (0, 1, 2):
            r = closed_loop.run(sc, seed=seed, strategy='joint')
            wall += r['wall_time_s']
            steps += round(r['sim_time_s'] / sc.control_period)
    finally:
        for name, fn in originals.items():
            setattr(ParticleSourceEstimator, name, fn)
    print(f'{normals}: loop {wall / steps * 1e6:.1f} us per step; '
          + ', '.join(f'{n} {t / steps * 1e6:.1f}' for n, t in spent.items()))


if __name__ == '__main__':
    main(*sys.argv[1:2])
