"""
Session 6 weak-field mechanisms (opt-in): the iterated EKF and the innovation-bias reset.

Closed forms: the iterated update lands on the stationary point of the one-measurement MAP
cost; one linearisation is the EKF; the bias statistic of constant innovations is
``e sqrt(n)``.  A seeded closed loop (truth amplitude x0.5) keeps the amplitude estimate
near the truth, where the plain EKF ran to 2.5x it within 5 s.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.consistency import InnovationBias
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.estimators import reset_counts
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior

FIELD = GaussianField()
ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0),
                             ParameterPrior('estimated', 14.0, 0.5),
                             ParameterPrior('estimated', 0.0, 1.0))
UNKNOWN = 'config/unknown_field.yaml'


def _h(x, agent):
    """Measurement of state ``[sx, sy, log A, log sigma, b]`` at ``agent``."""
    d2 = (agent[0] - x[0]) ** 2 + (agent[1] - x[1]) ** 2
    return math.exp(x[2]) * math.exp(-d2 / (2.0 * math.exp(2.0 * x[3]))) + x[4]


def _grad_h(x, agent, eps=1e-6):
    return np.array([(_h(x + eps * e, agent) - _h(x - eps * e, agent)) / (2 * eps)
                     for e in np.eye(len(x))])


@pytest.mark.parametrize('backend', ['fast', 'filterpy'])
def test_iterated_update_is_the_map_point_of_one_measurement(backend):
    """Far out (reading 0.4, predicted 3.8) the fixed point zeroes the MAP cost's gradient."""
    cfg = EstimatorConfig(field_model=ESTIMATED, iterations=50, backend=backend)
    est = SourceEstimator(FIELD, cfg)
    x0 = est.state_mean()
    p0 = est.covariance
    agent, z = (0.0, 0.0), 0.42
    est.update(z, agent)
    x = est.state_mean()
    r = FIELD.noise_variance
    gradient = np.linalg.solve(p0, x - x0) - _grad_h(x, agent) * (z - _h(x, agent)) / r
    assert np.abs(gradient).max() < 1e-5 * np.abs(np.linalg.solve(p0, x - x0)).max()
    # the plain EKF's one step overshoots: its posterior predicts far below the reading
    ekf = SourceEstimator(FIELD, replace(cfg, iterations=1))
    ekf.update(z, agent)
    assert abs(z - _h(x, agent)) < 0.5 * abs(z - _h(ekf.state_mean(), agent))


@pytest.mark.parametrize('setting', [{'iterations': 1}, {'linearisation_noise': 0.0}])
def test_the_defaults_set_are_the_ekf_to_the_bit(setting):
    """One linearisation, no second-order noise (set or by default): the EKF, bit for bit."""
    rng = np.random.default_rng(3)
    a = SourceEstimator(FIELD, EstimatorConfig(field_model=ESTIMATED))
    b = SourceEstimator(FIELD, EstimatorConfig(field_model=ESTIMATED, **setting))
    for k in range(40):
        xy = (10.0 + math.cos(0.3 * k), 10.0 + math.sin(0.3 * k))
        z = FIELD.sample(xy, (23.0, 23.0), rng)
        a.predict(0.1)
        b.predict(0.1)
        a.update(z, xy)
        b.update(z, xy)
    assert a.state_mean().tolist() == b.state_mean().tolist()
    assert a.covariance.tolist() == b.covariance.tolist()


def test_innovation_bias_statistic_is_the_closed_form():
    bias = InnovationBias(4.0, window=25)
    for _ in range(24):
        assert not bias.observe(0.1, 0.01)        # e = 1: not a full window yet
    assert bias.statistic() == pytest.approx(24 / math.sqrt(24))
    assert bias.observe(0.1, 0.01)               # 25 / sqrt(25) = 5 > 4
    bias.reset()
    assert bias.statistic() == 0.0
    # e = 0.7: 0.7 sqrt(25) = 3.5 < 4 never flags; alternating signs never flag
    assert not any(bias.observe(0.07, 0.01) for _ in range(100))
    bias.reset()
    assert not any(bias.observe((-1) ** k, 1.0) for k in range(100))
    assert abs(bias.statistic()) <= 1.0 / 5.0


