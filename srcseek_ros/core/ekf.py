"""
Kalman filter on the source position, on ``filterpy.kalman``.

Filters, selected by ``filter_type``: ``extended`` (the paper's EKF,
``filterpy.kalman.ExtendedKalmanFilter``: the field linearised at the estimate) and
``unscented`` (``filterpy.kalman.UnscentedKalmanFilter`` with Van der Merwe's scaled sigma
points: the field evaluated at 2n + 1 points of the prior, which follows the curvature of
the Gaussian field that the linearisation misses far from the estimate); ``particle`` is
in :mod:`srcseek_ros.core.particle`.  The Kalman filters are exact for the linear process
models; the innovation gate, weak-signal skip and step clip act on each filter's own
predicted measurement and innovation variance (:class:`SourceFilterBase`).

Two process models, selected by ``model``:

- ``random_walk`` (the paper's preset): state ``[sx, sy]``, ``F = I``,
  ``Q = q dt I`` with ``q`` in m^2/s.  With ``known_velocity`` v (m/s, default 0) the
  prediction is ``s + v dt``: the paper's EKF predicts with the source kinematics ``f``,
  whose structure it assumes known (eq. 1); a source moving at a known constant velocity
  is then followed without the lag of ``f = 0``.  ``F`` stays ``I``.
- ``constant_velocity``: state ``[sx, sy, vx, vy]``, white-noise acceleration of
  spectral density ``q`` (m^2/s^3); follows a moving source without lag.  Built with a
  ``turn_rate`` omega (rad/s, the motion bank's turning members) its velocity turns at
  omega: the exact coordinated turn of known rate, ``F`` still linear, ``Q`` the same.
- ``bank`` (:mod:`srcseek_ros.core.bank`): stationary, random-walk and constant-velocity
  filters side by side, weighted by their likelihoods (with ``bank_manoeuvre_noise`` > 0
  a fourth, a constant-velocity member for a manoeuvring source; with ``bank_turn_rate``
  > 0 two more that turn left and right at that rate).

Field parameters (:mod:`srcseek_ros.core.field_model`).  Each of ``log A``, ``log sigma``
and the background ``b`` that ``field_model`` marks ``estimated`` is appended to the
state (in that order), then the anisotropy ``(e1, e2)`` where
``estimator.anisotropy`` is ``estimated`` (the field then is
:func:`~srcseek_ros.core.field_model.shaped_gaussian`), each with a random-walk process
noise of its own; the EKF's Jacobian is
analytic over the whole augmented state, the UKF's sigma points span it (kappa = 0 for an
augmented state, 3 - n would make the centre weight negative).  With every parameter
``known`` (the default) the state and every computation are exactly the paper's.

filterpy's EKF update is the Joseph form; the covariance is re-symmetrised after every
step.

Backends (``backend``, the EKF only): ``fast`` (the default) runs the same predict and
Joseph update in plain floats (:mod:`srcseek_ros.core.scalar_ekf`: one scalar measurement
makes every product a vector one), equal to filterpy's to rounding (1e-9 relative,
test/test_core_fastpath.py) at a fraction of the cost; ``filterpy`` runs
``ExtendedKalmanFilter`` itself.  The UKF always runs filterpy's.
"""

from dataclasses import dataclass
import math
from typing import Optional

from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, \
    UnscentedKalmanFilter
from filterpy.kalman import unscented_transform
import filterpy.kalman.EKF as _filterpy_ekf
import numpy as np
import scipy.linalg

from srcseek_ros.core.consistency import InnovationBias
from srcseek_ros.core.coordinated_turn import turn_coefficients, turned
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import ANISOTROPY_STATES, estimate_from_state, \
    FieldEstimate, FieldModelConfig, known_estimate, PARAMETERS, shaped_gaussian
from srcseek_ros.core.normals import NORMALS
from srcseek_ros.core.position_check import position_check_for, PositionResets
from srcseek_ros.core.scalar_ekf import ScalarEKF
from srcseek_ros.core.signal_monitor import Observability, SignalMonitor

