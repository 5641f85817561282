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

Matching is two-sided: the reader's participant matches a writer when it learns of it, the
writer's when it learns of the reader, and the two can be tens of milliseconds apart on a
loaded host.  A writer sends a volatile sample only to the readers it has matched, so a
reader that reports its writer can still miss the writer's first samples (one loaded 20x
run lost the first 4 estimates from its bag that way).  So each report also gives, per
publisher, ``key`` = ``publisher:`` + its topic and ``value`` = how many subscriptions it is
matched with, and a topic whose publisher reports counts as matched only once that count
reaches the number of required readers of the topic (any reader counts: the writer side
tells how many, not which).
"""

from collections import Counter
from typing import Dict, Iterable, List, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from srcseek_ros.nodes import qos, topics

POLL_PERIOD = 0.1  # wall s between checks of a node's matched counts

Pair = Tuple[str, str]  # (topic relative to the namespace, subscribing node's name)

PUBLISHER_KEY = 'publisher:'  # report key prefix of a publisher's matched-reader count
# Every node's own ROS-internal publishers: not part of the graph's readiness.
INTERNAL_TOPICS = ('/rosout', '/parameter_events')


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
    """
    Count matched endpoints of the node's subscriptions and publishers.

    Keys: a subscription's topic relative to the namespace (value: matched publishers);
    ``publisher:`` + a publisher's topic (value: matched subscriptions).
    """
    ns = node.get_namespace()
    out: Dict[str, int] = {}
    for sub in node.subscriptions:
        key = relative_topic(sub.topic_name, ns)
        out[key] = max(out.get(key, 0), sub.get_publisher_count())
    for pub in node.publishers:
        if pub.topic_name in INTERNAL_TOPICS:
            continue
        key = PUBLISHER_KEY + relative_topic(pub.topic_name, ns)
        out[key] = max(out.get(key, 0), pub.get_subscription_count())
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
        """
        Describe what the required pairs still miss, e.g. ``odom -> field``.

        Reader side: each pair's subscriber has a matched publisher.  Writer side: every
        reported publisher of a required topic is matched with at least as many
        subscriptions as the topic has required readers.
        """
        out = []
        for topic, node in pairs:
            reported = self.counts.get(node)
            if reported is None:
                out.append(f'{topic} -> {node} (no report from {node})')
            elif reported.get(topic, 0) < 1:
                out.append(f'{topic} -> {node}')
        for topic, readers in Counter(topic for topic, _ in pairs).items():
            key = PUBLISHER_KEY + topic
            for node, reported in sorted(self.counts.items()):
                if key in reported and reported[key] < readers:
                    out.append(f'{topic} from {node} (its publisher matched {reported[key]} '
                               f'of {readers} readers)')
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
