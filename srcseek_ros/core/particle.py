"""
Particle filter on the source position: the Bayes posterior without a Gaussian shape.

Far from the source one scalar sample constrains only the distance to it, so the
posterior is a curved ridge; the EKF and UKF squeeze it into an ellipse and become
overconfident (docs/BENCHMARKS.md, parts 2 and 5).  Here ``pf_particles`` samples of the
state carry it as it is.  Predict moves every particle by the process model and draws its
noise (random walk ``q dt I``; constant velocity, the white-acceleration ``Q``; estimated
field parameters, their own random walk); update
weights each particle by the Gaussian likelihood of the measurement; when the effective
sample size drops below half, the cloud is resampled systematically (the algorithm of
``filterpy.monte_carlo.systematic_resample``, vectorised and drawing its offset from the
filter's own generator: filterpy's draws from numpy's global one, which would make seeded
runs irreproducible) and the particles are roughened (jitter of ``ROUGHENING`` N^(-1/6)
times the cloud's spread per axis) against sample impoverishment.  The estimate and
covariance are the weighted mean and covariance of the cloud, so guidance and the
``estimate`` topic are unchanged.

Seeded: ``EstimatorConfig.pf_seed`` (with the run's seed, if given) fixes every draw.
"""

import math
from typing import Optional

import numpy as np

from srcseek_ros.core.ekf import accepted, EstimatorConfig, SourceFilterBase, UpdateResult
from srcseek_ros.core.field import GaussianField

ROUGHENING = 0.2
# The reductions behind ndarray.min / max / sum, called directly (the methods add a Python
# wrapper per call; the result is the same).
_min = np.minimum.reduce
_max = np.maximum.reduce
_sum = np.add.reduce
RESAMPLE_BELOW = 0.5  # of the particle count, effective sample size


def systematic_indexes(weights: np.ndarray, offset: float) -> np.ndarray:
    """Indexes of a systematic resample of ``weights`` (sum 1) with ``offset`` in [0, 1)."""
    n = len(weights)
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # no position may fall past the end through rounding
    return np.searchsorted(cumulative, (offset + np.arange(n)) / n, side='right')


