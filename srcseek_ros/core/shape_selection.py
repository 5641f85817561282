"""
The spread's shape chosen by the readings: an isotropic and a shaped estimator side by side.

``estimator.anisotropy.mode: selected``.  Estimating the shape ``(e1, e2)`` cures an
elongated field but costs where the field is isotropic and weak or strong: during the
approach a misfit of A or sigma passes for shape (docs/BENCHMARKS.md part 6, Sessions 8
and 20).  Here both models see every reading: the isotropic filter (the shape known) and
the shaped one (the shape estimated), each the estimator ``model`` asks for (a bank or
one filter).  Each fused reading adds the difference of their log predictive densities
(shaped minus isotropic; for a bank, its mixture's) to a ratio that forgets with time
constant ``select_tau``; the shaped filter is published once the ratio exceeds
``select_nats`` and the isotropic one again once it falls below ``-select_nats``.  A shape
the data only seem to show predicts the next readings no better than the isotropic
model, so it is not chosen; a field that is elongated is predicted better by the shape.

What it publishes is one filter's, whole: position, covariance, field estimate
(zero shape while the isotropic one is chosen), velocity, counters.  Each filter keeps its
own position check and resets.

The gate (``select_gate_sigmas``): the two filters see the same readings, so where both
fit them their positions agree.  Two that lie farther apart than ``gate_m`` disagree on
where the source is, and the agent, which the readings steer to it, judges: while the
filter the ratio chose is the one farther from the agent, the other is published instead
(``gate_blocks`` counts the readings it happened on).  Neither filter is restarted: each
goes on with its own readings and position check, and the ratio with both.  Both ways
were traced (BENCHMARKS part 6, Session 24): on the still source a shaped filter fits a
ridge along the agent's path, which predicts the small loops' readings at the source as
well as the peak does, and walks off along it while the agent sits on the source; on the
elongated field it is the isotropic filter that walks off while the shaped one and the
agent stay on the source.
"""

import dataclasses
import math
from typing import Optional

from srcseek_ros.core.bank import NIS_CAP
from srcseek_ros.core.ekf import EstimatorConfig, UpdateResult


def with_shape_mode(config: EstimatorConfig, mode: str) -> EstimatorConfig:
    """Return ``config`` with ``estimator.anisotropy.mode`` set to ``mode``."""
    fm = config.field_model
    return dataclasses.replace(
        config, field_model=dataclasses.replace(
            fm, anisotropy=dataclasses.replace(fm.anisotropy, mode=mode)))


def log_predictive_density(estimator, result: UpdateResult) -> Optional[float]:
    """
    Return the log density the estimator gave the reading it just fused (None: not fused).

    A bank's mixture density (``last_log_likelihood``), else the filter's own Gaussian
    ``N(z; z_hat, S)`` from the update's innovation and variance, its NIS capped as the
    bank caps it.
    """
    if not result.accepted:
        return None
    if hasattr(estimator, 'last_log_likelihood'):
        return estimator.last_log_likelihood
    s = result.variance
    if not (math.isfinite(s) and s > 0.0 and math.isfinite(result.nis)):
        return None
    return -0.5 * (min(result.nis, NIS_CAP) + math.log(2.0 * math.pi * s))


