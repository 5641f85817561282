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
or stops moving.

``bank_mixing``: ``none`` - the filters never exchange states; ``imm`` - interacting
multiple models (Blom and Bar-Shalom): before each predict, every Kalman member restarts
from the moment-matched mixture of all members weighted by ``mu_{i|j} = p_ij mu_i / c_j``
(``p_ij`` the Markov switch over the step, ``c_j = sum_i p_ij mu_i``).  The states are
compared in the constant-velocity layout ``[sx, sy, vx, vy, field parameters]``: a
stationary or random-walk member has velocity zero with zero covariance, and takes the
mixture's ``[sx, sy, field parameters]`` back.  Why: without mixing, a model that has lost
keeps its own estimate, and its floored weight drags the mixture.  On the paper's straight
source the stationary member stayed near where the source started while the source moved
on; at weight 0.01 it pulled the mixture mean about 0.5 m behind the source and added tens
of m^2 to ``tr(P)`` (the spread of the members' means), which widened the
information-seeking blend for the rest of the run.  Particle members are not mixed (there
is no Gaussian to mix); their probabilities still switch.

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
    w = np.asarray(weights, dtype=float)
    m = np.asarray(means, dtype=float)
    mean = w @ m
    d = m - mean
    cov = np.tensordot(w, np.asarray(covs, dtype=float), axes=1) + (d.T * w) @ d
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
        # IMM mixing needs a Gaussian per member: Kalman filters only.
        self._particle = c.filter_type == 'particle'
        self._mixing = c.bank_mixing == 'imm' and not self._particle
        self.members = []
        for i, mc in enumerate(member_configs):
            if c.filter_type == 'particle':
                mc = replace(mc, pf_seed=(c.pf_seed + 7919 * i) % (2 ** 31))
                self.members.append(ParticleSourceEstimator(field, mc, seed))
            else:
                self.members.append(SourceEstimator(field, mc))
        self._full_n = 4 + len(self.members[0]._pidx)
        self._keep = [self._layout(m) for m in self.members]
        self._keep_ix = [np.ix_(k, k) for k in self._keep]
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
        self.speed_resets = 0
        self._refresh()

    # -- steps ---------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Propagate every member ``dt`` seconds (IMM: mix them first)."""
        if self._mixing and dt > 0.0:
            self._mix(self._pending_dt + dt)
        else:
            self._pending_dt += dt
        for m in self.members:
            m.predict(dt)
        self._refresh()

    def _leave(self, dt: float) -> float:
        """Probability of leaving a model over ``dt`` (spread evenly over the others)."""
        n = len(self.members)
        return min(self.config.bank_switch_rate * dt, (n - 1.0) / n)

    def _transition(self, dt: float) -> np.ndarray:
        """Markov switch matrix over ``dt``: ``T[i, j]`` = P(model i -> model j)."""
        n = len(self.members)
        leave = self._leave(dt)
        t = np.full((n, n), leave / (n - 1))
        np.fill_diagonal(t, 1.0 - leave)
        return t

    def _switch(self) -> None:
        """Markov switch over the time since the last switch, then the floor."""
        dt, self._pending_dt = self._pending_dt, 0.0
        p = self.probabilities
        n = len(p)
        leave = self._leave(dt)
        if leave > 0.0:   # = _transition(dt).T @ p, in the arithmetic of before
            p = p * (1.0 - leave) + (1.0 - p) * leave / (n - 1)
        self.probabilities = self._floored(p)

    def _mix(self, dt: float) -> None:
        """IMM mixing over ``dt``: each member restarts from its mixed prior; switch."""
        self._pending_dt = 0.0
        t = self._transition(dt)
        mu = self.probabilities
        c = t.T @ mu
        weights = t * mu[:, None] / c[None, :]   # weights[i, j] = mu_{i|j}
        n = self._full_n
        means = np.zeros((len(self.members), n))
        covs = np.zeros((len(self.members), n, n))
        for i, member in enumerate(self.members):   # into the layout; no velocity = 0, certain
            means[i, self._keep[i]] = member.state_mean()
            covs[i][self._keep_ix[i]] = member.covariance
        mixed_means = weights.T @ means
        for j, member in enumerate(self.members):
            w = weights[:, j]
            d = means - mixed_means[j]
            cov = (w[:, None, None] * covs).sum(axis=0) + (d.T * w) @ d
            member.set_state(mixed_means[j, self._keep[j]], cov[self._keep_ix[j]])
        self.probabilities = self._floored(c)

    def _layout(self, member) -> np.ndarray:
        """Return where a member's state sits in ``[sx, sy, vx, vy, parameters]``."""
        n_params = len(member._pidx)
        if member._motion_n == 4:
            return np.arange(4 + n_params)
        return np.array([0, 1] + list(range(4, 4 + n_params)))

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
        self._limit_speed()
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

    def _limit_speed(self) -> None:
        """
        ``bank_max_speed``: a Kalman member's velocity beyond it is reset (zero, prior sd).

        While the agent closes in, a source farther than estimated reads like one moving
        away (range, amplitude and the velocity along the line of sight are confounded):
        the constant-velocity member's speed can grow without bound and, winning, take the
        estimate with it (IMM mixing hands it to every member).  A source faster than the
        agent's loops can follow is not one to track, so such a velocity is a runaway.
        """
        limit = self.config.bank_max_speed
        if limit <= 0.0 or self._particle:
            return
        for member in self.members:
            if member._motion_n != 4:
                continue
            mean = member.state_mean()
            if math.hypot(mean[2], mean[3]) <= limit:
                continue
            cov = member.covariance
            mean[2:4] = 0.0
            cov[2:4, :] = 0.0
            cov[:, 2:4] = 0.0
            cov[2, 2] = cov[3, 3] = self.config.initial_velocity_variance
            member.set_state(mean, cov)
            self.speed_resets += 1

    def _refresh(self) -> None:
        """Mark the mixture's moments stale: :meth:`_moments` recomputes them when asked."""
        self._stale = True

    def _moments(self) -> None:
        """Recompute the mixture's position, state and velocity moments if stale."""
        if not self._stale:
            return
        self._stale = False
        w = self.probabilities
        reduced = [self._reduced(m) for m in self.members]
        self._state_mean, self._state_cov = _mixture(
            w, [r[0] for r in reduced], [r[1] for r in reduced])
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
        self._moments()
        return self._state_mean[:2].copy()

    def position_xy(self) -> tuple:
        """Return the mixture position as a plain ``(x, y)`` tuple."""
        self._moments()
        return (float(self._state_mean[0]), float(self._state_mean[1]))

    @property
    def position_covariance(self) -> np.ndarray:
        """Mixture covariance of the position (m^2)."""
        self._moments()
        return self._state_cov[:2, :2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Mixture covariance of ``[sx, sy, field parameters]``."""
        self._moments()
        return self._state_cov.copy()

    def state_mean(self) -> np.ndarray:
        """Mixture mean of ``[sx, sy, field parameters]``."""
        self._moments()
        return self._state_mean.copy()

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the mixture's position block (m^2)."""
        self._moments()
        return float(self._state_cov[0, 0] + self._state_cov[1, 1])

    def velocity(self) -> np.ndarray:
        """Return the mixture mean of the source speed vector (m/s); stationary counts zero."""
        self._moments()
        return self._vel.copy()

    def velocity_covariance(self) -> np.ndarray:
        """Mixture velocity covariance ((m/s)^2)."""
        self._moments()
        return self._vel_cov.copy()

    def field_estimate(self) -> FieldEstimate:
        """Mixture of the members' field parameters."""
        index = {name: 2 + k for k, name in enumerate(self.members[0]._pidx)}
        self._moments()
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
