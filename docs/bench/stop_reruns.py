"""
Session 18: rerun the part 6 runs that a change acting only at a stop can alter.

A setting that acts only where the stop rule fires (``guidance.found_level_sigma``,
``guidance.resume_sigma``, or turning either off) leaves every run in which the stop rule
never fired as it was, bit for bit: the same readings, estimates and commands up to the
first stop.  Given the records of one configuration (``RUNS``, a ``bench --parts 6``
record file: ``mismatch_runs.json`` or a ``.jsonl``), this reruns the runs that stopped,
left a stop or had one refused (``stopped``, ``resumes``, ``found_refusals``,
``level_refusals``) with the configuration file and ``--set`` overrides, copies the
others, and writes the whole set under ``--name``: a part 6 record file of the changed
configuration, with its cost the reruns alone.  ``--check K`` also reruns the first K of
the copied runs and stops if any ends otherwise (the code is not the code of ``RUNS``, or
the change acts elsewhere too).

    PYTHONPATH=. python docs/bench/stop_reruns.py RUNS --config NAME --file CONFIG.yaml
        --name NEW --out NEW.jsonl [--set NAME=VALUE ...] [--check K] [--workers N]
        [--duration S]
"""

import argparse
import json
from pathlib import Path
import sys
from typing import List, Optional

from srcseek_ros.batch import parse_overrides
from srcseek_ros.bench import mismatch
from srcseek_ros.bench.common import run_tasks

ROOT = Path(__file__).resolve().parents[2]
STOP_COUNTS = ('resumes', 'found_refusals', 'level_refusals')
COMPARED = ('final_distance_m', 'terminal_error_m', 'sim_time_s')


def load(path: Path, config: str) -> List[dict]:
    """Return the records of ``config`` in a part 6 record file (.json list or .jsonl)."""
    text = Path(path).read_text(encoding='utf-8')
    records = json.loads(text) if Path(path).suffix == '.json' else [
        json.loads(line) for line in text.splitlines() if line.strip()]
    return [r for r in records if r['config'] == config]


def stop_fired(record: dict) -> bool:
    """Whether the stop rule fired in the run: stopped, left a stop or had one refused."""
    if 'stopped' not in record:
        raise ValueError('the records predate the stop counts (stopped, resumes, '
                         'found_refusals, level_refusals): rerun them with this code')
    return bool(record['stopped']) or any(record.get(k, 0) for k in STOP_COUNTS)


def task_of(record: dict, config_file: str, name: str, over: dict,
            duration: Optional[float] = None) -> mismatch.MismatchTask:
    """Return the task of ``record``'s run under ``config_file`` and ``over``."""
    cell = mismatch.select_cells([record['cell']])[0]
    p = mismatch.cell_params(ROOT / 'config', config_file, record['motion'], cell,
                             record['filter'], duration=duration)
    p.update(over)
    return mismatch.MismatchTask(name, record['motion'], record['cell'], record['filter'],
                                 int(record['seed']), p)


def same_run(a: dict, b: dict) -> bool:
    """Whether two records of one run end alike (to the records' rounding)."""
    def close(x, y):
        if x is None or y is None:
            return x is y
        return abs(x - y) <= 1e-5 * max(1.0, abs(x))
    return all(close(a[k], b[k]) for k in COMPARED)


def main(argv=None) -> int:
    """Rerun, check, write."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('runs', type=Path)
    ap.add_argument('--config', required=True, help='configuration name in RUNS')
    ap.add_argument('--file', required=True, help='its params file (config/*.yaml)')
    ap.add_argument('--name', required=True, help='configuration name of the output')
    ap.add_argument('--out', type=Path, required=True, help='output .jsonl')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--check', type=int, default=0, metavar='K')
    ap.add_argument('--workers', type=int, default=1)
    ap.add_argument('--duration', type=float, default=None)
    args = ap.parse_args(argv)
    over = parse_overrides(args.set)
    records = load(args.runs, args.config)
    if not records:
        print(f'no runs of {args.config!r} in {args.runs}', file=sys.stderr)
        return 2
    fired = [r for r in records if stop_fired(r)]
    untouched = [r for r in records if not stop_fired(r)]
    checked = untouched[:max(args.check, 0)]
    tasks = [task_of(r, args.file, args.name, over, args.duration) for r in fired + checked]
    results = run_tasks(mismatch.run_cell, tasks, args.workers, 'stop reruns')
    new = dict(zip([id(r) for r in fired + checked], results))
    fired_ids = {id(r) for r in fired}
    for r in checked:
        if not same_run(r, new[id(r)]):
            print(f'{r["motion"]} {r["cell"]} seed {r["seed"]} ends otherwise than in '
                  f'{args.runs}: not the same code, or the change acts beyond the stop',
                  file=sys.stderr)
            return 1
    with open(args.out, 'w', encoding='utf-8') as fh:
        for r in records:
            out = new[id(r)] if id(r) in fired_ids else replace_config(r, args.name)
            fh.write(json.dumps(out) + '\n')
    print(f'{len(fired)} of {len(records)} runs rerun, {len(checked)} checked, '
          f'written to {args.out}')
    return 0


def replace_config(record: dict, name: str) -> dict:
    """Return ``record`` under configuration ``name``."""
    return {**record, 'config': name}


if __name__ == '__main__':
    sys.exit(main())
