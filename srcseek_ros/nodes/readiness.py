"""
Start-up readiness: simulated time starts only once every endpoint pair is matched.

Discovery of a node is not enough: a subscription receives a publisher's messages only
once DDS has matched the two endpoints, and on a busy host that can come seconds after
both exist.  So every node of the graph reports, latched on ``graph/matched``
(``diagnostic_msgs/DiagnosticStatus``: ``name`` = the node's name, one ``KeyValue`` per
subscription: ``key`` = its topic relative to the node's namespace, ``value`` = how many
publishers it is matched with), whenever one of those counts changes
(:class:`MatchReport`).  The plant (``plant.wait_for_matched``) keeps simulated time at 0
until every required pair ``topic>node`` has a count of at least one
(:class:`MatchTable`), and names the pairs it is still waiting for; so does the ``sim``
bring-up when time never starts.
"""

from typing import Dict, Iterable, List, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from srcseek_ros.nodes import qos, topics

POLL_PERIOD = 0.1  # wall s between checks of a node's matched counts

Pair = Tuple[str, str]  # (topic relative to the namespace, subscribing node's name)


class ReadinessError(ValueError):
    """A required-pairs list that cannot be read."""


def parse_pairs(text: str) -> List[Pair]:
    """``'measurement>estimator, odom>field'`` -> ``[('measurement', 'estimator'), ...]``."""
    pairs = []
    for item in text.split(','):
        item = item.strip()
        if not item:
            continue
        topic, sep, node = (part.strip() for part in item.partition('>'))
        if not sep or not topic or not node:
            raise ReadinessError(f'{item!r} is not TOPIC>NODE (e.g. measurement>estimator)')
        pairs.append((topic.strip('/') if not topic.startswith('/') else topic, node))
    return pairs


def format_pairs(pairs: Iterable[Pair]) -> str:
    """Write pairs as :func:`parse_pairs` reads them."""
    return ','.join(f'{topic}>{node}' for topic, node in pairs)


def relative_topic(name: str, namespace: str) -> str:
    """``/a1/odom`` in ``/a1`` -> ``odom``; a name outside the namespace stays absolute."""
    prefix = namespace.rstrip('/') + '/'
    return name[len(prefix):] if name.startswith(prefix) else name


def matched_counts(node: Node) -> Dict[str, int]:
    """Count matched publishers per subscription (key: topic relative to the namespace)."""
    ns = node.get_namespace()
    out: Dict[str, int] = {}
    for sub in node.subscriptions:
        key = relative_topic(sub.topic_name, ns)
        out[key] = max(out.get(key, 0), sub.get_publisher_count())
    return out


class MatchTable:
    """The latest matched-publisher counts each node reported, and what is still missing."""

    def __init__(self):
        """Start with no reports."""
        self.counts: Dict[str, Dict[str, int]] = {}

    def update(self, node: str, counts: Dict[str, int]) -> None:
        """Record ``node``'s current counts (a report replaces the previous one)."""
        self.counts[node] = dict(counts)

    def on_status(self, msg: DiagnosticStatus) -> None:
        """Take in one ``graph/matched`` report (unparseable values count as 0)."""
        counts = {}
        for kv in msg.values:
            try:
                counts[kv.key] = int(kv.value)
            except ValueError:
                counts[kv.key] = 0
        self.update(msg.name, counts)

    def unmatched(self, pairs: Sequence[Pair]) -> List[str]:
        """Describe every required pair without a matched publisher, e.g. ``odom -> field``."""
        out = []
        for topic, node in pairs:
            reported = self.counts.get(node)
            if reported is None:
                out.append(f'{topic} -> {node} (no report from {node})')
            elif reported.get(topic, 0) < 1:
                out.append(f'{topic} -> {node}')
        return out


class MatchReport:
    """Publishes a node's matched-publisher counts on ``graph/matched`` when they change."""

    def __init__(self, node: Node):
        """Report every subscription the node has (as it is now), polled on the wall clock."""
        self._node = node
        self._last: Dict[str, int] = {}
        self._pub = node.create_publisher(DiagnosticStatus, topics.MATCHED, qos.MATCHED)
        self._timer = node.create_timer(POLL_PERIOD, self.poll,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._sent = False

    def poll(self) -> None:
        """Publish the counts if they changed since the last report (or none was sent)."""
        counts = matched_counts(self._node)
        if self._sent and counts == self._last:
            return
        self._last = counts
        self._sent = True
        self._pub.publish(DiagnosticStatus(
            level=DiagnosticStatus.OK, name=self._node.get_name(), hardware_id='srcseek_ros',
            message='matched publishers per subscription',
            values=[KeyValue(key=k, value=str(v)) for k, v in sorted(counts.items())]))