MODELS = ('random_walk', 'constant_velocity', 'bank')
BANK_MIXINGS = ('none', 'imm')
FILTERS = ('extended', 'unscented', 'particle')
BACKENDS = ('fast', 'filterpy')
PF_KERNELS = ('reference', 'fused')
# estimator.linearisation_block: the Hessian's states (all: position, log A, log sigma;
# field: log A and log sigma, the position's rows and columns left out)
LINEARISATION_BLOCKS = ('all', 'field')
# Van der Merwe's scaled sigma points: spread alpha, beta = 2 (optimal for a Gaussian
# prior), kappa = 3 - n (fourth moments of a Gaussian matched along each axis).
UKF_BETA = 2.0
# The iterated EKF's most linearisations per measurement (estimator.iterations), and the
# step below which it stops early (largest change of any state, in state units).
MAX_ITERATIONS = 50
# estimator.bank_turn_rate's largest value (rad/s): a source turning faster than the
# agent's own loops (0.6 rad/s in the paper) is not one a coordinated-turn member follows
MAX_TURN_RATE = 1.0
ITERATION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator settings (every one is a parameter in ``config/``)."""

    model: str = 'random_walk'
    initial_estimate: tuple = (15.0, 15.0)
    initial_variance: float = 30.0
    initial_velocity_variance: float = 0.04
    process_noise: float = 0.01
    max_step_m: float = 0.0
    gate_sigma: float = 0.0
    weak_signal_sigma: float = 0.0
    filter_type: str = 'extended'
    ukf_alpha: float = 1.0
    pf_particles: int = 2000
    pf_seed: int = 0
    field_model: FieldModelConfig = FieldModelConfig()
    bank_stationary_noise: float = 1e-5
    bank_cv_noise: float = 1e-4
    bank_switch_rate: float = 0.01
    bank_floor: float = 0.01
    backend: str = 'fast'
    bank_mixing: str = 'none'
    bank_max_speed: float = 0.0
    iterations: int = 1
    consistency_sigma: float = 0.0
    pf_noise_every: int = 1
    pf_kernel: str = 'fused'
    pf_normals: str = 'box_muller'
    linearisation_noise: float = 0.0
    linearisation_block: str = 'all'
    bank_manoeuvre_noise: float = 0.0
    bank_manoeuvre_switch_rate: float = 0.0
    bank_manoeuvre_cap: float = 1.0
    position_reset_sigmas: float = 0.0
    bank_output_min_weight: float = 0.0
    bank_turn_rate: float = 0.0
    known_velocity: tuple = (0.0, 0.0)

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f'estimator model must be one of {MODELS}, got {self.model!r}')
        if self.filter_type not in FILTERS:
            raise ValueError(f'estimator filter must be one of {FILTERS}, '
                             f'got {self.filter_type!r}')
        if self.backend not in BACKENDS:
            raise ValueError(f'estimator backend must be one of {BACKENDS}, '
                             f'got {self.backend!r}')
        if not (math.isfinite(self.ukf_alpha) and 0.0 < self.ukf_alpha <= 1.0):
            raise ValueError(f'estimator ukf_alpha must be in (0, 1], got {self.ukf_alpha}')
        if isinstance(self.pf_particles, bool) or not isinstance(self.pf_particles, int) \
                or self.pf_particles < 10:
            raise ValueError(f'estimator pf_particles must be an integer >= 10, '
                             f'got {self.pf_particles!r}')
        if isinstance(self.pf_seed, bool) or not isinstance(self.pf_seed, int) \
                or self.pf_seed < 0:
            raise ValueError(f'estimator pf_seed must be an integer >= 0, got {self.pf_seed!r}')
        if isinstance(self.pf_noise_every, bool) or not isinstance(self.pf_noise_every, int) \
                or self.pf_noise_every < 1:
            raise ValueError(f'estimator pf_noise_every must be an integer >= 1, '
                             f'got {self.pf_noise_every!r}')
        if self.pf_kernel not in PF_KERNELS:
            raise ValueError(f'estimator pf_kernel must be one of {PF_KERNELS}, '
                             f'got {self.pf_kernel!r}')
        if self.pf_normals not in NORMALS:
            raise ValueError(f'estimator pf_normals must be one of {NORMALS}, '
                             f'got {self.pf_normals!r}')
        if not (len(self.initial_estimate) == 2
                and all(math.isfinite(v) for v in self.initial_estimate)):
            raise ValueError(f'estimator initial_estimate must be two finite numbers, '
                             f'got {self.initial_estimate!r}')
        if not (len(self.known_velocity) == 2
                and all(math.isfinite(v) for v in self.known_velocity)):
            raise ValueError(f'estimator known_velocity must be two finite numbers, '
                             f'got {self.known_velocity!r}')
        if any(self.known_velocity) and self.model != 'random_walk':
            raise ValueError("estimator known_velocity is the random_walk model's drift (the "
                             f"paper's known f); model {self.model!r} estimates its own "
                             'motion: set known_velocity to [0.0, 0.0]')
        for name in ('initial_variance', 'initial_velocity_variance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'estimator {name} must be finite and > 0, got {value}')
        for name in ('process_noise', 'max_step_m', 'gate_sigma', 'weak_signal_sigma',
                     'consistency_sigma', 'linearisation_noise',
                     'bank_stationary_noise', 'bank_cv_noise', 'bank_switch_rate',
                     'bank_max_speed', 'bank_manoeuvre_noise',
                     'bank_manoeuvre_switch_rate', 'position_reset_sigmas',
                     'bank_turn_rate'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'estimator {name} must be finite and >= 0, got {value}')
        if self.bank_mixing not in BANK_MIXINGS:
            raise ValueError(f'estimator bank_mixing must be one of {BANK_MIXINGS}, '
                             f'got {self.bank_mixing!r}')
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) \
                or not 1 <= self.iterations <= MAX_ITERATIONS:
            raise ValueError(f'estimator iterations must be an integer in [1, {MAX_ITERATIONS}], '
                             f'got {self.iterations!r}')
        if not (math.isfinite(self.bank_floor) and 0.0 <= self.bank_floor < 1.0 / 3.0):
            raise ValueError(f'estimator bank_floor must be in [0, 1/3), got {self.bank_floor}')
        if self.bank_manoeuvre_noise > 0.0 and not self.bank_floor < 0.25:
            raise ValueError('estimator bank_floor must be in [0, 1/4) with a manoeuvre '
                             f'member (bank_manoeuvre_noise > 0), got {self.bank_floor}')
        if not self.bank_turn_rate <= MAX_TURN_RATE:
            raise ValueError(f'estimator bank_turn_rate must be in [0, {MAX_TURN_RATE}] rad/s, '
                             f'got {self.bank_turn_rate}')
        members = 3 + (self.bank_manoeuvre_noise > 0.0) + 2 * (self.bank_turn_rate > 0.0)
        if members > 4 and not self.bank_floor < 1.0 / members:
            raise ValueError(f'estimator bank_floor must be in [0, 1/{members}) with '
                             f'{members} members (bank_turn_rate > 0), got {self.bank_floor}')
        if not (math.isfinite(self.bank_output_min_weight)
                and 0.0 <= self.bank_output_min_weight < 1.0):
            raise ValueError('estimator bank_output_min_weight must be in [0, 1), '
                             f'got {self.bank_output_min_weight}')
        if not (math.isfinite(self.bank_manoeuvre_cap)
                and self.bank_floor < self.bank_manoeuvre_cap <= 1.0):
            raise ValueError(f'estimator bank_manoeuvre_cap must be in (bank_floor, 1], '
                             f'got {self.bank_manoeuvre_cap}')
        for name, off in (('bank_manoeuvre_switch_rate', 0.0), ('bank_manoeuvre_cap', 1.0)):
            if getattr(self, name) != off and not self.bank_manoeuvre_noise > 0.0:
                raise ValueError(f'estimator {name} needs a manoeuvre member '
                                 '(bank_manoeuvre_noise > 0)')
        if not isinstance(self.field_model, FieldModelConfig):
            raise ValueError('estimator field_model must be a FieldModelConfig')
        if self.linearisation_block not in LINEARISATION_BLOCKS:
            raise ValueError(f'estimator linearisation_block must be one of '
                             f'{LINEARISATION_BLOCKS}, got {self.linearisation_block!r}')
        if self.linearisation_noise > 0.0 and self.field_model.anisotropy.estimated:
            raise ValueError('estimator linearisation_noise needs estimator.anisotropy.mode '
                             'known (its second derivatives are those of the round field)')


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one measurement update."""

    accepted: bool
    innovation: float
    nis: float
    clipped: bool = False
    uninformative: bool = False
    variance: float = math.nan  # innovation variance S (field units^2)


