"""
Session 14: one configuration's part 6 runs against another's, seed for seed.

Reads two run-record files of ``bench --parts 6`` (``mismatch_runs.json``, or the
``.jsonl`` files kept in docs/bench), keeps one configuration and filter from each, and
prints one markdown row per motion and cell: success / median terminal error / median
time to 2 m over the straight-line time for each, and the runs the second won (succeeded
where the first failed) and lost.  ``--figure`` draws the second's success against the
mismatch, the figure ``bench`` draws for a whole part 6.  ``--runaway-m M`` adds a column:
the runs whose terminal error (the estimate's distance from the source at the end)
exceeds M metres, before / after (Session 15: the position estimates that run away).
``--after-filter KIND`` pairs another filter's runs with the first's (Session 16: the
unscented and particle filters against the EKF on the same seeds).

    PYTHONPATH=. python docs/bench/mismatch_pair.py BEFORE AFTER [AFTER ...]
        [--config unknown_field] [--after-config NAME] [--figure PNG] [--rename NAME]
        [--write-after JSONL] [--runaway-m M] [--filter KIND] [--after-filter KIND]
"""

import argparse
import json
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from srcseek_ros.bench import figures, mismatch
from srcseek_ros.bench.common import MOTIONS
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M

Key = Tuple[str, str, int]   # motion, cell, seed
MATCHED = [c.key for c in mismatch.CELLS
           if (c.group, c.value) in (('amplitude', 1.0), ('sigma', 1.0), ('background', 0.0))]


def load(path: Path, config: str, kind: str) -> Dict[Key, dict]:
    """Return the runs of ``config`` with filter ``kind`` in a run-record file."""
    text = path.read_text(encoding='utf-8')
    records = json.loads(text) if path.suffix == '.json' else [
        json.loads(line) for line in text.splitlines() if line.strip()]
    return {(r['motion'], r['cell'], r['seed']): r for r in records
            if r['config'] == config and r['filter'] == kind}


def succeeded(r: dict) -> bool:
    """Part 6's success: the agent ends within 3 m of the source."""
    return r['final_distance_m'] is not None and r['final_distance_m'] <= SUCCESS_DISTANCE_M


def _cell(s: dict) -> str:
    t2 = s['time_to_2m_ratio']['median']
    return (f"{100 * s['success_rate']:.0f}% / {s['terminal_error_m']['median']:.2f} / "
            f"{'-' if t2 is None else f'{t2:.2f}'}")


def runaway(r: dict, metres: float) -> bool:
    """Whether the run's estimate ends farther than ``metres`` from the source."""
    e = r['terminal_error_m']
    return e is None or not e <= metres


