"""
The particle filter's fast step: the fused kernel and the process noise drawn every k predicts.

``estimator.pf_kernel: fused`` is the reference filter in other arithmetic (linear weights,
the likelihood and the position moments from one matrix of the cloud's powers): on the same
draws it stays with the reference to rounding over hundreds of steps with resampling, the
step clip, the screens and measurements far from every particle.  ``estimator.pf_noise_every``
draws the process noise of k predicts in one draw: exactly the closed form (the moves of the
k predicts, then the noise of their summed seconds), with the variance ``q T``.
"""

from dataclasses import replace
import math

import numpy as np
import pytest
from test_core_particle_fastpath import _close as _close_to, run_side_by_side

from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.normals import NormalDraws, NORMALS
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.scenario import scenario_from

FIELD = GaussianField(12.0, 14.0, 0.01)
REL = 1e-9
# The fused moments are uncentred about the cloud's mean when its powers were last built:
# their rounding is eps |x - c|^2 (1e-13 m^2 for particles 30 m off), which shows only when
# a measurement far from every particle has collapsed the cloud to nanometres.
MOMENT_FLOOR = 1e-12

# The reference kernel; the fused one is the same with pf_kernel='fused' (the default).
CONFIGS = {name: replace(cfg, pf_kernel='reference') for name, cfg in {
    'random_walk': EstimatorConfig(filter_type='particle'),
    'random_walk_clip_gate': EstimatorConfig(filter_type='particle', max_step_m=0.05,
                                             gate_sigma=3.0, weak_signal_sigma=2.0),
    'no_process_noise': EstimatorConfig(filter_type='particle', process_noise=0.0,
                                        pf_particles=500),
    'noise_every_4': EstimatorConfig(filter_type='particle', pf_noise_every=4),
}.items()}


def _close(a, b, what):
    _close_to(a, b, what, REL)


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_fused_kernel_equals_the_reference_on_the_same_draws(name):
    cfg = CONFIGS[name]
    fused = ParticleSourceEstimator(FIELD, replace(cfg, pf_kernel='fused'), seed=7)
    ref = ParticleSourceEstimator(FIELD, cfg, seed=7)
    assert fused._fused and not ref._fused
    paths = run_side_by_side(fused, ref, far=True, rel=REL, moment_floor=MOMENT_FLOOR)
    assert fused.resamples == ref.resamples > 0
    assert fused.updates == ref.updates
    if name == 'random_walk_clip_gate':
        assert {'clipped', 'refused'} <= paths   # the clip and the screens were taken


def test_fused_kernel_leaves_other_states_to_the_reference():
    for cfg in (EstimatorConfig(filter_type='particle', model='constant_velocity'),
                CONFIGS['random_walk']):
        f = ParticleSourceEstimator(FIELD, replace(cfg, pf_kernel='fused'), seed=1)
        assert f._fused == (cfg.model == 'random_walk')


def _next_normals(est: ParticleSourceEstimator) -> NormalDraws:
    """Return normal draws that repeat the estimator's next ones (its generator's state)."""
    rng = np.random.default_rng()
    rng.bit_generator.state = est._rng.bit_generator.state
    return NormalDraws(rng, est.config.pf_normals)


def _owed_draws(est: ParticleSourceEstimator, shape) -> np.ndarray:
    """Return the standard normals the estimator draws next (its state kept)."""
    return _next_normals(est).draw(shape)


@pytest.mark.parametrize('normals', NORMALS)
@pytest.mark.parametrize('kernel', ['reference', 'fused'])
def test_random_walk_noise_every_k_is_the_closed_form(kernel, normals):
    q, k, dts = 0.01, 5, (0.1, 0.05, 0.2, 0.1, 0.15)
    cfg = EstimatorConfig(filter_type='particle', process_noise=q, pf_noise_every=k,
                          pf_kernel=kernel, pf_normals=normals)
    est = ParticleSourceEstimator(FIELD, cfg, seed=3)
    for _ in range(2):
        before = est._x.copy()
        for dt in dts[:-1]:
            est.predict(dt)
            assert np.array_equal(est._x, before)   # no draw before the k-th predict
        owed = np.zeros((2, est._count))
        _next_normals(est).add_scaled(owed, math.sqrt(q * sum(dts)))
        est.predict(dts[-1])
        step = est._x - before
        _close(step, owed, 'the owed noise')
    est.predict(0.0)   # no time, nothing owed
    assert est._owed == 0