_object_new = object.__new__


def accepted(innovation: float, nis: float, clipped: bool, variance: float) -> UpdateResult:
    """
    ``UpdateResult(True, innovation, nis, clipped, variance=variance)``, made cheaply.

    The same object (equal, printed alike), without the frozen dataclass's ``__init__``
    (six ``object.__setattr__`` calls), which cost as much as a scalar EKF update: every
    fused measurement returns one.
    """
    r = _object_new(UpdateResult)
    d = r.__dict__
    d['accepted'] = True
    d['innovation'] = innovation
    d['nis'] = nis
    d['clipped'] = clipped
    d['uninformative'] = False
    d['variance'] = variance
    return r


class _SmallMatrixLinalg:
    """
    ``scipy.linalg`` as filterpy's EKF module sees it, with a fast 1x1 ``inv``.

    filterpy's update inverts the innovation covariance ``S`` with ``scipy.linalg.inv``;
    for our scalar measurement ``S`` is 1x1 and scipy's input validation costs more than
    the whole rest of the update.  Same result (``1 / S``), a fifth of the time; every
    other name is scipy's own.
    """

    @staticmethod
    def inv(a):
        a = np.asarray(a)
        if a.shape == (1, 1):
            return 1.0 / a
        return scipy.linalg.inv(a)

    def __getattr__(self, name):
        return getattr(scipy.linalg, name)


if getattr(_filterpy_ekf, 'linalg', None) is scipy.linalg:
    _filterpy_ekf.linalg = _SmallMatrixLinalg()


def _constant(_x, value):
    return value


def _identity(x, _dt):
    return x


