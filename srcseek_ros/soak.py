"""
``soak``: run the simulated graph for a long time and report memory, drops, convergence.

    python -m srcseek_ros soak --params config/paper_circular.yaml --rtf 10 --duration 3600
        [--out DIR] [--sample-period S]

Starts ``sim`` (never-stop: the run ends at ``--duration`` simulated seconds), samples the
resident set size (``VmRSS`` from ``/proc/PID/status``) of every node process below it
every ``--sample-period`` wall seconds, and, when the run has ended, reports:

- memory: per node, first and last RSS sample, peak, and growth (last - first, MiB and
  MiB per simulated hour), from samples taken after a warm-up of 20 % of the run's wall
  time (start-up: imports, DDS discovery, the first history buffers filling);
- drops: messages published (the plant's ``odom`` count and the field's ``measurements``
  count, from their last ``/diagnostics`` in the bag) against messages recorded in the bag
  and estimates published against measurements, and the estimator's rejection counters;
- convergence: the sim summary (terminal estimation error, final distance, loops).

Written to ``OUT/soak.json`` beside the run's ``OUT/run`` directory, and printed.  Exit
status: that of ``sim`` (0 = ran to its duration).
"""

import argparse
from datetime import datetime
import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Dict, List, Optional


def rss_kib(pid: int) -> Optional[int]:
    """Resident set size of ``pid`` in KiB, None if it is gone."""
    try:
        with open(f'/proc/{pid}/status', 'r') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def child_nodes(pid: int) -> Dict[str, int]:
    """Map each ``python -m srcseek_ros NAME`` child of ``pid`` to its pid."""
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f'/proc/{entry}/stat').read_text()
            argv = Path(f'/proc/{entry}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if int(stat[stat.rfind(')') + 2:].split()[1]) != pid:
            continue
        if b'srcseek_ros' in argv:
            i = argv.index(b'srcseek_ros')
            if i + 1 < len(argv):
                out[argv[i + 1].decode()] = int(entry)
    return out


def memory_report(samples: Dict[str, List[tuple]], duration: float) -> Dict[str, dict]:
    """Growth per node from ``(run_fraction, kib)`` samples after a 20 % warm-up."""
    report = {}
    for name, series in samples.items():
        warm = [s for s in series if s[0] >= 0.2] or series
        if not warm:
            continue
        first, last = warm[0][1], warm[-1][1]
        span_h = max((warm[-1][0] - warm[0][0]) * duration / 3600.0, 1e-9)
        report[name] = {'samples': len(series), 'first_mib': first / 1024.0,
                        'last_mib': last / 1024.0,
                        'peak_mib': max(k for _, k in series) / 1024.0,
                        'growth_mib': (last - first) / 1024.0,
                        'growth_mib_per_sim_hour': (last - first) / 1024.0 / span_h}
    return report


def bag_report(bag: Path) -> Dict[str, object]:
    """Count the recorded messages per topic; keep each node's last diagnostics."""
    from mcap_ros2.reader import read_ros2_messages
    counts: Dict[str, int] = {}
    diag: Dict[str, Dict[str, str]] = {}
    for path in sorted(bag.glob('*.mcap')):
        for m in read_ros2_messages(str(path)):
            topic = m.channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if topic.endswith('/diagnostics'):
                for st in m.ros_msg.status:
                    diag[st.name.rsplit(': ', 1)[-1]] = {kv.key: kv.value for kv in st.values}
    return {'recorded': counts, 'diagnostics': diag}


def drops(bag: Dict[str, object], ns: str = '') -> Dict[str, object]:
    """Set published (diagnostics) against recorded (bag) and fused counts."""
    rec, diag = bag['recorded'], bag['diagnostics']

    def num(who, key):
        try:
            return int(diag.get(who, {}).get(key))
        except (TypeError, ValueError):
            return None
    odom_pub, meas_pub = num('plant', 'odom'), num('field', 'measurements')
    out = {'odom_published': odom_pub, 'odom_recorded': rec.get(f'{ns}/odom'),
           'measurements_published': meas_pub,
           'measurements_recorded': rec.get(f'{ns}/measurement'),
           'measurements_received_by_estimator': num('estimator', 'measurements'),
           'estimates_published': num('estimator', 'estimates'),
           'estimates_recorded': rec.get(f'{ns}/estimate'),
           'estimator': diag.get('estimator', {}), 'guidance': diag.get('guidance', {}),
           'note': 'published counts are from the last /diagnostics report (1 wall s before '
                   'the end), so the last second of messages shows as recorded-not-published'}
    return out


def main(argv=None) -> int:
    """Run the soak; see the module docstring."""
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros soak',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('--params', required=True)
    ap.add_argument('--rtf', type=float, default=10.0)
    ap.add_argument('--duration', type=float, default=3600.0, help='simulated seconds')
    ap.add_argument('--out', type=Path)
    ap.add_argument('--sample-period', type=float, default=5.0, help='wall s between samples')
    args = ap.parse_args(argv)
    out = (args.out or Path('runs') / f'soak_{datetime.now():%Y%m%d_%H%M%S}').resolve()
    out.mkdir(parents=True, exist_ok=True)
    run = out / 'run'
    # The recorder must see /diagnostics for the published counts: record it as well.
    cmd = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', args.params, '--rtf',
           str(args.rtf), '--duration', str(args.duration), '--out', str(run),
           '--wall-timeout', str(120.0 + 2.0 * args.duration / args.rtf)]
    wall0 = time.monotonic()
    samples: Dict[str, List[tuple]] = {}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while proc.poll() is None:
            elapsed = time.monotonic() - wall0
            for name, pid in child_nodes(proc.pid).items():
                kib = rss_kib(pid)
                if kib is not None:
                    samples.setdefault(name, []).append((elapsed, kib))
            try:
                proc.wait(args.sample_period)
            except subprocess.TimeoutExpired:
                pass
        stdout, stderr = proc.communicate()
    except KeyboardInterrupt:
        proc.send_signal(2)
        stdout, stderr = proc.communicate()
    wall = time.monotonic() - wall0
    # samples as fractions of the run's actual length (start-up included at the front)
    fractions = {n: [(t / wall, k) for t, k in series] for n, series in samples.items()}
    report: Dict[str, object] = {'command': cmd, 'exit_code': proc.returncode,
                                 'wall_time_s': wall,
                                 'memory': memory_report(fractions, args.duration)}
    summary_path = run / 'summary.json'
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        report['convergence'] = {k: summary.get(k) for k in (
            'ended', 'terminal_error_m', 'final_distance_m', 'loops', 'sim_time_s',
            'wall_time_s', 'final_state')}
    if (run / 'bag').exists():
        try:
            bag = bag_report(run / 'bag')
            report['bag'] = bag['recorded']
            report['drops'] = drops(bag)
        except Exception as e:  # noqa: BLE001 - report what can be reported
            report['bag_error'] = str(e)
    (out / 'soak.json').write_text(json.dumps(report, indent=2) + '\n')
    print(json.dumps({k: v for k, v in report.items() if k != 'bag'}, indent=2))
    if proc.returncode:
        print(stderr[-3000:], file=sys.stderr)
    return int(proc.returncode or 0)


if __name__ == '__main__':
    sys.exit(main())
