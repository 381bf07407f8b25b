"""Tests of tvc_core.bag: rosbag2 (Jazzy, mcap) bags written and read without ROS."""

import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings

from hypothesis import given, HealthCheck, settings, strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
import numpy as np
import pytest
import yaml

from tvc_core import bag
from tvc_core.bag import definitions as bag_definitions
from tvc_core.bag import (BagError, BagReader, BagWarning, BagWriter, joint_state_arrays,
                          message_definition, offered_qos_profiles, offered_qos_profiles_yaml,
                          reindex)
from tvc_core.bag.metadata import _parse_qos_yaml, _QOS_KEYS
from tvc_core.cdr import decode_joint_state
from tvc_core.interface import LATCHED, qos_dict, RELIABLE, SENSOR_DATA

JS = 'sensor_msgs/msg/JointState'
SHARE = Path(sys.prefix) / 'share'


def joint_state(i, names=('p_motor_joint', 'q_motor_joint')):
    """Return the i-th test JointState as a dict (numpy, list and tuple arrays)."""
    return {'header': {'stamp': {'sec': 100 + i // 1000, 'nanosec': (i % 1000) * 1_000_000},
                       'frame_id': 'base' if i % 2 else ''},
            'name': list(names),
            'position': np.array([0.001 * i, -0.002 * i]),
            'velocity': [] if i % 3 == 0 else [1.5 * i, 2.5],
            'effort': (0.25, -0.5 * i)}


def single_line(exc_info):
    text = str(exc_info.value)
    assert text and '\n' not in text
    return text


@pytest.fixture
def sample_bag(tmp_path):
    """A bag with three topics and four types: serialized and dict-written messages."""
    bag_dir = tmp_path / 'sample'
    written = []
    with BagWriter(bag_dir, chunk_size=4096) as w:
        w.add_topic('/tvc/motor/joint_states', JS, SENSOR_DATA)
        w.add_topic('/tvc/reference', 'trajectory_msgs/msg/JointTrajectory', RELIABLE)
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', [RELIABLE, LATCHED])
        w.add_topic('/chatter', 'std_msgs/msg/String', RELIABLE)
        for i in range(300):
            t = 1_700_000_000_000_000_000 + i * 1_000_000
            w.write_message('/tvc/motor/joint_states', joint_state(i), log_time_ns=t + 7,
                            publish_time_ns=t)
            written.append(('/tvc/motor/joint_states', t + 7, t))
            if i % 10 == 0:
                w.write_message('/tvc/reference', {
                    'joint_names': ['p_nozzle_joint', 'q_nozzle_joint'],
                    'points': [{'positions': [0.01 * i, 0.0], 'velocities': [0.1, 0.2],
                                'time_from_start': {'sec': 0, 'nanosec': 5000}}]},
                    log_time_ns=t + 3, publish_time_ns=t + 1)
                written.append(('/tvc/reference', t + 3, t + 1))
            if i % 100 == 0:
                w.write_message('/diagnostics', {'status': [{
                    'level': 1, 'name': f'tvc: channel {i}', 'message': 'ok',
                    'values': [{'key': 'i', 'value': str(i)}]}]},
                    log_time_ns=t + 5, publish_time_ns=t + 4)
                written.append(('/diagnostics', t + 5, t + 4))
        w.write('/chatter', b'\x00\x01\x00\x00\x06\x00\x00\x00hello\x00',
                log_time_ns=1_700_000_000_000_000_000 + 9, publish_time_ns=1)
        written.append(('/chatter', 1_700_000_000_000_000_000 + 9, 1))
    return bag_dir, written


# -- writing and reading -------------------------------------------------------------------------

def test_round_trip_times_order_and_decoding(sample_bag):
    bag_dir, written = sample_bag
    reader = BagReader(bag_dir)
    assert not reader.truncated and reader.problems == []
    got = list(reader.messages())
    assert [(m.topic, m.log_time_ns, m.publish_time_ns) for m in got] == sorted(
        written, key=lambda w: w[1])
    assert reader.start_time_ns == min(w[1] for w in written)
    assert reader.end_time_ns == max(w[1] for w in written)

    decoded = {m.log_time_ns: m for m in reader.decoded('/tvc/motor/joint_states')}
    assert len(decoded) == 300
    for i in (0, 1, 2, 299):
        m = decoded[1_700_000_000_000_000_000 + i * 1_000_000 + 7]
        expect = joint_state(i)
        assert m.type == JS
        assert m.message.header.stamp.sec == expect['header']['stamp']['sec']
        assert m.message.header.stamp.nanosec == expect['header']['stamp']['nanosec']
        assert m.message.header.frame_id == expect['header']['frame_id']
        assert list(m.message.name) == expect['name']
        assert list(m.message.position) == pytest.approx(list(expect['position']))
        assert list(m.message.velocity) == pytest.approx(list(expect['velocity']))
        assert list(m.message.effort) == pytest.approx(list(expect['effort']))

    ref = next(reader.decoded('/tvc/reference')).message
    assert list(ref.joint_names) == ['p_nozzle_joint', 'q_nozzle_joint']
    assert ref.points[0].time_from_start.nanosec == 5000
    assert list(ref.points[0].velocities) == [0.1, 0.2]
    diag = [m.message for m in reader.decoded(['/diagnostics'])]
    assert [d.status[0].name for d in diag] == ['tvc: channel 0', 'tvc: channel 100',
                                                'tvc: channel 200']
    assert diag[2].status[0].values[0].value == '200'
    assert next(reader.decoded('/chatter')).message.data == 'hello'


def test_metadata_yaml_version_9_and_counts(sample_bag):
    bag_dir, written = sample_bag
    assert sorted(p.name for p in bag_dir.iterdir()) == ['metadata.yaml', 'sample_0.mcap']
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['relative_file_paths'] == ['sample_0.mcap']
    reader = BagReader(bag_dir)
    assert info['message_count'] == len(written) == reader.message_count
    assert info['message_count'] == len(list(reader.messages()))
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {t.name: t.message_count for t in reader.topics}
    assert counts == {'/tvc/motor/joint_states': 300, '/tvc/reference': 30, '/diagnostics': 3,
                      '/chatter': 1}
    start, end = min(w[1] for w in written), max(w[1] for w in written)
    assert info['starting_time'] == {'nanoseconds_since_epoch': start}
    assert info['duration'] == {'nanoseconds': end - start}
    assert info['files'] == [{'path': 'sample_0.mcap', 'message_count': len(written),
                              'starting_time': {'nanoseconds_since_epoch': start},
                              'duration': {'nanoseconds': end - start}}]
    topic = info['topics_with_message_count'][0]['topic_metadata']
    assert topic['type'] == JS and topic['serialization_format'] == 'cdr'
    assert topic['type_description_hash'] == json_hash(JS)
    # The same metadata travels inside the MCAP, in a 'rosbag2' metadata record.
    inner = yaml.safe_load(reader.mcap_metadata['rosbag2']['serialized_metadata'])
    assert inner == info and info['custom_data'] is None            # yaml-cpp's empty map
    assert reader.metadata == {**info, 'custom_data': {}}


def json_hash(type_name):
    pkg, _, name = type_name.split('/')
    return json.loads((SHARE / pkg / 'msg' / f'{name}.json').read_text())[
        'type_hashes'][0]['hash_string']


def test_mcap_is_ros2_profile_with_indexed_zstd_chunks(sample_bag):
    bag_dir, written = sample_bag
    with open(bag_dir / 'sample_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 3
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert all(c.message_index_offsets and c.compressed_size < c.uncompressed_size
               for c in summary.chunk_indexes)
    assert summary.statistics.message_count == len(written)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {s.encoding for s in schemas.values()} == {'ros2msg'}
    assert len(schemas) == 4
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
    text = schemas[JS].data.decode()
    assert text.startswith((SHARE / 'sensor_msgs/msg/JointState.msg').read_text())
    assert 'MSG: std_msgs/Header\n' in text and 'MSG: builtin_interfaces/Time\n' in text
    assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text


def test_message_definition_concatenation_and_bundled_fallback(monkeypatch, tmp_path):
    text, type_hash = message_definition(JS)
    share = SHARE
    header = (share / 'std_msgs/msg/Header.msg').read_text()
    time_msg = (share / 'builtin_interfaces/msg/Time.msg').read_text()
    sep = '\n' + '=' * 80 + '\n'
    assert text == ((share / 'sensor_msgs/msg/JointState.msg').read_text()
                    + sep + 'MSG: std_msgs/Header\n' + header
                    + sep + 'MSG: builtin_interfaces/Time\n' + time_msg)
    assert type_hash == json_hash(JS)
    diag, _ = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    assert [line for line in diag.splitlines() if line.startswith('MSG: ')] == [
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']

    # The bundled copies are what the installed files give today ...
    fresh = tmp_path / 'defs'
    bag.write_bundled_definitions(fresh)
    bundled = Path(bag.__file__).parent.with_name('msg_defs')     # tvc_core/msg_defs
    for path in fresh.iterdir():
        assert (bundled / path.name).read_bytes() == path.read_bytes(), path.name
    # ... and serve when no share directory has the types.
    installed = {t: message_definition(t) for t in bag.SUITE_TYPES}
    monkeypatch.setattr(bag_definitions, '_find_package_share', lambda package: None)
    message_definition.cache_clear()
    try:
        for type_name, expected in installed.items():
            assert message_definition(type_name) == expected
        with pytest.raises(BagError) as err:
            message_definition('geometry_msgs/msg/Twist')
        assert 'geometry_msgs/msg/Twist' in single_line(err)
    finally:
        message_definition.cache_clear()


def test_unknown_type_and_bad_names():
    with pytest.raises(BagError) as err:
        message_definition('nope_msgs/msg/Nothing')
    assert 'nope_msgs' in single_line(err)
    with pytest.raises(BagError):
        message_definition('not a type')


def test_qos_yaml_parses_and_round_trips(sample_bag):
    text = offered_qos_profiles_yaml([SENSOR_DATA, LATCHED])
    assert text.startswith('- history: keep_last\n  depth: 5\n  reliability: best_effort\n'
                           '  durability: volatile\n  deadline:\n    sec: 9223372036\n'
                           '    nsec: 854775807\n')
    assert not text.endswith('\n')
    profiles = yaml.safe_load(text)
    assert profiles == offered_qos_profiles([SENSOR_DATA, LATCHED])
    assert [list(p) for p in profiles] == [list(_QOS_KEYS)] * 2
    assert profiles[1]['durability'] == 'transient_local' and profiles[1]['depth'] == 1
    assert profiles[0]['liveliness'] == 'automatic'
    assert _parse_qos_yaml(text) == profiles
    assert offered_qos_profiles_yaml([]) == '[]' and _parse_qos_yaml('[]') == []
    # The pre-v9 integer form (interface.qos_dict) reads as the same profile.
    assert _parse_qos_yaml(yaml.safe_dump([qos_dict(SENSOR_DATA)])) == profiles[:1]

    bag_dir, _ = sample_bag
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    by_name = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in info['topics_with_message_count']}
    for topic in BagReader(bag_dir).topics:
        assert isinstance(topic.offered_qos_profiles, str)          # MCAP: a YAML string
        assert yaml.safe_load(topic.offered_qos_profiles) == by_name[topic.name]  # yaml: a list
    assert by_name['/diagnostics'] == offered_qos_profiles([RELIABLE, LATCHED])


def test_empty_bag_and_writer_lifecycle(tmp_path):
    with BagWriter(tmp_path / 'empty') as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', RELIABLE)
    w.close()                                                       # idempotent
    reader = BagReader(tmp_path / 'empty')
    assert reader.message_count == 0 and reader.start_time_ns is None
    assert [t.name for t in reader.topics] == ['/chatter'] and list(reader.messages()) == []
    info = reader.metadata
    assert info['message_count'] == 0 and info['duration'] == {'nanoseconds': 0}
    assert info['starting_time'] == {'nanoseconds_since_epoch': 2 ** 63 - 1}
    with pytest.raises(BagError) as err:
        w.write('/chatter', b'', log_time_ns=1, publish_time_ns=1)
    assert 'closed' in single_line(err)
    with pytest.raises(BagError) as err:
        BagWriter(tmp_path / 'empty')
    assert 'already holds a bag' in single_line(err)


def test_writer_closes_on_exception_and_rejects_bad_input(tmp_path):
    with pytest.raises(RuntimeError):
        with BagWriter(tmp_path / 'b') as w:
            w.add_topic('/js', JS, SENSOR_DATA)
            w.write_message('/js', joint_state(1), log_time_ns=10, publish_time_ns=9)
            with pytest.raises(BagError) as err:
                w.write('/nope', b'', log_time_ns=1, publish_time_ns=1)
            assert 'add_topic' in single_line(err)
            with pytest.raises(BagError):
                w.write('/js', b'', log_time_ns=-1, publish_time_ns=1)
            with pytest.raises(BagError):
                w.write_message('/js', {'name': 5}, log_time_ns=1, publish_time_ns=1)
            with pytest.raises(BagError):
                w.add_topic('/js', 'std_msgs/msg/String')
            raise RuntimeError('boom')
    assert w.closed
    reader = BagReader(tmp_path / 'b')
    assert not reader.truncated and reader.message_count == 1
    assert reader.metadata['message_count'] == 1


def test_joint_state_arrays_matches_the_decoder(tmp_path):
    with BagWriter(tmp_path / 'js') as w:
        w.add_topic('/js', JS, SENSOR_DATA)
        for i in range(50):
            names = ('a', 'bb', 'ccc') if i % 2 else ('ccc', 'a')
            msg = {'header': {'stamp': {'sec': i, 'nanosec': 7}, 'frame_id': 'x' * (i % 5)},
                   'name': names, 'position': [float(i + k) for k in range(len(names))],
                   'velocity': [] if i % 4 == 0 else [-1.0 * k for k in range(len(names))],
                   'effort': [2.0] * len(names)}
            w.write_message('/js', msg, log_time_ns=1000 + i, publish_time_ns=i)
    reader = BagReader(tmp_path / 'js')
    for m in reader.decoded('/js'):            # the fast CDR parser alone, every alignment
        stamp_ns, frame_id, fast_names, *arrays = decode_joint_state(m.data)
        assert stamp_ns == m.message.header.stamp.sec * 10 ** 9 + m.message.header.stamp.nanosec
        assert frame_id == m.message.header.frame_id
        assert fast_names == tuple(m.message.name)
        assert [list(a) for a in arrays] == [list(m.message.position), list(m.message.velocity),
                                             list(m.message.effort)]
    stamps, names, pos, vel, eff = joint_state_arrays(reader, '/js')
    assert list(names) == ['ccc', 'a', 'bb'] and pos.shape == (50, 3)
    for i, m in enumerate(reader.decoded('/js')):
        msg = m.message
        assert stamps[i] == msg.header.stamp.sec * 10 ** 9 + 7
        for k, name in enumerate(msg.name):
            col = list(names).index(name)
            assert pos[i, col] == msg.position[k] and eff[i, col] == msg.effort[k]
            assert (np.isnan(vel[i, col]) if not msg.velocity else vel[i, col] == msg.velocity[k])
        assert np.isnan(pos[i, [list(names).index(n) for n in names if n not in msg.name]]).all()
    log_stamps = joint_state_arrays(reader, '/js', stamp='log')[0]
    assert list(log_stamps) == [1000 + i for i in range(50)]
    with pytest.raises(BagError):
        joint_state_arrays(reader, '/missing')


# -- damage and repair -----------------------------------------------------------------------

CHILD = textwrap.dedent('''
    import sys, time
    from tvc_core.bag import BagWriter
    from tvc_core.interface import SENSOR_DATA
    w = BagWriter(sys.argv[1])
    w.add_topic('/js', 'sensor_msgs/msg/JointState', SENSOR_DATA)
    for i in range(537):
        w.write_message('/js', {'header': {'stamp': {'sec': i}}, 'name': ['a'],
                                'position': [float(i)]},
                        log_time_ns=10**18 + i * 1000, publish_time_ns=10**18 + i)
        if i + 1 in (250, 500):
            w.flush()
    print('ready', flush=True)
    time.sleep(60)
''')


def test_writer_killed_with_sigkill_keeps_complete_chunks(tmp_path):
    bag_dir = tmp_path / 'killed'
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(bag_dir)], stdout=subprocess.PIPE)
    try:
        assert child.stdout.readline().strip() == b'ready'
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
        child.stdout.close()
    assert not (bag_dir / 'metadata.yaml').exists()

    with pytest.warns(BagWarning, match='truncated'):
        reader = BagReader(bag_dir)
    assert reader.truncated and reader.metadata is None
    assert 'tvc bag reindex' in reader.problems[0]
    messages = list(reader.decoded())
    assert [m.message.header.stamp.sec for m in messages] == list(range(500))
    assert [m.log_time_ns for m in messages] == [10 ** 18 + i * 1000 for i in range(500)]

    info = reindex(bag_dir)
    assert info['message_count'] == 500
    assert (bag_dir / 'killed_0.mcap.damaged').exists()
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        repaired = BagReader(bag_dir)
    assert not repaired.truncated and repaired.problems == []
    assert repaired.metadata == info and info['ros_distro'] == 'jazzy'
    assert [t.message_count for t in repaired.topics] == [500]
    assert yaml.safe_load(repaired.topics[0].offered_qos_profiles) == offered_qos_profiles(
        SENSOR_DATA)
    assert [m.data for m in repaired.messages()] == [m.data for m in messages]


