"""
A bank of motion models for a source that may or may not move (``estimator.model: bank``).

Three filters of the configured type (EKF, UKF or particle filter) run side by side over
the same measurements, each with the same field-parameter state:

- ``stationary``: random walk with the tiny ``bank_stationary_noise`` (m^2/s), a source
  that stands still (a little noise keeps the filter from freezing on an early fix);
- ``random_walk``: random walk with ``process_noise`` (m^2/s), the paper's model;
- ``constant_velocity``: white acceleration ``bank_cv_noise`` (m^2/s^3).

Each measurement reweights the models by their predictive likelihood
``N(z; z_hat_i, S_i)`` (NIS capped at ``NIS_CAP`` so one outlier cannot decide), after a
Markov switch of rate ``bank_switch_rate`` (1/s) spread evenly over the other models; no
probability falls below ``bank_floor``, so a model can come back when the source starts
or stops moving.  The filters do not exchange states (no IMM mixing: the state sizes
differ and the particle filter has no Gaussian to mix).

Outputs are the mixture's: position mean and covariance (moment-matched, the spread of
the members' means included), velocity (stationary and random walk contribute zero with
zero covariance), field parameters, and :meth:`stationary_probability` = the stationary
model's weight.
"""

from dataclasses import replace
import math
from typing import List, Optional

import numpy as np

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator, UpdateResult
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import estimate_from_state, FieldEstimate, PARAMETERS
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.signal_monitor import Observability

MEMBERS = ('stationary', 'random_walk', 'constant_velocity')
NIS_CAP = 25.0


def _mixture(weights: np.ndarray, means: List[np.ndarray], covs: List[np.ndarray]) -> tuple:
    """Moment-matched mean and covariance of a Gaussian mixture."""
    mean = sum(w * m for w, m in zip(weights, means))
    cov = sum(w * (c + np.outer(m - mean, m - mean)) for w, m, c in zip(weights, means, covs))
    return mean, 0.5 * (cov + cov.T)


