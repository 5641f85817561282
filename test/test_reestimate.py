"""``reestimate``: the core EKF rerun offline on a recorded run, paired with odometry."""

import json
import math

import numpy as np
from test_analyze import expected_metrics, ROOT, run_cli, simulate, write_bag

from srcseek_ros.core.ekf import SourceEstimator
from srcseek_ros.core.scenario import estimator_config_from, field_from

PARAMS = ROOT / 'config' / 'paper_stationary.yaml'


def _ekf_over(sim, p, poses):
    """Run the core EKF here over the run's measurements at the given agent positions."""
    ekf = SourceEstimator(field_from(p), estimator_config_from(p))
    prev = None
    for r, xy in zip(sim['rows'], poses):
        if prev is not None:
            ekf.predict(r['t'] - prev)
        prev = r['t']
        ekf.update(r['z'], xy)
    return ekf.position


def test_same_settings_reproduce_the_recording(tmp_path):
    """With the recording's settings the re-estimated metrics equal the recorded ones."""
    sim = simulate(duration=40.0)
    bag = write_bag(tmp_path / 'run', sim)
    out = tmp_path / 'r.json'
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', out, '--out', tmp_path / 'o')
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert doc['pairing']['fused'] == len(sim['rows']) == doc['pairing']['exact']
    exp = expected_metrics(sim)
    for key in ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'loops'):
        assert math.isclose(doc['reestimated']['metrics'][key], exp[key], rel_tol=1e-9,
                            abs_tol=1e-9), key
    for got, want in zip(doc['reestimated']['switches'], exp['switches']):
        assert np.allclose(got['estimate'], want['estimate'], atol=1e-9)
    assert (tmp_path / 'o' / 'trajectory.png').exists()


def test_other_settings_and_interpolated_pairing(tmp_path):
    """Odometry at half the measurement rate: positions interpolated; q changed by --set."""
    sim = simulate(duration=40.0)
    bag = write_bag(tmp_path / 'run', sim, odom_every=2)
    out = tmp_path / 'r.json'
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', out,
                  '--set', 'estimator.process_noise=0.001',
                  '--set', 'estimator.initial_variance=50.0')
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert doc['parameters']['estimator.process_noise'] == 0.001
    rows = sim['rows']
    poses = []
    for k, r in enumerate(rows):
        if k % 2 == 0 or k == len(rows) - 1:
            poses.append((r['x'], r['y']))
        else:  # halfway between the odometry samples either side
            a, b = rows[k - 1], rows[k + 1]
            poses.append((0.5 * (a['x'] + b['x']), 0.5 * (a['y'] + b['y'])))
    p = dict(sim['params'], **{'estimator.process_noise': 0.001,
                               'estimator.initial_variance': 50.0})
    final = _ekf_over(sim, p, poses)
    assert np.allclose(doc['reestimated']['metrics']['final_estimate'], final, atol=1e-6)
    assert doc['pairing']['interpolated'] > 0.4 * len(rows)
    rec = doc['comparison']['terminal_error_m']
    assert rec['recorded'] != rec['reestimated']
    truth = (rows[-1]['tx'], rows[-1]['ty'])
    assert math.isclose(rec['reestimated'], math.hypot(final[0] - truth[0],
                                                       final[1] - truth[1]), abs_tol=1e-6)


def test_unscented_filter_offline(tmp_path):
    """``--set estimator.filter=unscented`` reruns the recording through the core UKF."""
    sim = simulate(duration=30.0)
    bag = write_bag(tmp_path / 'run', sim)
    out = tmp_path / 'ukf.json'
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', out,
                  '--set', 'estimator.filter=unscented')
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert doc['parameters']['estimator.filter'] == 'unscented'
    poses = [(r['x'], r['y']) for r in sim['rows']]
    final = _ekf_over(sim, dict(sim['params'], **{'estimator.filter': 'unscented'}), poses)
    assert np.allclose(doc['reestimated']['metrics']['final_estimate'], final, atol=1e-6)
    assert not np.allclose(final, _ekf_over(sim, sim['params'], poses), atol=1e-4)


def test_skipped_and_gated_readings_keep_an_estimate_as_the_node_publishes(tmp_path):
    """Weak (skipped) and gated readings: counted apart, and each still gives an estimate."""
    sim = simulate(duration=30.0)
    bag = write_bag(tmp_path / 'run', sim)
    for setting, count in (('weak_signal_sigma=200.0', 'weak_signal'),   # 20 > A: all
                           ('gate_sigma=0.1', 'gated')):
        out = tmp_path / f'{count}.json'
        res = run_cli('reestimate', bag, '--params', PARAMS, '--json', out,
                      '--set', f'estimator.{setting}')
        assert res.returncode == 0, res.stderr
        doc = json.loads(out.read_text())
        pairing = doc['pairing']
        assert pairing['fused'] == len(sim['rows'])
        assert pairing[count] > 0, pairing
        assert doc['reestimated']['metrics']['estimates'] == len(sim['rows'])
        assert (f'({pairing["gated"]} gated, {pairing["weak_signal"]} skipped as weak)'
                in res.stdout)


def test_bad_arguments_and_bags(tmp_path):
    """Unknown parameters exit 2, a bag without measurements exits 1; no traceback."""
    sim = simulate(duration=10.0)
    bag = write_bag(tmp_path / 'run', sim, skip=('measurement',))
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', tmp_path / 'x.json',
                  '--set', 'ekf.nope=1')
    assert res.returncode == 2 and 'unknown parameter' in res.stderr
    assert 'Traceback' not in res.stderr
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', tmp_path / 'x.json',
                  '--set', 'estimator.process_noise=-1')
    assert res.returncode == 2 and 'not allowed' in res.stderr
    res = run_cli('reestimate', bag, '--params', PARAMS, '--json', tmp_path / 'x.json')
    assert res.returncode == 1 and '/measurement not in the bag' in res.stderr
    assert 'Traceback' not in res.stderr
    res = run_cli('reestimate', bag, '--params', tmp_path / 'none.yaml', '--json', 'x.json')
    assert res.returncode == 2 and 'cannot read params file' in res.stderr
