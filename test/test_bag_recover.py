"""``recover``: a killed writer's bag becomes a finished bag that indexed readers open."""

import hashlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap

from hypothesis import given, strategies as st
from mcap.reader import make_reader
import pytest
from ros_harness import stream_mcap_messages
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

from srcseek_ros.analysis.bagread import BagFormatError, BagNotFoundError, EmptyBagError
from srcseek_ros.bag import BagError, BagWriter, OfferedQos
from srcseek_ros.bag.recover import (default_output, NothingToRecoverError, recover_bag,
                                     RECOVERED_FROM)

REPO = Path(__file__).resolve().parent.parent
TS = get_typestore(Stores.ROS2_JAZZY)
STRING = 'std_msgs/msg/String'
CUSTOM_DEFINITION = 'float64 level\nstring unit\n'

# Writes topics with unusual QoS, a type this machine does not have (its definition given
# explicitly), an empty topic, and publish times and sequence numbers unlike the log
# times; commits one chunk by hand, writes more, and dies with SIGKILL mid-chunk.
_CRASH = textwrap.dedent("""
    import os, signal, sys
    from rosbags.typesys import Stores, get_typestore
    from srcseek_ros.bag import BagWriter, OfferedQos
    ts = get_typestore(Stores.ROS2_JAZZY)
    s = lambda t: ts.serialize_cdr(ts.types['std_msgs/msg/String'](t), 'std_msgs/msg/String')
    bag = BagWriter(sys.argv[1], chunk_size=int(sys.argv[2]), custom_data={'site': 'lab'})
    bag.add_topic('/a', 'std_msgs/msg/String', [OfferedQos(
        reliability='best_effort', depth=7, deadline_ns=2_500_000_000)])
    bag.add_topic('/latched', 'std_msgs/msg/String', [OfferedQos(
        durability='transient_local', depth=20)])
    bag.add_topic('/empty', 'geometry_msgs/msg/Twist')
    from rosbags.typesys import get_types_from_msg
    ts.register(get_types_from_msg(%r, 'my_sensors/msg/Gas'))
    gas = lambda x: ts.serialize_cdr(ts.types['my_sensors/msg/Gas'](x, 'ppm'),
                                     'my_sensors/msg/Gas')
    bag.add_topic('/custom', 'my_sensors/msg/Gas', definition=%r,
                  type_description_hash=ts.hash_rihs01('my_sensors/msg/Gas'))
    for i in range(int(sys.argv[3])):
        if i %% 4 == 3:
            bag.write('/custom', gas(float(i)), 1000 + i, 50 + i, i)
        else:
            bag.write('/a' if i %% 2 else '/latched', s('msg%%03d' %% i), 1000 + i, 50 + i, i)
    bag.flush()
    for i in range(int(sys.argv[3]), int(sys.argv[3]) + 5):
        bag.write('/a', s('lost%%03d' %% i), 1000 + i)
    print(bag.committed_counts, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""" % (CUSTOM_DEFINITION, CUSTOM_DEFINITION))


def _killed_bag(path: Path, messages: int = 40, chunk_size: int = 10 ** 9) -> Path:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, '-c', _CRASH, str(path), str(chunk_size),
                           str(messages)], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return path


def _digest(directory: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.iterdir())}


def _records(mcap_file: Path) -> list:
    """``(topic, log_time, publish_time, sequence, data)`` of every message, via the index."""
    with open(mcap_file, 'rb') as f:
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _, ch, m in make_reader(f).iter_messages(log_time_order=True)]


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def test_killed_bag_recovers_every_complete_message_and_topic(tmp_path):
    """Everything before the cut is copied exactly; rosbags opens the copy, not the source."""
    src = _killed_bag(tmp_path / 'run')
    before = _digest(src)
    with pytest.raises(Exception):  # noqa: B017 - rosbags' error types vary by version
        with Reader(src) as reader:
            list(reader.messages())

    report = recover_bag(src)
    out = tmp_path / 'run_recovered'
    assert report.output == out == default_output(src)
    assert _digest(src) == before  # the source is untouched
    assert report.counts == {'/a': 10, '/latched': 20, '/empty': 0, '/custom': 10}
    assert report.missing == {} and report.warnings == []

    stream = stream_mcap_messages(src / 'run_0.mcap')
    recovered = _records(out / 'run_recovered_0.mcap')
    assert [(t, d) for t, _, _, _, d in recovered] == stream
    assert [(lt, pt, seq) for _, lt, pt, seq, _ in recovered] == [
        (1000 + i, 50 + i, i) for i in range(40)]

    with AnyReader([out]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        decoded = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in
                   reader.messages()]
    texts = [m.data for topic, m in decoded if topic == '/a']
    gas = [(m.level, m.unit) for topic, m in decoded if topic == '/custom']
    assert topics == {'/a': STRING, '/latched': STRING, '/empty': 'geometry_msgs/msg/Twist',
                      '/custom': 'my_sensors/msg/Gas'}
    assert texts == ['msg%03d' % i for i in range(1, 40, 4)]
    assert gas == [(float(i), 'ppm') for i in range(3, 40, 4)]

    src_meta, out_meta = _metadata(src), _metadata(out)
    for key in ('offered_qos_profiles', 'type', 'type_description_hash'):
        assert [t['topic_metadata'][key] for t in out_meta['topics_with_message_count']] == \
            [t['topic_metadata'][key] for t in src_meta['topics_with_message_count']]
    assert out_meta['message_count'] == 40
    assert out_meta['custom_data'] == {'site': 'lab', RECOVERED_FROM: str(src.resolve())}
    with open(out / 'run_recovered_0.mcap', 'rb') as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    assert schemas['my_sensors/msg/Gas'] == CUSTOM_DEFINITION


