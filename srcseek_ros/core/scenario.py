"""Build the core's model and config objects from resolved parameters (see ``params``)."""

from dataclasses import dataclass
from typing import Any, Dict

from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import AnisotropyPrior, FieldModelConfig, ParameterPrior
from srcseek_ros.core.guidance import GuidanceConfig
from srcseek_ros.core.methods import PeerConfigs
from srcseek_ros.core.methods.esc import EscConfig
from srcseek_ros.core.methods.fim_gradient import FimGradientConfig
from srcseek_ros.core.methods.gdts import GdtsConfig
from srcseek_ros.core.methods.mts import MtsConfig
from srcseek_ros.core.source_motion import SourceMotion
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.core.world import SensorFaults, TrueField, World


def field_from(p: Dict[str, Any]) -> GaussianField:
    """Build the field and sensor model."""
    return GaussianField(p['field.amplitude'], p['field.sigma'], p['field.noise_variance'],
                         p['field.noise_bias'])


def truth_from(p: Dict[str, Any]) -> World:
    """
    Build the true field and sensor; every ``truth.*`` default is the model (``field.*``).

    Zero means "as the model" for the amplitude, ``sigma_x`` (``field.sigma``) and the
    noise variance; ``sigma_y`` and the second source's sigma default to the true
    ``sigma_x``; ``truth.sensor.bias`` adds to ``field.noise_bias``.
    """
    amplitude = p['truth.amplitude'] or p['field.amplitude']
    sigma_x = p['truth.sigma_x'] or p['field.sigma']
    field = TrueField(amplitude, sigma_x, p['truth.sigma_y'] or sigma_x, p['truth.orientation'],
                      p['truth.background'], p['truth.second.amplitude'],
                      p['truth.second.sigma'] or sigma_x, tuple(p['truth.second.offset']))
    faults = SensorFaults(
        p['truth.sensor.noise_variance'] or p['field.noise_variance'],
        p['field.noise_bias'] + p['truth.sensor.bias'], p['truth.sensor.drift_rate'],
        p['truth.sensor.drift_walk'], p['truth.sensor.noise_dof'],
        p['truth.sensor.outlier_probability'], p['truth.sensor.outlier_scale'])
    return World(field, faults)


def source_from(p: Dict[str, Any]) -> SourceMotion:
    """Build the true source trajectory."""
    return SourceMotion(p['source.motion'], tuple(p['source.start']), p['source.speed'],
                        p['source.heading'], p['source.turn_rate'])


def start_pose_from(p: Dict[str, Any]) -> Pose2D:
    """Build the agent's start pose."""
    x, y, yaw = p['agent.start']
    return Pose2D(x, y, yaw)


def _prior(p: Dict[str, Any], name: str) -> ParameterPrior:
    return ParameterPrior(p[f'estimator.{name}.mode'], p[f'estimator.{name}.prior_mean'],
                          p[f'estimator.{name}.prior_sd'],
                          p[f'estimator.{name}.process_noise'])


def field_model_from(p: Dict[str, Any]) -> FieldModelConfig:
    """Build the estimator's field model (which parameters are known, which estimated)."""
    return FieldModelConfig(_prior(p, 'amplitude'), _prior(p, 'sigma'),
                            _prior(p, 'background'),
                            AnisotropyPrior(p['estimator.anisotropy.mode'],
                                            p['estimator.anisotropy.prior_sd'],
                                            p['estimator.anisotropy.process_noise'],
                                            p['estimator.anisotropy.select_tau'],
                                            p['estimator.anisotropy.select_nats'],
                                            p['estimator.anisotropy.select_gate_sigmas']))


