"""docs/bench/estimate_trace.py: one part 6 run's estimate, measurement by measurement."""

import os
from pathlib import Path
import subprocess
import sys

import traced_runs

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'docs' / 'bench' / 'estimate_trace.py'


def _trace(*args: str) -> list:
    """Trace a run with the bank it was traced with (traced_runs.BANK_BEFORE_S19)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    bank = [a for name, v in traced_runs.BANK_BEFORE_S19.items() for a in ('--set', f'{name}={v}')]
    done = subprocess.run([sys.executable, str(SCRIPT), *args, *bank], capture_output=True,
                          text=True, timeout=600, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def test_the_amplitude_x4_runaway_and_its_restart():
    # seed 51, stationary: the estimate 65 m from the agent at 36 s, restarted at 39 s
    off = _trace('stationary', 'amplitude_x4', '51', '--every', '10', '--start', '36',
                 '--end', '39', '--set', 'estimator.position_reset_sigmas=0')
    assert [ln.split()[0] for ln in off[:-1]] == ['36.0', '37.0', '38.0', '39.0']
    assert all('resets 0' in ln for ln in off[:-1])
    assert off[-1].startswith('final distance') and off[-1].endswith('position resets 0')
    on = _trace('stationary', 'amplitude_x4', '51', '--every', '10', '--start', '39',
                '--end', '39')
    assert on[0].split()[0] == '39.0' and on[0].endswith('resets 1')