class SourceFilterBase(PositionResets):
    """
    What every source filter shares: input checks, screens, field parameters, signal.

    A subclass predicts the measurement (field value without background and bias, and the
    innovation variance ``S``) and hands them to :meth:`_screen` before it fuses anything;
    its ``_update`` is the fusion, :meth:`update` adds the position check
    (:mod:`~srcseek_ros.core.position_check`), and :meth:`recentre` its reset.
    """

    def __init__(self, field: GaussianField, config: EstimatorConfig, turn_rate: float = 0.0):
        if not (math.isfinite(turn_rate) and abs(turn_rate) <= MAX_TURN_RATE):
            raise ValueError(f'turn_rate must be finite and within +-{MAX_TURN_RATE} rad/s, '
                             f'got {turn_rate}')
        if turn_rate != 0.0 and config.model != 'constant_velocity':
            raise ValueError('turn_rate needs the constant_velocity model, '
                             f'got {config.model!r}')
        self.field = field
        self.config = config
        # the velocity turns at this rate (rad/s; 0 = constant velocity)
        self.turn_rate = float(turn_rate)
        self._r = field.noise_variance
        self._sigma2 = field.sigma ** 2
        self._bias = field.noise_bias
        self._noise_std = math.sqrt(field.noise_variance)
        self._motion_n = 2 if config.model == 'random_walk' else 4
        # the random walk's known drift (the paper's f), None when 0 (f = identity)
        self._drift = (tuple(float(v) for v in config.known_velocity)
                       if any(config.known_velocity) else None)
        names, means, sds, qs = config.field_model.state_prior()
        self._pidx = {name: self._motion_n + i for i, name in enumerate(names)}
        self._p_mean = np.array(means, dtype=float)
        self._p_sd = np.array(sds, dtype=float)
        self._p_q = np.array(qs, dtype=float)
        self._augmented = bool(names)
        self._ia = self._pidx.get('amplitude')
        self._is = self._pidx.get('sigma')
        self._ib = self._pidx.get('background')
        self._ie = self._pidx.get(ANISOTROPY_STATES[0])   # e1; e2 follows it
        # (name, state index, centre, half width): field_model's plausible range, once
        self._bands = [(name, i) + config.field_model.plausible_band(name)
                       for name, i in self._pidx.items()]
        self._monitor = SignalMonitor(self._noise_std)
        # _screen's thresholds, once: the weak-signal floor and the squared gate (None: off)
        weak, gate = config.weak_signal_sigma, config.gate_sigma
        self._weak_floor = weak * self._noise_std if weak > 0.0 else None
        self._gate2 = gate * gate if gate > 0.0 else None
        self.parameter_resets = dict.fromkeys(
            PARAMETERS + (('anisotropy',) if self._ie is not None else ()), 0)
        # Frozen, so one object serves every call (and guidance checks it only once).
        self._known_field = known_estimate(field)
        self._position_check = position_check_for(field, config)

    def _reset_counters(self) -> None:
        self.updates = 0
        self.rejected = 0
        self.skipped_weak = 0
        self.position_resets = 0
        if self._position_check is not None:
            self._position_check.clear()
        self._monitor.reset()
        for name in self.parameter_resets:
            self.parameter_resets[name] = 0

    @staticmethod
    def _inputs(z: float, agent_xy, variance: Optional[float]) -> tuple:
        """Check one measurement; return ``(ax, ay)``."""
        if not math.isfinite(z):
            raise ValueError(f'measurement must be finite, got {z}')
        ax = float(agent_xy[0])
        ay = float(agent_xy[1])
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError(f'agent position must be finite, got {agent_xy!r}')
        if variance is not None and not (math.isfinite(variance) and variance > 0.0):
            raise ValueError(f'measurement variance must be finite and > 0, got {variance}')
        return ax, ay

    def _screen(self, z: float, value: float, s: float, background: float = 0.0) -> tuple:
        """
        Return ``(innovation, nis, refusal)``: refusal is an UpdateResult or None.

        ``value`` is the predicted field value above the background (no bias),
        ``background`` the predicted background, ``s`` the innovation variance.
        """
        self._monitor.observe(z - self._bias - background)
        innovation = z - (value + background + self._bias)
        nis = innovation * innovation / s
        floor = self._weak_floor
        if floor is not None:
            if value < floor and z - self._bias - background < floor:
                # Neither the measurement nor the prediction rises above the noise: the
                # sample carries no usable information, and fusing it only lets the
                # filter drift away (the weak-field runaway).
                self.skipped_weak += 1
                return innovation, nis, UpdateResult(False, innovation, nis, uninformative=True,
                                                     variance=s)
        gate2 = self._gate2
        if gate2 is not None and nis > gate2:
            self.rejected += 1
            return innovation, nis, UpdateResult(False, innovation, nis, variance=s)
        return innovation, nis, None

    def _field_rows(self, ax: float, ay: float, x: np.ndarray) -> tuple:
        """Field above background and background for each row of augmented states ``x``."""
        a = self.field.amplitude if self._ia is None else np.exp(x[:, self._ia])
        s2 = self._sigma2 if self._is is None else np.exp(2.0 * x[:, self._is])
        if self._ie is None:
            d2 = (ax - x[:, 0]) ** 2 + (ay - x[:, 1]) ** 2
            g = a * np.exp(-d2 / (2.0 * s2))
        else:
            g = shaped_gaussian(ax - x[:, 0], ay - x[:, 1], a, s2, x[:, self._ie],
                                x[:, self._ie + 1]).g
        b = 0.0 if self._ib is None else x[:, self._ib]
        return g, b

    def _implausible_parameters(self, mean: np.ndarray) -> list:
        """Names of the estimated parameters whose state value left its plausible range."""
        # = not field_model.plausible(name, mean[i]): a NaN or inf fails the comparison too
        bad = [name for name, i, centre, half in self._bands
               if not abs(float(mean[i]) - centre) <= half]
        for name in bad:
            self.parameter_resets['anisotropy' if name in ANISOTROPY_STATES else name] += 1
        return bad

    # -- the core API every estimator offers ------------------------------------------
    def recentre(self, xy, level: Optional[float] = None,
                 floor: Optional[float] = None) -> None:
        """
        Return to the prior centred on ``xy``, the readings' ``level`` and ``floor`` (kept).

        The position check's restart (:mod:`~srcseek_ros.core.position_check`): the
        counters are kept, and where given (the readings' level above their lowest mean,
        and that lowest mean) an estimated amplitude starts from the level and an estimated
        background from the floor less the bias, so the restarted filter predicts what the
        agent reads (restarted from the prior's means instead, the first updates at the
        agent's reading would put a gain of 1 / A on log A and overshoot it).
        """
        raise NotImplementedError

    def _restart_means(self, level: Optional[float], floor: Optional[float]) -> np.ndarray:
        """Return the field parameters' prior means for :meth:`recentre` (state units)."""
        means = self._p_mean.copy()
        m = self._motion_n
        if level is not None and self._ia is not None and level > 0.0:
            means[self._ia - m] = math.log(level)
        if floor is not None and self._ib is not None and math.isfinite(floor):
            means[self._ib - m] = floor - self._bias
        return means

    def state_mean(self) -> np.ndarray:
        """Return the full state mean (position, velocity if any, field parameters if any)."""
        raise NotImplementedError

    def velocity(self) -> np.ndarray:
        """Estimate of the source velocity, m/s; the random walk's: its known drift (or 0)."""
        if self._motion_n == 2:
            return np.array(self.config.known_velocity, dtype=float)
        return self.state_mean()[2:4].copy()

    def velocity_covariance(self) -> np.ndarray:
        """2x2 covariance of the velocity estimate ((m/s)^2); zero without a velocity state."""
        if self._motion_n == 2:
            return np.zeros((2, 2))
        return self.covariance[2:4, 2:4].copy()

    def field_estimate(self) -> FieldEstimate:
        """Return the current field parameters and their sds (0 for a known parameter)."""
        if not self._augmented:
            return self._known_field
        return estimate_from_state(self.field, self._pidx, self.state_mean(), self.covariance)

    def stationary_probability(self) -> Optional[float]:
        """Probability that the source stands still: None, one motion model has no opinion."""
        return None

    def signal_state(self) -> str:
        """``none``, ``weak`` or ``ok``: recent readings above the noise (signal_monitor)."""
        return self._monitor.state()

    def observability(self) -> Observability:
        """Return the signal state with the counts behind it."""
        return self._monitor.observability()


