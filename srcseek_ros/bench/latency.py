"""
Per-hop latency of the graph from a probe's receipt log (part 3c); no ROS imports.

The probe (:mod:`srcseek_ros.bench.latency_probe`) logs, for every ``measurement``,
``estimate``, ``cmd_vel`` and ``/clock`` message, its callback time on the probe's
monotonic clock, the publisher's DDS source timestamp and the middleware's reception time
at the probe (both system clock), in integer nanoseconds.  Matching, on one time base at
a time:

- measurement -> estimate: the estimate whose header stamp equals the measurement's
  (the estimator stamps an estimate with its measurement's stamp);
- estimate -> cmd_vel: the first ``cmd_vel`` received after the estimate;
- the control tick, on sim time at ``phase + k * period``.  The first tick after an
  estimate is the first on that schedule past the sim time of the newest tick trigger
  before the estimate; its wall time is that of the first trigger that reached it, and
  the first ``cmd_vel`` at or after that is the first command that can use the estimate.
  The trigger is what runs guidance's tick: ``/clock`` for ``guidance.tick_source:
  timer`` (its sim-time timer), the odometry for ``odometry`` (the first odometry stamped
  in each period runs the tick; ``sim``'s default).  ``estimate -> tick`` is the wait for
  the tick, ``tick -> cmd_vel`` the part beyond it (the trigger's hop to guidance, its
  tick's work and the ``cmd_vel`` hop; a tick guidance merges into the next shows here as
  one period more).  Timed by ``/clock`` under odometry ticks, the plant's ``/clock``
  (published after the odometry of the same step) could come after the command it
  triggered, and the command would count a period late.

The same matching on source timestamps gives the hops between the publishers' own publish
times (field, estimator, plant's ``/clock``, guidance), free of the probe's own delay;
on reception times, free of the probe's executor queue.
"""

from typing import Dict, List, Optional, Sequence

import numpy as np

# Log row layouts (integer ns): callback (monotonic), header stamp or sim time, source,
# reception (system clock; 0 = not given).
MEAS, EST, CLOCK, ODOM = 'measurement', 'estimate', 'clock', 'odom'
TICK_SOURCES = ('timer', 'odometry')
CMD = 'cmd_vel'  # rows: callback, source, reception (no stamp: Twist)


def quantiles_ms(values_ns: Sequence[float]) -> Dict[str, Optional[float]]:
    """p50 / p99 / max of nanosecond latencies, in milliseconds (``None`` when empty)."""
    arr = np.asarray(values_ns, dtype=float) * 1e-6
    if arr.size == 0:
        return {'p50': None, 'p99': None, 'max': None, 'n': 0}
    return {'p50': float(np.percentile(arr, 50)), 'p99': float(np.percentile(arr, 99)),
            'max': float(arr.max()), 'n': int(arr.size)}


def tick_phase(cmd_sim_ns: np.ndarray, period_ns: int) -> int:
    """Phase of the tick schedule: the most common ``sim time mod period`` at a command."""
    if cmd_sim_ns.size == 0:
        return 0
    values, counts = np.unique(np.mod(cmd_sim_ns, period_ns), return_counts=True)
    return int(values[int(np.argmax(counts))])


def seen_phase(cmd_t: np.ndarray, clock: np.ndarray, period_ns: int) -> int:
    """
    Return the schedule phase the commands suggest (ns): the newest clocks before them.

    A check on the assumed phase; it is right while guidance answers a tick within one
    ``/clock`` step of wall time, and drifts to a later clock step beyond that.
    """
    if not cmd_t.size or not clock.size:
        return 0
    order = np.argsort(clock[:, 0], kind='stable')
    ci = np.searchsorted(clock[order, 0], cmd_t, side='right') - 1
    return tick_phase(clock[order, 1][ci[ci >= 0]], period_ns)


