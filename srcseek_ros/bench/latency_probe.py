"""
A probe subscriber for part 3c: receipt times of measurement, estimate, cmd_vel, odom, /clock.

    python -m srcseek_ros.bench.latency_probe --out probe.json [--namespace NS]

Every callback logs ``time.monotonic_ns()`` at entry, the header stamp (or the sim time of
``/clock``), the DDS source timestamp of the sample (the publisher's publish time) and its
reception timestamp at the probe (both system clock; 0 where the middleware gives none).
On SIGINT or SIGTERM it writes the log as JSON (:mod:`srcseek_ros.bench.latency` reads it)
and exits 0.  The odometry is logged because it runs guidance's tick under
``guidance.tick_source: odometry``.  Reliable, deep readers: they match every publisher
of the graph (all reliable) and lose nothing while the probe lags; no node changes.
"""

import argparse
import json
import signal
import sys
import time
from typing import Dict, List, Optional, Sequence

from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Temperature

from srcseek_ros.bench.latency import CLOCK, CMD, EST, MEAS, ODOM
from srcseek_ros.nodes import topics


# Deep and reliable: the probe's own executor may lag under load, and then a keep-last-1
# reader (as guidance reads cmd_vel, rclpy reads /clock) would lose the samples between.
PROBE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _dds_times(info) -> List[int]:
    """Return the sample's source (publish) and reception timestamps (ns, 0 = not given)."""
    return [int(info.get('source_timestamp', 0) or 0),
            int(info.get('received_timestamp', 0) or 0)]


class LatencyProbe(Node):
    """Log the receipt of every sample on the five topics; no publishers, no timers."""

    def __init__(self, namespace: str = ''):
        """Subscribe to measurement, estimate, cmd_vel, odom (in ``namespace``) and /clock."""
        super().__init__('latency_probe', namespace=namespace)
        self.log: Dict[str, List[List[int]]] = {MEAS: [], EST: [], CMD: [], ODOM: [],
                                                CLOCK: []}
        self.create_subscription(Temperature, topics.MEASUREMENT, self._on_stamped(MEAS),
                                 PROBE)
        self.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE,
                                 self._on_stamped(EST), PROBE)
        self.create_subscription(Twist, topics.CMD_VEL, self._on_cmd, PROBE)
        self.create_subscription(Odometry, topics.ODOM, self._on_stamped(ODOM), PROBE)
        self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, PROBE)

    def _on_stamped(self, key: str):
        rows = self.log[key]

        def callback(msg, info) -> None:
            rows.append([time.monotonic_ns(), _ns(msg.header.stamp), *_dds_times(info)])
        return callback

    def _on_cmd(self, msg: Twist, info) -> None:
        self.log[CMD].append([time.monotonic_ns(), *_dds_times(info)])

    def _on_clock(self, msg: ClockMsg, info) -> None:
        self.log[CLOCK].append([time.monotonic_ns(), _ns(msg.clock), *_dds_times(info)])


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the probe until SIGINT/SIGTERM, then write its log."""
    ap = argparse.ArgumentParser(prog='python -m srcseek_ros.bench.latency_probe',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('--out', required=True, help='JSON file for the receipt log')
    ap.add_argument('--namespace', default='', help='the robot namespace of the graph')
    args = ap.parse_args(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = LatencyProbe(args.namespace)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    print('latency_probe: subscribed', flush=True)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    with open(args.out, 'w', encoding='utf-8') as fh:
        json.dump(node.log, fh, separators=(',', ':'))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
