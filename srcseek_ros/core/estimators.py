"""
Build the source estimator ``EstimatorConfig`` asks for: EKF, UKF or PF, or a bank of them.

Every estimator offers the same API: ``predict(dt)``, ``update(z, xy)``, ``reset()``,
``position`` / ``position_xy()`` / ``position_covariance`` / ``trace_position_covariance()``,
``velocity()`` / ``velocity_covariance()``, ``field_estimate()`` (a
:class:`~srcseek_ros.core.field_model.FieldEstimate`), ``stationary_probability()`` (the
bank's weight of the stationary model; None for a single motion model, which has no
opinion), ``signal_state()`` (none / weak / ok) and ``observability()``.
:func:`reset_counts` gathers what each kind of filter counts of its own safety resets.
"""

from typing import Dict, Optional, Union

from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.shape_selection import ShapeSelection, with_shape_mode

Estimator = Union[SourceEstimator, ParticleSourceEstimator, MotionModelBank, ShapeSelection]


def make_estimator(field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                   seed: Optional[int] = None) -> Estimator:
    """
    Return the filter ``config`` asks for; ``seed`` overrides the particle filter's.

    ``estimator.anisotropy.mode: selected``: the filter with the shape known and the same
    filter with it estimated, side by side (:class:`ShapeSelection`), the gate
    ``select_gate_sigmas`` configured spreads (the spread prior's mean, or ``field.sigma``
    where the spread is known).
    """
    shape = config.field_model.anisotropy
    if shape.selected:
        spread = config.field_model.configured_spread(field.sigma)
        return ShapeSelection(make_estimator(field, with_shape_mode(config, 'known'), seed),
                              make_estimator(field, with_shape_mode(config, 'estimated'), seed),
                              shape.select_tau, shape.select_nats,
                              shape.select_gate_sigmas * spread)
    if config.model == 'bank':
        return MotionModelBank(field, config, seed)
    if config.filter_type == 'particle':
        return ParticleSourceEstimator(field, config, seed)
    return SourceEstimator(field, config)


def reset_counts(estimator: Estimator) -> Dict[str, int]:
    """
    Return the estimator's safety resets, the same keys for every kind of filter.

    ``parameter_resets``: field parameters put back to their prior as implausible (all
    parameters, all members); ``consistency_resets``: the EKF's innovation-bias resets
    (``estimator.consistency_sigma``; members summed; 0 where a filter has none);
    ``speed_resets``: the bank's constant-velocity member stopped above
    ``estimator.bank_max_speed`` (0 without a bank); ``position_resets``: the position
    estimate put back to the prior around the agent, farther from it than the readings'
    signal allows (``estimator.position_reset_sigmas``, :mod:`.position_check`).  An
    operator reads them on ``/diagnostics``: a count that keeps rising says the model
    does not fit the field.
    """
    members = getattr(estimator, 'members', [estimator])
    return {'parameter_resets': sum(estimator.parameter_resets.values()),
            'consistency_resets': sum(getattr(m, 'consistency_resets', 0) for m in members),
            'speed_resets': getattr(estimator, 'speed_resets', 0),
            'position_resets': estimator.position_resets}
