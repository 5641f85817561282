"""
Run metrics: per-switching-point series and the paper's summary figures.

The batch simulator fills a :class:`RunRecorder` as it runs; the bag analysis builds the
same series from a recording.  Both summarise with :func:`summarize_run`.
"""

from dataclasses import asdict, dataclass, field as dc_field
import math
from typing import List, Optional

import numpy as np

SUCCESS_DISTANCE_M = 3.0
NEAR_DISTANCE_M = 2.0


@dataclass
class SwitchRecord:
    """What was true and estimated at one switching point."""

    time_s: float
    loop: int
    agent: tuple
    estimate: tuple
    truth: Optional[tuple]
    estimation_error_m: Optional[float]
    distance_m: Optional[float]
    trace_p: float
    lam: float


@dataclass
class RunRecorder:
    """Accumulates path length, distances and switching points during a run."""

    path_length_m: float = 0.0
    min_distance_m: float = math.inf
    time_to_2m_s: Optional[float] = None
    switches: List[SwitchRecord] = dc_field(default_factory=list)
    max_abs_omega: float = 0.0
    max_omega_change: float = 0.0
    max_speed_change: float = 0.0
    time_after_2m_s: float = 0.0
    time_within_3m_after_2m_s: float = 0.0
    _last_xy: Optional[tuple] = None
    _last_cmd: Optional[tuple] = None
    _last_t: Optional[float] = None
    _last_within: bool = False

    def on_pose(self, t: float, xy, truth) -> None:
        """Record the agent at ``xy`` and the source at ``truth`` at time ``t``."""
        x = xy[0]
        y = xy[1]
        last = self._last_xy
        if last is not None:
            self.path_length_m += math.hypot(x - last[0], y - last[1])
        self._last_xy = (x, y)
        if self.time_to_2m_s is not None and self._last_t is not None:
            span = t - self._last_t
            self.time_after_2m_s += span
            if self._last_within:
                self.time_within_3m_after_2m_s += span
        self._last_t = t
        if truth is not None:
            d = math.hypot(x - truth[0], y - truth[1])
            if d < self.min_distance_m:
                self.min_distance_m = d
            if self.time_to_2m_s is None and d <= NEAR_DISTANCE_M:
                self.time_to_2m_s = t
            self._last_within = d <= SUCCESS_DISTANCE_M

    def on_command(self, v: float, omega: float) -> None:
        """Record a command: the largest turn rate and the largest change from the last."""
        # ``if b > a: a = b`` is ``a = max(a, b)`` (the same result, NaN included), unrolled
        # because it runs every tick.
        a = abs(omega)
        if a > self.max_abs_omega:
            self.max_abs_omega = a
        last = self._last_cmd
        if last is not None:
            a = abs(v - last[0])
            if a > self.max_speed_change:
                self.max_speed_change = a
            a = abs(omega - last[1])
            if a > self.max_omega_change:
                self.max_omega_change = a
        self._last_cmd = (v, omega)

    def on_switch(self, t: float, loop: int, agent, estimate, truth, trace_p: float,
                  lam: float) -> None:
        """Record one switching point."""
        err = dist = None
        if truth is not None:
            if estimate is not None:
                err = math.hypot(estimate[0] - truth[0], estimate[1] - truth[1])
            dist = math.hypot(agent[0] - truth[0], agent[1] - truth[1])
        self.switches.append(SwitchRecord(
            t, loop, (float(agent[0]), float(agent[1])),
            None if estimate is None else (float(estimate[0]), float(estimate[1])),
            None if truth is None else (float(truth[0]), float(truth[1])),
            err, dist, float(trace_p), float(lam)))

    def series(self) -> List[dict]:
        """Switching points as plain dicts (JSON-ready)."""
        return [asdict(s) for s in self.switches]


def final_metrics(recorder: RunRecorder, agent_xy, estimate_xy, truth_xy) -> dict:
    """
    Terminal figures of a run: errors at its end, and the recorder's aggregates.

    ``estimate_xy`` is ``None`` for a method without an estimate (no terminal error).
    ``stay_within_3m_share`` is the share of the time after first reaching 2 m spent
    within 3 m (``None`` if 2 m was never reached); the command figures are the largest
    ``|omega|`` commanded and the largest change of ``omega`` and ``v`` from one tick to
    the next.
    """
    after = recorder.time_after_2m_s
    out = {
        'loops': len(recorder.switches),
        'path_length_m': recorder.path_length_m,
        'time_to_2m_s': recorder.time_to_2m_s,
        'min_distance_m': None if math.isinf(recorder.min_distance_m)
        else recorder.min_distance_m,
        'terminal_error_m': None,
        'final_distance_m': None,
        'stay_within_3m_share': (recorder.time_within_3m_after_2m_s / after if after > 0.0
                                 else (None if recorder.time_to_2m_s is None else 1.0)),
        'max_abs_omega_rad_s': recorder.max_abs_omega,
        'max_omega_change_rad_s': recorder.max_omega_change,
        'max_speed_change_m_s': recorder.max_speed_change,
    }
    if truth_xy is not None:
        if estimate_xy is not None:
            out['terminal_error_m'] = math.hypot(estimate_xy[0] - truth_xy[0],
                                                 estimate_xy[1] - truth_xy[1])
        out['final_distance_m'] = math.hypot(agent_xy[0] - truth_xy[0],
                                             agent_xy[1] - truth_xy[1])
    return out


def _stats(values) -> dict:
    vals = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if vals.size == 0:
        return {'median': None, 'mean': None, 'p90': None, 'n': 0}
    return {'median': float(np.median(vals)), 'mean': float(np.mean(vals)),
            'p90': float(np.percentile(vals, 90)), 'n': int(vals.size)}


def summarize_runs(runs: List[dict]) -> dict:
    """Median, mean and 90th percentile over runs, and the success rate (final <= 3 m)."""
    finals = [r.get('final_distance_m') for r in runs]
    success = [d is not None and d <= SUCCESS_DISTANCE_M for d in finals]
    reached = [r['time_to_2m_s'] for r in runs if r.get('time_to_2m_s') is not None]
    return {
        'runs': len(runs),
        'terminal_error_m': _stats(r.get('terminal_error_m') for r in runs),
        'final_distance_m': _stats(finals),
        'min_distance_m': _stats(r.get('min_distance_m') for r in runs),
        'time_to_2m_s': _stats(reached),
        'loops': _stats(r.get('loops') for r in runs),
        'success_rate': float(np.mean(success)) if runs else None,
        'reached_2m_rate': len(reached) / len(runs) if runs else None,
        'stopped_early_rate': float(np.mean([bool(r.get('stopped_early')) for r in runs]))
        if runs else None,
    }
