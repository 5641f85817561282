"""
Speed of the motion bank (``config/unknown_field.yaml``) in one code tree.

    PYTHONPATH=<tree> python docs/bench/bank_speed.py LABEL [REPEATS]

Per repeat: one bank step (predict + update + the estimate guidance reads, as the batch
simulator calls them) in microseconds, the mean over 3,000 steps of a 1 m loop near the
source; then one 600 s closed-loop run of the file (stationary source, seed 0) in
seconds.  Both as wall time and as this process's CPU time (``time.process_time``: on a
shared, loaded host the wall time includes the waits for a core, the CPU time does not).
Prints one JSON line with every repeat, the medians and the load average.
"""

import json
import os
from pathlib import Path
import statistics
import sys
import time

import numpy as np

import srcseek_ros
from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.guidance import estimator_reader
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate


def bank_step_us(sc, n: int = 3000) -> tuple:
    """Mean (wall, CPU) time of predict + update + read over ``n`` steps (us)."""
    pose = Pose2D(20.0, 20.0, 0.0)
    rng = np.random.default_rng(0)
    truth = sc.source.position_xy(0.0)
    inputs = []
    for _ in range(n):
        inputs.append((pose.xy, sc.field.measure(pose.xy, truth, float(rng.standard_normal()))))
        pose = propagate(pose, 0.6, 0.6, 0.1)
    est = make_estimator(sc.field, sc.estimator, 0)
    read = estimator_reader(est)
    t0, c0 = time.perf_counter(), time.process_time()
    for xy, z in inputs:
        est.predict(0.1)
        est.update(z, xy)
        read()
    return ((time.perf_counter() - t0) / n * 1e6, (time.process_time() - c0) / n * 1e6)


def main() -> None:
    """Measure and print."""
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    cfg = Path(srcseek_ros.__file__).resolve().parents[1] / 'config' / 'unknown_field.yaml'
    sc = scenario_from(core_params.resolve(core_params.read_params_file(str(cfg)),
                                           strict=False))
    keys = ('step_wall_us', 'step_cpu_us', 'run_wall_s', 'run_cpu_s')
    out = {'label': sys.argv[1], 'load': os.getloadavg(), **{k: [] for k in keys}}
    for _ in range(repeats):
        wall, cpu = bank_step_us(sc)
        out['step_wall_us'].append(round(wall, 1))
        out['step_cpu_us'].append(round(cpu, 1))
        c0 = time.process_time()
        run = closed_loop.run(sc, seed=0)
        out['run_cpu_s'].append(round(time.process_time() - c0, 2))
        out['run_wall_s'].append(round(run['wall_time_s'], 2))
    out['final_distance_m'] = run['final_distance_m']
    out['terminal_error_m'] = run['terminal_error_m']
    for k in keys:
        out[f'median_{k}'] = statistics.median(out[k])
    out['load_end'] = os.getloadavg()
    print(json.dumps(out))


if __name__ == '__main__':
    main()
