"""
``sim``: the whole simulated graph as separate processes over DDS, recorded and summarised.

``python -m srcseek_ros sim --params FILE [--strategy S] [--method M] [--duration S] [--rtf X]
[--out DIR] [--namespace NS] [--domain-id N] [--isolated-clock]``

Starts plant, field, estimator, guidance and recorder, each its own process (what a launch
file would do), on localhost discovery in a domain of their own (claimed unless
``--domain-id`` or ``ROS_DOMAIN_ID`` says otherwise).  The plant starts simulated time only
once every other node (and this bring-up's monitor) subscribes to ``odom``.  The monitor
(an in-process node on sim time) ends the run when guidance reports ``converged`` or the
simulated duration has elapsed; then the children are stopped in order (guidance first, so
it sends a zero Twist; recorder last, so the bag is complete) and a summary is printed and
written to ``OUT/summary.json`` beside the bag ``OUT/bag``.

Several agents in one domain: give each its own ``--namespace``.  ``/clock`` is absolute,
so two plants would both drive it; ``--isolated-clock`` remaps it to ``NS/clock`` for all
of that agent's nodes, giving each agent its own simulated timeline (no shared time, no
crosstalk).  Exit code: 0 converged or duration reached, 1 a node died or did not stop
cleanly, 2 bad arguments, 3 wall-clock timeout, 130 interrupted.
"""

import argparse
from datetime import datetime
import json
import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import Dict, List, Optional

from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
import yaml

from srcseek_ros.bringup.processes import clean_exit, node_command, ProcessGroup
from srcseek_ros.core.methods import METHODS
from srcseek_ros.core.params import flatten, load, ParamError
from srcseek_ros.nodes import qos, topics
from srcseek_ros.ros_env import claim_domain, graph_env

SIM_NODES = ('plant', 'field', 'estimator', 'guidance', 'recorder')
RECORDED = (topics.ODOM, topics.CMD_VEL, topics.MEASUREMENT, topics.TRUTH, topics.ESTIMATE,
            topics.ESTIMATE_MARKERS, topics.SWITCH_POINT, topics.DIRECTION, topics.LAMBDA,
            topics.STATE, topics.GUIDANCE_MARKERS, topics.CLOCK, topics.DIAGNOSTICS)
STARTUP_TIMEOUT_S = 60.0


