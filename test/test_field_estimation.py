"""Estimated field parameters, the motion-model bank, the signal monitor and bad priors."""

from dataclasses import replace
import math
from pathlib import Path
import subprocess
import sys

import field_loop
import numpy as np
import pytest
import traced_runs

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop, params as core_params, signal_monitor
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, measurement_range, ParameterPrior
from srcseek_ros.core.guidance import estimator_inputs
from srcseek_ros.core.pairing import plausible_range
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.signal_monitor import Observability

FIELD = GaussianField()
STATIONARY = 'config/paper_stationary.yaml'
UNKNOWN = 'config/unknown_field.yaml'
ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0),
                             ParameterPrior('estimated', 14.0, 0.5),
                             ParameterPrior('estimated', 0.0, 1.0))


# The guidance unknown_field.yaml had when the estimator tests below were written (the
# paper's loop, text lambda, robust stop): they test the estimator's convergence under
# that excitation.  With the file's scale-free guidance (arc, scaled, d_optimal, auto) the
# extended filter of the first test ends with b = 2.16 for a true 1.5 (A and sigma within
# their bounds): the arc start and the narrower approach sample fewer distances.
FIRST_GUIDANCE = {'guidance.lambda_mode': 'text', 'guidance.info_direction': 'paper',
                  'guidance.initial_loop': 'full', 'guidance.stop_rule': 'robust',
                  'guidance.on_no_signal': 'chase'}


def _scenario(path, **overrides):
    values = core_params.read_params_file(path)
    values.update(overrides)
    return scenario_from(core_params.resolve(values, strict=False))


# The paper_stationary run of seed 0 before the field model existed (batch --seeds 5 of
# commit 67c98a4, identical for all seeds and filters): the defaults must not move a bit.
# Seed 0 of the stationary paper file with the position-only filters, since the stopping
# rule counts samples by stamp (with stop_rule never, unaffected by that rule, the values
# equal those of the filters before field estimation: checked when it was merged).
BEFORE = {'extended': [23.033374673746856, 22.760807858466897],
          'unscented': [23.13573383619202, 22.993781638239415],
          'particle': [22.841832960121568, 23.048765320165945]}


@pytest.mark.parametrize('kind', sorted(BEFORE))
def test_known_field_reproduces_the_numbers_from_before(kind):
    # filterpy's EKF as before to 1e-9 relative (bit for bit on the machine that computed
    # the numbers; another CPU's BLAS and libm round some last digits differently, and a
    # closed loop carries that to about 1e-14); the default float EKF (backend fast) too
    # (the particle filter on numpy's ziggurat normals, its draws of before)
    sc = _scenario(STATIONARY, **{'estimator.filter': kind, 'estimator.backend': 'filterpy',
                                  'estimator.pf_normals': 'ziggurat'})
    assert not sc.estimator.field_model.any_estimated
    assert closed_loop.run(sc, seed=0)['final_estimate'] == pytest.approx(BEFORE[kind],
                                                                          rel=1e-9)
    if kind == 'extended':
        fast = _scenario(STATIONARY)
        assert fast.estimator.backend == 'fast'
        assert closed_loop.run(fast, seed=0)['final_estimate'] == pytest.approx(BEFORE[kind],
                                                                                rel=1e-9)


@pytest.mark.parametrize('kind', ['extended', 'unscented'])
def test_each_estimated_parameter_converges_in_a_closed_loop(kind):
    """
    Truth: amplitude x2, sigma x0.8 and a background of 1.5; the model starts at the prior.

    The isotropic model (the anisotropy known): with it estimated the same run (extended,
    seed 1) ends as well placed (terminal error 0.10 m) with the minor spread at 11.3 m
    but the major at 16.5 m (sd of e2 0.22): the loops near the source fix the spread
    across the approach, not along it (test_core_anisotropy tests the shape's recovery).
    """
    sc = _scenario(UNKNOWN, **FIRST_GUIDANCE, **{'estimator.filter': kind,
                                                 'estimator.model': 'random_walk',
                                                 'estimator.anisotropy.mode': 'known'})
    truth = replace(sc.field, amplitude=24.0, sigma=11.2)
    out = field_loop.run(sc, truth, background=1.5, seed=1, duration=300.0)
    fe = out['field']
    assert out['final_distance_m'] < 3.0
    assert out['terminal_error_m'] < 1.0
    assert fe.amplitude == pytest.approx(24.0, rel=0.15)
    if kind == 'unscented':
        # The UKF gets the peak (A + b) right but trades sigma against b in this loop (the
        # loops stay near the source, where b and A/sigma^2 are what the data fix).
        assert fe.amplitude + fe.background == pytest.approx(25.5, rel=0.03)
        return
    assert fe.sigma == pytest.approx(11.2, rel=0.1)
    assert fe.background == pytest.approx(1.5, abs=0.3)
    assert 0.0 < fe.amplitude_sd < 5.0 and 0.0 < fe.sigma_sd < 2.0 and 0.0 < fe.background_sd
    # the sds shrank from the prior's
    assert fe.log_amplitude_sd < 1.0 and fe.log_sigma_sd < 0.5 and fe.background_sd < 1.0


