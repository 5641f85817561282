"""
What the ``sim`` and ``robot`` bring-ups share: the run directory, the monitor, the end.

Both create a run directory (:func:`prepare_out`), watch the graph through an in-process
:class:`Monitor` node (:func:`start_monitor`), stop on SIGINT/SIGTERM through
:class:`Stop`, and finish the same way (:func:`finish`: children stopped in order, the
summary's metrics taken from the bag as ``analyze`` defines them, ``summary.json``
written and printed).  ``sim`` and ``robot`` are siblings importing this module.
"""

import json
import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import Callable, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from srcseek_ros.bringup.processes import clean_exit, ProcessGroup
from srcseek_ros.core.params import ParamError
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import make_executor
from srcseek_ros.nodes.readiness import MatchReport, MatchTable

MONITOR = 'bringup_monitor'


class Monitor(Node):
    """The bring-up's own node: watches state, estimate, odometry and truth; keeps the last."""

    def __init__(self, context, namespace: str = '', use_sim_time: bool = True,
                 cli_args: Optional[List[str]] = None, watch_truth: bool = True):
        """Subscribe to what the summary needs (relative names, so inside ``namespace``)."""
        super().__init__(MONITOR, namespace=namespace or None, context=context,
                         cli_args=cli_args, parameter_overrides=[
                             Parameter('use_sim_time', value=use_sim_time)])
        self.state = ''
        self.states: List[str] = []
        self.estimate = None
        self.pose = None
        self.truth = None
        self.switches = 0
        self.first_time: Optional[float] = None
        self.estimates = 0
        self.last_estimate_wall = time.monotonic()  # when the newest estimate arrived
        self.create_subscription(String, topics.STATE, self._on_state, qos.STATE)
        self.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE, self._on_estimate,
                                 qos.STREAM)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, qos.SENSOR_IN)
        self.create_subscription(PoseStamped, topics.SWITCH_POINT, self._on_switch, qos.STREAM)
        if watch_truth:
            self.create_subscription(PointStamped, topics.TRUTH, self._on_truth, qos.SENSOR_IN)
        # Start-up readiness (srcseek_ros.nodes.readiness): what every node reports, and
        # this monitor's own subscriptions.
        self.matches = MatchTable()
        self.create_subscription(DiagnosticStatus, topics.MATCHED, self.matches.on_status,
                                 qos.MATCHED)
        self._matched = MatchReport(self)

    def _on_state(self, msg: String) -> None:
        self.state = msg.data
        self.states.append(msg.data)

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        self.estimates += 1
        self.last_estimate_wall = time.monotonic()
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


def start_monitor(domain_id: int, namespace: str, use_sim_time: bool,
                  remaps: List[str], watch_truth: bool = True, confine: bool = True,
                  executor: str = 'single'):
    """
    Create an rclpy context in ``domain_id`` (on localhost if ``confine``), and the monitor.

    ``executor``: the monitor's, as the nodes' ``--executor`` (single or events).
    """
    if confine:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    cli = ['--ros-args'] + [a for r in remaps for a in ('-r', r)] if remaps else None
    monitor = Monitor(context, namespace, use_sim_time, cli, watch_truth)
    spinner = make_executor(executor, context)
    spinner.add_node(monitor)
    return context, monitor, spinner


def stop_monitor(context, monitor: Optional['Monitor'], executor) -> None:
    """Detach and destroy the monitor, then shut its context down (each step if started)."""
    if monitor is not None and executor is not None:
        executor.remove_node(monitor)  # before destroy: see run_node (ros2/rclpy#1644)
        monitor.destroy_node()
    if context is not None:
        rclpy.try_shutdown(context=context)


# After a run's end, how long the estimate stream must be quiet before the field and the
# estimator are stopped, and the longest wait for that (wall s): see settle_estimates.
SETTLE_QUIET_S = 0.3
SETTLE_LIMIT_S = 15.0


