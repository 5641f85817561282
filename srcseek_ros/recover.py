"""
``recover``: turn the bag of a killed recorder into a finished bag that every reader opens.

    python -m srcseek_ros recover BAG [--out DIR] [--force]

Copies the complete part of ``BAG`` (a rosbag2 MCAP directory or a bare ``.mcap``) into
``--out`` (default: ``BAG_recovered`` beside it), with the MCAP summary, indexes, footer
and ``metadata.yaml`` a recorder writes when it stops cleanly; the source is left as it
is.  The messages of the chunk that was being written when the recorder died are lost
(at most ``recorder.flush_period`` seconds, or one chunk, of each run).  Prints what was
copied, as YAML.  Exit status: 0 recovered, 1 the source cannot be read or holds no
complete message, or the output cannot be written, 2 bad arguments, 3 the bag is complete
already (nothing written; ``--force`` copies it anyway).
"""

import argparse
import sys
from typing import Optional, Sequence

from srcseek_ros.analysis.bagread import BagReadError
from srcseek_ros.bag.recover import dump_report, NothingToRecoverError, recover_bag
from srcseek_ros.bag.writer import BagError


def build_parser() -> argparse.ArgumentParser:
    """Command line of ``recover``."""
    ap = argparse.ArgumentParser(
        prog='python -m srcseek_ros recover', description=__doc__.strip().split('\n\n')[0])
    ap.add_argument('bag', help='bag directory or .mcap file left by a killed recorder')
    ap.add_argument('--out', help='new bag directory (default: BAG_recovered beside BAG)')
    ap.add_argument('--force', action='store_true',
                    help='copy a complete bag too (normally refused: nothing to recover)')
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``recover``."""
    args = build_parser().parse_args(argv)
    try:
        report = recover_bag(args.bag, args.out, force=args.force)
    except NothingToRecoverError as e:
        print(f'{e}; use --force to copy it anyway', file=sys.stderr)
        return 3
    except (BagReadError, BagError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    for w in report.warnings:
        print(f'warning: {w}', file=sys.stderr)
    print(dump_report(report), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
