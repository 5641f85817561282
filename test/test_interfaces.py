"""The table of driver message types: parsing, refusal of unstamped scalars, bag reading."""

import json
import math

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import serialize_message

from srcseek_ros.analysis.bagread import read_run, TopicNames
from srcseek_ros.bag.writer import BagWriter
from srcseek_ros.core.interfaces import (CMD_VEL_TYPES, sensor_fields, SENSOR_TYPE,
                                         sensor_type, SENSOR_TYPES)
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes._conversions import (cmd_vel_class, command_msg, odometry_msg,
                                            scalar_msg, scalar_value, stamp_from_ns,
                                            unicycle_command)


def test_sensor_types_by_key_and_type_name():
    """Keys and both spellings of the type names give the same entry; fields are the ROS ones."""
    for key, s in SENSOR_TYPES.items():
        assert sensor_type(key) is s
        assert sensor_type(s.type_name) is s
        assert sensor_type(s.type_name.replace('/msg/', '/')) is s
        assert SENSOR_TYPE.check(s.type_name) == key
        assert sensor_fields(s.type_name) == (s.value_field, 'variance')
        msg = scalar_msg(s, Time(sec=3), 1.25, 0.5, 'base_link')
        assert scalar_value(s, msg) == (1.25, 0.5)
        assert msg.header.stamp.sec == 3 and msg.header.frame_id == 'base_link'
    assert [s.value_field for s in SENSOR_TYPES.values()] == [
        'temperature', 'fluid_pressure', 'relative_humidity', 'illuminance']


@pytest.mark.parametrize('name', ['std_msgs/msg/Float64', 'std_msgs/Float64', 'float64'])
def test_unstamped_float64_is_refused_with_the_reason_and_the_relay(name):
    """One line: no stamp -> cannot be paired with the pose; relay into a stamped type."""
    with pytest.raises(ParamError) as e:
        SENSOR_TYPE.check(name)
    text = str(e.value)
    assert '\n' not in text
    assert 'no header stamp' in text and 'pairs every reading' in text
    assert 'Relay it into sensor_msgs/Temperature' in text and 'header.stamp' in text


def test_unknown_sensor_type_lists_the_supported_ones():
    with pytest.raises(ParamError, match="'temperature', 'fluid_pressure', 'relative_humidity'"):
        SENSOR_TYPE.check('sensor_msgs/msg/Range')
    with pytest.raises(ParamError, match='not allowed'):
        SENSOR_TYPE.check(3)


def test_commands_in_both_types():
    """Twist and TwistStamped carry the same (v, omega); the stamp and frame are set."""
    assert set(CMD_VEL_TYPES) == {'twist', 'twist_stamped'}
    plain = command_msg('twist', 0.5, -0.25)
    stamped = command_msg('twist_stamped', 0.5, -0.25, Time(sec=7, nanosec=5), 'base_link')
    assert type(plain) is cmd_vel_class('twist')
    assert type(stamped) is cmd_vel_class('twist_stamped')
    assert unicycle_command(plain) == unicycle_command(stamped) == (0.5, -0.25)
    assert (stamped.header.stamp.sec, stamped.header.stamp.nanosec) == (7, 5)
    assert stamped.header.frame_id == 'base_link'


ROBOT_MAP = {'odom': '/wheel/odometry', 'measurement': '/light/illuminance',
             'cmd_vel': '/diff_drive_controller/cmd_vel', 'estimate': '/estimate',
             'guidance/state': '/guidance/state'}


