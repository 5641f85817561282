"""Gaussian scalar field (paper eq. 2) with its Jacobian and Fisher information."""

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class GaussianField:
    """``h(x, s) = A exp(-|x - s|^2 / (2 sigma^2))``, measured with noise ``N(bias, R)``."""

    amplitude: float = 12.0
    sigma: float = 14.0
    noise_variance: float = 0.01
    noise_bias: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.amplitude) and self.amplitude > 0.0):
            raise ValueError(f'field amplitude must be finite and > 0, got {self.amplitude}')
        if not (math.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f'field sigma must be finite and > 0, got {self.sigma}')
        if not (math.isfinite(self.noise_variance) and self.noise_variance > 0.0):
            raise ValueError(
                f'field noise_variance must be finite and > 0, got {self.noise_variance}')
        if not math.isfinite(self.noise_bias):
            raise ValueError(f'field noise_bias must be finite, got {self.noise_bias}')

    def value(self, x, s) -> float:
        """Return the noise-free field at agent position ``x`` for a source at ``s``."""
        dx = x[0] - s[0]
        dy = x[1] - s[1]
        return self.amplitude * math.exp(-(dx * dx + dy * dy) / (2.0 * self.sigma ** 2))

    def expected_measurement(self, x, s) -> float:
        """Return what the sensor reads on average: field plus the known noise bias."""
        return self.value(x, s) + self.noise_bias

    def sample(self, x, s, rng: np.random.Generator) -> float:
        """Draw one noisy measurement ``z = h(x, s) + v``."""
        return self.measure(x, s, float(rng.standard_normal()))

    def measure(self, x, s, unit_noise: float) -> float:
        """Return the measurement for a given standard-normal draw ``unit_noise``."""
        return self.value(x, s) + self.noise_bias + math.sqrt(self.noise_variance) * unit_noise

    def jacobian_s(self, x, s) -> np.ndarray:
        """``H = dh/ds = h(x, s) (x - s)^T / sigma^2`` as a 1x2 row."""
        h = self.value(x, s)
        k = h / self.sigma ** 2
        return np.array([[k * (x[0] - s[0]), k * (x[1] - s[1])]])

    def fisher(self, x, s) -> np.ndarray:
        """Single-measurement Fisher information ``J = H^T R^-1 H`` (2x2)."""
        h = self.jacobian_s(x, s)
        return h.T @ h / self.noise_variance

    def fisher_trace(self, x, s) -> float:
        """``tr J = h^2 |x - s|^2 / (sigma^4 R)``; peaks on the circle ``|x - s| = sigma``."""
        dx = x[0] - s[0]
        dy = x[1] - s[1]
        h = self.value(x, s)
        return h * h * (dx * dx + dy * dy) / (self.sigma ** 4 * self.noise_variance)

    def fisher_trace_gradient_x(self, x, s) -> np.ndarray:
        """Analytic ``grad_x tr J``: ``2 tr J (1/r^2 - 1/sigma^2) (x - s)``."""
        dx = x[0] - s[0]
        dy = x[1] - s[1]
        r2 = dx * dx + dy * dy
        if r2 == 0.0:
            return np.zeros(2)
        h = self.value(x, s)
        tr = h * h * r2 / (self.sigma ** 4 * self.noise_variance)
        k = 2.0 * tr * (1.0 / r2 - 1.0 / self.sigma ** 2)
        return np.array([k * dx, k * dy])
