"""
``replay``: publish a recorded bag back onto its topics, driving ``/clock`` from the bag.

    python -m srcseek_ros replay BAG [--rate X] [--topics T ...] [--namespace NS]
        [--clock-hz HZ] [--wait-for-subscriber TOPIC ...] [--ros-args ...]

What ``ros2 bag play --clock`` does, without rosbag2: every recorded message is published
unchanged (its serialized CDR bytes, through the publisher's raw path) at its recorded log
time, the gaps scaled by ``1 / --rate``, and ``/clock`` is published ``--clock-hz`` times
per wall second with the playback position on the bag's clock, so ``use_sim_time`` nodes
(a fresh ``estimator``, say) run on the recorded timeline.  A recorded ``/clock`` is not
replayed (the player is the clock).  Each publisher's QoS follows the recording's offered
profiles where the bag has them (best effort if any publisher was, transient_local only if
all were), else reliable/volatile, depth 10.

``--topics`` names are relative to ``--namespace`` (or absolute); without ``--topics``,
every recorded topic under the namespace is played.  A bag that records which graph topic
each contract name stood for (a ``robot`` run with remaps, see the recorder) resolves
contract names through that map: ``--topics odom measurement`` plays ``/wheel/odometry``
and ``/gas_sensor/reading``; ``--contract-names`` publishes them under the contract
names instead (``odom``, ``measurement``), so a fresh estimator needs no remaps.
``--wait-for-subscriber TOPIC`` holds playback until that topic has a subscriber (at
most ``--wait-timeout`` s), so nothing is published before the receiving nodes are up.
``--ros-args`` are passed to rclpy (remaps, ``-r __node:=...``).  Exit status: 0 done,
1 the bag cannot be read, 2 bad arguments, 3 a subscriber did not appear in time, 130 interrupted.
"""

import argparse
from dataclasses import dataclass
import importlib
import signal
import sys
import time
from typing import Dict, List, Optional, Sequence

import rclpy
import rclpy.duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from srcseek_ros.analysis.bagread import (Bag, BagReadError, CONTRACT_TOPICS, join_topic,
                                          normalize_namespace, read_bag, recorded_topic_map,
                                          TopicInfo)

CLOCK_TOPIC = '/clock'
DEFAULT_DEPTH = 10


class ReplayError(Exception):
    """Playback cannot be set up (bad topic selection, unknown message type)."""


def _policy(value) -> str:
    """Return a QoS policy value of metadata (a rosbag2 string or a legacy integer) as a string."""
    legacy = {'reliability': {1: 'reliable', 2: 'best_effort'},
              'durability': {1: 'transient_local', 2: 'volatile'}}
    if isinstance(value, int):
        for table in legacy.values():
            if value in table:
                return table[value]
    return str(value).lower()


def qos_for(info: TopicInfo) -> QoSProfile:
    """Choose publisher QoS from the recording's offered profiles (as rosbag2 play does)."""
    profiles = info.qos
    if not profiles:
        return QoSProfile(depth=DEFAULT_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    rel = [_policy(p.get('reliability', 'reliable')) for p in profiles]
    dur = [_policy(p.get('durability', 'volatile')) for p in profiles]
    depth = max([int(p.get('depth') or 0) for p in profiles] + [0]) or DEFAULT_DEPTH
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if 'best_effort' in rel
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if all(d == 'transient_local' for d in dur)
        else DurabilityPolicy.VOLATILE)


def message_class(type_name: str):
    """Return the Python class of ``pkg/msg/Type`` (the package must be installed)."""
    parts = type_name.split('/')
    if len(parts) != 3:
        raise ReplayError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError):
        raise ReplayError(f'message type {type_name} is not installed here') from None


def recorded_names(bag: Bag) -> Dict[str, str]:
    """Contract name (``odom``) -> recorded topic, from the bag's map (remapped names only)."""
    out = {}
    for key, topic in recorded_topic_map(bag.custom_data).items():
        name = CONTRACT_TOPICS[key]
        if topic in bag.topics:
            out[name] = topic
    return out


def resolve_name(bag: Bag, namespace: Optional[str], name: str) -> str:
    """Resolve a command-line topic name, through the bag's map if it names a contract topic."""
    mapped = recorded_names(bag)
    if namespace is None and name in mapped:
        return mapped[name]
    return join_topic(normalize_namespace(namespace or ''), name)


def select_topics(bag: Bag, namespace: Optional[str], topics: Sequence[str]) -> List[str]:
    """Return the recorded topics to play: ``topics`` in ``namespace``, or all under it."""
    ns = normalize_namespace(namespace or '')
    if topics:
        wanted = [resolve_name(bag, namespace, t) for t in topics]
        missing = [t for t in wanted if t not in bag.topics]
        if missing:
            raise ReplayError('not in the bag: ' + ', '.join(missing) + '; it has '
                              + ', '.join(sorted(bag.topics)))
        return [t for t in wanted if t != CLOCK_TOPIC]
    chosen = [t for t in sorted(bag.topics)
              if t != CLOCK_TOPIC and (not ns or t.startswith(ns + '/'))]
    if not chosen:
        raise ReplayError(f'no recorded topic under namespace {ns!r}')
    return chosen


@dataclass
class Playback:
    """What was published."""

    messages: int = 0
    clock_ticks: int = 0
    bag_seconds: float = 0.0


