"""
Read a recorded run: a rosbag2 MCAP directory or a bare ``.mcap``, into plain series.

Two layers.  :func:`read_bag` reads every record of the bag's MCAP file(s) with the
``mcap`` library's stream reader (chunk CRCs checked), keeps the serialized messages of
the topics asked for, in log-time order, and the topics' types and offered QoS (from
``metadata.yaml`` where present, else from the MCAP channel metadata).  Messages are
decoded on demand with ``mcap_ros2``.  :func:`read_run` turns the graph contract's topics
(see ``msg_docs/``) into numpy series, on header stamps where the message has one and on
log time otherwise.

Failures are :class:`BagReadError` subclasses with a message fit for the user: a path that
does not exist or holds no MCAP file, a file that is not MCAP or is corrupt, a truncated
file (e.g. a recorder killed mid-chunk; readable with ``allow_truncated``, which keeps
the complete records before the cut), a bag without messages, and missing topics.
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import struct
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import yaml

from srcseek_ros.core.interfaces import CMD_VEL_BY_TYPE, SENSOR_BY_TYPE

METADATA_FILE = 'metadata.yaml'
_TRUNCATED_HINT = ('use --allow-truncated to read the complete part, or '
                   '"python -m srcseek_ros recover BAG" to write a finished copy')


class BagReadError(Exception):
    """A recorded run cannot be read."""


class BagNotFoundError(BagReadError):
    """The path does not exist, or holds no MCAP file."""


class BagFormatError(BagReadError):
    """A file is not MCAP, is corrupt, or a message cannot be decoded."""


class BagTruncatedError(BagFormatError):
    """A file ends in the middle of a record (its summary and footer are missing)."""


class EmptyBagError(BagReadError):
    """The bag holds no messages (of the topics asked for)."""


class MissingTopicError(BagReadError):
    """A topic the analysis needs is not in the bag."""


@dataclass(frozen=True)
class TopicInfo:
    """
    One recorded topic: type, message count and offered QoS profiles (plain dicts).

    ``definition`` and ``type_hash`` are the schema text and ``topic_type_hash`` stored in
    the MCAP file (empty where it has none), so a bag can be rewritten without knowing the
    type.
    """

    name: str
    type_name: str
    count: int
    encoding: str
    qos: Tuple[dict, ...] = ()
    definition: str = ''
    type_hash: str = ''


@dataclass(frozen=True)
class RawMessage:
    """One serialized message as recorded (``publish_time_ns`` 0 where none was stored)."""

    topic: str
    log_time_ns: int
    data: bytes
    publish_time_ns: int = 0
    sequence: int = 0


@dataclass
class Bag:
    """A read bag: its topics, its messages in log-time order, and what went wrong."""

    path: Path
    files: List[Path]
    topics: Dict[str, TopicInfo]
    messages: List[RawMessage]
    truncated: bool = False
    custom_data: Dict[str, str] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    _decoders: Dict[str, Callable[[bytes], object]] = field(default_factory=dict, repr=False)

    def decoded(self, topic: str) -> Iterator[Tuple[int, object]]:
        """``(log_time_ns, message)`` of every message on ``topic``, decoded."""
        decode = self._decoders.get(topic)
        if decode is None:
            return
        for i, m in enumerate(x for x in self.messages if x.topic == topic):
            try:
                msg = decode(m.data)
            except Exception as e:  # noqa: B902 - CDR decoding fails in many ways
                raise BagFormatError(f'{self.path}: message {i} on {topic} cannot be decoded '
                                     f'as {self.topics[topic].type_name}: {e}') from None
            yield m.log_time_ns, msg


def bag_files(path) -> Tuple[Path, List[Path], Optional[dict]]:
    """Return the bag's MCAP files in order and its parsed ``metadata.yaml`` (None if absent)."""
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f'{path}: no such file or directory')
    if p.is_file():
        return p, [p], None
    meta = None
    meta_path = p / METADATA_FILE
    if meta_path.is_file():
        try:
            doc = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
            raise BagFormatError(f'{meta_path}: cannot be read as YAML: {e}') from None
        meta = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
        if not isinstance(meta, dict):
            raise BagFormatError(f'{meta_path}: no rosbag2_bagfile_information mapping')
        storage = meta.get('storage_identifier', 'mcap')
        if storage != 'mcap':
            raise BagFormatError(f'{p}: storage {storage!r} is not supported (only mcap)')
    files = []
    if meta is not None and meta.get('relative_file_paths'):
        files = [p / str(f) for f in meta['relative_file_paths']]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagNotFoundError(f'{p}: files listed in {METADATA_FILE} are missing: '
                                   + ', '.join(missing))
    else:
        files = sorted(p.glob('*.mcap'))
    if not files:
        raise BagNotFoundError(f'{p}: no .mcap file in this directory')
    return p, files, meta


