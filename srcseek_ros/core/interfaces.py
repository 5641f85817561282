"""
The message types a robot's drivers may speak to the graph, in one table (no rclpy here).

Estimator, guidance, field, plant, recorder and the bag analysis all read these tables,
so a type added here is accepted (and analysed) everywhere at once:

- :data:`SENSOR_TYPES`: the stamped scalar-with-variance messages of common_interfaces
  the ``measurement`` topic may carry (``sensor.type``), with their value and variance
  fields.
- :data:`CMD_VEL_TYPES`: ``geometry_msgs/Twist`` or ``TwistStamped`` on ``cmd_vel``
  (``cmd_vel.type``).  Jazzy's ros2_control ``diff_drive_controller`` takes only
  ``TwistStamped``.

The ParamSpecs here are declared by every node that reads the setting, with the same name,
so one line in the params file's ``/**`` section configures the whole graph.
"""

from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from srcseek_ros.core.params import ParamError, ParamSpec


@dataclass(frozen=True)
class SensorType:
    """One scalar sensor message: its ROS type and the fields holding value and variance."""

    key: str
    type_name: str
    value_field: str
    variance_field: str = 'variance'
    unit: str = ''

    @property
    def package(self) -> str:
        """ROS package of the type (``sensor_msgs``)."""
        return self.type_name.split('/')[0]

    @property
    def class_name(self) -> str:
        """Message class name (``Temperature``)."""
        return self.type_name.split('/')[-1]


SENSOR_TYPES: Dict[str, SensorType] = {s.key: s for s in (
    SensorType('temperature', 'sensor_msgs/msg/Temperature', 'temperature', unit='degC'),
    SensorType('fluid_pressure', 'sensor_msgs/msg/FluidPressure', 'fluid_pressure', unit='Pa'),
    SensorType('relative_humidity', 'sensor_msgs/msg/RelativeHumidity', 'relative_humidity',
               unit='fraction, 0..1'),
    SensorType('illuminance', 'sensor_msgs/msg/Illuminance', 'illuminance', unit='lux'),
)}
SENSOR_BY_TYPE: Dict[str, SensorType] = {s.type_name: s for s in SENSOR_TYPES.values()}

# Scalar types without a header: the estimator pairs each reading with the odometry pose at
# its stamp, so a reading without one cannot be placed on the path.
UNSTAMPED = ('std_msgs/msg/Float64', 'std_msgs/msg/Float32', 'std_msgs/msg/Int32',
             'std_msgs/msg/Int64', 'std_msgs/msg/UInt16')


def unstamped_explanation(type_name: str) -> str:
    """One line: why an unstamped scalar is refused, and how to relay it."""
    return (f'{type_name} has no header stamp: the estimator pairs every reading with the '
            'odometry pose at its sampling time, so it needs a stamped type. Relay it into '
            'sensor_msgs/Temperature (or FluidPressure, RelativeHumidity, Illuminance): copy '
            'the value into the value field, set header.stamp to the sampling time on the '
            "odometry's clock and variance to the noise variance (0 = unknown), then set "
            'sensor.type accordingly')


def _short(type_name: str) -> str:
    """``std_msgs/Float64`` and ``std_msgs/msg/Float64`` -> ``std_msgs/msg/Float64``."""
    parts = type_name.strip().split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return type_name.strip()


def sensor_type(value: str) -> SensorType:
    """Return the sensor type named by a key or a ROS type name; ParamError if unsupported."""
    if value in SENSOR_TYPES:
        return SENSOR_TYPES[value]
    full = _short(value)
    if full in SENSOR_BY_TYPE:
        return SENSOR_BY_TYPE[full]
    if full in UNSTAMPED or value.lower() in ('float64', 'float32', 'float'):
        raise ParamError(f'parameter sensor.type={value!r} is refused: '
                         + unstamped_explanation(full if '/' in full else 'std_msgs/msg/Float64'))
    raise ParamError(f'parameter sensor.type={value!r} is not allowed: must be one of '
                     + ', '.join(repr(k) for k in SENSOR_TYPES)
                     + ' (or their sensor_msgs type names)')


@dataclass(frozen=True)
class SensorTypeSpec(ParamSpec):
    """``sensor.type``: a key of :data:`SENSOR_TYPES` (or its type name), checked with reasons."""

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        return 'one of ' + ', '.join(repr(k) for k in SENSOR_TYPES)

    def check(self, value) -> str:
        """Return the key of the named type, or raise :class:`ParamError` saying why not."""
        if not isinstance(value, str):
            raise ParamError(f'parameter {self.name}={value!r} is not allowed: must be '
                             f'{self.allowed()}')
        return sensor_type(value).key


CMD_VEL_TYPES: Dict[str, str] = {
    'twist': 'geometry_msgs/msg/Twist',
    'twist_stamped': 'geometry_msgs/msg/TwistStamped',
}
CMD_VEL_BY_TYPE: Dict[str, str] = {v: k for k, v in CMD_VEL_TYPES.items()}

SENSOR_TYPE = SensorTypeSpec(
    'sensor.type', 'temperature',
    'Message type of the measurement topic: temperature (sensor_msgs/Temperature), '
    'fluid_pressure, relative_humidity or illuminance; the value field and its variance '
    'are read. Unstamped std_msgs/Float64 is refused (a reading needs its sampling time).')
CMD_VEL_TYPE = ParamSpec(
    'cmd_vel.type', 'twist',
    'Message type of cmd_vel: twist (geometry_msgs/Twist) or twist_stamped '
    '(geometry_msgs/TwistStamped, what Jazzy ros2_control diff_drive_controller takes).',
    choices=tuple(CMD_VEL_TYPES))
CMD_VEL_FRAME = ParamSpec(
    'cmd_vel.frame_id', 'base_link',
    'header.frame_id of a TwistStamped command (the body frame); unused with twist.')


def sensor_fields(type_name: str) -> Optional[Tuple[str, str]]:
    """``(value_field, variance_field)`` of a supported sensor type name, else None."""
    s = SENSOR_BY_TYPE.get(_short(type_name))
    return (s.value_field, s.variance_field) if s is not None else None
