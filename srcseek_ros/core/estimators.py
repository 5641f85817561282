"""Build the source estimator ``EstimatorConfig.filter_type`` names: EKF, UKF or PF."""

from typing import Optional, Union

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.particle import ParticleSourceEstimator

Estimator = Union[SourceEstimator, ParticleSourceEstimator]


def make_estimator(field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                   seed: Optional[int] = None) -> Estimator:
    """Return the filter ``config`` asks for; ``seed`` overrides the particle filter's."""
    if config.filter_type == 'particle':
        return ParticleSourceEstimator(field, config, seed)
    return SourceEstimator(field, config)
