"""What every node shares: parameters from the core schema, and a Jazzy-style ``main``."""

import copy
import faulthandler
import signal
import sys
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSPolicyKind
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions

from srcseek_ros.core.params import ParamError, PARAMS, ParamSpec, refuse_renamed
from srcseek_ros.nodes import qos


class StartupError(RuntimeError):
    """A node cannot start (bad parameter, unusable output path): one line, exit code 2."""


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Build a ROS parameter descriptor carrying the spec's description and range."""
    d = ParameterDescriptor(description=spec.description,
                            additional_constraints=spec.allowed())
    if spec.kind == 'float' and (spec.minimum is not None or spec.maximum is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum if spec.minimum is not None else -sys.float_info.max),
            to_value=float(spec.maximum if spec.maximum is not None else sys.float_info.max),
            step=0.0)]
    elif spec.kind == 'int' and spec.choices is None and (
            spec.minimum is not None or spec.maximum is not None):
        d.integer_range = [IntegerRange(
            from_value=int(spec.minimum if spec.minimum is not None else -2 ** 63),
            to_value=int(spec.maximum if spec.maximum is not None else 2 ** 63 - 1), step=1)]
    return d


class ValidatedParams:
    """
    Declares parameters with descriptors and validates every set against its spec.

    The on-set callback is registered before the parameters are declared, so values from
    a params file are checked too.  ``on_change`` (optional) receives ``{name: value}`` of
    accepted run-time changes.
    """

    def __init__(self, node: Node, names: Iterable[str] = (),
                 extra: Sequence[ParamSpec] = (), on_change=None):
        self._node = node
        self.specs: Dict[str, ParamSpec] = {n: PARAMS[n] for n in names}
        self.specs.update({s.name: s for s in extra})
        self._on_change = on_change
        self._declared = False
        self.values: Dict[str, object] = {}
        try:
            refuse_renamed(getattr(node, '_parameter_overrides', {}))
        except ParamError as e:
            raise StartupError(str(e)) from None
        node.add_on_set_parameters_callback(self._validate)
        for name, spec in self.specs.items():
            default = list(spec.default) if spec.kind == 'float_array' else spec.default
            try:
                param = node.declare_parameter(name, default, descriptor(spec))
            except InvalidParameterTypeException as e:
                raise StartupError(f'parameter {name}: wrong type ({e}); must be '
                                   f'{spec.allowed()}') from None
            except (InvalidParameterValueException, ParameterException) as e:
                raise StartupError(_explain(node, spec, e)) from None
            self.values[name] = spec.check(_plain(param.value))
        self._declared = True

    def __getitem__(self, name: str):
        return self.values[name]

    def _validate(self, params: List[rclpy.parameter.Parameter]) -> SetParametersResult:
        changed = {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            try:
                changed[p.name] = spec.check(_plain(p.value))
            except ParamError as e:
                return SetParametersResult(successful=False, reason=str(e))
        if self._declared and changed:
            if self._on_change is not None:
                reason = self._on_change(changed)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
            self.values.update(changed)
        return SetParametersResult(successful=True)


# The sensor streams' policies a params file may override with ROS 2's standard QoS override
# parameters, e.g. ``qos_overrides./odom.subscription.reliability: reliable``.
SENSOR_OVERRIDES = (QoSPolicyKind.RELIABILITY, QoSPolicyKind.DEPTH)


def subscribe_sensor(node: Node, msg_type, topic: str, callback):
    """
    Subscribe to a sensor stream (odom, measurement) with ``qos.SENSOR_IN``, overridable.

    Best effort by default, which matches a ``SensorDataQoS`` driver and a reliable
    publisher alike; a best-effort reader loses messages whenever its process falls behind,
    so where the publisher is reliable (the simulated graph) the bring-up asks for
    ``reliable`` through ``qos_overrides.<topic>.subscription.reliability`` (read-only
    parameters rclpy declares).  A bad override stops the node with one line.
    """
    try:
        # a copy: rclpy writes the overrides into the profile it is given
        return node.create_subscription(
            msg_type, topic, callback, copy.copy(qos.SENSOR_IN),
            qos_overriding_options=QoSOverridingOptions(SENSOR_OVERRIDES))
    except (InvalidQosOverridesError, ParameterException, ValueError, RuntimeError) as e:
        raise StartupError(f'QoS override of {topic}: {e}') from None


def sensor_reliable_overrides(namespace: str, depths: Dict[str, int]) -> Dict[str, object]:
    """Return the parameters that make the subscriptions to each topic reliable, this deep."""
    ns = namespace.strip('/')
    prefix = f'/{ns}/' if ns else '/'
    out: Dict[str, object] = {}
    for name, depth in depths.items():
        out[f'qos_overrides.{prefix}{name}.subscription.reliability'] = 'reliable'
        out[f'qos_overrides.{prefix}{name}.subscription.depth'] = int(depth)
    return out


def take_delivered(subscription, limit: int = 100000) -> Iterator[tuple]:
    """
    Yield ``(message, info)`` already delivered to ``subscription`` but not yet handled.

    For handling a backlog in order (the estimator's odometry before a measurement) or
    emptying queues at shutdown (the recorder), outside the executor's one-message-per-
    subscription rounds.  ``info`` is None where rclpy returns none.
    """
    for _ in range(limit):
        try:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type,
                                                         subscription.raw)
        except Exception:  # noqa: BLE001 - nothing more can be taken (e.g. destroyed)
            return
        if taken is None:
            return
        yield taken[0], (taken[1] if len(taken) > 1 else None)