class MotionModelBank:
    """Stationary / random-walk / constant-velocity filters weighted by their likelihoods."""

    def __init__(self, field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                 seed: Optional[int] = None):
        """Build the three member filters of ``config.filter_type``."""
        if config.model != 'bank':
            raise ValueError(f'MotionModelBank needs model bank, got {config.model!r}')
        self.field = field
        self.config = config
        c = config
        member_configs = (
            replace(c, model='random_walk', process_noise=c.bank_stationary_noise),
            replace(c, model='random_walk'),
            replace(c, model='constant_velocity', process_noise=c.bank_cv_noise),
        )
        self.members = []
        for i, mc in enumerate(member_configs):
            if c.filter_type == 'particle':
                mc = replace(mc, pf_seed=(c.pf_seed + 7919 * i) % (2 ** 31))
                self.members.append(ParticleSourceEstimator(field, mc, seed))
            else:
                self.members.append(SourceEstimator(field, mc))
        self.reset()

    def reset(self) -> None:
        """Every member back to its prior, equal model probabilities."""
        for m in self.members:
            m.reset()
        self.probabilities = np.full(len(self.members), 1.0 / len(self.members))
        self._pending_dt = 0.0
        self.updates = 0
        self.rejected = 0
        self.skipped_weak = 0
        self._refresh()

    # -- steps ---------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Propagate every member ``dt`` seconds."""
        for m in self.members:
            m.predict(dt)
        self._pending_dt += dt
        self._refresh()

    def _switch(self) -> None:
        """Markov switch over the time since the last update, then the floor."""
        dt, self._pending_dt = self._pending_dt, 0.0
        p = self.probabilities
        n = len(p)
        leave = min(self.config.bank_switch_rate * dt, (n - 1.0) / n)
        if leave > 0.0:
            p = p * (1.0 - leave) + (1.0 - p) * leave / (n - 1)
        self.probabilities = self._floored(p)

    def _floored(self, p: np.ndarray) -> np.ndarray:
        p = p / p.sum()
        floor = self.config.bank_floor
        if floor > 0.0 and p.min() < floor:
            # lift the low ones to the floor, take it from the others in proportion
            low = p < floor
            rest = 1.0 - floor * low.sum()
            p = np.where(low, floor, p * rest / p[~low].sum())
        return p

    def update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Fuse ``z`` in every member and reweight the models by their likelihoods."""
        self._switch()
        top = int(np.argmax(self.probabilities))
        results = [m.update(z, agent_xy, variance) for m in self.members]
        loglik = np.array([-0.5 * (min(r.nis, NIS_CAP) + math.log(2.0 * math.pi * r.variance))
                           if math.isfinite(r.variance) and r.variance > 0.0 else 0.0
                           for r in results])
        w = self.probabilities * np.exp(loglik - loglik.max())
        if np.isfinite(w).all() and w.sum() > 0.0:
            self.probabilities = self._floored(w)
        self._refresh()
        result = results[top]
        if result.accepted:
            self.updates += 1
        elif result.uninformative:
            self.skipped_weak += 1
        else:
            self.rejected += 1
        return result

    def _refresh(self) -> None:
        """Recompute the mixture's position and state moments."""
        w = self.probabilities
        self._state_mean, self._state_cov = _mixture(
            w, [self._reduced(m)[0] for m in self.members],
            [self._reduced(m)[1] for m in self.members])
        vel = [m.velocity() for m in self.members]
        vcov = [m.velocity_covariance() for m in self.members]
        self._vel, self._vel_cov = _mixture(w, vel, vcov)

    @staticmethod
    def _reduced(member) -> tuple:
        """Return a member's ``[sx, sy, field parameters]`` mean and covariance."""
        mean = member.state_mean()
        cov = member.covariance
        keep = [0, 1] + list(range(member._motion_n, len(mean)))
        return mean[keep], cov[np.ix_(keep, keep)]

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Return the mixture mean of where the source is (m)."""
        return self._state_mean[:2].copy()

    def position_xy(self) -> tuple:
        """Return the mixture position as a plain ``(x, y)`` tuple."""
        return (float(self._state_mean[0]), float(self._state_mean[1]))

    @property
    def position_covariance(self) -> np.ndarray:
        """Mixture covariance of the position (m^2)."""
        return self._state_cov[:2, :2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Mixture covariance of ``[sx, sy, field parameters]``."""
        return self._state_cov.copy()

    def state_mean(self) -> np.ndarray:
        """Mixture mean of ``[sx, sy, field parameters]``."""
        return self._state_mean.copy()

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the mixture's position block (m^2)."""
        return float(self._state_cov[0, 0] + self._state_cov[1, 1])

    def velocity(self) -> np.ndarray:
        """Return the mixture mean of the source speed vector (m/s); stationary counts zero."""
        return self._vel.copy()

    def velocity_covariance(self) -> np.ndarray:
        """Mixture velocity covariance ((m/s)^2)."""
        return self._vel_cov.copy()

    def field_estimate(self) -> FieldEstimate:
        """Mixture of the members' field parameters."""
        index = {name: 2 + k for k, name in enumerate(self.members[0]._pidx)}
        return estimate_from_state(self.field, index, self._state_mean, self._state_cov)

    def stationary_probability(self) -> float:
        """Weight of the stationary model."""
        return float(self.probabilities[0])

    def model_probabilities(self) -> dict:
        """Weight of each model by name."""
        return {name: float(p) for name, p in zip(MEMBERS, self.probabilities)}

    def signal_state(self) -> str:
        """Return the signal state (the members see the same readings): the top one's."""
        return self._top().signal_state()

    def observability(self) -> Observability:
        """Return the top member's signal counts."""
        return self._top().observability()

    def _top(self):
        return self.members[int(np.argmax(self.probabilities))]

    @property
    def parameter_resets(self) -> dict:
        """Field-parameter resets, summed over the members."""
        return {name: sum(m.parameter_resets[name] for m in self.members)
                for name in PARAMETERS}

    @property
    def resamples(self) -> int:
        """Particle filter: resamples summed over the members."""
        return sum(getattr(m, 'resamples', 0) for m in self.members)

    @property
    def effective_sample_size(self) -> float:
        """Particle filter: the smallest member's effective sample size."""
        return min(m.effective_sample_size for m in self.members)