def _hops(meas: np.ndarray, est: np.ndarray, cmd_t: np.ndarray, clock: np.ndarray,
          period_ns: int, phase_ns: int) -> dict:
    """
    All hops on one time base.

    ``meas``, ``est`` and ``clock`` are ``(time, stamp or sim time)`` rows and ``cmd_t``
    command times, all on that base.  For an estimate at time ``t``: the sim time then is
    that of the newest ``/clock`` at or before ``t``; the next tick is the first
    ``phase + k * period`` after it; the tick's time is that of the first ``/clock`` at or
    past the tick; the command that can use the estimate is the first one at or after
    the tick's time.
    """
    meas_t: Dict[int, int] = {}
    for t, stamp in meas:
        meas_t.setdefault(int(stamp), int(t))
    m2e = [int(t) - meas_t[int(stamp)] for t, stamp in est if int(stamp) in meas_t]
    cmd_t = np.sort(cmd_t)
    clock = clock[np.argsort(clock[:, 0], kind='stable')]
    clk_t, reached = clock[:, 0], np.maximum.accumulate(clock[:, 1]) if clock.size else \
        np.zeros(0, dtype=np.int64)
    first, wait, beyond, total = [], [], [], []
    for t, _ in est:
        t = int(t)
        j = int(np.searchsorted(cmd_t, t, side='right'))
        if j < cmd_t.size:
            first.append(int(cmd_t[j]) - t)
        ci = int(np.searchsorted(clk_t, t, side='right')) - 1
        if ci < 0:
            continue
        sim = int(reached[ci])
        tick = (sim - phase_ns) // period_ns * period_ns + phase_ns + period_ns
        ti = int(np.searchsorted(reached, tick, side='left'))
        if ti >= clk_t.size:
            continue
        tick_t = int(clk_t[ti])
        j = int(np.searchsorted(cmd_t, tick_t, side='left'))
        if j >= cmd_t.size:
            continue
        wait.append(tick_t - t)
        beyond.append(int(cmd_t[j]) - tick_t)
        total.append(int(cmd_t[j]) - t)
    return {'measurement_to_estimate_ms': quantiles_ms(m2e),
            'estimate_to_cmd_vel_ms': quantiles_ms(first),
            'estimate_to_next_tick_cmd_vel_ms': quantiles_ms(total),
            'estimate_to_tick_ms': quantiles_ms(wait),
            'estimate_to_cmd_vel_beyond_tick_ms': quantiles_ms(beyond)}


def _array(rows: List[List[int]], width: int) -> np.ndarray:
    arr = np.asarray(rows, dtype=np.int64)
    return arr.reshape(-1, width) if arr.size else np.zeros((0, width), dtype=np.int64)


def analyse(log: Dict[str, List[List[int]]], period_s: float, start_s: float = 0.0,
            end_s: float = float('inf'), phase_s: float = 0.0,
            tick_source: str = 'timer') -> dict:
    """
    Latency figures of one probe log on each time base the log has.

    Time bases: ``callback`` (the probe's monotonic clock at callback entry),
    ``dds_receipt`` (the middleware's reception time at the probe) and ``publish`` (the
    publishers' source timestamps); the last two are left out when the middleware gave
    none (zeros).  Estimates count if stamped in ``(start_s, end_s]`` sim seconds.  The
    tick schedule is ``phase_s + k * period_s`` of sim time (guidance's timer starts with
    sim time 0, before the first ``/clock``); ``tick_source`` (:data:`TICK_SOURCES`, as
    ``guidance.tick_source``) says what triggers a tick: ``/clock`` or the odometry.
    """
    if tick_source not in TICK_SOURCES:
        raise ValueError(f'tick_source {tick_source!r}: one of {", ".join(TICK_SOURCES)}')
    period_ns = int(round(period_s * 1e9))
    phase_ns = int(round(phase_s * 1e9))
    meas, est = _array(log.get(MEAS, []), 4), _array(log.get(EST, []), 4)
    cmd, clock = _array(log.get(CMD, []), 3), _array(log.get(CLOCK, []), 4)
    odom = _array(log.get(ODOM, []), 4)
    if tick_source == 'odometry' and ODOM not in log:
        raise ValueError('odometry ticks need the odometry in the probe log (a probe from '
                         'before it logged odom?)')
    est = est[(est[:, 1] > int(start_s * 1e9)) & (est[:, 1] <= min(end_s * 1e9, 2 ** 62))]
    out: dict = {'counts': {MEAS: len(meas), EST: len(est), CMD: len(cmd), CLOCK: len(clock),
                            ODOM: len(odom)},
                 'tick_phase_ms': phase_ns * 1e-6, 'tick_source': tick_source}
    trigger = odom if tick_source == 'odometry' else clock
    # columns of each time base: (stamped rows, command rows)
    bases = {'callback': (0, 0), 'publish': (2, 1), 'dds_receipt': (3, 2)}

    def has(base: str) -> bool:
        c, k = bases[base]
        return all(a.size and np.all(a[:, col] > 0)
                   for a, col in ((meas, c), (est, c), (cmd, k), (trigger, c)))
    for base in ('callback', 'dds_receipt', 'publish'):
        if base == 'callback' or has(base):
            c, k = bases[base]
            out[base] = _hops(meas[:, [c, 1]], est[:, [c, 1]], cmd[:, k], trigger[:, [c, 1]],
                              period_ns, phase_ns)
    c, k = bases['publish' if 'publish' in out else 'callback']
    out['tick_phase_seen_ms'] = seen_phase(cmd[:, k], trigger[:, [c, 1]], period_ns) * 1e-6
    return out
