"""The position estimate against the readings (estimator.position_reset_sigmas, Session 15)."""

from dataclasses import replace
import math
from pathlib import Path

import pytest
import traced_runs

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator, reset_counts
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.position_check import position_check_for, PositionCheck, SIGNAL_SDS, \
    WINDOW
from srcseek_ros.core.scenario import scenario_from

CONFIG = Path(__file__).resolve().parents[1] / 'config'
UNKNOWN = str(CONFIG / 'unknown_field.yaml')
FIELD = GaussianField(12.0, 14.0, 0.01, noise_bias=0.05)
ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0),
                             ParameterPrior('estimated', 14.0, 0.5),
                             ParameterPrior('estimated', 0.0, 1.0))
KINDS = [('extended', 'random_walk'), ('unscented', 'random_walk'),
         ('particle', 'random_walk'), ('extended', 'bank'), ('particle', 'bank')]


def _config(kind, model, **kw) -> EstimatorConfig:
    return EstimatorConfig(model=model, filter_type=kind, field_model=ESTIMATED,
                           pf_particles=400, bank_mixing='imm' if kind == 'extended' else 'none',
                           **kw)


# -- the rule, against what it says ---------------------------------------------------------
def test_a_signal_is_a_window_mean_three_noise_sds_above_the_lowest_mean():
    check = PositionCheck(5.0, 14.0, 0.01)
    assert check.distance == 70.0
    for _ in range(WINDOW - 1):
        assert not check.observe(1.0)     # no full window yet
    assert not check.observe(1.0)         # a full window, level 0
    assert check.lowest == pytest.approx(1.0)
    step = SIGNAL_SDS * 0.1               # 3 noise sds of R = 0.01
    for _ in range(WINDOW):
        shown = check.observe(1.0 + 1.01 * step)
    assert shown and check.level == pytest.approx(1.01 * step)
    for _ in range(WINDOW):
        shown = check.observe(1.0 + 0.99 * step)
    assert not shown                      # below the threshold again
    for _ in range(WINDOW):
        check.observe(0.5)                # a new lowest mean: the level is above it
    assert check.lowest == pytest.approx(0.5)
    check.clear()
    assert check.lowest == math.inf and not check.observe(9.0)


def test_too_far_is_farther_than_the_distance_or_not_finite():
    check = PositionCheck(5.0, 2.0, 0.01)
    assert not check.too_far((0.0, 0.0), (6.0, 8.0))      # 10 m = 5 x 2 m
    assert check.too_far((0.0, 0.0), (6.0, 8.1))
    assert check.too_far((0.0, 0.0), (math.nan, 0.0))
    assert check.too_far((0.0, 0.0), (math.inf, 0.0))


@pytest.mark.parametrize('sigmas, spread', [(0.0, 14.0), (-1.0, 14.0), (math.nan, 14.0),
                                            (5.0, 0.0), (5.0, math.inf)])
def test_a_nonsense_check_is_refused(sigmas, spread):
    with pytest.raises(ValueError):
        PositionCheck(sigmas, spread, 0.01)


def test_the_scale_is_the_configured_spread_not_the_estimated_one():
    assert position_check_for(FIELD, EstimatorConfig()) is None       # off by default
    known = position_check_for(FIELD, EstimatorConfig(position_reset_sigmas=4.0))
    assert known.distance == pytest.approx(4.0 * FIELD.sigma)
    wide = replace(ESTIMATED, sigma=ParameterPrior('estimated', 20.0, 0.5))
    prior = position_check_for(FIELD, EstimatorConfig(position_reset_sigmas=4.0,
                                                      field_model=wide))
    assert prior.distance == pytest.approx(80.0)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match='position_reset_sigmas'):
            EstimatorConfig(position_reset_sigmas=bad)