def test_truncated_at_many_offsets_reads_complete_chunks_and_reindexes(sample_bag, tmp_path):
    bag_dir, _ = sample_bag
    source = bag_dir / 'sample_0.mcap'
    data = source.read_bytes()
    full = list(BagReader(bag_dir).messages())
    with open(source, 'rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    ends = sorted(c.chunk_start_offset + c.chunk_length for c in chunks)
    first_chunk = min(c.chunk_start_offset for c in chunks)
    cuts = {first_chunk + 5, ends[0] - 1, ends[0], ends[0] + 3, ends[2] + 100, ends[-1] - 7,
            ends[-1] + 1, len(data) - 40, len(data) - 1}
    for n, cut in enumerate(sorted(cuts)):
        damaged = tmp_path / f'cut{n}'
        damaged.mkdir()
        (damaged / f'cut{n}_0.mcap').write_bytes(data[:cut])
        with pytest.warns(BagWarning):
            reader = BagReader(damaged)
        assert reader.truncated and reader.metadata is None
        complete = {c.chunk_start_offset for c in chunks
                    if c.chunk_start_offset + c.chunk_length <= cut}
        expected = sum(len(chunk_messages(source, c)) for c in chunks
                       if c.chunk_start_offset in complete)
        got = list(reader.messages())
        assert len(got) == reader.message_count == expected, cut
        assert {(m.topic, m.log_time_ns, m.data) for m in got} <= {
            (m.topic, m.log_time_ns, m.data) for m in full}
        assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)

        info = reindex(damaged)
        assert (damaged / f'cut{n}_0.mcap.damaged').read_bytes() == data[:cut]
        repaired = BagReader(damaged, strict=True)
        assert not repaired.truncated and repaired.message_count == expected
        assert info['message_count'] == expected == len(list(repaired.messages()))
        counts = {t['topic_metadata']['name']: t['message_count']
                  for t in info['topics_with_message_count']}
        assert counts == {t.name: t.message_count for t in repaired.topics}
        with open(damaged / f'cut{n}_0.mcap', 'rb') as f:
            summary = make_reader(f).get_summary()
        assert summary.statistics.message_count == expected


