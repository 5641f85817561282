"""
One parameter schema for both worlds: the nodes declare it, the batch simulator reads it.

Scenario files are ROS 2 params YAML (``/**: ros__parameters:``); nested keys become dotted
names (``field: {sigma: 14.0}`` -> ``field.sigma``), exactly as the ROS parameter loader
flattens them.  Every value is checked against its spec: type, range and choices.
"""

from dataclasses import dataclass
import math
import re
from typing import Any, Dict, Iterable, Optional, Tuple

import yaml


class ParamError(ValueError):
    """A parameter value that is not allowed, or a params file that cannot be read."""


@dataclass(frozen=True)
class ParamSpec:
    """Name, default, meaning and allowed values of one parameter."""

    name: str
    default: Any
    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    choices: Optional[Tuple] = None
    length: Optional[int] = None

    @property
    def kind(self) -> str:
        """``bool``, ``int``, ``float``, ``str`` or ``float_array``."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        return 'float_array'

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        parts = []
        if self.kind == 'float_array':
            parts.append(f'{self.length} finite numbers')
        else:
            parts.append(f'a finite {self.kind}' if self.kind in ('int', 'float')
                         else f'a {self.kind}')
        if self.minimum is not None and self.maximum is not None:
            parts.append(f'in [{self.minimum}, {self.maximum}]')
        elif self.minimum is not None:
            parts.append(f'>= {self.minimum}')
        elif self.maximum is not None:
            parts.append(f'<= {self.maximum}')
        return ' '.join(parts)

    def check(self, value: Any) -> Any:
        """Return ``value`` coerced to this spec's type, or raise :class:`ParamError`."""
        bad = ParamError(f'parameter {self.name}={value!r} is not allowed: must be '
                         f'{self.allowed()}')
        kind = self.kind
        if kind == 'bool':
            if not isinstance(value, bool):
                raise bad
            return value
        if kind == 'str':
            if not isinstance(value, str):
                raise bad
            if self.choices is not None and value not in self.choices:
                raise bad
            return value
        if kind == 'float_array':
            if not isinstance(value, (list, tuple)) or isinstance(value, str):
                raise bad
            try:
                vals = tuple(float(v) for v in value if not isinstance(v, bool))
            except (TypeError, ValueError):
                raise bad from None
            if len(vals) != len(value) or (self.length and len(vals) != self.length):
                raise bad
            if not all(math.isfinite(v) for v in vals):
                raise bad
            return vals
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if kind == 'int':
            if isinstance(value, float):
                if not value.is_integer():
                    raise bad
                value = int(value)
        else:
            value = float(value)
        if not math.isfinite(value):
            raise bad
        if self.minimum is not None and value < self.minimum:
            raise bad
        if self.maximum is not None and value > self.maximum:
            raise bad
        if self.choices is not None and value not in self.choices:
            raise bad
        return value


def _p(name, default, description, **kw):
    return ParamSpec(name, default, description, **kw)


