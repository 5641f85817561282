"""The Fast DDS profile ``sim`` gives its graph: written, applied only where it belongs."""

import os
import xml.etree.ElementTree as ET

from srcseek_ros.bringup import dds_profile

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_profile_sets_a_20_ms_heartbeat_and_immediate_responses(tmp_path):
    """The written file is valid XML with the writer and reader defaults Fast DDS reads."""
    env = {'ROS_DOMAIN_ID': '7'}
    path = dds_profile.apply(env, tmp_path)
    assert path == (tmp_path / dds_profile.FILE_NAME).resolve()
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == env['FASTDDS_DEFAULT_PROFILES_FILE'] \
        == str(path)
    root = ET.parse(path).getroot()
    writer = root.find(f'{NS}data_writer')
    reader = root.find(f'{NS}data_reader')
    assert writer.get('is_default_profile') == reader.get('is_default_profile') == 'true'
    hb = writer.find(f'{NS}times/{NS}heartbeatPeriod')
    assert (hb.find(f'{NS}sec').text, hb.find(f'{NS}nanosec').text) == ('0', '20000000')
    assert reader.find(f'{NS}times/{NS}heartbeatResponseDelay/{NS}nanosec').text == '0'
    # Timing only: no QoS policy (reliability, history, depth) is overridden.
    assert root.find(f'.//{NS}qos') is None


def test_a_users_profile_or_another_rmw_is_left_alone(tmp_path):
    """A profile file the user gives wins; Cyclone DDS (or any other RMW) gets none."""
    mine = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profile.xml'}
    assert dds_profile.apply(mine, tmp_path) is None
    assert mine == {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profile.xml'}
    cyclone = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert dds_profile.apply(cyclone, tmp_path) is None
    assert 'FASTDDS_DEFAULT_PROFILES_FILE' not in cyclone
    assert not (tmp_path / dds_profile.FILE_NAME).exists()
    assert dds_profile.applies({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'})


def test_apply_here_never_replaces_this_process_setting(monkeypatch):
    """The sim process takes the profile for its own participants unless it has one."""
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/etc/mine.xml')
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    dds_profile.apply_here({'FASTRTPS_DEFAULT_PROFILES_FILE': '/run/sim.xml',
                            'FASTDDS_DEFAULT_PROFILES_FILE': '/run/sim.xml'})
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/etc/mine.xml'
    assert os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] == '/run/sim.xml'
