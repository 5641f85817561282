"""
Whether a Kalman filter's innovations still agree with its own model (a bias test).

A consistent filter's normalised innovations ``e_k = y_k / sqrt(S_k)`` are white with unit
variance, so over a window of ``n`` of them ``sum(e_k) / sqrt(n)`` is standard normal.  A
filter that has locked onto a wrong field (an amplitude too high and a spread too small,
the source placed just ahead of an agent that follows it) reads less than it predicts at
every step: its innovations keep one sign and the sum grows like ``n``, not ``sqrt(n)``.
:class:`InnovationBias` reports when the window's statistic passes ``threshold`` (in
standard deviations); the filter then gives up its confidence (``estimator.consistency_sigma``,
:meth:`srcseek_ros.core.ekf.SourceEstimator.update`).
"""

from collections import deque
import math

WINDOW = 50  # fused readings (5 s at the paper's 10 Hz)


class InnovationBias:
    """Running sum of the last ``window`` normalised innovations; a test of its mean."""

    def __init__(self, threshold: float, window: int = WINDOW):
        """Flag a window whose ``|sum e| / sqrt(window)`` exceeds ``threshold`` (> 0)."""
        if not (math.isfinite(threshold) and threshold > 0.0):
            raise ValueError(f'innovation bias threshold must be finite and > 0, got {threshold}')
        if isinstance(window, bool) or not isinstance(window, int) or window < 2:
            raise ValueError(f'innovation bias window must be an integer >= 2, got {window!r}')
        self.threshold = threshold
        self.window = window
        self._values = deque(maxlen=window)
        self._sum = 0.0

    def reset(self) -> None:
        """Forget every innovation."""
        self._values.clear()
        self._sum = 0.0

    def statistic(self) -> float:
        """``sum(e) / sqrt(n)`` over the innovations held (0 for none)."""
        n = len(self._values)
        return self._sum / math.sqrt(n) if n else 0.0

    def observe(self, innovation: float, variance: float) -> bool:
        """Add one innovation and its variance; True when a full window is biased."""
        if len(self._values) == self.window:
            self._sum -= self._values[0]
        e = innovation / math.sqrt(variance)
        self._values.append(e)
        self._sum += e
        if len(self._values) < self.window:
            return False
        # recompute from the window now and then would cost more than the drift it saves:
        # a sum of 50 terms of order 1 loses nothing measurable in a 600 s run
        return abs(self._sum) > self.threshold * math.sqrt(self.window)