class ReplayNode(Node):
    """Publishes a bag's messages at recorded timing and the bag's time on ``/clock``."""

    def __init__(self, bag: Bag, topics: Sequence[str], clock: bool,
                 rename: Optional[Dict[str, str]] = None):
        """One raw publisher per topic (recorded QoS, under ``rename`` if given), and /clock."""
        super().__init__('replay')
        self._bag = bag
        self._pubs: Dict[str, object] = {}
        rename = rename or {}
        for name in topics:
            info = bag.topics[name]
            self._pubs[name] = self.create_publisher(message_class(info.type_name),
                                                     rename.get(name, name), qos_for(info))
        self._clock = self.create_publisher(
            Clock, CLOCK_TOPIC, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)) \
            if clock else None

    def wait_for_subscribers(self, topics: Sequence[str], timeout: float) -> List[str]:
        """Wait until each topic has a subscriber; returns those still without one."""
        deadline = time.monotonic() + timeout
        while True:
            absent = [t for t in topics if self.count_subscribers(t) == 0]
            if not absent or time.monotonic() >= deadline:
                return absent
            time.sleep(0.05)

    def _tick(self, ns: int) -> None:
        if self._clock is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            self._clock.publish(msg)

    def play(self, rate: float, clock_hz: float) -> Playback:
        """Publish everything at recorded timing scaled by ``rate``; blocks until done."""
        msgs = [m for m in self._bag.messages if m.topic in self._pubs]
        out = Playback()
        if not msgs:
            return out
        start = msgs[0].log_time_ns
        wall0 = time.monotonic()
        step = int(rate / clock_hz * 1e9) if self._clock is not None and clock_hz > 0 else 0
        next_tick = start

        def sleep_until(bag_ns: int) -> None:
            delay = wall0 + (bag_ns - start) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)

        for m in msgs:
            while step and next_tick <= m.log_time_ns:
                sleep_until(next_tick)
                self._tick(next_tick)
                out.clock_ticks += 1
                next_tick += step
            sleep_until(m.log_time_ns)
            self._pubs[m.topic].publish(m.data)
            out.messages += 1
        self._tick(msgs[-1].log_time_ns)
        out.bag_seconds = (msgs[-1].log_time_ns - start) * 1e-9
        return out

    def linger(self, timeout: float) -> None:
        """
        Give reliable subscribers up to ``timeout`` s to acknowledge what was sent.

        A best-effort subscriber acknowledges nothing and may miss the last messages; a
        rerun that must see every message subscribes reliable (README, replaying).
        """
        deadline = time.monotonic() + timeout
        for pub in self._pubs.values():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=left))


def build_parser() -> argparse.ArgumentParser:
    """Build the command line."""
    ap = argparse.ArgumentParser(prog='srcseek_ros replay', description=__doc__.splitlines()[0])
    ap.add_argument('bag', help='bag directory or .mcap file')
    ap.add_argument('--rate', type=float, default=1.0, help='playback speed (default 1.0)')
    ap.add_argument('--topics', nargs='+', default=[], metavar='TOPIC',
                    help='topics to play (relative to --namespace, or absolute)')
    ap.add_argument('--namespace', help='play only the topics under this namespace')
    ap.add_argument('--clock-hz', type=float, default=100.0,
                    help='/clock messages per wall second (default 100; 0 = no /clock)')
    ap.add_argument('--wait-for-subscriber', action='append', default=[], metavar='TOPIC',
                    help='hold playback until TOPIC has a subscriber (repeatable)')
    ap.add_argument('--wait-timeout', type=float, default=30.0,
                    help='longest wait for subscribers, s (default 30)')
    ap.add_argument('--allow-truncated', action='store_true',
                    help='play the complete part of a truncated bag')
    ap.add_argument('--contract-names', action='store_true',
                    help='publish remapped robot topics under their contract names '
                    '(odom, measurement, ...), as the bag records them')
    return ap


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``replay``."""
    full = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(['replay'] + full)[1:])
    if not (args.rate > 0.0 and args.rate < 1e6) or args.clock_hz < 0.0:
        print('error: --rate must be > 0 and --clock-hz >= 0', file=sys.stderr)
        return 2
    try:
        bag = read_bag(args.bag, allow_truncated=args.allow_truncated)
        topics = select_topics(bag, args.namespace, args.topics)
        for name in topics:
            message_class(bag.topics[name].type_name)
    except BagReadError as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    except ReplayError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    for w in bag.warnings:
        print(f'warning: {w}', file=sys.stderr)
    rclpy.init(args=['replay'] + full, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    node = None
    try:
        rename = {t: n for n, t in recorded_names(bag).items()} if args.contract_names else {}
        node = ReplayNode(bag, topics, args.clock_hz > 0, rename)
        wait = [node.resolve_topic_name(n) if args.contract_names and n in recorded_names(bag)
                else resolve_name(bag, args.namespace, n) for n in args.wait_for_subscriber]
        absent = node.wait_for_subscribers(wait, args.wait_timeout)
        if absent:
            print(f'error: no subscriber on {", ".join(absent)} within {args.wait_timeout} s',
                  file=sys.stderr)
            return 3
        print(f'replaying {len(topics)} topic(s) from {bag.path} at {args.rate}x',
              flush=True)
        done = node.play(args.rate, args.clock_hz)
        node.linger(2.0)
        print(f'replayed {done.messages} messages over {done.bag_seconds:.1f} s of bag time, '
              f'{done.clock_ticks} /clock ticks', flush=True)
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
