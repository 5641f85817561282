"""
Build the source estimator ``EstimatorConfig`` asks for: EKF, UKF or PF, or a bank of them.

Every estimator offers the same API: ``predict(dt)``, ``update(z, xy)``, ``reset()``,
``position`` / ``position_xy()`` / ``position_covariance`` / ``trace_position_covariance()``,
``velocity()`` / ``velocity_covariance()``, ``field_estimate()`` (a
:class:`~srcseek_ros.core.field_model.FieldEstimate`), ``stationary_probability()`` (the
bank's weight of the stationary model; None for a single motion model, which has no
opinion), ``signal_state()`` (none / weak / ok) and ``observability()``.
"""

from typing import Optional, Union

from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.particle import ParticleSourceEstimator

Estimator = Union[SourceEstimator, ParticleSourceEstimator, MotionModelBank]


def make_estimator(field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                   seed: Optional[int] = None) -> Estimator:
    """Return the filter ``config`` asks for; ``seed`` overrides the particle filter's."""
    if config.model == 'bank':
        return MotionModelBank(field, config, seed)
    if config.filter_type == 'particle':
        return ParticleSourceEstimator(field, config, seed)
    return SourceEstimator(field, config)