def chunk_messages(path, index):
    """Return the Message records of the chunk ``index`` (a ChunkIndex) of a complete MCAP."""
    with open(path, 'rb') as f:
        f.seek(index.chunk_start_offset + 9)
        chunk = Chunk.read(ReadDataStream(f))
    return [r for r in breakup_chunk(chunk) if isinstance(r, Message)]


def test_reindex_rebuilds_missing_metadata(sample_bag):
    bag_dir, written = sample_bag
    original = (bag_dir / 'metadata.yaml').read_text()
    (bag_dir / 'metadata.yaml').unlink()
    with pytest.warns(BagWarning, match='no metadata.yaml'):
        reader = BagReader(bag_dir)
    assert reader.metadata is None and not reader.truncated
    assert reader.message_count == len(written)                     # the MCAP alone reads
    info = reindex(bag_dir)
    assert (bag_dir / 'metadata.yaml').read_text() == original        # byte for byte
    assert info == BagReader(bag_dir).metadata
    assert sorted(p.name for p in bag_dir.iterdir()) == ['metadata.yaml', 'sample_0.mcap']


def test_metadata_counts_disagreeing_with_the_file(sample_bag):
    bag_dir, _ = sample_bag
    path = bag_dir / 'metadata.yaml'
    path.write_text(path.read_text().replace('message_count: 334', 'message_count: 999', 1))
    with pytest.warns(BagWarning, match='999 messages'):
        reader = BagReader(bag_dir)
    assert reader.message_count == 334 and len(list(reader.messages())) == 334
    with pytest.raises(BagError) as err:
        BagReader(bag_dir, strict=True)
    assert 'tvc bag reindex' in single_line(err)
    reindex(bag_dir)
    assert BagReader(bag_dir, strict=True).metadata['message_count'] == 334


