"""
The particle filter's buffered steps equal the plain numpy expressions they replaced.

Issue 12 item 1: in-place predict / update / moments, on the same particles and draws.
The reference below is the filter as it was (main 7415ec5), written as fresh-array numpy
expressions: same seeds, same draws in the same order, so the two clouds stay together
(to rounding at worst: the reference's one-line expressions round like main's in-place
ones) over hundreds of steps with resampling, the step clip, the gate and estimated field
parameters.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.ekf import EstimatorConfig, UpdateResult
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.particle import ParticleSourceEstimator, RESAMPLE_BELOW

FIELD = GaussianField(12.0, 14.0, 0.01)
REL = 1e-11


class ReferenceParticleFilter(ParticleSourceEstimator):
    """The same filter with main's expressions: fresh arrays, mean and covariance together."""

    def _moments(self) -> None:
        if not self._stale:
            return
        self._mean = self._x @ self._w
        d = self._x - self._mean[:, None]
        p = (d * self._w) @ d.T
        self._cov = 0.5 * (p + p.T)
        self._stale = False

    @property
    def _m(self) -> np.ndarray:
        self._moments()
        return self._mean

    def predict(self, dt: float) -> None:
        q = self.config.process_noise
        if self._augmented and dt > 0.0:
            m = self._motion_n
            self._x[m:] += (self._rng.standard_normal((self._count, self._n - m))
                            * np.sqrt(self._p_q * dt)).T
        if dt == 0.0 or (q == 0.0 and self._motion_n == 2):
            if self._augmented and dt > 0.0:
                self._stale = True
            return
        if self._motion_n == 2:
            self._x[:2] += (self._rng.standard_normal((self._count, 2)) * math.sqrt(q * dt)).T
        else:
            self._x[:2] += dt * self._x[2:4]
            if q > 0.0:
                q11, q12, q22 = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
                chol = np.linalg.cholesky(np.array([[q11, q12], [q12, q22]]))
                for axis in (0, 1):
                    draw = self._rng.standard_normal((self._count, 2)) @ chol.T
                    self._x[axis] += draw[:, 0]
                    self._x[axis + 2] += draw[:, 1]
        self._stale = True

    def update(self, z: float, agent_xy, variance=None) -> UpdateResult:
        ax, ay = self._inputs(z, agent_xy, variance)
        r = self._r if variance is None else float(variance)
        background = 0.0
        if self._augmented:
            g, b = self._field_rows(ax, ay, self._x.T)
            h = g + b
            if self._ib is not None:
                background = float(self._w @ b)
            total = float(self._w @ h)
            value = total - background
            spread = float(self._w @ (h - total) ** 2)
        else:
            h = self.field.amplitude * np.exp(-((ax - self._x[0]) ** 2 + (ay - self._x[1]) ** 2)
                                              / (2.0 * self._sigma2))
            value = float(self._w @ h)
            spread = float(self._w @ (h - value) ** 2)
        innovation, nis, refused = self._screen(z, value, spread + r, background)
        if refused is not None:
            return refused
        step = self.config.max_step_m
        prior_mean = self._m[:2].copy() if step > 0.0 else None
        log_w = np.log(np.maximum(self._w, 1e-300)) - 0.5 * (z - self._bias - h) ** 2 / r
        w = np.exp(log_w - log_w.max())
        self._w = w / w.sum()
        self._stale = True
        if self.effective_sample_size < RESAMPLE_BELOW * self._count:
            self._resample()
        clipped = False
        if step > 0.0:
            delta = self._m[:2] - prior_mean
            norm = math.hypot(delta[0], delta[1])
            if norm > step:
                self._x[:2] -= (delta * (1.0 - step / norm))[:, None]
                self._stale = True
                clipped = True
        if self._augmented:
            self._reset_implausible()
        self.updates += 1
        return UpdateResult(True, innovation, nis, clipped, variance=spread + r)


def _close(a, b, what, rel: float = REL, floor: float = 0.0):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b)))
    assert err <= rel * scale + floor, f'{what}: differs by {err:.3g} (scale {scale:.3g})'