def test_white_innovations_rarely_flag():
    rng = np.random.default_rng(0)
    bias = InnovationBias(4.0)
    flags = sum(bias.observe(float(rng.standard_normal()), 1.0) for _ in range(20000))
    assert flags <= 5   # P(|N(0,1)| > 4) = 6e-5 per window


def test_a_biased_filter_gets_its_prior_variances_back():
    cfg = EstimatorConfig(field_model=ESTIMATED, model='constant_velocity',
                          consistency_sigma=3.0, initial_velocity_variance=0.01)
    est = SourceEstimator(FIELD, cfg)
    for k in range(200):   # readings far below anything the prior expects
        xy = (10.0 + math.cos(0.3 * k), 10.0 + math.sin(0.3 * k))
        est.predict(0.1)
        est.update(0.05 * FIELD.value(xy, (15.0, 15.0)), xy)
        if est.consistency_resets:
            break
    assert est.consistency_resets == 1
    assert reset_counts(est)['consistency_resets'] == 1   # what /diagnostics reports
    p = est.covariance
    assert p[0, 0] == p[1, 1] == cfg.initial_variance and p[0, 1] == 0.0
    for i, sd in zip(range(4, 7), (1.0, 0.5, 1.0)):
        assert p[i, i] == pytest.approx(sd ** 2)
        assert not np.any(np.delete(p[i], i))
    np.testing.assert_array_equal(p[:2, 2:4], 0.0)
    assert np.all(np.linalg.eigvalsh(p) > 0.0)
    est.reset()
    assert est.consistency_resets == 0


@pytest.mark.parametrize('kw, match', [
    ({'iterations': 0}, 'iterations'), ({'iterations': 1.5}, 'iterations'),
    ({'iterations': True}, 'iterations'), ({'iterations': 51}, 'iterations'),
    ({'consistency_sigma': -1.0}, 'consistency_sigma'),
    ({'consistency_sigma': math.nan}, 'consistency_sigma'),
])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**kw)


@pytest.mark.parametrize('threshold, window', [(0.0, 50), (math.inf, 50), (4.0, 1),
                                               (4.0, 2.5)])
def test_bad_bias_test_is_refused(threshold, window):
    with pytest.raises(ValueError, match='innovation bias'):
        InnovationBias(threshold, window)


def _amplitude_after(overrides: dict, seconds: float, monkeypatch) -> float:
    """Amplitude estimate of unknown_field.yaml after ``seconds`` of part 6's x0.5 world."""
    from pathlib import Path

    from srcseek_ros.bench import mismatch
    from srcseek_ros.core import closed_loop
    from srcseek_ros.core.scenario import scenario_from

    cell = next(c for c in mismatch.CELLS if c.key == 'amplitude_x0.5')
    p = mismatch.cell_params(Path('config'), UNKNOWN, 'stationary', cell, 'extended')
    p.update(overrides)
    built = []
    make = closed_loop.make_estimator

    def keep(*args, **kwargs):
        built.append(make(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(closed_loop, 'make_estimator', keep)
    closed_loop.run(scenario_from(p), seed=0, duration=seconds)
    return built[0].field_estimate().amplitude


def test_iterated_ekf_keeps_the_amplitude_estimate_near_a_weaker_truth(monkeypatch):
    """
    Truth amplitude 6 (x0.5 the prior's 12), stationary source, seed 0, 40 s.

    unknown_field.yaml's EKF bank (one linearisation) holds 14.8 from 5 s on, its sd of
    log A 0.08: 2.5x the truth, which later sends the estimate 10-20 m past the source.
    The iterated EKF stays near the truth here; the file does not use it (it lost matched
    seeds, docs/BENCHMARKS.md part 6, "Session 6").
    """
    truth = 6.0
    before = _amplitude_after({}, 40.0, monkeypatch)
    after = _amplitude_after({'estimator.iterations': 5}, 40.0, monkeypatch)
    assert before > 2.0 * truth     # the failure this guards against
    assert truth / 1.75 < after < 1.75 * truth