@pytest.mark.parametrize('content', [b'', b'\x89MCAP0\r\n', bytes(range(256)) * 40,
                                     b'\x89MCAP0\r\n' + random.Random(7).randbytes(3000)])
def test_unreadable_files_raise_bag_error(tmp_path, content):
    bag_dir = tmp_path / 'bad'
    bag_dir.mkdir()
    (bag_dir / 'bad_0.mcap').write_bytes(content)
    for call in (lambda: BagReader(bag_dir), lambda: reindex(bag_dir)):
        with pytest.raises(BagError) as err:
            call()
        reason = single_line(err)
        assert ('empty (0 bytes)' in reason) == (content == b'')


def test_missing_paths_raise_bag_error(tmp_path):
    with pytest.raises(BagError):
        BagReader(tmp_path / 'nothing')
    (tmp_path / 'dir').mkdir()
    with pytest.raises(BagError) as err:
        BagReader(tmp_path / 'dir')
    assert 'no .mcap file' in single_line(err)


def test_corrupt_chunk_in_a_complete_file_raises_bag_error(sample_bag):
    bag_dir, _ = sample_bag
    path = bag_dir / 'sample_0.mcap'
    with open(path, 'rb') as f:
        index = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    middle = index.chunk_start_offset + index.chunk_length // 2
    data[middle:middle + 16] = b'\xff' * 16
    path.write_bytes(bytes(data))
    reader = BagReader(bag_dir)
    with pytest.raises(BagError) as err:
        list(reader.messages())
    assert 'corrupt' in single_line(err)


