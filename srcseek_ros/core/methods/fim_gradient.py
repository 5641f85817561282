"""
FIM gradient: an EKF estimate and motion up the gradient of the Fisher information.

The seed paper's reading of zhang2021source (Zhang, Qin, Tang and Li, "Source seeking by
dynamic source location estimation", IROS 2021): "EKF-based source location estimate and
gradient-following on the trace of FIM".  Each step the estimator updates the source
estimate ``s_hat`` (the package's filter, ``make_estimator``: the same EKF the paper's
method uses) and the sensor moves along the gradient, in its own position, of the
information measure ``tr(J_acc + J(x, s_hat))``, ``J_acc`` the FIM accumulated so far.
``tr`` is additive, so that gradient is ``grad_x tr J(x, s_hat)`` of the next reading
(the field's analytic gradient).

Choices (Zhang et al. move holonomic sensors by gradient steps; here the common unicycle):

- the gradient step is a reference heading, tracked at constant ``agent.speed`` by the
  heading controller ``omega = k wrap(theta_ref - theta)``, ``k`` =
  ``fim_gradient.heading_gain``, saturated at ``+-agent.turn_rate``;
- Zhang et al.'s measurement model (power-law decay) has the most information at the
  source, so climbing the information brings the sensor there.  The Gaussian field's
  ``tr J`` peaks on the circle ``|x - s| = sigma`` and vanishes at the source: the pure
  law (``fim_gradient.approach_weight`` = 0) orbits at ``sigma`` (14 m) and cannot end
  within 3 m.  The reference direction is therefore
  ``unit(unit(grad tr J) + beta d_est)`` with ``beta`` = ``approach_weight``, the
  unit vector to the estimate weighted in as the "moves close to the source" part of
  Zhang et al.'s objective; ``beta > 1`` always closes on the estimate;
- stopping: once ``|x - s_hat| <= fim_gradient.stop_radius`` with ``tr P <=
  fim_gradient.stop_trace_p`` (radius 0 = never: tracking).
- before the first estimate, and where both vectors vanish, the heading is kept.
"""

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import Command, CONVERGED, SEEKING
from srcseek_ros.core.methods._loops import check, motion_checks, unit
from srcseek_ros.core.unicycle import Pose2D, wrap_angle


@dataclass(frozen=True)
class FimGradientConfig:
    """FIM-gradient settings: the shared unicycle bounds and the method's own parameters."""

    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    approach_weight: float = 1.5
    heading_gain: float = 0.3
    stop_radius: float = 1.0
    stop_trace_p: float = 1.0

    def __post_init__(self):
        check('fim_gradient', motion_checks(self.speed, self.turn_rate, self.initial_turn) + [
            (math.isfinite(self.approach_weight) and 0.0 <= self.approach_weight <= 1e6,
             'approach_weight must be in [0, 1e6]'),
            (math.isfinite(self.heading_gain) and 0.0 < self.heading_gain <= 1e3,
             'heading_gain must be in (0, 1e3] 1/s'),
            (math.isfinite(self.stop_radius) and 0.0 <= self.stop_radius <= 1e6,
             'stop_radius must be in [0, 1e6] m (0 = never stop)'),
            (math.isfinite(self.stop_trace_p) and 0.0 < self.stop_trace_p <= 1e12,
             'stop_trace_p must be in (0, 1e12] m^2')])


def reference_direction(field: GaussianField, x, s_hat, approach_weight: float):
    """``unit(unit(grad_x tr J(x, s_hat)) + beta unit(s_hat - x))``, or ``None``."""
    gi = unit(field.fisher_trace_gradient_x(x, s_hat))
    de = unit((s_hat[0] - x[0], s_hat[1] - x[1]))
    total = np.zeros(2)
    if gi is not None:
        total += gi
    if de is not None:
        total += approach_weight * de
    return unit(total)


class FimGradient:
    """Heading control up the Fisher-information gradient (plus the approach term)."""

    uses_estimate = True

    def __init__(self, field: GaussianField, config: FimGradientConfig = FimGradientConfig()):
        self.field = field
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the estimate and start seeking."""
        self.state = SEEKING
        self.loop = 0
        self.stop_reason = ''
        self.last_event = None
        self.turn_sign = self.config.initial_turn
        self.estimate: Optional[tuple] = None
        self.trace_p = math.inf
        self.direction: Optional[np.ndarray] = None

    @property
    def converged(self) -> bool:
        """Whether the stopping rule has fired."""
        return self.state == CONVERGED

    def set_estimate(self, position, trace_p: float, **_more) -> None:
        """Latest source estimate ``(x, y)`` and ``tr(P)`` of its position block."""
        self.estimate = (float(position[0]), float(position[1]))
        self.trace_p = trace_p

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """Ignore a reading: readings reach this method through the estimator."""

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds from ``pose`` at time ``t``."""
        if self.converged:
            return Command(0.0, 0.0)
        cfg = self.config
        if self.estimate is None:
            return Command(cfg.speed, 0.0)
        s = self.estimate
        if cfg.stop_radius > 0.0 and self.trace_p <= cfg.stop_trace_p and \
                math.hypot(s[0] - pose.x, s[1] - pose.y) <= cfg.stop_radius:
            self.state = CONVERGED
            self.stop_reason = (f'within {cfg.stop_radius} m of the estimate, '
                                f'tr(P) {self.trace_p:.3g} m^2')
            return Command(0.0, 0.0)
        d = reference_direction(self.field, pose.xy, s, cfg.approach_weight)
        self.direction = d
        if d is None:
            return Command(cfg.speed, 0.0)
        error = wrap_angle(math.atan2(d[1], d[0]) - pose.yaw)
        omega = min(max(cfg.heading_gain * error, -cfg.turn_rate), cfg.turn_rate)
        self.turn_sign = 1 if omega >= 0.0 else -1
        return Command(cfg.speed, omega)
