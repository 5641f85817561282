"""
Whether two benchmark outputs hold the same numbers, wherever their seeds ran.

    python -m srcseek_ros.bench.compare OUT_A OUT_B

Issue 12: the benchmark on a Dask cluster must give the numbers of the in-process run.
Every run is seeded, so two outputs of the same command differ only where they describe the
machine or the invocation: wall times, the engine, the load, dates, the command line, the
output directory in figure paths, the checkout a params file was read from (an absolute
``.../config/NAME.yaml`` counts as ``CONFIG/NAME.yaml``: two clones of one commit differ
only there; a different file's content shows in the results), and part 3, which measures
cost.  This walks both
``bench.json`` files (and ``runs.json``, the runs of parts 1-2, and ``mismatch_runs.json``,
part 6's, where both have them) with
:func:`srcseek_ros.montecarlo.run_differences` and lists every other difference.  Exit code
0 when there is none, 1 when there is, 2 when an output cannot be read.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import List, Optional, Sequence

from srcseek_ros.bench import mismatch
from srcseek_ros.montecarlo import run_differences, WALL_FIELDS

# Keys that describe the invocation or the machine, not the results.
INVOCATION_FIELDS = frozenset({'command', 'started', 'machine', 'workers', 'engine',
                               'engine_start_s', 'json_name', 'updates'})

# Parts that measure cost (time, CPU, latency): they differ from run to run by design.
COST_PARTS = frozenset({'part3', 'part3b', 'part3c'})

IGNORED = WALL_FIELDS | INVOCATION_FIELDS | COST_PARTS


class CompareError(Exception):
    """An output directory without a readable ``bench.json``; the message is one line."""


def _load(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError) as e:
        raise CompareError(f'cannot read {path}: {e}') from None


def _relative(value: object, out: str) -> object:
    """Put ``OUT`` for ``out`` in the paths of ``value``, ``CONFIG/X.yaml`` for a checkout's."""
    if isinstance(value, dict):
        return {k: _relative(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [_relative(v, out) for v in value]
    if isinstance(value, str) and value.startswith(out):
        return 'OUT' + value[len(out):]
    if isinstance(value, str) and value.startswith('/') and value.endswith('.yaml'):
        path = Path(value)
        if path.parent.name == 'config':
            return f'CONFIG/{path.name}'
    return value


def differences(out_a: Path, out_b: Path, limit: int = 50) -> List[str]:
    """Where the benchmark outputs in two directories differ, what measures the machine aside."""
    found: List[str] = []
    for name, required in (('bench.json', True), ('runs.json', False),
                           (mismatch.RUNS_FILE, False)):
        pa, pb = Path(out_a) / name, Path(out_b) / name
        if not required and not (pa.exists() and pb.exists()):
            if pa.exists() != pb.exists():
                found.append(f'{name}: only in {out_a if pa.exists() else out_b}')
            continue
        a = _relative(_load(pa), str(Path(out_a).resolve()))
        b = _relative(_load(pb), str(Path(out_b).resolve()))
        if name == 'bench.json' and not (isinstance(a, dict) and isinstance(b, dict)):
            raise CompareError(f'{pa} or {pb} is not a benchmark result (a JSON object)')
        if isinstance(a, dict):  # one result: its paths without run_differences' '[0]'
            found += [f'{name}{d[3:]}' for d in run_differences([a], [b], IGNORED, limit)]
        else:
            found += [f'{name}{d}' for d in run_differences(a, b, IGNORED, limit)]
    return found[:limit]


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point: print the differences (or that there are none); exit 0, 1 or 2."""
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros.bench.compare',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('out_a', type=Path, help='one bench --out directory')
    ap.add_argument('out_b', type=Path, help='the other')
    ap.add_argument('--limit', type=int, default=50, help='differences listed at most')
    args = ap.parse_args(argv)
    try:
        found = differences(args.out_a, args.out_b, max(1, args.limit))
    except CompareError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    for line in found:
        print(line)
    if not found:
        print(f'same numbers: {args.out_a} and {args.out_b} differ only in wall times, '
              'the engine, the machine and part 3 (cost)')
    return 1 if found else 0


if __name__ == '__main__':
    sys.exit(main())