def write_raw_mcap(path, encoding, schema_text):
    from mcap.writer import Writer
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2')
        sid = writer.register_schema('pkg/msg/Thing', encoding, schema_text.encode())
        cid = writer.register_channel('/thing', 'cdr', sid, {})
        writer.add_message(cid, log_time=5, publish_time=4, data=b'\x00\x01\x00\x00\x07\x00')
        writer.finish()


@pytest.mark.parametrize('encoding, text, problem', [
    ('protobuf', 'message Thing {}', 'cannot be decoded'),
    ('ros2msg', 'int32[[[ x\nfloat99 = y', None)])
def test_undecodable_schemas(tmp_path, encoding, text, problem):
    path = tmp_path / 'thing.mcap'
    write_raw_mcap(path, encoding, text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        reader = BagReader(path)
    assert (problem is None) == (not caught)
    assert reader.metadata is None and reader.bag_dir is None
    assert [(m.topic, m.type, m.log_time_ns, m.publish_time_ns) for m in reader.messages()] == [
        ('/thing', 'pkg/msg/Thing', 5, 4)]
    with pytest.raises(BagError) as err:
        list(reader.decoded())
    assert 'pkg/msg/Thing' in single_line(err) or '/thing' in single_line(err)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(['/a', '/b', '/tvc/c']),
                          st.integers(0, 2 ** 63 - 1), st.integers(0, 2 ** 63 - 1),
                          st.binary(max_size=300)), max_size=60),
       st.sampled_from([64, 1024, 1 << 20]))
