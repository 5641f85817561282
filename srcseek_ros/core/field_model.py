"""
The estimator's model of the field: which parameters it knows and which it estimates.

``z = b + A exp(-|x - s|^2 / (2 sigma^2)) + mu_v + v``.  Each of the amplitude ``A``, the
spread ``sigma`` and the background ``b`` is ``known`` (fixed: ``A`` and ``sigma`` at the
configured ``field.amplitude`` / ``field.sigma``, ``b`` at 0, the paper's model) or
``estimated``: then it is part of the filter state with a Gaussian prior.  ``A`` and
``sigma`` must stay positive, so the state holds ``log A`` and ``log sigma`` (the prior
mean is given in field units / metres, the prior standard deviation in log units: 0.5
means a factor of about 1.65 either way at one sd); ``b`` is linear (field units).

Each estimated parameter also gets a small random-walk process noise (variance per
second, in its state units): without it the filter's confidence in a parameter only
grows, and a parameter learnt wrongly early (far out, where the signal barely rises
above the noise) would freeze there.

Anisotropy (``estimator.anisotropy``).  The spread may be elongated: ``known`` (the
default) keeps the isotropic model above, bit for bit; ``estimated`` appends ``(e1, e2)``
to the state and the field becomes ``b + A exp(-r^T M r / 2)``, ``r = x - s``, with the
inverse shape ``M = exp(D) / sigma^2``, ``D = [[e1, e2], [e2, -e1]]``.  Why this
parameterisation: ``D`` is symmetric and traceless, so ``det M = 1 / sigma^4`` keeps
``sigma`` the geometric-mean spread (everything that reads sigma as the field's scale
still may), ``e = 0`` is the isotropic model, ``M`` is positive definite for every real
``(e1, e2)`` (the state needs no constraint), and the prior is a zero-mean Gaussian
(isotropic expected, no preferred orientation).  The spreads along the axes are
``sigma exp(+-rho / 2)``, ``rho = |e|`` (axis ratio ``exp(rho)``); the major axis lies
at ``atan2(e2, e1) / 2 + pi / 2``.  :func:`shaped_gaussian` is the one place the model
and its derivatives are computed (the filters, the bank, the Fisher information).

Out of range.  An estimate that leaves its plausible range (``A`` or ``sigma`` beyond
``PLAUSIBLE_FACTOR`` of its prior mean either way, ``b`` more than ``PLAUSIBLE_SDS``
prior sds from its prior mean, or non-finite) is reset to the prior (the filters do this
and count it, :attr:`parameter_resets`), never reported as a finite nonsense value.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Tuple

import numpy as np

from srcseek_ros.core.field import GaussianField

MODES = ('known', 'estimated')
ANISOTROPY_MODES = MODES + ('selected',)
PARAMETERS = ('amplitude', 'sigma', 'background')
# The anisotropy's two state elements (estimator.anisotropy), after the three above.
ANISOTROPY_STATES = ('anisotropy_e1', 'anisotropy_e2')
# Below this |e| the series of sinh(rho) / rho and (cosh - sinh / rho) / rho^2 is used.
SMALL_RHO = 1e-4
# An amplitude or spread estimate this many times above or below its prior mean is reset.
PLAUSIBLE_FACTOR = 1e3
# A background estimate this many prior standard deviations from its prior mean is reset.
PLAUSIBLE_SDS = 1e3


@dataclass(frozen=True)
class ParameterPrior:
    """One field parameter: known or estimated, its prior and its process noise."""

    mode: str = 'known'
    prior_mean: float = 1.0
    prior_sd: float = 1.0
    process_noise: float = 1e-5

    def check(self, name: str, positive: bool) -> None:
        """Raise ValueError naming ``estimator.<name>.<field>`` for a nonsense prior."""
        if self.mode not in MODES:
            raise ValueError(f'estimator.{name}.mode must be one of {MODES}, got {self.mode!r}')
        if not math.isfinite(self.prior_mean) or (positive and self.prior_mean <= 0.0):
            raise ValueError(f'estimator.{name}.prior_mean must be finite'
                             + (' and > 0' if positive else '') + f', got {self.prior_mean}')
        if not (math.isfinite(self.prior_sd) and self.prior_sd > 0.0):
            raise ValueError(f'estimator.{name}.prior_sd must be finite and > 0, '
                             f'got {self.prior_sd}')
        if not (math.isfinite(self.process_noise) and self.process_noise >= 0.0):
            raise ValueError(f'estimator.{name}.process_noise must be finite and >= 0, '
                             f'got {self.process_noise}')

    @property
    def estimated(self) -> bool:
        """Whether the parameter is part of the filter state."""
        return self.mode == 'estimated'


@dataclass(frozen=True)
class AnisotropyPrior:
    """
    The spread's shape ``(e1, e2)``: known (isotropic), estimated, or selected.

    ``selected`` runs the isotropic and the shaped estimator side by side on the same
    readings and publishes the one their forgotten log-likelihood ratio favours
    (:mod:`.shape_selection`; ``select_tau`` s of memory, ``select_nats`` to change; two
    filters more than ``select_gate_sigmas`` configured spreads apart: the chosen one is
    not published while it is the one farther from the agent, 0 = no gate).
    """

    mode: str = 'known'
    prior_sd: float = 0.5
    process_noise: float = 1e-5
    select_tau: float = 120.0
    select_nats: float = 3.0
    select_gate_sigmas: float = 2.0

    def check(self) -> None:
        """Raise ValueError naming ``estimator.anisotropy.<field>`` for a nonsense prior."""
        if self.mode not in ANISOTROPY_MODES:
            raise ValueError(f'estimator.anisotropy.mode must be one of {ANISOTROPY_MODES}, '
                             f'got {self.mode!r}')
        # the same checks as a field parameter's; its prior mean is 0 (isotropic)
        ParameterPrior('estimated' if self.selected else self.mode, 0.0, self.prior_sd,
                       self.process_noise).check('anisotropy', positive=False)
        for name in ('select_tau', 'select_nats'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'estimator.anisotropy.{name} must be finite and > 0, '
                                 f'got {value}')
        if not (math.isfinite(self.select_gate_sigmas) and self.select_gate_sigmas >= 0.0):
            raise ValueError('estimator.anisotropy.select_gate_sigmas must be finite and >= 0, '
                             f'got {self.select_gate_sigmas}')

    @property
    def selected(self) -> bool:
        """Whether an isotropic and a shaped estimator run side by side (one published)."""
        return self.mode == 'selected'

    @property
    def estimated(self) -> bool:
        """Whether ``(e1, e2)`` is part of the filter state."""
        return self.mode == 'estimated'


@dataclass(frozen=True)
class FieldModelConfig:
    """The field parameters; all ``known`` by default (the paper's isotropic model)."""

    amplitude: ParameterPrior = ParameterPrior()
    sigma: ParameterPrior = ParameterPrior()
    background: ParameterPrior = ParameterPrior(prior_mean=0.0)
    anisotropy: AnisotropyPrior = AnisotropyPrior()

    def __post_init__(self):
        self.amplitude.check('amplitude', positive=True)
        self.sigma.check('sigma', positive=True)
        self.background.check('background', positive=False)
        if not isinstance(self.anisotropy, AnisotropyPrior):
            raise ValueError('estimator.anisotropy must be an AnisotropyPrior')
        self.anisotropy.check()

    def configured_spread(self, field_sigma: float) -> float:
        """
        Return the spread the configuration states (m): the prior's mean, or ``field_sigma``.

        The scale of the rules that must not follow the estimated spread, which runs away
        with the position (the position check, the shape selection's gate).
        """
        return self.sigma.prior_mean if self.sigma.estimated else field_sigma

    @property
    def any_estimated(self) -> bool:
        """Whether the filter state holds any field parameter."""
        return self.amplitude.estimated or self.sigma.estimated or self.background.estimated \
            or self.anisotropy.estimated

    def state_prior(self) -> Tuple[list, list, list, list]:
        """``(names, means, sds, process noises)`` of the estimated parameters in state units."""
        names, means, sds, qs = [], [], [], []
        for name in PARAMETERS:
            prior = getattr(self, name)
            if prior.estimated:
                names.append(name)
                means.append(prior.prior_mean if name == 'background'
                             else math.log(prior.prior_mean))
                sds.append(prior.prior_sd)
                qs.append(prior.process_noise)
        if self.anisotropy.estimated:
            for name in ANISOTROPY_STATES:
                names.append(name)
                means.append(0.0)
                sds.append(self.anisotropy.prior_sd)
                qs.append(self.anisotropy.process_noise)
        return names, means, sds, qs

    def plausible_band(self, name: str) -> Tuple[float, float]:
        """
        ``(centre, half width)`` of a state element's plausible values (log for A, sigma).

        An anisotropy element: within ``log PLAUSIBLE_FACTOR`` of 0 (an axis ratio up to
        ``PLAUSIBLE_FACTOR`` along either element).
        """
        if name in ANISOTROPY_STATES:
            return 0.0, math.log(PLAUSIBLE_FACTOR)
        prior = getattr(self, name)
        if name == 'background':
            return prior.prior_mean, PLAUSIBLE_SDS * prior.prior_sd
        return math.log(prior.prior_mean), math.log(PLAUSIBLE_FACTOR)

    def plausible(self, name: str, state_value: float) -> bool:
        """Whether an estimated parameter's state value (log for A, sigma) is plausible."""
        if not math.isfinite(state_value):
            return False
        centre, half = self.plausible_band(name)
        return abs(state_value - centre) <= half


@dataclass(frozen=True)
class FieldEstimate:
    """
    The estimator's current field parameters and their standard deviations.

    ``amplitude`` and ``sigma`` are ``exp`` of the log-state mean (the lognormal's
    median); their sds are first-order (value x sd of the log); the log sds are kept too.
    A known parameter has sd 0.
    """

    amplitude: float
    sigma: float
    background: float
    amplitude_sd: float = 0.0
    sigma_sd: float = 0.0
    background_sd: float = 0.0
    log_amplitude_sd: float = 0.0
    log_sigma_sd: float = 0.0
    anisotropy: Tuple[float, float] = (0.0, 0.0)
    anisotropy_sd: Tuple[float, float] = (0.0, 0.0)

    @property
    def amplitude_estimated(self) -> bool:
        """Whether the amplitude is estimated (it has a spread)."""
        return self.log_amplitude_sd > 0.0

    @property
    def ellipse(self) -> Tuple[float, float, float]:
        """``(major spread, minor spread, orientation of the major axis)``: :func:`ellipse`."""
        return ellipse(self.sigma, self.anisotropy)


def ellipse(sigma: float, anisotropy: Tuple[float, float]) -> Tuple[float, float, float]:
    """
    Return the spread's ellipse ``(sigma_major, sigma_minor, orientation)`` (m, m, rad).

    ``sigma exp(+-rho / 2)``, ``rho = |(e1, e2)|``; the orientation of the major axis from
    +x, counter-clockwise, in ``(-pi / 2, pi / 2]`` (0 for an isotropic field).
    """
    e1, e2 = float(anisotropy[0]), float(anisotropy[1])
    rho = math.hypot(e1, e2)
    if rho == 0.0:
        return sigma, sigma, 0.0
    theta = 0.5 * math.atan2(e2, e1) + 0.5 * math.pi
    if theta > 0.5 * math.pi:
        theta -= math.pi
    return sigma * math.exp(0.5 * rho), sigma * math.exp(-0.5 * rho), theta


def anisotropy_of(sigma_x: float, sigma_y: float, orientation: float) -> Tuple[float, float]:
    """``(e1, e2)`` of spreads ``sigma_x`` along ``orientation`` (rad) and ``sigma_y`` across."""
    rho = math.log(sigma_x / sigma_y)
    return -rho * math.cos(2.0 * orientation), -rho * math.sin(2.0 * orientation)


class Shaped(NamedTuple):
    """
    :func:`shaped_gaussian`: the field and the pieces of its derivatives (floats or arrays).

    ``g = A exp(-q / 2)`` above the background, ``q = r^T M r``; ``mr = M r``;
    ``dq = (dq / de1, dq / de2)``; ``nr = (N1 r, N2 r) / sigma^2`` with ``N_k = d exp(D) /
    de_k`` (so ``dq_k = r . nr_k``).  The state Jacobian: ``dh / ds = g M r``,
    ``dh / d log A = g``, ``dh / d log sigma = g q``, ``dh / de_k = -g dq_k / 2``.
    """

    g: object
    q: object
    mr: tuple
    dq: tuple
    nr: tuple


def shaped_gaussian(rx, ry, amplitude, s2, e1, e2) -> Shaped:
    """
    Return ``A exp(-r^T M r / 2)`` and its derivative pieces at offset ``r = x - s``.

    ``M = exp(D) / s2``, ``D = [[e1, e2], [e2, -e1]]``; ``exp(D) = cosh(rho) I +
    sinh(rho) / rho D``.  Floats (math) or numpy arrays of equal shape (one row per sigma
    point or particle, each with its own shape).
    """
    scalar = isinstance(e1, float) and isinstance(e2, float)
    lib = math if scalar else np
    rho2 = e1 * e1 + e2 * e2
    rho = lib.sqrt(rho2)
    c = lib.cosh(rho)
    if scalar:
        if rho < SMALL_RHO:
            sh, k = 1.0 + rho2 / 6.0, 1.0 / 3.0 + rho2 / 30.0
        else:
            sh = math.sinh(rho) / rho
            k = (c - sh) / rho2
    else:
        small = rho < SMALL_RHO
        safe = np.where(small, 1.0, rho)
        sh = np.where(small, 1.0 + rho2 / 6.0, np.sinh(safe) / safe)
        k = np.where(small, 1.0 / 3.0 + rho2 / 30.0, (c - sh) / (safe * safe))
    m11, m12, m22 = c + sh * e1, sh * e2, c - sh * e1
    mrx = (m11 * rx + m12 * ry) / s2
    mry = (m12 * rx + m22 * ry) / s2
    q = rx * mrx + ry * mry
    g = amplitude * lib.exp(-0.5 * q)
    # N1 = d exp(D) / de1, N2 = d exp(D) / de2 (symmetric; entries 11, 12, 22)
    a11, a12, a22 = sh * e1 + k * e1 * e1 + sh, k * e1 * e2, sh * e1 - k * e1 * e1 - sh
    b11, b12, b22 = sh * e2 + k * e2 * e1, k * e2 * e2 + sh, sh * e2 - k * e2 * e1
    n1 = ((a11 * rx + a12 * ry) / s2, (a12 * rx + a22 * ry) / s2)
    n2 = ((b11 * rx + b12 * ry) / s2, (b12 * rx + b22 * ry) / s2)
    dq = (rx * n1[0] + ry * n1[1], rx * n2[0] + ry * n2[1])
    return Shaped(g, q, (mrx, mry), dq, (n1, n2))


def known_estimate(field: GaussianField) -> FieldEstimate:
    """Return the field estimate of a filter that estimates nothing: the configured model."""
    return FieldEstimate(field.amplitude, field.sigma, 0.0)


def estimate_from_state(field: GaussianField, index: dict, mean: np.ndarray,
                        cov: np.ndarray) -> FieldEstimate:
    """
    Build a :class:`FieldEstimate` from state ``mean`` / ``cov`` and parameter ``index``.

    ``mean`` and ``cov`` are arrays or (nested) lists of floats.
    """
    def part(name, known):
        i = index.get(name)
        if i is None:
            return known, 0.0
        return float(mean[i]), math.sqrt(max(float(cov[i][i]), 0.0))

    la, la_sd = part('amplitude', math.log(field.amplitude))
    ls, ls_sd = part('sigma', math.log(field.sigma))
    b, b_sd = part('background', 0.0)
    a = field.amplitude if 'amplitude' not in index else math.exp(la)
    s = field.sigma if 'sigma' not in index else math.exp(ls)
    if ANISOTROPY_STATES[0] not in index:
        return FieldEstimate(a, s, b, a * la_sd, s * ls_sd, b_sd, la_sd, ls_sd)
    e1, e1_sd = part(ANISOTROPY_STATES[0], 0.0)
    e2, e2_sd = part(ANISOTROPY_STATES[1], 0.0)
    return FieldEstimate(a, s, b, a * la_sd, s * ls_sd, b_sd, la_sd, ls_sd, (e1, e2),
                         (e1_sd, e2_sd))


def measurement_range(field: GaussianField, n_sigma: float,
                      estimate: Optional[FieldEstimate] = None) -> Tuple[float, float]:
    """
    Measurement values the current field estimate can produce, widened by ``n_sigma`` sd.

    Known field: ``[mu_v - k sd, A + mu_v + k sd]`` (sd = sqrt(R)).  With an estimate the
    background and its uncertainty shift the band (sd = sqrt(R + sd_b^2)); while the
    amplitude is estimated there is no upper bound, so a field stronger than the prior is
    never refused for being strong (its readings are what corrects the estimate).
    ``n_sigma`` 0 means no bound.
    """
    if n_sigma <= 0.0:
        return -math.inf, math.inf
    if estimate is None:
        estimate = known_estimate(field)
    sd = math.sqrt(field.noise_variance + estimate.background_sd ** 2)
    base = field.noise_bias + estimate.background
    hi = math.inf if estimate.amplitude_estimated else base + estimate.amplitude + n_sigma * sd
    return base - n_sigma * sd, hi
