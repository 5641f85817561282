"""
``estimator.linearisation_noise``: the EKF's dropped second-order term added to R.

Closed forms: the Hessian behind ``0.5 tr(G P G P)`` is the reading's (central finite
differences, every layout and backend); the update's innovation variance is
``H P H^T + R + w 0.5 tr(G P G P)`` (0 is the EKF to the bit: test_core_weak_field).  A seeded feed
from part 6's far start (42 m out, P0 = 400 m^2, loops drifting in): the plain EKF's
amplitude or spread leaves the prior by a factor 2 or more within 30 s in every seed, with
the term neither does by more than 30 % (whole Hessian or its log A, log sigma block).
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import AnisotropyPrior, FieldModelConfig, ParameterPrior

FIELD = GaussianField()
ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0),
                             ParameterPrior('estimated', 14.0, 0.5),
                             ParameterPrior('estimated', 0.0, 1.0))
SOURCE = (23.0, 23.0)


def _reading(est: SourceEstimator, x: np.ndarray, agent: tuple) -> float:
    g, b, _ = est._augmented_jacobian(agent[0], agent[1], list(x))
    return g + b


def _hessian(est: SourceEstimator, x: np.ndarray, agent: tuple, eps: float = 1e-4):
    n = len(x)
    out = np.zeros((n, n))
    for i, ei in enumerate(np.eye(n) * eps):
        for j, ej in enumerate(np.eye(n) * eps):
            out[i, j] = (_reading(est, x + ei + ej, agent) - _reading(est, x + ei - ej, agent)
                         - _reading(est, x - ei + ej, agent)
                         + _reading(est, x - ei - ej, agent)) / (4.0 * eps * eps)
    return out


def _spread_state(est: SourceEstimator, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = est.state_mean() + rng.normal(0.0, 0.3, est.state_mean().size)
    a = rng.normal(0.0, 0.2, est.covariance.shape)
    est.set_state(x, est.covariance + a @ a.T)


@pytest.mark.parametrize('backend', ['fast', 'filterpy'])
@pytest.mark.parametrize('model', ['random_walk', 'constant_velocity'])
@pytest.mark.parametrize('field_model', [
    ESTIMATED, FieldModelConfig(),
    FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0)),
    FieldModelConfig(sigma=ParameterPrior('estimated', 14.0, 0.5)),
], ids=['A-sigma-b', 'known', 'A', 'sigma'])
def test_variance_is_half_tr_gpgp_of_the_readings_hessian(backend, model, field_model):
    cfg = EstimatorConfig(model=model, initial_estimate=(17.0, 15.0), initial_variance=400.0,
                          field_model=field_model, backend=backend, linearisation_noise=1.0)
    est = SourceEstimator(FIELD, cfg)
    _spread_state(est, 0)
    for agent in ((-6.0, -5.0), (16.0, 14.0), (30.0, 2.0)):
        g = _hessian(est, est.state_mean(), agent)
        p = est.covariance
        want = 0.5 * np.trace(g @ p @ g @ p)
        assert est._linearisation_variance(*agent) == pytest.approx(want, rel=1e-5, abs=1e-9)


@pytest.mark.parametrize('backend', ['fast', 'filterpy'])
def test_the_field_block_leaves_the_position_out(backend):
    """``linearisation_block: field``: 0.5 tr(G P G P) over the log A, log sigma block."""
    cfg = EstimatorConfig(initial_estimate=(17.0, 15.0), initial_variance=400.0,
                          field_model=ESTIMATED, backend=backend, linearisation_noise=1.0,
                          linearisation_block='field')
    est = SourceEstimator(FIELD, cfg)
    _spread_state(est, 1)
    block = [2, 3]   # [sx, sy, log A, log sigma, b]
    for agent in ((-6.0, -5.0), (16.0, 14.0)):
        g = _hessian(est, est.state_mean(), agent)[np.ix_(block, block)]
        p = est.covariance[np.ix_(block, block)]
        want = 0.5 * np.trace(g @ p @ g @ p)
        assert est._linearisation_variance(*agent) == pytest.approx(want, rel=1e-5)
        full = SourceEstimator(FIELD, replace(cfg, linearisation_block='all'))
        full.set_state(est.state_mean(), est.covariance)
        assert full._linearisation_variance(*agent) > want
    known = SourceEstimator(FIELD, replace(cfg, field_model=FieldModelConfig()))
    assert known._linearisation_variance(-6.0, -5.0) == 0.0   # nothing but the position


@pytest.mark.parametrize('backend', ['fast', 'filterpy'])
def test_the_update_fuses_with_r_plus_the_weighted_term(backend):
    cfg = EstimatorConfig(initial_variance=400.0, field_model=ESTIMATED, backend=backend,
                          linearisation_noise=0.5)
    est = SourceEstimator(FIELD, cfg)
    plain = SourceEstimator(FIELD, replace(cfg, linearisation_noise=0.0))
    agent = (-6.7, -6.7)
    extra = 0.5 * est._linearisation_variance(*agent)
    assert extra > 100.0 * FIELD.noise_variance     # broad prior: the term dominates R
    r = plain.update(0.13, agent, variance=FIELD.noise_variance + extra)
    s = est.update(0.13, agent)
    assert s.variance == pytest.approx(r.variance, rel=1e-12)
    np.testing.assert_allclose(est.state_mean(), plain.state_mean(), rtol=1e-12)
    np.testing.assert_allclose(est.covariance, plain.covariance, rtol=1e-10, atol=1e-12)


def _far_start_feed(weight: float, seed: int, block: str = 'all',
                    seconds: float = 30.0) -> tuple:
    """Worst |log(A / 12)|, |log(sigma / 14)| over a far-start feed; the final distance."""
    cfg = EstimatorConfig(field_model=ESTIMATED, initial_variance=400.0, weak_signal_sigma=2.0,
                          linearisation_noise=weight, linearisation_block=block)
    est = SourceEstimator(FIELD, cfg)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        c = -6.7 + 0.3 * t / math.sqrt(2.0)   # 42 m out, 1 m loops drifting in at 0.3 m/s
        xy = (c + math.cos(0.6 * t), c + math.sin(0.6 * t))
        est.predict(0.1)
        est.update(FIELD.sample(xy, SOURCE, rng), xy)
        fe = est.field_estimate()
        worst = max(worst, abs(math.log(fe.amplitude / 12.0)), abs(math.log(fe.sigma / 14.0)))
    return worst, math.dist(est.position_xy(), SOURCE)


@pytest.mark.parametrize('block', ['all', 'field'])
@pytest.mark.parametrize('seed', range(8))
def test_a_far_start_keeps_the_field_parameters_near_the_prior(seed, block):
    """The plain EKF's A or sigma leaves the prior by > e^0.7 = 2x; the term keeps 30 %."""
    worst, distance = _far_start_feed(1.0, seed, block)
    assert worst < math.log(1.3)
    assert distance < 8.0
    plain_worst, _ = _far_start_feed(0.0, seed)
    assert plain_worst > 0.7


@pytest.mark.parametrize('kw, match', [
    ({'linearisation_noise': -1.0}, 'linearisation_noise'),
    ({'linearisation_noise': math.nan}, 'linearisation_noise'),
    ({'linearisation_noise': math.inf}, 'linearisation_noise'),
    ({'linearisation_noise': 1.0,
      'field_model': FieldModelConfig(anisotropy=AnisotropyPrior('estimated'))},
     'linearisation_noise needs estimator.anisotropy.mode known'),
    ({'linearisation_block': 'position'}, 'linearisation_block'),
])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**kw)