def test_chunks_cut_automatically_recover_to_what_metadata_lists(tmp_path):
    """With small chunks the metadata lists exactly what recovery finds."""
    src = _killed_bag(tmp_path / 'small', messages=60, chunk_size=300)
    report = recover_bag(src, tmp_path / 'copy')
    listed = {t['topic_metadata']['name']: t['message_count']
              for t in _metadata(src)['topics_with_message_count']}
    assert report.counts == listed == report.listed
    assert report.message_count == 60


def test_bare_mcap_file_recovers_too(tmp_path):
    """A bare .mcap (no metadata.yaml) is recovered into a bag directory beside it."""
    src = _killed_bag(tmp_path / 'dir')
    bare = tmp_path / 'robot1.mcap'
    bare.write_bytes((src / 'dir_0.mcap').read_bytes())
    report = recover_bag(bare)
    assert report.output == tmp_path / 'robot1_recovered'
    assert report.listed is None and report.message_count == 40
    with AnyReader([report.output]) as reader:
        assert sum(1 for _ in reader.messages()) == 40


def test_complete_bag_is_refused_unless_forced(tmp_path):
    """Nothing to recover in a finished bag: refused, nothing written; --force copies it."""
    src = tmp_path / 'done'
    with BagWriter(src) as bag:
        bag.add_topic('/a', STRING, [OfferedQos(depth=3)])
        bag.write('/a', TS.serialize_cdr(TS.types[STRING]('x'), STRING), 5)
    with pytest.raises(NothingToRecoverError, match='complete'):
        recover_bag(src)
    assert not (tmp_path / 'done_recovered').exists()
    report = recover_bag(src, force=True)
    assert report.counts == {'/a': 1}


def test_bad_sources_and_outputs_get_clear_errors(tmp_path):
    """Missing, corrupt, message-less sources and an existing output raise, writing nothing."""
    with pytest.raises(BagNotFoundError):
        recover_bag(tmp_path / 'nope')
    src = _killed_bag(tmp_path / 'run')
    taken = tmp_path / 'taken'
    taken.mkdir()
    with pytest.raises(BagError, match='already exists'):
        recover_bag(src, taken)
    assert list(taken.iterdir()) == []

    # the writer died before its first chunk was complete
    header_only = tmp_path / 'early'
    header_only.mkdir()
    data = (src / 'run_0.mcap').read_bytes()
    (header_only / 'early_0.mcap').write_bytes(data[:400])
    with pytest.raises(EmptyBagError, match='no messages'):
        recover_bag(header_only)

    corrupt = tmp_path / 'corrupt'
    corrupt.mkdir()
    mid = len(data) // 2
    (corrupt / 'corrupt_0.mcap').write_bytes(data[:mid] + b'\xff' * 64 + data[mid + 64:])
    with pytest.raises(BagFormatError):
        recover_bag(corrupt)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'corrupt', 'early', 'run', 'taken']


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'srcseek_ros', 'recover', *args],
                          capture_output=True, text=True, timeout=60, cwd=str(REPO))


def test_command_line_reports_and_exit_codes(tmp_path):
    """0 with a YAML report; 3 for a complete bag; 1 for an unreadable one; 2 for usage."""
    src = _killed_bag(tmp_path / 'run')
    ok = _cli(str(src), '--out', str(tmp_path / 'fixed'))
    assert ok.returncode == 0, ok.stderr
    report = yaml.safe_load(ok.stdout)
    assert report['messages'] == 40 and report['output'] == str(tmp_path / 'fixed')
    assert report['topics']['/custom'] == 10

    again = _cli(str(tmp_path / 'fixed'))
    assert again.returncode == 3 and 'nothing to recover' in again.stderr
    assert not (tmp_path / 'fixed_recovered').exists()

    missing = _cli(str(tmp_path / 'nope'))
    assert missing.returncode == 1
    assert missing.stderr.strip().startswith('error: ') and len(
        missing.stderr.strip().splitlines()) == 1
    assert _cli().returncode == 2


_DURATIONS = st.one_of(st.none(), st.integers(min_value=0, max_value=2 ** 62))


@given(st.builds(OfferedQos, reliability=st.sampled_from(['reliable', 'best_effort']),
                 durability=st.sampled_from(['volatile', 'transient_local']),
                 history=st.sampled_from(['keep_last', 'keep_all']),
                 depth=st.integers(min_value=0, max_value=10 ** 6), deadline_ns=_DURATIONS,
                 lifespan_ns=_DURATIONS, liveliness_lease_duration_ns=_DURATIONS,
                 avoid_ros_namespace_conventions=st.booleans()))
def test_offered_qos_round_trips_through_metadata_form(qos):
    """``from_dict`` inverts ``as_dict`` (the profile survives a copy of the bag)."""
    assert OfferedQos.from_dict(qos.as_dict()) == qos
