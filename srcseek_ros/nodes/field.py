"""
``field``: the simulated scalar sensor and the ground truth of the source.

Once every ``sim.measurement_period`` of odometry time it reads the simulated sensor of
the true world (:class:`~srcseek_ros.core.world.World` from ``truth.*``, the same core
object as the batch simulator's, seeded with ``sim.seed``) at the odometry pose that
completes the period, for the source where :meth:`SourceMotion.position` puts it at that
pose's stamp.  It publishes ``measurement`` (``sensor.type``, sensor_msgs/Temperature by
default: value = z, variance = the sensor's stated R, ``field.noise_variance``, not the
true one) and ``source/truth``, both stamped with the stamp of the odometry the sample
was taken at, so a consumer can pair the sample with the exact pose.  Only this node
reads ``truth.*``; by default the truth is the model (``field.*``).

Sampling follows the odometry stamps rather than a timer, so a lagging process neither
loses samples (a sim-time timer fires once when ``/clock`` jumps several periods) nor
repeats a stamp.  Nothing is published before the first odometry; with an odometry period
longer than the measurement period the measurement rate is the odometry rate, and the
periods with no odometry are counted (``late_odometry``).
"""

from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from srcseek_ros.core.interfaces import SENSOR_TYPE
from srcseek_ros.core.params import PARAMS as CORE_SCHEMA, ParamSpec
from srcseek_ros.core.scenario import field_from, source_from, truth_from
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._common import run_node, StartupError, subscribe_sensor, ValidatedParams
from srcseek_ros.nodes._conversions import (diagnostic_array, ns_from_stamp, point_stamped,
                                            pose2d_from_odometry, Rejections, scalar_msg,
                                            sensor_class, sensor_from_key, stamp_from_ns)
from srcseek_ros.nodes.readiness import MatchReport

NODE_NAME = 'field'
# Every field, truth and source parameter of the core schema, and the sampling settings.
CORE_PARAMS = tuple(n for n in CORE_SCHEMA
                    if n.startswith(('field.', 'truth.', 'source.'))) + (
    'sim.measurement_period', 'sim.seed')
PARAMS = (
    ParamSpec('field.diagnostics_period', 1.0,
              'Wall seconds between /diagnostics reports of the field node; 0 = none.',
              minimum=0.0, maximum=3600.0),
    SENSOR_TYPE,
)


# Sensor streams subscribed through subscribe_sensor (qos_overrides parameters).
SENSOR_INPUTS = (topics.ODOM,)


class FieldNode(Node):
    """Simulated sensor: odom in, measurement and source/truth out."""

    def __init__(self, **kwargs):
        """Build the core field and source motion (``kwargs`` go to ``Node``)."""
        super().__init__(NODE_NAME, **kwargs)
        self._p = ValidatedParams(self, CORE_PARAMS, extra=PARAMS, on_change=self._on_change)
        p = self._p.values
        try:
            self._field = field_from(p)
            self._truth = truth_from(p)
            self._source = source_from(p)
        except ValueError as e:
            raise StartupError(str(e)) from None
        self._sensor = self._truth.sensor(p['sim.seed'])
        self._mismatch = self._truth.differences(self._field)
        self._reject = Rejections(self.get_logger())
        self._pose: Optional[Pose2D] = None
        self._pose_ns: Optional[int] = None
        self._frames = (topics.ODOM_FRAME, topics.BASE_FRAME)
        self._sampled_ns: Optional[int] = None
        self._period_ns = int(round(p['sim.measurement_period'] * 1e9))
        self._next_ns: Optional[int] = None
        self._counts: Dict[str, int] = {'odom': 0, 'measurements': 0, 'late_odometry': 0}
        self._msg_type = sensor_from_key(p['sensor.type'])
        self._meas_pub = self.create_publisher(sensor_class(self._msg_type), topics.MEASUREMENT,
                                               qos.STREAM)
        self._truth_pub = self.create_publisher(PointStamped, topics.TRUTH, qos.STREAM)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        subscribe_sensor(self, Odometry, topics.ODOM, self._on_odom)
        self._matched = MatchReport(self)
        self._diag_timer = None
        self._make_diag_timer()
        self.get_logger().info(
            f'field A={self._field.amplitude}, sigma={self._field.sigma}, '
            f'R={self._field.noise_variance}; truth '
            + (f'differs from the model in {", ".join(self._mismatch)} ({self._truth})'
               if self._mismatch else 'as the model')
            + f'; source {self._source.motion} from '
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
        self._sample_if_due(ns)

    def _sample_if_due(self, ns: int) -> None:
        """
        Sample at this odometry pose if a measurement period has come round.

        Sampling is driven by the odometry stamps, not by a timer: a sim-time timer fires
        once when /clock jumps several periods (a lagging process), which lost samples,
        and a sample must sit on a pose the robot really had.  Periods that pass with no
        odometry at all are counted as ``late_odometry``.
        """
        if self._next_ns is None:
            self._next_ns = (ns // self._period_ns + 1) * self._period_ns
            return
        if ns < self._next_ns or ns == self._sampled_ns:
            return
        missed = (ns - self._next_ns) // self._period_ns
        if missed:
            self._counts['late_odometry'] += missed
        self._next_ns += (missed + 1) * self._period_ns
        self._sample()

    def _sample(self) -> None:
        ns = self._pose_ns
        t = ns * 1e-9
        truth = self._source.position(t)
        z = self._sensor.measure(self._pose.xy, truth, t)
        stamp = stamp_from_ns(ns)
        self._meas_pub.publish(scalar_msg(self._msg_type, stamp, z, self._field.noise_variance,
                                          self._frames[1]))
        self._truth_pub.publish(point_stamped(stamp, truth, self._frames[0]))
        self._sampled_ns = ns
        self._counts['measurements'] += 1

    def _publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, 'sampling'
        if self._pose is None:
            level, message = DiagnosticStatus.WARN, 'waiting for odometry'
        values = {**self._counts, **self._reject.counts,
                  'outliers': self._sensor.outliers,
                  'truth_differs_in': ', '.join(self._mismatch) or 'nothing',
                  'last_stamp_s': '' if self._sampled_ns is None else
                  f'{self._sampled_ns * 1e-9:.3f}'}
        self._diag_pub.publish(diagnostic_array(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: field',
            self._frames[1], level, message, values))


def main(argv=None) -> int:
    """Run the field node until interrupted."""
    return run_node(FieldNode, argv)