PARAMS: Dict[str, ParamSpec] = {p.name: p for p in [
    # field and sensor
    _p('field.amplitude', 12.0, 'Source intensity A of the Gaussian field (field units).',
       minimum=1e-9, maximum=1e9),
    _p('field.sigma', 14.0, 'Spatial spread sigma of the Gaussian field (m).',
       minimum=1e-6, maximum=1e6),
    _p('field.noise_variance', 0.01, 'Measurement noise variance R (field units^2).',
       minimum=1e-12, maximum=1e6),
    _p('field.noise_bias', 0.0, 'Known measurement noise mean mu_v (field units).',
       minimum=-1e6, maximum=1e6),
    # the true field and sensor (simulation only: read by the field node, the batch
    # simulator and the benchmark, never by the estimator or guidance).  Every default
    # makes the truth equal to the model (field.*).
    _p('truth.amplitude', 0.0, 'True source intensity (field units); 0 = field.amplitude.',
       minimum=0.0, maximum=1e9),
    _p('truth.sigma_x', 0.0, 'True spread along the axis at truth.orientation (m); '
       '0 = field.sigma.', minimum=0.0, maximum=1e6),
    _p('truth.sigma_y', 0.0, 'True spread across that axis (m); 0 = truth sigma_x '
       '(isotropic).', minimum=0.0, maximum=1e6),
    _p('truth.orientation', 0.0, 'Angle of the sigma_x axis from +x (rad, '
       'counter-clockwise).', minimum=-10.0, maximum=10.0),
    _p('truth.background', 0.0, 'True background level added everywhere (field units).',
       minimum=0.0, maximum=1e9),
    _p('truth.second.amplitude', 0.0, 'Intensity of a second, weaker source (field units, '
       'below the main amplitude); 0 = none.', minimum=0.0, maximum=1e9),
    _p('truth.second.sigma', 0.0, 'Spread of the second source (m, isotropic); 0 = truth '
       'sigma_x.', minimum=0.0, maximum=1e6),
    _p('truth.second.offset', [0.0, 0.0], 'Position of the second source relative to the '
       'main one (m); it moves with the main source.', length=2),
    _p('truth.sensor.bias', 0.0, 'Sensor bias the model does not know, on top of '
       'field.noise_bias (field units).', minimum=-1e6, maximum=1e6),
    _p('truth.sensor.drift_rate', 0.0, 'Linear drift of the sensor offset from t = 0 '
       '(field units/s).', minimum=-1e3, maximum=1e3),
    _p('truth.sensor.drift_walk', 0.0, 'Random-walk drift of the sensor offset, intensity '
       '(field units^2/s; variance grows by this per second); 0 = none.',
       minimum=0.0, maximum=1e6),
    _p('truth.sensor.noise_variance', 0.0, 'True noise variance (field units^2); 0 = '
       'field.noise_variance.', minimum=0.0, maximum=1e6),
    _p('truth.sensor.noise_dof', 0.0, 'Heavy-tailed noise: Student-t degrees of freedom '
       '(> 2), scaled to the noise variance; 0 = Gaussian.', minimum=0.0, maximum=1e6),
    _p('truth.sensor.outlier_probability', 0.0, 'Probability that a reading carries an '
       'outlier; 0 = none.', minimum=0.0, maximum=1.0),
    _p('truth.sensor.outlier_scale', 20.0, 'Standard deviation of an outlier, in noise '
       'standard deviations (sqrt of the true noise variance).', minimum=0.0, maximum=1e6),
    # true source (simulation and evaluation only)
    _p('source.motion', 'stationary', 'True source motion.',
       choices=('stationary', 'straight', 'circular')),
    _p('source.start', [23.0, 23.0], 'True source position at t = 0 (m).', length=2),
    _p('source.speed', 0.0, 'True source speed (m/s).', minimum=0.0, maximum=100.0),
    _p('source.heading', 0.0, 'True source initial heading (rad, 0 = +x).',
       minimum=-10.0, maximum=10.0),
    _p('source.turn_rate', 0.0, 'Circular motion turn rate (rad/s, > 0 counter-clockwise).',
       minimum=-10.0, maximum=10.0),
    # agent
    _p('agent.start', [0.0, 0.0, 0.0], 'Agent start pose x (m), y (m), yaw (rad).', length=3),
    _p('agent.speed', 0.6, 'Forward speed u on the loops (m/s).', minimum=1e-3, maximum=10.0),
    _p('agent.turn_rate', 0.6, 'Turn rate omega on the loops (rad/s).',
       minimum=1e-3, maximum=10.0),
    _p('agent.initial_turn', 1, 'Initial loop turn sense: 1 = left (CCW), -1 = right.',
       choices=(1, -1)),
    # estimator
    _p('estimator.filter', 'extended',
       'Filter: extended (the EKF of the paper, field linearised at the estimate), '
       'unscented (UKF, sigma points) or particle (particle filter, no Gaussian shape).',
       choices=('extended', 'unscented', 'particle')),
    _p('estimator.backend', 'fast',
       'EKF arithmetic: fast (predict and Joseph update in plain floats, equal to filterpy '
       "to rounding) or filterpy (filterpy's ExtendedKalmanFilter); the UKF is filterpy's.",
       choices=('fast', 'filterpy')),
    _p('estimator.ukf_alpha', 1.0,
       'UKF sigma-point spread alpha (beta = 2, kappa = 3 - n); unscented filter only.',
       minimum=1e-3, maximum=1.0),
    _p('estimator.pf_particles', 2000, 'Particle count; particle filter only.',
       minimum=10, maximum=1_000_000),
    _p('estimator.pf_seed', 0, 'Seed of the particle draws (the batch simulator combines it with '
       'the run seed); particle filter only.', minimum=0, maximum=2 ** 31 - 1),
    _p('estimator.pf_noise_every', 1,
       'Process noise drawn every this many predicts, with the variance of all of them '
       '(the cloud after each such predict is distributed as with a draw every predict); '
       '1 = every predict; particle filter only.', minimum=1, maximum=1000),
    _p('estimator.pf_kernel', 'fused',
       'Particle filter arithmetic: fused (linear weights, the likelihood and the position '
       "moments from one matrix of the cloud's powers: the reference filter to rounding; "
       'position-only state with the field known, else reference) or reference '
       '(log-weights, centred moments: the filter as before); particle filter only.',
       choices=('reference', 'fused')),
    _p('estimator.pf_normals', 'box_muller',
       "The particle filter's standard normal draws: box_muller (from two uniforms a pair, "
       'the angle in float32: exact normals but for a direction resolved to about 1e-7 rad; '
       "about twice as fast) or ziggurat (numpy's standard_normal: the draws of before); "
       'particle filter only.', choices=('ziggurat', 'box_muller')),
    _p('estimator.model', 'random_walk',
       'Process model of the source: random_walk, constant_velocity, or bank (stationary, '
       'random walk and constant velocity weighted by their likelihoods).',
       choices=('random_walk', 'constant_velocity', 'bank')),
    _p('estimator.known_velocity', [0.0, 0.0],
       'random_walk only: the source velocity the model knows (m/s); the prediction is '
       "s + v dt (the paper's f, eq. 1, whose structure it assumes known). 0 = a random "
       'walk without drift.', length=2),
    _p('estimator.initial_estimate', [15.0, 15.0], 'EKF initial source estimate (m).', length=2),
    _p('estimator.initial_variance', 30.0,
       'EKF initial position variance per axis, P0 = v I (m^2).',
       minimum=1e-9, maximum=1e9),
    _p('estimator.initial_velocity_variance', 0.04,
       'EKF initial velocity variance per axis, constant_velocity model ((m/s)^2).',
       minimum=1e-9, maximum=1e6),
    _p('estimator.process_noise', 0.01,
       'Process noise intensity q: Q = q dt I (m^2/s) for random_walk; white acceleration '
       'density (m^2/s^3) for constant_velocity.', minimum=0.0, maximum=1e6),
    _p('estimator.max_step_m', 0.0,
       'Largest change of the position estimate one measurement may make (m); 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('estimator.gate_sigma', 0.0,
       'Innovation gate: reject a measurement whose innovation exceeds this many standard '
       'deviations; 0 = off.', minimum=0.0, maximum=1e6),
    _p('estimator.weak_signal_sigma', 0.0,
       'Skip a measurement when both it and its prediction lie below this many noise '
       'standard deviations (no information; stops the weak-field runaway); 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('estimator.bank_stationary_noise', 1e-5,
       'bank: process noise of the stationary model, random walk (m^2/s).',
       minimum=0.0, maximum=1e6),
    _p('estimator.bank_cv_noise', 1e-4,
       'bank: white-acceleration density of the constant-velocity model (m^2/s^3).',
       minimum=0.0, maximum=1e6),
    _p('estimator.bank_manoeuvre_noise', 0.0,
       'bank: > 0 adds a fourth member, a constant-velocity model with this larger white '
       'acceleration (m^2/s^3) for a source that turns; 0 = off (three members).',
       minimum=0.0, maximum=1e6),
    _p('estimator.bank_manoeuvre_switch_rate', 0.0,
       'bank: rate (1/s) at which the probability of the manoeuvre member leaks to the other '
       'models (a short-lived mode: it lets go of the weight once the readings stop '
       'telling the models apart); 0 = off (bank_switch_rate, as every member).',
       minimum=0.0, maximum=1e3),
    _p('estimator.bank_manoeuvre_cap', 1.0,
       'bank: most probability of the manoeuvre member, the excess returned to the other '
       'models in proportion; 1 = off.', minimum=0.05, maximum=1.0),
    _p('estimator.bank_turn_rate', 0.0,
       'bank: > 0 adds two constant-velocity members whose velocity turns at this rate '
       '(rad/s), left and right (coordinated turns of known rate, for a source on a curved '
       'path); 0 = off.', minimum=0.0, maximum=1.0),
    _p('estimator.bank_switch_rate', 0.01,
       'bank: rate (1/s) at which the model probabilities leak to the other models.',
       minimum=0.0, maximum=1e3),
    _p('estimator.bank_floor', 0.01, 'bank: least probability of any model.',
       minimum=0.0, maximum=0.3),
    _p('estimator.bank_output_min_weight', 0.0,
       'bank: the published estimate (position, velocity, field parameters and their '
       'covariance) is the mixture of the models with at least this probability, the most '
       'probable always included; the weights and mixing are unchanged. 0 = the whole '
       'mixture.', minimum=0.0, maximum=0.99),
    _p('estimator.bank_mixing', 'none',
       'bank: none (the members never exchange states) or imm (before each predict every '
       'Kalman member restarts from the mixture its Markov switch implies: IMM).',
       choices=('none', 'imm')),
    _p('estimator.bank_max_speed', 0.0,
       'bank: a constant-velocity member faster than this (m/s) has its velocity reset to '
       'zero with the initial velocity variance (a runaway, not a source); 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('estimator.position_reset_sigmas', 0.0,
       'While the readings show a signal (their 1 s mean 3 noise sds above the lowest such '
       'mean), a position estimate farther than this many configured spreads (the spread '
       "prior's mean, or field.sigma) from the agent is implausible: the estimator goes back "
       'to its prior centred on the agent and counts it (position_resets); 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('estimator.iterations', 1,
       'EKF linearisations per measurement: 1 = the EKF; more = the iterated EKF '
       '(Gauss-Newton on each measurement, H taken at the updated state); extended only.',
       minimum=1, maximum=50),
    _p('estimator.consistency_sigma', 0.0,
       'Kalman filters: when the mean of the last 50 normalised innovations is this many '
       'standard errors from 0, the position and field parameters get their prior '
       'variances back (a filter locked onto a wrong field); 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('estimator.linearisation_noise', 0.0,
       'EKF: weight w of the second-order term added to R, R + w 0.5 tr(G P G P) with G '
       'the Hessian of the reading (position, log A, log sigma): a gentle update while P is '
       'broad against the curvature of the field (far start, broad prior); 0 = off; extended '
       'only, anisotropy known.', minimum=0.0, maximum=1e6),
    _p('estimator.linearisation_block', 'all',
       'linearisation_noise: the states of the Hessian, all (position, log A, log sigma) or field '
       '(log A and log sigma only: the second derivatives in the position left out).',
       choices=('all', 'field')),
    # estimator: field model (known = fixed at field.amplitude / field.sigma / 0)
    _p('estimator.amplitude.mode', 'known',
       'Amplitude A: known (field.amplitude) or estimated (log A in the state).',
       choices=('known', 'estimated')),
    _p('estimator.amplitude.prior_mean', 12.0, 'estimated: prior mean of A (field units).',
       minimum=1e-9, maximum=1e9),
    _p('estimator.amplitude.prior_sd', 1.0, 'estimated: prior sd of log A.',
       minimum=1e-9, maximum=100.0),
    _p('estimator.amplitude.process_noise', 1e-5,
       'estimated: random-walk variance rate of log A (1/s).', minimum=0.0, maximum=1e3),
    _p('estimator.sigma.mode', 'known',
       'Spread sigma: known (field.sigma) or estimated (log sigma in the state).',
       choices=('known', 'estimated')),
    _p('estimator.sigma.prior_mean', 14.0, 'estimated: prior mean of sigma (m).',
       minimum=1e-6, maximum=1e6),
    _p('estimator.sigma.prior_sd', 0.5, 'estimated: prior sd of log sigma.',
       minimum=1e-9, maximum=100.0),
    _p('estimator.sigma.process_noise', 1e-5,
       'estimated: random-walk variance rate of log sigma (1/s).', minimum=0.0, maximum=1e3),
    _p('estimator.background.mode', 'known',
       'Background b: known (0) or estimated (b in the state).', choices=('known', 'estimated')),
    _p('estimator.background.prior_mean', 0.0, 'estimated: prior mean of b (field units).',
       minimum=-1e9, maximum=1e9),
    _p('estimator.background.prior_sd', 1.0, 'estimated: prior sd of b (field units).',
       minimum=1e-9, maximum=1e9),
    _p('estimator.background.process_noise', 1e-5,
       'estimated: random-walk variance rate of b (field units^2/s).',
       minimum=0.0, maximum=1e6),
    _p('estimator.anisotropy.mode', 'known',
       'Spread shape: known (isotropic), estimated ((e1, e2) in the state: inverse shape '
       'M = exp([[e1, e2], [e2, -e1]]) / sigma^2, sigma the geometric-mean spread) or '
       'selected (an isotropic and an estimated-shape filter on the same readings, the '
       'one their log-likelihood ratio favours published).',
       choices=('known', 'estimated', 'selected')),
    _p('estimator.anisotropy.prior_sd', 0.5,
       'estimated: prior sd of e1 and e2 (zero mean; axis ratio exp(|e|)).',
       minimum=1e-9, maximum=100.0),
    _p('estimator.anisotropy.process_noise', 1e-5,
       'estimated: random-walk variance rate of e1 and e2 (1/s).', minimum=0.0, maximum=1e3),
    _p('estimator.anisotropy.select_tau', 120.0,
       'selected: memory of the log-likelihood ratio of the two filters (s; the ratio is '
       'multiplied by exp(-dt / tau) each predict).', minimum=1e-3, maximum=1e6),
    _p('estimator.anisotropy.select_nats', 3.0,
       'selected: publish the shaped filter once the ratio exceeds this (nats), the '
       'isotropic one again once it falls below minus this.', minimum=1e-6, maximum=1e6),
    _p('estimator.anisotropy.select_gate_sigmas', 2.0,
       'selected: two filters farther apart than this many configured spreads (the spread '
       "prior's mean, or field.sigma) disagree; while the chosen one is the farther from the "
       'agent, the other is published (0 = no gate).',
       minimum=0.0, maximum=1e3),
    # guidance
    _p('guidance.method', 'switched_turn',
       "Seeker: switched_turn = the paper's loops (guidance.strategy); the peers mts = "
       'Maxima Turn Switching, gdts = Gradient Direction Turn Switching, esc = extremum '
       'seeking at constant speed, fim_gradient = EKF and Fisher-information gradient.',
       choices=('switched_turn', 'mts', 'gdts', 'esc', 'fim_gradient')),
    _p('guidance.strategy', 'joint', 'Switching direction: est, info or joint.',
       choices=('est', 'info', 'joint')),
    _p('guidance.lambda_mode', 'paper',
       'Joint weight: paper = tr(P)/(tr(P)+c) as printed, text = c/(tr(P)+c) as described, '
       'scaled = c s^2/(tr(P)+c s^2) with s = guidance.scale (scale-free).',
       choices=('paper', 'text', 'scaled')),
    _p('guidance.lambda_c', 1.0, 'The constant c in lambda (m^2; dimensionless for scaled).',
       minimum=1e-12, maximum=1e12),
    _p('guidance.info_direction', 'paper',
       'd_info: paper = grad tr J; d_optimal = grad_x log det(P^-1 + J(x)) of the estimated '
       'state (position, and the field parameters the estimator estimates).',
       choices=('paper', 'd_optimal')),
    _p('guidance.scale', 'sigma',
       'The length s of the scale-free settings: sigma = the estimated field spread (the '
       'configured one without a field estimate); loop_radius = u / omega.',
       choices=('sigma', 'loop_radius')),
    _p('guidance.initial_loop', 'full',
       'full = the initial loop of the paper (a full turn, then on to its highest reading); '
       'arc = the first switching point after a turn of guidance.initial_arc_deg.',
       choices=('full', 'arc')),
    _p('guidance.initial_arc_deg', 0.0,
       'initial_loop arc: turn before the first switching point (deg); 0 = at the start.',
       minimum=0.0, maximum=359.0),
    _p('guidance.zigzag_width', 'fixed',
       'zigzag: fixed = overshoot zigzag_angle_deg; adaptive = from zigzag_min_deg '
       '(confident) to zigzag_angle_deg (lost) by tr(P)/(tr(P)+zigzag_c s^2); bearing = '
       'by min(1, (b/zigzag_bearing_deg)^2), b the bearing sd of the estimate seen from '
       'the agent; slope = the same with b the heading error against the readings plane '
       'slope over the last slope_window_loops loops (its bearing sd and the angle to the '
       'steering direction in quadrature) where it passes the found_slope_chi2 test, else '
       'the widest (core.zigzag_width).',
       choices=('fixed', 'adaptive', 'bearing', 'slope')),
    _p('guidance.zigzag_min_deg', 20.0,
       'zigzag adaptive / bearing / slope: overshoot when confident (deg).',
       minimum=1.0, maximum=179.0),
    _p('guidance.zigzag_c', 1.0,
       'zigzag adaptive: tr(P) = zigzag_c s^2 is half way from min to max (dimensionless).',
       minimum=1e-12, maximum=1e12),
    _p('guidance.zigzag_bearing_deg', 11.5,
       'zigzag bearing / slope: the bearing sd (deg) from which the overshoot is '
       'zigzag_angle_deg (widest); below it (b/this)^2 of the way from zigzag_min_deg.',
       minimum=0.01, maximum=90.0),
    _p('guidance.zigzag_floor', 0.2,
       'zigzag bearing: least position sd across the line of sight, in s (the scale): the '
       'zigzag widens near the source however small P is (dimensionless).',
       minimum=0.0, maximum=10.0),
    _p('guidance.on_no_signal', 'chase',
       'Estimator reports no signal above noise: chase = follow the estimate (as before); '
       'explore = loops towards the prior mean, then on, widest zigzag; hold = zero command.',
       choices=('chase', 'explore', 'hold')),
    _p('guidance.switching', 'literal',
       'literal = always reverse at the ray crossing (paper); zigzag = bounded zigzag.',
       choices=('literal', 'zigzag')),
    _p('guidance.min_turn_deg', 0.0, 'literal: smallest planned turn of a loop (deg); 0 = off.',
       minimum=0.0, maximum=359.0),
    _p('guidance.zigzag_angle_deg', 60.0, 'zigzag: overshoot of the heading past d (deg).',
       minimum=1.0, maximum=179.0),
    _p('guidance.stop_rule', 'paper',
       'paper = stop when z at a switching point falls; robust = loop means; never = track; '
       'auto = robust once the source is judged stationary from the estimate, else track.',
       choices=('paper', 'robust', 'never', 'auto')),
    _p('guidance.stationary_probability', 0.9,
       'stop_rule auto: stationary once the motion bank gives the stationary model more.',
       minimum=1e-6, maximum=0.999999),
    _p('guidance.stationary_speed', 0.02,
       'stop_rule auto (velocity estimate): stationary only below this speed (m/s).',
       minimum=1e-9, maximum=100.0),
    _p('guidance.stationary_chi2', 5.991,
       'stop_rule auto (velocity estimate): and v^T C^-1 v below this (2 dof; 5.991 = 95 %).',
       minimum=1e-6, maximum=1e6),
    _p('guidance.stop_patience', 5, 'robust: loops without a new best loop mean before stop.',
       minimum=1, maximum=1000),
    _p('guidance.stop_radius', 0.25,
       'stop_rule auto: and only with the switching point within this many s (the scale) '
       'of the estimate.', minimum=1e-3, maximum=100.0),
    _p('guidance.found_slope_chi2', 0.0,
       'stop_rule auto: and only if the readings of the last two loops show no '
       'slope (a plane fit) both significant (chi-square, 2 dof, above this) and steeper '
       'than the believed field has within found_radius of its peak; 0 = off.',
       minimum=0.0, maximum=1e6),
    _p('guidance.found_radius', 1.0,
       'found_slope_chi2: the distance from the peak (in loop radii u / omega) whose slope '
       'the readings may show and still be found.', minimum=1e-3, maximum=100.0),
    _p('guidance.found_level_sigma', 0.0,
       'stop_rule auto: and only if the loop just closed reads no lower than the best '
       'loop mean by more than a loop within found_radius of the believed peak can, plus '
       'this many standard errors of the two means (noise variance field.noise_variance); '
       '0 = off.', minimum=0.0, maximum=100.0),
    _p('guidance.resume_sigma', 0.0,
       'A stop is watched: held still, the readings are averaged in blocks of '
       'resume_window; a block below the highest since the stop by more than this many '
       'standard errors of the difference (field.noise_variance) means the source moved: '
       'guidance seeks again from where the agent is.  0 = off (a stop is final).',
       minimum=0.0, maximum=100.0),
    _p('guidance.resume_window', 50,
       'resume_sigma: readings per block (50 = 5 s at the 0.1 s measurement period).',
       minimum=2, maximum=100000),
    _p('guidance.slope_steering', 'none',
       'none = the strategy steers every loop; climb = a loop heads up the slope of the '
       'readings of the last two loops wherever that slope passes the found_slope_chi2 '
       'test (the agent is not at the peak, whatever the estimate says).',
       choices=('none', 'climb')),
    _p('guidance.slope_window_loops', 2,
       'slope_steering climb and zigzag_width slope: the loops whose readings the slope '
       'is fitted to (2 = the loop just driven and the one before); the found test always '
       'fits 2.', minimum=2, maximum=12),
    _p('guidance.refuted_estimate', 'follow',
       'slope_steering climb, where the slope does not steer: follow = the strategy steers; '
       'readings = a loop heads for the peak the readings imply (at most found_radius from '
       'their centroid) when the estimate lies farther from them than their level (above '
       'the lowest loop mean read) and slope allow a peak to be (at found_slope_chi2, the '
       'spread at most field.sigma) plus found_radius; such readings also outrank '
       'on_no_signal.',
       choices=('follow', 'readings')),
    _p('guidance.slope_near', 0.0,
       'slope_window_loops > 2: where the readings imply a peak within this many scales s '
       '(their level above the lowest loop mean read, the spread at most field.sigma; not '
       'the estimated background), the slope is fitted to 2 loops and zigzag_width slope '
       'is at its widest; 0 = off (the found test alone).',
       minimum=0.0, maximum=10.0),
    _p('guidance.slope_width_near', 'here',
       'zigzag_width slope with slope_near > 0: here = the widest zigzag only on the loops '
       'whose readings imply a peak within slope_near s; latched = from the first such loop '
       'on, until the next initial loop (the slope narrows the zigzag on the approach only).',
       choices=('here', 'latched')),
    _p('guidance.aim', 'estimate',
       'Where the loops head: estimate = the source estimate; lead = on the collision course '
       'with the estimated velocity across the line of sight (core.guidance.lead_point).',
       choices=('estimate', 'lead')),
    _p('guidance.lead_max_deg', 30.0, 'aim lead: the largest lead of the course (deg).',
       minimum=0.0, maximum=90.0),
    _p('guidance.control_period', 0.1, 'Period of the guidance command ticks (s).',
       minimum=1e-3, maximum=10.0),
    # peer seekers (guidance.method); defaults = tuned once on paper_stationary.yaml
    # (config/peers_tuned.yaml, docs/BENCHMARKS.md part 7)
    _p('mts.smoothing_samples', 11,
       "mts: readings in the centred moving average whose maximum marks a loop's "
       'switching point (1 = raw readings).', minimum=1, maximum=1001),
    _p('mts.stop_patience', 5,
       'mts: stop after this many loops without a new best loop maximum; 0 = never (track).',
       minimum=0, maximum=1000),
    _p('mts.reading_lag', 0.5,
       'mts: a reading enters the loop rule this long after its stamp (s): any transport '
       "delay up to it gives the batch's switching points.", minimum=0.0, maximum=60.0),
    _p('gdts.min_samples', 30,
       'gdts: fewest readings (the latest) the least-squares gradient plane is fitted to.',
       minimum=3, maximum=100000),
    _p('gdts.min_turn_deg', 30.0, 'gdts: smallest planned turn of a loop (deg).',
       minimum=0.0, maximum=359.0),
    _p('gdts.stop_patience', 5,
       'gdts: stop after this many loops without a new best loop-mean reading; 0 = never.',
       minimum=0, maximum=1000),
    _p('gdts.reading_lag', 0.5,
       'gdts: a reading enters the gradient fit and loop rule this long after its stamp (s): '
       "any transport delay up to it gives the batch's switching points.",
       minimum=0.0, maximum=60.0),
    _p('esc.dither_amplitude', 1.0, 'esc: dither amplitude a of omega = a w cos(w t) + ... '
       '(rad).', minimum=1e-3, maximum=3.14159),
    _p('esc.dither_frequency', 0.5, 'esc: dither frequency w (rad/s).',
       minimum=1e-3, maximum=100.0),
    _p('esc.gain', 10.0, 'esc: demodulation gain c of c xi sin(w t) (rad/s per field unit).',
       minimum=1e-6, maximum=1e6),
    _p('esc.highpass_cutoff', 1.0, 'esc: washout filter corner h, xi = s/(s+h) [z] (rad/s).',
       minimum=1e-4, maximum=100.0),
    _p('esc.reading', 'raw',
       'esc: the map J the law climbs: raw = the reading; log = ln(max(reading, '
       'esc.log_floor)), quadratic in the distance for a Gaussian field.',
       choices=('raw', 'log')),
    _p('esc.log_floor', 0.01, 'esc: floor of the reading before the log (field units).',
       minimum=1e-12, maximum=1e6),
    _p('fim_gradient.approach_weight', 1.5,
       'fim_gradient: weight beta of the unit vector to the estimate added to the unit '
       'gradient of tr J (0 = the pure information gradient).', minimum=0.0, maximum=1e6),
    _p('fim_gradient.heading_gain', 0.3,
       'fim_gradient: heading controller gain k, omega = k (theta_ref - theta) (1/s).',
       minimum=1e-3, maximum=1e3),
    _p('fim_gradient.stop_radius', 1.0,
       'fim_gradient: stop within this distance of the estimate (m); 0 = never (track).',
       minimum=0.0, maximum=1e6),
    _p('fim_gradient.stop_trace_p', 1.0,
       'fim_gradient: ... once tr(P) is at most this (m^2).', minimum=1e-9, maximum=1e12),
    # simulation
    _p('sim.measurement_period', 0.1, 'Sensor sampling period (s).', minimum=1e-3, maximum=10.0),
    _p('sim.duration', 600.0, 'Simulated run length (s).', minimum=0.1, maximum=1e6),
    _p('sim.seed', 0, 'Seed of the measurement noise.', minimum=0, maximum=2 ** 31 - 1),
]}