def test_particle_filter_estimates_the_field_parameters():
    """
    The particle filter on a path through the field: position and peak converge.

    Only the peak (A + b) is checked: with fixed parameters the cloud impoverishes in the
    parameter dimensions (a known limit of particle filters on static parameters; the
    roughening keeps it from collapsing, not from settling on a trade of sigma against b).
    """
    cfg = EstimatorConfig(field_model=ESTIMATED, filter_type='particle', pf_particles=3000,
                          initial_estimate=(20.0, 20.0), initial_variance=10.0)
    est = make_estimator(FIELD, cfg, seed=3)
    truth, b, src = GaussianField(amplitude=20.0, sigma=12.0), 1.0, (23.0, 23.0)
    rng = np.random.default_rng(3)
    for k in range(900):
        a, r = 0.05 * k, 4.0 + 26.0 * (k % 300) / 300.0
        xy = (src[0] + r * math.cos(a), src[1] + r * math.sin(a))
        est.predict(0.1)
        est.update(truth.sample(xy, src, rng) + b, xy)
    fe = est.field_estimate()
    assert math.dist(est.position_xy(), src) < 1.0
    assert fe.amplitude + fe.background == pytest.approx(21.0, rel=0.1)
    assert fe.amplitude == pytest.approx(20.0, rel=0.15)
    assert 0.0 < fe.sigma_sd and 0.0 < fe.background_sd and 0.0 < fe.amplitude_sd


def test_known_estimators_report_the_configured_field_and_no_opinions():
    for kind in ('extended', 'unscented', 'particle'):
        est = make_estimator(FIELD, EstimatorConfig(filter_type=kind, pf_particles=100))
        fe = est.field_estimate()
        assert (fe.amplitude, fe.sigma, fe.background) == (12.0, 14.0, 0.0)
        assert (fe.amplitude_sd, fe.sigma_sd, fe.background_sd) == (0.0, 0.0, 0.0)
        assert est.stationary_probability() is None
        assert est.velocity().shape == (2,) and est.velocity_covariance().shape == (2, 2)
        assert est.signal_state() == 'none'  # nothing seen yet


@pytest.mark.parametrize('motion, winner', [('stationary', 'stationary'),
                                            ('straight', 'constant_velocity')])
def test_bank_judges_whether_the_source_moves(motion, winner):
    """
    400 s without a stop: the still source judged stationary, the straight one moving.

    The still source with the three-member bank of before Session 19 (switch rate 0.01):
    the file's five-member bank at 0.003 locks onto a moving member on seeds 0 and 3
    (turn_right 0.96 from 40 s on): the estimate's approach, 10 m in 40 s, looks like
    motion, and at that switch rate the stationary member, at the floor by then, never
    recovers, since a member whose velocity has fallen to ~0 predicts as it does.  Seeds 1
    and 2 end at 0.91 and 0.90.  The next test shows what the file does with it.
    """
    over = {'estimator.model': 'bank', 'guidance.stop_rule': 'never',
            'source.motion': motion, 'source.speed': 0.1 if motion == 'straight' else 0.0}
    if motion == 'stationary':
        over.update(traced_runs.BANK_BEFORE_S19)
    sc = _scenario(UNKNOWN, **over)
    out = field_loop.run(sc, sc.field, seed=0, duration=400.0)
    bank = out['estimator']
    assert isinstance(bank, MotionModelBank)
    probs = bank.model_probabilities()
    assert max(probs, key=probs.get) == winner, probs
    assert bank.stationary_probability() == probs['stationary']
    v = bank.velocity()
    if winner == 'constant_velocity':
        assert v == pytest.approx([0.1, 0.0], abs=0.04)
        assert probs['constant_velocity'] > 0.8
    else:
        assert probs['stationary'] > 0.5
        assert np.hypot(*v) < 0.03
    assert out['terminal_error_m'] < 1.0
    assert np.all(np.linalg.eigvalsh(bank.velocity_covariance()) >= 0.0)


