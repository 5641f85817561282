"""
Recover a bag whose recorder was killed: rewrite its complete part as a finished bag.

A recorder stopped by SIGKILL, an OOM kill or a power cut leaves an MCAP file without
its summary and footer.  ``analyze --allow-truncated`` and the ``mcap`` stream reader read
such a file up to the cut, but indexed readers (``rosbags``, ``ros2 bag info``) refuse it.
:func:`recover_bag` copies every complete message - with its log and publish times and
sequence number - and every topic, with its type definition, type hash and offered QoS,
into a new bag directory that is finished properly, as ``mcap recover`` does for bare
files.  The source is never modified.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Union

import yaml

from srcseek_ros.analysis.bagread import bag_files, read_bag
from srcseek_ros.bag.writer import BagError, BagWriter, DEFAULT_CHUNK_SIZE, OfferedQos

RECOVERED_FROM = 'recovered_from'


class NothingToRecoverError(BagError):
    """The bag is complete already: it has its MCAP summary and footer."""


@dataclass
class RecoveryReport:
    """What a recovery copied, and how that compares to the source's ``metadata.yaml``."""

    source: Path
    output: Path
    counts: Dict[str, int]
    listed: Optional[Dict[str, int]] = None
    warnings: List[str] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        """Messages copied into the recovered bag."""
        return sum(self.counts.values())

    @property
    def missing(self) -> Dict[str, int]:
        """Per topic, messages ``metadata.yaml`` lists that the file does not hold."""
        return {t: n - self.counts.get(t, 0) for t, n in (self.listed or {}).items()
                if n > self.counts.get(t, 0)}


def default_output(source: Union[str, Path]) -> Path:
    """``BAG_recovered`` beside the bag (``run.mcap`` -> ``run_recovered``)."""
    p = Path(str(source).rstrip('/'))
    stem = p.stem if p.suffix == '.mcap' else p.name
    return p.parent / f'{stem}_recovered'


def _listed_counts(meta: Optional[dict]) -> Optional[Dict[str, int]]:
    """Per-topic message counts from a parsed ``metadata.yaml`` (None if it has none)."""
    entries = (meta or {}).get('topics_with_message_count')
    if not isinstance(entries, list):
        return None
    out: Dict[str, int] = {}
    for e in entries:
        tm = e.get('topic_metadata') if isinstance(e, dict) else None
        if isinstance(tm, dict) and tm.get('name') and isinstance(e.get('message_count'), int):
            out[str(tm['name'])] = e['message_count']
    return out


def _custom_data(meta: Optional[dict]) -> Dict[str, str]:
    data = (meta or {}).get('custom_data')
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def recover_bag(source: Union[str, Path], output: Union[str, Path, None] = None, *,
                force: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoveryReport:
    """
    Write the complete part of ``source`` (bag directory or bare ``.mcap``) to ``output``.

    Raises :class:`NothingToRecoverError` for a complete bag unless ``force`` (then it is
    copied all the same), :class:`srcseek_ros.analysis.bagread.BagReadError` subclasses for
    an unreadable source (``EmptyBagError`` when not one message is complete) and
    :class:`BagError` subclasses for an output that cannot be written (an existing one
    is refused, never overwritten).
    """
    root, _, meta = bag_files(source)
    out = Path(output) if output is not None else default_output(root)
    if out.exists():
        raise BagError(f'output {str(out)!r} already exists; choose a new directory')
    bag = read_bag(root, allow_truncated=True)
    if not bag.truncated and not force:
        raise NothingToRecoverError(f'{root} is complete (it has its MCAP summary and '
                                    'footer); nothing to recover')
    warnings: List[str] = []  # the source's truncation is what is being repaired
    custom = _custom_data(meta)
    custom[RECOVERED_FROM] = str(root.resolve())
    with BagWriter(out, chunk_size=chunk_size, custom_data=custom) as writer:
        for info in bag.topics.values():
            if info.encoding != 'cdr' or not info.type_name:
                why = (f'encoding {info.encoding!r} is not cdr' if info.type_name
                       else 'no schema')
                warnings.append(f'{info.name}: {why}; topic left out')
                continue
            writer.add_topic(info.name, info.type_name,
                             [OfferedQos.from_dict(q) for q in info.qos],
                             type_description_hash=info.type_hash or None,
                             definition=info.definition or None)
        for m in bag.messages:
            if writer.has_topic(m.topic):
                writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns or None,
                             m.sequence)
        counts = dict(writer.counts)
    report = RecoveryReport(root, writer.path, counts, _listed_counts(meta), warnings)
    for topic, n in sorted(report.missing.items()):
        report.warnings.append(f'{topic}: metadata.yaml lists {n} more message(s) than the '
                               'file holds complete')
    return report


def dump_report(report: RecoveryReport) -> str:
    """Return the report as YAML text (what the command line prints)."""
    return yaml.safe_dump({
        'source': str(report.source), 'output': str(report.output),
        'messages': report.message_count, 'topics': dict(sorted(report.counts.items())),
        'warnings': report.warnings}, sort_keys=False)