# Names a params file may still carry from an older release, and what they are now.
RENAMED: Dict[str, str] = {
    f'ekf.{leaf}': f'estimator.{leaf}' for leaf in (
        'filter', 'ukf_alpha', 'pf_particles', 'pf_seed', 'model', 'initial_estimate',
        'initial_variance', 'initial_velocity_variance', 'process_noise', 'max_step_m',
        'gate_sigma', 'weak_signal_sigma')}


def refuse_renamed(names: Iterable[str]) -> None:
    """Raise :class:`ParamError` naming the new name of the first renamed parameter given."""
    for name in sorted(names):
        if name in RENAMED:
            raise ParamError(f'parameter {name} was renamed {RENAMED[name]}: rename it in '
                             'the params file (the ekf.* settings configure every filter '
                             'and now live under estimator.*)')


def flatten(tree: Dict[str, Any], prefix: str = '') -> Dict[str, Any]:
    """Flatten nested dicts into dotted names, as the ROS parameter loader does."""
    out = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


class _RosYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading an exponent without a decimal point as a float."""


# YAML 1.1 (PyYAML) reads 1e-5 as text; ROS 2's params parser (and YAML 1.2) read a double
_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float', re.compile(r'^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def load_yaml(text):
    """
    Parse YAML (a string or a file) as ROS 2 reads a params file.

    ``yaml.safe_load`` but ``1e-5`` is the float 1e-05, as the nodes read it, not the
    string PyYAML's YAML 1.1 makes of it (it needs ``1.0e-5``): a params file or a
    ``--set`` value then means the same to ``batch`` as to the nodes.
    """
    return yaml.load(text, Loader=_RosYamlLoader)


def read_params_file(path: str, node_name: str = '/**') -> Dict[str, Any]:
    """Parameters from a ROS 2 params YAML: the ``/**`` section merged with ``node_name``'s."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            doc = load_yaml(f)
    except OSError as e:
        raise ParamError(f'cannot read params file {path}: {e.strerror}') from None
    except yaml.YAMLError as e:
        raise ParamError(f'params file {path} is not valid YAML: {e}') from None
    if not isinstance(doc, dict):
        raise ParamError(f'params file {path} must map node names to ros__parameters')
    values: Dict[str, Any] = {}
    for section in ('/**', node_name):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
            raise ParamError(f'params file {path}: section {section!r} needs ros__parameters')
        values.update(flatten(body['ros__parameters']))
    if not values:
        raise ParamError(f'params file {path} has no /** ros__parameters section')
    return values


def resolve(values: Dict[str, Any], names: Optional[Iterable[str]] = None,
            strict: bool = True) -> Dict[str, Any]:
    """Defaults overlaid with ``values``, each checked; unknown names are an error if strict."""
    names = list(PARAMS) if names is None else list(names)
    refuse_renamed(values)
    if strict:
        unknown = sorted(set(values) - set(PARAMS) - {'use_sim_time'})
        if unknown:
            raise ParamError(f'unknown parameter(s): {", ".join(unknown)}')
    out = {}
    for name in names:
        spec = PARAMS[name]
        out[name] = spec.check(values[name]) if name in values else spec.check(spec.default)
    return out


def load(path: str) -> Dict[str, Any]:
    """All core parameters from a params file, checked."""
    return resolve(read_params_file(path), strict=False)