# -- the restart, every filter --------------------------------------------------------------
@pytest.mark.parametrize('kind, model', KINDS)
def test_recentre_restarts_the_prior_at_the_agent_from_the_readings(kind, model):
    est = make_estimator(FIELD, _config(kind, model), seed=3)
    for k in range(30):
        est.predict(0.1)
        est.update(2.0 + 0.01 * k, (10.0 + 0.1 * k, 5.0))
    updates = est.updates
    est.recentre((40.0, -7.0), 3.0, 0.45)
    tol = 0.5 if kind == 'particle' else 1e-9          # the cloud's sample mean
    assert est.position == pytest.approx([40.0, -7.0], abs=tol * 4)
    fe = est.field_estimate()
    assert math.log(fe.amplitude) == pytest.approx(math.log(3.0), abs=tol * 0.5)
    assert fe.background == pytest.approx(0.45 - FIELD.noise_bias, abs=tol * 0.5)
    assert fe.sigma == pytest.approx(14.0, rel=0.3 if kind == 'particle' else 1e-9)
    assert est.trace_position_covariance() == pytest.approx(2 * 30.0, rel=0.3)
    assert est.updates == updates                      # counters kept
    if model == 'bank':
        assert est.probabilities.tolist() == pytest.approx([1 / 3] * 3)
    # without the readings' level and floor: the prior's means
    est.recentre((1.0, 2.0))
    fe = est.field_estimate()
    assert fe.amplitude == pytest.approx(12.0, rel=0.3 if kind == 'particle' else 1e-9)
    assert fe.background == pytest.approx(0.0, abs=0.2 if kind == 'particle' else 1e-9)


def test_the_bank_checks_its_mixture_and_its_members_do_not():
    bank = MotionModelBank(FIELD, _config('extended', 'bank', position_reset_sigmas=5.0))
    assert bank._position_check is not None
    assert all(m._position_check is None for m in bank.members)
    assert all(m.config.position_reset_sigmas == 0.0 for m in bank.members)


@pytest.mark.parametrize('kind, model', KINDS)
def test_an_estimate_far_from_a_reading_agent_is_restarted_and_counted(kind, model):
    est = make_estimator(FIELD, _config(kind, model, position_reset_sigmas=5.0), seed=1)
    agent = (0.0, 0.0)
    for _ in range(WINDOW):
        est.update(FIELD.noise_bias, agent)             # the floor: nothing above the bias
    assert est.position_resets == 0
    # the estimate moved 200 m out (as a runaway does), the agent reads a signal
    est.recentre((200.0, 0.0))
    for _ in range(WINDOW):
        est.update(FIELD.noise_bias + 5.0, agent)
    assert est.position_resets == 1
    assert math.dist(est.position, agent) < 5.0 * 14.0
    assert reset_counts(est)['position_resets'] == 1
    # reset() forgets the readings and the count
    est.reset()
    assert est.position_resets == 0 and est._position_check.lowest == math.inf


@pytest.mark.parametrize('kind, model', KINDS)
def test_no_signal_no_restart_however_far_the_estimate(kind, model):
    est = make_estimator(FIELD, _config(kind, model, position_reset_sigmas=5.0), seed=1)
    est.recentre((500.0, 0.0))
    for _ in range(5 * WINDOW):
        est.update(FIELD.noise_bias, (0.0, 0.0))
    assert est.position_resets == 0 and est.position[0] > 400.0


# -- in the closed loop: the runaway of amplitude x 4 --------------------------------------
def test_the_amplitude_x4_runaway_ends_at_the_source_with_the_check():
    """
    Seed 51 of amplitude x 4, stationary: without the check the estimate ends 26 km off.

    The background took the signal (47.9 for a prior of 0 +- 1) while the agent, steered
    by the readings, ended 1.7 m from the source (docs/BENCHMARKS.md part 6, "Session 15").
    With the stop watched (guidance.resume_sigma, Session 18) the estimator runs on after
    the stop, and the estimate ends some 200 m off instead: a runaway all the same.
    """
    cell = mismatch.select_cells(['amplitude_x4'])[0]
    p = traced_runs.cell_params(CONFIG, UNKNOWN, 'stationary', cell, 'extended', duration=150.0)
    before = closed_loop.run(scenario_from({**p, 'estimator.position_reset_sigmas': 0.0}),
                             seed=51)
    assert before['terminal_error_m'] > 100.0 and before['position_resets'] == 0
    after = closed_loop.run(scenario_from({**p, 'estimator.position_reset_sigmas': 5.0}),
                            seed=51)
    assert after['terminal_error_m'] < 5.0 and after['final_distance_m'] < 3.0
    assert after['position_resets'] >= 1
