"""
The particle filter's step, old against new, side by side in one process (part 3a's code).

    PYTHONPATH=. nice -n 10 python docs/bench/pf_step_ab.py [REPEATS] [OUT.jsonl]

Each repeat measures every variant in turn (so they share the host's load): predict +
update (``bench.cost.ekf_update_us``, median of 5 x 1,000), the step as the batch simulator
runs it with the estimate guidance reads (``bench.cost.bank_step_us``, 3,000 steps, wall and
CPU) and the closed loop (``bench.cost.batch_speed``: recommended preset, joint, stop rule
never, seeds 0-2, 600 s, three sources; wall, and CPU time around it).  Variants: the
config's step (``pf``: the fused kernel on Box-Muller normals since session 22), the
reference step (``estimator.pf_kernel: reference``, ziggurat normals, noise every predict:
the filter as before), the fused kernel on the ziggurat's normals (the files' step before
session 22), and the fused kernel with the noise every 10 predicts (``bench.cost.PF_STEPS``).
Prints one JSON line per repeat and variant, then the medians and the load.
"""

import json
import os
from pathlib import Path
import statistics
import sys
import time

from srcseek_ros.bench import cost
from srcseek_ros.bench.common import preset_params
from srcseek_ros.core.scenario import scenario_from

VARIANTS = ('pf',) + tuple(cost.PF_STEPS)   # pf, pf_reference, pf_fused, pf_fast
CONFIG = Path('config')


def measure(name: str) -> dict:
    """All three figures of one variant."""
    sc = cost.with_estimator(scenario_from(preset_params(CONFIG, 'stationary', 'recommended')),
                             name)
    update = cost.ekf_update_us(sc, 1000)['median_us']
    step = cost.bank_step_us(sc, 3000)
    c0 = time.process_time()
    loop = cost.batch_speed(CONFIG, None, (0, 1, 2), name)
    cpu = time.process_time() - c0
    steps = sum(b['sim_s'] for b in loop.values()) / 0.1
    return {'variant': name, 'load': os.getloadavg()[0], 'update_us': update,
            'step_wall_us': step['wall_us'], 'step_cpu_us': step['cpu_us'],
            'loop_us_per_step': {m: b['us_per_step'] for m, b in loop.items()},
            'loop_x_real_time': {m: b['sim_s_per_wall_s'] for m, b in loop.items()},
            'loop_cpu_us_per_step': cpu / steps * 1e6}


def main(repeats: int = 3, out: str = '') -> None:
    """Alternate the variants ``repeats`` times; print lines and medians."""
    rows = []
    for _ in range(repeats):
        for name in VARIANTS:
            row = measure(name)
            rows.append(row)
            line = json.dumps(row)
            print(line, flush=True)
            if out:
                with open(out, 'a') as f:
                    f.write(line + '\n')
    print('load average', os.getloadavg())
    for name in VARIANTS:
        mine = [r for r in rows if r['variant'] == name]

        def med(key, sub=None):
            return statistics.median(r[key] if sub is None else r[key][sub] for r in mine)
        loops = ' / '.join(f'{med("loop_x_real_time", m):.0f}'
                           for m in ('stationary', 'straight', 'circular'))
        print(f'{name}: predict+update {med("update_us"):.1f} us, step+read '
              f'{med("step_wall_us"):.1f} us wall {med("step_cpu_us"):.1f} CPU, closed loop '
              f'{med("loop_cpu_us_per_step"):.1f} CPU us per step, x real time (wall) {loops}')


if __name__ == '__main__':
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3, sys.argv[2] if len(sys.argv) > 2 else '')