def test_random_messages_round_trip_exactly(tmp_path, records, chunk_size):
    bag_dir = tmp_path / f'h{len(list(tmp_path.iterdir()))}'
    with BagWriter(bag_dir, chunk_size=chunk_size) as w:
        for topic in ('/a', '/b', '/tvc/c'):
            w.add_topic(topic, 'std_msgs/msg/String', RELIABLE)
        for topic, log_time, publish_time, data in records:
            w.write(topic, data, log_time_ns=log_time, publish_time_ns=publish_time)
    reader = BagReader(bag_dir, strict=True)
    got = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in reader.messages()]
    assert got == sorted(records, key=lambda r: r[1])              # stable: ties keep order
    with open(next(bag_dir.glob('*.mcap')), 'rb') as f:          # the order mcap's reader gives
        assert got == [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in
                       make_reader(f).iter_messages(log_time_order=True)]
    only_b = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in reader.messages('/b')]
    assert only_b == [r for r in sorted(records, key=lambda r: r[1]) if r[0] == '/b']
    assert reader.metadata['message_count'] == len(records)
    if records:
        assert reader.start_time_ns == min(r[1] for r in records)
        assert reader.end_time_ns == max(r[1] for r in records)
    shutil.rmtree(bag_dir)


def test_joint_state_arrays_of_a_malformed_message_is_one_bag_error(tmp_path):
    from tvc_core.cdr import JointStateEncoder
    with BagWriter(tmp_path / 'bad') as w:
        w.add_topic('/js', JS, SENSOR_DATA)
        w.write('/js', JointStateEncoder(['a']).encode(1, [1.0]), log_time_ns=1,
                publish_time_ns=1)
        w.write('/js', b'\x00\x01\x00\x00\x07\x00', log_time_ns=2, publish_time_ns=2)
    with pytest.raises(BagError) as err:
        joint_state_arrays(BagReader(tmp_path / 'bad'), '/js')
    assert 'log time 2 on /js' in single_line(err)


