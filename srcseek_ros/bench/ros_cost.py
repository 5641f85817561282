"""
Part 3b - the ROS graph: real-time factors, dropped measurements, latency, CPU per node.

Part 3c - latency per hop at microsecond resolution: the same runs with a probe
subscriber (:mod:`srcseek_ros.bench.latency_probe`) beside the graph, analysed by
:mod:`srcseek_ros.bench.latency`.

Each run is ``python -m srcseek_ros sim`` in a child process, in a domain id claimed for
it (``claim_domain``) with localhost-only discovery (``graph_env``), once per bring-up
(:data:`BRINGUP_ARGS`): one process per node on rclpy's SingleThreadedExecutor
(``processes``, ``sim --executor single``), the same with its EventsExecutor in every node
(``events``, ``sim``'s default; before session 11 not in the recorder) and
``--composed`` (every node in the ``sim`` process, one executor).  CPU
is read from ``/proc/<pid>/stat``: per node of the bring-up's children, ``bringup`` = the
``sim`` process itself (its monitor; with ``--composed`` the whole graph); message counts,
stamps and the plant's achieved real-time factor from the bag it records.
"""

import importlib.util
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional

import numpy as np

NODE_NAMES = ('plant', 'field', 'estimator', 'guidance', 'recorder')
# Bring-up name -> the ``sim`` arguments that select it.
BRINGUP_ARGS = {'processes': ['--executor', 'single'], 'events': ['--executor', 'events'],
                'composed': ['--composed']}
BRINGUPS = tuple(BRINGUP_ARGS)
LATENCY_BRINGUPS = ('processes', 'events')


def available() -> Optional[str]:
    """``None`` if the graph can run here, else the reason it cannot."""
    for module in ('rclpy', 'mcap', 'mcap_ros2'):
        if importlib.util.find_spec(module) is None:
            return f'{module} is not importable'
    if importlib.util.find_spec('srcseek_ros.bringup.sim') is None:
        return 'the sim bring-up does not exist yet'
    if not Path('/proc/self/stat').exists():
        return '/proc is not available for CPU accounting'
    return None


def _children(pid: int) -> List[int]:
    out = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _cpu_ticks(pid: int) -> Optional[int]:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return int(fields[11]) + int(fields[12])  # utime + stime


