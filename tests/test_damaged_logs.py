"""Damaged logs: what `tvc report`, `tvc replay` and `tvc bag` do with them.

Every command runs as a user runs it (a subprocess), so the exit status and stderr are the
user's: a bag that cannot be read ends with exit status 2 and exactly one line on stderr, never
a traceback; a bag cut short (a killed recorder) reads up to its last complete chunk, says so
and says how to repair it (`tvc bag reindex`).
"""

import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings

from mcap.reader import make_reader
from mcap.writer import Writer
import pytest

from tvc_core.bag import BagError, BagReader, BagWarning, BagWriter

from conftest import recorded_so_far, wait_until

CLI = [sys.executable, '-m', 'tvc_core.cli']
REPLAY = ('replay', '--rate', '100', '--start-delay', '0')


def tvc(*args, timeout=120):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


def tvc_all(*commands, timeout=120):
    """Run several tvc commands at once (they are independent); their CompletedProcesses."""
    procs = [subprocess.Popen(CLI + [str(a) for a in c], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in commands]
    done = []
    try:
        for c, p in zip(commands, procs):
            out, err = p.communicate(timeout=timeout)
            done.append(subprocess.CompletedProcess(c, p.returncode, out, err))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return done


def one_line_error(proc, *fragments):
    """Assert exit status 2 and one error line on stderr (no traceback); return the line."""
    assert 'Traceback' not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, (proc.args, proc.returncode, proc.stderr)
    assert len(lines) == 1, (proc.args, proc.stderr)
    assert re.match(r'tvc \w+: error: \S', lines[0]), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def no_traceback_ok(proc):
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.returncode == 0, (proc.args, proc.returncode, proc.stderr)


def replayed(proc):
    match = re.search(r'replayed (\d+) messages', proc.stdout)
    assert match, proc.stdout
    return int(match.group(1))


def read_quietly(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        return BagReader(path, **kw)


# -- a tvc sim bag and damaged copies of it ------------------------------------------------

@pytest.fixture(scope='module')
def sim(tmp_path_factory):
    """A 2 s `tvc sim --out` bag: its directory, MCAP bytes, chunk spans and full report."""
    out = tmp_path_factory.mktemp('sim') / 'run'
    proc = tvc('sim', '--scenario', 'robust', '--duration', '2', '--out', out, '--json')
    assert proc.returncode == 0, proc.stderr
    mcap = out / 'run_0.mcap'
    with open(mcap, 'rb') as f:
        summary = make_reader(f).get_summary()
        f.seek(-37, os.SEEK_END)
        summary_start = int.from_bytes(f.read(18)[9:17], 'little')
    chunks = sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
                    for c in summary.chunk_indexes)
    assert len(chunks) >= 6 and chunks[-1][1] < summary_start
    report = tvc('report', '--json', out)
    assert report.returncode == 0, report.stderr
    full = json.loads(report.stdout)
    assert full['samples'] == 2001 and full['warnings'] == [] and not full['truncated']
    return {'dir': out, 'data': mcap.read_bytes(), 'chunks': chunks,
            'summary_start': summary_start, 'report': full,
            'metadata': (out / 'metadata.yaml').read_text()}


def damaged_bag(root, name, content, metadata=None):
    bag_dir = root / name
    bag_dir.mkdir()
    (bag_dir / f'{name}_0.mcap').write_bytes(content)
    if metadata is not None:
        (bag_dir / 'metadata.yaml').write_text(metadata)
    return bag_dir


def rewrite_schema(source, target, type_name, encoding=None, text=None):
    """Copy an MCAP (messages and metadata), changing the encoding or text of one schema."""
    with open(source, 'rb') as f, open(target, 'wb') as g:
        reader, writer = make_reader(f), Writer(g)
        writer.start(profile='ros2', library='test')
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                changed = schema.name == type_name
                schemas[schema.id] = writer.register_schema(
                    schema.name, encoding if changed and encoding else schema.encoding,
                    text.encode() if changed and text is not None else schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    dict(channel.metadata))
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
        writer.finish()


# -- unreadable bags: one line, exit status 2, for report, replay and bag info ------------

UNREADABLE = {
    # name: (the MCAP made from the sim bag's bytes, with metadata.yaml, what the error says)
    'cut_in_header': (lambda s: s['data'][:20], False, 'is not a readable MCAP file'),
    'cut_in_first_chunk': (lambda s: s['data'][:s['chunks'][0][0] + 5000], False,
                           'cut short before its first complete chunk'),
    'cut_at_end_of_first_chunk': (lambda s: s['data'][:s['chunks'][0][1] - 1], True,
                                  'cut short before its first complete chunk'),
    'zero_length': (lambda s: b'', True, 'is empty (0 bytes)'),
    'random_bytes': (lambda s: random.Random(4).randbytes(20000), False,
                     'is not an MCAP file'),
    'random_after_magic': (lambda s: s['data'][:8] + random.Random(5).randbytes(20000), True,
                           'is not a readable MCAP file'),
}


@pytest.mark.parametrize('case', sorted(UNREADABLE))
def test_unreadable_bag_is_one_line_and_status_2(sim, tmp_path, case):
    make, with_metadata, reason = UNREADABLE[case]
    bag_dir = damaged_bag(tmp_path, case, make(sim),
                          sim['metadata'] if with_metadata else None)
    for proc in tvc_all(('report', bag_dir), REPLAY + (bag_dir,),
                        ('bag', 'info', '--json', bag_dir)):
        line = one_line_error(proc, reason)
        assert proc.stdout == ''
        assert str(bag_dir) in line


def test_missing_bag_and_directory_without_bag(tmp_path):
    empty = tmp_path / 'nobag'
    empty.mkdir()
    (empty / 'notes.txt').write_text('no bag here')
    missing = tmp_path / 'missing'
    procs = tvc_all(*[c + (p,) for p in (empty, missing)
                      for c in (('report', '--json'), REPLAY, ('bag', 'info'),
                                ('bag', 'reindex'))])
    for proc in procs[:4]:
        one_line_error(proc, 'no .mcap file in', str(empty))
    for proc in procs[4:]:
        one_line_error(proc, str(missing), 'does not exist')
    assert sorted(p.name for p in empty.iterdir()) == ['notes.txt']      # nothing written
    assert not missing.exists()


# -- bags cut short: readable up to the last complete chunk ---------------------------------

CUT_SHORT = {
    # name: (cut offset from the sim bag, with the (now stale) metadata.yaml)
    'cut_between_chunks': (lambda s: s['chunks'][2][1], False),
    'cut_in_a_later_chunk': (lambda s: s['chunks'][3][0] + 1000, True),
    'cut_in_the_middle': (lambda s: len(s['data']) // 2, False),
    'cut_in_summary': (lambda s: s['summary_start'] + 100, False),
    'cut_before_the_footer': (lambda s: len(s['data']) - 10, True),
}


@pytest.mark.parametrize('case', sorted(CUT_SHORT))
def test_cut_short_bag_reads_its_complete_chunks(sim, tmp_path, case):
    cut, with_metadata = CUT_SHORT[case]
    cut = cut(sim)
    bag_dir = damaged_bag(tmp_path, case, sim['data'][:cut],
                          sim['metadata'] if with_metadata else None)
    complete = sum(1 for _, end in sim['chunks'] if end <= cut)
    reader = read_quietly(bag_dir)
    assert reader.truncated and reader.message_count > 0
    count = reader.message_count
    report, replay, info = tvc_all(('report', '--json', bag_dir), REPLAY + (bag_dir,),
                                   ('bag', 'info', '--json', bag_dir))
    repair = f'tvc bag reindex {bag_dir}'

    no_traceback_ok(report)
    obj = json.loads(report.stdout)
    assert obj['truncated'] is True
    assert 'cut short' in obj['warnings'][0] and repair in obj['warnings'][0]
    if complete < len(sim['chunks']):
        assert 0 < obj['samples'] < sim['report']['samples']
    else:                                   # only the summary is lost: all the data reads
        assert obj['samples'] == sim['report']['samples']
        assert obj['channels'] == sim['report']['channels']

    no_traceback_ok(replay)
    assert replayed(replay) == count
    assert 'truncated' in replay.stderr and repair in replay.stderr

    no_traceback_ok(info)
    described = json.loads(info.stdout)
    assert described['truncated'] is True and described['message_count'] == count
    assert described['repair'] == repair
    assert any('truncated' in p and f'from {complete} complete chunks' in p
               for p in described['problems'])
    assert described['metadata_yaml'] is with_metadata
    assert sum(t['message_count'] for t in described['topics']) == count


def test_report_of_a_cut_short_sim_bag_then_reindex(sim, tmp_path):
    """The issue's case: `tvc sim --out`, MCAP cut in the middle, metadata.yaml gone."""
    bag_dir = tmp_path / 'cut'
    shutil.copytree(sim['dir'], bag_dir)
    mcap = bag_dir / 'cut_0.mcap'
    (bag_dir / 'run_0.mcap').rename(mcap)
    with open(mcap, 'r+b') as f:
        f.truncate(len(sim['data']) // 2)
    (bag_dir / 'metadata.yaml').unlink()

    as_json, as_text = tvc_all(('report', '--json', bag_dir), ('report', bag_dir))
    no_traceback_ok(as_json)
    obj = json.loads(as_json.stdout)                   # stdout is exactly one JSON object
    cut_short = [w for w in obj['warnings'] if 'cut short' in w]
    assert cut_short and f'tvc bag reindex {bag_dir}' in cut_short[0]
    assert obj['truncated'] is True
    assert 0 < obj['samples'] < sim['report']['samples']
    assert obj['channels'] != sim['report']['channels']
    assert set(obj['channels']) == set(sim['report']['channels'])
    no_traceback_ok(as_text)
    assert 'settling_time_s' in as_text.stdout
    assert re.search(r'^warning: the bag was cut short.*tvc bag reindex', as_text.stdout, re.M)

    fixed = tvc('bag', 'reindex', bag_dir)
    no_traceback_ok(fixed)
    assert 'repaired' in fixed.stdout and 'cut_0.mcap.damaged' in fixed.stdout
    assert 'it was missing' in fixed.stdout
    assert (bag_dir / 'cut_0.mcap.damaged').stat().st_size == len(sim['data']) // 2
    again = tvc('report', '--json', bag_dir)
    no_traceback_ok(again)
    repaired = json.loads(again.stdout)
    assert repaired['truncated'] is False
    assert repaired['warnings'] == [w for w in obj['warnings'] if 'cut short' not in w
                                    and 'truncated' not in w]      # what the data itself lacks
    assert repaired['samples'] == obj['samples'] and repaired['channels'] == obj['channels']


# -- a missing metadata.yaml ---------------------------------------------------------------

def test_missing_metadata_reads_from_the_mcap_alone(sim, tmp_path):
    bag_dir = tmp_path / 'nometa'
    bag_dir.mkdir()
    (bag_dir / 'nometa_0.mcap').write_bytes(sim['data'])
    report, replay, info = tvc_all(('report', '--json', bag_dir), REPLAY + (bag_dir,),
                                   ('bag', 'info', bag_dir))
    no_traceback_ok(report)
    obj = json.loads(report.stdout)
    assert obj['truncated'] is False and obj['channels'] == sim['report']['channels']
    assert len(obj['warnings']) == 1
    assert 'no metadata.yaml' in obj['warnings'][0]
    assert 'from the MCAP alone' in obj['warnings'][0]
    assert f'tvc bag reindex {bag_dir}' in obj['warnings'][0]
    no_traceback_ok(replay)
    assert replayed(replay) == 12207 and 'from the MCAP alone' in replay.stderr
    no_traceback_ok(info)
    assert re.search(r'^Messages: +12207$', info.stdout, re.M)
    assert re.search(r'^metadata.yaml: +missing$', info.stdout, re.M)
    assert re.search(r'^Truncated: +no$', info.stdout, re.M)

    fixed = tvc('bag', 'reindex', bag_dir)
    no_traceback_ok(fixed)
    assert 'repaired' not in fixed.stdout and 'it was missing' in fixed.stdout
    assert (bag_dir / 'metadata.yaml').read_text() == sim['metadata'].replace('run_0', 'nometa_0')
    info = tvc('bag', 'info', '--json', bag_dir)
    no_traceback_ok(info)
    assert json.loads(info.stdout)['problems'] == []


def test_bag_info_of_an_intact_bag_is_like_ros2_bag_info(sim):
    text, as_json = tvc_all(('bag', 'info', sim['dir']), ('bag', 'info', '--json', sim['dir']))
    no_traceback_ok(text)
    assert text.stderr == ''
    for pattern in (r'^Files: +run_0\.mcap$', r'^Storage id: +mcap$', r'^ROS Distro: +jazzy$',
                    r'^Duration: +2\.000000000s$', r'^Start: .*\(1\d{9}\.\d{9}\)$',
                    r'^Stamps start: +0\.000000000 s of simulation time', r'^Messages: +12207$',
                    r'Topic: /tvc/reference +\| Type: trajectory_msgs/msg/JointTrajectory \| '
                    r'Count: 201 \| Serialization Format: cdr$',
                    r'^Truncated: +no$', r'^Problems: +none$'):
        assert re.search(pattern, text.stdout, re.M), pattern
    obj = json.loads(as_json.stdout)
    assert obj['message_count'] == 12207 and obj['truncated'] is False
    # dated by the wall clock when the simulation ran; the stamps keep simulation time
    offset = obj['log_time_offset_ns']
    assert offset > 1.7e18 and obj['start_ns'] == offset
    assert obj['end_ns'] - offset == obj['duration_ns'] == 2_000_000_000
    assert {t['name']: t['message_count'] for t in obj['topics']}['/tvc/sim/joint_states'] == 2001
    assert obj['problems'] == [] and obj['repair'] is None and obj['metadata_yaml'] is True


# -- unknown or broken schemas, and bags without the topics a report needs ------------------

def write_single_topic(path, encoding, text, topic='/tvc/sim/joint_states',
                       type_name='sensor_msgs/msg/JointState'):
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2')
        sid = writer.register_schema(type_name, encoding, text.encode())
        cid = writer.register_channel(topic, 'cdr', sid, {})
        writer.add_message(cid, log_time=5, publish_time=4, data=b'\x00\x01\x00\x00\x07\x00')
        writer.finish()


@pytest.mark.parametrize('encoding, text, problem', [
    ('protobuf', 'message JointState {}', "encoding 'protobuf'"),
    ('ros2msg', 'int32[[[ x\nfloat99 = y', 'cannot parse the ros2msg schema')])
def test_single_topic_with_an_unusable_schema(tmp_path, encoding, text, problem):
    bag_dir = tmp_path / 'thing'
    bag_dir.mkdir()
    write_single_topic(bag_dir / 'thing_0.mcap', encoding, text)
    report, replay, info = tvc_all(('report', bag_dir), REPLAY + (bag_dir,),
                                   ('bag', 'info', '--json', bag_dir))
    one_line_error(report, 'no message on /tvc/reference')
    one_line_error(replay, 'no topic can be replayed', problem)
    no_traceback_ok(info)
    assert any(problem in p for p in json.loads(info.stdout)['problems'])


def test_reference_schema_that_does_not_parse(sim, tmp_path):
    bag_dir = tmp_path / 'refschema'
    bag_dir.mkdir()
    rewrite_schema(sim['dir'] / 'run_0.mcap', bag_dir / 'refschema_0.mcap',
                   'trajectory_msgs/msg/JointTrajectory', text='int32[[[ x\nfloat99 = y')
    shutil.copy(sim['dir'] / 'metadata.yaml', bag_dir / 'metadata.yaml')
    report, replay, info, only = tvc_all(
        ('report', '--json', bag_dir), REPLAY + (bag_dir,), ('bag', 'info', '--json', bag_dir),
        REPLAY + (bag_dir, '--topics', '/tvc/reference'))
    # the rosidl parser prints its own complaint to stderr: it must not reach the user
    one_line_error(report, 'cannot parse the ros2msg schema of '
                   'trajectory_msgs/msg/JointTrajectory on /tvc/reference')
    no_traceback_ok(replay)                    # the other topics replay
    assert replayed(replay) == 12207 - 201
    assert '/tvc/reference not replayed' in replay.stderr
    one_line_error(only, 'cannot parse the ros2msg schema')
    no_traceback_ok(info)
    assert any('cannot parse the ros2msg schema' in p
               for p in json.loads(info.stdout)['problems'])


def test_joint_state_schema_not_ros2msg_still_reports_with_a_warning(sim, tmp_path):
    bag_dir = tmp_path / 'jsschema'
    bag_dir.mkdir()
    rewrite_schema(sim['dir'] / 'run_0.mcap', bag_dir / 'jsschema_0.mcap',
                   'sensor_msgs/msg/JointState', encoding='protobuf')
    report, replay = tvc_all(('report', '--json', bag_dir), REPLAY + (bag_dir,))
    no_traceback_ok(report)
    obj = json.loads(report.stdout)
    assert obj['channels'] == sim['report']['channels']       # the CDR itself is intact
    assert any('read as standard sensor_msgs/msg/JointState CDR' in w for w in obj['warnings'])
    no_traceback_ok(replay)
    assert replayed(replay) == 201                            # only /tvc/reference is usable
    assert "/tvc/sim/joint_states not replayed" in replay.stderr


def test_bag_without_the_topics_a_report_needs(tmp_path):
    bag_dir = tmp_path / 'diag'
    with BagWriter(bag_dir) as w:
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for i in range(20):
            status = {'name': 'x', 'message': 'ok', 'values': []}
            w.write_message('/diagnostics', {'status': [status]},
                            log_time_ns=i * 10 ** 7, publish_time_ns=i * 10 ** 7)
    report, as_json, replay, info = tvc_all(('report', bag_dir), ('report', '--json', bag_dir),
                                            REPLAY + (bag_dir,), ('bag', 'info', bag_dir))
    for proc in (report, as_json):
        one_line_error(proc, 'no message on /tvc/sim/joint_states or /tvc/nozzle/joint_states',
                       'nothing to report')
        assert proc.stdout == ''
    no_traceback_ok(replay)
    assert replayed(replay) == 20
    no_traceback_ok(info)
    assert 'Topic: /diagnostics | Type: diagnostic_msgs/msg/DiagnosticArray | Count: 20' \
        in info.stdout


# -- a recorder killed with SIGKILL --------------------------------------------------------

PUBLISHER = textwrap.dedent('''
    import sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('tvc_test_publisher')
    pub = node.create_publisher(JointState, sys.argv[1],
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    msg = JointState(name=['p_nozzle_joint'])
    count = 0
    def tick():
        global count
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.position = [float(count)]
        pub.publish(msg)
        count += 1
    node.create_timer(0.001, tick)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
''')


def test_recorder_killed_with_sigkill(tmp_path):
    bag_dir = tmp_path / 'killed'
    topic = '/tvc_test/killed/joint_states'
    publisher = subprocess.Popen([sys.executable, '-c', PUBLISHER, topic, '20'],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = open(tmp_path / 'recorder.log', 'w+', encoding='utf-8')
    recorder = subprocess.Popen([sys.executable, '-m', 'tvc_bringup.recorder', '--ros-args',
                                 '-p', f'output:={bag_dir}', '-p', f'topics:=["{topic}"]'],
                                stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 15
        first = 0
        while time.monotonic() < deadline and not first:     # until a chunk is complete
            assert recorder.poll() is None, (tmp_path / 'recorder.log').read_text()
            time.sleep(0.1)
            try:
                first = read_quietly(bag_dir).message_count
            except BagError:
                pass
        assert first, 'the recorder wrote no complete chunk in 15 s'
        # more chunks, one open: until the bag has a later one (a chunk every flush period)
        wait_until(lambda: recorded_so_far(bag_dir) > first, 30.0,
                   'the recorder wrote no second chunk', interval_s=0.1)
        os.kill(recorder.pid, signal.SIGKILL)
        assert recorder.wait(timeout=10) == -signal.SIGKILL
    finally:
        for proc in (recorder, publisher):
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
        log.close()
    assert not (bag_dir / 'metadata.yaml').exists()

    reader = read_quietly(bag_dir)
    assert reader.truncated and reader.message_count > first
    messages = list(reader.decoded())
    count = len(messages)
    assert count == reader.message_count
    positions = [m.message.position[0] for m in messages]
    assert positions == sorted(positions) and len(set(positions)) == count   # in order, once
    data = [m.data for m in messages]

    info, report, replay = tvc_all(('bag', 'info', '--json', bag_dir), ('report', bag_dir),
                                   ('replay', bag_dir, '--rate', '10', '--start-delay', '0'))
    no_traceback_ok(info)
    described = json.loads(info.stdout)
    assert described['truncated'] is True and described['message_count'] == count
    assert described['repair'] == f'tvc bag reindex {bag_dir}'
    assert described['topics'] == [{'name': topic, 'type': 'sensor_msgs/msg/JointState',
                                    'serialization_format': 'cdr', 'message_count': count}]
    # the topics are not the suite's: report says so in one line, and that the bag was cut
    one_line_error(report, 'nothing to report', 'cut short')
    no_traceback_ok(replay)
    assert replayed(replay) == count
    assert 'truncated' in replay.stderr

    fixed = tvc('bag', 'reindex', bag_dir)
    no_traceback_ok(fixed)
    assert 'repaired' in fixed.stdout and 'killed_0.mcap.damaged' in fixed.stdout
    repaired = BagReader(bag_dir, strict=True)              # no problem left at all
    assert not repaired.truncated and repaired.problems == []
    assert [m.data for m in repaired.messages()] == data
    meta = repaired.metadata
    assert meta['message_count'] == count == repaired.message_count
    assert [(t['topic_metadata']['name'], t['message_count'])
            for t in meta['topics_with_message_count']] == [(topic, count)]
    assert meta['files'][0]['message_count'] == count
    assert meta['duration']['nanoseconds'] == messages[-1].log_time_ns - messages[0].log_time_ns