class ShapeSelection:
    """Two estimators on the same readings; the one the readings favour is published."""

    def __init__(self, isotropic, shaped, tau: float, nats: float, gate_m: float = 0.0):
        """``tau`` s of memory, ``nats`` to change; ``gate_m`` > 0: the gate (m)."""
        if not (math.isfinite(tau) and tau > 0.0 and math.isfinite(nats) and nats > 0.0):
            raise ValueError(f'shape selection needs tau > 0 and nats > 0, got {tau}, {nats}')
        if not (math.isfinite(gate_m) and gate_m >= 0.0):
            raise ValueError(f'shape selection needs a gate >= 0 m, got {gate_m}')
        self.isotropic, self.shaped = isotropic, shaped
        self.tau, self.nats, self.gate_m = tau, nats, gate_m
        self.active = isotropic
        self.log_likelihood_ratio = 0.0
        self.selections = 0
        self.gated = False
        self.gate_blocks = 0
        self.shaped_time_s = 0.0

    @property
    def shape_model(self) -> str:
        """Name the published filter: ``isotropic`` or ``shaped``."""
        return 'shaped' if self.published is self.shaped else 'isotropic'

    # -- steps ---------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Propagate both filters; the ratio forgets ``dt / tau`` of itself."""
        self.isotropic.predict(dt)
        self.shaped.predict(dt)
        if dt > 0.0:
            self.log_likelihood_ratio *= math.exp(-dt / self.tau)
            if self.published is self.shaped:
                self.shaped_time_s += dt

    def update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Fuse ``z`` in both; add their log density difference; choose; the chosen's result."""
        ri = self.isotropic.update(z, agent_xy, variance)
        rs = self.shaped.update(z, agent_xy, variance)
        li = log_predictive_density(self.isotropic, ri)
        ls = log_predictive_density(self.shaped, rs)
        if li is not None and ls is not None:
            self.log_likelihood_ratio += ls - li
        self._choose()
        self.gated = self._strayed(agent_xy) is self.active
        if self.gated:
            self.gate_blocks += 1
        return rs if self.published is self.shaped else ri

    @property
    def published(self):
        """Return the filter read: the chosen one, or the other while the gate withholds it."""
        if self.gated:
            return self.isotropic if self.active is self.shaped else self.shaped
        return self.active

    def _strayed(self, agent_xy):
        """Return the filter farther from the agent if the two lie past the gate, else None."""
        if self.gate_m <= 0.0:
            return None
        xi, xs = self.isotropic.position_xy(), self.shaped.position_xy()
        # not d <= gate: a non-finite position has strayed too
        if math.hypot(xs[0] - xi[0], xs[1] - xi[1]) <= self.gate_m:
            return None
        ax, ay = float(agent_xy[0]), float(agent_xy[1])
        di = math.hypot(xi[0] - ax, xi[1] - ay)
        ds = math.hypot(xs[0] - ax, xs[1] - ay)
        if not math.isfinite(ds):
            return self.shaped if math.isfinite(di) else None
        if not math.isfinite(di):
            return self.isotropic
        return self.isotropic if di > ds else self.shaped

    def _choose(self) -> None:
        before = self.active
        if self.active is self.isotropic and self.log_likelihood_ratio > self.nats:
            self.active = self.shaped
        elif self.active is self.shaped and self.log_likelihood_ratio < -self.nats:
            self.active = self.isotropic
        if self.active is not before:
            self.selections += 1

    def reset(self) -> None:
        """Both filters back to their priors; the isotropic one published, the ratio 0."""
        self.isotropic.reset()
        self.shaped.reset()
        self.active = self.isotropic
        self.log_likelihood_ratio = 0.0
        self.selections = 0
        self.gated = False
        self.gate_blocks = 0
        self.shaped_time_s = 0.0

    def recentre(self, xy, level: Optional[float] = None,
                 floor: Optional[float] = None) -> None:
        """Both filters restarted at ``xy`` (the ratio and the choice kept)."""
        self.isotropic.recentre(xy, level, floor)
        self.shaped.recentre(xy, level, floor)

    # -- what guidance and the nodes read: the published filter's, looked up at each call ---
    @property
    def position(self):
        """Return the published filter's position estimate."""
        return self.published.position

    def position_xy(self) -> tuple:
        """Return the published filter's position as floats."""
        return self.published.position_xy()

    @property
    def position_covariance(self):
        """Return the published filter's position covariance."""
        return self.published.position_covariance

    @property
    def covariance(self):
        """Return the published filter's full covariance."""
        return self.published.covariance

    def state_mean(self):
        """Return the published filter's state."""
        return self.published.state_mean()

    def trace_position_covariance(self) -> float:
        """Return the published filter's tr P of the position."""
        return self.published.trace_position_covariance()

    def velocity(self):
        """Return the published filter's velocity estimate."""
        return self.published.velocity()

    def velocity_covariance(self):
        """Return the published filter's velocity covariance."""
        return self.published.velocity_covariance()

    def field_estimate(self):
        """Return the published filter's field estimate (zero shape from the isotropic one)."""
        return self.published.field_estimate()

    def stationary_probability(self):
        """Return the published filter's stationary probability (None without a bank)."""
        return self.published.stationary_probability()

    def signal_state(self) -> str:
        """Return the published filter's signal state."""
        return self.published.signal_state()

    def observability(self):
        """Return the published filter's observability."""
        return self.published.observability()

    def __getattr__(self, name: str):
        # counters and the rest of a filter's API: the published filter's
        if name in ('isotropic', 'shaped', 'active', 'gated'):
            raise AttributeError(name)
        return getattr(self.published, name)
