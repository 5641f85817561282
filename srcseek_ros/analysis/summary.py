"""
Metrics of a recorded run, computed by the core's :mod:`srcseek_ros.core.metrics`.

The bag's odometry feeds :meth:`RunRecorder.on_pose` (path length, minimum distance, time
to 2 m) and each recorded switching point :meth:`RunRecorder.on_switch`, with

- time: the switching point's stamp, relative to the run's start (the earliest odometry,
  measurement or estimate stamp);
- loop index: its rank by stamp, from 1 (the core numbers loops the same way); the run's
  switching points are those stamped at or before its end (:func:`end_time`), whatever
  order they were received in;
- agent: the switching point's position;
- estimate and tr(P): the latest ``estimate`` stamped at or before the switch;
- truth: ``source/truth`` interpolated linearly at the switch stamp, held at the ends for
  at most ``TRUTH_HOLD_S``;
- lambda: the ``guidance/lambda`` message of the same index (it has no header).

Terminal figures use the last odometry pose, the last estimate and the truth at the
last pose; the final field estimate is the last ``estimate/field`` (and its sd) up to the
run's end.  Whatever needs a topic the bag lacks is ``None`` and listed under ``skipped``
with the reason.
"""

from dataclasses import replace
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from srcseek_ros.analysis.bagread import FIELD_PARAMS, RunSeries, Series
from srcseek_ros.core.guidance import CONVERGED
from srcseek_ros.core.metrics import final_metrics, RunRecorder

TRUTH_HOLD_S = 1.0
# guidance/state values in which guidance is not seeking: a stop, and the node's own two
# (nodes/guidance.py HOLDING and WAITING; that module needs rclpy, this one does not)
NOT_SEEKING = (CONVERGED, 'holding', 'waiting')
NO_TRUTH = 'no source/truth topic in the bag (e.g. a real-robot run): the true source is unknown'
NO_ESTIMATE = 'no estimate topic in the bag'
NO_SWITCHES = 'no guidance/switch_point messages in the bag'
NO_FIELD = 'no estimate/field topic in the bag (recorded before it was)'
REESTIMATED_FIELD = 'the recorded estimate/field belongs to the recorded estimate, not this one'
TRUTH_METRICS = ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'time_to_2m_s')


def truth_at(truth: Optional[Series], t: np.ndarray) -> Optional[np.ndarray]:
    """Truth interpolated at times ``t`` as an (n, 2) array; NaN rows beyond the hold."""
    if truth is None or len(truth) == 0:
        return None
    tt = truth['t']
    out = np.column_stack([np.interp(t, tt, truth['x']), np.interp(t, tt, truth['y'])])
    outside = (t < tt[0] - TRUTH_HOLD_S) | (t > tt[-1] + TRUTH_HOLD_S)
    out[outside] = np.nan
    return out


def latest_index(times: np.ndarray, t: float) -> Optional[int]:
    """Index of the last sample stamped at or before ``t`` (1 us tolerance), or None."""
    i = int(np.searchsorted(times, t + 1e-6, side='right')) - 1
    return i if i >= 0 else None


def _xy(row) -> Optional[tuple]:
    if row is None or not (math.isfinite(row[0]) and math.isfinite(row[1])):
        return None
    return (float(row[0]), float(row[1]))