def assert_same_step(fast, ref, a: UpdateResult, b: UpdateResult, k: int, rel: float = REL,
                     moment_floor: float = 0.0) -> None:
    """Assert two filters' update results, clouds, weights and moments agree after step k."""
    assert (a.accepted, a.clipped, a.uninformative) == (b.accepted, b.clipped, b.uninformative)
    _close([a.innovation, a.nis, a.variance], [b.innovation, b.nis, b.variance], 'result', rel)
    _close(fast._x, ref._x, f'particles at step {k}', rel)
    _close(fast._w, ref._w, f'weights at step {k}', rel)
    _close(fast.state_mean(), ref.state_mean(), 'mean', rel)
    _close(fast.covariance, ref.covariance, 'covariance', rel, moment_floor)
    _close(fast.trace_position_covariance(), ref.trace_position_covariance(), 'tr P', rel,
           moment_floor)


ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 0.5, 1e-4),
                             ParameterPrior('estimated', 14.0, 0.3, 1e-4),
                             ParameterPrior('estimated', 0.0, 0.5, 1e-4))
# The reference kernel (estimator.pf_kernel: reference, the filter as it was; the default,
# fused, is compared with it in test_core_particle_fused.py) on numpy's ziggurat normals, the
# draws the plain expressions below make.
CONFIGS = {name: replace(cfg, pf_kernel='reference', pf_normals='ziggurat') for name, cfg in {
    'random_walk': EstimatorConfig(filter_type='particle'),
    'random_walk_clip_gate': EstimatorConfig(filter_type='particle', max_step_m=0.05,
                                             gate_sigma=3.0, weak_signal_sigma=2.0),
    'constant_velocity': EstimatorConfig(filter_type='particle', model='constant_velocity',
                                         max_step_m=0.2),
    'estimated_field': EstimatorConfig(filter_type='particle', field_model=ESTIMATED),
    'no_process_noise': EstimatorConfig(filter_type='particle', process_noise=0.0,
                                        pf_particles=500),
}.items()}


def run_side_by_side(fast, ref, far: bool = False, rel: float = REL,
                     moment_floor: float = 0.0) -> set:
    """
    Feed both filters 300 seeded steps on a loop, comparing them after each; return the paths.

    Outliers now and then, a zero dt, a one-off measurement variance; ``far`` adds a
    measurement far from every particle every 61 steps.
    """
    rng = np.random.default_rng(11)
    paths = set()
    for k in range(300):
        xy = (10.0 + 9.0 * math.cos(0.04 * k), 12.0 + 9.0 * math.sin(0.04 * k))
        z = FIELD.measure(xy, (23.0, 23.0), float(rng.standard_normal()))
        if k % 37 == 5:
            z += 3.0   # an outlier now and then: the gate and a sharp reweighting
        if far and k % 61 == 30:
            z += 40.0  # far from every particle: every likelihood below 1e-300 of the best
        dt = 0.0 if k % 50 == 3 else 0.1
        if k:
            fast.predict(dt)
            ref.predict(dt)
        variance = 0.05 if k % 23 == 0 else None
        a = fast.update(z, xy, variance)
        b = ref.update(z, xy, variance)
        assert_same_step(fast, ref, a, b, k, rel, moment_floor)
        _close(fast.position_xy(), ref.position_xy(), 'position', rel)
        paths.add('clipped' if a.clipped else 'refused' if not a.accepted else 'accepted')
    return paths


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_buffered_filter_equals_the_plain_expressions(name):
    cfg = CONFIGS[name]
    fast = ParticleSourceEstimator(FIELD, cfg, seed=7)
    ref = ReferenceParticleFilter(FIELD, cfg, seed=7)
    paths = run_side_by_side(fast, ref)
    assert fast.resamples == ref.resamples > 0
    assert fast.updates == ref.updates
    assert fast.parameter_resets == ref.parameter_resets
    if name == 'random_walk_clip_gate':
        assert {'clipped', 'refused'} <= paths   # the clip and the screens were taken


def test_the_reference_is_main_s_filter_on_a_seeded_run():
    """Guard of the oracle itself: a seeded feed ends where main's filter ended."""
    ref = ReferenceParticleFilter(FIELD, replace(CONFIGS['random_walk'], pf_particles=300),
                                  seed=2)
    fast = ParticleSourceEstimator(FIELD, replace(CONFIGS['random_walk'], pf_particles=300),
                                   seed=2)
    rng = np.random.default_rng(0)
    for k in range(120):
        xy = (10.0 + 8.0 * math.cos(0.05 * k), 10.0 + 8.0 * math.sin(0.05 * k))
        if k:
            ref.predict(0.1)
            fast.predict(0.1)
        z = FIELD.sample(xy, (23.0, 23.0), rng)
        ref.update(z, xy)
        fast.update(z, xy)
    _close(fast.position, ref.position, 'final position')
    assert ref.resamples == fast.resamples > 0
