"""
The ``recorder`` node: writes the graph's topics to a rosbag2-style MCAP bag directory.

What ``ros2 bag record -s mcap`` would do, without rosbag2: every topic listed in
``recorder.topics`` (relative names resolve against the node's namespace, so
``-r __ns:=/robot1`` records ``/robot1/odom``) is subscribed with ``raw=True`` and every
serialized message goes into the bag unchanged, stamped with its receive time on the node
clock (sim time under ``use_sim_time``).

Readiness: topics of the graph contract (``CONTRACT``) are subscribed in the constructor,
before the node spins, so nothing published after the recorder is up is lost; other
topics are subscribed when a publisher shows up in the graph (polled every
``recorder.discovery_period`` wall seconds).  The bring-up can check readiness with
:func:`is_recording` (the recorder's subscriptions, as the graph shows them); the node
also logs ``recording N topics to PATH`` once subscribed.

QoS as rosbag2 chooses it: reliable unless some publisher is best effort, transient_local
only when every publisher is latched.  The driver inputs (``odom``, ``measurement``) are
first subscribed best effort, which matches any publisher (a ``SensorDataQoS`` driver
sees no incompatible request), and upgraded to reliable before the first message when
every publisher offers it; any other subscription that does not match its publishers is
replaced by one that does.

Remaps: the bag's ``metadata.yaml`` custom data ``srcseek_ros.topics`` records, as JSON,
the graph topic each contract name resolved to in this node (``{"odom":
"/wheel/odometry", ...}``, remap rules and namespace applied), so ``analyze``,
``reestimate`` and ``replay`` find a robot run's topics by themselves.  The contract types
of ``measurement`` and ``cmd_vel`` follow ``sensor.type`` and ``cmd_vel.type``.

Shutdown (SIGINT/SIGTERM): messages already delivered to the subscriptions are taken and
written, the MCAP summary and ``metadata.yaml`` are written, and a summary is logged.  A
killed recorder still leaves a directory whose ``metadata.yaml`` matches its completed
chunks (see :mod:`srcseek_ros.bag.writer`); ``recorder.flush_period`` bounds their age.
"""

from dataclasses import dataclass, field
import functools
import importlib
import json
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo

from srcseek_ros.bag.writer import BagError, BagWriter, COMPRESSIONS, OfferedQos
from srcseek_ros.core.interfaces import CMD_VEL_TYPE, CMD_VEL_TYPES, SENSOR_TYPE, SENSOR_TYPES
from srcseek_ros.core.params import ParamError, ParamSpec
from srcseek_ros.nodes import topics
from srcseek_ros.nodes._common import (run_node, StartupError, take_delivered,
                                       ValidatedParams)
from srcseek_ros.nodes._conversions import diagnostic_array
from srcseek_ros.nodes.readiness import MatchReport

NODE_NAME = 'recorder'
READY_POLL_S = 0.1  # wall s between graph polls until the driver inputs have their QoS

# The graph contract: topic -> type (msg_docs/ documents frames, units and QoS).
CONTRACT: Dict[str, str] = {
    topics.CMD_VEL: 'geometry_msgs/msg/Twist',
    topics.ODOM: 'nav_msgs/msg/Odometry',
    topics.MEASUREMENT: 'sensor_msgs/msg/Temperature',
    topics.TRUTH: 'geometry_msgs/msg/PointStamped',
    topics.ESTIMATE: 'geometry_msgs/msg/PoseWithCovarianceStamped',
    topics.ESTIMATE_MARKERS: 'visualization_msgs/msg/MarkerArray',
    topics.ESTIMATE_FIELD: 'geometry_msgs/msg/Vector3Stamped',
    topics.ESTIMATE_FIELD_SD: 'geometry_msgs/msg/Vector3Stamped',
    topics.ESTIMATE_FIELD_SHAPE: 'geometry_msgs/msg/Vector3Stamped',
    topics.ESTIMATE_FIELD_SHAPE_SD: 'geometry_msgs/msg/Vector3Stamped',
    topics.ESTIMATE_VELOCITY: 'geometry_msgs/msg/TwistWithCovarianceStamped',
    topics.SWITCH_POINT: 'geometry_msgs/msg/PoseStamped',
    topics.DIRECTION: 'geometry_msgs/msg/Vector3Stamped',
    topics.LAMBDA: 'std_msgs/msg/Float64',
    topics.STATE: 'std_msgs/msg/String',
    topics.CONVERGED: 'geometry_msgs/msg/PoseStamped',
    topics.GUIDANCE_MARKERS: 'visualization_msgs/msg/MarkerArray',
    topics.DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    topics.CLOCK: 'rosgraph_msgs/msg/Clock',
}
# Contract topics that may come from a robot's drivers: first subscribed best effort.
DRIVER_TOPICS = frozenset((topics.ODOM, topics.MEASUREMENT))
# The metadata.yaml custom data key of the contract name -> graph topic map (JSON).
TOPIC_MAP_KEY = 'srcseek_ros.topics'
# Contract topics whose publishers are latched (transient_local).
LATCHED_TOPICS = frozenset((topics.ESTIMATE_MARKERS, topics.STATE, topics.CONVERGED,
                            topics.GUIDANCE_MARKERS))