def settle_estimates(monitor: Monitor, executor, summary: Dict[str, object],
                     quiet_s: float = SETTLE_QUIET_S, limit_s: float = SETTLE_LIMIT_S) -> None:
    """
    Spin the monitor until no estimate has arrived for ``quiet_s`` (at most ``limit_s``).

    Called once guidance and the plant have stopped: a node process that fell behind the
    clock (the graph at a high real-time factor on a loaded host) still holds delivered
    measurements, and stopping it at once would lose them from the estimates and the bag.
    ``summary`` gets the wait (``settle_s``), the estimates that arrived in it
    (``estimates_after_stop``) and whether the limit cut it short (``settle_cut``).
    """
    t0 = time.monotonic()
    seen = monitor.estimates
    while True:
        now = time.monotonic()
        if now - max(monitor.last_estimate_wall, t0) >= quiet_s or now - t0 >= limit_s:
            break
        executor.spin_once(timeout_sec=0.02)
    summary['settle_s'] = round(time.monotonic() - t0, 3)
    summary['estimates_after_stop'] = monitor.estimates - seen
    summary['settle_cut'] = time.monotonic() - t0 >= limit_s


EXIT_CODES = {'converged': 0, 'duration': 0, 'node_died': 1, 'timeout': 3,
              'startup_timeout': 3, 'interrupted': 130}


METRICS = ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'time_to_2m_s',
           'path_length_m', 'loops', 'stops', 'ends_at_stop')


def _metrics_from_bag(summary: Dict[str, object]) -> None:
    """
    Replace the monitor's live figures with the bag analysis' (``analyze``'s definitions).

    One definition of every metric for the batch simulator, ``analyze`` and this summary:
    the run ends at the last stop guidance did not leave, else with the recording.  The
    monitor's figures stay where the bag cannot be read (they are marked as such).
    """
    bag = summary.get('bag')
    summary['metrics_source'] = 'monitor'
    if not bag or not Path(bag).is_dir():
        return
    try:
        from srcseek_ros.analysis.bagread import BagReadError, read_run, TopicNames
        from srcseek_ros.analysis.summary import summarize
        # No namespace given: the recorder's own map of the graph topics is used (remaps).
        metrics = summarize(read_run(bag, TopicNames()))['metrics']
    except (BagReadError, ImportError, ValueError) as e:
        summary['metrics_error'] = str(e)
        return
    summary.update({key: metrics.get(key) for key in METRICS})
    summary['metrics_source'] = 'bag'


def finish(group: ProcessGroup, ended: str, summary: Dict[str, object], out: Path,
           settle: Optional[Callable[[], None]] = None) -> int:
    """
    Stop the children in order, add their fate to the summary, write and print it.

    ``settle`` (e.g. :func:`settle_estimates`) runs once the producers have stopped, on a
    run that ended as planned (converged or its duration), not on a fault or an interrupt.
    """
    if ended == 'node_died':
        summary['died'] = [c.name for c in group.dead()]
        print(f'error: {group.describe_dead()}', file=sys.stderr)
        for name in summary['died']:
            tail = group.log_tail(name)
            if tail:
                print(f'--- last lines of {name} ---\n{tail}', file=sys.stderr)
    codes = group.stop_all(settle if ended in ('converged', 'duration') else None)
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
                             ('stops', 'stops (guidance/converged)', ''),
                             ('sim_time_s', 'sim time', ' s'),
                             ('wall_time_s', 'wall time', ' s')):
        if key in s:
            print(f'  {label:28s} {_fmt(s[key], unit)}')
    if 'settle_s' in s:
        cut = ', cut at its limit' if s.get('settle_cut') else ''
        print(f'  {"settled after the stop":28s} {_fmt(s["settle_s"], " s")} '
              f'({s.get("estimates_after_stop")} estimates{cut})')
    print(f'  {"bag":28s} {s.get("bag")}')
    print(f'  {"summary":28s} {s.get("summary")}')
