"""EKF on the source position, built on ``filterpy.kalman.ExtendedKalmanFilter``.

Two process models, selected by ``model``:

- ``random_walk`` (the paper's preset): state ``[sx, sy]``, ``F = I``,
  ``Q = q dt I`` with ``q`` in m^2/s.
- ``constant_velocity``: state ``[sx, sy, vx, vy]``, white-noise acceleration of
  spectral density ``q`` (m^2/s^3); follows a moving source without lag.

filterpy's update is the Joseph form; the covariance is re-symmetrised after every step.
"""

from dataclasses import dataclass
import math

from filterpy.kalman import ExtendedKalmanFilter
import numpy as np

from srcseek_ros.core.field import GaussianField

MODELS = ('random_walk', 'constant_velocity')


@dataclass(frozen=True)
class EkfConfig:
    """Estimator settings (every one is a parameter in ``config/``)."""

    model: str = 'random_walk'
    initial_estimate: tuple = (15.0, 15.0)
    initial_variance: float = 30.0
    initial_velocity_variance: float = 0.04
    process_noise: float = 0.01
    max_step_m: float = 0.0
    gate_sigma: float = 0.0

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f'ekf model must be one of {MODELS}, got {self.model!r}')
        if not (len(self.initial_estimate) == 2
                and all(math.isfinite(v) for v in self.initial_estimate)):
            raise ValueError(f'ekf initial_estimate must be two finite numbers, '
                             f'got {self.initial_estimate!r}')
        for name in ('initial_variance', 'initial_velocity_variance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'ekf {name} must be finite and > 0, got {value}')
        for name in ('process_noise', 'max_step_m', 'gate_sigma'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'ekf {name} must be finite and >= 0, got {value}')


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one measurement update."""

    accepted: bool
    innovation: float
    nis: float
    clipped: bool = False


class SourceEstimator:
    """EKF of the source position from scalar field measurements at known agent positions."""

    def __init__(self, field: GaussianField, config: EkfConfig = EkfConfig()):
        self.field = field
        self.config = config
        n = 2 if config.model == 'random_walk' else 4
        self._n = n
        self._kf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
        self._kf.R = np.array([[field.noise_variance]])
        self._r = field.noise_variance
        self._cache_dt = None
        self.reset()

    def reset(self) -> None:
        """Return to the prior."""
        c = self.config
        x = np.zeros((self._n, 1))
        x[0, 0], x[1, 0] = c.initial_estimate
        p = np.eye(self._n) * c.initial_variance
        if self._n == 4:
            p[2, 2] = p[3, 3] = c.initial_velocity_variance
        self._kf.x = x
        self._kf.P = p
        self.updates = 0
        self.rejected = 0

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Estimated source position (m)."""
        return self._kf.x[:2, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        """Estimated source velocity (m/s); zero for the random-walk model."""
        if self._n == 2:
            return np.zeros(2)
        return self._kf.x[2:, 0].copy()

    @property
    def position_covariance(self) -> np.ndarray:
        """2x2 covariance of the position estimate (m^2)."""
        return self._kf.P[:2, :2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Full state covariance."""
        return self._kf.P.copy()

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the position block (m^2), the quantity in the paper's lambda."""
        p = self._kf.P
        return float(p[0, 0] + p[1, 1])

    # -- steps ---------------------------------------------------------------------------
    def _set_dt(self, dt: float) -> None:
        if dt == self._cache_dt:
            return
        q = self.config.process_noise
        if self._n == 2:
            self._kf.F = np.eye(2)
            self._kf.Q = np.eye(2) * (q * dt)
        else:
            f = np.eye(4)
            f[0, 2] = f[1, 3] = dt
            self._kf.F = f
            q11 = q * dt ** 3 / 3.0
            q12 = q * dt ** 2 / 2.0
            q22 = q * dt
            self._kf.Q = np.array([[q11, 0, q12, 0], [0, q11, 0, q12],
                                   [q12, 0, q22, 0], [0, q12, 0, q22]])
        self._cache_dt = dt

    def predict(self, dt: float) -> None:
        """Propagate the estimate ``dt`` seconds with the process model."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f'predict dt must be finite and >= 0, got {dt}')
        if dt == 0.0:
            return
        self._set_dt(dt)
        self._kf.predict()
        self._symmetrize()

    def _hjacobian(self, x, agent):
        h = self.field.jacobian_s(agent, (x[0, 0], x[1, 0]))
        if self._n == 2:
            return h
        return np.hstack([h, np.zeros((1, 2))])

    def _hx(self, x, agent):
        return np.array([[self.field.expected_measurement(agent, (x[0, 0], x[1, 0]))]])

    def update(self, z: float, agent_xy) -> UpdateResult:
        """Fuse measurement ``z`` taken at agent position ``agent_xy``."""
        if not math.isfinite(z):
            raise ValueError(f'measurement must be finite, got {z}')
        agent = (float(agent_xy[0]), float(agent_xy[1]))
        if not all(math.isfinite(v) for v in agent):
            raise ValueError(f'agent position must be finite, got {agent_xy!r}')
        kf = self._kf
        h = self._hjacobian(kf.x, agent)
        innovation = z - self._hx(kf.x, agent)[0, 0]
        s = float((h @ kf.P @ h.T)[0, 0]) + self._r
        nis = innovation * innovation / s
        gate = self.config.gate_sigma
        if gate > 0.0 and nis > gate * gate:
            self.rejected += 1
            return UpdateResult(False, innovation, nis)
        prior = kf.x.copy()
        kf.update(np.array([[z]]), self._hjacobian, self._hx, args=(agent,), hx_args=(agent,))
        clipped = False
        step = self.config.max_step_m
        if step > 0.0:
            delta = kf.x - prior
            norm = math.hypot(delta[0, 0], delta[1, 0])
            if norm > step:
                kf.x = prior + delta * (step / norm)
                clipped = True
        self._symmetrize()
        self.updates += 1
        return UpdateResult(True, innovation, nis, clipped)

    def _symmetrize(self) -> None:
        p = self._kf.P
        self._kf.P = 0.5 * (p + p.T)
