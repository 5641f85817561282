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

Out of range.  An estimate that leaves its plausible range (``A`` or ``sigma`` beyond
``PLAUSIBLE_FACTOR`` of its prior mean either way, ``b`` more than ``PLAUSIBLE_SDS``
prior sds from its prior mean, or non-finite) is reset to the prior (the filters do this
and count it, :attr:`parameter_resets`), never reported as a finite nonsense value.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np

from srcseek_ros.core.field import GaussianField

MODES = ('known', 'estimated')
PARAMETERS = ('amplitude', 'sigma', 'background')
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
class FieldModelConfig:
    """The three field parameters; all ``known`` by default (the paper's model)."""

    amplitude: ParameterPrior = ParameterPrior()
    sigma: ParameterPrior = ParameterPrior()
    background: ParameterPrior = ParameterPrior(prior_mean=0.0)

    def __post_init__(self):
        self.amplitude.check('amplitude', positive=True)
        self.sigma.check('sigma', positive=True)
        self.background.check('background', positive=False)

    @property
    def any_estimated(self) -> bool:
        """Whether the filter state holds any field parameter."""
        return self.amplitude.estimated or self.sigma.estimated or self.background.estimated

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
        return names, means, sds, qs

    def plausible_band(self, name: str) -> Tuple[float, float]:
        """``(centre, half width)`` of a parameter's plausible state values (log for A, sigma)."""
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

    @property
    def amplitude_estimated(self) -> bool:
        """Whether the amplitude is estimated (it has a spread)."""
        return self.log_amplitude_sd > 0.0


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
    return FieldEstimate(a, s, b, a * la_sd, s * ls_sd, b_sd, la_sd, ls_sd)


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
