"""
ESC, extremum seeking for a nonholonomic unicycle (cochran2009nonholonomic).

The law of Cochran and Krstic (IEEE TAC 54(4), 2009, "Nonholonomic source seeking with
tuning of angular velocity"): constant forward speed ``V_c`` and the turn rate

    omega(t) = a w cos(w t) + c xi(t) sin(w t),   xi = s / (s + h) [J],

``J`` the sensor reading, ``xi`` its high-pass (washout) filtered value.  ``a`` =
``esc.dither_amplitude`` (rad), ``w`` = ``esc.dither_frequency`` (rad/s), ``c`` =
``esc.gain`` (rad/s per field unit; ``c > 0`` climbs to a maximum), ``h`` =
``esc.highpass_cutoff`` (rad/s).

Choices of this implementation: ``V_c`` = ``agent.speed``; the commanded turn rate is
saturated at ``+-agent.turn_rate`` (the common bound of the comparison; the published law
has no bound); the washout is discretised exactly for a reading held over the sample
interval, ``dt`` between the readings' stamps (``eta += (1 - exp(-h dt)) (z - eta)``,
``xi = z - eta``), starting at the first
reading (``xi = 0``); ``t`` is counted from the first tick after a reset; the command is
the law sampled at the start of each control tick.  ESC has no switching points and no
natural stop: it tracks, circling the source.  No field model and no estimate are used.
Tuned (``config/peers_tuned.yaml``): the raw reading, gain 10 (the log reading, the
quadratic map of Cochran and Krstic's analysis, did as well in the batch but drove away
over DDS).
"""

from dataclasses import dataclass
import math
from typing import Optional

from srcseek_ros.core.guidance import Command, SEEKING
from srcseek_ros.core.methods._loops import check, motion_checks
from srcseek_ros.core.unicycle import Pose2D

READINGS = ('raw', 'log')


@dataclass(frozen=True)
class EscConfig:
    """ESC settings: the shared unicycle bounds and the method's own parameters."""

    speed: float = 0.6
    turn_rate: float = 0.6
    initial_turn: int = 1
    dither_amplitude: float = 1.0
    dither_frequency: float = 0.5
    gain: float = 10.0
    highpass_cutoff: float = 1.0
    reading: str = 'raw'
    log_floor: float = 0.01

    def __post_init__(self):
        check('esc', motion_checks(self.speed, self.turn_rate, self.initial_turn) + [
            (math.isfinite(self.dither_amplitude) and 0.0 < self.dither_amplitude <= math.pi,
             'dither_amplitude must be in (0, pi] rad'),
            (math.isfinite(self.dither_frequency) and 0.0 < self.dither_frequency <= 100.0,
             'dither_frequency must be in (0, 100] rad/s'),
            (math.isfinite(self.gain) and 0.0 < self.gain <= 1e6, 'gain must be in (0, 1e6]'),
            (math.isfinite(self.highpass_cutoff) and 0.0 < self.highpass_cutoff <= 100.0,
             'highpass_cutoff must be in (0, 100] rad/s'),
            (self.reading in READINGS, f'reading must be one of {READINGS}'),
            (math.isfinite(self.log_floor) and self.log_floor > 0.0, 'log_floor must be > 0')])


class ExtremumSeeking:
    """Dithered turn rate demodulated by the washout-filtered reading."""

    uses_estimate = False

    def __init__(self, config: EscConfig = EscConfig()):
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Restart the dither clock and the washout filter."""
        self.state = SEEKING
        self.loop = 0
        self.stop_reason = ''
        self.last_event = None
        self.turn_sign = self.config.initial_turn
        self.xi = 0.0
        self._eta: Optional[float] = None
        self._t0: Optional[float] = None
        self._t: Optional[float] = None
        self._last_meas_t: Optional[float] = None

    @property
    def converged(self) -> bool:
        """ESC never stops (tracking)."""
        return False

    def set_estimate(self, position, trace_p: float, **_more) -> None:
        """ESC uses no estimate (accepted and ignored, so any method can be fed alike)."""

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """Washout-filter a reading stamped ``t`` (``None``: made at the latest tick)."""
        if not math.isfinite(z) or self._t is None:
            return
        t = self._t if t is None else t
        if self._last_meas_t is not None and t < self._last_meas_t:
            return   # older than the last reading: the filter runs forward in time only
        if self.config.reading == 'log':
            z = math.log(max(z, self.config.log_floor))
        if self._eta is None:
            self._eta = z
        else:
            dt = t - self._last_meas_t   # the interval between the readings' own stamps
            self._eta += (1.0 - math.exp(-self.config.highpass_cutoff * dt)) * (z - self._eta)
        self._last_meas_t = t
        self.xi = z - self._eta

    def turn_rate_at(self, t: float) -> float:
        """Return the law's turn rate at ``t`` (s since the first tick), saturated."""
        cfg = self.config
        w = cfg.dither_frequency
        omega = cfg.dither_amplitude * w * math.cos(w * t) + cfg.gain * self.xi * math.sin(w * t)
        return min(max(omega, -cfg.turn_rate), cfg.turn_rate)

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds (``pose`` is not used: the law is open loop)."""
        if self._t0 is None:
            self._t0 = t
        self._t = t
        omega = self.turn_rate_at(t - self._t0)
        self.turn_sign = 1 if omega >= 0.0 else -1
        return Command(self.config.speed, omega)
