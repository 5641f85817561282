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

Two settings of the step (docs/BENCHMARKS.md part 3a, session 9): ``pf_kernel`` ``fused``
(the default) computes the position-only filter (field known) in fewer numpy passes - the
same draws, the reference arithmetic's results to rounding - and ``reference`` is the
arithmetic of before; ``pf_noise_every`` k > 1 draws the process noise of k predicts at the
k-th, in one draw of their summed variance (fewer draws; the cloud does not spread between).
Its normals (``pf_normals``, :mod:`srcseek_ros.core.normals`): ``box_muller`` (the default)
from two uniforms a pair, about twice as fast as numpy's ziggurat, ``ziggurat`` the draws of
before (session 22).
"""

import math
from typing import Optional

import numpy as np

from srcseek_ros.core.coordinated_turn import turn_coefficients, turned
from srcseek_ros.core.ekf import accepted, EstimatorConfig, SourceFilterBase, UpdateResult
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.normals import NormalDraws

ROUGHENING = 0.2
# The reductions behind ndarray.min / max / sum, called directly (the methods add a Python
# wrapper per call; the result is the same).
_min = np.minimum.reduce
_max = np.maximum.reduce
_sum = np.add.reduce
RESAMPLE_BELOW = 0.5  # of the particle count, effective sample size
# Fused kernel: below this sum of the weights times the unshifted likelihood, the
# likelihood is shifted to a maximum of 1 and the products taken again.
TINY_TOTAL = 1e-200


def systematic_indexes(weights: np.ndarray, offset: float) -> np.ndarray:
    """Indexes of a systematic resample of ``weights`` (sum 1) with ``offset`` in [0, 1)."""
    n = len(weights)
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # no position may fall past the end through rounding
    return np.searchsorted(cumulative, (offset + np.arange(n)) / n, side='right')


class ParticleSourceEstimator(SourceFilterBase):
    """Bootstrap particle filter with the same interface as the Kalman SourceEstimator."""

    def __init__(self, field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                 seed: Optional[int] = None, turn_rate: float = 0.0):
        if config.model == 'bank':
            raise ValueError('ParticleSourceEstimator is one motion model, not a bank; build '
                             'estimators with srcseek_ros.core.estimators.make_estimator')
        super().__init__(field, config, turn_rate)
        self._n = self._motion_n + len(self._pidx)
        self._count = config.pf_particles
        # With a run seed, its own stream (pf_seed, seed): never the measurement noise's.
        self._rng = np.random.default_rng(
            config.pf_seed if seed is None else np.random.SeedSequence([config.pf_seed, seed]))
        self._normals = NormalDraws(self._rng, config.pf_normals)
        self._q_dt = None
        self._q_chol = None
        self.resamples = 0
        # The fused arithmetic where the state is the position alone (else the reference).
        self._fused = (config.pf_kernel == 'fused' and self._motion_n == 2
                       and not self._augmented)
        self._noise_every = config.pf_noise_every
        self.reset()

    def reset(self) -> None:
        """Draw a fresh cloud from the prior."""
        self._draw_prior(self.config.initial_estimate, self._p_mean)
        # Work buffers, one of each shape: the same arithmetic as fresh arrays, no allocation.
        self._buf = np.empty(self._count)
        self._buf2 = np.empty(self._count)
        self._dev = np.empty((self._n, self._count))
        self._wdev = np.empty((self._n, self._count))
        # Process noise owed since the last draw (pf_noise_every): its seconds and predicts.
        self._owed_dt = 0.0
        self._owed = 0
        if self._fused:
            self._buf3 = np.empty(self._count)
            # Rows x, y, x^2, x y, y^2, 1 of the cloud centred at ``_centre`` (the mean when
            # built): the exponent of the field and the position moments are each one
            # product of it with a vector.
            self._powers = np.empty((6, self._count))
            self._powers[5] = 1.0
            self._centre = (0.0, 0.0)
        self._changed()
        self._reset_counters()

    def recentre(self, xy, level: Optional[float] = None,
                 floor: Optional[float] = None) -> None:
        """:meth:`SourceFilterBase.recentre`: a fresh cloud at ``xy``, from the readings."""
        self._draw_prior(xy, self._restart_means(level, floor))
        self._owed_dt = 0.0
        self._owed = 0
        self._changed()

    def _draw_prior(self, centre, means: np.ndarray) -> None:
        """Draw the cloud from the prior at ``centre``, the parameters at ``means``."""
        c = self.config
        sd = np.full(self._n, math.sqrt(c.initial_variance))
        if self._motion_n == 4:
            sd[2:4] = math.sqrt(c.initial_velocity_variance)
        mean = np.zeros(self._n)
        mean[:2] = float(centre[0]), float(centre[1])
        m = self._motion_n
        sd[m:] = self._p_sd
        mean[m:] = means
        draws = self._normals.draw((self._count, self._n))
        self._x = np.ascontiguousarray((mean + draws * sd).T)
        self._w = np.full(self._count, 1.0 / self._count)

    def _changed(self, cloud: bool = True) -> None:
        """Mark the mean and covariance stale: the cloud (or, ``cloud`` False, the weights)."""
        self._stale = True
        self._mean_stale = True
        if cloud:
            self._powers_stale = True

    def _build_powers(self) -> None:
        """Fill the fused kernel's rows of powers of the cloud, centred at its mean."""
        x = self._x
        c0, c1 = self._centre = (float(x[0] @ self._w), float(x[1] @ self._w))
        s = self._powers
        np.subtract(x[0], c0, out=s[0])
        np.subtract(x[1], c1, out=s[1])
        np.multiply(s[0], s[0], out=s[2])
        np.multiply(s[0], s[1], out=s[3])
        np.multiply(s[1], s[1], out=s[4])
        self._powers_stale = False

    def _fused_moments(self) -> None:
        """Weighted mean and covariance of the position from one product (fused kernel)."""
        if self._powers_stale:
            self._build_powers()
        m0, m1, s00, s01, s11, total = (self._powers @ self._w).tolist()
        m0 /= total
        m1 /= total
        c0, c1 = self._centre
        self._mean = np.array([c0 + m0, c1 + m1])
        # (uncentred moments about the centre: rounding of eps |x - c|^2, so a cloud
        # collapsed to nanometres may come out a hair below 0 on the diagonal)
        c01 = s01 / total - m0 * m1
        self._cov = np.array([[max(s00 / total - m0 * m0, 0.0), c01],
                              [c01, max(s11 / total - m1 * m1, 0.0)]])
        self._mean_stale = self._stale = False

    def _moments(self) -> None:
        """Weighted mean and covariance of the cloud, computed once per change of it."""
        if not self._stale:
            return
        if self._fused:
            self._fused_moments()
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
        if self._mean_stale and self._fused:
            self._fused_moments()
        elif self._mean_stale:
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
        if dt == 0.0:
            return
        if self._drift is not None:   # the random walk's known drift (the paper's f)
            self._x[0] += self._drift[0] * dt
            self._x[1] += self._drift[1] * dt
            self._changed()
        if self._noise_every > 1:
            # The motion every predict; the noise of the owed seconds every pf_noise_every
            # predicts, in one draw: each noise model is the integral of white noise over
            # the interval (random walks: q T; constant velocity: Q(T) after the moves of
            # its parts), so the cloud after a draw is distributed as with one per predict.
            if self._motion_n == 4:
                self._move(dt)
                self._changed()
            self._owed_dt += dt
            self._owed += 1
            if self._owed < self._noise_every:
                return
            dt, self._owed_dt, self._owed = self._owed_dt, 0.0, 0
        elif self._motion_n == 4:
            self._move(dt)
        self._draw_noise(dt)

    def _move(self, dt: float) -> None:
        """Constant velocity over ``dt`` (a turning member: the coordinated turn)."""
        x = self._x
        if self.turn_rate == 0.0:
            x[:2] += dt * x[2:4]
            return
        dx, dy, x[2], x[3] = turned(x[2], x[3], turn_coefficients(self.turn_rate, dt))
        x[0] += dx
        x[1] += dy

    def _draw_noise(self, dt: float) -> None:
        """Add the process noise of ``dt`` seconds (> 0) to every particle."""
        q = self.config.process_noise
        if self._augmented:
            m = self._motion_n
            self._x[m:] += (self._normals.draw((self._count, self._n - m))
                            * np.sqrt(self._p_q * dt)).T
        if q == 0.0:
            if self._augmented or self._motion_n == 4:
                self._changed()
            return
        if self._motion_n == 2:
            self._normals.add_scaled(self._x[:2], math.sqrt(q * dt))
        else:
            if self._q_dt != dt:
                q11, q12, q22 = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
                block = np.array([[q11, q12], [q12, q22]])
                self._q_chol = np.linalg.cholesky(block)
                self._q_dt = dt
            # x and vx (and y and vy) share one 2x2 noise block each.
            for axis in (0, 1):
                draw = self._normals.draw((self._count, 2)) @ self._q_chol.T
                self._x[axis] += draw[:, 0]
                self._x[axis + 2] += draw[:, 1]
        self._changed()

    def _update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Weight the particles by measurement ``z`` at ``agent_xy``; ``variance`` sets R once."""
        ax, ay = self._inputs(z, agent_xy, variance)
        r = self._r if variance is None else float(variance)
        background = 0.0
        if self._fused:
            return self._fused_update(z, ax, ay, r)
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
        prior_mean = self._m[:2].copy() if self.config.max_step_m > 0.0 else None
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
        return self._after_weights(prior_mean, innovation, nis, spread + r)

    def _after_weights(self, prior_mean: Optional[np.ndarray], innovation: float,
                       nis: float, variance: float) -> UpdateResult:
        """Resample if the weights are degenerate, clip the step, count the update."""
        if self.effective_sample_size < RESAMPLE_BELOW * self._count:
            self._resample()
        clipped = False
        if prior_mean is not None:
            step = self.config.max_step_m
            delta = self._m[:2] - prior_mean
            norm = math.hypot(delta[0], delta[1])
            if norm > step:
                self._x[:2] -= (delta * (1.0 - step / norm))[:, None]
                self._changed()
                clipped = True
        if self._augmented:
            self._reset_implausible()
        self.updates += 1
        return accepted(innovation, nis, clipped, variance)

    def _fused_update(self, z: float, ax: float, ay: float, r: float) -> UpdateResult:
        """
        :meth:`update` for the position-only state in the fused kernel's arithmetic.

        The field's exponent ``-|a - x|^2 / (2 sigma^2)`` is one product of the powers of
        the cloud (centred at ``c``: ``|a - x|^2 = |a'|^2 - 2 a'.x' + |x'|^2``) with a
        vector; the weights are multiplied by the likelihood shifted to a maximum of 1 (no
        log and exp of the whole weight vector; the log-domain expression only if every
        product underflows).
        """
        if self._powers_stale:
            self._build_powers()
        c0, c1 = self._centre
        a0 = ax - c0
        a1 = ay - c1
        inv = 1.0 / self._sigma2
        g = np.dot(np.array([a0 * inv, a1 * inv, -0.5 * inv, 0.0, -0.5 * inv,
                             -0.5 * inv * (a0 * a0 + a1 * a1)]), self._powers, out=self._buf)
        np.exp(g, out=g)
        amp = self.field.amplitude
        w = self._w
        # the predicted measurement's mean and spread, E[g^2] - E[g]^2 (g in (0, 1]: its
        # rounding, 1e-16 A^2, is nothing beside R)
        wg = np.multiply(w, g, out=self._buf2)
        mean_g = float(_sum(wg))
        value = amp * mean_g
        spread = amp * amp * max(float(wg @ g) - mean_g * mean_g, 0.0)
        innovation, nis, refused = self._screen(z, value, spread + r, 0.0)
        if refused is not None:
            return refused
        prior_mean = self._m[:2].copy() if self.config.max_step_m > 0.0 else None
        # The likelihood exp(-(z - mu_v - A g)^2 / (2 R)) = exp(-(A^2 / (2 R)) (g - z' / A)^2)
        # times the weights; shifted to a maximum of 1 only when their sum is below
        # TINY_TOTAL (a measurement far from every particle), and then, if every product
        # still underflows, the reference's log-domain weights.
        e = np.subtract(g, (z - self._bias) / amp, out=self._buf2)
        np.square(e, out=e)
        e *= -0.5 * amp * amp / r
        new = np.multiply(w, np.exp(e, out=self._buf3), out=self._buf)
        total = _sum(new)
        if not total > TINY_TOTAL:
            e -= _max(e)
            new = np.multiply(w, np.exp(e, out=self._buf3), out=self._buf)
            total = _sum(new)
            if not total > 0.0:
                np.log(np.maximum(w, 1e-300, out=new), out=new)
                new += e
                new -= _max(new)
                np.exp(new, out=new)
                total = _sum(new)
        new *= 1.0 / total
        self._buf, self._w = w, new
        self._changed(cloud=False)
        return self._after_weights(prior_mean, innovation, nis, spread + r)

    def _reset_implausible(self) -> None:
        """Redraw a field parameter whose cloud mean left its plausible range from its prior."""
        bad = self._implausible_parameters(self._m)
        if not bad:
            return
        for name in bad:
            i = self._pidx[name]
            k = i - self._motion_n
            self._x[i] = self._p_mean[k] + self._normals.draw(self._count) * self._p_sd[k]
        self._changed()

    def _resample(self) -> None:
        if self._fused:
            # the roughening's spread centred (the fused moments round by eps |x - c|^2,
            # which a cloud collapsed by a sharp measurement would carry into the jitter)
            d = np.subtract(self._x, self._m[:, None], out=self._dev)
            np.square(d, out=d)
            sd = np.sqrt(np.maximum(d @ self._w, 1e-18))
        else:
            sd = np.sqrt(np.maximum(np.diag(self._c), 1e-18))
        idx = systematic_indexes(self._w, float(self._rng.random()))
        # (take: the same particles as the fancy index, faster, in C order, which only
        # the reference kernel's moments would notice)
        self._x = np.take(self._x, idx, axis=1) if self._fused else self._x[:, idx]
        self._w = np.full(self._count, 1.0 / self._count)
        jitter = ROUGHENING * self._count ** (-1.0 / 6.0)
        self._x += (self._normals.draw((self._count, self._n)) * (sd * jitter)).T
        self._changed()
        self.resamples += 1
