"""
The simulated world: the true field and the sensor that measures it.

The estimator and guidance hold a *model* of the field (:class:`GaussianField`, the
``field.*`` parameters).  The world holds what is really there, which need not match it:
an anisotropic Gaussian with its own amplitude, spreads and orientation, a background
level, an optional second weaker source, and a sensor with an unknown bias, slow drift,
heavy-tailed noise and occasional outliers.  The ``field`` node, the batch simulator and
the benchmark measure from a :class:`World`; nothing else reads it.

Built from the ``truth.*`` parameters by :func:`srcseek_ros.core.scenario.truth_from`,
whose defaults make the world equal to the model: the same readings, bit for bit, from
the same seed as :meth:`GaussianField.sample`.
"""

from dataclasses import dataclass
import math
from typing import List, Tuple

import numpy as np

from srcseek_ros.core.field import GaussianField

# Second random stream of a sensor (heavy tails, outliers, drift walk), so the first
# stream - one standard-normal draw per reading - is the model's, whatever faults are on.
FAULT_STREAM = 0x5EB50
# Standard-normal draws taken from the generator at a time (same sequence as one by one).
NORMAL_BLOCK = 4096


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value}')


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be finite and > 0, got {value}')


@dataclass(frozen=True)
class TrueField:
    """
    ``b + A exp(-(u^2 / sigma_x^2 + v^2 / sigma_y^2) / 2) + A2 exp(-|x - s - o|^2 / (2 s2^2))``.

    ``(u, v)`` are the coordinates of ``x - s`` along the axes of the spread, the
    ``sigma_x`` axis at ``orientation`` (rad, from +x, counter-clockwise).  The second
    source sits at ``offset`` (m) from the main one and moves with it; amplitude 0 = none.
    """

    amplitude: float
    sigma_x: float
    sigma_y: float
    orientation: float = 0.0
    background: float = 0.0
    second_amplitude: float = 0.0
    second_sigma: float = 1.0
    second_offset: Tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        _positive('truth.amplitude', self.amplitude)
        _positive('truth.sigma_x', self.sigma_x)
        _positive('truth.sigma_y', self.sigma_y)
        _finite('truth.orientation', self.orientation)
        _finite('truth.background', self.background)
        if not (math.isfinite(self.second_amplitude) and self.second_amplitude >= 0.0):
            raise ValueError(f'truth.second.amplitude must be finite and >= 0, got '
                             f'{self.second_amplitude}')
        if self.second_amplitude >= self.amplitude:
            raise ValueError(f'truth.second.amplitude={self.second_amplitude} must be below '
                             f'the main amplitude {self.amplitude} (a weaker source)')
        _positive('truth.second.sigma', self.second_sigma)
        if len(self.second_offset) != 2:
            raise ValueError(f'truth.second.offset must be (dx, dy), got {self.second_offset}')
        for v in self.second_offset:
            _finite('truth.second.offset', v)
        # Derived once (not fields: equality, repr and replace see only the parameters).
        object.__setattr__(self, '_two_var', 2.0 * self.sigma_x ** 2)
        object.__setattr__(self, '_iso', self.sigma_x == self.sigma_y)

    @property
    def isotropic(self) -> bool:
        """Return whether both spreads are equal (orientation then has no effect)."""
        return self.sigma_x == self.sigma_y

    def main_value(self, x, s) -> float:
        """Return the main source's contribution at ``x`` for the source at ``s``."""
        dx = x[0] - s[0]
        dy = x[1] - s[1]
        if self._iso:
            # The model's expression, so a matched world reads exactly what the model says.
            return self.amplitude * math.exp(-(dx * dx + dy * dy) / self._two_var)
        c = math.cos(self.orientation)
        sn = math.sin(self.orientation)
        u = c * dx + sn * dy
        v = -sn * dx + c * dy
        return self.amplitude * math.exp(-0.5 * ((u / self.sigma_x) ** 2
                                                 + (v / self.sigma_y) ** 2))

    def second_value(self, x, s) -> float:
        """Return the second source's contribution (0 without one)."""
        if self.second_amplitude == 0.0:
            return 0.0
        dx = x[0] - s[0] - self.second_offset[0]
        dy = x[1] - s[1] - self.second_offset[1]
        return self.second_amplitude * math.exp(-(dx * dx + dy * dy)
                                                / (2.0 * self.second_sigma ** 2))

    def value(self, x, s) -> float:
        """Return the true noise-free field at ``x`` for the main source at ``s``."""
        if self.second_amplitude == 0.0:
            # (+ second_value's 0.0 changes no sum here: the main value is never -0.0)
            return self.main_value(x, s) + self.background
        return self.main_value(x, s) + self.background + self.second_value(x, s)


@dataclass(frozen=True)
class SensorFaults:
    """
    How the simulated sensor errs.

    A reading is ``field + bias + drift_rate t + W(t) + e``: ``W`` a random walk of
    intensity ``drift_walk`` (field units^2/s) from ``W(0) = 0``; ``e`` zero-mean noise of
    variance ``noise_variance``, Gaussian for ``noise_dof == 0``, else Student-t with that
    many degrees of freedom (> 2) scaled to the same variance; with probability
    ``outlier_probability`` a reading also gets an outlier ``N(0, (outlier_scale sd)^2)``,
    ``sd = sqrt(noise_variance)``.
    """

    noise_variance: float
    bias: float = 0.0
    drift_rate: float = 0.0
    drift_walk: float = 0.0
    noise_dof: float = 0.0
    outlier_probability: float = 0.0
    outlier_scale: float = 20.0

    def __post_init__(self):
        _positive('truth.sensor.noise_variance', self.noise_variance)
        _finite('truth.sensor.bias', self.bias)
        _finite('truth.sensor.drift_rate', self.drift_rate)
        if not (math.isfinite(self.drift_walk) and self.drift_walk >= 0.0):
            raise ValueError(f'truth.sensor.drift_walk must be finite and >= 0, got '
                             f'{self.drift_walk}')
        if not (math.isfinite(self.noise_dof) and (self.noise_dof == 0.0
                                                   or self.noise_dof > 2.0)):
            raise ValueError(f'truth.sensor.noise_dof must be 0 (Gaussian) or > 2 (a '
                             f'Student-t with finite variance), got {self.noise_dof}')
        if not 0.0 <= self.outlier_probability <= 1.0:
            raise ValueError(f'truth.sensor.outlier_probability must be in [0, 1], got '
                             f'{self.outlier_probability}')
        if not (math.isfinite(self.outlier_scale) and self.outlier_scale >= 0.0):
            raise ValueError(f'truth.sensor.outlier_scale must be finite and >= 0, got '
                             f'{self.outlier_scale}')


