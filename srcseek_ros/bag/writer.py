"""
A rosbag2-style bag directory writer on the ``mcap`` library (no rclpy needed).

Layout and contents follow rosbag2 Jazzy: ``<out>/metadata.yaml`` (version 9) and
``<out>/<name>_0.mcap`` with profile ``ros2``, ``ros2msg`` schemas holding the complete
definition text, ``cdr`` channels carrying ``offered_qos_profiles`` and ``topic_type_hash``
metadata, so ``rosbags``, ``mcap_ros2``, Foxglove and ``ros2 bag`` all read it.

Crash safety: messages are grouped in chunks of about ``chunk_size`` bytes; each completed
chunk is handed to the operating system at once and ``metadata.yaml`` is then rewritten
(atomically) with the counts of everything in the file so far.  A recorder killed with
SIGKILL thus leaves a directory that readers open, missing at most the chunk in progress.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import threading
from typing import Dict, List, Mapping, Optional, Sequence, Union

from mcap.exceptions import UnsupportedCompressionError
from mcap.writer import CompressionType, IndexType, LIBRARY_IDENTIFIER, Writer
import yaml

from srcseek_ros.bag.msgdefs import (DefinitionNotFoundError, ENCODING, full_definition,
                                     normalize_type_name, type_hash)

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
PROFILE = 'ros2'
LIBRARY = f'srcseek_ros; {LIBRARY_IDENTIFIER}'
DEFAULT_CHUNK_SIZE = 768 * 1024  # rosbag2's MCAP default
COMPRESSIONS = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
                'zstd': CompressionType.ZSTD}
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
# rmw's "infinite" duration as rosbag2 writes it in metadata.yaml.
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
# Message record header inside a chunk: opcode, length, channel, sequence, two stamps.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8


class BagError(Exception):
    """A bag cannot be created or written."""


class BagExistsError(BagError, FileExistsError):
    """The output directory already exists (a bag is never overwritten or appended to)."""


class BagPathError(BagError):
    """The output path is outside the allowed root, or its parent cannot be written."""


class UnknownTypeError(BagError, LookupError):
    """A topic's message type has no definition in the ament index."""