def estimator_config_from(p: Dict[str, Any]) -> EstimatorConfig:
    """Build the estimator settings."""
    return EstimatorConfig(
        p['estimator.model'], tuple(p['estimator.initial_estimate']),
        p['estimator.initial_variance'], p['estimator.initial_velocity_variance'],
        p['estimator.process_noise'], p['estimator.max_step_m'], p['estimator.gate_sigma'],
        p['estimator.weak_signal_sigma'], p['estimator.filter'], p['estimator.ukf_alpha'],
        p['estimator.pf_particles'], p['estimator.pf_seed'], field_model_from(p),
        p['estimator.bank_stationary_noise'], p['estimator.bank_cv_noise'],
        p['estimator.bank_switch_rate'], p['estimator.bank_floor'],
        backend=p['estimator.backend'], bank_mixing=p['estimator.bank_mixing'],
        bank_max_speed=p['estimator.bank_max_speed'], iterations=p['estimator.iterations'],
        consistency_sigma=p['estimator.consistency_sigma'],
        pf_noise_every=p['estimator.pf_noise_every'], pf_kernel=p['estimator.pf_kernel'],
        pf_normals=p['estimator.pf_normals'],
        linearisation_noise=p['estimator.linearisation_noise'],
        linearisation_block=p['estimator.linearisation_block'],
        bank_manoeuvre_noise=p['estimator.bank_manoeuvre_noise'],
        bank_manoeuvre_switch_rate=p['estimator.bank_manoeuvre_switch_rate'],
        bank_manoeuvre_cap=p['estimator.bank_manoeuvre_cap'],
        position_reset_sigmas=p['estimator.position_reset_sigmas'],
        bank_output_min_weight=p['estimator.bank_output_min_weight'],
        bank_turn_rate=p['estimator.bank_turn_rate'],
        known_velocity=tuple(p['estimator.known_velocity']))


def guidance_from(p: Dict[str, Any]) -> GuidanceConfig:
    """Build the guidance settings."""
    return GuidanceConfig(
        strategy=p['guidance.strategy'], lambda_mode=p['guidance.lambda_mode'],
        lambda_c=p['guidance.lambda_c'], speed=p['agent.speed'],
        turn_rate=p['agent.turn_rate'], initial_turn=p['agent.initial_turn'],
        switching=p['guidance.switching'], min_turn_deg=p['guidance.min_turn_deg'],
        zigzag_angle_deg=p['guidance.zigzag_angle_deg'], stop_rule=p['guidance.stop_rule'],
        stop_patience=p['guidance.stop_patience'],
        info_direction=p['guidance.info_direction'], scale=p['guidance.scale'],
        initial_loop=p['guidance.initial_loop'], initial_arc_deg=p['guidance.initial_arc_deg'],
        zigzag_width=p['guidance.zigzag_width'], zigzag_min_deg=p['guidance.zigzag_min_deg'],
        zigzag_c=p['guidance.zigzag_c'], zigzag_bearing_deg=p['guidance.zigzag_bearing_deg'],
        zigzag_floor=p['guidance.zigzag_floor'],
        stationary_probability=p['guidance.stationary_probability'],
        stationary_speed=p['guidance.stationary_speed'],
        stationary_chi2=p['guidance.stationary_chi2'], on_no_signal=p['guidance.on_no_signal'],
        stop_radius=p['guidance.stop_radius'], aim=p['guidance.aim'],
        lead_max_deg=p['guidance.lead_max_deg'],
        found_slope_chi2=p['guidance.found_slope_chi2'],
        found_radius=p['guidance.found_radius'],
        found_level_sigma=p['guidance.found_level_sigma'],
        resume_sigma=p['guidance.resume_sigma'],
        resume_window=p['guidance.resume_window'],
        slope_steering=p['guidance.slope_steering'],
        slope_window_loops=p['guidance.slope_window_loops'],
        refuted_estimate=p['guidance.refuted_estimate'],
        slope_near=p['guidance.slope_near'],
        slope_width_near=p['guidance.slope_width_near'])


def peers_from(p: Dict[str, Any]) -> PeerConfigs:
    """Build the peer seekers' own settings (their bounds come from the guidance config)."""
    def own(prefix: str) -> Dict[str, Any]:
        return {n[len(prefix):]: v for n, v in p.items() if n.startswith(prefix)}
    return PeerConfigs(MtsConfig(**own('mts.')), GdtsConfig(**own('gdts.')),
                       EscConfig(**own('esc.')), FimGradientConfig(**own('fim_gradient.')))


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop run needs: the world measured, the model believed."""

    field: GaussianField
    truth: World
    source: SourceMotion
    start: Pose2D
    estimator: EstimatorConfig
    guidance: GuidanceConfig
    measurement_period: float
    control_period: float
    duration: float
    seed: int
    method: str = 'switched_turn'
    peers: PeerConfigs = PeerConfigs()


def scenario_from(p: Dict[str, Any]) -> Scenario:
    """Build a full scenario from resolved parameters."""
    return Scenario(field_from(p), truth_from(p), source_from(p), start_pose_from(p),
                    estimator_config_from(p),
                    guidance_from(p), p['sim.measurement_period'],
                    p['guidance.control_period'], p['sim.duration'], p['sim.seed'],
                    p['guidance.method'], peers_from(p))