# Recorded by default: the whole contract except /clock (record it by listing it).
DEFAULT_TOPICS: Tuple[str, ...] = tuple(t for t in CONTRACT if t != topics.CLOCK)


@dataclass(frozen=True)
class TopicListSpec(ParamSpec):
    """A parameter holding a non-empty list of ROS topic names."""

    @property
    def kind(self) -> str:
        """Kind ``str_array`` (the core schema knows scalars and float arrays only)."""
        return 'str_array'

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        return 'a non-empty list of topic names'

    def check(self, value) -> Tuple[str, ...]:
        """Return the names as a tuple, or raise :class:`ParamError`."""
        if isinstance(value, (list, tuple)) and value and all(
                isinstance(v, str) and v.strip() for v in value):
            return tuple(v.strip() for v in value)
        raise ParamError(f'parameter {self.name}={value!r} is not allowed: must be '
                         f'{self.allowed()}')


NODE_PARAMS: Sequence[ParamSpec] = (
    ParamSpec('recorder.output', '',
              'Bag directory to create (must not exist); relative to recorder.output_root '
              'if that is set, else to the working directory.'),
    ParamSpec('recorder.output_root', '',
              'If set, the bag must lie inside this directory (paths escaping it are '
              'refused).'),
    TopicListSpec('recorder.topics', DEFAULT_TOPICS,
                  'Topics to record; relative names resolve against the node namespace.'),
    ParamSpec('recorder.chunk_size', 768 * 1024,
              'MCAP chunk size (bytes, uncompressed): a killed recorder loses at most the '
              'chunk in progress.', minimum=1, maximum=2 ** 31),
    ParamSpec('recorder.compression', 'none', 'MCAP chunk compression.',
              choices=tuple(COMPRESSIONS)),
    ParamSpec('recorder.flush_period', 1.0,
              'Commit the chunk in progress at least this often (wall s; 0 = only when '
              'full), so slow topics are on disk too.', minimum=0.0, maximum=3600.0),
    ParamSpec('recorder.discovery_period', 1.0,
              'Wall seconds between graph polls for publishers of the listed topics.',
              minimum=0.01, maximum=3600.0),
    ParamSpec('recorder.diagnostics_period', 1.0,
              'Wall seconds between /diagnostics reports; 0 = none.', minimum=0.0,
              maximum=3600.0),
    ParamSpec('recorder.queue_depth', 1000,
              'Subscription queue depth (keep_last): messages buffered while the recorder '
              'is busy.', minimum=1, maximum=100000),
    SENSOR_TYPE, CMD_VEL_TYPE,
)


def _policy_name(policy) -> str:
    return policy.name.lower()


def offered_qos(info: TopicEndpointInfo) -> OfferedQos:
    """Return a publisher's QoS (from the graph) in the bag's form."""
    q = info.qos_profile
    return OfferedQos(
        reliability=_policy_name(q.reliability), durability=_policy_name(q.durability),
        history=_policy_name(q.history), depth=int(q.depth),
        deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
        liveliness=_policy_name(q.liveliness),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def adapted_qos(offers: Iterable[TopicEndpointInfo], depth: int,
                default_durability: DurabilityPolicy = DurabilityPolicy.VOLATILE
                ) -> QoSProfile:
    """Return the subscription QoS rosbag2 would request for these publishers."""
    offers = list(offers)
    reliability = ReliabilityPolicy.RELIABLE
    durability = default_durability
    if offers:
        if any(o.qos_profile.reliability != ReliabilityPolicy.RELIABLE for o in offers):
            reliability = ReliabilityPolicy.BEST_EFFORT
        latched = all(o.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for o in offers)
        durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


def message_class(type_name: str):
    """Return the Python class of ``pkg/msg/Type``, or None if it cannot be imported."""
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        return None
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError, ValueError):
        return None