class SourceEstimator(SourceFilterBase):
    """Kalman filter of the source position from scalar field samples at known positions."""

    def __init__(self, field: GaussianField, config: EstimatorConfig = EstimatorConfig(),
                 turn_rate: float = 0.0):
        if config.filter_type not in ('extended', 'unscented') or config.model == 'bank':
            raise ValueError(f'SourceEstimator is one Kalman filter, not {config.filter_type!r}'
                             f' / {config.model!r}; build estimators with '
                             'srcseek_ros.core.estimators.make_estimator')
        super().__init__(field, config, turn_rate)
        n = self._motion_n + len(self._pidx)
        self._n = n
        self._unscented = config.filter_type == 'unscented'
        # The float EKF (scalar_ekf) holds the state; otherwise filterpy's filter does.
        self._fast = not self._unscented and config.backend == 'fast'
        # estimator.linearisation_noise (EKF) and estimator.iterations > 1, once
        self._inflated = not self._unscented and config.linearisation_noise > 0.0
        self._iterated = not self._unscented and config.iterations > 1
        self._f: Optional[ScalarEKF] = None
        self._kf = None
        self._agent = (0.0, 0.0)  # where the measurement being fused was taken (UKF's h)
        if self._unscented:
            kappa = 0.0 if self._augmented else 3.0 - n
            points = MerweScaledSigmaPoints(n, alpha=config.ukf_alpha, beta=UKF_BETA,
                                            kappa=kappa)
            fx = _identity if self._motion_n == 2 else self._cv_fx
            self._kf = UnscentedKalmanFilter(dim_x=n, dim_z=1, dt=0.1, hx=self._ukf_hx,
                                             fx=fx, points=points)
        elif self._fast:
            self._f = ScalarEKF(n)
        else:
            self._kf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
        if self._kf is not None:
            self._kf.R = np.array([[field.noise_variance]])
        self._cache_dt = None
        self._q_fast = None   # fast: Q's diagonal (random walk) or its blocks (cv), cached dt
        self._turn = None     # fast, turning: turn_coefficients at the cached dt
        self._consistency = None if config.consistency_sigma <= 0.0 \
            else InnovationBias(config.consistency_sigma)
        self.reset()

    def reset(self) -> None:
        """Return to the prior."""
        self._assign_prior(self.config.initial_estimate, self._p_mean)
        self._reset_counters()
        if self._consistency is not None:
            self._consistency.reset()
        self.consistency_resets = 0

    def recentre(self, xy, level: Optional[float] = None,
                 floor: Optional[float] = None) -> None:
        """:meth:`SourceFilterBase.recentre`: the prior at ``xy``, from the readings."""
        self._assign_prior(xy, self._restart_means(level, floor))
        if self._consistency is not None:
            self._consistency.reset()

    def _assign_prior(self, centre, means: np.ndarray) -> None:
        """Set the state to the prior, its position at ``centre``, parameters at ``means``."""
        c = self.config
        x = np.zeros(self._n) if self._unscented else np.zeros((self._n, 1))
        x[0], x[1] = float(centre[0]), float(centre[1])
        p = np.eye(self._n) * c.initial_variance
        if self._motion_n == 4:
            p[2, 2] = p[3, 3] = c.initial_velocity_variance
        for k, i in enumerate(self._pidx.values()):
            x[i] = means[k]
            p[i, i] = self._p_sd[k] ** 2
        if self._fast:
            self._f.assign(x.reshape(-1), p)
        else:
            self._kf.x = x
            self._kf.P = p

    def set_state(self, mean, covariance) -> None:
        """Replace the full state mean and covariance (the motion bank's IMM mixing)."""
        mean = np.asarray(mean, dtype=float).reshape(-1)
        cov = np.asarray(covariance, dtype=float)
        if mean.shape != (self._n,) or cov.shape != (self._n, self._n) \
                or not (np.isfinite(mean).all() and np.isfinite(cov).all()):
            raise ValueError(f'state must be {self._n} finite values with a {self._n}x{self._n} '
                             'finite covariance')
        cov = 0.5 * (cov + cov.T)
        if self._fast:
            self._f.assign(mean, cov)
        elif self._unscented:
            self._kf.x = mean.copy()
            self._kf.P = cov
        else:
            self._kf.x = mean.reshape(-1, 1).copy()
            self._kf.P = cov

    # -- state ---------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        """``fast`` (plain-float EKF) or ``filterpy`` (filterpy's filter holds the state)."""
        return 'fast' if self._fast else 'filterpy'

    @property
    def position(self) -> np.ndarray:
        """Estimate of the source position, in metres."""
        if self._fast:
            x = self._f.x
            return np.array([x[0], x[1]])
        return self._kf.x[:2].reshape(-1).copy()

    def _move_known(self, dt: float) -> None:
        """Move the mean by the known drift over ``dt`` (``F = I``: P is unchanged)."""
        vx, vy = self._drift
        x = self._f.x if self._fast else self._kf.x
        x[0] += vx * dt
        x[1] += vy * dt

    def position_xy(self) -> tuple:
        """Return the estimated source position as a plain ``(x, y)`` tuple (cheap)."""
        if self._fast:
            x = self._f.x
            return (x[0], x[1])
        x = self._kf.x
        if self._unscented:
            return (float(x[0]), float(x[1]))
        return (float(x[0, 0]), float(x[1, 0]))

    def state_mean(self) -> np.ndarray:
        """Return the full state mean."""
        if self._fast:
            return np.array(self._f.x)
        return self._kf.x.reshape(-1).copy()

    @property
    def position_covariance(self) -> np.ndarray:
        """2x2 covariance of the position estimate (m^2)."""
        if self._fast:
            p = self._f.p
            if self._n == 2:
                return np.array(p)
            return np.array((p[0][0], p[0][1], p[1][0], p[1][1])).reshape(2, 2)
        return self._kf.P[:2, :2].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Full state covariance."""
        if self._fast:
            return np.array(self._f.p)
        return self._kf.P.copy()

    def trace_position_covariance(self) -> float:
        """``tr(P)`` of the position block (m^2), the quantity in the paper's lambda."""
        if self._fast:
            p = self._f.p
            return p[0][0] + p[1][1]
        p = self._kf.P
        return float(p[0, 0] + p[1, 1])

    # -- steps ---------------------------------------------------------------------------
    def _set_dt(self, dt: float) -> None:
        """Rebuild F and Q for ``dt`` (``predict`` calls it only when ``dt`` changes)."""
        q = self.config.process_noise
        if self._fast:
            rest = [float(v) for v in self._p_q * dt]
            if self._motion_n == 2:
                self._q_fast = [q * dt, q * dt] + rest
            else:
                self._q_fast = (q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt, rest)
                self._turn = turn_coefficients(self.turn_rate, dt)
            self._cache_dt = dt
            return
        if self._motion_n == 2:
            f = np.eye(2)
            qm = np.eye(2) * (q * dt)
        else:
            f = np.eye(4)
            if self.turn_rate == 0.0:
                f[0, 2] = f[1, 3] = dt
            else:
                a, b, c, s = turn_coefficients(self.turn_rate, dt)
                f[:2, 2:] = ((a, -b), (b, a))
                f[2:, 2:] = ((c, -s), (s, c))
            q11 = q * dt ** 3 / 3.0
            q12 = q * dt ** 2 / 2.0
            q22 = q * dt
            qm = np.array([[q11, 0, q12, 0], [0, q11, 0, q12],
                           [q12, 0, q22, 0], [0, q12, 0, q22]])
        if self._augmented:
            m = self._motion_n
            full_f = np.eye(self._n)
            full_f[:m, :m] = f
            full_q = np.zeros((self._n, self._n))
            full_q[:m, :m] = qm
            full_q[m:, m:] = np.diag(self._p_q * dt)
            f, qm = full_f, full_q
        self._kf.F = f
        self._kf.Q = qm
        self._cache_dt = dt

    def predict(self, dt: float) -> None:
        """Propagate the estimate ``dt`` seconds with the process model."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f'predict dt must be finite and >= 0, got {dt}')
        if dt == 0.0:
            return
        cached = self._cache_dt
        if cached is None or not abs(dt - cached) < 1e-12:
            self._set_dt(dt)
        if self._drift is not None:
            self._move_known(dt)
        if self._fast:
            if self._motion_n == 2:
                self._f.add_diagonal(self._q_fast)
            elif self.turn_rate == 0.0:
                q11, q12, q22, rest = self._q_fast
                self._f.predict_constant_velocity(dt, q11, q12, q22, rest)
            else:
                q11, q12, q22, rest = self._q_fast
                self._f.predict_turn(self._turn, q11, q12, q22, rest)
        elif self._motion_n == 2:
            # F = I: filterpy's predict would compute I x and I P I^T + Q at ten times
            # the cost of the one addition it amounts to (the unscented transform of the
            # identity is exact, so the same holds for the UKF).
            self._kf.P = self._kf.P + self._kf.Q
        else:
            if self._unscented:
                self._kf.predict(dt=dt)
            else:
                self._kf.predict()
            self._symmetrize()

    def _ukf_hx(self, x) -> np.ndarray:
        """Return the expected measurement of source state ``x`` at the agent position."""
        if self._augmented:
            g, b = self._field_rows(self._agent[0], self._agent[1], np.asarray(x)[None, :])
            return np.array([float(g[0]) + (0.0 if self._ib is None else float(b[0]))
                             + self._bias])
        return np.array([self.field.value(self._agent, (x[0], x[1])) + self._bias])

    def _cv_fx(self, x, dt: float) -> np.ndarray:
        """Constant-velocity motion of the source state over ``dt`` (parameters unchanged)."""
        if self.turn_rate != 0.0:   # the coordinated turn
            out = np.array(x, dtype=float)
            dx, dy, out[2], out[3] = turned(x[2], x[3], turn_coefficients(self.turn_rate, dt))
            out[0] += dx
            out[1] += dy
            return out
        if self._augmented:
            out = np.array(x, dtype=float)
            out[0] += dt * x[2]
            out[1] += dt * x[3]
            return out
        return np.array([x[0] + dt * x[2], x[1] + dt * x[3], x[2], x[3]])

    def _predicted_unscented(self, ax: float, ay: float, r: float) -> tuple:
        """Sigma points of the prior; return (field value, background, innovation variance)."""
        kf = self._kf
        kf.sigmas_f = kf.points_fn.sigma_points(kf.x, kf.P)
        if self._augmented:
            g, b = self._field_rows(ax, ay, kf.sigmas_f)
            zs = (g + b)[:, None]
            mean, cov = unscented_transform(zs, kf.Wm, kf.Wc, np.array([[r]]))
            background = 0.0 if self._ib is None else float(kf.Wm @ b)
            return float(mean[0]) - background, background, float(cov[0, 0])
        d2 = (ax - kf.sigmas_f[:, 0]) ** 2 + (ay - kf.sigmas_f[:, 1]) ** 2
        zs = (self.field.amplitude * np.exp(-d2 / (2.0 * self._sigma2)))[:, None]
        mean, cov = unscented_transform(zs, kf.Wm, kf.Wc, np.array([[r]]))
        return float(mean[0]), 0.0, float(cov[0, 0])

    def _mean_list(self) -> list:
        """EKF: the state mean as a list of floats."""
        return list(self._f.x) if self._fast else self._kf.x[:, 0].tolist()

    def _augmented_jacobian(self, ax: float, ay: float, x: Optional[list] = None) -> tuple:
        """EKF: (field value, background, H as a list) over the whole state at ``x`` (mean)."""
        if x is None:
            x = self._f.x if self._fast else self._kf.x[:, 0].tolist()
        a = self.field.amplitude if self._ia is None else math.exp(x[self._ia])
        s2 = self._sigma2 if self._is is None else math.exp(2.0 * x[self._is])
        if self._ie is not None:
            return self._shaped_jacobian(ax, ay, x, a, s2)
        d2 = (ax - x[0]) ** 2 + (ay - x[1]) ** 2
        g = a * math.exp(-d2 / (2.0 * s2))
        h = [0.0] * self._n
        k = g / s2
        h[0] = k * (ax - x[0])
        h[1] = k * (ay - x[1])
        if self._ia is not None:
            h[self._ia] = g                       # d h / d log A
        if self._is is not None:
            h[self._is] = g * d2 / s2             # d h / d log sigma
        background = 0.0
        if self._ib is not None:
            h[self._ib] = 1.0
            background = x[self._ib]
        return g, background, h

    def _shaped_jacobian(self, ax: float, ay: float, x: list, a: float, s2: float) -> tuple:
        """:meth:`_augmented_jacobian` of the anisotropic field (``estimator.anisotropy``)."""
        ie = self._ie
        f = shaped_gaussian(ax - x[0], ay - x[1], a, s2, float(x[ie]), float(x[ie + 1]))
        g = float(f.g)
        h = [0.0] * self._n
        h[0] = g * f.mr[0]
        h[1] = g * f.mr[1]
        if self._ia is not None:
            h[self._ia] = g                       # d h / d log A
        if self._is is not None:
            h[self._is] = g * f.q                 # d h / d log sigma
        h[ie] = -0.5 * g * f.dq[0]                # d h / d e1
        h[ie + 1] = -0.5 * g * f.dq[1]            # d h / d e2
        background = 0.0
        if self._ib is not None:
            h[self._ib] = 1.0
            background = x[self._ib]
        return g, background, h

    def _linearisation_variance(self, ax: float, ay: float) -> float:
        """
        EKF: ``0.5 tr(G P G P)``, the variance of the second-order term the EKF drops.

        ``G`` is the Hessian of the reading at the mean over the source position, log A and
        log sigma (where estimated; the background and the velocity enter linearly), with
        ``r = agent - source``, ``g = A exp(-q / 2)``, ``q = |r|^2 / sigma^2``:
        ``d2g/ds ds^T = g (r r^T / sigma^2 - I) / sigma^2``, ``d2g/ds dlogA = g r / sigma^2``,
        ``d2g/ds dlog sigma = g (q - 2) r / sigma^2``, ``d2g/dlogA^2 = g``,
        ``d2g/dlogA dlog sigma = g q``, ``d2g/dlog sigma^2 = g q (q - 2)``.  For a reading
        ``h(x + e) = h + H e + e^T G e / 2`` with ``e ~ N(0, P)`` that term has variance
        ``0.5 tr(G P G P)``: large while ``P`` is broad against the field's curvature (a far
        start with a broad prior), negligible once it is small.  ``linearisation_block``
        ``field`` keeps the log A, log sigma block of ``G`` and ``P`` only.
        """
        x = self._mean_list()
        a = self.field.amplitude if self._ia is None else math.exp(x[self._ia])
        s2 = self._sigma2 if self._is is None else math.exp(2.0 * x[self._is])
        rx, ry = ax - x[0], ay - x[1]
        q = (rx * rx + ry * ry) / s2
        g = a * math.exp(-0.5 * q)
        k = g / s2
        idx = [0, 1]
        hess = [[k * (rx * rx / s2 - 1.0), k * rx * ry / s2],
                [k * rx * ry / s2, k * (ry * ry / s2 - 1.0)]]

        def grow(index: int, row: list) -> None:
            # row: the second derivatives against the states in idx, then against itself
            for i, v in enumerate(row[:-1]):
                hess[i].append(v)
            hess.append(list(row))
            idx.append(index)

        if self._ia is not None:
            grow(self._ia, [k * rx, k * ry, g])
        if self._is is not None:
            grow(self._is, [k * (q - 2.0) * rx, k * (q - 2.0) * ry]
                 + ([g * q] if self._ia is not None else []) + [g * q * (q - 2.0)])
        if self.config.linearisation_block == 'field':   # log A, log sigma only
            idx = idx[2:]
            hess = [row[2:] for row in hess[2:]]
        n = len(idx)
        p = self._f.p if self._fast else self._kf.P
        block = [[float(p[i][j]) for j in idx] for i in idx]
        gp = [[sum(hess[i][m] * block[m][j] for m in range(n)) for j in range(n)]
              for i in range(n)]
        return 0.5 * sum(gp[i][j] * gp[j][i] for i in range(n) for j in range(n))

    def _update(self, z: float, agent_xy, variance: Optional[float] = None) -> UpdateResult:
        """Fuse measurement ``z`` taken at ``agent_xy``; ``variance`` overrides R once."""
        ax, ay = self._inputs(z, agent_xy, variance)
        r = self._r if variance is None else float(variance)
        inflated = self._inflated
        if inflated:   # estimator.linearisation_noise: R + w 0.5 tr(G P G P)
            r += self.config.linearisation_noise * self._linearisation_variance(ax, ay)
        background = 0.0
        h = None
        projected = None   # fast EKF: (P H^T, S), handed on to the update
        iterated = self._iterated
        if self._unscented:
            value, background, s = self._predicted_unscented(ax, ay, r)
        elif self._augmented or iterated:
            value, background, h = self._augmented_jacobian(ax, ay)
            if self._fast:
                projected = self._f.project(h, r)
                s = projected[1]
            else:
                hm = np.array([h])
                s = float((hm @ self._kf.P @ hm.T)[0, 0]) + r
        else:
            # H and h(x, s_hat) are computed once (from one field evaluation) and handed
            # to the update, which would otherwise evaluate them again.
            if self._fast:
                p = self._f.p
                sx, sy = self._f.x[0], self._f.x[1]
                p00, p01, p11 = p[0][0], p[0][1], p[1][1]
            else:
                p = self._kf.P
                sx, sy = self._kf.x[0, 0], self._kf.x[1, 0]
                p00, p01, p11 = p[0, 0], p[0, 1], p[1, 1]
            value = self.field.value((ax, ay), (sx, sy))
            k = value / self._sigma2
            h0 = k * (ax - sx)
            h1 = k * (ay - sy)
            # H is zero outside the position block, so S needs only P[:2, :2].
            s = h0 * h0 * p00 + 2.0 * h0 * h1 * p01 + h1 * h1 * p11 + r
            h = [h0, h1] if self._n == 2 else [h0, h1] + [0.0] * (self._n - 2)
        innovation, nis, refused = self._screen(z, value, s, background)
        if refused is not None:
            return refused
        hx = value + background + self._bias
        if iterated:
            hx, h = self._relinearised(z, ax, ay, r, hx, h)
            projected = None   # H moved
        if self._fast:
            clipped = self._fuse_fast(z, hx, h, r, projected)
        else:
            clipped = self._fuse_filterpy(z, hx, h, None if variance is None and not inflated
                                          else r, (ax, ay))
        if self._augmented:
            self._reset_implausible()
        if self._consistency is not None and self._consistency.observe(innovation, s):
            self._forget_confidence()
        self.updates += 1
        return accepted(innovation, nis, clipped, s)

    def _forget_confidence(self) -> None:
        """
        ``estimator.consistency_sigma``: the innovations are biased; back to prior variances.

        The position and every estimated field parameter get their prior variance back
        (``initial_variance``, ``prior_sd^2``) with no correlations; the means stay, and so
        does the velocity block.  Why: a filter locked onto a wrong field (traced in
        docs/BENCHMARKS.md part 6, "Session 6": the amplitude at 3x the truth and the
        spread at a third, the source put a few metres ahead of the agent that follows it)
        reads less than it predicts at every step but is too sure of itself to move; with
        its prior variances the next readings correct the field parameters instead.
        """
        self.consistency_resets += 1
        self._consistency.reset()
        c = self.config
        targets = {0: c.initial_variance, 1: c.initial_variance}
        for k, i in enumerate(self._pidx.values()):
            targets[i] = float(self._p_sd[k] ** 2)
        p = self.covariance
        for i, v in targets.items():
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = v
        self.set_state(self.state_mean(), p)

    def _gain(self, h: list, r: float) -> list:
        """EKF: the Kalman gain ``P H^T / (H P H^T + R)`` of the prior, as a list."""
        if self._fast:
            return self._f.gain(h, r)[0]
        u = self._kf.P @ np.asarray(h, dtype=float)
        return (u / (float(np.dot(h, u)) + r)).tolist()

    def _relinearised(self, z: float, ax: float, ay: float, r: float, hx: float,
                      h: list) -> tuple:
        """
        Return ``(hx, H)`` of the iterated EKF: linearised at the updated state, not the prior.

        Gauss-Newton on ``|x - x0|^2_{P^-1} + (z - h(x))^2 / R`` from the prior mean
        ``x0``: ``x_{i+1} = x0 + K_i (z - h(x_i) - H_i (x0 - x_i))`` with ``H_i``, ``K_i``
        at ``x_i``, up to ``estimator.iterations`` linearisations.  The update from the
        prior with ``H`` and ``hx = h(x_i) + H (x0 - x_i)`` then lands on ``x_{i+1}`` and
        its covariance uses ``H`` where the state now is.  Why: far from the source the
        field is exponential in the state, and the EKF's one step from the prior overshoots
        (a reading of 0.4 against a predicted 3.8 moved log A, log sigma and b so far that
        the next, equal reading had the opposite innovation); each such jump changes ``H``,
        and a few readings taken at one spot then look like information on every field
        parameter: the amplitude's sd fell from 1 to 0.08 in one second, 32 m out, on a
        wrong value (docs/BENCHMARKS.md part 6, "Session 6").
        """
        x0 = self._mean_list()
        xi = x0
        for _ in range(self.config.iterations - 1):
            k = self._gain(h, r)
            y = z - hx - sum(hj * (a - b) for hj, a, b in zip(h, x0, xi))
            nxt = [a + kj * y for a, kj in zip(x0, k)]
            if not all(math.isfinite(v) for v in nxt):
                break
            step = max(abs(a - b) for a, b in zip(nxt, xi))
            xi = nxt
            value, background, h = self._augmented_jacobian(ax, ay, xi)
            hx = value + background + self._bias
            if step < ITERATION_TOLERANCE:
                break
        return hx + sum(hj * (a - b) for hj, a, b in zip(h, x0, xi)), h

    def _clip_scale(self) -> int:
        """How many leading states the step clip scales: the source state, or all of it."""
        return self._motion_n if self._augmented else self._n

    def _fuse_fast(self, z: float, hx: float, h: list, r: float,
                   projected: Optional[tuple] = None) -> bool:
        """Float EKF update and step clip; return whether the step was clipped."""
        f = self._f
        prior = f.x
        f.update(h, z - hx, r, projected)
        step = self.config.max_step_m
        if step > 0.0:
            x = f.x
            norm = math.hypot(x[0] - prior[0], x[1] - prior[1])
            if norm > step:
                # only the source state is clipped; field parameters keep their step
                delta = [a - b for a, b in zip(x, prior)]
                c = step / norm
                m = self._clip_scale()
                f.x = [v + d * (c if i < m else 1.0)
                       for i, (v, d) in enumerate(zip(prior, delta))]
                return True
        return False

    def _fuse_filterpy(self, z: float, hx: float, h: Optional[list], r: Optional[float],
                       agent: tuple) -> bool:
        """Run filterpy's update (EKF or UKF) and the step clip; return whether it clipped."""
        kf = self._kf
        r_matrix = None if r is None else np.array([[r]])
        prior = kf.x
        if self._unscented:
            self._agent = agent
            kf.update(np.array([z]), R=r_matrix)
        else:
            kf.update(np.array([[z]]), _constant, _constant, R=r_matrix, args=(np.array([h]),),
                      hx_args=(np.array([[hx]]),))
        clipped = False
        step = self.config.max_step_m
        if step > 0.0:
            delta = (kf.x - prior).reshape(-1)
            norm = math.hypot(delta[0], delta[1])
            if norm > step:
                if self._augmented:
                    # only the source state is clipped; the field parameters keep their step
                    scale = np.ones(self._n)
                    scale[:self._motion_n] = step / norm
                    kf.x = prior + (delta * scale).reshape(prior.shape)
                else:
                    # (delta is flat; the EKF's x is a column: keep the column shape)
                    kf.x = prior + (delta * (step / norm)).reshape(prior.shape)
                clipped = True
        self._symmetrize()
        return clipped

    def _reset_implausible(self) -> None:
        """Return a field parameter that left its plausible range to its prior."""
        bad = self._implausible_parameters(self._f.x if self._fast else self.state_mean())
        for name in bad:
            i = self._pidx[name]
            k = i - self._motion_n
            if self._fast:
                f = self._f
                f.x[i] = float(self._p_mean[k])
                for j in range(self._n):
                    f.p[i][j] = f.p[j][i] = 0.0
                f.p[i][i] = float(self._p_sd[k] ** 2)
                continue
            kf = self._kf
            x = kf.x.copy()
            x[i] = self._p_mean[k]
            kf.x = x
            p = kf.P.copy()
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = self._p_sd[k] ** 2
            kf.P = p

    def _symmetrize(self) -> None:
        # 0.5 (P + P^T) entry by entry: the same bits as averaging each pair in a loop
        # (addition commutes, the diagonal is unchanged), at numpy's cost for any n.
        p = self._kf.P
        self._kf.P = 0.5 * (p + p.T)
