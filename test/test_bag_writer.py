"""The bag writer, checked through independent readers: rosbags, mcap_ros2 and mcap."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap

from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
import pytest
from ros_harness import stream_mcap_messages
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

from srcseek_ros.bag import (BagClosedError, BagError, BagExistsError, BagPathError,
                             BagWriter, OfferedQos, UnknownTypeError)
from srcseek_ros.bag.msgdefs import (DefinitionNotFoundError, DELIMITER, full_definition,
                                     package_share, type_hash)

TS = get_typestore(Stores.ROS2_JAZZY)
REPO = Path(__file__).resolve().parent.parent

TWIST = 'geometry_msgs/msg/Twist'
ODOM = 'nav_msgs/msg/Odometry'
STRING = 'std_msgs/msg/String'
MARKERS = 'visualization_msgs/msg/MarkerArray'
LATCHED = OfferedQos(reliability='reliable', durability='transient_local', depth=1)
STREAM = OfferedQos(reliability='reliable', durability='volatile', depth=50)


def _twist(vx: float, wz: float) -> bytes:
    v3 = TS.types['geometry_msgs/msg/Vector3']
    return TS.serialize_cdr(TS.types[TWIST](v3(vx, 0.0, 0.0), v3(0.0, 0.0, wz)), TWIST)


def _string(text: str) -> bytes:
    return TS.serialize_cdr(TS.types[STRING](text), STRING)


def _odom(i: int) -> bytes:
    t = TS.types
    header = t['std_msgs/msg/Header'](t['builtin_interfaces/msg/Time'](i, 500), 'odom')
    pose = t['geometry_msgs/msg/PoseWithCovariance'](
        t['geometry_msgs/msg/Pose'](t['geometry_msgs/msg/Point'](float(i), -1.0, 0.0),
                                    t['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0)),
        __import__('numpy').arange(36, dtype=float))
    twist = t['geometry_msgs/msg/TwistWithCovariance'](
        t[TWIST](t['geometry_msgs/msg/Vector3'](0.6, 0.0, 0.0),
                 t['geometry_msgs/msg/Vector3'](0.0, 0.0, 0.6)),
        __import__('numpy').zeros(36))
    return TS.serialize_cdr(t[ODOM](header, 'base_link', pose, twist), ODOM)


def _write_sample(path: Path, **kw) -> None:
    with BagWriter(path, **kw) as bag:
        bag.add_topic('/cmd_vel', TWIST, [OfferedQos(depth=1)])
        bag.add_topic('/odom', ODOM, [STREAM])
        bag.add_topic('/guidance/state', STRING, [LATCHED])
        bag.add_topic('/estimate/markers', MARKERS, [LATCHED])  # stays empty
        for i in range(30):
            bag.write('/cmd_vel', _twist(0.6, 0.01 * i), 1_000_000_000 + i * 100_000_000)
        for i in range(7):
            bag.write('/odom', _odom(i), 1_000_000_050 + i * 200_000_000,
                      publish_time_ns=999_000_000 + i)
        bag.write('/guidance/state', _string('LOOP'), 2_000_000_000)
        bag.write('/guidance/state', _string('SWITCH'), 3_000_000_000)


def test_rosbags_reads_directory_with_counts_values_and_qos(tmp_path):
    """The rosbags reader opens the directory and decodes every message with the right values."""
    out = tmp_path / 'runs' / 'bag1'
    _write_sample(out, chunk_size=512)
    with Reader(out) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {
            '/cmd_vel': TWIST, '/odom': ODOM, '/guidance/state': STRING,
            '/estimate/markers': MARKERS}
        assert {t: c.msgcount for t, c in conns.items()} == {
            '/cmd_vel': 30, '/odom': 7, '/guidance/state': 2, '/estimate/markers': 0}
        assert reader.message_count == 39
        assert reader.ros_distro == 'jazzy'
        qos = conns['/guidance/state'].ext.offered_qos_profiles
        assert len(qos) == 1
        assert qos[0].durability.name == 'TRANSIENT_LOCAL'
        assert qos[0].reliability.name == 'RELIABLE'
        assert qos[0].depth == 1
        assert conns['/cmd_vel'].digest == type_hash(TWIST)
        assert conns['/cmd_vel'].digest.startswith('RIHS01_')
        cmd, odom, states = [], [], []
        for conn, stamp, raw in reader.messages():
            msg = TS.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == '/cmd_vel':
                cmd.append((stamp, msg.linear.x, msg.angular.z))
            elif conn.topic == '/odom':
                odom.append(msg)
            elif conn.topic == '/guidance/state':
                states.append(msg.data)
    assert [s for s, _, _ in cmd] == [1_000_000_000 + i * 100_000_000 for i in range(30)]
    assert all(vx == 0.6 for _, vx, _ in cmd)
    assert [wz for _, _, wz in cmd] == pytest.approx([0.01 * i for i in range(30)])
    assert [m.pose.pose.position.x for m in odom] == [float(i) for i in range(7)]
    assert [m.header.stamp.sec for m in odom] == list(range(7))
    assert odom[3].child_frame_id == 'base_link'
    assert list(odom[2].pose.covariance) == [float(k) for k in range(36)]
    assert states == ['LOOP', 'SWITCH']


def test_metadata_yaml_is_rosbag2_version_9(tmp_path):
    """metadata.yaml carries every field rosbag2 Jazzy writes, consistent with the data."""
    out = tmp_path / 'bag'
    _write_sample(out)
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert info['message_count'] == 39
    assert info['starting_time'] == {'nanoseconds_since_epoch': 1_000_000_000}
    assert info['duration'] == {'nanoseconds': 2_900_000_000}
    assert info['files'][0]['path'] == 'bag_0.mcap'
    assert info['files'][0]['message_count'] == 39
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['ros_distro'] == 'jazzy'
    assert 'custom_data' in info
    topic = info['topics_with_message_count'][0]
    assert topic['message_count'] == 30
    meta = topic['topic_metadata']
    assert meta['serialization_format'] == 'cdr'
    profile = meta['offered_qos_profiles'][0]
    assert profile['history'] == 'keep_last' and profile['reliability'] == 'reliable'
    assert profile['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert not (out / '.metadata.yaml.tmp').exists()


def test_mcap_ros2_decodes_bare_mcap_from_embedded_definitions(tmp_path):
    """mcap_ros2 decodes the .mcap using only the schemas stored in it."""
    out = tmp_path / 'bag'
    _write_sample(out, chunk_size=300)
    got = {}
    for m in read_ros2_messages(str(out / 'bag_0.mcap')):
        got.setdefault(m.channel.topic, []).append(m)
    assert sorted(got) == ['/cmd_vel', '/guidance/state', '/odom']
    assert len(got['/cmd_vel']) == 30
    assert got['/cmd_vel'][5].ros_msg.angular.z == pytest.approx(0.05)
    assert [m.ros_msg.data for m in got['/guidance/state']] == ['LOOP', 'SWITCH']
    odom = got['/odom']
    assert [m.ros_msg.pose.pose.position.x for m in odom] == [float(i) for i in range(7)]
    assert [m.publish_time_ns for m in odom] == [999_000_000 + i for i in range(7)]
    assert odom[0].log_time_ns == 1_000_000_050


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_mcap_profile_schemas_channels_and_summary(tmp_path, compression):
    """Profile ros2, ros2msg schemas with rosbag2's text, cdr channels with QoS metadata."""
    out = tmp_path / 'bag'
    _write_sample(out, compression=compression, chunk_size=1024)
    with open(out / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {TWIST, ODOM, STRING, MARKERS}
        for name, schema in schemas.items():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == full_definition(name)
        channels = {c.topic: c for c in summary.channels.values()}
        assert all(c.message_encoding == 'cdr' for c in channels.values())
        state = channels['/guidance/state']
        assert summary.schemas[state.schema_id].name == STRING
        assert state.metadata['topic_type_hash'] == type_hash(STRING)
        qos = yaml.safe_load(state.metadata['offered_qos_profiles'])
        assert qos[0]['durability'] == 'transient_local'
        counts = {summary.channels[k].topic: v
                  for k, v in summary.statistics.channel_message_counts.items()}
        assert counts == {'/cmd_vel': 30, '/odom': 7, '/guidance/state': 2}
        assert len(summary.chunk_indexes) > 1
        if compression != 'none':
            assert {c.compression for c in summary.chunk_indexes} == {compression}
        assert sum(1 for _ in reader.iter_messages()) == 39


def test_full_definition_has_rosbag2_layout_and_parses():
    """Top-level text first, each dependency once under an 80-'=' delimiter, parseable."""
    text = full_definition(ODOM)
    own = (package_share('nav_msgs') / 'msg' / 'Odometry.msg').read_text()
    assert text.startswith(own)
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(headers) == len(set(headers))
    assert 'MSG: builtin_interfaces/Time' in headers
    assert 'MSG: std_msgs/Header' in headers
    assert 'MSG: geometry_msgs/Point' in headers  # relative 'Point' inside geometry_msgs/Pose
    assert text.count(DELIMITER + '\nMSG: ') == len(headers)
    assert full_definition('nav_msgs/Odometry') == text
    types = get_types_from_msg(text, ODOM)
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    msg = store.deserialize_cdr(_odom(4), ODOM)
    assert msg.pose.pose.position.x == 4.0 and msg.header.frame_id == 'odom'
    assert full_definition('std_msgs/msg/Float64').rstrip().endswith('\nfloat64 data')


def test_definitions_of_every_contract_type_exist():
    """Every type of the graph contract resolves with its dependencies."""
    for name in ['geometry_msgs/msg/PointStamped', 'geometry_msgs/msg/PoseWithCovarianceStamped',
                 'sensor_msgs/msg/Temperature', MARKERS, 'geometry_msgs/msg/PoseStamped',
                 'geometry_msgs/msg/Vector3Stamped', 'diagnostic_msgs/msg/DiagnosticArray',
                 'rosgraph_msgs/msg/Clock']:
        text = full_definition(name)
        parsed = get_types_from_msg(text, name)
        assert name in parsed
        assert type_hash(name).startswith('RIHS01_')


_CRASH = textwrap.dedent("""
    import os, signal, sys
    from rosbags.typesys import Stores, get_typestore
    from srcseek_ros.bag import BagWriter
    ts = get_typestore(Stores.ROS2_JAZZY)
    s = lambda t: ts.serialize_cdr(ts.types['std_msgs/msg/String'](t), 'std_msgs/msg/String')
    bag = BagWriter(sys.argv[1], chunk_size=int(sys.argv[2]))
    bag.add_topic('/a', 'std_msgs/msg/String')
    bag.add_topic('/b', 'std_msgs/msg/String')
    for i in range(40):
        bag.write('/a' if i % 3 else '/b', s('msg%03d' % i), 1000 + i)
    if sys.argv[3] == 'flush':
        bag.flush()
    for i in range(40, 45):
        bag.write('/a', s('msg%03d' % i), 1000 + i)
    print(bag.committed_counts, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""")


@pytest.mark.parametrize('chunk_size, mode', [(10 ** 9, 'flush'), (200, 'auto')])
def test_sigkill_leaves_metadata_matching_the_completed_chunks(tmp_path, chunk_size, mode):
    """After SIGKILL the directory lists exactly the messages in completed chunks."""
    out = tmp_path / 'killed'
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, '-c', _CRASH, str(out), str(chunk_size), mode],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    got = stream_mcap_messages(out / 'killed_0.mcap')
    assert counts == {'/a': sum(1 for t, _ in got if t == '/a'),
                      '/b': sum(1 for t, _ in got if t == '/b')}
    assert info['message_count'] == len(got)
    assert str(counts) == proc.stdout.strip()
    if mode == 'flush':
        assert len(got) == 40
    else:
        assert 45 - 6 <= len(got) < 45  # at most the chunk in progress (~5 messages) lost
    assert [TS.deserialize_cdr(d, STRING).data for _, d in got] == [
        'msg%03d' % i for i in range(len(got))]


