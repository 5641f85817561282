"""
Loop-switching guidance: the paper's switched-turn state machine (Section III-A).

The agent turns at a constant rate; at each switching point a direction ``d`` is chosen
(``est``/``info``/``joint``), the turn is reversed and the next switching point is where the
trajectory crosses the ray from that point along ``d``.  Switching is computed from the
geometry, never by watching for a sign change: on a circle turning towards ``d`` the
crossing comes after a turn of exactly ``2|alpha|`` (``alpha`` = angle from heading to
``d``), and after a full turn if the circle bends away.  A control tick that contains a
switch is split at the crossing and commanded with the time-averaged turn rate, so the
heading after the tick is exact and ``|alpha|`` does not drift loop after loop.

Switching modes:

- ``literal``: the paper's rule, always reverse (``min_turn_deg`` optionally bounds the
  planned arc from below so a direction along the heading cannot make it chatter);
- ``zigzag``: turn towards ``d`` and switch once the heading has passed ``d`` by
  ``zigzag_angle_deg`` (a bounded zigzag of guaranteed curvature per loop).

Stopping rules: ``paper`` (stop when the measurement at a switching point is lower than at
the previous one), ``robust`` (stop when the loop-mean measurement has not set a new best
for ``stop_patience`` loops), ``never`` (tracking) and ``auto`` (the robust rule, but only
once the source is judged stationary from the estimator's motion estimate,
:func:`judged_stationary`, and found: the switching point that closes the loop lies within
``stop_radius`` s of the estimate; a moving source, or one the estimator cannot judge, is
tracked).  Without the second test a field weaker than the prior stopped the agent early:
the estimate runs away from an agent that reads less than the model predicts, the agent
mills about 10-20 m from the source, its loop means stop improving, and the robust rule
fired there (amplitude x0.5: 3 of 5 seeds stopped 12-17 m out, the estimate 19-28 m off).
``found_slope_chi2`` (0 = off) adds a test of the data: the readings of the last two loops
must not slope towards a peak farther than ``found_radius`` loop radii
(:meth:`~LoopSwitchingGuidance.slope_refutes`), since an estimate that is wrong is still
where the agent circles; ``slope_steering: climb`` heads a loop up that slope wherever it
passes the test (:mod:`~srcseek_ros.core.loop_gradient`; docs/BENCHMARKS.md part 6,
"Session 7").  Where it does not pass, ``refuted_estimate: readings`` checks the estimate
against the same readings: their level and their (small) slope bound how far the peak can
be; an estimate beyond that bound by more than ``found_radius`` is refuted, and the loop
heads for the peak the readings imply (within ``found_radius`` of their centroid), not for
the estimate (:meth:`~LoopSwitchingGuidance.readings_target`; docs/BENCHMARKS.md part 6,
"Session 9").  ``slope_near`` (0 = off): where those readings, by their own level above the
lowest loop mean read, imply a peak within that many scales ``s``, the slope is fitted to
two loops whatever ``slope_window_loops`` says and ``zigzag_width: slope`` is at its widest
(:meth:`~LoopSwitchingGuidance.readings_near_peak`; "Session 10: arrival");
``slope_width_near: latched`` keeps it at its widest from the first such loop on, until the
next initial loop, so the slope narrows the zigzag on the approach only ("Session 21").

Scale-free settings (issue 10): ``scale`` names the problem's own length ``s`` (``sigma``:
the estimated spread, else the configured one; ``loop_radius``: ``u / omega``), against
which ``lambda_mode: scaled`` and ``zigzag_width: adaptive`` measure ``tr(P)``.  The
arrival cost: ``initial_loop: arc`` replaces the full initial loop by a turn of
``initial_arc_deg`` (0: the first switching point is the start), and ``zigzag_width:
adaptive`` (by ``tr(P)``) or ``bearing`` (by the bearing sd of the estimate seen from the
agent) narrows the zigzag's overshoot from ``zigzag_angle_deg`` (lost) towards
``zigzag_min_deg`` (confident) (:mod:`~srcseek_ros.core.zigzag_width`).  When the
estimator reports no signal above the noise, ``on_no_signal`` says what to do: ``chase``
(follow the estimate, as before), ``explore`` (loops along the direction to the prior
mean - the first estimate received - then on along the last direction, at the widest
zigzag) or ``hold`` (zero command until a signal).

Loops by stamps.  A measurement given with its stamp (``observe(z, t)``) belongs to the loop
whose stamped boundaries enclose it: loop k holds the samples stamped in ``[t_{k-1}, t_k)``,
``t_k`` the time of its switching point, whatever order or delay they arrive with.  The
stopping rule of a switching point is therefore decided once its loop is complete, when
the first sample stamped at or after ``t_k`` arrives; if it fires, the run converged at
``t_k`` (:attr:`converged_time`, :attr:`converging_event`).  The batch simulator and the
guidance node both feed stamps, so both apply this one rule.  The initial loop's
maximum is placed likewise at the turn the agent had at the reading's stamp (interpolated
between the ticks' headings), not at the turn when the reading arrives: a transport
delay no longer moves its switching point on by ``delay x omega``.  Without stamps
(``observe(z)``) a sample belongs to the loop in progress, made at the latest pose given
to :meth:`~LoopSwitchingGuidance.step`, and the rule is decided at the switch.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Callable, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from srcseek_ros.core.directions import (choose_direction, d_est, INFO_DIRECTIONS,
                                         LAMBDA_MODES, STRATEGIES)
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.information import FieldModel
from srcseek_ros.core.loop_gradient import (implied_distance, implied_offset,
                                            peak_distance_bound, PlaneFit, refutes_peak)
from srcseek_ros.core.pairing import plausible_range
from srcseek_ros.core.unicycle import Pose2D, propagate, wrap_angle
from srcseek_ros.core.zigzag_width import (bearing_sd, lost_share, overshoot,
                                           slope_bearing_sd, slope_heading_error,
                                           ZIGZAG_WIDTHS)

SWITCHING_MODES = ('literal', 'zigzag')
STOP_RULES = ('paper', 'robust', 'never', 'auto')
SCALES = ('sigma', 'loop_radius')
INITIAL_LOOPS = ('full', 'arc')
NO_SIGNAL_ACTIONS = ('chase', 'explore', 'hold')
AIMS = ('estimate', 'lead')
SLOPE_STEERINGS = ('none', 'climb')
REFUTED_ESTIMATES = ('follow', 'readings')
SLOPE_WIDTHS_NEAR = ('here', 'latched')   # slope_width_near
SLOPE_LOOPS = 2   # loops whose readings the slope tests fit: one zigzag period
MAX_SLOPE_WINDOW = 12   # slope_window_loops: at most this many loops' readings
SIGNAL_STATES = ('none', 'weak', 'ok')
TWO_PI = 2.0 * math.pi
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))   # 137.5 deg: search legs never repeat

POSE_HISTORY = 256   # ticks of pose kept to place stamped readings (25.6 s at 10 Hz)
INITIAL_LOOP = 'initial_loop'
SEEKING = 'seeking'
CONVERGED = 'converged'


@dataclass(frozen=True)
class GuidanceConfig:
    """Guidance settings (every one is a parameter in ``config/``)."""

    strategy: str = 'joint'
    lambda_mode: str = 'paper'
    lambda_c: float = 1.0
    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    switching: str = 'literal'
    min_turn_deg: float = 0.0
    zigzag_angle_deg: float = 60.0
    stop_rule: str = 'paper'
    stop_patience: int = 5
    max_switches_per_tick: int = 4
    info_direction: str = 'paper'
    scale: str = 'sigma'
    initial_loop: str = 'full'
    initial_arc_deg: float = 0.0
    zigzag_width: str = 'fixed'
    zigzag_min_deg: float = 20.0
    zigzag_c: float = 1.0
    zigzag_bearing_deg: float = 11.5
    zigzag_floor: float = 0.2
    stationary_probability: float = 0.9
    stationary_speed: float = 0.02
    stationary_chi2: float = 5.991
    on_no_signal: str = 'chase'
    stop_radius: float = 0.25
    aim: str = 'estimate'
    lead_max_deg: float = 30.0
    found_slope_chi2: float = 0.0
    found_radius: float = 1.0
    slope_steering: str = 'none'
    slope_window_loops: int = SLOPE_LOOPS
    refuted_estimate: str = 'follow'
    slope_near: float = 0.0
    slope_width_near: str = 'here'
    found_level_sigma: float = 0.0
    resume_sigma: float = 0.0
    resume_window: int = 50

    def __post_init__(self):
        checks = [
            (self.strategy in STRATEGIES, f'strategy must be one of {STRATEGIES}'),
            (self.lambda_mode in LAMBDA_MODES, f'lambda_mode must be one of {LAMBDA_MODES}'),
            (self.switching in SWITCHING_MODES,
             f'switching must be one of {SWITCHING_MODES}'),
            (self.stop_rule in STOP_RULES, f'stop_rule must be one of {STOP_RULES}'),
            (math.isfinite(self.lambda_c) and self.lambda_c > 0.0, 'lambda_c must be > 0'),
            (math.isfinite(self.speed) and self.speed > 0.0, 'speed must be > 0'),
            (math.isfinite(self.turn_rate) and self.turn_rate > 0.0, 'turn_rate must be > 0'),
            (self.initial_turn in (1, -1), 'initial_turn must be +1 (left) or -1 (right)'),
            (0.0 <= self.min_turn_deg < 360.0, 'min_turn_deg must be in [0, 360)'),
            (0.0 < self.zigzag_angle_deg < 180.0, 'zigzag_angle_deg must be in (0, 180)'),
            (self.stop_patience >= 1, 'stop_patience must be >= 1'),
            (self.max_switches_per_tick >= 1, 'max_switches_per_tick must be >= 1'),
            (self.info_direction in INFO_DIRECTIONS,
             f'info_direction must be one of {INFO_DIRECTIONS}'),
            (self.scale in SCALES, f'scale must be one of {SCALES}'),
            (self.initial_loop in INITIAL_LOOPS, f'initial_loop must be one of {INITIAL_LOOPS}'),
            (0.0 <= self.initial_arc_deg < 360.0, 'initial_arc_deg must be in [0, 360)'),
            (self.zigzag_width in ZIGZAG_WIDTHS, f'zigzag_width must be one of {ZIGZAG_WIDTHS}'),
            (0.0 < self.zigzag_min_deg <= self.zigzag_angle_deg,
             'zigzag_min_deg must be in (0, zigzag_angle_deg]'),
            (math.isfinite(self.zigzag_c) and self.zigzag_c > 0.0, 'zigzag_c must be > 0'),
            (0.01 <= self.zigzag_bearing_deg <= 90.0,
             'zigzag_bearing_deg must be in [0.01, 90]'),
            (0.0 <= self.zigzag_floor <= 10.0, 'zigzag_floor must be in [0, 10]'),
            (0.0 < self.stationary_probability < 1.0,
             'stationary_probability must be in (0, 1)'),
            (math.isfinite(self.stationary_speed) and self.stationary_speed > 0.0,
             'stationary_speed must be > 0'),
            (math.isfinite(self.stationary_chi2) and self.stationary_chi2 > 0.0,
             'stationary_chi2 must be > 0'),
            (self.on_no_signal in NO_SIGNAL_ACTIONS,
             f'on_no_signal must be one of {NO_SIGNAL_ACTIONS}'),
            (math.isfinite(self.stop_radius) and self.stop_radius > 0.0,
             'stop_radius must be > 0'),
            (self.aim in AIMS, f'aim must be one of {AIMS}'),
            (0.0 <= self.lead_max_deg <= 90.0, 'lead_max_deg must be in [0, 90]'),
            (math.isfinite(self.found_slope_chi2) and self.found_slope_chi2 >= 0.0,
             'found_slope_chi2 must be finite and >= 0 (0 = off)'),
            (math.isfinite(self.found_radius) and self.found_radius > 0.0,
             'found_radius must be > 0'),
            (self.slope_steering in SLOPE_STEERINGS,
             f'slope_steering must be one of {SLOPE_STEERINGS}'),
            (self.slope_steering == 'none' or self.found_slope_chi2 > 0.0,
             'slope_steering climb needs found_slope_chi2 > 0 (the slope test it uses)'),
            (SLOPE_LOOPS <= self.slope_window_loops <= MAX_SLOPE_WINDOW,
             f'slope_window_loops must be in [{SLOPE_LOOPS}, {MAX_SLOPE_WINDOW}]'),
            (self.zigzag_width != 'slope' or self.found_slope_chi2 > 0.0,
             'zigzag_width slope needs found_slope_chi2 > 0 (the slope test it uses)'),
            (self.refuted_estimate in REFUTED_ESTIMATES,
             f'refuted_estimate must be one of {REFUTED_ESTIMATES}'),
            (self.refuted_estimate == 'follow' or self.slope_steering == 'climb',
             'refuted_estimate readings needs slope_steering climb (the window it uses)'),
            (math.isfinite(self.slope_near) and 0.0 <= self.slope_near <= 10.0,
             'slope_near must be in [0, 10] (0 = off)'),
            (self.slope_width_near in SLOPE_WIDTHS_NEAR,
             f'slope_width_near must be one of {SLOPE_WIDTHS_NEAR}'),
            (self.slope_width_near == 'here' or (self.slope_near > 0.0
                                                 and self.zigzag_width == 'slope'),
             'slope_width_near latched needs slope_near > 0 and zigzag_width slope'),
            (math.isfinite(self.found_level_sigma) and 0.0 <= self.found_level_sigma <= 100.0,
             'found_level_sigma must be in [0, 100] (0 = off)'),
            (math.isfinite(self.resume_sigma) and 0.0 <= self.resume_sigma <= 100.0,
             'resume_sigma must be in [0, 100] (0 = off)'),
            (isinstance(self.resume_window, int) and 2 <= self.resume_window <= 100000,
             'resume_window must be an integer in [2, 100000]'),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f'guidance {message}')


def judged_stationary(stationary_probability: Optional[float] = None, velocity=None,
                      velocity_cov=None, probability: float = 0.9, max_speed: float = 0.02,
                      chi2: float = 5.991) -> bool:
    """
    Whether the estimator's own motion estimate says the source stands still.

    A motion-model bank's probability of the stationary model above ``probability``
    decides; else a velocity estimate that is insignificant: ``v^T C^-1 v`` under the
    chi-square bound ``chi2`` (2 degrees of freedom; 5.991 = 95 %) *and* ``|v|`` under
    ``max_speed``.  With neither (an estimator without a motion estimate) nothing is
    judged: False, so the source is tracked.
    """
    if stationary_probability is not None and math.isfinite(stationary_probability):
        return stationary_probability > probability
    if velocity is None or velocity_cov is None:
        return False
    v = np.asarray(velocity, dtype=float).reshape(2)
    c = np.asarray(velocity_cov, dtype=float).reshape(2, 2)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(c))):
        return False
    if math.hypot(v[0], v[1]) >= max_speed:
        return False
    try:
        m2 = float(v @ np.linalg.solve(c, v))
    except np.linalg.LinAlgError:
        return False
    return 0.0 <= m2 < chi2


@dataclass(frozen=True)
class FieldParameters:
    """
    A field estimate as guidance takes it (the estimator's ``field_estimate()`` is one too).

    ``amplitude`` (field units), ``sigma`` (m), ``background`` (field units) and their
    standard deviations (0 = known, not part of the estimated state).
    """

    amplitude: float
    sigma: float
    background: float = 0.0
    amplitude_sd: float = 0.0
    sigma_sd: float = 0.0
    background_sd: float = 0.0
    anisotropy: tuple = (0.0, 0.0)
    anisotropy_sd: tuple = (0.0, 0.0)


def lead_point(agent, estimate, velocity, speed: float, max_deg: float) -> tuple:
    """
    Return the estimate turned about the agent onto the collision course with the source.

    A constant-bearing course meets a source moving at ``velocity`` when the agent's speed
    across the line of sight equals the source's: the course leads the line of sight by
    ``asin(v_t / speed)``, ``v_t`` the velocity across it, whatever the velocity along it.
    That matters here: along the line of sight the velocity is not observable while the
    agent closes in (a source farther than estimated looks like one moving away; the motion
    bank's velocity carries that error), across it it is (the bearing drifts).  The lead
    is capped at ``max_deg``; returns the point at the estimate's distance on that course.
    """
    ax, ay = float(agent[0]), float(agent[1])
    rx, ry = float(estimate[0]) - ax, float(estimate[1]) - ay
    dist = math.hypot(rx, ry)
    vx, vy = float(velocity[0]), float(velocity[1])
    if dist == 0.0 or not (math.isfinite(vx) and math.isfinite(vy)) or max_deg <= 0.0:
        return (float(estimate[0]), float(estimate[1]))
    lx, ly = rx / dist, ry / dist
    across = (-ly * vx + lx * vy) / speed
    limit = math.sin(math.radians(min(max_deg, 90.0)))
    sin_lead = min(max(across, -limit), limit)
    cos_lead = math.sqrt(1.0 - sin_lead * sin_lead)
    dx = cos_lead * lx - sin_lead * ly
    dy = cos_lead * ly + sin_lead * lx
    return (ax + dist * dx, ay + dist * dy)


def believed_field(field: GaussianField, estimate=None) -> GaussianField:
    """
    Return the field guidance works with: ``field`` with the estimated amplitude, spread.

    ``estimate`` (the estimator's ``field_estimate()``: ``amplitude``, ``sigma``,
    ``background``) replaces the configured values; its background adds to the known
    noise bias (both shift every reading alike).  ``None``: ``field`` as configured.
    """
    if estimate is None:
        return field
    return GaussianField(float(estimate.amplitude), float(estimate.sigma),
                         field.noise_variance,
                         field.noise_bias + float(getattr(estimate, 'background', 0.0)))


def measurement_range(field: GaussianField, estimate=None, n_sigma: float = 20.0):
    """
    Return ``[lo, hi]``: readings the believed field can produce, widened by ``n_sigma`` sd.

    Without an estimate: ``[mu_v - n sd, A + mu_v + n sd]`` of the configured model
    (:func:`~srcseek_ros.core.pairing.plausible_range`).  With one, its amplitude and
    background (each widened by 3 of its own sd) replace the configured values, so a field
    stronger than the prior is not refused for being strong.  ``n_sigma`` 0: no bound.
    """
    if estimate is None or n_sigma <= 0.0:
        return plausible_range(field, n_sigma)
    sd_v = math.sqrt(field.noise_variance)
    a = float(estimate.amplitude) + 3.0 * float(getattr(estimate, 'amplitude_sd', 0.0))
    b = float(getattr(estimate, 'background', 0.0))
    sd_b = 3.0 * float(getattr(estimate, 'background_sd', 0.0))
    lo = field.noise_bias + min(0.0, b - sd_b) - n_sigma * sd_v
    return lo, field.noise_bias + b + sd_b + a + n_sigma * sd_v


def field_model(field: GaussianField, estimate=None) -> FieldModel:
    """Return the information model: the believed field with the estimate's deviations."""
    f = believed_field(field, estimate)
    sd = (lambda name: float(getattr(estimate, name, 0.0) or 0.0)) if estimate else (
        lambda name: 0.0)
    shape = tuple(getattr(estimate, 'anisotropy', (0.0, 0.0))) if estimate else (0.0, 0.0)
    shape_sd = tuple(getattr(estimate, 'anisotropy_sd', (0.0, 0.0))) if estimate \
        else (0.0, 0.0)
    return FieldModel(f.amplitude, f.sigma, f.noise_variance, f.noise_bias - field.noise_bias,
                      sd('amplitude_sd'), sd('sigma_sd'), sd('background_sd'), shape, shape_sd)


# The optional parts of an estimate, as set_estimate's keyword and the estimator's name.
_OPTIONAL_INPUTS = (('field', 'field_estimate'), ('velocity', 'velocity'),
                    ('velocity_cov', 'velocity_covariance'),
                    ('stationary_probability', 'stationary_probability'),
                    ('signal', 'signal_state'))


_FLOAT64 = np.dtype(np.float64)


def _getter(estimator, name: str) -> Callable[[], object]:
    """Return what reads ``name``: its bound method, else a reader of the attribute (or None)."""
    value = getattr(estimator, name, None)
    if callable(value):
        return value
    return lambda: getattr(estimator, name, None)


def estimator_reader(estimator) -> Callable[[], dict]:
    """
    Return a function giving :func:`estimator_inputs` of ``estimator`` at each call.

    The estimator's methods are looked up once, not at every measurement (the batch
    simulator hands guidance an estimate after every one).
    """
    position_xy = estimator.position_xy
    trace = estimator.trace_position_covariance
    field, velocity, velocity_cov, stationary, signal = (
        _getter(estimator, name) for _, name in _OPTIONAL_INPUTS)
    ndarray = np.ndarray
    f64 = _FLOAT64

    def read() -> dict:
        # Unrolled (the same calls in the same order as the keys of _OPTIONAL_INPUTS): it
        # runs after every measurement.
        position = position_xy()
        trace_p = trace()
        cov = estimator.position_covariance
        if type(cov) is not ndarray or cov.shape != (2, 2) or cov.dtype is not f64:
            # (a 2x2 float array is taken as is; a float64 dtype object other than numpy's
            # own is converted to the same values)
            cov = np.asarray(cov, dtype=float)[:2, :2]
        return {'position': position, 'trace_p': trace_p, 'covariance': cov,
                'field': field(), 'velocity': velocity(), 'velocity_cov': velocity_cov(),
                'stationary_probability': stationary(), 'signal': signal()}

    return read


def estimator_inputs(estimator) -> dict:
    """
    Keyword arguments of :meth:`LoopSwitchingGuidance.set_estimate` from a core estimator.

    Optional parts (field estimate, velocity, stationary probability, signal state) are
    asked for only where the estimator provides them (a method is called, an attribute or
    property read); absent ones stay ``None``.
    """
    return estimator_reader(estimator)()


@dataclass(frozen=True)
class SwitchEvent:
    """One switching point: where, which direction was chosen, and why."""

    time: float
    loop: int
    position: tuple
    heading: float
    direction: tuple
    lam: float
    alpha: float
    planned_turn: float
    turn_sign: int
    measurement: float
    estimate: tuple
    trace_p: float
    fallback: bool


@dataclass
class Command:
    """Velocity command for the next control tick."""

    v: float
    omega: float
    events: Sequence[SwitchEvent] = ()


class TurningMethod(Protocol):
    """A loop method as :func:`turn_tick` drives it."""

    planned_turn: float
    turn_sign: int

    @property
    def converged(self) -> bool:
        """Whether the stopping rule has fired."""

    def _switch(self, t: float, at: Pose2D, yaw_unwrapped: float) -> SwitchEvent:
        """Switch at ``t`` at pose ``at``: set the next turn sign and planned turn."""


def turn_tick(method: TurningMethod, t: float, pose: Pose2D, dt: float, speed: float,
              turn_rate: float, yaw_unwrapped: float, turned: float,
              max_switches: float = math.inf, hold: bool = False) -> Command:
    """
    Turn at ``turn_rate`` until ``method.planned_turn``; split the tick at each switch.

    ``turned`` (rad) is the turn of the loop in progress at ``pose`` (time ``t``).  Where
    the planned turn falls inside the tick, the method switches (``method._switch``) at the
    exact crossing, computed on the circle, and the rest of the tick turns the new way;
    the tick is commanded with the time-averaged turn rate, so the heading after it is
    exact.  At most ``max_switches`` switches a tick; ``hold`` keeps turning without one.
    A switch that stops the method ends the tick with a zero command.
    """
    w = turn_rate
    events: list = []
    left = dt
    turn_integral = 0.0
    virtual = pose
    yaw_virtual = yaw_unwrapped
    while left > 0.0:
        needed = (method.planned_turn - turned) / w
        if needed >= left or len(events) >= max_switches or hold:
            turn_integral += method.turn_sign * left
            break
        needed = max(needed, 0.0)
        virtual = propagate(virtual, speed, method.turn_sign * w, needed)
        yaw_virtual += method.turn_sign * w * needed
        turn_integral += method.turn_sign * needed
        left -= needed
        events.append(method._switch(t + dt - left, virtual, yaw_virtual))
        if method.converged:
            return Command(0.0, 0.0, events)
        turned = 0.0
    return Command(speed, w * turn_integral / dt if dt > 0 else 0.0, events)


class LoopSwitchingGuidance:
    """The switched-turn state machine; feed it poses, measurements and estimates."""

    def __init__(self, field: GaussianField, config: GuidanceConfig = GuidanceConfig()):
        self.field = field
        self.config = config
        self._stamped = False  # measurements come with stamps (kept across reset)
        self.anchor: Optional[tuple] = None   # the first estimate received: the prior mean
        self.covariance = None
        self.field_estimate = None
        self.velocity = None
        self.velocity_cov = None
        self.stationary_probability: Optional[float] = None
        self.signal: Optional[str] = None
        # found_slope_chi2: where the agent was (t, x, y) at recent ticks, and the origin of
        # the readings' plane fits (the first pose: small coordinates, kept across reset)
        self._poses: deque = deque(maxlen=POSE_HISTORY)
        self._fit_origin: Optional[tuple] = None
        self.found_refusals = 0   # stops the readings' slope refused (kept across reset)
        self.level_refusals = 0   # stops the readings' level refused (kept across reset)
        self.resumes = 0          # stops left because the readings fell (kept across reset)
        self.climbs = 0           # loops steered up the readings' slope (kept across reset)
        self.refutations = 0      # loops steered to the readings' peak (refuted_estimate)
        # the lowest mean reading of a completed loop: the background is no higher (kept
        # across reset; refuted_estimate)
        self.lowest_loop_mean = math.inf
        self.reset()

    def reset(self) -> None:
        """Start over with the initial loop."""
        self.state = INITIAL_LOOP
        self.loop = 0
        self.turn_sign = self.config.initial_turn
        self.planned_turn = math.inf
        self.direction: Optional[np.ndarray] = None
        self.origin: Optional[tuple] = None
        self.estimate = None
        self.trace_p = math.inf
        self.last_z = math.nan
        self.last_event: Optional[SwitchEvent] = None
        self.stop_reason = ''
        self._yaw_unwrapped = None
        self._last_yaw = None
        self._yaw_ref = 0.0
        # (t, unwrapped yaw, commanded turn rate) of the initial loop's ticks: a stamped
        # reading's turn is the turn at its stamp, not at its arrival (:meth:`_turned_at`)
        self._ticks: List[tuple] = []
        self._max_z = -math.inf
        self._max_turn = 0.0
        self._loop_sum = 0.0
        self._loop_n = 0
        self._best_loop_mean = -math.inf
        self._best_loop_n = 0
        self._last_loop_mean = math.nan   # the loop just closed (found_level_sigma)
        self._last_loop_n = 0
        self._no_improve = 0
        self._prev_switch_z = None
        self._open: List[SwitchEvent] = []  # switching points whose loop is not complete
        self._last_t = -math.inf
        self.converged_time: Optional[float] = None
        self.converging_event: Optional[SwitchEvent] = None
        # resume_sigma: the readings held still since the stop, in blocks of resume_window
        self._hold_sum = 0.0
        self._hold_n = 0
        self._hold_best = -math.inf
        self._resume_due = False
        self._explore_out: Optional[np.ndarray] = None
        self._explore_leg = 0
        self._loop_fit: Optional[PlaneFit] = None   # readings of the loop in progress
        # of the last loops: the found test fits SLOPE_LOOPS, climbing and the slope width
        # slope_window_loops
        self._recent_fits: deque = deque(maxlen=int(self.config.slope_window_loops))
        # slope_width_near latched: the readings have implied a peak within slope_near
        self._near_seen = False

    # -- inputs --------------------------------------------------------------------------
    def set_estimate(self, position: tuple, trace_p: float, covariance=None, field=None,
                     velocity=None, velocity_cov=None, signal: Optional[str] = None,
                     stationary_probability: Optional[float] = None) -> None:
        """
        Latest source estimate ``(x, y)``, ``tr(P)`` of its position block, and the rest.

        Optional (``None``: not provided, behave as with the position alone): the 2x2
        position ``covariance`` (d_optimal), the ``field`` estimate (amplitude, sigma,
        background and their ``*_sd``: the believed field and the augmented state), the
        source ``velocity`` and its covariance and the motion bank's
        ``stationary_probability`` (stop rule ``auto``), and the estimator's ``signal``
        state (``none``/``weak``/``ok``: ``on_no_signal``).
        """
        if signal is not None and signal not in SIGNAL_STATES:
            raise ValueError(f'signal must be one of {SIGNAL_STATES}, got {signal!r}')
        if field is not None and field is not self.field_estimate:
            field_model(self.field, field)   # raises ValueError on a nonsense estimate
        self.estimate = position
        self.trace_p = trace_p
        if self.anchor is None:
            self.anchor = (float(position[0]), float(position[1]))
        self.covariance = covariance
        self.field_estimate = field
        self.velocity = velocity
        self.velocity_cov = velocity_cov
        self.signal = signal
        self.stationary_probability = stationary_probability

    @property
    def scale(self) -> float:
        """Return the problem's own length ``s`` (m): estimated spread, or the loop radius."""
        if self.config.scale == 'loop_radius':
            return self.config.speed / self.config.turn_rate
        return believed_field(self.field, self.field_estimate).sigma

    def zigzag_angle(self, trace_p: float, agent=None, estimate=None,
                     direction=None) -> float:
        """
        Overshoot past ``d`` (rad) by ``zigzag_width`` (:mod:`~srcseek_ros.core.zigzag_width`).

        ``bearing`` needs the ``agent`` position and the ``estimate`` (with the latest
        covariance), ``slope`` the steering ``direction`` (and the readings of the loop
        just driven, :meth:`slope_bearing`); without them the zigzag is at its widest.
        """
        cfg = self.config
        if cfg.zigzag_width == 'fixed':
            return math.radians(cfg.zigzag_angle_deg)
        bearing = None
        if cfg.zigzag_width == 'bearing' and agent is not None and estimate is not None:
            bearing = bearing_sd(agent, estimate, self.covariance, trace_p,
                                 cfg.zigzag_floor * self.scale)
        elif cfg.zigzag_width == 'slope' and direction is not None:
            bearing = self.slope_bearing(direction)
        lost = lost_share(cfg.zigzag_width, trace_p, self.scale, cfg.zigzag_c, bearing,
                          math.radians(cfg.zigzag_bearing_deg))
        return overshoot(cfg.zigzag_min_deg, cfg.zigzag_angle_deg, lost)

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """
        Take in a measurement stamped ``t`` (``None``: made at the latest pose given to step).

        ``t`` assigns the sample to its loop (module docstring) and, in the initial loop,
        to the turn the agent had at ``t`` (:meth:`_turned_at`); samples must come in
        stamp order (one older than the previous is ignored by the stopping rule).
        """
        if not math.isfinite(z):
            return
        if t is not None:
            self._stamped = True
            if t < self._last_t:
                return
            self._last_t = t
            while self._open and t >= self._open[0].time:
                self._close_loop(self._open.pop(0))
                if self.state == CONVERGED:
                    return
        if self.state == CONVERGED:
            self._watch_hold(z)
            return
        self.last_z = z
        self._loop_sum += z
        self._loop_n += 1
        if self.config.found_slope_chi2 > 0.0:
            self._add_reading(z, t)
        if self.state == INITIAL_LOOP and self._yaw_unwrapped is not None \
                and self.config.initial_loop == 'full':
            turned = self._turned() if t is None else self._turned_at(t)
            if turned <= TWO_PI and z > self._max_z:
                self._max_z = z
                self._max_turn = max(turned, 0.0)
                self.planned_turn = TWO_PI + self._max_turn

    def reconfigure(self, config: GuidanceConfig) -> None:
        """
        Adopt new settings from the next switching point on.

        The loop in progress keeps its planned turn; loop speed, turn rate and the initial
        turn sense cannot change while running (they shape the loop being driven).
        """
        if (config.speed, config.turn_rate, config.initial_turn) != (
                self.config.speed, self.config.turn_rate, self.config.initial_turn):
            raise ValueError('guidance speed, turn_rate and initial_turn cannot change '
                             'while running')
        if config.slope_window_loops != self._recent_fits.maxlen:
            self._recent_fits = deque(self._recent_fits, maxlen=int(config.slope_window_loops))
        self.config = config

    @property
    def converged(self) -> bool:
        """Whether the stopping rule has fired (and the agent holds still)."""
        return self.state == CONVERGED

    @property
    def watches_hold(self) -> bool:
        """Whether a stop is watched (``resume_sigma`` > 0): the run goes on after it."""
        return self.config.resume_sigma > 0.0

    @property
    def resume_due(self) -> bool:
        """Whether the readings held still since the stop fell: seek again (:meth:`resume`)."""
        return self.state == CONVERGED and self._resume_due

    def _watch_hold(self, z: float) -> None:
        """
        ``resume_sigma``: take in a reading held still since the stop.

        Held still at a still source the readings keep one level; at a source that moves
        they fall as it leaves.  In blocks of ``resume_window`` readings: a block mean
        below the highest since the stop by more than ``resume_sigma`` standard errors of
        the difference (``sqrt(2 R / window)``, noise variance R of the model) makes the
        resume due: the stop was on a source that moves, which the stop rule is to track.
        """
        cfg = self.config
        if cfg.resume_sigma <= 0.0 or self._resume_due:
            return
        self._hold_sum += z
        self._hold_n += 1
        if self._hold_n < cfg.resume_window:
            return
        mean = self._hold_sum / self._hold_n
        self._hold_sum, self._hold_n = 0.0, 0
        se = math.sqrt(2.0 * self.field.noise_variance / cfg.resume_window)
        if mean > self._hold_best:
            self._hold_best = mean
        elif self._hold_best - mean > cfg.resume_sigma * se:
            self._resume_due = True

    def resume(self) -> None:
        """Leave a stop: a new initial loop where the agent is, the estimate kept."""
        estimate, trace_p = self.estimate, self.trace_p
        self.reset()
        self.estimate, self.trace_p = estimate, trace_p
        self.resumes += 1

    # -- the tick ------------------------------------------------------------------------
    def _turned(self) -> float:
        return self.turn_sign * (self._yaw_unwrapped - self._yaw_ref)

    def _turned_at(self, t: float) -> float:
        """
        Turn of the initial loop at time ``t`` (a reading's stamp), from the ticks' headings.

        Linear between ticks (a tick's turn rate is constant); before the first tick the
        first tick's turn, after the latest on at that tick's commanded rate.  Ticks older
        than ``t`` but the one before it are dropped (readings come in stamp order).
        """
        ticks = self._ticks
        if not ticks:
            return self._turned()
        while len(ticks) > 1 and ticks[1][0] <= t:
            ticks.pop(0)
        t0, yaw0, w0 = ticks[0]
        if t <= t0:
            yaw = yaw0
        elif len(ticks) == 1:
            yaw = yaw0 + w0 * (t - t0)
        else:
            t1, yaw1, _ = ticks[1]
            yaw = yaw0 + (yaw1 - yaw0) * (t - t0) / (t1 - t0)
        return self.turn_sign * (yaw - self._yaw_ref)

    def _track_yaw(self, yaw: float) -> None:
        if self._yaw_unwrapped is None:
            self._yaw_unwrapped = yaw
            self._yaw_ref = yaw
        else:
            self._yaw_unwrapped += wrap_angle(yaw - self._last_yaw)
        self._last_yaw = yaw

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds, starting at ``pose`` at time ``t``."""
        if self.state == CONVERGED:
            if not self._resume_due:
                return Command(0.0, 0.0)
            self.resume()
        self._track_yaw(pose.yaw)
        if self.config.found_slope_chi2 > 0.0:
            self._poses.append((t, pose.x, pose.y))
        if self.signal == 'none' and self.config.on_no_signal == 'hold':
            return Command(0.0, 0.0)
        if self.state == INITIAL_LOOP and self.origin is None:
            self.origin = pose.xy
            if self.config.initial_loop == 'arc':
                self.planned_turn = math.radians(self.config.initial_arc_deg)
            elif self.planned_turn == math.inf:
                self.planned_turn = TWO_PI
        cfg = self.config
        # An initial arc ends no sooner than the first estimate: its direction needs one.
        wait = self.state == INITIAL_LOOP and cfg.initial_loop == 'arc' and self.estimate is None
        yaw = self._yaw_unwrapped
        command = turn_tick(self, t, pose, dt, cfg.speed, cfg.turn_rate, yaw, self._turned(),
                            cfg.max_switches_per_tick, wait)
        if self.state == INITIAL_LOOP and cfg.initial_loop == 'full':
            self._ticks.append((t, yaw, command.omega))
        else:
            self._ticks.clear()
        return command

    # -- switching -----------------------------------------------------------------------
    def _close_loop(self, event: SwitchEvent) -> None:
        """Decide the stop rule of the loop ending at switching point ``event`` (complete)."""
        if self._loop_fit is not None:
            if self._loop_fit.n:
                self.lowest_loop_mean = min(self.lowest_loop_mean,
                                            self._loop_fit.sz / self._loop_fit.n)
            self._recent_fits.append(self._loop_fit)
            self._loop_fit = None
        stop = self._stop_check(event)
        self._loop_sum = 0.0
        self._loop_n = 0
        if stop:
            self.state = CONVERGED
            self.converged_time = event.time
            self.converging_event = event
            self._open.clear()

    def _stop_check(self, event: SwitchEvent) -> bool:
        rule = self.config.stop_rule
        if rule == 'paper':
            z = self.last_z
            prev = self._prev_switch_z
            self._prev_switch_z = z
            if prev is not None and z < prev:
                self.stop_reason = f'measurement at switching point fell ({z:.3f} < {prev:.3f})'
                return True
            return False
        if rule == 'auto':
            robust = self._robust_stop()
            if robust and not (self.judged_stationary() and self.found(event)):
                self.stop_reason = ''
                return False
            if robust and self.slope_refutes():
                self.found_refusals += 1
                self.stop_reason = ''
                return False
            if robust and self.level_refutes():
                self.level_refusals += 1
                self.stop_reason = ''
                return False
            return robust
        if rule == 'robust':
            return self._robust_stop()
        return False

    def found(self, event: SwitchEvent) -> bool:
        """Stop rule ``auto``: the switching point ``event`` is within ``stop_radius`` s."""
        if event.estimate is None:
            return False
        return (math.dist(event.position, event.estimate)
                <= self.config.stop_radius * self.scale)

    def slope_refutes(self) -> bool:
        """
        ``found_slope_chi2``: the readings of the last two loops slope too much to be found.

        A plane through them (:mod:`~srcseek_ros.core.loop_gradient`) with a slope that is
        significant (chi-square above ``found_slope_chi2``, noise variance R of the model)
        and, against the readings' level above the estimated background, implies a peak
        farther than ``found_radius`` loop radii: the agent is not at the source, whatever
        the estimate says.  Off (0): False.
        """
        cfg = self.config
        if cfg.found_slope_chi2 <= 0.0 or not self._recent_fits:
            return False
        window = PlaneFit(self._fit_origin)
        for fit in list(self._recent_fits)[-SLOPE_LOOPS:]:
            window.merge(fit)
        return self._window_refutes(window)

    def level_refutes(self) -> bool:
        """
        ``found_level_sigma``: the loop just closed reads too far below the best to be found.

        A loop of radius ``rho`` (``u / omega``) centred ``d`` = ``found_radius`` loop radii
        from the peak of the believed field (amplitude ``A``, spread ``sigma``) reads on
        average ``A exp(-r^2 / (2 sigma^2))``, ``r^2 = d^2 + rho^2`` (to first order in
        ``rho / sigma``; an anisotropic field's steepest axis); the best loop mean read is
        at most the peak.  A loop mean below the best by more than
        ``A (1 - exp(-r^2 / (2 sigma^2)))`` plus ``found_level_sigma`` standard errors of the
        two means (noise variance R of the model) was driven away from the peak the agent
        passed: the estimate it circles is not the source, whatever its slope shows.  This
        is the weak field's case: too little slope across two loops to be significant, a
        level fallen clearly over a few (amplitude x 0.25, seed 53: stopped 4.6 m out,
        docs/BENCHMARKS.md part 6, "Session 18").  Off (0): False.
        """
        cfg = self.config
        n_last, n_best = self._last_loop_n, self._best_loop_n
        if cfg.found_level_sigma <= 0.0 or n_last == 0 or n_best == 0:
            return False
        field = believed_field(self.field, self.field_estimate)
        loop_radius = cfg.speed / cfg.turn_rate
        reach2 = (cfg.found_radius ** 2 + 1.0) * loop_radius ** 2
        # the steepest axis of an anisotropic field: sigma^2 exp(-rho)
        rho = math.hypot(*tuple(getattr(self.field_estimate, 'anisotropy', (0.0, 0.0))))
        allowed = field.amplitude * -math.expm1(
            -reach2 * math.exp(rho) / (2.0 * field.sigma ** 2))
        se = math.sqrt(self.field.noise_variance * (1.0 / n_last + 1.0 / n_best))
        return self._best_loop_mean - self._last_loop_mean > allowed + cfg.found_level_sigma * se

    def _window_refutes(self, window: PlaneFit) -> bool:
        """:func:`refutes_peak` of ``window`` with the believed field and the config's test."""
        cfg = self.config
        field = believed_field(self.field, self.field_estimate)
        radius = cfg.found_radius * cfg.speed / cfg.turn_rate
        shape = tuple(getattr(self.field_estimate, 'anisotropy', (0.0, 0.0)))
        return refutes_peak(window, self.field.noise_variance, field.noise_bias, field.sigma,
                            radius, cfg.found_slope_chi2, shape)

    def _uphill(self) -> Optional[np.ndarray]:
        """
        ``slope_steering: climb``: the readings' uphill direction, where they refute a peak.

        The plane through the readings of the loop just driven and the one before (one
        zigzag period): where its slope passes :meth:`slope_refutes`' test the agent is
        not near the peak and the readings alone say which way it lies; the loop heads up
        the slope instead of along the strategy's direction.  ``None``: no clear slope.
        """
        window = self._slope_window()
        if window is None or not self._window_refutes(window):
            return None
        s = window.solve()
        norm = math.hypot(s[0], s[1])
        return np.array([s[0] / norm, s[1] / norm])

    def readings_target(self) -> Optional[tuple]:
        """
        ``refuted_estimate: readings``: the readings' peak, where they refute the estimate.

        The window of :meth:`_uphill` (the loop just driven and the ones before) bounds
        how far the peak can be (:func:`~srcseek_ros.core.loop_gradient.peak_distance_bound`
        at the found test's chi-square), with the believed spread, at most the configured
        one (an estimated spread that runs away to a flat field would bound nothing), and
        the level above the lowest loop mean read so far, not above the estimated
        background: the field is positive, so that is at most the level above the true
        background, and near a weak peak the estimate rose to the readings and hid them,
        far out it fell below them and passed noise for a level (sigma x 0.5, seed 8).
        An estimate farther than that bound plus ``found_radius`` loop radii from the
        readings' centroid is refuted: then the peak the readings imply
        (:func:`~srcseek_ros.core.loop_gradient.implied_offset` from the centroid, at most
        the bound away), else ``None`` (the estimate steers).
        """
        cfg = self.config
        window = self._slope_window()
        if window is None or self.estimate is None:
            return None
        sigma, shape = self._readings_spread()
        offset = self.lowest_loop_mean
        bound = peak_distance_bound(window, self.field.noise_variance, offset, sigma,
                                    cfg.found_slope_chi2, shape)
        radius = cfg.found_radius * cfg.speed / cfg.turn_rate
        centroid = window.centroid()
        if bound is None or math.dist(centroid, self.estimate) <= bound + radius:
            return None
        ox, oy = implied_offset(window, offset, sigma, shape)
        length = math.hypot(ox, oy)
        if length > bound:
            ox, oy = ox * bound / length, oy * bound / length
        return centroid[0] + ox, centroid[1] + oy

    def _slope_window(self) -> Optional[PlaneFit]:
        """
        Return the plane fit of the loop just driven and the ones before (``None``: none).

        ``slope_window_loops`` loops in all (2: the loop just driven and the one before,
        one zigzag period); more average the slope's direction over a longer path, but
        not with ``slope_near`` where they imply a peak within ``slope_near`` s
        (:meth:`readings_near_peak`): there the slope turns along the path, and the
        window is two loops.
        """
        return self._slope_window_near()[0]

    def _slope_window_near(self) -> Tuple[Optional[PlaneFit], bool]:
        """Return :meth:`_slope_window` and whether the readings imply a peak within reach."""
        if self._loop_fit is None:
            return None, False
        window = self._window(int(self.config.slope_window_loops))
        if self.readings_near_peak(window):
            return self._window(SLOPE_LOOPS), True
        return window, False

    def _readings_spread(self) -> Tuple[float, tuple]:
        """
        Return the spread the readings are read with, and the field's estimated shape.

        The believed spread, at most the configured one: an estimated spread that runs away
        to a flat field would bound nothing.
        """
        field = believed_field(self.field, self.field_estimate)
        shape = tuple(getattr(self.field_estimate, 'anisotropy', (0.0, 0.0)))
        return min(field.sigma, self.field.sigma), shape

    def _window(self, loops: int) -> PlaneFit:
        """Return the plane fit of the loop just driven and the ``loops - 1`` before it."""
        window = PlaneFit(self._fit_origin)
        window.merge(self._loop_fit)
        for fit in list(self._recent_fits)[1 - loops:]:
            window.merge(fit)
        return window

    def slope_bearing(self, direction) -> Optional[float]:
        """
        ``zigzag_width: slope``: the heading error (rad) of ``direction`` against the slope.

        The readings' slope over the loop just driven and the one before (:meth:`_uphill`'s
        window) counts where it passes the found test (:meth:`slope_refutes`' chi-square
        and radius): then its bearing sd (noise variance R of the model) and the angle
        from it to ``direction`` in quadrature
        (:func:`~srcseek_ros.core.zigzag_width.slope_heading_error`); else ``None`` (the
        widest zigzag).  ``slope_near`` > 0: also ``None`` where the readings imply a
        peak within that many scales ``s`` (:meth:`readings_near_peak`), and with
        ``slope_width_near: latched`` at every loop after the first such one (until
        :meth:`reset`).
        """
        if self._near_seen:   # slope_width_near latched, once near: the widest from now on
            return None
        window, near = self._slope_window_near()
        if near and self.config.slope_width_near == 'latched':
            self._near_seen = True
        if window is None or near or not self._window_refutes(window):
            return None
        gx, gy, cxx, cxy, cyy = window.solve()
        b = slope_bearing_sd(gx, gy, cxx, cxy, cyy, self.field.noise_variance)
        return slope_heading_error(direction, (gx, gy), b)

    def readings_near_peak(self, window: PlaneFit) -> bool:
        """
        ``slope_near``: the readings of ``window`` imply a peak within ``slope_near`` s.

        The distance :func:`~srcseek_ros.core.loop_gradient.implied_distance` gives with
        the level above the lowest loop mean read so far and the believed spread, at most
        the configured one (:meth:`readings_target`'s offset and spread), not the estimated
        background: where the estimate degenerates near a peak its background rises to the
        readings (docs/BENCHMARKS.md part 6, "Session 9: amplitude x 0.25"), every slope
        then implies a far peak and passes the found test, and a width narrowed on it
        circles the peak too tightly to stay on it (amplitude x 4, "Session 10: arrival").
        Off (``slope_near`` 0): False.
        """
        if self.config.slope_near <= 0.0:
            return False
        sigma, shape = self._readings_spread()
        d = implied_distance(window, self.lowest_loop_mean, sigma, shape)
        return d is not None and d < self.config.slope_near * self.scale

    def _position_at(self, t: Optional[float]) -> Optional[tuple]:
        """Where the agent was at ``t`` (linear between ticks; ``None``: the latest pose)."""
        poses = self._poses
        if not poses:
            return None
        if t is None or t >= poses[-1][0]:
            return poses[-1][1], poses[-1][2]
        for k in range(len(poses) - 1, 0, -1):
            t0, x0, y0 = poses[k - 1]
            if t0 <= t:
                t1, x1, y1 = poses[k]
                f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        return poses[0][1], poses[0][2]

    def _add_reading(self, z: float, t: Optional[float]) -> None:
        """Add a reading at the agent's position at its stamp to the loop's plane fit."""
        xy = self._position_at(t)
        if xy is None:
            return
        if self._fit_origin is None:
            self._fit_origin = xy
        if self._loop_fit is None:
            self._loop_fit = PlaneFit(self._fit_origin)
        self._loop_fit.add(xy[0], xy[1], z)

    def judged_stationary(self) -> bool:
        """:func:`judged_stationary` on the latest motion estimate, with the config's bounds."""
        cfg = self.config
        return judged_stationary(self.stationary_probability, self.velocity,
                                 self.velocity_cov, cfg.stationary_probability,
                                 cfg.stationary_speed, cfg.stationary_chi2)

    def _robust_stop(self) -> bool:
        if self._loop_n == 0:
            return False
        mean = self._loop_sum / self._loop_n
        self._last_loop_mean, self._last_loop_n = mean, self._loop_n
        if mean > self._best_loop_mean:
            self._best_loop_mean = mean
            self._best_loop_n = self._loop_n
            self._no_improve = 0
        else:
            self._no_improve += 1
        if self._no_improve >= self.config.stop_patience:
            self.stop_reason = (f'loop-mean measurement set no new best for '
                                f'{self._no_improve} loops')
            return True
        return False

    def _explore_direction(self, x) -> Optional[np.ndarray]:
        """
        ``on_no_signal: explore``: a widening star search centred on the prior mean.

        Loops towards the prior mean; within ``s`` of it, out along a new leg (the last
        one turned by the golden angle, 137.5 deg, so the legs never repeat) until
        ``(k + 1) s`` from it on leg ``k``, then back through it: each leg reaches further.
        """
        if self.anchor is None:
            return None
        dist = math.dist(x, self.anchor)
        s = self.scale
        if self._explore_out is not None and dist > (self._explore_leg + 1) * s:
            self._explore_out = None
        if self._explore_out is None:
            if dist > s:
                return d_est(x, self.anchor)
            base = self.direction if self.direction is not None else d_est(x, self.anchor)
            if base is None:
                base = np.array([1.0, 0.0])
            c, sn = math.cos(GOLDEN_ANGLE), math.sin(GOLDEN_ANGLE)
            self._explore_out = np.array([c * base[0] - sn * base[1],
                                          sn * base[0] + c * base[1]])
            self._explore_leg += 1
        return self._explore_out

    def _switch(self, t: float, at: Pose2D, yaw_unwrapped: float) -> SwitchEvent:
        cfg = self.config
        self.loop += 1
        estimate = self.estimate if self.estimate is not None else at.xy
        trace_p = self.trace_p if math.isfinite(self.trace_p) else 0.0
        field = believed_field(self.field, self.field_estimate)
        model = field_model(self.field, self.field_estimate) \
            if cfg.info_direction == 'd_optimal' else None
        aim = estimate
        if cfg.aim == 'lead' and self.estimate is not None and self.velocity is not None:
            aim = lead_point(at.xy, estimate, self.velocity, cfg.speed, cfg.lead_max_deg)
        chosen = choose_direction(cfg.strategy, field, at.xy, aim, trace_p,
                                  cfg.lambda_c, cfg.lambda_mode, at.yaw, cfg.info_direction,
                                  self.covariance, model, self.scale)
        d = chosen.vector
        readings_steer = False   # refuted_estimate readings: the readings steer this loop
        if cfg.slope_steering == 'climb':
            up = self._uphill()
            if up is not None:
                d = up
                self.climbs += 1
                readings_steer = cfg.refuted_estimate == 'readings'
            elif cfg.refuted_estimate == 'readings':
                target = self.readings_target()
                to = None if target is None else d_est(at.xy, target)
                if to is not None:
                    d = to
                    self.refutations += 1
                    readings_steer = True
        past = self.zigzag_angle(trace_p, at.xy, self.estimate, d)
        # a slope or level the readings show is signal, whatever the estimator's state says
        if self.signal == 'none' and cfg.on_no_signal == 'explore' and not readings_steer:
            explore = self._explore_direction(at.xy)
            d = explore if explore is not None else np.array([math.cos(at.yaw),
                                                              math.sin(at.yaw)])
            past = math.radians(cfg.zigzag_angle_deg)
        alpha = wrap_angle(math.atan2(d[1], d[0]) - at.yaw)
        if cfg.switching == 'literal':
            sign = -self.turn_sign
            toward = alpha * sign > 0.0
            planned = 2.0 * abs(alpha) if toward else TWO_PI
            planned = max(planned, math.radians(cfg.min_turn_deg))
        else:
            sign = (1 if alpha > 0.0 else -1) if alpha != 0.0 else -self.turn_sign
            planned = abs(alpha) + past
        event = SwitchEvent(t, self.loop, at.xy, at.yaw, (float(d[0]), float(d[1])),
                            chosen.lam, alpha, planned, sign, self.last_z,
                            tuple(estimate), trace_p, chosen.fallback)
        self.last_event = event
        if self._stamped:
            self._open.append(event)  # decided once the loop's last sample is in
        else:
            self._close_loop(event)
            if self.state == CONVERGED:
                return event
        self.state = SEEKING
        self.turn_sign = sign
        self.planned_turn = planned
        self.direction = d
        self.origin = at.xy
        self._yaw_ref = yaw_unwrapped
        return event