class ParticleSourceEstimator(SourceFilterBase):
    """Bootstrap particle filter with the same interface as the Kalman SourceEstimator."""

    def __init__(self, field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                 seed: Optional[int] = None):
        if config.model == 'bank':
            raise ValueError('ParticleSourceEstimator is one motion model, not a bank; build '
                             'estimators with srcseek_ros.core.estimators.make_estimator')
        super().__init__(field, config)
        self._n = self._motion_n + len(self._pidx)
        self._count = config.pf_particles
        # With a run seed, its own stream (pf_seed, seed): never the measurement noise's.
        self._rng = np.random.default_rng(
            config.pf_seed if seed is None else np.random.SeedSequence([config.pf_seed, seed]))
        self._q_dt = None
        self._q_chol = None
        self.resamples = 0
        self.reset()

    def reset(self) -> None:
        """Draw a fresh cloud from the prior."""
        c = self.config
        sd = np.full(self._n, math.sqrt(c.initial_variance))
        if self._motion_n == 4:
            sd[2:4] = math.sqrt(c.initial_velocity_variance)
        mean = np.zeros(self._n)
        mean[:2] = c.initial_estimate
        m = self._motion_n
        sd[m:] = self._p_sd
        mean[m:] = self._p_mean
        draws = self._rng.standard_normal((self._count, self._n))
        self._x = np.ascontiguousarray((mean + draws * sd).T)
        self._w = np.full(self._count, 1.0 / self._count)
        # Work buffers, one of each shape: the same arithmetic as fresh arrays, no allocation.
        self._buf = np.empty(self._count)
        self._buf2 = np.empty(self._count)
        self._noise = np.empty((self._count, 2))
        self._dev = np.empty((self._n, self._count))
        self._wdev = np.empty((self._n, self._count))
        self._changed()
        self._reset_counters()

    def _changed(self) -> None:
        """Mark the mean and covariance stale: the cloud or its weights changed."""
        self._stale = True
        self._mean_stale = True

    def _moments(self) -> None:
        """Weighted mean and covariance of the cloud, computed once per change of it."""
        if not self._stale:
            return
        mean = self._m
        x = self._x
        d = self._dev
        if d.strides != x.strides:
            # The buffers take the cloud's memory order (a resample leaves it in Fortran
            # order), as the fresh arrays of ``x - mean`` did: BLAS sums the product below
            # in an order that depends on it, and seeded runs must not move a bit.
            d = self._dev = np.empty_like(x)
            self._wdev = np.empty_like(x)
        # x - mean row by row: the same differences as the broadcast over a column, whose
        # strided loop costs more than the n row calls on 2,000 particles
        for i, row in enumerate(x):
            np.subtract(row, mean[i], out=d[i])
        p = np.multiply(d, self._w, out=self._wdev) @ d.T
        self._cov = 0.5 * (p + p.T)
        self._stale = False

    @property
    def _m(self) -> np.ndarray:
        """
        Return the weighted mean (recomputed if the cloud changed).

        Apart from the covariance: the step clip and the position need only the mean, so a
        step that asks for nothing else does not pay for the covariance.
        """
        if self._mean_stale:
            self._mean = self._x @ self._w
            self._mean_stale = False
        return self._mean

    @property
    def _c(self) -> np.ndarray:
        """Return the weighted covariance (recomputed if the cloud changed)."""
        self._moments()
        return self._cov

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Weighted mean of the particles' source positions (m)."""
        return self._m[:2].copy()

    def position_xy(self) -> tuple:
        """Return the estimated source position as a plain ``(x, y)`` tuple."""
        m = self._m
        return (float(m[0]), float(m[1]))

    def state_mean(self) -> np.ndarray:
        """Weighted mean of the whole state."""
        return self._m.copy()

    @property
    def position_covariance(self) -> np.ndarray:
        """Weighted 2x2 covariance of the particles' positions (m^2)."""
        return self._c[:2, :2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Weighted covariance of the whole state."""
        return self._c.copy()

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the position block (m^2)."""
        c = self._c
        return float(c[0, 0] + c[1, 1])

    @property
    def effective_sample_size(self) -> float:
        """``1 / sum w^2``: how many particles the weights amount to."""
        return float(1.0 / np.dot(self._w, self._w))

    # -- steps ---------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Move the particles ``dt`` seconds and draw the process noise."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f'predict dt must be finite and >= 0, got {dt}')
        q = self.config.process_noise
        if self._augmented and dt > 0.0:
            m = self._motion_n
            self._x[m:] += (self._rng.standard_normal((self._count, self._n - m))
                            * np.sqrt(self._p_q * dt)).T
        if dt == 0.0 or (q == 0.0 and self._motion_n == 2):
            if self._augmented and dt > 0.0:
                self._changed()
            return
        if self._motion_n == 2:
            # standard_normal((count, 2)) into a buffer: the same draws in the same order
            noise = self._rng.standard_normal(out=self._noise)
            noise *= math.sqrt(q * dt)
            self._x[:2] += noise.T
        else:
            self._x[:2] += dt * self._x[2:4]
            if q > 0.0:
                if self._q_dt != dt:
                    q11, q12, q22 = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
                    block = np.array([[q11, q12], [q12, q22]])
                    self._q_chol = np.linalg.cholesky(block)
                    self._q_dt = dt
                # x and vx (and y and vy) share one 2x2 noise block each.
                for axis in (0, 1):
                    draw = self._rng.standard_normal((self._count, 2)) @ self._q_chol.T
                    self._x[axis] += draw[:, 0]
                    self._x[axis + 2] += draw[:, 1]
        self._changed()

    def update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Weight the particles by measurement ``z`` at ``agent_xy``; ``variance`` sets R once."""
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
            # A exp(-|a - x|^2 / (2 sigma^2)) per particle, in place in two work buffers
            # (-d2 / c and d2 / -c are the same number: negation is exact)
            h = np.subtract(ax, self._x[0], out=self._buf)
            np.square(h, out=h)
            dy = np.subtract(ay, self._x[1], out=self._buf2)
            np.square(dy, out=dy)
            h += dy
            h /= -2.0 * self._sigma2
            np.exp(h, out=h)
            h *= self.field.amplitude
            value = float(self._w @ h)
            np.subtract(h, value, out=dy)
            np.square(dy, out=dy)
            spread = float(self._w @ dy)
        innovation, nis, refused = self._screen(z, value, spread + r, background)
        if refused is not None:
            return refused
        step = self.config.max_step_m
        prior_mean = self._m[:2].copy() if step > 0.0 else None
        # log w - (z - mu_v - h)^2 / (2 R), shifted to a maximum of 0, exponentiated, summed
        # to 1 (in place: the same operations as the expression, without its temporaries;
        # (q / 2) / R is q / (2 R) exactly, halving is exact)
        # (the floor clamps only where a weight is below it: maximum(w, floor) is w itself
        # otherwise, and the minimum is the cheaper pass)
        log_w = self._w
        if _min(log_w) < 1e-300:
            np.maximum(log_w, 1e-300, out=log_w)
        np.log(log_w, out=log_w)
        sq = np.subtract(z - self._bias, h, out=self._buf2 if h is self._buf else None)
        np.square(sq, out=sq)
        sq /= 2.0 * r
        log_w -= sq
        log_w -= _max(log_w)
        np.exp(log_w, out=log_w)
        log_w /= _sum(log_w)
        self._w = log_w
        self._changed()
        if self.effective_sample_size < RESAMPLE_BELOW * self._count:
            self._resample()
        clipped = False
        if step > 0.0:
            delta = self._m[:2] - prior_mean
            norm = math.hypot(delta[0], delta[1])
            if norm > step:
                self._x[:2] -= (delta * (1.0 - step / norm))[:, None]
                self._changed()
                clipped = True
        if self._augmented:
            self._reset_implausible()
        self.updates += 1
        return accepted(innovation, nis, clipped, spread + r)

    def _reset_implausible(self) -> None:
        """Redraw a field parameter whose cloud mean left its plausible range from its prior."""
        bad = self._implausible_parameters(self._m)
        if not bad:
            return
        for name in bad:
            i = self._pidx[name]
            k = i - self._motion_n
            self._x[i] = self._p_mean[k] + self._rng.standard_normal(self._count) \
                * self._p_sd[k]
        self._changed()

    def _resample(self) -> None:
        sd = np.sqrt(np.maximum(np.diag(self._c), 1e-18))
        self._x = self._x[:, systematic_indexes(self._w, float(self._rng.random()))]
        self._w = np.full(self._count, 1.0 / self._count)
        jitter = ROUGHENING * self._count ** (-1.0 / 6.0)
        self._x += (self._rng.standard_normal((self._count, self._n)) * (sd * jitter)).T
        self._changed()
        self.resamples += 1
