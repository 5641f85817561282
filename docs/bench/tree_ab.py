"""
Two code trees' closed loops side by side in ONE process, interleaved (part 3a's runs).

    nice -n 10 python docs/bench/tree_ab.py BASE_TREE NEW_TREE [ROUNDS] [KIND] [OUT.jsonl]

Each round imports ``srcseek_ros`` from one tree, runs part 3a's closed loop
(``bench.cost.batch_speed``: recommended preset, joint, stop rule never, seeds 0-2, 600 s,
three sources; ``KIND`` one of ``bench.cost.ESTIMATORS`` / ``PF_STEPS``, default
``ekf_fast``), drops every ``srcseek_ros`` module and does the same with the other tree,
alternating which goes first.  numpy, filterpy and the interpreter stay loaded, so both
trees run under the same process state and the same host load.  Per round and tree: wall
and CPU (``time.process_time``) us per 0.1 s step, and the runs' final metrics (which must
be equal: a pure speedup changes no result).  Prints one JSON line per round and tree,
then the medians, their ratio and the load.
"""

import json
import os
from pathlib import Path
import statistics
import sys
import time


def _load(tree: str):
    """Import ``srcseek_ros`` from ``tree`` (dropping any copy loaded before)."""
    for name in [m for m in sys.modules if m == 'srcseek_ros' or m.startswith('srcseek_ros.')]:
        del sys.modules[name]
    sys.path.insert(0, tree)
    try:
        from srcseek_ros.bench import cost
    finally:
        sys.path.remove(tree)
    return cost


def _outcomes(cost, config: Path, kind: str) -> list:
    """Return the final metrics of one seed per source (the A/B trees must agree)."""
    from srcseek_ros.bench.common import preset_params
    from srcseek_ros.core import closed_loop
    from srcseek_ros.core.scenario import scenario_from
    out = []
    for motion in ('stationary', 'straight', 'circular'):
        p = preset_params(config, motion, 'recommended', {'guidance.stop_rule': 'never'}, 120.0)
        r = closed_loop.run(cost.with_estimator(scenario_from(p), kind), seed=1,
                            strategy='joint')
        out.append([r['final_distance_m'] if 'final_distance_m' in r else None,
                    r['final_estimate'], r['final_agent'], len(r['switches'])])
    return out


def _emit(row: dict, out: str) -> None:
    """Print ``row`` as one JSON line, and append it to ``out`` if given."""
    line = json.dumps(row)
    print(line, flush=True)
    if out:
        with open(out, 'a') as f:
            print(line, file=f)


def main() -> None:
    """Alternate the trees; print lines and medians."""
    base, new = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    kind = sys.argv[4] if len(sys.argv) > 4 else 'ekf_fast'
    out = sys.argv[5] if len(sys.argv) > 5 else ''
    config = Path(__file__).resolve().parents[2] / 'config'
    rows = []
    print('load average', os.getloadavg(), flush=True)
    for k in range(rounds):
        for label, tree in ((('base', base), ('new', new)) if k % 2 == 0
                            else (('new', new), ('base', base))):
            cost = _load(tree)
            c0 = time.process_time()
            loop = cost.batch_speed(config, None, (0, 1, 2), kind)
            cpu = time.process_time() - c0
            steps = sum(b['sim_s'] for b in loop.values()) / 0.1
            row = {'round': k, 'tree': label, 'path': tree, 'kind': kind,
                   'load': os.getloadavg()[0],
                   'us_per_step': {m: b['us_per_step'] for m, b in loop.items()},
                   'x_real_time': {m: b['sim_s_per_wall_s'] for m, b in loop.items()},
                   'cpu_us_per_step': cpu / steps * 1e6,
                   'outcomes': _outcomes(cost, config, kind) if k < 2 else None}
            rows.append(row)
            _emit(row, out)
    print('load average', os.getloadavg())
    same = all(a['outcomes'] == b['outcomes'] for a in rows for b in rows
               if a['outcomes'] is not None and b['outcomes'] is not None)
    med = {}
    for label in ('base', 'new'):
        mine = [r for r in rows if r['tree'] == label]
        med[label] = {m: statistics.median(r['us_per_step'][m] for r in mine)
                      for m in ('stationary', 'straight', 'circular')}
        med[label]['cpu'] = statistics.median(r['cpu_us_per_step'] for r in mine)
        xs = ' / '.join(f'{0.1e6 / med[label][m]:.0f}'
                        for m in ('stationary', 'straight', 'circular'))
        walls = ' / '.join(f'{med[label][m]:.2f}' for m in ('stationary', 'straight',
                                                            'circular'))
        print(f'{label}: us per step (wall, median) {walls}; '
              f'CPU {med[label]["cpu"]:.2f}; x real time {xs}')
    keys = ('stationary', 'straight', 'circular', 'cpu')
    print('base / new (wall; CPU): '
          + ' / '.join(f'{med["base"][m] / med["new"][m]:.3f}' for m in keys))
    print('same outcomes:', same)


if __name__ == '__main__':
    main()
