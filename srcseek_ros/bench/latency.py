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
- the control tick: guidance's timer runs on sim time at ``phase + k * period``.  The tick
  that sent a ``cmd_vel`` is the last tick at or before the newest ``/clock`` received
  before that command; the tick's wall time is the receipt of the first ``/clock`` that
  reached it.  ``estimate -> tick`` is the wait for the tick, ``tick -> cmd_vel`` the part
  beyond it (guidance's ``/clock`` hop, its tick's work and the ``cmd_vel`` hop).

The same matching on source timestamps gives the hops between the publishers' own publish
times (field, estimator, plant's ``/clock``, guidance), free of the probe's own delay;
on reception times, free of the probe's executor queue.
"""

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

# Log row layouts (integer ns): callback (monotonic), header stamp or sim time, source,
# reception (system clock; 0 = not given).
MEAS, EST, CLOCK = 'measurement', 'estimate', 'clock'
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


def command_ticks(cmd_t: np.ndarray, clock: np.ndarray,
                  period_ns: int) -> Tuple[np.ndarray, int]:
    """
    Return the sim time of the tick that sent each command (-1: before any ``/clock``).

    ``cmd_t`` are command times and ``clock`` ``(time, sim time)`` rows on one time base;
    a command belongs to the last tick at or before the newest ``/clock`` preceding it.
    Also returns the schedule's phase (ns).
    """
    order = np.argsort(clock[:, 0], kind='stable')
    clk_t, clk_sim = clock[order, 0], clock[order, 1]
    ci = np.searchsorted(clk_t, cmd_t, side='right') - 1
    ok = ci >= 0
    sim = clk_sim[np.maximum(ci, 0)] if clk_sim.size else np.zeros(cmd_t.size, np.int64)
    phase = tick_phase(sim[ok], period_ns)
    return np.where(ok, (sim - phase) // period_ns * period_ns + phase, -1), phase


def _tick_times(tick_sim: np.ndarray, clock: np.ndarray) -> np.ndarray:
    """Time of the first ``/clock`` row ``(time, sim)`` at or past each tick (-1: none)."""
    out = np.full(tick_sim.size, -1, dtype=np.int64)
    if not clock.size:
        return out
    clock = clock[np.argsort(clock[:, 0], kind='stable')]
    reached = np.maximum.accumulate(clock[:, 1])
    ti = np.searchsorted(reached, tick_sim, side='left')
    valid = (tick_sim >= 0) & (ti < clock.shape[0])
    out[valid] = clock[ti[valid], 0]
    return out


def _hops(meas: np.ndarray, est: np.ndarray, cmd_t: np.ndarray, tick_sim: np.ndarray,
          clock: np.ndarray) -> dict:
    """
    All hops on one time base.

    ``meas``, ``est`` and ``clock`` are ``(time, stamp or sim time)`` rows and ``cmd_t``
    command times, all on that base; ``tick_sim`` is the tick of each command.
    """
    meas_t: Dict[int, int] = {}
    for t, stamp in meas:
        meas_t.setdefault(int(stamp), int(t))
    m2e = [int(t) - meas_t[int(stamp)] for t, stamp in est if int(stamp) in meas_t]
    order = np.argsort(cmd_t, kind='stable')
    cmd_t, tick_sim = cmd_t[order], tick_sim[order]
    tick_t = _tick_times(tick_sim, clock)
    e2c, wait, beyond = [], [], []
    for t, _ in est:
        j = int(np.searchsorted(cmd_t, t, side='right'))
        if j >= cmd_t.size:
            continue
        e2c.append(int(cmd_t[j]) - int(t))
        if tick_t[j] >= 0:
            wait.append(int(tick_t[j]) - int(t))
            beyond.append(int(cmd_t[j]) - int(tick_t[j]))
    tick_to_cmd = [int(c - k) for c, k in zip(cmd_t, tick_t) if k >= 0]
    return {'measurement_to_estimate_ms': quantiles_ms(m2e),
            'estimate_to_cmd_vel_ms': quantiles_ms(e2c),
            'estimate_to_tick_ms': quantiles_ms(wait),
            'estimate_to_cmd_vel_beyond_tick_ms': quantiles_ms(beyond),
            'tick_to_cmd_vel_ms': quantiles_ms(tick_to_cmd)}


def _array(rows: List[List[int]], width: int) -> np.ndarray:
    arr = np.asarray(rows, dtype=np.int64)
    return arr.reshape(-1, width) if arr.size else np.zeros((0, width), dtype=np.int64)


def analyse(log: Dict[str, List[List[int]]], period_s: float, start_s: float = 0.0,
            end_s: float = float('inf')) -> dict:
    """
    Latency figures of one probe log on each time base the log has.

    Time bases: ``callback`` (the probe's monotonic clock at callback entry),
    ``dds_receipt`` (the middleware's reception time at the probe) and ``publish`` (the
    publishers' source timestamps); the last two are left out when the middleware gave
    none (zeros).  Estimates count if stamped in ``(start_s, end_s]`` sim seconds.
    """
    period_ns = int(round(period_s * 1e9))
    meas, est = _array(log.get(MEAS, []), 4), _array(log.get(EST, []), 4)
    cmd, clock = _array(log.get(CMD, []), 3), _array(log.get(CLOCK, []), 4)
    est = est[(est[:, 1] > int(start_s * 1e9)) & (est[:, 1] <= min(end_s * 1e9, 2 ** 62))]
    out: dict = {'counts': {MEAS: len(meas), EST: len(est), CMD: len(cmd), CLOCK: len(clock)}}
    # columns of each time base: (stamped rows, command rows)
    bases = {'callback': (0, 0), 'publish': (2, 1), 'dds_receipt': (3, 2)}

    def has(base: str) -> bool:
        c, k = bases[base]
        return all(a.size and np.all(a[:, col] > 0)
                   for a, col in ((meas, c), (est, c), (cmd, k), (clock, c)))
    present = ['callback'] + [b for b in ('publish', 'dds_receipt') if has(b)]
    # Which tick sent each command: from publish times if there are any (causal: the plant
    # published the /clock before guidance's tick published the command), else receipts.
    first = next(b for b in ('publish', 'dds_receipt', 'callback') if b in present)
    c, k = bases[first]
    tick_sim, phase = command_ticks(cmd[:, k], clock[:, [c, 1]], period_ns)
    out['tick_phase_ms'] = phase * 1e-6
    out['ticks_from'] = first
    for base in ('callback', 'dds_receipt', 'publish'):
        if base in present:
            c, k = bases[base]
            out[base] = _hops(meas[:, [c, 1]], est[:, [c, 1]], cmd[:, k], tick_sim,
                              clock[:, [c, 1]])
    return out
