"""
Session 12: where part 6's failed runs ended (docs/BENCHMARKS.md part 6, "Session 12").

Reads ``mismatch_runs.json`` (every run of ``bench --parts 6``, beside its ``bench.json``)
and prints, for each configuration, motion and cell below ``--below`` success, how its
failed runs ended: how many came within 2 m of the source at some time and ended beyond
3 m all the same (found, then lost or trailed), how many never came within 2 m, and their
final distances and terminal errors.

    PYTHONPATH=. python docs/bench/mismatch_failures.py OUT [--below 0.95] [--config NAME]
"""

import argparse
import json
from pathlib import Path
import statistics
from typing import Dict, List, Tuple

from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M


def _groups(records: List[dict]) -> Dict[Tuple[str, str, str, str], List[dict]]:
    out: Dict[Tuple[str, str, str, str], List[dict]] = {}
    for r in records:
        out.setdefault((r['config'], r['motion'], r['cell'], r['filter']), []).append(r)
    return out


def _failed(r: dict) -> bool:
    return r['final_distance_m'] is None or r['final_distance_m'] > SUCCESS_DISTANCE_M


def main() -> None:
    """Print one line per cell below the success threshold."""
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('out', type=Path, help='a bench --out directory with mismatch_runs.json')
    ap.add_argument('--below', type=float, default=0.95, help='success rate threshold')
    ap.add_argument('--config', help='only this configuration (e.g. unknown_field)')
    args = ap.parse_args()
    records = json.loads((args.out / 'mismatch_runs.json').read_text(encoding='utf-8'))
    for (config, motion, cell, kind), runs in sorted(_groups(records).items()):
        if args.config and config != args.config:
            continue
        failed = [r for r in runs if _failed(r)]
        success = 1.0 - len(failed) / len(runs)
        if success >= args.below:
            continue
        found = [r for r in failed if r['time_to_2m_ratio'] is not None]
        finals = sorted(r['final_distance_m'] for r in failed)
        errors = [r['terminal_error_m'] for r in failed if r['terminal_error_m'] is not None]
        print(f'{config} {motion} {cell} {kind}: {100 * success:.0f} % of {len(runs)}; '
              f'{len(failed)} failed: {len(found)} had come within 2 m, '
              f'{len(failed) - len(found)} never; final distance median '
              f'{statistics.median(finals):.1f} m (range {finals[0]:.1f}-{finals[-1]:.1f}), '
              f'{sum(d <= 5.0 for d in finals)} within 5 m; terminal error median '
              f'{statistics.median(errors):.2f} m; seeds '
              f'{",".join(str(r["seed"]) for r in failed[:12])}'
              f'{",..." if len(failed) > 12 else ""}')


if __name__ == '__main__':
    main()