def is_recording(node: Node, topic_names: Iterable[str], recorder_name: str = NODE_NAME,
                 recorder_namespace: str = '/') -> bool:
    """
    Check, from any node, that the recorder is subscribed to every given topic.

    ``topic_names`` must be fully resolved (``/robot1/odom``).  This is what a bring-up
    waits for before starting the nodes whose output must be recorded.
    """
    for name in topic_names:
        subs = node.get_subscriptions_info_by_topic(name)
        if not any(s.node_name == recorder_name and s.node_namespace == recorder_namespace
                   for s in subs):
            return False
    return True


@dataclass
class _Topic:
    """One recorded topic: its type, current subscription and tallies."""

    name: str
    type_name: Optional[str]
    msg_class: object = None
    subscription: Optional[Subscription] = None
    qos: Optional[QoSProfile] = None
    received: int = 0
    rejected: int = 0
    failed: bool = False
    adapted: bool = False  # subscribed with the QoS its publishers call for
    warned: set = field(default_factory=set)


class Recorder(Node):
    """Subscribes to the listed topics and writes every message to a new bag."""

    def __init__(self, events: bool = False):
        """
        Check parameters, create the bag, subscribe to the contract topics.

        ``events``: the node is to spin on rclpy's EventsExecutor, which cannot hand a
        serialized message its MessageInfo (Jazzy: ``SystemError: null argument to internal
        routine``); messages are then taken without it, and the bag's publish time is the
        receive time, as it is on sim time anyway.
        """
        super().__init__(NODE_NAME)
        self._with_info = not events
        self.params = ValidatedParams(self, extra=NODE_PARAMS, on_change=self._refuse_change)
        p = self.params
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._depth = p['recorder.queue_depth']
        types = dict(CONTRACT)
        types[topics.MEASUREMENT] = SENSOR_TYPES[p['sensor.type']].type_name
        types[topics.CMD_VEL] = CMD_VEL_TYPES[p['cmd_vel.type']]
        topic_map = {name: self._resolve(name) for name in CONTRACT}
        contract = {topic_map[name]: type_name for name, type_name in types.items()}
        latched = {self._resolve(name) for name in LATCHED_TOPICS}
        drivers = {self._resolve(name) for name in DRIVER_TOPICS}
        self._latched = latched
        self._drivers = drivers
        self._matched: Optional[MatchReport] = None
        self._topics: Dict[str, _Topic] = {}
        for name in p['recorder.topics']:
            resolved = self._resolve(name)
            if resolved not in self._topics:
                self._topics[resolved] = _Topic(resolved, contract.get(resolved))
        if not p['recorder.output'].strip():
            raise StartupError('recorder.output must be set to the bag directory to create')
        root = p['recorder.output_root'] or None
        try:
            self._bag = BagWriter(p['recorder.output'], root=root,
                                  chunk_size=p['recorder.chunk_size'],
                                  compression=p['recorder.compression'],
                                  custom_data={'recorder': 'srcseek_ros',
                                               'namespace': self.get_namespace(),
                                               TOPIC_MAP_KEY: json.dumps(topic_map)})
        except BagError as e:
            raise StartupError(str(e)) from None
        self._closed = False
        for topic in self._topics.values():
            if topic.type_name is not None:
                topic.msg_class = message_class(topic.type_name)
                if topic.msg_class is None:
                    topic.failed = True
                    self.get_logger().error(f'{topic.name}: cannot import {topic.type_name}; '
                                            'not recorded')
                    continue
                durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic.name in latched
                              else DurabilityPolicy.VOLATILE)
                reliability = (ReliabilityPolicy.BEST_EFFORT if topic.name in drivers
                               else ReliabilityPolicy.RELIABLE)
                self._subscribe(topic, QoSProfile(
                    history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                    reliability=reliability, durability=durability))
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(p['recorder.discovery_period'],
                                                  self._discover, clock=wall)
        self._flush_timer = None
        if p['recorder.flush_period'] > 0:
            self._flush_timer = self.create_timer(p['recorder.flush_period'], self._flush,
                                                  clock=wall)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._diag_timer = None
        if p['recorder.diagnostics_period'] > 0:
            self._diag_timer = self.create_timer(p['recorder.diagnostics_period'],
                                                 self._publish_diagnostics, clock=wall)
        # Until the driver inputs have their final QoS: poll the graph every READY_POLL_S
        # and send no readiness report (graph/matched), so simulated time cannot start
        # while odom or measurement is still subscribed best effort.
        self._ready_timer = self.create_timer(READY_POLL_S, self._discover, clock=wall)
        self._discover()
        waiting = [t.name for t in self._topics.values()
                   if t.subscription is None and not t.failed]
        self.get_logger().info(
            f'recording {len(self._topics)} topics to {self._bag.path}'
            + (f' (waiting for publishers of {", ".join(waiting)})' if waiting else ''))

    # -- set-up ----------------------------------------------------------------------------

    def _resolve(self, name: str) -> str:
        try:
            return self.resolve_topic_name(name)
        except (InvalidTopicNameException, ValueError, RuntimeError) as e:
            raise StartupError(f'recorder.topics: {name!r} is not a valid topic name: {e}'
                               ) from None

    def _refuse_change(self, changed: Dict[str, object]) -> str:
        return (f'{", ".join(sorted(changed))}: recorder parameters are fixed while '
                'recording; restart the recorder to change them')

    def _subscribe(self, topic: _Topic, qos: QoSProfile) -> None:
        if topic.subscription is not None:
            self.destroy_subscription(topic.subscription)
        topic.qos = qos
        # rclpy passes the MessageInfo to a callback of two arguments, not to one of one
        take = self._on_message if self._with_info else self._on_message_alone
        topic.subscription = self.create_subscription(
            topic.msg_class, topic.name, functools.partial(take, topic), qos, raw=True)

    # -- discovery -------------------------------------------------------------------------

    def _discover(self) -> None:
        if self._closed:
            return
        self._poll_graph()
        if self._matched is None and all(
                t.adapted or t.failed for t in self._topics.values() if t.name in self._drivers):
            self._matched = MatchReport(self)
            self._ready_timer.cancel()

    def _poll_graph(self) -> None:
        for topic in self._topics.values():
            if topic.failed:
                continue
            try:
                offers = self.get_publishers_info_by_topic(topic.name)
            except Exception as e:  # noqa: BLE001 - a graph query must never stop recording
                self._warn_once(topic, 'graph', f'{topic.name}: graph query failed: {e}')
                continue
            if not offers:
                continue
            types = sorted({o.topic_type for o in offers})
            if topic.type_name is None:
                if len(types) > 1:
                    self._warn_once(topic, 'types', f'{topic.name}: publishers offer several '
                                    f'types {types}; recording {types[0]}')
                topic.type_name = types[0]
                topic.msg_class = message_class(topic.type_name)
                if topic.msg_class is None:
                    topic.failed = True
                    self.get_logger().error(f'{topic.name}: type {topic.type_name} is not '
                                            'installed here; not recorded')
                    continue
            matching = [o for o in offers if o.topic_type == topic.type_name]
            for other in types:
                if other != topic.type_name:
                    self._warn_once(topic, f'type:{other}', f'{topic.name}: a publisher offers '
                                    f'{other}, not {topic.type_name}; its messages are not '
                                    'recorded')
            if not matching:
                continue
            self._adapt(topic, matching)
            topic.adapted = True
            self._ensure_bag_topic(topic, matching)

    def _adapt(self, topic: _Topic, offers: List[TopicEndpointInfo]) -> None:
        default = (DurabilityPolicy.TRANSIENT_LOCAL if topic.name in self._latched
                   else DurabilityPolicy.VOLATILE)
        wanted = adapted_qos(offers, self._depth, default)
        current = topic.qos
        if current is None:
            self._subscribe(topic, wanted)
            return
        best_effort_pub = wanted.reliability != current.reliability and \
            current.reliability == ReliabilityPolicy.RELIABLE
        volatile_pub = wanted.durability != current.durability and \
            current.durability == DurabilityPolicy.TRANSIENT_LOCAL
        # Before simulated time starts, only repeated time-0 samples can be missed.
        before_time = self._sim_time and self.get_clock().now().nanoseconds == 0
        upgrade = (topic.received == 0 or before_time) and (
            wanted.reliability != current.reliability or wanted.durability != current.durability)
        if best_effort_pub or volatile_pub or upgrade:
            self.get_logger().info(
                f'{topic.name}: subscribing {_policy_name(wanted.reliability)}/'
                f'{_policy_name(wanted.durability)} to match its publishers')
            self._subscribe(topic, wanted)

    def _ensure_bag_topic(self, topic: _Topic, offers: Sequence[TopicEndpointInfo]) -> bool:
        if self._bag.has_topic(topic.name):
            # The offered QoS stays as written with the MCAP channel (immutable there):
            # metadata.yaml must agree with it, or readers such as rosbags that match
            # the two lose the topic.
            return True
        profiles = [offered_qos(o) for o in offers]
        digest = ''
        for o in offers:
            text = str(o.topic_type_hash)
            if text.startswith('RIHS01_'):
                digest = text
                break
        try:
            self._bag.add_topic(topic.name, topic.type_name, profiles,
                                type_description_hash=digest or None)
        except BagError as e:
            topic.failed = True
            self.get_logger().error(f'{topic.name}: not recorded: {e}')
            if topic.subscription is not None:
                self.destroy_subscription(topic.subscription)
                topic.subscription = None
            return False
        return True

    def _warn_once(self, topic: _Topic, key: str, text: str) -> None:
        if key not in topic.warned:
            topic.warned.add(key)
            self.get_logger().warning(text)

    # -- messages --------------------------------------------------------------------------

    def _on_message_alone(self, topic: _Topic, data: bytes) -> None:
        self._on_message(topic, data, None)

    def _on_message(self, topic: _Topic, data: bytes, info) -> None:
        # Two arguments after the bound topic: rclpy then passes the MessageInfo too.
        if self._closed or topic.failed:
            return
        log_ns = self.get_clock().now().nanoseconds
        publish_ns = log_ns
        if not self._sim_time and isinstance(info, dict):
            publish_ns = int(info.get('source_timestamp') or log_ns)
        if not self._bag.has_topic(topic.name):
            try:
                offers = [o for o in self.get_publishers_info_by_topic(topic.name)
                          if o.topic_type == topic.type_name]
            except Exception:  # noqa: BLE001 - the message is written with no QoS list
                offers = []
            if not self._ensure_bag_topic(topic, offers):
                topic.rejected += 1
                return
        try:
            self._bag.write(topic.name, data, log_ns, publish_ns)
        except BagError as e:
            topic.rejected += 1
            self.get_logger().error(f'{topic.name}: message not written: {e}',
                                    throttle_duration_sec=5.0)
            return
        topic.received += 1

    def _flush(self) -> None:
        if self._closed:
            return
        try:
            self._bag.flush()
        except BagError as e:
            self.get_logger().error(f'bag flush failed: {e}', throttle_duration_sec=5.0)

    def _drain(self, topic: _Topic, limit: int = 100000) -> None:
        """Take the messages already delivered to a subscription but not yet handled."""
        for data, info in take_delivered(topic.subscription, limit):
            self._on_message(topic, data, info)

    # -- shutdown --------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        """Report per-topic counts, topics without publishers and failures."""
        topics_ = list(self._topics.values())
        failed = [t.name for t in topics_ if t.failed]
        rejected = sum(t.rejected for t in topics_)
        silent = [t.name for t in topics_ if t.subscription is None and not t.failed]
        level = DiagnosticStatus.WARN if failed or rejected else DiagnosticStatus.OK
        message = (f'{len(failed)} topic(s) failed, {rejected} message(s) rejected'
                   if level != DiagnosticStatus.OK else f'recording to {self._bag.path}')
        values: Dict[str, object] = {'bag': self._bag.path, 'failed': ','.join(failed),
                                     'no_publisher': ','.join(silent)}
        committed = self._bag.committed_counts
        for t in topics_:
            values[f'{t.name}.received'] = t.received
            values[f'{t.name}.committed'] = committed.get(t.name, 0)
            if t.rejected:
                values[f'{t.name}.rejected'] = t.rejected
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: recorder',
            'srcseek_ros', level, message, values))

    def on_shutdown(self) -> None:
        """Write what was delivered, close the bag and log what it holds."""
        if self._closed:
            return
        for timer in (self._discovery_timer, self._ready_timer, self._flush_timer,
                      self._diag_timer):
            if timer is not None:
                timer.cancel()
        for topic in self._topics.values():
            if topic.subscription is not None and not topic.failed:
                self._drain(topic)
        self._closed = True
        log = self.get_logger()
        try:
            self._bag.close()
        except BagError as e:
            log.error(f'closing the bag failed: {e}')
        counts = self._bag.counts
        log.info(f'bag {self._bag.path}: {sum(counts.values())} messages on '
                 f'{len(counts)} topics')
        for topic in self._topics.values():
            rejected = f', {topic.rejected} rejected' if topic.rejected else ''
            state = 'no publisher seen' if topic.name not in counts and not topic.failed \
                else ('not recorded' if topic.failed else f'{counts[topic.name]} messages')
            log.info(f'  {topic.name}: {state}{rejected}')

    @property
    def bag_path(self):
        """Directory of the bag being written."""
        return self._bag.path


def main(argv=None) -> int:
    """Run the recorder until SIGINT/SIGTERM; exit 2 on a bad parameter or output path."""
    return run_node(Recorder, argv, events_factory=functools.partial(Recorder, events=True))
