"""
``sim --composed``: every node of the graph in this one process, on one executor.

The rclpy counterpart of a component container.  The node classes are the very ones the
separate processes run (:data:`NODE_CLASSES`); only the hosting differs.  rclpy has no
per-node argument list in one process, so the per-node parameters ``sim`` gives each
node (``sim_node_params``) go into a generated params file, one section per fully
qualified node name, read after the user's params file (so they win, as ``-p`` does for
a child), and the namespace and remaps are global ``--ros-args`` of this process's
context.  One /clock subscription serves every node's sim-time clock
(:func:`share_clock`).  Readiness is the same (the plant waits for ``graph/matched``), and
so is the shutdown order (:data:`~srcseek_ros.bringup.processes.STOP_ORDER`): each group's
``on_shutdown`` runs (guidance sends its zero Twist), the others keep spinning for
:data:`SETTLE_S` wall s so the recorder takes what is in flight, then the group is
destroyed; the recorder goes last and writes everything delivered.  A node that raises at
start-up stops the run with its one line and exit code 2; one that raises in a callback
ends the run as ``node_died`` (exit 1), its traceback in ``OUT/logs/composed.log``, where
the nodes' log goes too.
"""

import importlib
import os
from pathlib import Path
import sys
import time
import traceback
from typing import Callable, Dict, List, Optional, Sequence

import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
import yaml

from srcseek_ros.bringup.common import MONITOR, Monitor
from srcseek_ros.bringup.processes import STOP_ORDER
from srcseek_ros.core.params import ParamError
from srcseek_ros.nodes._common import StartupError

# Node name -> (module, class): the classes the separate processes run.
NODE_CLASSES = {'plant': ('srcseek_ros.nodes.plant', 'PlantNode'),
                'field': ('srcseek_ros.nodes.field', 'FieldNode'),
                'estimator': ('srcseek_ros.nodes.estimator', 'EstimatorNode'),
                'guidance': ('srcseek_ros.nodes.guidance', 'GuidanceNode'),
                'recorder': ('srcseek_ros.nodes.recorder', 'Recorder')}
EXECUTORS = {'single': SingleThreadedExecutor, 'multi': MultiThreadedExecutor}
SETTLE_S = 0.3  # wall s the remaining nodes spin after a stop group, before it is destroyed


def node_class(name: str):
    """Return the Node subclass of node ``name``."""
    module, cls = NODE_CLASSES[name]
    return getattr(importlib.import_module(module), cls)


def nest(flat: Dict[str, object]) -> Dict[str, object]:
    """``{'plant.rtf': 2}`` -> ``{'plant': {'rtf': 2}}`` (the params-file layout)."""
    out: Dict[str, object] = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        d = out
        for part in parents:
            d = d.setdefault(part, {})
        d[leaf] = list(value) if isinstance(value, tuple) else value
    return out