# -- an independent reader and writer: rosbags -------------------------------------------------

def test_rosbags_reads_our_bags_and_we_read_its(sample_bag, tmp_path):
    rosbag2 = pytest.importorskip('rosbags.rosbag2')
    from rosbags.typesys import get_typestore, Stores
    typestore = get_typestore(Stores.ROS2_JAZZY)
    bag_dir, written = sample_bag
    ours = BagReader(bag_dir)
    with rosbag2.Reader(bag_dir) as theirs:
        assert theirs.message_count == len(written) and theirs.start_time == ours.start_time_ns
        assert {c.topic: c.msgcount for c in theirs.connections} == {
            t.name: t.message_count for t in ours.topics}
        qos = {c.topic: c.ext.offered_qos_profiles for c in theirs.connections}
        assert [(q.depth, q.reliability.name.lower(), q.durability.name.lower())
                for q in qos['/diagnostics']] == [
            (p['depth'], p['reliability'], p['durability'])
            for p in offered_qos_profiles([RELIABLE, LATCHED])]
        read = [(c.topic, t, bytes(raw)) for c, t, raw in theirs.messages()]
        first = next(typestore.deserialize_cdr(raw, c.msgtype) for c, _, raw in theirs.messages()
                     if c.topic == '/tvc/motor/joint_states')
    assert sorted(read) == sorted((m.topic, m.log_time_ns, m.data) for m in ours.messages())
    assert first.name == joint_state(0)['name'] and first.header.stamp.sec == 100

    theirs_dir = tmp_path / 'theirs'
    with rosbag2.Writer(theirs_dir, version=9, storage_plugin=rosbag2.StoragePlugin.MCAP) as w:
        connection = w.add_connection('/js', JS, typestore=typestore,
                                      offered_qos_profiles=qos['/tvc/motor/joint_states'])
        msg_types = typestore.types
        for i in range(5):
            stamp = msg_types['builtin_interfaces/msg/Time'](sec=i, nanosec=7)
            header = msg_types['std_msgs/msg/Header'](stamp=stamp, frame_id='base')
            msg = msg_types[JS](header=header, name=['a', 'b'],
                                position=np.array([i, -i], float), velocity=np.array([]),
                                effort=np.array([0.5, 1.5]))
            w.write(connection, 1000 + i, typestore.serialize_cdr(msg, JS))
    reader = BagReader(theirs_dir, strict=True)
    assert reader.message_count == 5 and reader.metadata['message_count'] == 5
    assert yaml.safe_load(reader.topics[0].offered_qos_profiles) == offered_qos_profiles(
        SENSOR_DATA)
    stamps, names, pos, vel, eff = joint_state_arrays(reader, '/js')
    assert list(stamps) == [i * 10 ** 9 + 7 for i in range(5)] and list(names) == ['a', 'b']
    assert pos[:, 1].tolist() == [-i for i in range(5)] and np.isnan(vel).all()
    assert [m.message.header.frame_id for m in reader.decoded('/js')] == ['base'] * 5


