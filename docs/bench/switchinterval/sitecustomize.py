"""
Session 23: the GIL's switch interval for every process of a `sim` (a probe, not the package).

With this directory first on PYTHONPATH, every Python process started with it (the nodes,
the recorder, the probe) sets ``sys.setswitchinterval(S23_SWITCH)`` where that variable is
set; unset, the default 5 ms stays.  BENCHMARKS part 3, "Session 23".
"""

import os
import sys

_VALUE = os.environ.get('S23_SWITCH')
if _VALUE:
    sys.setswitchinterval(float(_VALUE))