def _explain(node: Node, spec: ParamSpec, error: Exception) -> str:
    """Say in the schema's words why a value was refused (rclpy's range check says less)."""
    override = getattr(node, '_parameter_overrides', {}).get(spec.name)
    if override is not None:
        try:
            spec.check(_plain(override.value))
        except ParamError as e:
            return str(e)
    return str(error)


def _plain(value):
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return value


# Longest wait for destroy_node and rclpy shutdown once the node has stopped (s).
TEARDOWN_TIMEOUT_S = 10.0


class _StopRequest:
    """
    Set by SIGINT/SIGTERM; the spin loop checks it between callbacks.

    The handler only sets a flag: raising from a signal handler can land inside rclpy's
    C++ calls (e.g. while taking a message) and surface there as an unrelated error.
    """

    def __init__(self):
        self.signum = 0

    def __call__(self, signum, frame):
        if self.signum:
            raise KeyboardInterrupt  # a second signal: stop now
        self.signum = signum


def _arm_teardown_watchdog() -> None:
    """Dump every stack and exit 1 if teardown outlasts :data:`TEARDOWN_TIMEOUT_S`."""
    # faulthandler's watchdog is a C thread: it fires even if teardown holds the GIL.
    try:
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True)
    except (AttributeError, ValueError, OSError):  # stderr without a file descriptor
        pass


# Executors a node process can spin on: ``--executor NAME`` before ``--ros-args``.
# ``single``: rclpy's SingleThreadedExecutor (the default).  ``events``: rclpy's
# EventsExecutor (``rclpy.experimental``; C++ event queue, no wait set rebuilt per spin):
# about a quarter of the CPU per message and half the measurement -> estimate latency at
# RTF 1 (docs/BENCHMARKS.md 3c), but experimental in Jazzy: it cannot hand a serialized
# (raw) message its MessageInfo, so the recorder is built for it (``events_factory``).
EXECUTORS = ('single', 'events')
EXECUTOR_FLAG = '--executor'


def split_executor(argv: Sequence[str]) -> Tuple[str, List[str]]:
    """
    Split ``--executor NAME`` (or ``--executor=NAME``) off a node's command line.

    Only the part before ``--ros-args`` is searched: what follows is rclpy's.  Returns the
    executor's name (``single`` when not given) and the rest of the command line; an
    unknown or missing name raises :class:`StartupError`.
    """
    argv = list(argv)
    end = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    kind, rest, i = 'single', [], 0
    while i < end:
        a = argv[i]
        if a == EXECUTOR_FLAG or a.startswith(EXECUTOR_FLAG + '='):
            if a == EXECUTOR_FLAG:
                if i + 1 >= end:
                    raise StartupError(f'{EXECUTOR_FLAG} needs a value: one of '
                                       f'{", ".join(EXECUTORS)}')
                value, i = argv[i + 1], i + 2
            else:
                value, i = a.split('=', 1)[1], i + 1
            if value not in EXECUTORS:
                raise StartupError(f'{EXECUTOR_FLAG} {value!r}: must be one of '
                                   f'{", ".join(EXECUTORS)}')
            kind = value
            continue
        rest.append(a)
        i += 1
    return kind, rest + argv[end:]


def events_available() -> bool:
    """Whether this rclpy has the EventsExecutor (``rclpy.experimental``, rclpy >= 7.1)."""
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


def make_executor(kind: str, context=None):
    """Create an executor of ``kind`` (:data:`EXECUTORS`) on ``context`` (default: rclpy's)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(factory: Callable[[], Node], argv: Optional[Sequence[str]] = None,
             events_factory: Optional[Callable[[], Node]] = None) -> int:
    """
    Jazzy-style main: init, spin, handle interrupts, destroy, try_shutdown.

    A :class:`StartupError` (or a rejected parameter) prints one line and returns 2.
    SIGINT and SIGTERM both end the spin with the context still valid, so the node's
    ``on_shutdown`` (if it has one) can still publish, e.g. a zero Twist.  Should the DDS
    teardown after it hang (no Python signal handler runs inside it), the stacks of every
    thread go to stderr (the node's log) after :data:`TEARDOWN_TIMEOUT_S` and the process
    exits 1 instead of waiting for a SIGKILL; ``on_shutdown`` (the recorder closes its bag
    there) has finished by then.

    ``--executor events`` (before ``--ros-args``) spins on rclpy's EventsExecutor instead
    of the SingleThreadedExecutor, with the node from ``events_factory`` if given (one
    that must be built for it, as the recorder).
    """
    try:
        kind, rest = split_executor(sys.argv[1:] if argv is None else argv)
        if kind == 'events' and not events_available():
            raise StartupError(f'{EXECUTOR_FLAG} events: this rclpy has no '
                               'rclpy.experimental.EventsExecutor; use single')
    except StartupError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    rclpy.init(args=['srcseek_ros'] + rest, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node = None
    executor = None
    code = 0
    try:
        node = (events_factory or factory)() if kind == 'events' else factory()
        executor = make_executor(kind)
        executor.add_node(node)
        if kind == 'events':
            node.get_logger().info("spinning on rclpy's EventsExecutor (--executor events)")
        while not stop.signum and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, ParamError) as e:
        print(f'error: {e}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            on_exit = getattr(node, 'on_shutdown', None)
            if on_exit is not None:
                try:
                    on_exit()
                except Exception:  # noqa: BLE001 - shutdown must not mask the exit code
                    pass
        _arm_teardown_watchdog()
        try:
            if node is not None and executor is not None and kind == 'events':
                # Detach first: destroying entities that still carry the EventsExecutor's
                # event callbacks can crash it (ros2/rclpy#1644).
                executor.remove_node(node)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return code