class Monitor(Node):
    """The bring-up's own node: watches state, estimate, odometry and truth; keeps the last."""

    def __init__(self, context, namespace: str = '', use_sim_time: bool = True,
                 cli_args: Optional[List[str]] = None, watch_truth: bool = True):
        """Subscribe to what the summary needs (relative names, so inside ``namespace``)."""
        super().__init__('bringup_monitor', namespace=namespace or None, context=context,
                         cli_args=cli_args, parameter_overrides=[
                             Parameter('use_sim_time', value=use_sim_time)])
        self.state = ''
        self.states: List[str] = []
        self.estimate = None
        self.pose = None
        self.truth = None
        self.switches = 0
        self.first_time: Optional[float] = None
        self.create_subscription(String, topics.STATE, self._on_state, qos.STATE)
        self.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self._on_estimate,
                                 qos.STREAM)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, qos.SENSOR_IN)
        self.create_subscription(PoseStamped, topics.SWITCH_POINT, self._on_switch, qos.STREAM)
        if watch_truth:
            self.create_subscription(PointStamped, topics.TRUTH, self._on_truth, qos.SENSOR_IN)

    def _on_state(self, msg: String) -> None:
        self.state = msg.data
        self.states.append(msg.data)

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        c = msg.pose.covariance
        self.estimate = (msg.pose.pose.position.x, msg.pose.pose.position.y, c[0] + c[7])

    def _on_odom(self, msg: Odometry) -> None:
        self.pose = (msg.pose.pose.position.x, msg.pose.pose.position.y)

    def _on_truth(self, msg: PointStamped) -> None:
        self.truth = (msg.point.x, msg.point.y)

    def _on_switch(self, msg: PoseStamped) -> None:
        self.switches += 1

    def sim_time(self) -> float:
        """Return the node clock in seconds (sim time once /clock runs)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def summary(self) -> Dict[str, object]:
        """Terminal figures from the latest messages (None where a stream never came)."""
        out: Dict[str, object] = {
            'loops': self.switches, 'final_state': self.state, 'states': list(self.states),
            'final_agent': list(self.pose) if self.pose else None,
            'final_estimate': list(self.estimate[:2]) if self.estimate else None,
            'final_trace_p': self.estimate[2] if self.estimate else None,
            'final_truth': list(self.truth) if self.truth else None,
            'terminal_error_m': None, 'final_distance_m': None}
        if self.truth and self.estimate:
            out['terminal_error_m'] = math.dist(self.estimate[:2], self.truth)
        if self.truth and self.pose:
            out['final_distance_m'] = math.dist(self.pose, self.truth)
        return out


def read_all_params(path: str) -> Dict[str, object]:
    """Every parameter a params file sets, in any node section (flattened names)."""
    with open(path, 'r', encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    names: Dict[str, object] = {}
    for body in (doc or {}).values():
        if isinstance(body, dict) and isinstance(body.get('ros__parameters'), dict):
            names.update(flatten(body['ros__parameters']))
    return names


def normalize_namespace(ns: Optional[str]) -> str:
    """``a1`` or ``/a1/`` -> ``/a1``; empty stays empty."""
    ns = (ns or '').strip().strip('/')
    return f'/{ns}' if ns else ''


def default_out(namespace: str = '') -> Path:
    """Name a new timestamped run directory under ``runs/``."""
    stamp = datetime.now().strftime('%Y%m%d_%H%M%S_%f')
    suffix = namespace.strip('/').replace('/', '_')
    return Path('runs') / (f'sim_{stamp}_{suffix}' if suffix else f'sim_{stamp}')


class Stop:
    """SIGINT/SIGTERM during the run: remember it, let the loop stop the graph in order."""

    def __init__(self):
        """Install the handlers."""
        self.requested = False
        signal.signal(signal.SIGINT, self._handle)
        signal.signal(signal.SIGTERM, self._handle)

    def _handle(self, signum, frame) -> None:
        self.requested = True


def prepare_out(out: Path) -> Path:
    """Create the run directory; refuse one that already holds a bag."""
    out = out.resolve()
    if (out / 'bag').exists():
        raise ParamError(f'{out} already holds a bag; choose a new --out directory')
    out.mkdir(parents=True, exist_ok=True)
    return out


def resolve_domain(domain_id: Optional[int]):
    """Domain id from the argument, else ROS_DOMAIN_ID, else a fresh claim (returned too)."""
    if domain_id is not None:
        return domain_id, None
    env_id = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if env_id:
        try:
            return int(env_id), None
        except ValueError:
            raise ParamError(f'ROS_DOMAIN_ID={env_id!r} is not an integer') from None
    claim = claim_domain()
    return claim.domain_id, claim


def start_monitor(domain_id: int, namespace: str, use_sim_time: bool,
                  remaps: List[str], watch_truth: bool = True, confine: bool = True):
    """Create an rclpy context in ``domain_id`` (on localhost if ``confine``), and the monitor."""
    if confine:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    cli = ['--ros-args'] + [a for r in remaps for a in ('-r', r)] if remaps else None
    monitor = Monitor(context, namespace, use_sim_time, cli, watch_truth)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor)
    return context, monitor, executor


def run_graph(group: ProcessGroup, monitor: Monitor, executor, stop: Stop, duration: float,
              wall_timeout: float, expected: List[str]) -> str:
    """Spin the monitor until the run ends; return why: converged, duration, node_died..."""
    wall0 = time.monotonic()
    while True:
        executor.spin_once(timeout_sec=0.05)
        if stop.requested:
            return 'interrupted'
        if group.dead():
            return 'node_died'
        if monitor.state == 'converged':
            return 'converged'
        t = monitor.sim_time()
        if t >= duration:
            return 'duration'
        elapsed = time.monotonic() - wall0
        if elapsed > wall_timeout:
            return 'timeout'
        if t == 0.0 and elapsed > STARTUP_TIMEOUT_S:
            names = {n for n, _ in monitor.get_node_names_and_namespaces()}
            missing = [n for n in expected if n not in names]
            monitor.get_logger().error(f'simulated time never started; nodes not in the '
                                       f'graph: {missing or "none (check the plant log)"}')
            return 'startup_timeout'


EXIT_CODES = {'converged': 0, 'duration': 0, 'node_died': 1, 'timeout': 3,
              'startup_timeout': 3, 'interrupted': 130}


METRICS = ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'time_to_2m_s',
           'path_length_m', 'loops')


def _metrics_from_bag(summary: Dict[str, object]) -> None:
    """
    Replace the monitor's live figures with the bag analysis' (``analyze``'s definitions).

    One definition of every metric for the batch simulator, ``analyze`` and this summary:
    the run ends where guidance reported convergence.  The monitor's figures stay where
    the bag cannot be read (they are marked as such).
    """
    bag = summary.get('bag')
    summary['metrics_source'] = 'monitor'
    if not bag or not Path(bag).is_dir():
        return
    try:
        from srcseek_ros.analysis.bagread import BagReadError, read_run, TopicNames
        from srcseek_ros.analysis.summary import summarize
        metrics = summarize(read_run(bag, TopicNames(summary.get('namespace') or '')))['metrics']
    except (BagReadError, ImportError, ValueError) as e:
        summary['metrics_error'] = str(e)
        return
    summary.update({key: metrics.get(key) for key in METRICS})
    summary['metrics_source'] = 'bag'


def finish(group: ProcessGroup, ended: str, summary: Dict[str, object], out: Path) -> int:
    """Stop the children in order, add their fate to the summary, write and print it."""
    if ended == 'node_died':
        summary['died'] = [c.name for c in group.dead()]
        print(f'error: {group.describe_dead()}', file=sys.stderr)
        for name in summary['died']:
            tail = group.log_tail(name)
            if tail:
                print(f'--- last lines of {name} ---\n{tail}', file=sys.stderr)
    codes = group.stop_all()
    summary['exit_codes'] = codes
    summary['signals'] = group.escalations()
    unclean = [n for n, c in codes.items() if not clean_exit(c)]
    summary['unclean_exit'] = unclean
    code = EXIT_CODES[ended]
    if unclean and code == 0:
        print(f'error: did not stop cleanly: {unclean}', file=sys.stderr)
        code = 1
    summary['exit_code'] = code
    _metrics_from_bag(summary)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    print_summary(summary)
    return code


def _fmt(value, unit: str = '', digits: int = 3) -> str:
    if value is None:
        return 'n/a'
    if isinstance(value, float):
        return f'{value:.{digits}f}{unit}'
    return f'{value}{unit}'


def print_summary(s: Dict[str, object]) -> None:
    """Print the summary as a few readable lines."""
    print(f'ended: {s["ended"]} (exit {s["exit_code"]})')
    for key, label, unit in (('terminal_error_m', 'terminal estimation error', ' m'),
                             ('final_distance_m', 'final distance to source', ' m'),
                             ('loops', 'loops (switching points)', ''),
                             ('sim_time_s', 'sim time', ' s'),
                             ('wall_time_s', 'wall time', ' s')):
        if key in s:
            print(f'  {label:28s} {_fmt(s[key], unit)}')
    print(f'  {"bag":28s} {s.get("bag")}')
    print(f'  {"summary":28s} {s.get("summary")}')


def parse_args(argv) -> argparse.Namespace:
    """Command line of ``sim``."""
    ap = argparse.ArgumentParser(
        prog='python -m srcseek_ros sim', description=__doc__.strip().split(
            '\n\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--params', required=True, help='ROS 2 params YAML (config/paper_*.yaml)')
    ap.add_argument('--strategy', choices=('est', 'info', 'joint'),
                    help='override guidance.strategy')
    ap.add_argument('--method', choices=METHODS,
                    help="override guidance.method (the paper's switched_turn or a peer)")
    ap.add_argument('--duration', type=float, help='sim seconds (default: sim.duration)')
    ap.add_argument('--rtf', type=float, default=10.0, help='real-time factor (default 10)')
    ap.add_argument('--out', type=Path, help='run directory (default runs/sim_<time>)')
    ap.add_argument('--namespace', default='', help='namespace of every node, e.g. a1')
    ap.add_argument('--domain-id', type=int, help='ROS domain id (default: claim a free one)')
    ap.add_argument('--isolated-clock', action='store_true',
                    help='remap /clock to NS/clock (one timeline per agent)')
    ap.add_argument('--wall-timeout', type=float,
                    help='give up after this many wall seconds (default 60 + 3 x sim/rtf)')
    args = ap.parse_args(argv)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        ap.error('--duration must be > 0')
    if not (math.isfinite(args.rtf) and 0.01 <= args.rtf <= 1000.0):
        ap.error('--rtf must be in [0.01, 1000]')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error('--domain-id must be in [0, 232]')
    if args.isolated_clock and not normalize_namespace(args.namespace):
        ap.error('--isolated-clock needs --namespace')
    return args


def main(argv=None) -> int:
    """Run the simulated graph once; see the module docstring."""
    args = parse_args(argv)
    wall0 = time.monotonic()
    claim = None
    try:
        params_file = str(Path(args.params).resolve())
        p = load(params_file)
        duration = args.duration if args.duration is not None else p['sim.duration']
        ns = normalize_namespace(args.namespace)
        out = prepare_out(args.out if args.out is not None else default_out(ns))
        domain_id, claim = resolve_domain(args.domain_id)
    except (ParamError, OSError, RuntimeError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    remaps = [f'{topics.CLOCK}:={ns}{topics.CLOCK}'] if args.isolated_clock else []
    strategy = args.strategy or p['guidance.strategy']
    bag = out / 'bag'
    sim_time = {'use_sim_time': True}
    plant = {'plant.publish_clock': True, 'plant.real_time_factor': args.rtf,
             # field, estimator, guidance, recorder and this monitor
             'plant.wait_for_subscribers': 5}
    guidance = dict(sim_time, **({'guidance.strategy': args.strategy} if args.strategy else {}))
    if args.method:
        guidance['guidance.method'] = args.method
    # Timeouts are in sim seconds; at a high real-time factor a few tens of wall ms of
    # scheduling delay on a busy host would trip the defaults.  Scale them unless the
    # params file sets them.
    given = read_all_params(params_file)
    if 'plant.cmd_timeout' not in given:
        plant['plant.cmd_timeout'] = max(0.5, 0.15 * args.rtf)
    if 'guidance.pose_timeout' not in given:
        guidance['guidance.pose_timeout'] = max(1.0, 0.3 * args.rtf)
    for name in ('guidance.measurement_timeout', 'guidance.estimate_timeout'):
        if name not in given:
            guidance[name] = max(2.0, 0.5 * args.rtf)
    # Stamps lag the receiving node's clock by the processing delay times the factor.
    skew = max(10.0, 3.0 * args.rtf)
    if 'guidance.max_stamp_skew' not in given:
        guidance['guidance.max_stamp_skew'] = skew
    estimator = dict(sim_time)
    if 'estimator.max_stamp_skew' not in given:
        estimator['estimator.max_stamp_skew'] = skew
    node_params = {
        'plant': plant, 'field': sim_time, 'estimator': estimator, 'guidance': guidance,
        'recorder': dict(sim_time, **{'recorder.output': str(bag),
                                      'recorder.topics': list(RECORDED)}),
    }
    stop = Stop()
    env = graph_env(domain_id)
    summary: Dict[str, object] = {
        'params_file': params_file, 'strategy': strategy, 'filter': p['estimator.filter'],
        'method': args.method or p['guidance.method'],
        'namespace': ns,
        'domain_id': domain_id, 'real_time_factor': args.rtf, 'duration_s': duration,
        'clock_topic': f'{ns}{topics.CLOCK}' if args.isolated_clock else topics.CLOCK,
        'bag': str(bag), 'summary': str(out / 'summary.json'), 'logs': str(out / 'logs')}
    context = None
    group = ProcessGroup(env, out / 'logs')
    try:
        context, monitor, executor = start_monitor(domain_id, ns, True, remaps)
        for name in SIM_NODES:
            group.start(name, node_command(name, params_file, node_params[name], remaps, ns))
        wall_timeout = args.wall_timeout or 60.0 + 3.0 * duration / args.rtf
        ended = run_graph(group, monitor, executor, stop, duration, wall_timeout,
                          list(SIM_NODES))
        summary['ended'] = ended
        summary.update(monitor.summary())
        summary['sim_time_s'] = monitor.sim_time()
        summary['wall_time_s'] = time.monotonic() - wall0
        code = finish(group, ended, summary, out)
        summary['wall_time_s'] = time.monotonic() - wall0
        return code
    finally:
        group.stop_all()
        if context is not None:
            rclpy.try_shutdown(context=context)
        if claim is not None:
            claim.release()