def _metadata_qos(meta: Optional[dict]) -> Dict[str, Tuple[dict, ...]]:
    out: Dict[str, Tuple[dict, ...]] = {}
    for entry in (meta or {}).get('topics_with_message_count') or []:
        tm = entry.get('topic_metadata') or {} if isinstance(entry, dict) else {}
        profiles = parse_qos(tm.get('offered_qos_profiles'))
        if tm.get('name') and profiles:
            out[str(tm['name'])] = profiles
    return out


def parse_qos(value) -> Tuple[dict, ...]:
    """Offered QoS profiles from metadata (a YAML string or a list); () if unreadable."""
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value) if value.strip() else []
        except yaml.YAMLError:
            return ()
    if not isinstance(value, list):
        return ()
    return tuple(v for v in value if isinstance(v, dict))


@dataclass(frozen=True)
class _ChannelInfo:
    """What the first channel of a topic says about it."""

    type_name: str
    encoding: str
    qos_text: str
    definition: str
    type_hash: str


def _read_file(path: Path, wanted: Optional[set], allow_truncated: bool, bag: Bag,
               channels_out: Dict[str, _ChannelInfo]) -> None:
    """Append the messages of one MCAP file to ``bag`` (topics in ``wanted``, or all)."""
    schemas: Dict[int, Schema] = {}
    channels: Dict[int, Channel] = {}
    factory = DecoderFactory()
    footer = False
    try:
        size = path.stat().st_size
        f = open(path, 'rb')
    except OSError as e:
        raise BagReadError(f'{path}: cannot be read: {e.strerror or e}') from None
    if size == 0:
        f.close()
        raise BagFormatError(f'{path}: empty file (0 bytes), not an MCAP file')
    with f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    _add_channel(record, schemas, factory, bag, channels_out, wanted)
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise BagFormatError(f'{path}: message on unknown channel '
                                             f'{record.channel_id}')
                    if wanted is None or ch.topic in wanted:
                        bag.messages.append(RawMessage(ch.topic, record.log_time,
                                                       bytes(record.data),
                                                       record.publish_time, record.sequence))
                elif isinstance(record, Footer):
                    footer = True
        except InvalidMagic:
            raise BagFormatError(f'{path}: not an MCAP file (bad magic bytes)') from None
        except BagReadError:
            raise
        except OSError as e:
            raise BagReadError(f'{path}: cannot be read: {e.strerror or e}') from None
        except (McapError, ValueError, struct.error, EOFError, KeyError, IndexError,
                UnicodeDecodeError, RuntimeError) as e:
            # Running out of bytes at the end of the file is truncation; anything else, or
            # an error before the end, is corruption.
            at_end = f.tell() >= size
            if not (at_end and isinstance(e, (EndOfFile, struct.error, EOFError))):
                raise BagFormatError(f'{path}: corrupt MCAP file: {type(e).__name__}: '
                                     f'{e}') from None
            if not allow_truncated:
                raise BagTruncatedError(
                    f'{path}: truncated - the file ends inside a record (was the recorder '
                    f'killed?); {_TRUNCATED_HINT}') from None
            bag.truncated = True
            bag.warnings.append(f'{path.name}: truncated; read the complete records before '
                                'the cut')
    if not footer and not bag.truncated:
        if not allow_truncated:
            raise BagTruncatedError(f'{path}: truncated - no MCAP footer; {_TRUNCATED_HINT}')
        bag.truncated = True
        bag.warnings.append(f'{path.name}: no MCAP footer (truncated)')