@dataclass(frozen=True)
class World:
    """The true field and the sensor faults; :meth:`sensor` makes a seeded sensor."""

    field: TrueField
    faults: SensorFaults

    def sensor(self, seed: int) -> 'SimulatedSensor':
        """Return a new sensor whose readings are drawn from ``seed``."""
        return SimulatedSensor(self, seed)

    def mean_reading(self, x, s, t: float = 0.0) -> float:
        """Return the mean reading at ``x`` and time ``t``, without drift walk and noise."""
        return self.field.value(x, s) + self.faults.bias + self.faults.drift_rate * t

    def differences(self, model: GaussianField) -> List[str]:
        """Names of what differs from ``model`` (empty: the world is the model)."""
        f, e = self.field, self.faults
        out = []
        if f.amplitude != model.amplitude:
            out.append('amplitude')
        if f.sigma_x != model.sigma or f.sigma_y != model.sigma:
            out.append('spread')
        for name, value in (('background', f.background),
                            ('second_source', f.second_amplitude),
                            ('noise_bias', e.bias - model.noise_bias),
                            ('drift', e.drift_rate), ('drift_walk', e.drift_walk),
                            ('heavy_tails', e.noise_dof), ('outliers', e.outlier_probability)):
            if value != 0.0:
                out.append(name)
        if e.noise_variance != model.noise_variance:
            out.append('noise_variance')
        return out


def matching(model: GaussianField) -> World:
    """Return the world that is exactly ``model`` (the default of every scenario)."""
    return World(TrueField(model.amplitude, model.sigma, model.sigma,
                           second_sigma=model.sigma),
                 SensorFaults(model.noise_variance, model.noise_bias))


class SimulatedSensor:
    """
    A seeded sensor in a :class:`World`: one reading per call, at non-decreasing times.

    Each reading takes one standard-normal draw from ``default_rng(seed)`` - the stream the
    model's :meth:`GaussianField.sample` uses - and, only if faults need them, further
    draws from a second stream, so a matched world reads exactly what the model does.
    """

    def __init__(self, world: World, seed: int):
        """Seed both random streams; the drift walk starts at 0 at time 0."""
        self.world = world
        self._f = world.field
        self._e = world.faults
        self._sd = math.sqrt(self._e.noise_variance)
        self._normal = np.random.default_rng(seed)
        self._faults = np.random.default_rng([FAULT_STREAM, seed])
        self._block: List[float] = []
        self._next = 0
        self._walk = 0.0
        self._walk_t = 0.0
        dof = self._e.noise_dof
        self._t_scale = math.sqrt((dof - 2.0) / dof) if dof > 0.0 else 1.0
        # No drift, Gaussian noise, no outliers: a reading is field + bias + sd N(0, 1),
        # read by the short path of measure (the same operations in the same order).
        self._plain = (self._e.drift_rate == 0.0 and self._e.drift_walk == 0.0
                       and dof == 0.0 and self._e.outlier_probability == 0.0)
        self.readings = 0
        self.outliers = 0

    def _unit_normal(self) -> float:
        if self._next >= len(self._block):
            self._block = self._normal.standard_normal(NORMAL_BLOCK).tolist()
            self._next = 0
        u = self._block[self._next]
        self._next += 1
        return u

    def drift(self, t: float) -> float:
        """Advance the drift walk to ``t`` (s); return ``drift_rate t + W(t)``."""
        e = self._e
        if e.drift_walk > 0.0 and t > self._walk_t:
            self._walk += math.sqrt(e.drift_walk * (t - self._walk_t)) * float(
                self._faults.standard_normal())
            self._walk_t = t
        return e.drift_rate * t + self._walk

    def noise(self) -> float:
        """Draw one noise value: Gaussian or scaled Student-t, plus an outlier now and then."""
        e = self._e
        u = self._unit_normal()
        if e.noise_dof > 0.0:
            u *= self._t_scale / math.sqrt(float(self._faults.chisquare(e.noise_dof))
                                           / e.noise_dof)
        v = self._sd * u
        if e.outlier_probability > 0.0 and float(self._faults.random()) < \
                e.outlier_probability:
            v += e.outlier_scale * self._sd * float(self._faults.standard_normal())
            self.outliers += 1
        return v

    def measure(self, x, s, t: float) -> float:
        """Return one reading at agent position ``x``, source ``s``, time ``t`` (s)."""
        self.readings += 1
        z = self._f.value(x, s) + self._e.bias
        if self._plain:
            i = self._next
            if i < len(self._block):   # _unit_normal without the call
                self._next = i + 1
                return z + self._sd * self._block[i]
            return z + self._sd * self._unit_normal()
        if self._e.drift_rate != 0.0 or self._e.drift_walk > 0.0:
            z += self.drift(t)
        return z + self.noise()
