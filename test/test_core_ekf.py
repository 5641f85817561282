"""The source EKF: convergence, covariance hygiene, gating, and the weak-field case."""

import math

import numpy as np
import pytest

from srcseek_ros.core.ekf import EkfConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.source_motion import SourceMotion

FIELD = GaussianField(12.0, 14.0, 0.01)
PAPER_PRIOR = EkfConfig(initial_estimate=(15.0, 15.0), initial_variance=30.0,
                        process_noise=0.01)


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


def test_converges_on_stationary_source_from_paper_prior():
    rng = np.random.default_rng(1)
    ekf = run_filter(SourceEstimator(FIELD, PAPER_PRIOR), (23.0, 23.0), 3000, rng)
    assert np.linalg.norm(ekf.position - [23.0, 23.0]) < 0.5
    assert ekf.trace_position_covariance() < 1.0


def test_covariance_stays_symmetric_positive_definite():
    rng = np.random.default_rng(2)
    ekf = SourceEstimator(FIELD, PAPER_PRIOR)
    for k in range(500):
        if k:
            ekf.predict(0.1)
        ekf.update(FIELD.sample(circle_path(k), (23.0, 23.0), rng), circle_path(k))
        p = ekf.covariance
        assert np.array_equal(p, p.T)
        assert np.all(np.linalg.eigvalsh(p) > 0.0)


def test_random_walk_predict_adds_q_dt():
    ekf = SourceEstimator(FIELD, PAPER_PRIOR)
    before = ekf.position_covariance
    ekf.predict(0.5)
    np.testing.assert_allclose(ekf.position_covariance - before, np.eye(2) * 0.01 * 0.5)
    np.testing.assert_allclose(ekf.position, [15.0, 15.0])


def test_constant_velocity_model_follows_moving_source():
    rng = np.random.default_rng(3)
    source = SourceMotion('straight', (10.0, 10.0), 0.1, 0.0, 0.0)
    cfg = EkfConfig(model='constant_velocity', initial_estimate=(10.0, 10.0),
                    initial_variance=1.0, initial_velocity_variance=0.04, process_noise=1e-4)
    ekf = SourceEstimator(FIELD, cfg)
    dt = 0.1
    for k in range(3000):
        t = k * dt
        x = circle_path(k, centre=(10.0 + 0.1 * t, 10.0), radius=6.0)
        if k:
            ekf.predict(dt)
        ekf.update(FIELD.sample(x, source.position(t), rng), x)
    assert np.linalg.norm(ekf.position - source.position(2999 * dt)) < 1.0
    np.testing.assert_allclose(ekf.velocity, [0.1, 0.0], atol=0.03)


def test_estimate_does_not_run_away_where_the_field_is_too_weak():
    # Agent, prior and source so far apart that h is far below the noise: the
    # measurements carry no usable information.  The plain EKF wanders (noise times a
    # tiny gain); the weak-signal guard does not fuse such samples at all.
    def hover(k):
        return circle_path(k, (0.0, 0.0), 1.0, 1.0)

    drift = {}
    for weak in (0.0, 5.0):
        cfg = EkfConfig(initial_estimate=(60.0, 0.0), initial_variance=30.0,
                        process_noise=0.0, weak_signal_sigma=weak)
        ekf = run_filter(SourceEstimator(FIELD, cfg), (-80.0, 0.0), 6000,
                         np.random.default_rng(4), path=hover)
        drift[weak] = float(np.linalg.norm(ekf.position - [60.0, 0.0]))
        if weak:
            assert ekf.skipped_weak > 5900
    assert drift[0.0] < 5.0
    assert drift[5.0] < 1e-9
    rng = np.random.default_rng(4)
    # ... while the same filter does move when the field informs it.
    informed = SourceEstimator(FIELD, EkfConfig(initial_estimate=(8.0, 0.0),
                                                initial_variance=30.0, process_noise=0.0,
                                                weak_signal_sigma=3.0))
    run_filter(informed, (3.0, 2.0), 600, rng,
               path=lambda k: circle_path(k, (0.0, 0.0), 2.0, 0.3))
    assert np.linalg.norm(informed.position - [3.0, 2.0]) < 0.5


def test_innovation_gate_rejects_outliers_and_counts_them():
    ekf = SourceEstimator(FIELD, EkfConfig(initial_estimate=(23.0, 23.0), initial_variance=1.0,
                                           gate_sigma=5.0))
    x = (20.0, 20.0)
    good = FIELD.value(x, (23.0, 23.0))
    result = ekf.update(good + 50.0, x)
    assert not result.accepted and ekf.rejected == 1
    np.testing.assert_allclose(ekf.position, [23.0, 23.0])
    assert ekf.update(good + 0.05, x).accepted


def test_known_noise_bias_is_removed():
    rng = np.random.default_rng(5)
    biased = GaussianField(12.0, 14.0, 0.01, noise_bias=0.5)
    ekf = SourceEstimator(biased, PAPER_PRIOR)
    for k in range(3000):
        x = circle_path(k)
        if k:
            ekf.predict(0.1)
        ekf.update(biased.sample(x, (23.0, 23.0), rng), x)
    assert np.linalg.norm(ekf.position - [23.0, 23.0]) < 0.5


@pytest.mark.parametrize('z,x', [(math.nan, (0.0, 0.0)), (math.inf, (0.0, 0.0)),
                                 (1.0, (math.nan, 0.0))])
def test_non_finite_inputs_are_refused(z, x):
    ekf = SourceEstimator(FIELD, PAPER_PRIOR)
    with pytest.raises(ValueError):
        ekf.update(z, x)
    np.testing.assert_allclose(ekf.position, [15.0, 15.0])


@pytest.mark.parametrize('kwargs', [{'model': 'other'}, {'initial_variance': 0.0},
                                    {'process_noise': -1.0}, {'initial_estimate': (1.0,)},
                                    {'gate_sigma': math.inf}])
def test_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        EkfConfig(**kwargs)