def test_the_file_stops_on_the_still_source_it_judges_stationary():
    """
    unknown_field.yaml on the paper's sources (stop rule auto, told nothing of the motion).

    The still source, seed 1: judged stationary, it stops near the source.  Seed 0: its
    bank locks onto a moving member (above), so it never stops and circles the source to
    the end: a stop missed, not a source lost (part 6, Session 19: 75 of the paper case's
    100 seeds stop, 2 with the three-member bank of before).  The straight source: tracked,
    no stop.
    """
    cell = next(c for c in mismatch.CELLS if c.key == 'amplitude_x1')

    def run(motion, seed):
        p = mismatch.cell_params(Path('config'), UNKNOWN, motion, cell, 'extended')
        return closed_loop.run(scenario_from(p), seed=seed)
    stopped = run('stationary', 1)
    assert stopped['stopped_early'] and stopped['resumes'] == 0
    assert stopped['final_distance_m'] <= 2.0 and stopped['held_s'] > 100.0
    circled = run('stationary', 0)
    assert not circled['stopped_early'] and circled['final_distance_m'] <= 2.0
    tracked = run('straight', 1)
    assert not tracked['stopped_early'] and tracked['final_distance_m'] <= 2.0


def test_range_follows_the_field_estimate():
    field = GaussianField(noise_bias=0.5)
    assert plausible_range(field, 20.0) == pytest.approx((0.5 - 2.0, 12.0 + 0.5 + 2.0))
    est = make_estimator(field, EstimatorConfig(field_model=ESTIMATED))
    lo, hi = plausible_range(field, 20.0, est.field_estimate())
    assert hi == math.inf  # a field stronger than the prior is never refused for strength
    assert lo == pytest.approx(0.5 - 20.0 * math.sqrt(0.01 + 1.0))
    known_b = replace(ESTIMATED, amplitude=ParameterPrior())
    est = make_estimator(field, EstimatorConfig(field_model=known_b))
    lo, hi = measurement_range(field, 20.0, est.field_estimate())
    assert hi == pytest.approx(12.0 + 0.5 + 20.0 * math.sqrt(1.01))


def test_parameter_leaving_its_range_is_reset_to_the_prior():
    for kind in ('extended', 'unscented', 'particle'):
        est = make_estimator(FIELD, EstimatorConfig(field_model=ESTIMATED, filter_type=kind,
                                                    initial_estimate=(0.0, 0.0),
                                                    initial_variance=1.0, pf_particles=500))
        est.update(1e9, (0.0, 0.0))  # a sensor fault no gate stops
        fe = est.field_estimate()
        if kind != 'particle':  # the particles cannot leave the prior's support at once
            assert est.parameter_resets['amplitude'] >= 1, kind
        assert math.isfinite(fe.amplitude) and 12e-3 <= fe.amplitude <= 12e3, (kind, fe)
        assert math.isfinite(fe.background) and abs(fe.background) <= 1e3, (kind, fe)


def test_no_signal_is_reported_and_the_estimate_stays_put():
    """Far out (pure noise) the signal is none and weak-signal skipping holds the estimate."""
    sc = _scenario(UNKNOWN)
    for kind in ('extended', 'unscented'):
        est = make_estimator(sc.field, replace(sc.estimator, filter_type=kind))
        start = est.position_xy()
        rng = np.random.default_rng(4)
        for k in range(300):
            xy = (-200.0 + 3.0 * math.cos(0.1 * k), -200.0 + 3.0 * math.sin(0.1 * k))
            est.predict(0.1)
            est.update(0.1 * float(rng.standard_normal()), xy)
        assert est.signal_state() == 'none'
        obs = est.observability()
        assert obs.samples == 50 and obs.above_noise <= 2
        assert math.dist(est.position_xy(), start) < 0.5
        # next to the source the signal is back
        for k in range(60):
            xy = (23.0 + 5.0 * math.cos(0.1 * k), 23.0 + 5.0 * math.sin(0.1 * k))
            est.predict(0.1)
            est.update(FIELD.sample(xy, (23.0, 23.0), rng), xy)
        assert est.signal_state() == 'ok'