def _add_channel(ch: Channel, schemas: Dict[int, Schema], factory: DecoderFactory, bag: Bag,
                 seen: Dict[str, _ChannelInfo], wanted: Optional[set]) -> None:
    schema = schemas.get(ch.schema_id)
    type_name = schema.name if schema is not None else ''
    if ch.topic in seen and seen[ch.topic].type_name != type_name:
        raise BagFormatError(f'{bag.path}: topic {ch.topic} recorded with two types, '
                             f'{seen[ch.topic].type_name} and {type_name}')
    if ch.topic not in seen:
        definition = ''
        if schema is not None:
            try:
                definition = bytes(schema.data).decode('utf-8')
            except UnicodeDecodeError:
                raise BagFormatError(f'{bag.path}: schema {type_name} of {ch.topic} is not '
                                     'UTF-8 text') from None
        seen[ch.topic] = _ChannelInfo(type_name, ch.message_encoding,
                                      ch.metadata.get('offered_qos_profiles', ''), definition,
                                      ch.metadata.get('topic_type_hash', ''))
    if wanted is not None and ch.topic not in wanted:
        return
    if ch.topic not in bag._decoders and schema is not None:
        try:
            decode = factory.decoder_for(ch.message_encoding, schema)
        except Exception as e:  # noqa: B902 - schema parsing errors have no common base
            raise BagFormatError(f'{bag.path}: schema {type_name} of {ch.topic} cannot be '
                                 f'parsed: {e}') from None
        if decode is not None:
            bag._decoders[ch.topic] = decode


def read_bag(path, topics: Optional[Iterable[str]] = None,
             allow_truncated: bool = False) -> Bag:
    """Read a bag directory or bare ``.mcap``; keep the messages of ``topics`` (or all)."""
    root, files, meta = bag_files(path)
    wanted = None if topics is None else set(topics)
    bag = Bag(root, files, {}, [])
    custom = (meta or {}).get('custom_data')
    if isinstance(custom, dict):
        bag.custom_data = {str(k): str(v) for k, v in custom.items()}
    seen: Dict[str, _ChannelInfo] = {}
    for f in files:
        _read_file(f, wanted, allow_truncated, bag, seen)
    bag.messages.sort(key=lambda m: m.log_time_ns)  # stable: file order breaks ties
    counts: Dict[str, int] = {}
    for m in bag.messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    meta_qos = _metadata_qos(meta)
    for name, info in seen.items():
        qos = meta_qos.get(name) or parse_qos(info.qos_text)
        bag.topics[name] = TopicInfo(name, info.type_name, counts.get(name, 0), info.encoding,
                                     qos, info.definition, info.type_hash)
    if not bag.messages:
        what = 'no messages' if wanted is None else \
            'no messages on the topics asked for (' + ', '.join(sorted(wanted)) + ')'
        if bag.truncated:
            what += ' in its complete part (the file is truncated before its first chunk ends)'
        raise EmptyBagError(f'{root}: {what}')
    return bag


# Allowed types per contract key (measurement and cmd_vel from core/interfaces.py).
_EXPECTED_TYPES: Dict[str, Tuple[str, ...]] = {
    'odom': ('nav_msgs/msg/Odometry',), 'measurement': tuple(SENSOR_BY_TYPE),
    'truth': ('geometry_msgs/msg/PointStamped',),
    'estimate': ('geometry_msgs/msg/PoseWithCovarianceStamped',),
    'cmd_vel': tuple(CMD_VEL_BY_TYPE), 'switch_point': ('geometry_msgs/msg/PoseStamped',),
    'direction': ('geometry_msgs/msg/Vector3Stamped',), 'lambda': ('std_msgs/msg/Float64',),
    'state': ('std_msgs/msg/String',), 'converged': ('geometry_msgs/msg/PoseStamped',),
    'field': ('geometry_msgs/msg/Vector3Stamped',),
    'field_sd': ('geometry_msgs/msg/Vector3Stamped',),
}
# metadata.yaml custom data: contract name -> graph topic, as the recorder resolved them.
TOPIC_MAP_KEY = 'srcseek_ros.topics'


