"""
The batch simulator: determinism, CLI and the paper's qualitative findings.

The scenario checks run the committed config files over 20 seeds each; they are
properties the project claims (README, docs/BENCHMARKS.md), not timing checks.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params, main, parse_overrides, run_batch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.params import ParamError, read_params_file, resolve
from srcseek_ros.core.scenario import scenario_from

STATIONARY = 'config/paper_stationary.yaml'
STRAIGHT = 'config/paper_straight.yaml'
CIRCULAR = 'config/paper_circular.yaml'
SEEDS = list(range(20))


def batch(path, seeds=SEEDS, **overrides):
    return run_batch(load_scenario_params(path, overrides), seeds)


def test_same_seed_same_run_other_seed_other_run():
    sc = scenario_from(load_scenario_params(STATIONARY, {'sim.duration': 120.0}))
    a = closed_loop.run(sc, seed=7, keep_trace=True)
    b = closed_loop.run(sc, seed=7, keep_trace=True)
    c = closed_loop.run(sc, seed=8, keep_trace=True)
    assert a['trace'] == b['trace'] and a['switches'] == b['switches']
    assert a['trace'] != c['trace']


def test_run_reports_the_required_fields():
    result = batch(STATIONARY, seeds=[0, 1], **{'sim.duration': 60.0})
    for run in result['runs']:
        for key in ('seed', 'strategy', 'terminal_error_m', 'final_distance_m',
                    'min_distance_m', 'time_to_2m_s', 'loops', 'stopped_early', 'sim_time_s',
                    'wall_time_s', 'realtime_factor', 'switches'):
            assert key in run
        assert run['sim_time_s'] <= 60.0 + 1e-9
        assert run['min_distance_m'] <= run['final_distance_m'] + 1e-9
    s = result['summary']
    assert s['runs'] == 2
    for key in ('terminal_error_m', 'final_distance_m'):
        assert set(s[key]) >= {'median', 'mean', 'p90'}


def test_metrics_match_the_trace():
    sc = scenario_from(load_scenario_params(STATIONARY, {'sim.duration': 200.0}))
    run = closed_loop.run(sc, seed=3, keep_trace=True)
    tr = np.array(run['trace'])
    dist = np.hypot(tr[:, 1] - tr[:, 4], tr[:, 2] - tr[:, 5])
    path = np.sum(np.hypot(np.diff(tr[:, 1]), np.diff(tr[:, 2])))
    assert run['min_distance_m'] <= dist.min() + 1e-9
    assert run['path_length_m'] >= path - 1e-9
    assert run['path_length_m'] == pytest.approx(0.6 * run['sim_time_s'], rel=0.01)
    if run['time_to_2m_s'] is not None:
        assert dist[int(round(run['time_to_2m_s'] / 0.1))] <= 2.0 + 1e-9


def test_info_only_settles_near_sigma_from_the_source():
    runs = batch(STATIONARY, **{'guidance.strategy': 'info', 'guidance.stop_rule': 'never'})
    final = np.median([r['final_distance_m'] for r in runs['runs']])
    assert 0.7 * 14.0 < final < 1.3 * 14.0


@pytest.mark.parametrize('strategy,paper_error', [('est', 0.457), ('joint', 0.366)])
def test_est_and_joint_beat_the_papers_stationary_error(strategy, paper_error):
    s = batch(STATIONARY, **{'guidance.strategy': strategy})['summary']
    assert s['terminal_error_m']['median'] < paper_error
    assert s['success_rate'] >= 0.9


@pytest.mark.parametrize('path', [STRAIGHT, CIRCULAR])
def test_default_configuration_tracks_moving_sources(path):
    s = batch(path)['summary']
    assert s['success_rate'] >= 0.9


@pytest.mark.parametrize('kind', ['unscented', 'particle'])
@pytest.mark.parametrize('path', [STATIONARY, CIRCULAR])
def test_other_filters_close_the_loop_as_well(path, kind):
    """estimator.filter unscented or particle is a drop-in estimator on the recommended set-up."""
    s = batch(path, seeds=list(range(10)), **{'estimator.filter': kind})['summary']
    assert s['success_rate'] >= 0.9
    assert s['terminal_error_m']['median'] < 1.0


def _median_nees(run):
    """Median over the measurement steps of e^T P^-1 e (2 dof)."""
    values = []
    for row in run['trace']:
        if row[12]:
            e = np.array([row[6] - row[4], row[7] - row[5]])
            p = np.array([[row[9], row[10]], [row[10], row[11]]])
            values.append(float(e @ np.linalg.solve(p, e)))
    return float(np.median(values))


def test_particle_filter_is_consistent_where_the_ekf_is_not():
    """
    The particle filter's NEES lies in its band on the stationary source; the EKF's does not.

    Recommended set-up, five seeds: the PF's median NEES is inside the 2-dof band
    [0.051, 7.38] in every seed and at least four of the five runs succeed (the file's
    particle filter succeeds in 98 of 100 seeds with either normal draws; its misses stop
    about 13.5 m out: docs/bench/pf_normals_s22_runs.jsonl, seed 2 of box_muller among
    them); the EKF's NEES is far above the band.
    """
    for kind in ('particle', 'extended'):
        sc = scenario_from(load_scenario_params(STATIONARY, {'estimator.filter': kind}))
        runs = [closed_loop.run(sc, seed=s, keep_trace=True) for s in range(5)]
        nees = [_median_nees(r) for r in runs]
        if kind == 'particle':
            assert all(0.051 < v < 7.38 for v in nees), nees
            assert sum(r['final_distance_m'] <= 3.0 for r in runs) >= 4, \
                [r['final_distance_m'] for r in runs]
        else:
            assert min(nees) > 50.0, nees


def test_literal_reading_is_measurably_worse_on_moving_sources():
    literal = batch(CIRCULAR, **{'guidance.switching': 'literal'})['summary']
    assert literal['success_rate'] < 0.9


def test_paper_stopping_rule_fires_early_on_noise():
    s = batch(STATIONARY, **{'guidance.stop_rule': 'paper'})['summary']
    assert s['stopped_early_rate'] == 1.0
    assert s['terminal_error_m']['median'] > 0.457


def test_cli_writes_json_and_rejects_bad_input(tmp_path):
    out = tmp_path / 'out.json'
    cmd = [sys.executable, '-m', 'srcseek_ros', 'batch', '--params', STATIONARY,
           '--strategy', 'est', '--seeds', '2', '--duration', '30', '--json', str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    data = json.loads(out.read_text())
    assert [r['seed'] for r in data['runs']] == [0, 1]
    assert all(r['strategy'] == 'est' for r in data['runs'])
    assert math.isfinite(data['summary']['realtime_factor'])
    for bad in (['--set', 'field.sigma=-1'], ['--set', 'nope=1'], ['--params', '/nonexistent'],
                ['--seeds', '0']):
        args = ['--params', STATIONARY] + bad if bad[0] != '--params' else bad
        done = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'batch'] + args,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert 'Traceback' not in done.stderr and done.stderr.strip().startswith('error:')


def test_params_files_are_valid_and_complete():
    for path in (STATIONARY, STRAIGHT, CIRCULAR):
        values = read_params_file(path)
        resolve(values, strict=False)
        assert {'field.sigma', 'source.motion', 'estimator.process_noise', 'guidance.strategy',
                'sim.measurement_period', 'agent.start'} <= set(values)


def test_params_schema_checks_types_and_ranges():
    with pytest.raises(ParamError, match='field.sigma'):
        resolve({'field.sigma': 0.0})
    with pytest.raises(ParamError, match='guidance.strategy'):
        resolve({'guidance.strategy': 'fastest'})
    with pytest.raises(ParamError, match='source.start'):
        resolve({'source.start': [1.0]})
    with pytest.raises(ParamError, match='unknown'):
        resolve({'guidance.sigma': 1.0})
    assert resolve({'field.sigma': 14})['field.sigma'] == 14.0


def test_old_ekf_names_are_refused_with_the_new_name(tmp_path):
    """A params file or --set with an ekf.* name fails with one line naming estimator.*."""
    with pytest.raises(ParamError, match='ekf.filter was renamed estimator.filter'):
        resolve({'ekf.filter': 'particle'}, strict=False)
    with pytest.raises(ParamError, match='estimator.process_noise'):
        parse_overrides(['ekf.process_noise=0.1'])
    path = tmp_path / 'old.yaml'
    path.write_text('/**:\n  ros__parameters:\n    ekf:\n      gate_sigma: 3.0\n')
    assert main(['--params', str(path), '--quiet']) == 2


def test_an_exponent_without_a_point_is_a_float_as_in_ros(tmp_path):
    """``1e-5`` means 1e-05 in a params file and in ``--set``, as the nodes read it."""
    path = tmp_path / 'exponent.yaml'
    path.write_text('/**:\n  ros__parameters:\n    estimator:\n      process_noise: 1e-5\n'
                    '      bank_stationary_noise: 2E-6\n    field:\n      sigma: 14\n')
    values = read_params_file(str(path))
    assert values['estimator.process_noise'] == 1e-5
    assert values['estimator.bank_stationary_noise'] == 2e-6
    assert values['field.sigma'] == 14
    p = resolve(values, strict=False)
    assert p['estimator.process_noise'] == 1e-5 and type(p['field.sigma']) is float
    assert parse_overrides(['guidance.stationary_chi2=1e-6', 'estimator.bank_turn_rate=1e-2',
                            'source.motion=circular']) == {
        'guidance.stationary_chi2': 1e-6, 'estimator.bank_turn_rate': 0.01,
        'source.motion': 'circular'}
    assert main(['--params', str(path), '--seeds', '1', '--duration', '2', '--quiet',
                 '--set', 'estimator.gate_sigma=3e0']) == 0