@pytest.mark.parametrize('prior, match', [
    ({'amplitude': ParameterPrior('estimated', 0.0, 1.0)}, 'estimator.amplitude.prior_mean'),
    ({'sigma': ParameterPrior('estimated', -3.0, 1.0)}, 'estimator.sigma.prior_mean'),
    ({'sigma': ParameterPrior('estimated', 14.0, 0.0)}, 'estimator.sigma.prior_sd'),
    ({'background': ParameterPrior('estimated', math.nan, 1.0)},
     'estimator.background.prior_mean'),
    ({'amplitude': ParameterPrior('estimated', 12.0, math.inf)},
     'estimator.amplitude.prior_sd'),
    ({'amplitude': ParameterPrior('guessed', 12.0, 1.0)}, 'estimator.amplitude.mode'),
])
def test_nonsense_prior_is_refused_naming_the_parameter(prior, match):
    with pytest.raises(ValueError, match=match):
        FieldModelConfig(**prior)


@pytest.mark.parametrize('setting, name', [
    ('estimator.amplitude.prior_sd=0', 'estimator.amplitude.prior_sd'),
    ('estimator.sigma.prior_mean=-1', 'estimator.sigma.prior_mean'),
    ('estimator.background.prior_sd=.nan', 'estimator.background.prior_sd'),
    ('estimator.iterations=0', 'estimator.iterations'),
    ('estimator.consistency_sigma=-2', 'estimator.consistency_sigma'),
    ('estimator.linearisation_noise=-1', 'estimator.linearisation_noise'),
])
def test_batch_refuses_a_nonsense_estimator_setting_with_one_line(setting, name):
    done = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'batch', '--params', UNKNOWN,
                           '--set', setting], capture_output=True, text=True, timeout=600)
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2
    assert len(lines) == 1 and lines[0].startswith('error:') and name in lines[0], lines


@pytest.mark.parametrize('kind', ['extended', 'unscented'])
def test_step_clip_keeps_the_state_shape_and_direction(kind):
    """The EKF's column state once became an n x n matrix when a step was clipped."""
    est = make_estimator(FIELD, EstimatorConfig(max_step_m=0.01, initial_estimate=(5.0, 5.0),
                                                filter_type=kind))
    shape = est.state_mean().shape
    assert est.update(5.0, (0.0, 0.0)).clipped
    assert est.state_mean().shape == shape
    x, y = est.position_xy()
    assert math.hypot(x - 5.0, y - 5.0) == pytest.approx(0.01)
    assert x == pytest.approx(y)  # the agent is on the diagonal: the step is along it


def test_signal_vector_round_trip_and_bad_values():
    """estimate/signal's layout: the counts give the monitor's state; nonsense is refused."""
    obs = Observability('weak', 50, 10, 0.3)
    assert signal_monitor.to_vector(obs, None)[:2] == (10.0, 50.0)
    assert math.isnan(signal_monitor.to_vector(obs, None)[2])
    assert signal_monitor.from_vector(*signal_monitor.to_vector(obs, 0.25)) == ('weak', 0.25)
    assert signal_monitor.from_vector(2.0, 50.0, math.nan) == ('none', None)
    assert signal_monitor.from_vector(25.0, 50.0, 1.0) == ('ok', 1.0)
    for bad in ((51.0, 50.0, 0.5), (-1.0, 50.0, 0.5), (2.5, 50.0, 0.5),
                (math.inf, 50.0, 0.5), (3.0, 50.0, 1.5), (3.0, 50.0, -0.1)):
        with pytest.raises(ValueError):
            signal_monitor.from_vector(*bad)


def test_estimator_signal_vector_is_what_guidance_gets_in_the_batch():
    """The node layout carries exactly estimator_inputs' signal and stationary probability."""
    sc = _scenario(UNKNOWN)
    est = make_estimator(sc.field, sc.estimator)
    rng = np.random.default_rng(1)
    for k in range(80):
        xy = (15.0 + 4.0 * math.cos(0.1 * k), 15.0 + 4.0 * math.sin(0.1 * k))
        est.predict(0.1)
        est.update(FIELD.sample(xy, (23.0, 23.0), rng), xy)
    inputs = estimator_inputs(est)
    vec = signal_monitor.to_vector(est.observability(), est.stationary_probability())
    assert signal_monitor.from_vector(*vec) == (inputs['signal'],
                                                inputs['stationary_probability'])
    assert inputs['stationary_probability'] is not None   # the file's model is the bank


def test_robot_example_uses_the_unknown_field_estimator_and_guidance():
    """A real robot is told no field: robot_example.yaml carries unknown_field.yaml's set-up."""
    robot = core_params.read_params_file('config/robot_example.yaml')
    unknown = core_params.read_params_file(UNKNOWN)
    names = [n for n in unknown if n.startswith(('estimator.', 'guidance.'))]
    assert any(n.startswith('estimator.amplitude.') for n in names)
    assert {n: robot.get(n) for n in names} == {n: unknown[n] for n in names}