# -- topic names ------------------------------------------------------------------------------
# Keys of the graph contract and their relative topic names (srcseek_ros.nodes.topics).
CONTRACT_TOPICS: Dict[str, str] = {
    'odom': 'odom', 'measurement': 'measurement', 'truth': 'source/truth',
    'estimate': 'estimate', 'cmd_vel': 'cmd_vel', 'switch_point': 'guidance/switch_point',
    'direction': 'guidance/direction', 'lambda': 'guidance/lambda', 'state': 'guidance/state',
    'converged': 'guidance/converged', 'field': 'estimate/field',
    'field_sd': 'estimate/field_sd',
}
# Columns of RunSeries.field: the estimator's field parameters (estimate/field's x, y, z)
# and their standard deviations (estimate/field_sd, same slots, paired by stamp).
FIELD_PARAMS = ('amplitude', 'sigma', 'background')
FIELD_COLUMNS = ('t',) + FIELD_PARAMS + tuple(k + '_sd' for k in FIELD_PARAMS)


def normalize_namespace(ns: str) -> str:
    """``robot1/`` -> ``/robot1``; the root namespace is ``''``."""
    ns = ns.strip().strip('/')
    return '/' + ns if ns else ''


def join_topic(namespace: str, name: str) -> str:
    """Absolute topic name of ``name`` in ``namespace`` (absolute names are kept)."""
    if name.startswith('/'):
        return name
    return f'{normalize_namespace(namespace)}/{name.strip("/")}'


def recorded_topic_map(custom_data: Dict[str, str]) -> Dict[str, str]:
    """
    Contract key -> graph topic as the recorder resolved it (remaps applied); {} if absent.

    The recorder stores ``{relative contract name: resolved name}`` (``"odom":
    "/wheel/odometry"``) as JSON under :data:`TOPIC_MAP_KEY` in ``metadata.yaml``.
    """
    text = custom_data.get(TOPIC_MAP_KEY)
    if not text:
        return {}
    try:
        doc = json.loads(text)
    except ValueError:
        return {}
    if not isinstance(doc, dict):
        return {}
    by_name = {name: key for key, name in CONTRACT_TOPICS.items()}
    return {by_name[n]: str(t) for n, t in doc.items()
            if n in by_name and isinstance(t, str) and t.startswith('/')}


