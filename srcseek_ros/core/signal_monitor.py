"""
Whether recent measurements carry signal above the noise (the estimator's observability).

Far from the source the field is below the noise and nothing about the source is
observable: every reading is ``b + mu_v + v``.  The monitor keeps the last ``window``
readings and counts those whose excess over the estimated background and the known bias
(``z - mu_v - b_hat``) exceeds ``k`` noise standard deviations.  Pure noise exceeds 3 sd
in 0.13 % of samples, so with the defaults (50 samples, k = 3) a count of ``NONE_BELOW``
or fewer is noise (``none``), at least half the window is a clear signal (``ok``), and
between the two it is ``weak``.  Guidance reads :meth:`state` to explore instead of
chasing an estimate the data cannot support; the estimator node reports it on
``/diagnostics``.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Optional

NONE = 'none'
WEAK = 'weak'
OK = 'ok'
STATES = (NONE, WEAK, OK)
NONE_BELOW = 2  # this many samples above k sd or fewer in the window is noise
WINDOW = 50
K_SIGMA = 3.0


@dataclass(frozen=True)
class Observability:
    """What the monitor saw over its window."""

    signal: str          # none / weak / ok
    samples: int         # readings in the window (up to ``window``)
    above_noise: int     # of them, readings more than k sd above background
    threshold: float     # k sd, in field units


def classify(above: int, samples: int) -> str:
    """
    Return the signal state of ``above`` readings over k sd among ``samples``.

    The one rule of the monitor, also applied by the guidance node to the counts the
    estimator publishes on ``estimate/signal``.
    """
    if above <= NONE_BELOW:
        return NONE
    if 2 * above >= samples:
        return OK
    return WEAK


class SignalMonitor:
    """Running count of readings above ``k`` noise sd in the last ``window`` samples."""

    def __init__(self, noise_sd: float, window: int = WINDOW, k_sigma: float = K_SIGMA):
        """Watch readings with noise standard deviation ``noise_sd``."""
        if not (math.isfinite(noise_sd) and noise_sd > 0.0):
            raise ValueError(f'noise sd must be finite and > 0, got {noise_sd}')
        self.threshold = k_sigma * noise_sd
        self._window = window
        self._flags = deque(maxlen=window)
        self._above = 0

    def reset(self) -> None:
        """Forget every reading."""
        self._flags.clear()
        self._above = 0

    def observe(self, excess: float) -> None:
        """Add one reading's excess over background and bias, ``z - mu_v - b_hat``."""
        flag = excess > self.threshold
        if len(self._flags) == self._window and self._flags[0]:
            self._above -= 1
        self._flags.append(flag)
        if flag:
            self._above += 1

    def state(self) -> str:
        """``none`` (noise only, or nothing seen), ``weak`` or ``ok``."""
        return classify(self._above, len(self._flags))

    def observability(self) -> Observability:
        """Return the state with the counts behind it."""
        return Observability(self.state(), len(self._flags), self._above, self.threshold)


def to_vector(obs: Observability, stationary_probability: Optional[float]) -> tuple:
    """
    Return ``(above, samples, p_stationary)``, the layout of ``estimate/signal``.

    x = readings above k noise sd in the window, y = readings in the window (the state
    follows by :func:`classify`), z = the motion bank's stationary probability, NaN for an
    estimator without one.
    """
    p = math.nan if stationary_probability is None else float(stationary_probability)
    return float(obs.above_noise), float(obs.samples), p


def from_vector(above: float, samples: float, p_stationary: float) -> tuple:
    """
    Return ``(signal state, stationary probability or None)`` from ``estimate/signal``.

    ValueError on values no estimator publishes (counts not whole, ``above > samples``, a
    probability outside [0, 1]).
    """
    if not (math.isfinite(above) and math.isfinite(samples) and 0 <= above <= samples
            and above == int(above) and samples == int(samples)):
        raise ValueError(f'signal counts ({above!r} above noise of {samples!r}) are not '
                         'whole numbers with 0 <= above <= samples')
    if math.isnan(p_stationary):
        p = None
    elif 0.0 <= p_stationary <= 1.0:
        p = float(p_stationary)
    else:
        raise ValueError(f'stationary probability {p_stationary!r} outside [0, 1]')
    return classify(int(above), int(samples)), p