def clean(value):
    """``value`` with numpy scalars made plain and non-finite floats made None (JSON-safe)."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _until(series: Series, t_end: float) -> Series:
    """Keep the samples up to and including ``t_end``."""
    keep = series['t'] <= t_end
    return Series({k: v[keep] for k, v in series.columns.items()})


def _poses_without_truth(odom: Series, truth_odom: Optional[np.ndarray],
                         measurement: Series) -> int:
    """
    Count the poses with no truth although the sensor ran then (a gap worth a warning).

    Poses before the first measurement are the graph's start-up edge (the start pose
    repeated before time runs): expected to lie outside the truth recording, left out of
    the distances silently; the shut-down edge after the last one is cut off the run.
    """
    if truth_odom is None:
        return 0
    missing = np.isnan(truth_odom[:, 0])
    if len(measurement):
        t = odom['t']
        missing &= (t >= measurement['t'][0]) & (t <= measurement['t'][-1])
    return int(missing.sum())


def final_field(field: Optional[Series], t0: float) -> Optional[dict]:
    """Return the last field estimate: time, sample count, per parameter value and sd."""
    if field is None or len(field) == 0:
        return None
    out = {'time_s': float(field['t'][-1] - t0), 'samples': len(field)}
    for name in FIELD_PARAMS:
        out[name] = {'value': float(field[name][-1]), 'sd': float(field[name + '_sd'][-1])}
    return out


def end_time(run: RunSeries) -> Optional[float]:
    """
    Where the run ends: the stamp of the last stop it did not leave, or None.

    A stop is final unless guidance watches it (``guidance.resume_sigma``): ``sim`` ends the
    run at a final stop, and what the bag holds after it is the graph shutting down.
    ``guidance/converged`` carries each stop's stamp.  A run that sought again after its
    last stop (a state other than converged, holding or waiting logged after the last
    ``converged``) ends with its recording (None), as a watched batch run ends at its
    duration.  Bags older than ``guidance/converged`` have only the
    ``converged`` state, a String without a header, so its receipt (log) time stands in.
    """
    last_stop = max((t for t, state in run.states if state == CONVERGED), default=None)
    if last_stop is not None and any(t > last_stop and state not in NOT_SEEKING
                                     for t, state in run.states):
        return None
    if len(run.converged):
        return float(run.converged[-1])
    return last_stop


def summarize(run: RunSeries, estimate: Optional[Series] = None) -> dict:
    """
    Summary of a run: the core metrics, per-switch series and what was skipped, and why.

    ``estimate`` replaces the recorded estimates (``reestimate`` passes its own); the
    recorded field estimate is then left out, as it is not the replacement's.
    """
    est = run.estimate if estimate is None else estimate
    field = run.field if estimate is None else None
    t0 = run.start_time
    t_end = end_time(run)
    ends_at_stop = t_end is not None
    if len(run.measurement):
        # Poses more than TRUTH_HOLD_S after the last measurement are the shut-down edge
        # (the sensor has stopped): not part of the run.
        sensor_end = float(run.measurement['t'][-1]) + TRUTH_HOLD_S
        t_end = sensor_end if t_end is None else min(t_end, sensor_end)
    if t_end is not None:
        run = replace(run, odom=_until(run.odom, t_end), switch=_until(run.switch, t_end),
                      truth=None if run.truth is None else _until(run.truth, t_end))
        est = _until(est, t_end)
        field = None if field is None else _until(field, t_end)
    skipped: Dict[str, str] = {}
    has_truth = run.truth is not None and len(run.truth) > 0
    has_est = len(est) > 0
    rec = RunRecorder()
    odom = run.odom
    truth_odom = truth_at(run.truth, odom['t'])
    for i in range(len(odom)):
        truth = None if truth_odom is None else _xy(truth_odom[i])
        rec.on_pose(float(odom['t'][i] - t0), (odom['x'][i], odom['y'][i]), truth)
    sw = run.switch
    truth_sw = truth_at(run.truth, sw['t'])
    for i in range(len(sw)):
        t = float(sw['t'][i])
        j = latest_index(est['t'], t) if has_est else None
        if j is None:
            xy, trace = (math.nan, math.nan), math.nan
        else:
            xy, trace = (est['x'][j], est['y'][j]), est['pxx'][j] + est['pyy'][j]
        lam = float(run.lam[i]) if i < len(run.lam) else math.nan
        truth = None if truth_sw is None else _xy(truth_sw[i])
        rec.on_switch(t - t0, i + 1, (sw['x'][i], sw['y'][i]), xy, truth, trace, lam)
    agent = (odom['x'][-1], odom['y'][-1])
    last_est = (est['x'][-1], est['y'][-1]) if has_est else (math.nan, math.nan)
    last_truth = None if truth_odom is None else _xy(truth_odom[-1])
    metrics = final_metrics(rec, agent, last_est, last_truth)
    if not has_est and last_truth is not None:
        metrics['terminal_error_m'] = None
    metrics.update({
        'duration_s': float(odom['t'][-1] - t0),
        'final_agent': list(agent),
        'final_estimate': list(last_est) if has_est else None,
        'final_truth': None if last_truth is None else list(last_truth),
        'final_trace_p': float(est['pxx'][-1] + est['pyy'][-1]) if has_est else None,
        'final_state': run.states[-1][1] if run.states else None,
        'converged': any(s == CONVERGED for _, s in run.states),
        # stops (each stamped on guidance/converged) and whether the run ended at the last
        'stops': len(run.converged) or sum(s == CONVERGED for _, s in run.states),
        'ends_at_stop': ends_at_stop,
        'measurements': len(run.measurement),
        'estimates': len(est),
    })
    if not has_truth:
        for name in TRUTH_METRICS + ('series: truth, estimation_error_m, distance_m',):
            skipped[name] = NO_TRUTH
    if not has_est:
        skipped['terminal_error_m'] = NO_ESTIMATE if has_truth else NO_TRUTH + '; ' + NO_ESTIMATE
        skipped['series: estimate, trace_p'] = NO_ESTIMATE
    if len(sw) == 0:
        skipped['series (per switching point)'] = NO_SWITCHES
    field_estimate = final_field(field, t0)
    if field_estimate is None:
        skipped['field estimate'] = NO_FIELD if estimate is None or run.field is None \
            else REESTIMATED_FIELD
    warnings = list(run.warnings)
    if len(sw) and len(run.lam) != len(sw):
        warnings.append(f'{len(sw)} switching points but {len(run.lam)} lambda messages: '
                        'lambda paired by order where both exist')
    n = _poses_without_truth(odom, truth_odom, run.measurement)
    if has_truth and n:
        warnings.append(f'{n} odometry samples taken while the sensor ran lie more than '
                        f'{TRUTH_HOLD_S} s from any truth sample; distances there are not '
                        'counted')
    return clean({
        'bag': run.path,
        'start_time_s': t0,
        'topics': {name: {'type': info.type_name, 'count': info.count}
                   for name, info in sorted(run.topics.items())},
        'topic_names': run.names,
        'metrics': metrics,
        'switches': rec.series(),
        'field_estimate': field_estimate,
        'skipped': skipped,
        'warnings': warnings,
    })


# -- comparisons over runs -------------------------------------------------------------------
def loop_curve(runs: Sequence[Sequence[dict]], key: str) -> Dict[str, List]:
    """
    Median and quartiles of ``key`` per loop index over runs' switch series.

    Each run is a list of switch records (``loop`` and ``key`` fields, as in
    ``summary.json`` or ``batch --json``); loops with no value in any run are left out.
    """
    by_loop: Dict[int, List[float]] = {}
    for switches in runs:
        for s in switches:
            v = s.get(key)
            if v is not None and math.isfinite(v):
                by_loop.setdefault(int(s['loop']), []).append(float(v))
    loops = sorted(by_loop)
    vals = [np.asarray(by_loop[k]) for k in loops]
    return {
        'loop': loops,
        'median': [float(np.median(v)) for v in vals],
        'q25': [float(np.percentile(v, 25)) for v in vals],
        'q75': [float(np.percentile(v, 75)) for v in vals],
        'n': [int(v.size) for v in vals],
    }
