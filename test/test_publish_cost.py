"""The publish micro-benchmark: its Fast DDS profiles and one real run over DDS."""

import xml.etree.ElementTree as ET

import pytest

from srcseek_ros.bench import publish_cost
from srcseek_ros.bringup import dds_profile

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_the_sim_variant_measures_the_profile_sim_writes():
    """``sim`` is byte for byte the profile ``sim`` gives its graph, no mode variable."""
    assert publish_cost.profile_text('sim') == dds_profile.PROFILE
    assert publish_cost.VARIANTS['sim'] == ('sim', {}, 50)


def test_async_profile_holds_the_publish_mode_in_the_writer_qos():
    """ASYNCHRONOUS sits in data_writer/qos/publishMode, where Fast DDS reads it."""
    root = ET.fromstring(publish_cost.profile_text('async'))
    writer = root.find(f'{NS}data_writer')
    assert writer.find(f'{NS}qos/{NS}publishMode/{NS}kind').text == 'ASYNCHRONOUS'
    assert writer.find(f'{NS}times/{NS}heartbeatPeriod/{NS}nanosec').text == '20000000'
    assert root.find(f'{NS}data_reader/{NS}qos') is None
    # Only with the variable at AUTO does rmw_fastrtps keep the XML's mode.
    assert publish_cost.VARIANTS['async_xml'][1] == {publish_cost.MODE: 'AUTO'}
    assert publish_cost.VARIANTS['xml_only'][1] == {}


def test_udp_profile_replaces_the_builtin_transports():
    """UDP only: a UDPv4 descriptor, used by the default participant, builtins off."""
    root = ET.fromstring(publish_cost.profile_text('udp'))
    descriptor = root.find(f'{NS}transport_descriptors/{NS}transport_descriptor')
    assert descriptor.find(f'{NS}type').text == 'UDPv4'
    rtps = root.find(f'{NS}participant/{NS}rtps')
    assert rtps.find(f'{NS}useBuiltinTransports').text == 'false'
    assert rtps.find(f'{NS}userTransports/{NS}transport_id').text == \
        descriptor.find(f'{NS}transport_id').text


def test_an_unknown_profile_is_refused():
    """A typo is an error, not a silent default profile."""
    with pytest.raises(ValueError, match='no profile'):
        publish_cost.profile_text('shm')


def test_stats_are_in_microseconds():
    """Nanoseconds in, microseconds out: mean, p50, p99, max."""
    s = publish_cost._stats([1000, 2000, 3000, 4000])
    assert s['mean_us'] == pytest.approx(2.5)
    assert s['p50_us'] == pytest.approx(2.5)
    assert s['max_us'] == pytest.approx(4.0)


@pytest.mark.ros
@pytest.mark.parametrize('variant', ['sim', 'async_xml'])
def test_a_short_run_times_every_publish_and_loses_nothing(variant, tmp_path):
    """Real processes over DDS: every sample reaches both readers, every publish is timed."""
    r = publish_cost.run_variant(variant, count=40, rate=100.0, subscribers=2, work_us=0.0,
                                 out_dir=tmp_path)
    assert r['matched'] == 2
    assert r['received'] == [40, 40]
    for key in ('publish_wall', 'publish_cpu', 'build'):
        assert 0.0 < r[key]['p50_us'] <= r[key]['max_us']
    assert r['process_cpu_us_per_message'] > 0.0