@dataclass(frozen=True)
class TopicNames:
    """
    Where the contract's topics are in a bag: a namespace and per-topic overrides.

    ``namespace=None`` uses the map the recorder wrote (remapped robot topics, see
    :func:`recorded_topic_map`) where the bag has one, else detects the namespace: the
    root namespace if the bag has ``/odom``, else the one namespace with an ``odom`` topic
    (several are an error: choose one).  An override is a name relative to the namespace,
    or absolute, and wins over the recorded map.
    """

    namespace: Optional[str] = None
    overrides: Tuple[Tuple[str, str], ...] = ()

    def __post_init__(self):
        """Refuse overrides of keys the contract does not have."""
        unknown = sorted(k for k, _ in self.overrides if k not in CONTRACT_TOPICS)
        if unknown:
            raise ValueError(f'unknown topic key(s) {unknown}; known: {sorted(CONTRACT_TOPICS)}')

    def relative(self, key: str) -> str:
        """Return the (possibly overridden) name of contract topic ``key``."""
        return dict(self.overrides).get(key, CONTRACT_TOPICS[key])

    def detect_namespace(self, topics: Dict[str, 'TopicInfo']) -> str:
        """Return the namespace to use for a bag with these topics."""
        if self.namespace is not None:
            return normalize_namespace(self.namespace)
        odom = self.relative('odom')
        if odom.startswith('/') or '/' + odom in topics:
            return ''
        suffix = '/' + odom
        found = sorted(t[:-len(suffix)] for t, info in topics.items()
                       if t.endswith(suffix) and info.type_name in _EXPECTED_TYPES['odom'])
        if len(found) > 1:
            raise BagReadError('several agents in this bag (' + ', '.join(found)
                               + '): choose one with --namespace')
        return found[0] if found else ''

    def resolve(self, topics: Dict[str, 'TopicInfo'],
                recorded: Optional[Dict[str, str]] = None) -> Dict[str, str]:
        """Absolute topic name of every contract key (``recorded``: the bag's own map)."""
        overridden = dict(self.overrides)
        if recorded and self.namespace is None:
            ns = ''
            if any(k in overridden for k in CONTRACT_TOPICS):
                ns = self.detect_namespace(topics)
            return {key: join_topic(ns, overridden[key]) if key in overridden
                    else recorded.get(key, join_topic(ns, CONTRACT_TOPICS[key]))
                    for key in CONTRACT_TOPICS}
        ns = self.detect_namespace(topics)
        return {key: join_topic(ns, self.relative(key)) for key in CONTRACT_TOPICS}


# -- the run's series ------------------------------------------------------------------------
@dataclass
class Series:
    """Named equal-length numpy columns; ``t`` is time in seconds."""

    columns: Dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        """Return one column."""
        return self.columns[key]

    def __len__(self) -> int:
        """Return the number of samples."""
        return len(self.columns['t'])

    @classmethod
    def of(cls, names: Sequence[str], rows: List[Sequence[float]]) -> 'Series':
        """Build from rows (an empty list gives empty columns)."""
        arr = np.asarray(rows, dtype=float).reshape(len(rows), len(names))
        return cls({n: arr[:, i].copy() for i, n in enumerate(names)})


@dataclass
class RunSeries:
    """What a recorded run contains, as plain series (times in seconds, bag clock)."""

    path: str
    topics: Dict[str, TopicInfo]
    names: Dict[str, str]
    odom: Series
    measurement: Series
    estimate: Series
    truth: Optional[Series]
    switch: Series
    direction: Series
    lam: np.ndarray
    cmd_vel: Series
    states: List[Tuple[float, str]]
    converged: np.ndarray
    missing: Dict[str, str]
    warnings: List[str]
    field: Optional[Series] = None

    @property
    def start_time(self) -> float:
        """Earliest time of odometry, measurement or estimate (the run's t = 0)."""
        firsts = [s['t'][0] for s in (self.odom, self.measurement, self.estimate) if len(s)]
        return float(min(firsts)) if firsts else 0.0


def _stamp(msg) -> float:
    s = msg.header.stamp
    return s.sec + s.nanosec * 1e-9


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z)


def _sorted(rows: List[Tuple]) -> List[Tuple]:
    return sorted(rows, key=lambda r: r[0])


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec


def field_series(field: List[object], field_sd: List[object]) -> Optional[Series]:
    """
    Return the field estimate over time (:data:`FIELD_COLUMNS`); None without it.

    Both topics are published with every estimate on its stamp, so each sd is paired with
    the estimate of the same stamp; one the bag lacks is NaN.
    """
    if not field:
        return None
    sd = {_stamp_ns(m): (m.vector.x, m.vector.y, m.vector.z) for m in field_sd}
    nan = (math.nan,) * len(FIELD_PARAMS)
    rows = [(_stamp(m), m.vector.x, m.vector.y, m.vector.z) + sd.get(_stamp_ns(m), nan)
            for m in field]
    return Series.of(FIELD_COLUMNS, _sorted(rows))


