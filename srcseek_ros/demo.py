"""``demo``: the paper's stationary scenario, end to end, with one command (``make demo``)."""

import os
import sys
from typing import Optional, Sequence

from srcseek_ros import batch

DEFAULT_PARAMS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                              'config', 'paper_stationary.yaml')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the batch simulation of the stationary scenario and print its result."""
    params = DEFAULT_PARAMS
    return batch.main(['--params', params, '--seeds', '5'] + list(argv or []))


if __name__ == '__main__':
    sys.exit(main())
