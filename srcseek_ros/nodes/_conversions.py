"""
Conversions between core values and standard messages, shared by every node.

Stamps <-> nanoseconds/seconds, yaw <-> quaternion (there is no tf2 here), Pose2D from
Odometry/Pose, and builders for every message the graph publishes: Twist, Odometry,
Clock, Temperature, PointStamped, PoseStamped, Vector3Stamped, the estimate's
PoseWithCovarianceStamped, its field parameters (Vector3Stamped) and source velocity
(TwistWithCovarianceStamped), RViz markers and diagnostics.  The configurable types (the
scalar sensor messages, Twist or TwistStamped commands) come from the one table in
:mod:`srcseek_ros.core.interfaces`.  Counted, throttled rejection
logging lives here too, because its counters are what the diagnostics report.
"""

import importlib
import math
import time
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (Point, PointStamped, Pose, PoseStamped,
                               PoseWithCovarianceStamped, Quaternion, Twist, TwistStamped,
                               TwistWithCovarianceStamped, Vector3, Vector3Stamped)
from nav_msgs.msg import Odometry
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker

from srcseek_ros.core.interfaces import CMD_VEL_TYPES, SENSOR_TYPES, SensorType
from srcseek_ros.core.unicycle import Pose2D

NS_PER_S = 1_000_000_000


# -- time ----------------------------------------------------------------------------------
def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds of a stamp (exact; use it to compare stamps)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_from_ns(ns: int) -> Time:
    """Build a stamp from integer nanoseconds (>= 0)."""
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'a stamp cannot be negative, got {ns} ns')
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def sec_from_stamp(stamp: Time) -> float:
    """Seconds of a stamp as a float."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_from_sec(t: float) -> Time:
    """Build a stamp from seconds, rounded to the nearest nanosecond."""
    if not math.isfinite(t):
        raise ValueError(f'a stamp must be finite, got {t}')
    return stamp_from_ns(int(round(t * NS_PER_S)))


def ns_from_sec(t: float) -> int:
    """Seconds to integer nanoseconds, rounded (for periods given as float parameters)."""
    return int(round(t * NS_PER_S))


def duration_from_sec(t: float) -> Duration:
    """Build a Duration message (e.g. a marker lifetime) from seconds."""
    ns = ns_from_sec(t)
    return Duration(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def clock_msg(ns: int) -> Clock:
    """Build a /clock message at ``ns`` nanoseconds of simulated time."""
    return Clock(clock=stamp_from_ns(ns))


# -- orientation ---------------------------------------------------------------------------
def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation about +z by ``yaw`` (rad)."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def quaternion_to_yaw(q: Quaternion) -> float:
    """
    Yaw (rad, about +z) of a quaternion; need not be normalised.

    Raises ValueError for a non-finite or zero quaternion.
    """
    x, y, z, w = q.x, q.y, q.z, q.w
    if not all(math.isfinite(v) for v in (x, y, z, w)):
        raise ValueError('quaternion has a non-finite component')
    if x * x + y * y + z * z + w * w < 1e-12:
        raise ValueError('quaternion has zero norm')
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


# -- poses and commands --------------------------------------------------------------------
def pose2d_from_pose(pose: Pose) -> Pose2D:
    """Planar pose (x, y, yaw) of a geometry_msgs/Pose; ValueError if not finite."""
    x, y = pose.position.x, pose.position.y
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError('pose position is not finite')
    return Pose2D(float(x), float(y), quaternion_to_yaw(pose.orientation))


def pose2d_from_odometry(msg: Odometry) -> Pose2D:
    """Planar pose of an Odometry message; ValueError if not finite."""
    return pose2d_from_pose(msg.pose.pose)


def pose_from_pose2d(pose: Pose2D) -> Pose:
    """Build a geometry_msgs/Pose in the plane (z = 0)."""
    return Pose(position=Point(x=float(pose.x), y=float(pose.y), z=0.0),
                orientation=yaw_to_quaternion(pose.yaw))


def twist_msg(v: float, omega: float) -> Twist:
    """Build a unicycle command: linear.x = v (m/s), angular.z = omega (rad/s)."""
    t = Twist()
    t.linear.x = float(v)
    t.angular.z = float(omega)
    return t


def _twist(msg) -> Twist:
    """Return the Twist of a Twist or a TwistStamped."""
    return msg.twist if isinstance(msg, TwistStamped) else msg


def unicycle_command(msg) -> Tuple[float, float]:
    """``(v, omega)`` of a Twist or TwistStamped (the other four components are not motion)."""
    t = _twist(msg)
    return float(t.linear.x), float(t.angular.z)


def twist_is_planar(msg, tol: float = 1e-9) -> bool:
    """Tell whether linear.y, linear.z, angular.x and angular.y are (near) zero."""
    t = _twist(msg)
    rest = (t.linear.y, t.linear.z, t.angular.x, t.angular.y)
    return all(abs(v) <= tol for v in rest)


def cmd_vel_class(kind: str):
    """Message class of a ``cmd_vel.type`` value: Twist or TwistStamped."""
    return TwistStamped if CMD_VEL_TYPES[kind].endswith('TwistStamped') else Twist


def command_msg(kind: str, v: float, omega: float, stamp: Optional[Time] = None,
                frame_id: str = ''):
    """
    Build a unicycle command in the configured type: Twist, or TwistStamped (stamp, frame).

    The stamp of a TwistStamped is the time the command was computed (the control tick).
    """
    twist = twist_msg(v, omega)
    if cmd_vel_class(kind) is Twist:
        return twist
    msg = TwistStamped(twist=twist)
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def odometry_msg(stamp: Time, pose: Pose2D, v: float, omega: float,
                 frame_id: str, child_frame_id: str) -> Odometry:
    """
    Odometry: pose in ``frame_id``, twist (v, omega) in ``child_frame_id``.

    The simulated plant is exact, so both covariances are zero.
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose = pose_from_pose2d(pose)
    msg.twist.twist = twist_msg(v, omega)
    return msg