def table(before: Dict[Key, dict], after: Dict[Key, dict],
          runaway_m: Optional[float] = None) -> Tuple[List[str], List[dict]]:
    """Return markdown lines for every motion and cell in ``after``, and its summary rows."""
    labels = {c.key: c.label for c in mismatch.CELLS}
    order = [(m, c.key) for m in MOTIONS for c in mismatch.CELLS]
    groups: Dict[Tuple[str, str], List[Key]] = {}
    for key in after:
        groups.setdefault(key[:2], []).append(key)
    extra = '' if runaway_m is None else f' terminal error > {runaway_m:g} m |'
    lines = ['| source | truth | before | after | won | lost |' + extra,
             '| --- | --- | --- | --- | --- | --- |' + (' --- |' if extra else '')]
    rows: List[dict] = []
    totals = dict.fromkeys(('before', 'after', 'runs', 'won', 'lost', 'cells_before',
                            'cells_after', 'cells', 'runaway_before', 'runaway_after'), 0)
    for motion, cell in (k for k in order if k in groups):
        keys = sorted(groups[(motion, cell)])
        missing = [k for k in keys if k not in before]
        if missing:
            raise SystemExit(f'{motion} {cell}: seeds {[k[2] for k in missing]} not in BEFORE')
        b = [before[k] for k in keys]
        a = [after[k] for k in keys]
        sb, sa = mismatch.summarize(b), mismatch.summarize(a)
        won = sum(succeeded(x) and not succeeded(y) for x, y in zip(a, b))
        lost = sum(succeeded(y) and not succeeded(x) for x, y in zip(a, b))
        mark = '**' if sa['success_rate'] < 0.95 else ''
        far = (0, 0) if runaway_m is None else (sum(runaway(r, runaway_m) for r in b),
                                                sum(runaway(r, runaway_m) for r in a))
        tail = '' if runaway_m is None else f' {far[0]} / {far[1]} |'
        lines.append(f'| {motion} | {labels[cell]} | {_cell(sb)} | {mark}{_cell(sa)}{mark} | '
                     f'{won} | {lost} |' + tail)
        # the matched world is run once, as amplitude x 1, and drawn in every panel it is in
        for shown in (MATCHED if cell == 'amplitude_x1' else (cell,)):
            rows.append({'motion': motion, 'cell': shown, 'filter': a[0]['filter'], **sa})
        for name, v in (('before', sum(map(succeeded, b))), ('after', sum(map(succeeded, a))),
                        ('runs', len(keys)), ('won', won), ('lost', lost),
                        ('cells_before', sb['success_rate'] >= 0.95),
                        ('cells_after', sa['success_rate'] >= 0.95), ('cells', 1),
                        ('runaway_before', far[0]), ('runaway_after', far[1])):
            totals[name] += v
    lines += ['', f"before {totals['before']} / after {totals['after']} of {totals['runs']} "
              f"runs succeed (won {totals['won']}, lost {totals['lost']}); cells at 95 % or "
              f"more: before {totals['cells_before']}, after {totals['cells_after']} of "
              f"{totals['cells']}"]
    if runaway_m is not None:
        lines[-1] += (f"; terminal error > {runaway_m:g} m: before {totals['runaway_before']}, "
                      f"after {totals['runaway_after']}")
    return lines, rows


def main() -> None:
    """Print the paired table; optionally draw the figure and keep the second's runs."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('before', type=Path, help='run records of the first configuration')
    ap.add_argument('after', type=Path, nargs='+',
                    help='run records of the second (several files: their union)')
    ap.add_argument('--config', default='unknown_field', help='configuration in BEFORE')
    ap.add_argument('--after-config', help='configuration in AFTER (default: --config)')
    ap.add_argument('--filter', default='extended', help='filter in BEFORE (and AFTER)')
    ap.add_argument('--after-filter', help='filter in AFTER (default: --filter)')
    ap.add_argument('--figure', type=Path, help="draw AFTER's success against the mismatch")
    ap.add_argument('--rename', help="name AFTER's runs this in --write-after and --figure")
    ap.add_argument('--write-after', type=Path, help="write AFTER's runs as JSON lines")
    ap.add_argument('--runaway-m', type=float,
                    help='add the runs whose terminal error exceeds this (m), before / after')
    args = ap.parse_args()
    before = load(args.before, args.config, args.filter)
    after: Dict[Key, dict] = {}
    for path in args.after:
        after.update(load(path, args.after_config or args.config,
                          args.after_filter or args.filter))
    if not after:
        raise SystemExit(f'AFTER: no runs of {args.after_config or args.config} with filter '
                         f'{args.after_filter or args.filter}')
    name = args.rename or args.after_config or args.config
    lines, rows = table(before, after, args.runaway_m)
    print('\n'.join(lines))
    if args.figure:
        figures.plot_mismatch(rows, [c.as_dict() for c in mismatch.CELLS],
                              f'{name}: success against the mismatch', args.figure)
    if args.write_after:
        with args.write_after.open('w', encoding='utf-8') as f:
            for key in sorted(after):
                f.write(json.dumps({**after[key], 'config': name}) + '\n')


if __name__ == '__main__':
    main()