def _node_of(pid: int) -> Optional[str]:
    """Return the executable a child runs: the word after ``-m srcseek_ros``."""
    try:
        words = [w.decode(errors='replace')
                 for w in Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')]
    except OSError:
        return None
    if 'srcseek_ros' in words:
        i = words.index('srcseek_ros')
        if i + 1 < len(words) and words[i + 1] in NODE_NAMES:
            return words[i + 1]
    return None


def _stamp_ns(msg) -> int:
    st = msg.header.stamp
    return st.sec * 10 ** 9 + st.nanosec


def _bag_data(bag: Path) -> dict:
    """
    Read counts per topic, measurement and estimate stamps, cmd_vel receipts (sim ns).

    Also the plant's last reported ``achieved_real_time_factor`` (sim s per wall s since
    simulated time started, from its /diagnostics), or None.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    counts: Dict[str, int] = {}
    meas: List[int] = []
    est: List[tuple] = []
    cmd_log: List[int] = []
    achieved = None
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(
                    topics=['measurement', '/measurement', 'estimate', '/estimate',
                            'cmd_vel', '/cmd_vel', '/diagnostics'], log_time_order=True):
                topic = channel.topic.lstrip('/')
                if topic == 'diagnostics':
                    achieved = _achieved_rtf(decoded, achieved)
                    continue
                counts[topic] = counts.get(topic, 0) + 1
                if topic == 'measurement':
                    meas.append(_stamp_ns(decoded))
                elif topic == 'estimate':
                    est.append((message.log_time, _stamp_ns(decoded)))
                elif topic == 'cmd_vel':
                    cmd_log.append(message.log_time)
    return {'counts': counts, 'measurement_stamps': meas, 'estimates': est,
            'cmd_log': sorted(cmd_log), 'achieved_rtf': achieved}


def _achieved_rtf(diagnostics, previous: Optional[float]) -> Optional[float]:
    """Return the plant's ``achieved_real_time_factor`` in a DiagnosticArray, or ``previous``."""
    for status in diagnostics.status:
        if status.name.endswith(': plant'):
            for kv in status.values:
                if kv.key == 'achieved_real_time_factor':
                    try:
                        return float(kv.value) or previous
                    except ValueError:
                        return previous
    return previous


def _window_figures(data: dict, t_end: float, period: float) -> dict:
    """Count drops and latency of the measurements stamped in (0, t_end] (sim time)."""
    end_ns = int(t_end * 1e9)
    meas = sorted({m for m in data['measurement_stamps'] if 0 < m <= end_ns})
    fused = {st for _, st in data['estimates']}
    expected = int(math.floor(t_end / period + 1e-9))
    unfused = [m for m in meas if m not in fused]
    cmd = np.array(data['cmd_log'], dtype=np.int64)
    lat = []
    for log_ns, stamp_ns in data['estimates']:
        if not 0 < stamp_ns <= end_ns:
            continue
        i = int(np.searchsorted(cmd, log_ns, side='left'))
        if i < cmd.size:
            lat.append((int(cmd[i]) - stamp_ns) * 1e-9)
    return {'expected_measurements': expected, 'bag_measurements': len(meas),
            'bag_estimates': len(meas) - len(unfused),
            'not_published': max(0, expected - len(meas)), 'not_fused': len(unfused),
            'dropped': max(0, expected - len(meas)) + len(unfused), 'latency_sim_s': lat}


def _start_probe(env: dict, log_path: Path, out_json: Path) -> subprocess.Popen:
    """Start the latency probe in the graph's domain; return once it has subscribed."""
    log = open(log_path, 'w', encoding='utf-8')
    proc = subprocess.Popen([sys.executable, '-m', 'srcseek_ros.bench.latency_probe',
                             '--out', str(out_json)], env=env, stdout=subprocess.PIPE,
                            stderr=log, text=True)
    line = proc.stdout.readline()  # 'latency_probe: subscribed' (or EOF if it died)
    log.write(line)
    log.close()
    return proc


def _stop_probe(proc: subprocess.Popen, out_json: Path) -> Optional[dict]:
    """Stop the probe (SIGTERM); its receipt log, or ``None`` if it wrote none."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
    if not out_json.exists():
        return None
    return json.loads(out_json.read_text(encoding='utf-8'))


def run_one(params: Path, rtf: float, duration: float, out: Path,
            probe: bool = False, bringup: str = 'processes') -> dict:
    """
    One ``sim`` run at ``rtf``: counts, drops, latency, CPU per node (and probe log).

    ``bringup``: a key of :data:`BRINGUP_ARGS`.
    """
    from srcseek_ros.bringup.sim import read_all_params, SIM_TICK_SOURCE
    from srcseek_ros.core.params import load
    from srcseek_ros.ros_env import claim_domain, graph_env
    if bringup not in BRINGUP_ARGS:
        raise ValueError(f'bring-up {bringup!r}: one of {", ".join(BRINGUPS)}')
    loaded = load(str(params))
    tick_source = read_all_params(str(params)).get('guidance.tick_source', SIM_TICK_SOURCE)
    period = loaded['sim.measurement_period']
    claim = claim_domain()
    env = graph_env(claim.domain_id)
    cmd = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(params), '--rtf',
           str(rtf), '--duration', str(duration), '--out', str(out), '--domain-id',
           str(claim.domain_id)] + BRINGUP_ARGS[bringup]
    ticks: Dict[int, int] = {}
    names: Dict[int, str] = {}
    probe_proc = None
    probe_json = out.parent / f'{out.name}.probe.json'
    try:
        if probe:
            probe_proc = _start_probe(env, out.parent / f'{out.name}.probe.log', probe_json)
        wall0 = time.monotonic()
        with open(out.parent / f'{out.name}.log', 'w', encoding='utf-8') as log:
            proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
            names[proc.pid] = 'bringup'
            while proc.poll() is None:
                t = _cpu_ticks(proc.pid)
                if t is not None:
                    ticks[proc.pid] = t
                for child in _children(proc.pid):
                    name = names.get(child) or _node_of(child)
                    if name is None:
                        continue
                    names[child] = name
                    t = _cpu_ticks(child)
                    if t is not None:
                        ticks[child] = t
                time.sleep(0.25)
            code = proc.returncode
        wall = time.monotonic() - wall0
        probe_log = _stop_probe(probe_proc, probe_json) if probe_proc else None
    finally:
        if probe_proc is not None and probe_proc.poll() is None:
            probe_proc.kill()
            probe_proc.wait()
        claim.release()
    hz = os.sysconf('SC_CLK_TCK')
    cpu_s: Dict[str, float] = {}
    for pid, t in ticks.items():
        cpu_s[names[pid]] = cpu_s.get(names[pid], 0.0) + t / hz
    result = {'rtf': rtf, 'bringup': bringup, 'exit_code': code, 'wall_time_total_s': wall,
              'cpu_s': cpu_s, 'cpu_pct': {k: 100.0 * v / wall for k, v in cpu_s.items()},
              'cpu_total_pct': 100.0 * sum(cpu_s.values()) / wall}
    summary_path = out / 'summary.json'
    if summary_path.exists():
        s = json.loads(summary_path.read_text(encoding='utf-8'))
        result.update({k: s.get(k) for k in ('ended', 'sim_time_s', 'wall_time_s',
                                             'terminal_error_m', 'final_distance_m')})
    bag = out / 'bag'
    if bag.exists() and result.get('sim_time_s'):
        data = _bag_data(bag)
        w = _window_figures(data, min(result['sim_time_s'], duration), period)
        lat = w.pop('latency_sim_s')
        result.update(w)
        result['bag_counts'] = data['counts']
        result['achieved_rtf'] = data['achieved_rtf']
        if lat:
            arr = np.array(lat)
            p50, p99 = float(np.percentile(arr, 50)), float(np.percentile(arr, 99))
            result['latency_sim_s'] = {'p50': p50, 'p99': p99, 'n': int(arr.size)}
            result['latency_wall_ms'] = {'p50': 1e3 * p50 / rtf, 'p99': 1e3 * p99 / rtf}
    if probe:
        from srcseek_ros.bench.latency import analyse
        end = min(result.get('sim_time_s') or duration, duration)
        result['probe'] = (analyse(probe_log, loaded['guidance.control_period'], 0.0, end,
                                   tick_source=tick_source)
                           if probe_log else {'error': 'the probe wrote no log'})
    return result


def run_part(params: Path, rtfs: List[float], duration: float, out: Path,
             tolerance: int = 2, bringups=BRINGUPS) -> dict:
    """
    Run at increasing real-time factors, each with every bring-up in ``bringups``.

    The highest factor with no dropped measurements, per bring-up
    (``max_rtf_no_drops_by_bringup``; ``max_rtf_no_drops`` = that of ``processes``).
    """
    reason = available()
    if reason:
        return {'available': False, 'reason': reason}
    from srcseek_ros.core.params import load
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for rtf in rtfs:
        for bringup in bringups:
            print(f'[part 3b] sim ({bringup}) at rtf {rtf:g} for {duration:g} sim s ...',
                  file=sys.stderr, flush=True)
            stamp = time.strftime('%H%M%S')
            try:
                r = run_one(params, rtf, duration, out / f'{bringup}_rtf_{rtf:g}_{stamp}',
                            bringup=bringup)
            except Exception as e:  # noqa: BLE001 - one failed run must not end the bench
                r = {'rtf': rtf, 'bringup': bringup, 'ended': 'bench_error',
                     'error': f'{type(e).__name__}: {e}'}
            runs.append(r)
            print(f'[part 3b] {bringup} rtf {rtf:g}: ended {r.get("ended")}, dropped '
                  f'{r.get("dropped")}, achieved x{r.get("achieved_rtf")}', file=sys.stderr,
                  flush=True)
    best = {}
    for bringup in bringups:
        ok = [r['rtf'] for r in runs if r.get('bringup') == bringup
              and r.get('ended') in ('duration', 'converged')
              and r.get('dropped') is not None and r['dropped'] <= tolerance]
        best[bringup] = max(ok) if ok else None
    return {'available': True, 'params': str(params), 'duration_s': duration,
            'measurement_period_s': load(str(params))['sim.measurement_period'],
            'runs': runs, 'max_rtf_no_drops': best.get('processes'),
            'max_rtf_no_drops_by_bringup': best,
            'note': f'Counted over measurements stamped in (0, duration] sim s: "dropped" = '
                    f'(expected - measurements in the bag) + (measurements with no estimate '
                    f'of the same stamp, i.e. not fused by the estimator); up to {tolerance} '
                    f'are tolerated. Achieved = simulated seconds per wall '
                    f'second since time started (from the plant /diagnostics). Latency = '
                    f'recorder receipt '
                    f'of the first cmd_vel after the estimate minus the measurement stamp, in '
                    f'sim time divided by the RTF; it includes the guidance tick (0.1 s sim).'}


def _latency_run(params: Path, rtf: float, duration: float, out: Path, bringup: str,
                 retries: int, repeat: int = 1) -> dict:
    """One probed run of part 3c (tried again on ``startup_timeout``)."""
    print(f'[part 3c] sim ({bringup}) with latency probe at rtf {rtf:g} for {duration:g} '
          f'sim s (repeat {repeat}) ...', file=sys.stderr, flush=True)
    for attempt in range(1 + retries):
        stamp = time.strftime('%H%M%S')
        try:
            r = run_one(params, rtf, duration,
                        out / f'probe_{bringup}_rtf_{rtf:g}_r{repeat}_{stamp}',
                        probe=True, bringup=bringup)
        except Exception as e:  # noqa: BLE001 - one failed run must not end the bench
            r = {'rtf': rtf, 'bringup': bringup, 'ended': 'bench_error',
                 'error': f'{type(e).__name__}: {e}'}
        r['attempts'] = attempt + 1
        if r.get('ended') != 'startup_timeout':
            break
        print(f'[part 3c] rtf {rtf:g}: the graph did not start (startup_timeout)'
              + ('; once more' if attempt < retries else ''), file=sys.stderr, flush=True)
    keys = ('rtf', 'bringup', 'ended', 'attempts', 'exit_code', 'sim_time_s',
            'wall_time_total_s', 'dropped', 'bag_counts', 'cpu_pct', 'probe', 'error')
    return dict({k: r[k] for k in keys if k in r}, repeat=repeat)


LATENCY_GOAL_MS = 5.0   # issue 12: p99 of each goal hop at RTF 1, wall ms
LATENCY_GOAL_HOPS = ('measurement_to_estimate_ms', 'estimate_to_cmd_vel_beyond_tick_ms')


def latency_goals(runs: List[dict], goal_ms: float = LATENCY_GOAL_MS,
                  base: str = 'publish') -> List[dict]:
    """
    Collect the goal hops' p99 of every repeat per RTF and bring-up; count those within the goal.

    One run's p99 rests on its few largest samples, and on a shared host the p99 of runs of
    the same code spreads wider than any change measured to the code, so a goal is judged
    by the count of repeats that meet it, not by one run.
    """
    rows: Dict[tuple, dict] = {}
    for r in runs:
        key = (r['rtf'], r.get('bringup', 'processes'))
        row = rows.setdefault(key, {'rtf': key[0], 'bringup': key[1], 'runs': 0,
                                    'dropped': 0, 'hops': {h: [] for h in LATENCY_GOAL_HOPS}})
        row['runs'] += 1
        row['dropped'] += int(r.get('dropped') or 0)
        q = ((r.get('probe') or {}).get(base) or {})
        for hop in LATENCY_GOAL_HOPS:
            p99 = (q.get(hop) or {}).get('p99')
            if p99 is not None:
                row['hops'][hop].append(float(p99))
    out = []
    for row in rows.values():
        for hop, values in list(row['hops'].items()):
            row['hops'][hop] = {
                'p99_ms': values, 'median_p99_ms': float(np.median(values)) if values else None,
                'within_goal': sum(v <= goal_ms for v in values), 'measured': len(values)}
        out.append(dict(row, goal_ms=goal_ms, base=base))
    return out


def run_latency_part(params: Path, rtfs: List[float], duration: float, out: Path,
                     retries: int = 1, bringups=LATENCY_BRINGUPS, repeats: int = 1) -> dict:
    """
    Part 3c: runs with the latency probe at each RTF and bring-up; per-hop p50 / p99 / max.

    Wall ms; the bring-ups side by side at each RTF (processes first). With ``repeats`` > 1
    the whole sweep runs that many times in turn, so a drift of the host's speed falls on
    every RTF and bring-up alike, and ``goals`` counts the repeats that meet the 5 ms p99.

    A run whose graph did not start (``startup_timeout``: a loaded host) is tried again up
    to ``retries`` times; ``attempts`` says how often.
    """
    if repeats < 1:
        raise ValueError(f'repeats must be at least 1, got {repeats}')
    reason = available()
    if reason:
        return {'available': False, 'reason': reason}
    from srcseek_ros.core.params import load
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for repeat in range(1, repeats + 1):
        for rtf in rtfs:
            for bringup in bringups:
                runs.append(_latency_run(params, rtf, duration, out, bringup, retries, repeat))
    p = load(str(params))
    return {'available': True, 'params': str(params), 'duration_s': duration,
            'control_period_s': p['guidance.control_period'],
            'measurement_period_s': p['sim.measurement_period'], 'runs': runs,
            'repeats': repeats, 'goals': latency_goals(runs),
            'note': "Time bases: probe callback = time.monotonic_ns() at the probe's "
                    "callback entry (includes the probe's own executor queue, which under "
                    "load reorders topics); DDS reception = the middleware's reception "
                    "time at the probe; publish = each sample's DDS source timestamp, its "
                    "publisher's publish time (free of the probe). Guidance ticks at sim "
                    'times k * control_period (its timer starts with sim time 0), each tick '
                    'triggered by the /clock (guidance.tick_source timer) or by the first '
                    "odometry stamped in the period (odometry, sim's default; the run's "
                    "source is in each run's probe.tick_source); the tick after an "
                    'estimate is the first past the newest trigger before it, its time that '
                    'of the first trigger at or past it, and the first cmd_vel at or after '
                    'that is the first command that can use the estimate (exact while '
                    'guidance answers a tick within one control period of wall time). '
                    'estimate -> cmd_vel of a later tick = the wait for the tick + beyond '
                    "it (the trigger's hop to guidance, its tick, the cmd_vel hop; a merged "
                    'tick adds a period). Bring-ups: processes = one process per node on '
                    "rclpy's SingleThreadedExecutor; events = the same with its "
                    'EventsExecutor in every node (sim --executor events).'}


def main(argv=None) -> int:
    """
    Part 3b alone: ``python -m srcseek_ros.bench.ros_cost [--rtf X ...] [--bringup B ...]``.

    Writes ``OUT/part3b.json`` (the form ``bench.json`` holds under ``part3b``) and prints
    the report's section 3b (markdown) for docs/BENCHMARKS.md.
    """
    import argparse
    from srcseek_ros.bench.report import _part3b
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros.bench.ros_cost',
                                 description=main.__doc__.strip().split('\n')[0])
    ap.add_argument('--params', type=Path, default=Path('config/paper_stationary.yaml'))
    ap.add_argument('--rtf', type=float, nargs='+', default=[1.0, 5.0, 10.0, 20.0, 40.0])
    ap.add_argument('--bringup', choices=BRINGUPS, nargs='+', default=list(BRINGUPS))
    ap.add_argument('--duration', type=float, default=30.0, help='sim s per run')
    ap.add_argument('--out', type=Path, required=True, help='directory for the runs')
    args = ap.parse_args(argv)
    res = run_part(args.params.resolve(), args.rtf, args.duration, args.out.resolve(),
                   bringups=tuple(args.bringup))
    res['runs_dir'] = str(args.out.resolve())
    (args.out / 'part3b.json').write_text(json.dumps(res, indent=2) + '\n', encoding='utf-8')
    print('\n'.join(_part3b({'part3b': res})))
    return 0 if res.get('available') else 1


if __name__ == '__main__':
    sys.exit(main())