def read_run(path, names: Optional[TopicNames] = None, allow_truncated: bool = False,
             require: Sequence[str] = ('odom',)) -> RunSeries:
    """Read the graph contract's topics of a run; ``require`` lists the keys it must have."""
    names = names or TopicNames()
    bag = read_bag(path, allow_truncated=allow_truncated)
    resolved = names.resolve(bag.topics, recorded_topic_map(bag.custom_data))
    missing: Dict[str, str] = {}
    for key, topic in resolved.items():
        info = bag.topics.get(topic)
        if info is None or info.count == 0:
            missing[key] = f'{topic} not in the bag' if info is None else f'{topic} is empty'
        elif key in _EXPECTED_TYPES and info.type_name not in _EXPECTED_TYPES[key]:
            raise BagFormatError(f'{bag.path}: {topic} has type {info.type_name}, expected '
                                 + ' or '.join(_EXPECTED_TYPES[key]))
    absent = [k for k in require if k in missing]
    if absent:
        have = ', '.join(f'{t} ({i.type_name})' for t, i in sorted(bag.topics.items())) or 'none'
        raise MissingTopicError(
            f'{bag.path}: required topic(s) missing: '
            + '; '.join(missing[k] for k in absent)
            + f'. Topics in the bag: {have}. Use --namespace or --topic-NAME to point at them.')

    def rows(key: str, fn) -> List[Tuple]:
        if key in missing:
            return []
        return [fn(log_ns * 1e-9, m) for log_ns, m in bag.decoded(resolved[key])]

    odom = rows('odom', lambda lt, m: (_stamp(m), m.pose.pose.position.x,
                                       m.pose.pose.position.y, _yaw(m.pose.pose.orientation)))
    sensor = SENSOR_BY_TYPE.get(bag.topics[resolved['measurement']].type_name) \
        if 'measurement' not in missing else None

    def reading(lt, m):
        return (_stamp(m), getattr(m, sensor.value_field), getattr(m, sensor.variance_field))

    meas = rows('measurement', reading)
    est = rows('estimate', lambda lt, m: (_stamp(m), m.pose.pose.position.x,
                                          m.pose.pose.position.y, m.pose.covariance[0],
                                          m.pose.covariance[1], m.pose.covariance[7]))
    truth = rows('truth', lambda lt, m: (_stamp(m), m.point.x, m.point.y))
    switch = rows('switch_point', lambda lt, m: (_stamp(m), m.pose.position.x,
                                                 m.pose.position.y, _yaw(m.pose.orientation)))
    direction = rows('direction', lambda lt, m: (_stamp(m), m.vector.x, m.vector.y))
    lam = rows('lambda', lambda lt, m: (lt, m.data))

    def command(lt, m):
        # TwistStamped: on its stamp (the control tick), like every stamped series here.
        if hasattr(m, 'twist'):
            return (_stamp(m) or lt, m.twist.linear.x, m.twist.angular.z)
        return (lt, m.linear.x, m.angular.z)

    cmd = rows('cmd_vel', command)
    states = rows('state', lambda lt, m: (lt, str(m.data)))
    converged = rows('converged', lambda lt, m: _stamp(m))
    field = field_series(rows('field', lambda lt, m: m), rows('field_sd', lambda lt, m: m))
    return RunSeries(
        path=str(bag.path), topics=bag.topics, names=resolved,
        odom=Series.of(('t', 'x', 'y', 'yaw'), _sorted(odom)),
        measurement=Series.of(('t', 'z', 'variance'), _sorted(meas)),
        estimate=Series.of(('t', 'x', 'y', 'pxx', 'pxy', 'pyy'), _sorted(est)),
        truth=Series.of(('t', 'x', 'y'), _sorted(truth)) if truth else None,
        switch=Series.of(('t', 'x', 'y', 'yaw'), _sorted(switch)),
        direction=Series.of(('t', 'x', 'y'), _sorted(direction)),
        lam=np.array([v for _, v in lam], dtype=float),
        cmd_vel=Series.of(('t', 'v', 'omega'), cmd),
        states=[(float(t), s) for t, s in states],
        converged=np.sort(np.asarray(converged, dtype=float)),
        missing=missing, warnings=list(bag.warnings), field=field)