def test_existing_output_is_refused_and_left_alone(tmp_path):
    """A bag is never written into an existing directory or over a file."""
    existing = tmp_path / 'old'
    existing.mkdir()
    (existing / 'keep.txt').write_text('x')
    with pytest.raises(BagExistsError, match='already exists'):
        BagWriter(existing)
    assert sorted(p.name for p in existing.iterdir()) == ['keep.txt']
    (tmp_path / 'file').write_text('y')
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path / 'file')


def test_unwritable_parent_and_empty_path_are_refused(tmp_path):
    """A parent that is a file, or an empty path, gives BagPathError."""
    (tmp_path / 'plain').write_text('not a directory')
    with pytest.raises(BagPathError, match='cannot create bag directory'):
        BagWriter(tmp_path / 'plain' / 'bag')
    with pytest.raises(BagPathError, match='empty'):
        BagWriter('')


def test_output_root_confines_the_bag(tmp_path):
    """With a root, relative paths land inside it and escapes are refused."""
    root = tmp_path / 'root'
    root.mkdir()
    (tmp_path / 'outside').mkdir()
    os.symlink(tmp_path / 'outside', root / 'link')
    for bad in ['../escape', str(tmp_path / 'elsewhere'), 'link/bag', '.']:
        with pytest.raises(BagPathError):
            BagWriter(bad, root=root)
    assert not (tmp_path / 'escape').exists() and not (tmp_path / 'elsewhere').exists()
    with BagWriter('deep/er/bag', root=root) as bag:
        assert bag.path == (root / 'deep' / 'er' / 'bag').resolve()
    assert (root / 'deep' / 'er' / 'bag' / 'bag_0.mcap').exists()


