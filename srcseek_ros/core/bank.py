"""
A bank of motion models for a source that may or may not move (``estimator.model: bank``).

Three filters of the configured type (EKF, UKF or particle filter) run side by side over
the same measurements, each with the same field-parameter state:

- ``stationary``: random walk with the tiny ``bank_stationary_noise`` (m^2/s), a source
  that stands still (a little noise keeps the filter from freezing on an early fix);
- ``random_walk``: random walk with ``process_noise`` (m^2/s), the paper's model;
- ``constant_velocity``: white acceleration ``bank_cv_noise`` (m^2/s^3);
- ``manoeuvre`` (only with ``bank_manoeuvre_noise`` > 0): a second constant-velocity
  filter with that larger white acceleration (m^2/s^3), the classic IMM "CV-quiet /
  CV-manoeuvre" pair: a source that turns (the circle) is followed by the member whose
  velocity may change quickly, while a straight or still one keeps the quiet ones.  It
  shares the constant-velocity layout, so mixing is unchanged.  Two options keep it from
  holding the weight once the readings stop telling the models apart (near the peak the
  likelihoods are alike and the weights stay wherever the approach left them):
  ``bank_manoeuvre_switch_rate`` (1/s, 0 = off) is its own, larger rate of leaving (an
  asymmetric Markov switch, the classic short-lived manoeuvre mode: with alike readings
  its weight decays to about ``bank_switch_rate / 3 / bank_manoeuvre_switch_rate``), and
  ``bank_manoeuvre_cap`` (1 = off) the most weight it may have, the excess returned to the
  others in proportion.
- ``turn_left`` and ``turn_right`` (only with ``bank_turn_rate`` omega > 0): two more
  constant-velocity filters (``bank_cv_noise``) whose velocity turns at +omega and -omega
  (the coordinated turn of known rate; ``F`` stays linear).  A source on a curve is
  followed without the lag a straight-line model carries into every turn (the
  constant-velocity member trailed the paper's circle 1.5-2 m in a field twice as wide as
  believed, docs/BENCHMARKS.md part 6, Session 16); IMM mixing of the three
  constant-velocity models spans the turn rates between.  Same layout, so mixing is
  unchanged.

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
model's weight.  With ``bank_output_min_weight`` > 0 the moments are those of the members
with at least that weight (the most probable always), renormalised; the weights and the
mixing stay as above.

Arithmetic.  With EKF members on the ``fast`` backend (the default) the mixing, the
mixture's moments and the probabilities run in plain floats on the members' own lists
(:class:`~srcseek_ros.core.scalar_ekf.ScalarEKF`): the states are 5-7 numbers, and numpy's
per-call cost on 3x7 and 7x7 arrays was most of the bank's step.  Every other member type
(``backend: filterpy``, the UKF, particles) runs the numpy arithmetic of before, which is
also the reference: test/test_core_bank_fastpath.py runs both side by side on the same
members (1e-9 relative).
"""

from dataclasses import replace
import math
from typing import List, Optional

import numpy as np

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator, UpdateResult
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import estimate_from_state, FieldEstimate
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.position_check import position_check_for, PositionResets
from srcseek_ros.core.signal_monitor import Observability

NIS_CAP = 25.0


def _mixture(weights: np.ndarray, means: List[np.ndarray], covs: List[np.ndarray]) -> tuple:
    """Moment-matched mean and covariance of a Gaussian mixture."""
    w = np.asarray(weights, dtype=float)
    m = np.asarray(means, dtype=float)
    mean = w @ m
    d = m - mean
    cov = np.tensordot(w, np.asarray(covs, dtype=float), axes=1) + (d.T * w) @ d
    return mean, 0.5 * (cov + cov.T)