@pytest.mark.parametrize('sensor', list(SENSOR_TYPES))
def test_a_robot_bag_is_read_through_its_recorded_topic_map(tmp_path, sensor):
    """Remapped topics, any sensor type and TwistStamped commands: read with no options."""
    s = SENSOR_TYPES[sensor]
    bag = tmp_path / 'bag'
    topic_map = dict(ROBOT_MAP, measurement=f'/driver/{sensor}')
    with BagWriter(bag, custom_data={'srcseek_ros.topics': json.dumps(topic_map)}) as w:
        w.add_topic('/wheel/odometry', 'nav_msgs/msg/Odometry', [])
        w.add_topic(topic_map['measurement'], s.type_name, [])
        w.add_topic('/diff_drive_controller/cmd_vel', 'geometry_msgs/msg/TwistStamped', [])
        for k in range(20):
            ns = 1_000_000_000 + k * 100_000_000
            stamp = stamp_from_ns(ns)
            odom = odometry_msg(stamp, Pose2D(0.1 * k, 0.0, 0.0), 1.0, 0.0, 'odom',
                                'base_link')
            w.write('/wheel/odometry', serialize_message(odom), ns, ns)
            w.write(topic_map['measurement'], serialize_message(
                scalar_msg(s, stamp, 2.0 + k, 0.01, 'base_link')), ns + 5, ns + 5)
            w.write('/diff_drive_controller/cmd_vel', serialize_message(
                command_msg('twist_stamped', 1.0, 0.1 * k, stamp, 'base_link')), ns + 9, ns + 9)
    run = read_run(bag, TopicNames())
    assert run.names['odom'] == '/wheel/odometry'
    assert run.names['measurement'] == topic_map['measurement']
    assert len(run.odom) == 20 and len(run.measurement) == 20 and len(run.cmd_vel) == 20
    assert list(run.measurement['z']) == [2.0 + k for k in range(20)]
    assert all(v == 0.01 for v in run.measurement['variance'])
    # TwistStamped on its header stamp (the control tick), not the log time
    assert run.cmd_vel['t'][3] == pytest.approx(1.3, abs=1e-12)
    assert run.cmd_vel['omega'][3] == pytest.approx(0.3)
    # an explicit override still wins over the recorded map
    over = read_run(bag, TopicNames(overrides=(('odom', '/wheel/odometry'),)))
    assert over.names['odom'] == '/wheel/odometry'
    assert math.isclose(run.odom['x'][-1], 1.9)


def test_odometry_type_check_survives_the_tuple_table(tmp_path):
    """A contract topic of the wrong type is still refused with the expected type named."""
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        w.add_topic('/odom', 'nav_msgs/msg/Odometry', [])
        w.add_topic('/measurement', 'nav_msgs/msg/Odometry', [])
        msg = serialize_message(Odometry())
        w.write('/odom', msg, 1, 1)
        w.write('/measurement', msg, 2, 2)
    from srcseek_ros.analysis.bagread import BagFormatError
    with pytest.raises(BagFormatError, match='expected sensor_msgs/msg/Temperature or'):
        read_run(bag, TopicNames())


def test_replay_resolves_contract_names_through_the_recorded_map(tmp_path):
    """``replay --topics odom measurement`` on a robot bag plays the remapped topics."""
    from srcseek_ros.analysis.bagread import read_bag
    from srcseek_ros.replay import recorded_names, select_topics
    bag = tmp_path / 'bag'
    topic_map = {'odom': '/wheel/odometry', 'measurement': '/gas/reading',
                 'cmd_vel': '/base/cmd_vel'}
    with BagWriter(bag, custom_data={'srcseek_ros.topics': json.dumps(topic_map)}) as w:
        w.add_topic('/wheel/odometry', 'nav_msgs/msg/Odometry', [])
        w.add_topic('/gas/reading', 'sensor_msgs/msg/Temperature', [])
        w.write('/wheel/odometry', serialize_message(Odometry()), 1, 1)
        w.write('/gas/reading', serialize_message(
            scalar_msg(SENSOR_TYPES['temperature'], Time(), 1.0, 0.0, 'base_link')), 2, 2)
    b = read_bag(bag)
    played = select_topics(b, None, ['odom', 'measurement'])
    assert played == ['/wheel/odometry', '/gas/reading']
    # cmd_vel is in the map but not in the bag: not offered as a recorded name
    assert recorded_names(b) == {'odom': '/wheel/odometry', 'measurement': '/gas/reading'}
    # an explicit namespace keeps the plain meaning of the names
    with pytest.raises(Exception, match='not in the bag: /odom'):
        select_topics(b, '', ['odom'])