class BagClosedError(BagError):
    """The bag was closed; nothing more can be written."""


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's QoS as rosbag2 stores it (durations in ns; ``None`` = infinite)."""

    reliability: str = 'reliable'        # reliable | best_effort | system_default | unknown
    durability: str = 'volatile'         # volatile | transient_local | ...
    history: str = 'keep_last'           # keep_last | keep_all | unknown | ...
    depth: int = 0
    deadline_ns: Optional[int] = None
    lifespan_ns: Optional[int] = None
    liveliness: str = 'automatic'        # automatic | manual_by_topic | unknown | ...
    liveliness_lease_duration_ns: Optional[int] = None
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> Dict[str, object]:
        """Return the profile in metadata.yaml version 9 form."""
        return {
            'history': self.history, 'depth': int(self.depth),
            'reliability': self.reliability, 'durability': self.durability,
            'deadline': _duration(self.deadline_ns), 'lifespan': _duration(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': _duration(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> 'OfferedQos':
        """Read a profile in metadata.yaml form (the inverse of :meth:`as_dict`)."""
        default = cls()

        def text(key: str) -> str:
            value = d.get(key, getattr(default, key))
            return str(value).lower() if value is not None else getattr(default, key)

        depth = d.get('depth', 0)
        return cls(reliability=text('reliability'), durability=text('durability'),
                   history=text('history'),
                   depth=int(depth) if isinstance(depth, (int, float)) else 0,
                   deadline_ns=_duration_ns(d.get('deadline')),
                   lifespan_ns=_duration_ns(d.get('lifespan')),
                   liveliness=text('liveliness'),
                   liveliness_lease_duration_ns=_duration_ns(
                       d.get('liveliness_lease_duration')),
                   avoid_ros_namespace_conventions=bool(
                       d.get('avoid_ros_namespace_conventions', False)))


def _duration(ns: Optional[int]) -> Dict[str, int]:
    if ns is None or ns >= 2 ** 63 - 1 or ns < 0:
        return dict(_INFINITE)
    return {'sec': int(ns // 1_000_000_000), 'nsec': int(ns % 1_000_000_000)}


def _duration_ns(value) -> Optional[int]:
    """``{sec, nsec}`` -> ns; infinite, absent or malformed -> None."""
    if not isinstance(value, Mapping):
        return None
    try:
        sec, nsec = int(value.get('sec', 0)), int(value.get('nsec', 0))
    except (TypeError, ValueError):
        return None
    if {'sec': sec, 'nsec': nsec} == _INFINITE or sec < 0 or nsec < 0:
        return None
    return sec * 1_000_000_000 + nsec


def qos_yaml(profiles: Sequence[OfferedQos]) -> str:
    """Return offered QoS profiles as the YAML text stored in MCAP channel metadata."""
    if not profiles:
        return ''
    return yaml.safe_dump([p.as_dict() for p in profiles], sort_keys=False).strip()


@dataclass
class _Topic:
    name: str
    type_name: str
    serialization_format: str
    offered_qos: List[OfferedQos]
    type_hash: str
    channel_id: int
    count: int = 0


def resolve_output(path: Union[str, os.PathLike], root: Union[str, os.PathLike, None] = None
                   ) -> Path:
    """
    Return the absolute bag directory for ``path`` (relative paths: inside ``root``).

    Raises :class:`BagPathError` if ``root`` is given and the path escapes it (``..``,
    symlinks), and :class:`BagExistsError` if it exists already.
    """
    text = os.fspath(path)
    if not text or not text.strip():
        raise BagPathError('bag output path is empty')
    out = Path(text).expanduser()
    if root is not None and os.fspath(root):
        base = Path(root).expanduser().resolve()
        out = (base / out).resolve() if not out.is_absolute() else out.resolve()
        if out != base and base not in out.parents:
            raise BagPathError(f'bag output {text!r} is outside the output root {str(base)!r}')
        if out == base:
            raise BagPathError(f'bag output {text!r} is the output root itself')
    else:
        out = Path(os.path.abspath(out))
    if out.exists() or out.is_symlink():
        raise BagExistsError(f'bag output {str(out)!r} already exists; choose a new directory')
    return out


class BagWriter:
    """
    Writes one rosbag2 bag directory (MCAP storage); use as a context manager.

    ``chunk_size`` bounds what a crash can lose; ``flush()`` commits the chunk in progress
    early (call it periodically for slow topics).  Not for use from several threads at once
    without care: every public method takes the writer's lock.
    """

    def __init__(self, path: Union[str, os.PathLike], *,
                 root: Union[str, os.PathLike, None] = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = 'none',
                 custom_data: Optional[Mapping[str, str]] = None):
        """Create the bag directory and its .mcap; refuse an existing or escaping path."""
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise BagError(f'chunk_size must be a positive number of bytes, not {chunk_size!r}')
        if compression not in COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not one of {sorted(COMPRESSIONS)}')
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.path = resolve_output(path, root)
        self.chunk_size = chunk_size
        self._lock = threading.RLock()
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_messages = 0
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None
        self._committed: Optional[dict] = None
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise BagPathError(f'cannot create bag directory {str(self.path)!r}: parent '
                               f'{str(self.path.parent)!r}: {e.strerror or e}') from None
        try:
            self.path.mkdir()
        except FileExistsError:
            raise BagExistsError(f'bag output {str(self.path)!r} already exists; '
                                 'choose a new directory') from None
        except OSError as e:
            raise BagPathError(f'cannot create bag directory {str(self.path)!r}: '
                               f'{e.strerror or e}') from None
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        try:
            self._stream = open(self.mcap_path, 'xb')
        except OSError as e:
            raise BagPathError(f'cannot create {str(self.mcap_path)!r}: {e.strerror or e}'
                               ) from None
        try:
            # Chunks are cut by this class (see write), never by the library on its own.
            self._mcap = Writer(self._stream, chunk_size=2 ** 62,
                                compression=COMPRESSIONS[compression],
                                index_types=IndexType.ALL, use_chunking=True)
        except UnsupportedCompressionError as e:
            self._stream.close()
            raise BagError(f'compression {compression!r} is not available: {e}') from None
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._stream.flush()
        self._snapshot()
        self._write_metadata(self._committed)

    # -- topics and messages -------------------------------------------------------------

    def add_topic(self, name: str, type_name: str,
                  offered_qos: Sequence[OfferedQos] = (),
                  serialization_format: str = 'cdr',
                  type_description_hash: Optional[str] = None,
                  definition: Optional[str] = None) -> None:
        """
        Register a topic; its definition is looked up now (UnknownTypeError if none).

        ``definition`` (the complete ``ros2msg`` text, as an MCAP schema holds it) is used
        as given instead, for copying a bag whose types this machine does not have.
        """
        with self._lock:
            self._check_open()
            if not isinstance(name, str) or not name.startswith('/') or len(name) < 2:
                raise BagError(f'topic name must be absolute (resolved), not {name!r}')
            if serialization_format != 'cdr':
                raise BagError(f'topic {name}: serialization format {serialization_format!r} '
                               'is not supported (only cdr)')
            try:
                canonical = normalize_type_name(type_name)
                if definition is None:
                    definition = full_definition(canonical)
            except DefinitionNotFoundError as e:
                raise UnknownTypeError(f'topic {name}: {e}') from None
            if name in self._topics:
                known = self._topics[name]
                if known.type_name != canonical:
                    raise BagError(f'topic {name} is already in the bag as {known.type_name}, '
                                   f'not {canonical}')
                return
            schema_id = self._schemas.get(canonical)
            if schema_id is None:
                schema_id = self._mcap.register_schema(canonical, ENCODING,
                                                       definition.encode('utf-8'))
                self._schemas[canonical] = schema_id
                self._pending_bytes += len(definition) + 32
            digest = type_description_hash or type_hash(canonical)
            qos = list(offered_qos)
            channel_id = self._mcap.register_channel(
                name, 'cdr', schema_id,
                {'offered_qos_profiles': qos_yaml(qos), 'topic_type_hash': digest})
            self._topics[name] = _Topic(name, canonical, 'cdr', qos, digest, channel_id)

    def has_topic(self, name: str) -> bool:
        """Whether ``name`` was added."""
        with self._lock:
            return name in self._topics

    def write(self, topic: str, data: Union[bytes, bytearray, memoryview], log_time_ns: int,
              publish_time_ns: Optional[int] = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message; times are ns in the recorder's clock."""
        with self._lock:
            self._check_open()
            entry = self._topic(topic)
            if not isinstance(data, (bytes, bytearray, memoryview)):
                raise BagError(f'topic {topic}: message data must be bytes, '
                               f'not {type(data).__name__}')
            if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int) or \
                    not 0 <= log_time_ns < 2 ** 64:
                raise BagError(f'topic {topic}: log time {log_time_ns!r} is not an unsigned '
                               '64-bit count of nanoseconds')
            publish = log_time_ns if publish_time_ns is None else publish_time_ns
            if not 0 <= publish < 2 ** 64:
                publish = log_time_ns
            payload = bytes(data)
            self._mcap.add_message(entry.channel_id, log_time=log_time_ns, data=payload,
                                   publish_time=publish, sequence=sequence & 0xFFFFFFFF)
            entry.count += 1
            self._start_ns = log_time_ns if self._start_ns is None else min(
                self._start_ns, log_time_ns)
            self._end_ns = log_time_ns if self._end_ns is None else max(
                self._end_ns, log_time_ns)
            self._pending_messages += 1
            self._pending_bytes += len(payload) + _MESSAGE_OVERHEAD
            if self._pending_bytes >= self.chunk_size:
                self._commit()

    def flush(self) -> None:
        """Commit the chunk in progress (if it holds messages) and refresh metadata.yaml."""
        with self._lock:
            if not self._closed and self._pending_messages:
                self._commit()

    def close(self) -> None:
        """Finish the MCAP file (summary and indexes) and write the final metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._mcap.finish()
            finally:
                self._stream.close()
            self._pending_messages = 0
            self._pending_bytes = 0
            self._snapshot()
            self._write_metadata(self._committed)

    # -- state -----------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def counts(self) -> Dict[str, int]:
        """Messages written per topic (including those in the chunk in progress)."""
        with self._lock:
            return {t.name: t.count for t in self._topics.values()}

    @property
    def committed_counts(self) -> Dict[str, int]:
        """Messages per topic that are in the file (what metadata.yaml says)."""
        with self._lock:
            return {t['topic_metadata']['name']: t['message_count']
                    for t in self._committed['topics_with_message_count']}

    @property
    def message_count(self) -> int:
        """All messages written."""
        return sum(self.counts.values())

    def __enter__(self) -> 'BagWriter':
        """Use the open bag as a context; it is closed on exit."""
        return self

    def __exit__(self, *exc) -> None:
        """Close the bag, also when the block raised."""
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise BagClosedError(f'bag {str(self.path)!r} is closed')

    def _topic(self, name: str) -> _Topic:
        try:
            return self._topics[name]
        except KeyError:
            raise BagError(f'topic {name!r} was not added to the bag') from None

    def _commit(self) -> None:
        self._mcap.flush()  # writes the chunk and its message indexes, flushes the stream
        self._pending_messages = 0
        self._pending_bytes = 0
        self._snapshot()
        self._write_metadata(self._committed)

    def _snapshot(self) -> None:
        start = self._start_ns or 0
        duration = (self._end_ns - self._start_ns) if self._start_ns is not None else 0
        total = sum(t.count for t in self._topics.values())
        self._committed = {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': t.name, 'type': t.type_name,
                    'serialization_format': t.serialization_format,
                    'offered_qos_profiles': [q.as_dict() for q in t.offered_qos],
                    'type_description_hash': t.type_hash},
                 'message_count': t.count}
                for t in self._topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_path.name],
            'files': [{'path': self.mcap_path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': total}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def _write_metadata(self, info: dict) -> None:
        # libyaml's emitter where PyYAML has it: the same text at a fifth of the CPU (the
        # file is rewritten on every commit, i.e. every flush period, while recording).
        text = yaml.dump({'rosbag2_bagfile_information': info}, Dumper=_DUMPER,
                         sort_keys=False, default_flow_style=False)
        tmp = self.path / f'.{METADATA_FILE}.tmp'
        try:
            with open(tmp, 'w', encoding='utf-8') as f:
                f.write(text)
            os.replace(tmp, self.path / METADATA_FILE)
        except OSError as e:
            raise BagError(f'cannot write {str(self.path / METADATA_FILE)!r}: '
                           f'{e.strerror or e}') from None
