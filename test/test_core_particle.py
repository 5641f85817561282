"""The particle filter's own behaviour: seeding, process noise, resampling, the step clip."""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.particle import ParticleSourceEstimator

FIELD = GaussianField(12.0, 14.0, 0.01)
PF = EstimatorConfig(initial_estimate=(15.0, 15.0), initial_variance=30.0, process_noise=0.01,
                     filter_type='particle')


def _feed(est, n=200, source=(23.0, 23.0), seed=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        x = (10.0 + 8.0 * math.cos(0.05 * k), 10.0 + 8.0 * math.sin(0.05 * k))
        if k:
            est.predict(0.1)
        est.update(FIELD.sample(x, source, rng), x)
    return est


def test_factory_builds_each_filter_and_the_kalman_class_refuses_particles():
    assert isinstance(make_estimator(FIELD, PF), ParticleSourceEstimator)
    for kind in ('extended', 'unscented'):
        assert isinstance(make_estimator(FIELD, replace(PF, filter_type=kind)), SourceEstimator)
    with pytest.raises(ValueError, match='make_estimator'):
        SourceEstimator(FIELD, PF)


def test_seeded_and_reproducible():
    """Same seeds, same estimates; another pf_seed or run seed, another cloud."""
    a = _feed(make_estimator(FIELD, PF)).position
    b = _feed(make_estimator(FIELD, PF)).position
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _feed(make_estimator(FIELD, replace(PF, pf_seed=1))).position)
    run3 = _feed(make_estimator(FIELD, PF, seed=3)).position
    assert not np.array_equal(a, run3)
    np.testing.assert_array_equal(run3, _feed(make_estimator(FIELD, PF, seed=3)).position)


def test_random_walk_predict_draws_q_dt_per_axis():
    est = ParticleSourceEstimator(FIELD, PF)
    before = est._x.copy()
    est.predict(0.5)
    step = est._x - before   # one row per state component, one column per particle
    assert np.var(step, axis=1) == pytest.approx([0.01 * 0.5] * 2, rel=0.08)
    assert np.abs(np.mean(step, axis=1)).max() < 0.01


def test_weights_resample_and_the_cloud_concentrates():
    est = _feed(make_estimator(FIELD, PF), n=600)
    assert est.resamples > 0
    assert 1.0 <= est.effective_sample_size <= PF.pf_particles
    assert math.dist(est.position_xy(), (23.0, 23.0)) < 1.0
    assert est.trace_position_covariance() < 1.0
    p = est.position_covariance
    assert np.array_equal(p, p.T) and np.all(np.linalg.eigvalsh(p) > 0.0)


def test_step_clip_bounds_the_move_of_the_mean():
    est = make_estimator(FIELD, replace(PF, max_step_m=0.05))
    x = (20.0, 18.0)
    before = est.position
    result = est.update(FIELD.value(x, (23.0, 23.0)), x)
    assert result.accepted and result.clipped
    assert math.dist(est.position, before) == pytest.approx(0.05, abs=1e-9)


@pytest.mark.parametrize('kwargs', [{'pf_particles': 5}, {'pf_particles': 2.5},
                                    {'pf_seed': -1}, {'pf_seed': True}])
def test_config_rejects_bad_particle_settings(kwargs):
    with pytest.raises(ValueError):
        EstimatorConfig(filter_type='particle', **kwargs)


def test_systematic_indexes_match_filterpys_algorithm(monkeypatch):
    """Same indexes as filterpy's systematic_resample for the same offset."""
    import filterpy.monte_carlo.resampling as resampling
    from srcseek_ros.core.particle import systematic_indexes
    rng = np.random.default_rng(7)
    for n in (10, 257, 2000):
        w = rng.random(n) ** 4
        w /= w.sum()
        for u in (0.0, 0.3, 0.999999):
            monkeypatch.setattr(resampling, 'random', lambda u=u: u)
            np.testing.assert_array_equal(systematic_indexes(w, u),
                                          resampling.systematic_resample(w))


# After 200 steps of _sequence, from the filter as it stood before the cloud was stored one
# row per component (commit 3013c0f): the same draws reach the same particles, so the
# estimates agree to rounding (moments are summed in another order) and every count holds.
PREVIOUS = {
    'rw': ({}, [21.22434093532891, 20.816626813159587],
           [0.002150995417967926, -0.0004599049333279541, 0.001936482581580021], 129),
    'screened': ({'max_step_m': 0.05, 'gate_sigma': 3.0, 'weak_signal_sigma': 2.0},
                 [14.595342061823809, 15.291956828253182],
                 [0.04675170955774684, 0.00662566912630434, 0.08513408507724415], 12),
    'cv_fields': ({'model': 'constant_velocity', 'process_noise': 1e-4, 'max_step_m': 0.1,
                   'field_model': 'estimated'},
                  [13.864853739444108, 13.541945536543961, -0.10940066136049482,
                   -0.09503268606606054, 2.307660343839168, 2.8314534690662865,
                   1.3988514146389364],
                  [3.558790428699313e-07, -4.294189356384195e-07, 5.792867977636378e-07], 153),
}


@pytest.mark.parametrize('case', sorted(PREVIOUS))
def test_vectorised_cloud_reproduces_the_previous_filter_seed_for_seed(case):
    kwargs, mean, cov, resamples = PREVIOUS[case]
    if kwargs.get('field_model') == 'estimated':
        kwargs = dict(kwargs, field_model=FieldModelConfig(
            ParameterPrior('estimated', 12.0, 1.0), ParameterPrior('estimated', 14.0, 0.5),
            ParameterPrior('estimated', 0.0, 1.0)))
    # (numpy's ziggurat normals, the draws of before)
    pf = ParticleSourceEstimator(FIELD, EstimatorConfig(filter_type='particle', pf_particles=500,
                                                        pf_normals='ziggurat', **kwargs),
                                 seed=3)
    rng = np.random.default_rng(7)
    for k in range(200):
        a = k * 0.1
        xy = (15.0 + 6.0 * np.cos(0.3 * a) + 0.05 * k, 15.0 + 6.0 * np.sin(0.3 * a) + 0.04 * k)
        z = FIELD.measure(xy, (23.0, 23.0), float(rng.standard_normal()))
        pf.predict(0.1 if k % 7 else 0.0)
        pf.update(z, xy, None if k % 5 else 0.02)
    assert pf.state_mean() == pytest.approx(mean, rel=1e-9, abs=1e-12)
    p = pf.position_covariance
    assert [p[0, 0], p[0, 1], p[1, 1]] == pytest.approx(cov, rel=1e-9, abs=1e-15)
    assert pf.resamples == resamples