def pose_stamped(stamp: Time, pose: Pose2D, frame_id: str) -> PoseStamped:
    """Build a PoseStamped of a planar pose."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose = pose_from_pose2d(pose)
    return msg


def point_stamped(stamp: Time, xy: Sequence[float], frame_id: str) -> PointStamped:
    """Build a PointStamped in the plane (z = 0)."""
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point = Point(x=float(xy[0]), y=float(xy[1]), z=0.0)
    return msg


def vector3_stamped(stamp: Time, xy: Sequence[float], frame_id: str) -> Vector3Stamped:
    """Build a Vector3Stamped in the plane (z = 0), e.g. a unit direction."""
    msg = Vector3Stamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.vector.x = float(xy[0])
    msg.vector.y = float(xy[1])
    return msg


# -- measurement and estimate --------------------------------------------------------------
def temperature_msg(stamp: Time, value: float, variance: float, frame_id: str) -> Temperature:
    """Build the scalar measurement: temperature = z (field units), variance = R."""
    msg = Temperature()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.temperature = float(value)
    msg.variance = float(variance)
    return msg


def sensor_class(sensor: SensorType):
    """Python class of a supported sensor type (``sensor_msgs.msg.Temperature``...)."""
    return getattr(importlib.import_module(f'{sensor.package}.msg'), sensor.class_name)


def scalar_msg(sensor: SensorType, stamp: Time, value: float, variance: float,
               frame_id: str):
    """Build a reading of the configured sensor type: value and variance in its fields."""
    msg = sensor_class(sensor)()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    setattr(msg, sensor.value_field, float(value))
    setattr(msg, sensor.variance_field, float(variance))
    return msg


def scalar_value(sensor: SensorType, msg) -> Tuple[float, float]:
    """``(value, variance)`` of a reading of the configured sensor type."""
    return float(getattr(msg, sensor.value_field)), float(getattr(msg, sensor.variance_field))


def sensor_from_key(key: str) -> SensorType:
    """Return the table entry of a checked ``sensor.type`` value."""
    return SENSOR_TYPES[key]


def estimate_msg(stamp: Time, xy: Sequence[float], cov: np.ndarray,
                 frame_id: str) -> PoseWithCovarianceStamped:
    """
    Build the source estimate: position and 2x2 covariance in the 6x6 row-major slots.

    [0] = Pxx, [1] = Pxy, [6] = Pyx, [7] = Pyy; every other entry is 0 and the
    orientation is the identity (the source has no heading).
    """
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.pose.position = Point(x=float(xy[0]), y=float(xy[1]), z=0.0)
    msg.pose.pose.orientation.w = 1.0
    c = [0.0] * 36
    c[0], c[1] = float(cov[0][0]), float(cov[0][1])
    c[6], c[7] = float(cov[1][0]), float(cov[1][1])
    msg.pose.covariance = c
    return msg


def field_msgs(stamp: Time, estimate, frame_id: str) -> Tuple[Vector3Stamped, Vector3Stamped]:
    """
    Build ``estimate/field`` and ``estimate/field_sd`` from a core FieldEstimate.

    x = amplitude (field units), y = sigma (m), z = background (field units); the second
    message holds their standard deviations (0 for a known parameter).
    """
    def one(x, y, z):
        msg = Vector3Stamped()
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
        msg.vector = Vector3(x=float(x), y=float(y), z=float(z))
        return msg
    e = estimate
    return (one(e.amplitude, e.sigma, e.background),
            one(e.amplitude_sd, e.sigma_sd, e.background_sd))


def field_shape_msgs(stamp: Time, estimate,
                     frame_id: str) -> Tuple[Vector3Stamped, Vector3Stamped]:
    """
    Build ``estimate/field_shape`` and ``estimate/field_shape_sd`` from a core FieldEstimate.

    x, y = the anisotropy ``(e1, e2)`` (``core/field_model.py``: inverse shape
    ``exp([[e1, e2], [e2, -e1]]) / sigma^2``), z = the major axis' orientation (rad, from
    +x); the spreads along the axes are ``sigma exp(+-|e| / 2)``.  The second message: the
    sds of e1, e2 in x, y (0 = known, isotropic), z = 0.
    """
    e1, e2 = estimate.anisotropy
    shape, sd = Vector3Stamped(), Vector3Stamped()
    for msg in (shape, sd):
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
    shape.vector = Vector3(x=float(e1), y=float(e2), z=float(estimate.ellipse[2]))
    sd.vector = Vector3(x=float(estimate.anisotropy_sd[0]), y=float(estimate.anisotropy_sd[1]),
                        z=0.0)
    return shape, sd


def velocity_msg(stamp: Time, velocity: Sequence[float], cov: np.ndarray,
                 frame_id: str) -> TwistWithCovarianceStamped:
    """
    Build ``estimate/velocity``: source velocity (m/s) in twist.linear x, y.

    Covariance 6x6 row-major: [0]=Vxx, [1]=Vxy, [6]=Vyx, [7]=Vyy ((m/s)^2), others 0.
    """
    msg = TwistWithCovarianceStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.twist.twist.linear = Vector3(x=float(velocity[0]), y=float(velocity[1]), z=0.0)
    c = [0.0] * 36
    c[0], c[1] = float(cov[0][0]), float(cov[0][1])
    c[6], c[7] = float(cov[1][0]), float(cov[1][1])
    msg.twist.covariance = c
    return msg


def estimate_from_msg(msg: PoseWithCovarianceStamped) -> Tuple[np.ndarray, np.ndarray]:
    """``(xy, P)`` of an estimate message: position (2,) and covariance (2, 2)."""
    c = msg.pose.covariance
    xy = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y], dtype=float)
    return xy, np.array([[c[0], c[1]], [c[6], c[7]]], dtype=float)


# -- markers -------------------------------------------------------------------------------
def covariance_ellipse(center: Sequence[float], cov: np.ndarray, n_sigma: float = 2.0,
                       segments: int = 48) -> List[Tuple[float, float]]:
    """Outline the ``n_sigma`` ellipse of a 2x2 covariance (closed: first point repeated)."""
    c = np.asarray(cov, dtype=float)[:2, :2]
    c = 0.5 * (c + c.T)
    vals, vecs = np.linalg.eigh(c)
    axes = vecs * (n_sigma * np.sqrt(np.clip(vals, 0.0, None)))
    out = []
    for k in range(segments + 1):
        a = 2.0 * math.pi * k / segments
        p = axes @ np.array([math.cos(a), math.sin(a)])
        out.append((float(center[0] + p[0]), float(center[1] + p[1])))
    return out


def color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    """Build an RGBA colour (components in [0, 1])."""
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def marker(stamp: Time, frame_id: str, ns: str, marker_id: int, kind: int,
           rgba: ColorRGBA, scale: Tuple[float, float, float],
           position: Optional[Sequence[float]] = None,
           points: Iterable[Sequence[float]] = (), yaw: float = 0.0) -> Marker:
    """Build a visualization_msgs/Marker with the fields RViz needs (ADD, no lifetime)."""
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.ns = ns
    m.id = int(marker_id)
    m.type = kind
    m.action = Marker.ADD
    if position is not None:
        m.pose.position = Point(x=float(position[0]), y=float(position[1]), z=0.0)
    m.pose.orientation = yaw_to_quaternion(yaw)
    m.scale.x, m.scale.y, m.scale.z = (float(s) for s in scale)
    m.color = rgba
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=0.0) for p in points]
    return m


# -- diagnostics and counted rejections ----------------------------------------------------
def diagnostic_array(stamp: Time, name: str, hardware_id: str, level: bytes, message: str,
                     values: Dict[str, object]) -> DiagnosticArray:
    """Build a /diagnostics message: one status carrying ``values`` as key/value pairs."""
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id,
                              values=[KeyValue(key=str(k), value=str(v))
                                      for k, v in values.items()])
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])


class Rejections:
    """
    Counts rejected inputs per reason and warns at most once per ``period`` wall s per reason.

    rclpy's own throttling is keyed by call site, so reasons sharing one helper would
    silence each other; this keys it by reason and reports the running count.
    """

    def __init__(self, logger, period: float = 2.0):
        """Warn through ``logger`` (an rclpy logger), once per ``period`` per reason."""
        self._logger = logger
        self._period = period
        self.counts: Dict[str, int] = {}
        self._last: Dict[str, float] = {}

    def __call__(self, reason: str, detail: str) -> None:
        """Count one rejection for ``reason``; warn with ``detail`` unless throttled."""
        n = self.counts.get(reason, 0) + 1
        self.counts[reason] = n
        now = time.monotonic()
        if now - self._last.get(reason, -math.inf) >= self._period:
            self._last[reason] = now
            self._logger.warning(f'{detail} [{reason}: {n} so far]')

    @property
    def total(self) -> int:
        """All rejections counted so far."""
        return sum(self.counts.values())