def test_bad_topics_and_messages_are_rejected_without_breaking_the_bag(tmp_path):
    """Unknown types, bad names and bad data raise BagError; the bag stays usable."""
    out = tmp_path / 'bag'
    with BagWriter(out) as bag:
        with pytest.raises(UnknownTypeError, match='no_such_msgs'):
            bag.add_topic('/x', 'no_such_msgs/msg/Thing')
        with pytest.raises(UnknownTypeError, match='NoSuchType'):
            bag.add_topic('/x', 'std_msgs/msg/NoSuchType')
        with pytest.raises(UnknownTypeError, match='not a ROS 2 type name'):
            bag.add_topic('/x', 'String')
        with pytest.raises(BagError, match='absolute'):
            bag.add_topic('relative', STRING)
        with pytest.raises(BagError, match='only cdr'):
            bag.add_topic('/y', STRING, serialization_format='json')
        bag.add_topic('/s', STRING)
        bag.add_topic('/s', STRING)  # same again: harmless
        with pytest.raises(BagError, match='already in the bag'):
            bag.add_topic('/s', TWIST)
        with pytest.raises(BagError, match='not added'):
            bag.write('/nope', _string('a'), 1)
        with pytest.raises(BagError, match='bytes'):
            bag.write('/s', 'text', 1)
        with pytest.raises(BagError, match='log time'):
            bag.write('/s', _string('a'), -5)
        bag.write('/s', _string('ok'), 7)
    with pytest.raises(BagClosedError):
        bag.write('/s', _string('late'), 8)
    with Reader(out) as reader:
        assert [c.topic for c in reader.connections] == ['/s']
        assert [TS.deserialize_cdr(r, STRING).data for _, _, r in reader.messages()] == ['ok']


def test_bad_writer_options_are_refused(tmp_path):
    """Chunk size and compression are checked before anything is created."""
    with pytest.raises(BagError, match='chunk_size'):
        BagWriter(tmp_path / 'a', chunk_size=0)
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'b', compression='gzip')
    assert not (tmp_path / 'a').exists() and not (tmp_path / 'b').exists()


def test_definition_lookup_errors_are_lookup_errors():
    """A missing definition is a LookupError with the type in the message."""
    with pytest.raises(DefinitionNotFoundError, match='Nope'):
        full_definition('std_msgs/msg/Nope')
    assert type_hash('std_msgs/msg/Nope') == ''
