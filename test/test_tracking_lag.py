"""docs/bench/tracking_lag.py: how far a moving source's estimate lags, by bank member."""

import importlib.util
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import traced_runs

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'docs' / 'bench' / 'tracking_lag.py'


def _module():
    if str(SCRIPT.parent) not in sys.path:   # as when run: its siblings importable
        sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location('tracking_lag', SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_along_is_behind_the_source_and_across_is_to_its_left():
    along_across = _module()._along_across
    v = np.array([0.1, 0.0])   # moving along +x
    assert along_across(np.array([-2.0, 0.5]), v) == pytest.approx((2.0, 0.5))
    assert along_across(np.array([1.0, -0.5]), v) == pytest.approx((-1.0, -0.5))
    assert along_across(np.array([3.0, 4.0]), np.zeros(2)) == (0.0, 5.0)


def test_the_mixture_lags_by_its_members_weighted_lags():
    mod = _module()
    from srcseek_ros.bench import mismatch
    cell = mismatch.select_cells(['amplitude_x1'])[0]
    params = traced_runs.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                                     'straight', cell, 'extended', duration=200.0)
    r = mod.lag_of_run(params, 1, 100.0, 200.0)
    members = r['members']
    assert list(members) == ['stationary', 'random_walk', 'constant_velocity']
    assert sum(w for w, _ in members.values()) == pytest.approx(1.0)
    # on a source moving at 0.1 m/s the still models lag most, the mixture between them
    lags = [lag for _, lag in members.values()]
    assert min(lags) < r['lag'] < max(lags)
    assert members['constant_velocity'][1] < members['stationary'][1]
    assert 0.0 <= r['within_3m'] <= 1.0 and r['agent_source'] > 0.0


def test_the_command_prints_a_line_per_seed():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, str(SCRIPT), 'stationary', 'amplitude_x1', '0,1',
                           '--set', 'sim.duration=60', '--set', 'estimator.model=random_walk'],
                          capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [ln.split(':')[0] for ln in lines] == ['seed 0', 'seed 1']
    assert all('within 3 m' in ln and '|' in ln and 'constant_velocity' not in ln
               for ln in lines)


def test_a_run_stopped_before_the_window_says_so():
    """The stop rule ended the run (stationary, seed 50, about 90 s) before 300 s."""
    mod = _module()
    from srcseek_ros.bench import mismatch
    cell = mismatch.select_cells(['amplitude_x1'])[0]
    params = traced_runs.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                                     'stationary', cell, 'extended')
    params['guidance.resume_sigma'] = 0.0   # a stop not watched ends the run
    r = mod.lag_of_run(params, 50, 300.0, np.inf)
    assert r['sim_time_s'] < 300.0 and r['stop_reason']
    assert 'lag' not in r and 'members' not in r
    assert np.isfinite(r['final_distance_m']) and np.isfinite(r['terminal_error_m'])