def write_node_params(path: Path, namespace: str,
                      node_params: Dict[str, Dict[str, object]]) -> Path:
    """Write the per-node parameters as a params file keyed by fully qualified name."""
    doc = {f'{namespace}/{name}': {'ros__parameters': nest(values)}
           for name, values in node_params.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
    return path


def ros_args(params_file: str, node_file: Path, namespace: str,
             remaps: Sequence[str]) -> List[str]:
    """Global ``--ros-args`` of the composed process (every node gets them)."""
    args = ['srcseek_ros', '--ros-args', '--params-file', str(params_file),
            '--params-file', str(node_file)]
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    for rule in remaps:
        args += ['-r', rule]
    return args


class _StderrToLog:
    """Send fd 2 (rcl's console log of every node) to a file; keep ours on the terminal."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(path, 'w', encoding='utf-8')
        sys.stderr.flush()
        self._saved = os.dup(2)
        self._stderr = sys.stderr
        sys.stderr = os.fdopen(os.dup(self._saved), 'w', buffering=1)
        os.dup2(self._log.fileno(), 2)

    def write(self, text: str) -> None:
        """Append a line to the log (our own notes, e.g. a traceback)."""
        self._log.write(text)
        self._log.flush()

    def restore(self) -> None:
        """Put fd 2 and ``sys.stderr`` back."""
        if self._saved < 0:
            return
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._saved = -1
        replaced, sys.stderr = sys.stderr, self._stderr
        replaced.close()
        self._log.close()


class ComposedGraph:
    """
    The nodes of one process, with the interface ``finish`` uses of a process group.

    ``dead`` / ``describe_dead`` / ``log_tail`` / ``stop_all`` / ``exit_codes`` /
    ``escalations`` mirror :class:`~srcseek_ros.bringup.processes.ProcessGroup`.
    """

    def __init__(self, context, executor, log: _StderrToLog, log_path: Path):
        """Start empty; :meth:`start` adds nodes."""
        self.context = context
        self.executor = executor
        self.nodes: Dict[str, Node] = {}
        self.codes: Dict[str, Optional[int]] = {}
        self.failure: Optional[str] = None
        self.failed_node: Optional[str] = None
        self._log = log
        self.log_path = log_path
        self.monitor: Optional[Node] = None

    def start(self, name: str) -> Node:
        """Construct node ``name`` (its class), share the monitor's clock, add it."""
        node = node_class(name)()
        self.nodes[name] = node
        self.codes[name] = None
        if self.monitor is not None:
            share_clock(node, self.monitor)
        self.executor.add_node(node)
        return node

    def spin_once(self, timeout_sec: float) -> None:
        """Spin once; an exception from a callback marks the run as ``node_died``."""
        if self.failure is not None:
            time.sleep(timeout_sec)
            return
        try:
            self.executor.spin_once(timeout_sec=timeout_sec)
        except Exception as e:  # noqa: BLE001 - a node's failure ends the run, in order
            self.failed_node = culprit(e, self.nodes)
            self.failure = f'{type(e).__name__}: {e}'
            self._log.write(f'{self.failed_node or "a node"} raised in a callback:\n'
                            + ''.join(traceback.format_exception(e)))

    def dead(self) -> List['_Dead']:
        """Return the node whose callback raised (a list, like ``ProcessGroup.dead``)."""
        if self.failure is None:
            return []
        return [_Dead(self.failed_node or 'composed')]

    def describe_dead(self) -> str:
        """One line naming the node that raised and why."""
        return (f'{self.failed_node or "a node"} raised {self.failure}; traceback in '
                f'{self.log_path}')

    def log_tail(self, name: str, lines: int = 15) -> str:
        """Return the last lines of the shared log."""
        if not self.log_path.exists():
            return ''
        text = self.log_path.read_text(encoding='utf-8', errors='replace')
        return '\n'.join(text.splitlines()[-lines:])

    def settle(self, seconds: float = SETTLE_S) -> None:
        """Spin the remaining nodes for ``seconds`` wall s (in-flight messages arrive)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(0.02)

    def stop_group(self, names: Sequence[str]) -> None:
        """
        Stop these nodes as a child process stops on SIGINT, the others still spinning.

        Each node's ``on_shutdown`` runs (guidance publishes its zero Twist and waits for
        the acks), the nodes leave the executor (the plant's time stops), the remaining
        nodes spin for :data:`SETTLE_S` so the recorder takes what is in flight, then the
        nodes are destroyed.  The recorder's ``on_shutdown`` (write what was delivered,
        close the bag) runs once it is the last.
        """
        group = [n for n in names if n in self.nodes]
        if not group:
            return
        for name in group:
            self.executor.remove_node(self.nodes[name])
            on_exit = getattr(self.nodes[name], 'on_shutdown', None)
            if on_exit is None:
                continue
            try:
                on_exit()
            except Exception as e:  # noqa: BLE001 - shutdown must go on for the others
                self._log.write(f'{name}: on_shutdown raised {type(e).__name__}: {e}\n')
                self.codes[name] = 1
        if len(group) < len(self.nodes):
            self.settle()
        for name in group:
            self.nodes.pop(name).destroy_node()
            if self.codes[name] is None:
                self.codes[name] = 1 if name == self.failed_node else 0

    def stop_all(self, settle: Optional[Callable[[], None]] = None) -> Dict[str, Optional[int]]:
        """
        Stop every node in :data:`STOP_ORDER` (unknown names last); return exit codes.

        ``settle`` is not called: on one executor no node runs behind the others.
        """
        ordered = [n for g in STOP_ORDER for n in g]
        for group in STOP_ORDER:
            self.stop_group(group)
        self.stop_group([n for n in list(self.nodes) if n not in ordered])
        return self.exit_codes()

    def exit_codes(self) -> Dict[str, Optional[int]]:
        """0 for a node stopped cleanly, 1 for one that raised, None while running."""
        return dict(self.codes)

    def escalations(self) -> Dict[str, List[str]]:
        """No signals in one process: an empty list per node."""
        return {n: [] for n in self.codes}


def share_clock(node: Node, source: Node) -> bool:
    """
    Drive ``node``'s sim-time clock from ``source``'s /clock subscription; True if done.

    Each use_sim_time node's rclpy TimeSource subscribes /clock itself: in one process
    that is one callback per node per /clock message for the same value.  The node's own
    TimeSource drops its subscription (``detach_node``) and its clock is attached to the
    source's TimeSource (``attach_clock``, rclpy's way for several clocks on one source),
    which sets it on every message; sim-time timers fire as before.  Nodes on wall time
    (the plant, which publishes /clock) are left alone.
    """
    if not node.get_parameter('use_sim_time').value:
        return False
    own = getattr(node, '_time_source', None)
    shared = getattr(source, '_time_source', None)
    if own is None or shared is None or not shared.ros_time_is_active:
        return False
    own.detach_node()
    shared.attach_clock(node.get_clock())
    return True


class _Dead:
    """What ``finish`` reads of a dead child: its name."""

    def __init__(self, name: str):
        self.name = name


def culprit(error: BaseException, nodes: Dict[str, Node]) -> Optional[str]:
    """Name the node whose module raised ``error`` (innermost frame in a node module)."""
    modules = {NODE_CLASSES[n][0].rsplit('.', 1)[1]: n for n in nodes if n in NODE_CLASSES}
    found = None
    for frame in traceback.extract_tb(error.__traceback__):
        stem = Path(frame.filename).stem
        if Path(frame.filename).parent.name == 'nodes' and stem in modules:
            found = modules[stem]
    return found


def start(domain_id: int, params_file: str, node_file: Path, namespace: str,
          remaps: Sequence[str], names: Sequence[str], log_path: Path,
          executor: str = 'single'):
    """
    Create the context and monitor, then every node in ``names`` order.

    Returns ``(graph, monitor)``.  A node that cannot start raises its
    :class:`StartupError` / :class:`ParamError` after the nodes built so far are destroyed
    and the context is shut down.
    """
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    log = _StderrToLog(log_path)
    context = rclpy.get_default_context()
    try:
        rclpy.init(args=ros_args(params_file, node_file, namespace, remaps), context=context,
                   domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    except Exception:
        log.restore()
        raise
    graph = ComposedGraph(context, EXECUTORS[executor](context=context), log, log_path)
    current = MONITOR
    try:
        graph.monitor = Monitor(context, namespace, True)
        graph.executor.add_node(graph.monitor)
        for current in names:
            graph.start(current)
    except Exception as e:  # noqa: BLE001 - any node that cannot start stops the run
        if not isinstance(e, (StartupError, ParamError)):
            log.write(f'{current} raised at start-up:\n' + ''.join(
                traceback.format_exception(e)))
        shutdown(graph)
        raise StartupFailure(current, e) from None
    return graph, graph.monitor


class StartupFailure(RuntimeError):
    """A node of the composed graph could not start: its name and its one-line error."""

    def __init__(self, node: str, error: BaseException):
        """Keep the node name and the error's text (a StartupError's line as it is)."""
        known = isinstance(error, (StartupError, ParamError))
        super().__init__(str(error) if known else f'{node}: {type(error).__name__}: {error}')
        self.node = node
        self.known = known


def shutdown(graph: ComposedGraph) -> None:
    """Destroy whatever is left (monitor included) and shut the context down."""
    for name, node in list(graph.nodes.items()):
        graph.executor.remove_node(node)
        node.destroy_node()
        graph.nodes.pop(name)
    monitor = getattr(graph, 'monitor', None)
    if monitor is not None:
        graph.executor.remove_node(monitor)
        monitor.destroy_node()
        graph.monitor = None
    graph.executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=graph.context)
    graph._log.restore()
