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

import importlib.util
import json
import os
from pathlib import Path
import statistics
import sys
import time

import srcseek_ros
from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.scenario import scenario_from

# The step's timing loop is bench part 3a's (srcseek_ros/bench/cost.py of the tree this
# script is in), run against the srcseek_ros on PYTHONPATH: an older tree has no copy of it.
_COST = Path(__file__).resolve().parents[2] / 'srcseek_ros' / 'bench' / 'cost.py'
_spec = importlib.util.spec_from_file_location('_bank_cost', _COST)
_cost = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_cost)


def main() -> None:
    """Measure and print."""
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    cfg = Path(srcseek_ros.__file__).resolve().parents[1] / 'config' / 'unknown_field.yaml'
    sc = scenario_from(core_params.resolve(core_params.read_params_file(str(cfg)),
                                           strict=False))
    keys = ('step_wall_us', 'step_cpu_us', 'run_wall_s', 'run_cpu_s')
    out = {'label': sys.argv[1], 'load': os.getloadavg(), **{k: [] for k in keys}}
    for _ in range(repeats):
        step = _cost.bank_step_us(sc)
        wall, cpu = step['wall_us'], step['cpu_us']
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
