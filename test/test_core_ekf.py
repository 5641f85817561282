"""
The source filter, EKF and UKF: convergence, covariance hygiene, gating, weak fields.

Every behaviour test runs on each filter (``estimator.filter``): EKF, UKF, particle filter.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.source_motion import SourceMotion

FIELD = GaussianField(12.0, 14.0, 0.01)
PAPER_PRIOR = EstimatorConfig(initial_estimate=(15.0, 15.0), initial_variance=30.0,
                              process_noise=0.01)
FILTERS = pytest.mark.parametrize('kind', ['extended', 'unscented', 'particle'])
KALMAN = pytest.mark.parametrize('kind', ['extended', 'unscented'])


def circle_path(k: int, centre=(10.0, 10.0), radius=8.0, rate=0.05):
    a = rate * k
    return (centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a))


def run_filter(ekf, source, steps, rng, path=circle_path, dt=0.1):
    for k in range(steps):
        x = path(k)
        z = FIELD.sample(x, source, rng)
        if k:
            ekf.predict(dt)
        ekf.update(z, x)
    return ekf


@FILTERS
def test_converges_on_stationary_source_from_paper_prior(kind):
    rng = np.random.default_rng(1)
    ekf = make_estimator(FIELD, replace(PAPER_PRIOR, filter_type=kind))
    run_filter(ekf, (23.0, 23.0), 3000, rng)
    assert np.linalg.norm(ekf.position - [23.0, 23.0]) < 0.5
    assert ekf.trace_position_covariance() < 1.0


@FILTERS
def test_covariance_stays_symmetric_positive_definite(kind):
    rng = np.random.default_rng(2)
    ekf = make_estimator(FIELD, replace(PAPER_PRIOR, filter_type=kind))
    for k in range(500):
        if k:
            ekf.predict(0.1)
        ekf.update(FIELD.sample(circle_path(k), (23.0, 23.0), rng), circle_path(k))
        p = ekf.covariance
        assert np.array_equal(p, p.T)
        assert np.all(np.linalg.eigvalsh(p) > 0.0)


@KALMAN
def test_random_walk_predict_adds_q_dt(kind):
    ekf = make_estimator(FIELD, replace(PAPER_PRIOR, filter_type=kind))
    before = ekf.position_covariance
    ekf.predict(0.5)
    np.testing.assert_allclose(ekf.position_covariance - before, np.eye(2) * 0.01 * 0.5)
    np.testing.assert_allclose(ekf.position, [15.0, 15.0])


@FILTERS
def test_constant_velocity_model_follows_moving_source(kind):
    rng = np.random.default_rng(3)
    source = SourceMotion('straight', (10.0, 10.0), 0.1, 0.0, 0.0)
    cfg = EstimatorConfig(model='constant_velocity', initial_estimate=(10.0, 10.0),
                          initial_variance=1.0, initial_velocity_variance=0.04, process_noise=1e-4,
                          filter_type=kind)
    ekf = make_estimator(FIELD, cfg)
    dt = 0.1
    for k in range(3000):
        t = k * dt
        x = circle_path(k, centre=(10.0 + 0.1 * t, 10.0), radius=6.0)
        if k:
            ekf.predict(dt)
        ekf.update(FIELD.sample(x, source.position(t), rng), x)
    assert np.linalg.norm(ekf.position - source.position(2999 * dt)) < 1.0
    np.testing.assert_allclose(ekf.velocity(), [0.1, 0.0], atol=0.03)


@FILTERS
def test_estimate_does_not_run_away_where_the_field_is_too_weak(kind):
    # Agent, prior and source so far apart that h is far below the noise: the
    # measurements carry no usable information.  The plain EKF wanders (noise times a
    # tiny gain); the weak-signal guard does not fuse such samples at all.
    def hover(k):
        return circle_path(k, (0.0, 0.0), 1.0, 1.0)

    drift = {}
    for weak in (0.0, 5.0):
        cfg = EstimatorConfig(initial_estimate=(60.0, 0.0), initial_variance=30.0,
                              process_noise=0.0, weak_signal_sigma=weak, filter_type=kind)
        ekf = make_estimator(FIELD, cfg)
        start = ekf.position  # the prior mean (a particle cloud's is only near (60, 0))
        run_filter(ekf, (-80.0, 0.0), 6000, np.random.default_rng(4), path=hover)
        drift[weak] = float(np.linalg.norm(ekf.position - start))
        if weak:
            assert ekf.skipped_weak > 5900
    assert drift[0.0] < 5.0
    assert drift[5.0] < 1e-9
    rng = np.random.default_rng(4)
    # ... while the same filter does move when the field informs it.
    informed = make_estimator(FIELD, EstimatorConfig(initial_estimate=(8.0, 0.0),
                                                     initial_variance=30.0, process_noise=0.0,
                                                     weak_signal_sigma=3.0, filter_type=kind))
    run_filter(informed, (3.0, 2.0), 600, rng,
               path=lambda k: circle_path(k, (0.0, 0.0), 2.0, 0.3))
    assert np.linalg.norm(informed.position - [3.0, 2.0]) < 0.5


@FILTERS
def test_innovation_gate_rejects_outliers_and_counts_them(kind):
    ekf = make_estimator(FIELD, EstimatorConfig(initial_estimate=(23.0, 23.0),
                                                initial_variance=1.0, gate_sigma=5.0,
                                                filter_type=kind))
    x = (20.0, 20.0)
    good = FIELD.value(x, (23.0, 23.0))
    before = ekf.position
    result = ekf.update(good + 50.0, x)
    assert not result.accepted and ekf.rejected == 1
    np.testing.assert_array_equal(ekf.position, before)
    assert ekf.update(good + 0.05, x).accepted


@FILTERS
def test_known_noise_bias_is_removed(kind):
    rng = np.random.default_rng(5)
    biased = GaussianField(12.0, 14.0, 0.01, noise_bias=0.5)
    ekf = make_estimator(biased, replace(PAPER_PRIOR, filter_type=kind))
    for k in range(3000):
        x = circle_path(k)
        if k:
            ekf.predict(0.1)
        ekf.update(biased.sample(x, (23.0, 23.0), rng), x)
    assert np.linalg.norm(ekf.position - [23.0, 23.0]) < 0.5


@FILTERS
@pytest.mark.parametrize('z,x', [(math.nan, (0.0, 0.0)), (math.inf, (0.0, 0.0)),
                                 (1.0, (math.nan, 0.0))])
def test_non_finite_inputs_are_refused(kind, z, x):
    ekf = make_estimator(FIELD, replace(PAPER_PRIOR, filter_type=kind))
    before = ekf.position, ekf.covariance
    with pytest.raises(ValueError):
        ekf.update(z, x)
    np.testing.assert_array_equal(ekf.position, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])


@pytest.mark.parametrize('kwargs', [{'model': 'other'}, {'initial_variance': 0.0},
                                    {'process_noise': -1.0}, {'initial_estimate': (1.0,)},
                                    {'gate_sigma': math.inf}, {'filter_type': 'kalman'},
                                    {'ukf_alpha': 0.0}, {'ukf_alpha': 1.5}])
def test_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        EstimatorConfig(**kwargs)


def test_ukf_predicts_the_prior_mean_of_the_field_where_the_ekf_linearises():
    """
    The UKF's predicted measurement follows the field's curvature over the prior.

    For s ~ N(m, p I) the mean of A exp(-|x - s|^2 / 2 sigma^2) is
    A sigma^2 / (sigma^2 + p) exp(-|x - m|^2 / 2 (sigma^2 + p)); the EKF predicts h(x, m).
    The sigma points put the UKF much closer; with a tiny prior both coincide.
    """
    x, m, p = (0.0, 0.0), (15.0, 15.0), 30.0
    s2 = FIELD.sigma ** 2
    d2 = m[0] ** 2 + m[1] ** 2
    mean = FIELD.amplitude * s2 / (s2 + p) * math.exp(-d2 / (2.0 * (s2 + p)))
    z = mean + 0.3
    predicted = {}
    for kind in ('extended', 'unscented'):
        cfg = EstimatorConfig(initial_estimate=m, initial_variance=p, filter_type=kind)
        predicted[kind] = z - make_estimator(FIELD, cfg).update(z, x).innovation
    assert predicted['extended'] == pytest.approx(FIELD.value(x, m))
    assert abs(predicted['unscented'] - mean) < 0.2 * abs(predicted['extended'] - mean)

    tight = {}
    for kind in ('extended', 'unscented'):
        ekf = make_estimator(FIELD, EstimatorConfig(initial_estimate=m, initial_variance=1e-4,
                                                    filter_type=kind))
        ekf.update(FIELD.value(x, m) + 0.05, x)
        tight[kind] = (ekf.position, ekf.position_covariance)
    np.testing.assert_allclose(tight['unscented'][0], tight['extended'][0], atol=1e-6)
    np.testing.assert_allclose(tight['unscented'][1], tight['extended'][1], rtol=1e-3)


def test_ukf_state_is_flat_and_accessors_agree():
    """Position, velocity and covariances have the same shapes whichever filter runs."""
    for model in ('random_walk', 'constant_velocity'):
        shapes = set()
        for kind in ('extended', 'unscented'):
            ekf = make_estimator(FIELD, EstimatorConfig(model=model, filter_type=kind))
            ekf.predict(0.1)
            ekf.update(1.0, (3.0, 4.0))
            assert ekf.position_xy() == tuple(ekf.position)
            shapes.add((ekf.position.shape, ekf.velocity().shape, ekf.covariance.shape))
        assert len(shapes) == 1
