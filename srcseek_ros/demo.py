"""``demo``: the paper's stationary scenario, end to end, with one command (``make demo``)."""

import sys
from typing import Optional, Sequence

from srcseek_ros import batch
from srcseek_ros.paths import config_file


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the batch simulation of the stationary scenario and print its result."""
    params = config_file('paper_stationary.yaml')
    return batch.main(['--params', params, '--seeds', '5'] + list(argv or []))


if __name__ == '__main__':
    sys.exit(main())
