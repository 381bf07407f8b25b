"""Live plots (issue #11): ``tvc view`` serves the topics over the Foxglove WebSocket protocol.

A WebSocket client speaks the protocol as the Foxglove app does (the SDK's subprotocol
``foxglove.sdk.v1``): it reads the advertised channels, subscribes, and decodes the binary
message frames (opcode 1, subscription id, timestamp, CDR payload) with the advertised
``ros2msg`` schema, while ``tvc replay`` plays a tvc sim bag into the graph.
"""

import json
from pathlib import Path
import re
import struct
import subprocess
import sys
import time

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
import pytest
from websockets.sync.client import connect

from tvc_core.bag import BagReader
from tvc_core.cdr import decode_joint_state
from tvc_core.recorded_run import write_run
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

from conftest import wait_until

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01


def subscribe(ws, channel_id):
    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
        {'id': channel_id, 'channelId': channel_id}]}))


TOPICS_IN_BAG = 7


def resume_replay(topics):
    """Resume the paused replay once the viewer's subscriptions to ``topics`` are in the graph
    (its DDS match: what is published before it is not seen)."""
    import rclpy
    from std_srvs.srv import Trigger
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('resume_replay', context=ctx)
        client = node.create_client(Trigger, '/tvc_replay/resume')
        assert client.wait_for_service(timeout_sec=30.0)
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        wait_until(lambda: all(node.count_subscribers(t) for t in topics), 60.0, lambda: (
            'the viewer subscribes only to '
            f'{[t for t in topics if node.count_subscribers(t)]} of {topics}'),
            step=lambda: executor.spin_once(timeout_sec=0.05))
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done() and future.result().success
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def tvc(*args):
    return subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_tvc_view_serves_live_messages_a_foxglove_client_decodes(tmp_path):
    sc = scenario('step')
    write_run(simulate(sc.channels, duration_s=1.0, seed=0, scenario='step'),
              str(tmp_path / 'bag'), sc.channels)
    samples = [decode_joint_state(m.data) for m in
               BagReader(tmp_path / 'bag').messages('/tvc/nozzle/joint_states')]
    recorded = {tuple(sample[3]) for sample in samples}
    port_file = tmp_path / 'port'
    view = tvc('view', '--port', '0', '--port-file', str(port_file), '--max-rate', '0')
    replay = None
    try:
        end = time.monotonic() + 60
        while not port_file.is_file() and view.poll() is None and time.monotonic() < end:
            time.sleep(0.1)
        assert port_file.is_file(), view.communicate()[1][-2000:]
        port = int(port_file.read_text())
        channels, got = {}, {}
        with connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                     max_size=None) as ws:
            # paused until the viewer serves every topic of the bag (its discovery, on a busy
            # machine, can take seconds; what is published before it subscribes is not seen)
            replay = tvc('replay', str(tmp_path / 'bag'), '-p', '--start-delay', '0',
                         '--disable-keyboard-controls')
            resumed = False
            end = time.monotonic() + 60
            ended = None           # when the replay was seen to end
            while time.monotonic() < end:
                if ended is None and replay.poll() is not None:
                    ended = time.monotonic()
                # once it has ended, until the bag's last sample is through the viewer (a busy
                # viewer is behind), or 10 s (it may have been one of those lost)
                last_in = any(decode_joint_state(payload)[0] == samples[-1][0]
                              for _, payload in got.get('/tvc/nozzle/joint_states', [])[-1:])
                if ended is not None and (last_in or time.monotonic() > ended + 10.0):
                    break
                try:
                    frame = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op['op'] == 'serverInfo':
                        assert op['name'] == 'tvc-hil'
                    for c in op.get('channels', []) if op['op'] == 'advertise' else []:
                        channels[c['id']] = c
                        subscribe(ws, c['id'])
                    if not resumed and len(channels) == TOPICS_IN_BAG:
                        resume_replay([c['topic'] for c in channels.values()])
                        resumed = True
                    unknown = re.match(r'Unknown channel ID: (\d+)', op.get('message', ''))
                    if op['op'] == 'status' and unknown:
                        # the SDK can answer a subscription sent at once after the advertise
                        # before it knows the channel itself: ask again, as a client would
                        time.sleep(0.1)
                        subscribe(ws, int(unknown.group(1)))
                    continue
                opcode, sub, stamp_ns = struct.unpack_from('<BIQ', frame)
                assert opcode == MESSAGE_DATA
                got.setdefault(channels[sub]['topic'], []).append((stamp_ns, frame[13:]))
    finally:
        for proc in (replay, view):
            if proc is not None and proc.poll() is None:
                proc.send_signal(2)
                proc.wait(timeout=30)
    by_topic = {c['topic']: c for c in channels.values()}
    nozzle = by_topic['/tvc/nozzle/joint_states']
    assert (nozzle['encoding'], nozzle['schemaEncoding'], nozzle['schemaName']) == \
        ('cdr', 'ros2msg', 'sensor_msgs/msg/JointState')
    live = got['/tvc/nozzle/joint_states']
    assert len(live) >= 900                             # of the 1001 the bag replays
    for _, payload in live:
        _, _, names, positions, *_ = decode_joint_state(payload)
        assert names == ('pitch_nozzle_joint', 'yaw_nozzle_joint')
        assert tuple(positions) in recorded             # the very samples of the bag
    # the reference decodes with the advertised schema, as Foxglove's ROS 2 reader does
    ref = by_topic['/tvc/reference']
    decoder = DecoderFactory().decoder_for('cdr', Schema(
        id=1, name=ref['schemaName'], encoding=ref['schemaEncoding'],
        data=ref['schema'].encode()))
    point = decoder(got['/tvc/reference'][-1][1])
    assert list(point.joint_names) == ['pitch_nozzle_joint', 'yaw_nozzle_joint']
    assert point.points[0].positions[0] == pytest.approx(0.017453, abs=1e-5)   # the 1 deg step
    assert 'ws://127.0.0.1:' in view.stderr.read() + view.stdout.read()


def test_the_layouts_are_current():
    from tvc_core.layouts import foxglove_layout, plotjuggler_layout
    assert json.loads((ROOT / 'docs' / 'foxglove' / 'tvc.json').read_text()) == \
        foxglove_layout()
    assert (ROOT / 'docs' / 'plotjuggler' / 'tvc.xml').read_text() == plotjuggler_layout()