class MotionModelBank(PositionResets):
    """Stationary / random-walk / constant-velocity (/ manoeuvre, turns) filters, weighted."""

    # False: the numpy arithmetic for every member type (the reference the tests compare to)
    _float_arithmetic = True

    def __init__(self, field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                 seed: Optional[int] = None):
        """Build the members (three to six, in the module docstring's order) of the filter type."""
        if config.model != 'bank':
            raise ValueError(f'MotionModelBank needs model bank, got {config.model!r}')
        self.field = field
        self.config = config
        # the bank checks its mixture's position (position_reset_sigmas), not each member
        self._position_check = position_check_for(field, config)
        c = replace(config, position_reset_sigmas=0.0)
        cv = replace(c, model='constant_velocity', process_noise=c.bank_cv_noise)
        # (name, config, turn rate) of each member
        members = [('stationary', replace(c, model='random_walk',
                                          process_noise=c.bank_stationary_noise), 0.0),
                   ('random_walk', replace(c, model='random_walk'), 0.0),
                   ('constant_velocity', cv, 0.0)]
        if c.bank_manoeuvre_noise > 0.0:
            members.append(('manoeuvre', replace(cv, process_noise=c.bank_manoeuvre_noise),
                            0.0))
        if c.bank_turn_rate > 0.0:
            members += [('turn_left', cv, c.bank_turn_rate),
                        ('turn_right', cv, -c.bank_turn_rate)]
        self.names = tuple(name for name, _, _ in members)
        # the manoeuvre member's index (its own switch rate out and cap), or None
        self._im = self.names.index('manoeuvre') if 'manoeuvre' in self.names else None
        # IMM mixing needs a Gaussian per member: Kalman filters only.
        self._particle = c.filter_type == 'particle'
        self._mixing = c.bank_mixing == 'imm' and not self._particle
        self.members = []
        for i, (_, mc, turn) in enumerate(members):
            if c.filter_type == 'particle':
                mc = replace(mc, pf_seed=(c.pf_seed + 7919 * i) % (2 ** 31))
                self.members.append(ParticleSourceEstimator(field, mc, seed, turn_rate=turn))
            else:
                self.members.append(SourceEstimator(field, mc, turn_rate=turn))
        self._full_n = 4 + len(self.members[0]._pidx)
        self._keep = [self._layout(m) for m in self.members]
        self._keep_ix = [np.ix_(k, k) for k in self._keep]
        # Plain floats when every member is a float EKF (ScalarEKF holds its state).
        self._plain = self._float_arithmetic \
            and all(getattr(m, '_fast', False) for m in self.members)
        self._t_cache = (None, None, None)   # (dt, T, T as lists) of the last IMM mixing
        # the manoeuvre member leaves at its own rate (bank_manoeuvre_switch_rate)
        self._asymmetric = self._im is not None and c.bank_manoeuvre_switch_rate > 0.0
        self._field_index = {name: 2 + k for k, name in enumerate(self.members[0]._pidx)}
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
        self.position_resets = 0
        self._density: Optional[tuple] = None   # the last reading's, for last_log_likelihood
        if self._position_check is not None:
            self._position_check.clear()
        self._refresh()

    def recentre(self, xy, level: Optional[float] = None,
                 floor: Optional[float] = None) -> None:
        """Every member :meth:`~SourceEstimator.recentre`'d, equal probabilities (counts kept)."""
        for m in self.members:
            m.recentre(xy, level, floor)
        self.probabilities = np.full(len(self.members), 1.0 / len(self.members))
        self._pending_dt = 0.0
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

    def _leave(self, dt: float, rate: Optional[float] = None) -> float:
        """Probability of leaving a model over ``dt`` (spread evenly over the others)."""
        n = len(self.members)
        rate = self.config.bank_switch_rate if rate is None else rate
        return min(rate * dt, (n - 1.0) / n)

    def _transition(self, dt: float) -> np.ndarray:
        """Markov switch matrix over ``dt``: ``T[i, j]`` = P(model i -> model j)."""
        n = len(self.members)
        leave = self._leave(dt)
        t = np.full((n, n), leave / (n - 1))
        np.fill_diagonal(t, 1.0 - leave)
        if self._asymmetric:   # the manoeuvre member's row: its own rate out
            out = self._leave(dt, self.config.bank_manoeuvre_switch_rate)
            im = self._im
            t[im, :] = out / (n - 1)
            t[im, im] = 1.0 - out
        return t

    def _switched(self, p: np.ndarray, dt: float) -> np.ndarray:
        """Return the probabilities ``p`` after the Markov switch over ``dt`` (unfloored)."""
        if self._asymmetric:
            return self._transition(dt).T @ p
        n = len(p)
        leave = self._leave(dt)
        if leave > 0.0:   # = _transition(dt).T @ p, in the arithmetic of before
            p = p * (1.0 - leave) + (1.0 - p) * leave / (n - 1)
        return p

    def _switch(self) -> None:
        """Markov switch over the time since the last switch, then the floor."""
        dt, self._pending_dt = self._pending_dt, 0.0
        self.probabilities = self._floored(self._switched(self.probabilities, dt))

    def _mix(self, dt: float) -> None:
        """IMM mixing over ``dt``: each member restarts from its mixed prior; switch."""
        if self._plain:
            self._mix_plain(dt)
        else:
            self._mix_arrays(dt)

    def _layout_lists(self, full: bool) -> tuple:
        """
        Every member's mean and covariance as lists in one layout: ``(xs, ps)``.

        ``full``: ``[sx, sy, vx, vy, parameters]``, a member without a velocity has zeros
        there (zero velocity, certain), as in :meth:`_mix_arrays`; otherwise ``[sx, sy,
        parameters]`` (a velocity left out), as :meth:`_reduced`.
        """
        xs, ps = [], []
        for m in self.members:
            x, p = m._f.x, m._f.p
            if (m._motion_n == 4) == full:
                xs.append(x)
                ps.append(p)
            elif full:
                zeros = [0.0, 0.0]
                xs.append(x[:2] + zeros + x[2:])
                rows = [r[:2] + zeros + r[2:] for r in p]
                blank = [0.0] * len(rows[0])
                ps.append(rows[:2] + [blank, blank] + rows[2:])
            else:
                xs.append(x[:2] + x[4:])
                ps.append([r[:2] + r[4:] for r in p[:2] + p[4:]])
        return xs, ps

    @staticmethod
    def _mixture_plain(xs: list, ps: list, w: list) -> tuple:
        """
        :func:`_mixture` of three members (means and covariances in one layout), in floats.

        Mean ``sum_i w_i x_i``; covariance ``sum_i w_i P_i + sum_i (w_i d_i) d_i^T`` with
        ``d_i = x_i - mean``, computed on its upper triangle and mirrored.
        """
        w0, w1, w2 = w
        x0, x1, x2 = xs
        mean = [w0 * a + w1 * b + w2 * c for a, b, c in zip(x0, x1, x2)]
        d0 = [a - m for a, m in zip(x0, mean)]
        d1 = [a - m for a, m in zip(x1, mean)]
        d2 = [a - m for a, m in zip(x2, mean)]
        cov = []
        for i, (r0, r1, r2) in enumerate(zip(*ps)):
            e0, e1, e2 = d0[i] * w0, d1[i] * w1, d2[i] * w2
            # the upper triangle (columns i on), the lower one mirrored from the rows above
            cov.append([row[i] for row in cov]
                       + [(w0 * a + w1 * b + w2 * c) + (e0 * f0 + e1 * f1 + e2 * f2)
                          for a, b, c, f0, f1, f2
                          in zip(r0[i:], r1[i:], r2[i:], d0[i:], d1[i:], d2[i:])])
        return mean, cov

    @staticmethod
    def _mixture_plain_n(xs: list, ps: list, w: list) -> tuple:
        """:meth:`_mixture_plain` for any number of members (the four of a manoeuvre bank)."""
        mean = [sum(wi * xi[k] for wi, xi in zip(w, xs)) for k in range(len(xs[0]))]
        ds = [[a - m for a, m in zip(x, mean)] for x in xs]
        es = [[wi * v for v in d] for wi, d in zip(w, ds)]
        cov = []
        for i in range(len(mean)):
            cov.append([row[i] for row in cov]
                       + [sum(wi * p[i][j] for wi, p in zip(w, ps))
                          + sum(e[i] * d[j] for e, d in zip(es, ds))
                          for j in range(i, len(mean))])
        return mean, cov

    def _mix_plain(self, dt: float) -> None:
        """:meth:`_mix_arrays` in plain floats on the members' ScalarEKF lists."""
        self._pending_dt = 0.0
        mu = self.probabilities.tolist()
        # c = T^T mu by the same numpy product as _mix_arrays: the model probabilities
        # take the same bits, so models tied at the start stay tied alike (the top one's
        # update result is the bank's)
        if self._t_cache[0] != dt:
            t = self._transition(dt)
            self._t_cache = (dt, t, t.tolist())
        c = (self._t_cache[1].T @ self.probabilities).tolist()
        t = self._t_cache[2]   # (the floats of 1 - leave and leave / (n - 1))
        layouts = {False: self._layout_lists(False), True: self._layout_lists(True)}
        mixture = self._mixture_plain if len(mu) == 3 else self._mixture_plain_n
        mixed = []
        for j, m in enumerate(self.members):
            cj = c[j]
            w = [t[i][j] * mu_i / cj for i, mu_i in enumerate(mu)]
            mixed.append(mixture(*layouts[m._motion_n == 4], w))
        for m, (mean, cov) in zip(self.members, mixed):
            if not math.isfinite(sum(mean) + sum(map(sum, cov))):
                n = len(mean)
                raise ValueError(f'state must be {n} finite values with a {n}x{n} '
                                 'finite covariance')
            m._f.x = mean
            m._f.p = cov
        self.probabilities = np.array(self._floored_list(c))

    def _mix_arrays(self, dt: float) -> None:
        """IMM mixing in numpy (any Kalman member; the reference of :meth:`_mix_plain`)."""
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

    def _floored_list(self, p: list) -> list:
        """:meth:`_floored` of a list of floats, as a list."""
        total = 0.0
        for v in p:
            total += v
        p = [v / total for v in p]
        floor = self.config.bank_floor
        if floor > 0.0 and min(p) < floor:
            low = [v < floor for v in p]
            rest = 1.0 - floor * sum(low)
            high = 0.0
            for v, is_low in zip(p, low):
                if not is_low:
                    high += v
            p = [floor if is_low else v * rest / high for v, is_low in zip(p, low)]
        cap, im = self.config.bank_manoeuvre_cap, self._im
        if im is not None and p[im] > cap:   # the excess back to the others in proportion
            scale = (1.0 - cap) / (1.0 - p[im])
            p = [cap if i == im else v * scale for i, v in enumerate(p)]
        return p

    def _floored(self, p: np.ndarray) -> np.ndarray:
        p = p / p.sum()
        floor = self.config.bank_floor
        if floor > 0.0 and p.min() < floor:
            # lift the low ones to the floor, take it from the others in proportion
            low = p < floor
            rest = 1.0 - floor * low.sum()
            p = np.where(low, floor, p * rest / p[~low].sum())
        cap, im = self.config.bank_manoeuvre_cap, self._im
        if im is not None and p[im] > cap:   # the excess back to the others in proportion
            p = p * ((1.0 - cap) / (1.0 - p[im]))
            p[im] = cap
        return p

    def _update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Fuse ``z`` in every member and reweight the models by their likelihoods."""
        if self._plain:
            results, top = self._update_plain(z, agent_xy, variance)
        else:
            self._switch()
            top = int(np.argmax(self.probabilities))
            results = [m._update(z, agent_xy, variance) for m in self.members]
            self._limit_speed()
            loglik = np.array([-0.5 * (min(r.nis, NIS_CAP)
                                       + math.log(2.0 * math.pi * r.variance))
                               if math.isfinite(r.variance) and r.variance > 0.0 else 0.0
                               for r in results])
            w = self.probabilities * np.exp(loglik - loglik.max())
            self._density = (loglik.max(), w.sum(), results)
            if np.isfinite(w).all() and w.sum() > 0.0:
                self.probabilities = self._floored(w)
        self._refresh()
        result = results[top]
        if result.accepted:
            self.updates += 1
        else:
            self._density = None   # nothing fused: no density to compare
            if result.uninformative:
                self.skipped_weak += 1
            else:
                self.rejected += 1
        return result

    def _update_plain(self, z: float, agent_xy, variance: Optional[float]) -> tuple:
        """Update the members and reweight the models in floats; return (results, top)."""
        dt, self._pending_dt = self._pending_dt, 0.0
        p = self.probabilities.tolist()
        n = len(p)
        if self._asymmetric:   # (numpy's product, as :meth:`_switch`)
            p = self._switched(self.probabilities, dt).tolist()
        else:
            leave = self._leave(dt)
            if leave > 0.0:
                p = [v * (1.0 - leave) + (1.0 - v) * leave / (n - 1) for v in p]
        p = self._floored_list(p)
        self.probabilities = np.array(p)   # (switched, as :meth:`_switch` leaves them)
        top = max(range(n), key=p.__getitem__)
        results = [m._update(z, agent_xy, variance) for m in self.members]
        limit = self.config.bank_max_speed
        if limit > 0.0:
            for member in self.members:
                x = member._f.x
                if member._motion_n == 4 and math.hypot(x[2], x[3]) > limit:
                    self._limit_speed()   # (rare) the reset, as in every backend
                    break
        loglik = [-0.5 * (min(r.nis, NIS_CAP) + math.log(2.0 * math.pi * r.variance))
                  if math.isfinite(r.variance) and r.variance > 0.0 else 0.0
                  for r in results]
        # numpy's exp (SIMD: not always math.exp's last bit), as in the numpy arithmetic
        w = [v * e for v, e in zip(p, np.exp(np.array(loglik) - max(loglik)).tolist())]
        self._density = (max(loglik), sum(w), results)
        if all(math.isfinite(v) for v in w) and sum(w) > 0.0:
            self.probabilities = np.array(self._floored_list(w))
        return results, top

    @property
    def last_log_likelihood(self) -> Optional[float]:
        """
        Return the log of the mixture's predictive density of the last fused reading.

        ``sum_i p_i N(z; z_hat_i, S_i)`` over the members (the switched prior weights, each
        NIS capped as in the reweighting), from the reweighting's own sum, worked out only
        when asked (the update keeps its pieces); None where nothing was fused or a member
        gave no density.  :mod:`.shape_selection` compares two banks by it.
        """
        if self._density is None:
            return None
        top_loglik, weight, results = self._density
        weight = float(weight)
        if not (weight > 0.0 and math.isfinite(weight) and all(
                math.isfinite(r.variance) and r.variance > 0.0 for r in results)):
            return None
        return float(top_loglik) + math.log(weight)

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
        """
        Recompute the mixture's position, state and velocity moments if stale.

        They are kept as lists of floats (``_mean``, ``_cov``, ``_vel``, ``_vel_cov``); the
        accessors hand out fresh arrays.
        """
        if not self._stale:
            return
        self._stale = False
        if self._plain:
            self._moments_plain()
            return
        w = self._output_weights()
        reduced = [self._reduced(m) for m in self.members]
        mean, cov = _mixture(w, [r[0] for r in reduced], [r[1] for r in reduced])
        vel = [m.velocity() for m in self.members]
        vcov = [m.velocity_covariance() for m in self.members]
        vel, vel_cov = _mixture(w, vel, vcov)
        self._mean, self._cov = mean.tolist(), cov.tolist()
        self._vel, self._vel_cov = vel.tolist(), vel_cov.tolist()

    def _moments_plain(self) -> None:
        """Compute the moments of :meth:`_moments` in floats on the members' lists."""
        w = self._output_weights().tolist()
        mixture = self._mixture_plain if len(w) == 3 else self._mixture_plain_n
        self._mean, self._cov = mixture(*self._layout_lists(False), w)
        zero = [0.0, 0.0]
        vels, vcovs = [], []
        for m in self.members:   # a member without a velocity: zero, certain
            x, p = m._f.x, m._f.p
            moving = m._motion_n == 4
            vels.append(x[2:4] if moving else zero)
            vcovs.append([p[2][2:4], p[3][2:4]] if moving else [zero, zero])
        self._vel, self._vel_cov = mixture(vels, vcovs, w)

    def _output_weights(self) -> np.ndarray:
        """
        Return the weights of the published moments (``bank_output_min_weight``).

        The probabilities, or those of the models at or above ``bank_output_min_weight``
        (the most probable always), renormalised.

        Where the readings hardly tell the models apart (a wide, flat peak), the Markov
        switch keeps refilling the losing models to about ``bank_switch_rate`` over the
        evidence rate, and the mixture carries their lag: on a source moving at 0.1 m/s in
        a field twice as wide as believed, the stationary and random-walk members hold 0.13
        each while 2 m behind, the mixture 0.8-1.1 m behind against the constant-velocity
        member's 0.5-0.75 m (docs/BENCHMARKS.md part 6, Session 16).
        """
        w = self.probabilities
        cut = self.config.bank_output_min_weight
        if cut <= 0.0:
            return w
        kept = np.where(w >= cut, w, 0.0)
        top = int(np.argmax(w))
        kept[top] = w[top]
        return kept / kept.sum()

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
        return np.array(self._mean[:2])

    def position_xy(self) -> tuple:
        """Return the mixture position as a plain ``(x, y)`` tuple."""
        self._moments()
        return (self._mean[0], self._mean[1])

    @property
    def position_covariance(self) -> np.ndarray:
        """Mixture covariance of the position (m^2)."""
        self._moments()
        c = self._cov
        return np.array((c[0][0], c[0][1], c[1][0], c[1][1])).reshape(2, 2)

    @property
    def covariance(self) -> np.ndarray:
        """Mixture covariance of ``[sx, sy, field parameters]``."""
        self._moments()
        return np.array(self._cov)

    def state_mean(self) -> np.ndarray:
        """Mixture mean of ``[sx, sy, field parameters]``."""
        self._moments()
        return np.array(self._mean)

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the mixture's position block (m^2)."""
        self._moments()
        return self._cov[0][0] + self._cov[1][1]

    def velocity(self) -> np.ndarray:
        """Return the mixture mean of the source speed vector (m/s); stationary counts zero."""
        self._moments()
        return np.array(self._vel)

    def velocity_covariance(self) -> np.ndarray:
        """Mixture velocity covariance ((m/s)^2)."""
        self._moments()
        return np.array(self._vel_cov)

    def field_estimate(self) -> FieldEstimate:
        """Mixture of the members' field parameters."""
        self._moments()
        return estimate_from_state(self.field, self._field_index, self._mean, self._cov)

    def stationary_probability(self) -> float:
        """Weight of the stationary model."""
        return float(self.probabilities[0])

    def model_probabilities(self) -> dict:
        """Weight of each model by name."""
        return {name: float(p) for name, p in zip(self.names, self.probabilities)}

    def signal_state(self) -> str:
        """Return the signal state (the members see the same readings): the top one's."""
        return self._top().signal_state()

    def observability(self) -> Observability:
        """Return the top member's signal counts."""
        return self._top().observability()

    def _top(self):
        p = self.probabilities.tolist()
        return self.members[max(range(len(p)), key=p.__getitem__)]

    @property
    def parameter_resets(self) -> dict:
        """Field-parameter resets, summed over the members."""
        return {name: sum(m.parameter_resets[name] for m in self.members)
                for name in self.members[0].parameter_resets}

    @property
    def resamples(self) -> int:
        """Particle filter: resamples summed over the members."""
        return sum(getattr(m, 'resamples', 0) for m in self.members)

    @property
    def effective_sample_size(self) -> float:
        """Particle filter: the smallest member's effective sample size."""
        return min(m.effective_sample_size for m in self.members)
