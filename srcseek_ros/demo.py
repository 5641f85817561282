"""
``demo``: the paper's stationary scenario end to end, with one command (``make demo``).

Runs the simulated ROS graph (every node its own process over DDS, 10x real time), records
it, prints the summary and, once the bag tools are there, analyses the bag into the paper's
figures.  ``demo --batch`` runs the in-process batch simulator instead (no DDS).
"""

from datetime import datetime
import importlib.util
import sys
from typing import Optional, Sequence

from srcseek_ros import batch
from srcseek_ros.bringup import sim
from srcseek_ros.paths import config_file


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the stationary scenario on the ROS graph (or ``--batch``) and report."""
    args = list(argv or [])
    params = config_file('paper_stationary.yaml')
    if '--batch' in args:
        args.remove('--batch')
        return batch.main(['--params', params, '--seeds', '5'] + args)
    out = f'runs/demo_{datetime.now():%Y%m%d_%H%M%S}'
    code = sim.main(['--params', params, '--rtf', '10', '--out', out] + args)
    if code != 0 or importlib.util.find_spec('srcseek_ros.analyze') is None:
        return code
    from srcseek_ros import analyze
    analysis = f'{out}/analysis'
    code = analyze.main([f'{out}/bag', '--out', analysis])
    if code == 0:
        print(f'analysis: {analysis}/report.md (figures and summary.json beside it)')
    return code


if __name__ == '__main__':
    sys.exit(main())
