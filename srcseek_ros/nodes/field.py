"""
``field``: the simulated scalar sensor and the ground truth of the source.

Every ``sim.measurement_period`` (node clock, i.e. simulated time under ``use_sim_time``)
it samples the core field (:meth:`GaussianField.sample`, noise from a generator seeded
with ``sim.seed``) at the latest odometry pose, for the source where
:meth:`SourceMotion.position` puts it at that pose's stamp.  It publishes ``measurement``
(sensor_msgs/Temperature: temperature = z, variance = R) and ``source/truth``, both
stamped with the stamp of the odometry the sample was taken at, so a consumer can pair
the sample with the exact pose.

Nothing is published before the first odometry, and a tick that finds no odometry newer
than the last sample is skipped (counted): reusing a pose would repeat a stamp, and the
estimator rightly rejects duplicate stamps.  With an odometry period longer than the
measurement period the measurement rate is therefore the odometry rate.
"""

from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Temperature

from srcseek_ros.core.params import PARAMS as CORE_SCHEMA, ParamSpec
from srcseek_ros.core.scenario import field_from, source_from
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import run_node, StartupError, ValidatedParams
from srcseek_ros.nodes._conversions import (diagnostic_array, ns_from_stamp, point_stamped,
                                            pose2d_from_odometry, Rejections, stamp_from_ns,
                                            temperature_msg)

NODE_NAME = 'field'
# Every field and source parameter of the core schema, and the sampling settings.
CORE_PARAMS = tuple(n for n in CORE_SCHEMA if n.startswith(('field.', 'source.'))) + (
    'sim.measurement_period', 'sim.seed')
PARAMS = (
    ParamSpec('field.diagnostics_period', 1.0,
              'Wall seconds between /diagnostics reports of the field node; 0 = none.',
              minimum=0.0, maximum=3600.0),
)


class FieldNode(Node):
    """Simulated sensor: odom in, measurement and source/truth out."""

    def __init__(self):
        """Build the core field and source motion and start the sampling timer."""
        super().__init__(NODE_NAME)
        self._p = ValidatedParams(self, CORE_PARAMS, extra=PARAMS, on_change=self._on_change)
        p = self._p.values
        try:
            self._field = field_from(p)
            self._source = source_from(p)
        except ValueError as e:
            raise StartupError(str(e)) from None
        self._rng = np.random.default_rng(p['sim.seed'])
        self._reject = Rejections(self.get_logger())
        self._pose: Optional[Pose2D] = None
        self._pose_ns: Optional[int] = None
        self._frames = (topics.ODOM_FRAME, topics.BASE_FRAME)
        self._sampled_ns: Optional[int] = None
        self._counts: Dict[str, int] = {'odom': 0, 'measurements': 0, 'no_new_odometry': 0}
        self._meas_pub = self.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)
        self._truth_pub = self.create_publisher(PointStamped, topics.TRUTH, qos.STREAM)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, qos.SENSOR_IN)
        self.create_timer(p['sim.measurement_period'], self._sample)
        self._diag_timer = None
        self._make_diag_timer()
        self.get_logger().info(
            f'field A={self._field.amplitude}, sigma={self._field.sigma}, '
            f'R={self._field.noise_variance}; source {self._source.motion} from '
            f'{tuple(self._source.start)}; sampling every {p["sim.measurement_period"]} s '
            f'(seed {p["sim.seed"]})')

    def _make_diag_timer(self) -> None:
        if self._diag_timer is not None:
            self.destroy_timer(self._diag_timer)
            self._diag_timer = None
        period = self._p['field.diagnostics_period']
        if period > 0.0:
            self._diag_timer = self.create_timer(
                period, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_change(self, changed: Dict[str, object]) -> Optional[str]:
        fixed = sorted(set(changed) - {'field.diagnostics_period'})
        if fixed:
            return f'{", ".join(fixed)} read at start-up only; restart the node to change'
        self._p.values.update(changed)
        self._make_diag_timer()
        return None

    def _on_odom(self, msg: Odometry) -> None:
        try:
            pose = pose2d_from_odometry(msg)
        except ValueError as e:
            self._reject('bad_odometry', f'odom rejected: {e}')
            return
        ns = ns_from_stamp(msg.header.stamp)
        if self._pose_ns is not None and ns < self._pose_ns:
            self._reject('out_of_order', f'odom rejected: stamp {ns * 1e-9:.3f} s older than '
                         f'the latest {self._pose_ns * 1e-9:.3f} s')
            return
        self._pose, self._pose_ns = pose, ns
        self._frames = (msg.header.frame_id or topics.ODOM_FRAME,
                        msg.child_frame_id or topics.BASE_FRAME)
        self._counts['odom'] += 1

    def _sample(self) -> None:
        if self._pose is None:
            return
        if self._pose_ns == self._sampled_ns:
            self._counts['no_new_odometry'] += 1
            return
        ns = self._pose_ns
        t = ns * 1e-9
        truth = self._source.position(t)
        z = self._field.sample(self._pose.xy, truth, self._rng)
        stamp = stamp_from_ns(ns)
        self._meas_pub.publish(temperature_msg(stamp, z, self._field.noise_variance,
                                               self._frames[1]))
        self._truth_pub.publish(point_stamped(stamp, truth, self._frames[0]))
        self._sampled_ns = ns
        self._counts['measurements'] += 1

    def _publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, 'sampling'
        if self._pose is None:
            level, message = DiagnosticStatus.WARN, 'waiting for odometry'
        values = {**self._counts, **self._reject.counts,
                  'last_stamp_s': '' if self._sampled_ns is None else
                  f'{self._sampled_ns * 1e-9:.3f}'}
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: field',
            self._frames[1], level, message, values))


def main(argv=None) -> int:
    """Run the field node until interrupted."""
    return run_node(FieldNode, argv)
