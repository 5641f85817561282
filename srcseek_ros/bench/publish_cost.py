"""
Where a publish's time goes: one rclpy publisher, reliable subscribers in other processes.

    python -m srcseek_ros.bench.publish_cost [--variants NAME ...] [--count N] [--rate HZ]

Each variant runs one publisher process of ``PoseWithCovarianceStamped`` (the estimator's
``estimate``) and ``--subscribers`` reliable subscriber processes, in a domain id of its
own with localhost discovery, and publishes ``--count`` messages at ``--rate`` per wall
second.  Around every ``Publisher.publish`` it reads the wall clock
(``time.perf_counter_ns``) and the thread's CPU clock (``time.thread_time_ns``); a wall
time well above the CPU time is the publishing thread waiting (a lock, a full transport
buffer, or preempted), CPU time is serialisation and sending.  The CPU time of the whole
publisher process over the run, per message, says whether work left the calling thread
or was saved.  The message's Python construction
(:func:`srcseek_ros.nodes._conversions.estimate_msg`) is timed separately.  The subscribers
count what they receive, so a variant that loses samples says so.

Variants (the environment of all three processes): ``default`` (Fast DDS as installed:
rmw_fastrtps' synchronous publication, shared memory and UDP), ``sim`` (the profile ``sim``
writes, :mod:`srcseek_ros.bringup.dds_profile`), ``async_xml`` (``sim``'s with
``<publishMode>`` ASYNCHRONOUS in its data_writer QoS and
``RMW_FASTRTPS_PUBLICATION_MODE=AUTO``), ``xml_only`` (that profile without the variable:
rmw_fastrtps then overrides the XML's mode with its synchronous default), ``async_env``
(``sim``'s and ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``), ``udp`` (``sim``'s with
UDPv4 only, no shared memory), ``depth1000`` (``sim``'s, keep-last 1000 instead of the
stream's 50).
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from srcseek_ros.bringup import dds_profile
from srcseek_ros.ros_env import claim_domain, graph_env

TOPIC = 'publish_cost'
UDP_ONLY = """
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>srcseek_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="srcseek_udp_only" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>srcseek_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
"""
# rmw_fastrtps' publication mode: SYNCHRONOUS by default (and then it overrides the XML's
# mode), ASYNCHRONOUS, or AUTO (the XML's <publishMode> decides).
MODE = 'RMW_FASTRTPS_PUBLICATION_MODE'
ASYNC_QOS = '    <qos><publishMode><kind>ASYNCHRONOUS</kind></publishMode></qos>\n'
# name: (profile: None = Fast DDS defaults, 'sim', 'async', 'udp'; extra environment; depth)
VARIANTS = {
    'default': (None, {}, 50),
    'sim': ('sim', {}, 50),
    'async_xml': ('async', {MODE: 'AUTO'}, 50),
    'xml_only': ('async', {}, 50),
    'async_env': ('sim', {MODE: 'ASYNCHRONOUS'}, 50),
    'udp': ('udp', {}, 50),
    'depth1000': ('sim', {}, 1000),
}


def _qos(depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _subscriber(depth: int, expect: int, work_us: float, idle_s: float) -> int:
    """Count received samples until ``expect`` or ``idle_s`` without one; print JSON."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped
    rclpy.init()
    node = rclpy.create_node('publish_cost_sub')
    got = {'n': 0, 'last': None}

    def on_msg(_msg) -> None:
        got['n'] += 1
        got['last'] = time.monotonic()
        end = time.perf_counter() + work_us * 1e-6
        while time.perf_counter() < end:
            pass

    node.create_subscription(PoseWithCovarianceStamped, TOPIC, on_msg, _qos(depth))
    start = time.monotonic()
    while got['n'] < expect:
        rclpy.spin_once(node, timeout_sec=0.1)
        ref = got['last'] if got['last'] is not None else start + 60.0
        if time.monotonic() - ref > idle_s:
            break
    print(json.dumps({'received': got['n']}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _publisher(depth: int, count: int, rate: float, subscribers: int) -> int:
    """Publish ``count`` estimates at ``rate``; print per-publish wall and CPU times."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from srcseek_ros.nodes._conversions import estimate_msg, stamp_from_ns
    rclpy.init()
    node = rclpy.create_node('publish_cost_pub')
    pub = node.create_publisher(PoseWithCovarianceStamped, TOPIC, _qos(depth))
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < subscribers and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    matched = pub.get_subscription_count()
    time.sleep(0.5)  # let the readers' side of discovery settle too
    cov = np.array([[0.5, 0.01], [0.01, 0.4]])
    build_ns: List[int] = []
    wall_ns: List[int] = []
    cpu_ns: List[int] = []
    period = 1.0 / rate
    t_next = time.perf_counter()
    p0 = time.process_time_ns()
    for i in range(count):
        b0 = time.perf_counter_ns()
        msg = estimate_msg(stamp_from_ns((i + 1) * 100_000_000), (1.0 + i * 1e-3, 2.0), cov,
                           'odom')
        b1 = time.perf_counter_ns()
        c0 = time.thread_time_ns()
        w0 = time.perf_counter_ns()
        pub.publish(msg)
        w1 = time.perf_counter_ns()
        c1 = time.thread_time_ns()
        build_ns.append(b1 - b0)
        wall_ns.append(w1 - w0)
        cpu_ns.append(c1 - c0)
        t_next += period
        pause = t_next - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    time.sleep(1.0)  # the asynchronous thread's sends and the repairs finish
    process_ns = time.process_time_ns() - p0
    print(json.dumps({'matched': matched, 'build_ns': build_ns, 'wall_ns': wall_ns,
                      'cpu_ns': cpu_ns, 'process_cpu_ns': process_ns}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def profile_text(kind: str) -> str:
    """Return the profile XML of ``kind``: ``sim``'s, with async publication, or UDP only."""
    text = dds_profile.PROFILE
    if kind == 'async':
        text = text.replace('    <times>', ASYNC_QOS + '    <times>', 1)
    elif kind == 'udp':
        text = text.replace('</profiles>', UDP_ONLY + '</profiles>')
    elif kind != 'sim':
        raise ValueError(f'no profile {kind!r}')
    return text


def _profile_file(kind: Optional[str], out_dir: Path) -> Optional[Path]:
    if kind is None:
        return None
    path = out_dir / f'{kind}.xml'
    path.write_text(profile_text(kind), encoding='utf-8')
    return path


def _stats(values_ns: Sequence[int]) -> Dict[str, float]:
    a = np.asarray(values_ns, dtype=float) * 1e-3
    return {'mean_us': float(a.mean()), 'p50_us': float(np.percentile(a, 50)),
            'p99_us': float(np.percentile(a, 99)), 'max_us': float(a.max())}


def run_variant(name: str, count: int, rate: float, subscribers: int, work_us: float,
                out_dir: Path) -> Dict[str, object]:
    """Run one variant; return its publish, CPU and build statistics and receipt counts."""
    kind, extra, depth = VARIANTS[name]
    with claim_domain() as claim:
        env = graph_env(claim.domain_id)
        for var in dds_profile.PROFILE_VARS:
            env.pop(var, None)
        env.pop(MODE, None)
        path = _profile_file(kind, out_dir)
        if path is not None:
            for var in dds_profile.PROFILE_VARS:
                env[var] = str(path)
        env.update(extra)
        me = [sys.executable, '-m', 'srcseek_ros.bench.publish_cost']
        subs = [subprocess.Popen(me + ['--role', 'subscriber', '--depth', str(depth),
                                       '--count', str(count), '--work-us', str(work_us)],
                                 env=env, stdout=subprocess.PIPE, text=True)
                for _ in range(subscribers)]
        pub = subprocess.run(me + ['--role', 'publisher', '--depth', str(depth), '--count',
                                   str(count), '--rate', str(rate), '--subscribers',
                                   str(subscribers)],
                             env=env, stdout=subprocess.PIPE, text=True, timeout=600)
        received = []
        for s in subs:
            out, _ = s.communicate(timeout=120)
            received.append(json.loads(out.strip().splitlines()[-1])['received'])
    res = json.loads(pub.stdout.strip().splitlines()[-1])
    return {'variant': name, 'depth': depth, 'matched': res['matched'], 'sent': count,
            'received': received, 'publish_wall': _stats(res['wall_ns']),
            'publish_cpu': _stats(res['cpu_ns']), 'build': _stats(res['build_ns']),
            # every thread of the publisher process (the asynchronous sender, DDS's
            # event and receive threads) per message, building included
            'process_cpu_us_per_message': res['process_cpu_ns'] * 1e-3 / count}


def _line(r: Dict[str, object]) -> str:
    w, c, b = r['publish_wall'], r['publish_cpu'], r['build']
    return (f"{r['variant']:<10} depth {r['depth']:<5} received {r['received']} of "
            f"{r['sent']}: publish wall p50 {w['p50_us']:.0f} / p99 {w['p99_us']:.0f} / "
            f"max {w['max_us']:.0f} us (mean {w['mean_us']:.0f}), CPU p50 "
            f"{c['p50_us']:.0f} / p99 {c['p99_us']:.0f} us (mean {c['mean_us']:.0f}); "
            f"build p50 {b['p50_us']:.0f} us; process CPU "
            f"{r['process_cpu_us_per_message']:.0f} us a message")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the variants (or one role of one, as a child process)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument('--count', type=int, default=2000)
    ap.add_argument('--rate', type=float, default=1000.0,
                    help='publishes per wall second (the estimator at 20x: about 1,000)')
    ap.add_argument('--subscribers', type=int, default=2)
    ap.add_argument('--work-us', type=float, default=0.0,
                    help='busy time per received sample in each subscriber')
    ap.add_argument('--out', type=Path, help='write the results as JSON here')
    ap.add_argument('--role', choices=('subscriber', 'publisher'), help=argparse.SUPPRESS)
    ap.add_argument('--depth', type=int, default=50, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == 'subscriber':
        return _subscriber(args.depth, args.count, args.work_us, idle_s=5.0)
    if args.role == 'publisher':
        return _publisher(args.depth, args.count, args.rate, args.subscribers)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.variants:
            r = run_variant(name, args.count, args.rate, args.subscribers, args.work_us,
                            Path(tmp))
            r['load'] = os.getloadavg()[0]
            print(_line(r) + f" (load {r['load']:.2f})", flush=True)
            results.append(r)
    if args.out:
        args.out.write_text(json.dumps(results, indent=1), encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