def test_unchunked_mcap_reads_whole_and_cut_short(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / 'flat.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f, use_chunking=False)
        writer.start(profile='ros2')
        schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
        channel = writer.register_channel('/chatter', 'cdr', schema, {})
        for i in (3, 1, 2, 5, 4):                    # log times out of file order
            writer.add_message(channel, log_time=i, publish_time=i,
                               data=b'\x00\x01\x00\x00\x02\x00\x00\x00' + bytes([48 + i, 0]))
        writer.finish()
    reader = BagReader(path, strict=True)
    assert [m.log_time_ns for m in reader.messages()] == [1, 2, 3, 4, 5]
    assert [m.message.data for m in reader.decoded()] == ['1', '2', '3', '4', '5']
    data = path.read_bytes()
    cut = tmp_path / 'cut'
    cut.mkdir()
    # the five Message records are the last records before DataEnd: cut inside the fourth
    (cut / 'cut_0.mcap').write_bytes(data[:data.index(b'\x00\x01\x00\x00\x02\x00\x00\x005')])
    with pytest.warns(BagWarning, match='truncated'):
        reader = BagReader(cut)
    assert [m.log_time_ns for m in reader.messages()] == [1, 2, 3]
    assert reader.message_count == 3 and reader.start_time_ns == 1 and reader.end_time_ns == 3
    assert reindex(cut)['message_count'] == 3
    assert [m.log_time_ns for m in BagReader(cut, strict=True).messages()] == [1, 2, 3]