@pytest.mark.parametrize('normals', NORMALS)
def test_constant_velocity_noise_every_k_is_the_closed_form(normals):
    q, k, dt = 0.02, 4, 0.1
    cfg = EstimatorConfig(filter_type='particle', model='constant_velocity', process_noise=q,
                          pf_noise_every=k, pf_normals=normals)
    est = ParticleSourceEstimator(FIELD, cfg, seed=5)
    before = est._x.copy()
    for _ in range(k - 1):
        est.predict(dt)
    moved = before.copy()
    moved[:2] += (k - 1) * dt * before[2:4]
    _close(est._x, moved, 'the moves alone')
    first = _owed_draws(est, (est._count, 2))
    est.predict(dt)
    t = k * dt
    chol = np.linalg.cholesky(np.array([[q * t ** 3 / 3.0, q * t ** 2 / 2.0],
                                        [q * t ** 2 / 2.0, q * t]]))
    moved[:2] += dt * before[2:4]
    noise_x = first @ chol.T
    _close(est._x[0] - moved[0], noise_x[:, 0], 'x noise: Q(T) after the moves')
    _close(est._x[2] - moved[2], noise_x[:, 1], 'vx noise')


def test_owed_noise_has_the_variance_of_every_predict():
    """Statistics: k predicts owed in one draw spread the cloud by q T, as k draws do."""
    q, n = 0.01, 20000
    spread = {}
    for k in (1, 10):
        cfg = EstimatorConfig(filter_type='particle', process_noise=q, pf_particles=n,
                              pf_noise_every=k)
        est = ParticleSourceEstimator(FIELD, cfg, seed=9)
        before = est._x.copy()
        for _ in range(10):
            est.predict(0.1)
        spread[k] = np.var(est._x - before, axis=1)
    for k, v in spread.items():
        # 20,000 samples: the sample variance's sd is 1 % of q T = 0.01
        assert np.all(np.abs(v / 0.01 - 1.0) < 0.05), (k, v)


@pytest.mark.parametrize('name, value', [('estimator.pf_noise_every', 0),
                                         ('estimator.pf_noise_every', 2.5),
                                         ('estimator.pf_kernel', 'numba'),
                                         ('estimator.pf_normals', 'inverse_cdf')])
def test_bad_values_are_refused_with_one_line(name, value):
    with pytest.raises(core_params.ParamError) as err:
        core_params.resolve({name: value})
    message = str(err.value)
    assert name in message and '\n' not in message


def test_config_refuses_bad_values():
    with pytest.raises(ValueError, match='pf_noise_every'):
        EstimatorConfig(pf_noise_every=0)
    with pytest.raises(ValueError, match='pf_noise_every'):
        EstimatorConfig(pf_noise_every=True)
    with pytest.raises(ValueError, match='pf_kernel'):
        EstimatorConfig(pf_kernel='compiled')
    with pytest.raises(ValueError, match='pf_normals'):
        EstimatorConfig(pf_normals='polar')


def test_a_seeded_closed_loop_with_the_fast_step_converges():
    values = core_params.read_params_file('config/paper_stationary.yaml')
    values.update({'estimator.filter': 'particle', 'estimator.pf_kernel': 'fused',
                   'estimator.pf_noise_every': 10})
    sc = scenario_from(core_params.resolve(values, strict=False))
    assert sc.estimator.pf_kernel == 'fused' and sc.estimator.pf_noise_every == 10
    r = closed_loop.run(sc, seed=4, duration=200.0)
    assert r['terminal_error_m'] < 1.0
    assert r['final_distance_m'] < 3.0
