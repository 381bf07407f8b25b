"""The network boundary of a rig: loopback means loopback, and SUBNET opens it on purpose.

* The profile each DDS mode gets (tvc_ros.runner.ros_environment) and the two profiles' content.
* The sockets of a running rig -- every node, the recorder, the CANopen driver with its bus and
  drives, ``tvc view``'s Foxglove server, ``tvc hil`` itself and ``tvc replay`` -- listed from
  /proc while it runs: in the default mode every one of them is bound to 127.0.0.1.
* A second host, emulated by a second network namespace joined to the rig's by a veth pair
  (two namespaces, so that nothing, not even the SUBNET control's multicast, can reach this
  machine's real interfaces): with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and the rig's
  address as its static peer it discovers nothing of a default rig and none of its commands
  reaches the bag; a rig started with ``SUBNET`` (the control, showing the test can fail) it
  discovers and hears. Skipped, with the reason, where network namespaces are not permitted.
"""

import json
import os
from pathlib import Path
import shutil
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest

from tvc_core.bag import BagReader
from tvc_core.cdr import peek_header
from tvc_ros.runner import (dds_scope, FASTDDS_PROFILE, FASTDDS_SUBNET_PROFILE, LOOPBACK, OPEN,
                            ros_environment)

from sockets import is_loopback, sockets_of

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'
RANGE, PROFILE = 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE'
RIG_NODES = {'tvc_plant', 'tvc_controller', 'tvc_autopilot', 'tvc_recorder'}
# topics only the rig publishes (the bench host itself has the motor's two)
RIG_TOPICS = {'/tvc/nozzle/joint_states', '/tvc/reference', '/tvc/controller/state',
              '/tvc/sim/joint_states', '/diagnostics'}


# ---- the profile of each mode ------------------------------------------------------------------
@pytest.mark.parametrize('given, profile, discovery_range', [
    ({}, FASTDDS_PROFILE, 'SYSTEM_DEFAULT'),
    ({RANGE: 'LOCALHOST'}, FASTDDS_PROFILE, 'SYSTEM_DEFAULT'),
    ({RANGE: 'SUBNET'}, FASTDDS_SUBNET_PROFILE, 'SUBNET'),
    ({RANGE: 'SYSTEM_DEFAULT'}, FASTDDS_SUBNET_PROFILE, 'SYSTEM_DEFAULT'),
    ({RANGE: 'OFF'}, FASTDDS_PROFILE, 'OFF'),
    ({PROFILE: '/elsewhere/mine.xml'}, '/elsewhere/mine.xml', 'LOCALHOST'),
    ({PROFILE: FASTDDS_PROFILE}, FASTDDS_PROFILE, 'SYSTEM_DEFAULT'),
])
def test_each_mode_gets_its_profile_and_a_child_keeps_it(given, profile, discovery_range):
    env = ros_environment(dict(given))
    assert env[PROFILE] == profile and env[RANGE] == discovery_range
    assert ros_environment(dict(env)) == env          # a child started with it keeps it


def test_the_scope_says_what_a_mode_exposes():
    assert dds_scope(ros_environment({})) == LOOPBACK
    assert dds_scope(ros_environment({RANGE: 'SUBNET'})) == OPEN
    assert dds_scope({PROFILE: '/elsewhere/mine.xml'}) == OPEN        # the user's to judge


def test_another_middleware_keeps_its_own_range():
    env = ros_environment({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'})
    assert env == {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp', RANGE: 'LOCALHOST'}


def _xml(path):
    return ET.parse(path).getroot()


def _strip(element):
    """An element as comparable text, without the transports."""
    return ET.tostring(element).decode()


def test_the_loopback_profile_has_loopback_transports_only():
    root = _xml(FASTDDS_PROFILE)
    descriptors = root.findall(f'.//{NS}transport_descriptor')
    kinds = {d.findtext(f'{NS}type'): d for d in descriptors}
    # no shared memory: Fast DDS offers it to every process of the host, and an outside
    # reader on it stalls the loop's writers (tests/test_outside_readers.py)
    assert set(kinds) == {'UDPv4'}
    assert [a.text for a in kinds['UDPv4'].iter(f'{NS}address')] == ['127.0.0.1']
    rtps = root.find(f'.//{NS}participant/{NS}rtps')
    assert rtps.findtext(f'{NS}useBuiltinTransports') == 'false'
    assert [t.text for t in rtps.iter(f'{NS}transport_id')] == [
        d.findtext(f'{NS}transport_id') for d in descriptors]
    builtin = rtps.find(f'{NS}builtin')
    assert builtin.find(f'{NS}metatrafficMulticastLocatorList') is None
    for what in ('metatrafficUnicastLocatorList', 'initialPeersList'):
        assert [a.text for a in builtin.find(f'{NS}{what}').iter(f'{NS}address')] == [
            '127.0.0.1'], what


def test_both_profiles_have_the_same_timings():
    loop, subnet = _xml(FASTDDS_PROFILE), _xml(FASTDDS_SUBNET_PROFILE)
    for path in (f'.//{NS}discovery_config', f'.//{NS}data_writer'):
        assert _strip(loop.find(path)) == _strip(subnet.find(path)), path
    assert subnet.find(f'.//{NS}transport_descriptors') is None     # Fast DDS's own


# ---- the sockets of a running rig --------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _watch(proc, pids_file=None, extra_pids=()):
    """The sockets ``proc`` and the processes of its ``pids.json`` held while it ran, each with
    the name of its process."""
    names = {proc.pid: 'parent', **{p: 'parent' for p in extra_pids}}
    seen = {}
    while proc.poll() is None:
        if pids_file is not None:
            try:
                for name, pids in json.loads(Path(pids_file).read_text()).items():
                    names.update({p: name for p in pids})
            except (OSError, ValueError):
                pass
        for s in sockets_of(list(names)):
            seen[(names[s.pid], s.proto, s.address, s.port)] = s
        time.sleep(0.1)
    return seen


def _tvc(*args, **kwargs):
    return subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def _rig_sockets(out, *extra):
    proc = _tvc('hil', '--scenario', 'robust', '--duration', '2', '--out', str(out), '--json',
                *extra)
    seen = _watch(proc, out / 'pids.json')
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-3000:]
    return seen


@pytest.fixture(scope='module')
def plant_rig(tmp_path_factory):
    out = tmp_path_factory.mktemp('sockets') / 'plant'
    return out, _rig_sockets(out, '--foxglove', str(_free_port()))


def _assert_loopback_only(seen, expected_processes):
    names = {name for name, *_ in seen}
    assert expected_processes <= names, f'no socket seen of {expected_processes - names}'
    exposed = [f'{name}: {s}' for (name, *_), s in seen.items() if not is_loopback(s)]
    assert not exposed, exposed
    print(f'\nMEASURED {len(seen)} sockets of {len(names)} processes, every one on loopback')


def test_every_socket_of_a_default_rig_is_on_loopback(plant_rig):
    _, seen = plant_rig
    _assert_loopback_only(seen, RIG_NODES | {'tvc_view', 'parent'})
    # the Foxglove server listens, on loopback too
    assert any(name == 'tvc_view' and s.listening for (name, *_), s in seen.items())


def test_every_socket_of_a_canopen_rig_is_on_loopback(tmp_path):
    seen = _rig_sockets(tmp_path / 'canopen', '--drive', 'canopen', '--startup', '6')
    _assert_loopback_only(seen, {'tvc_canopen_driver', 'tvc_can_bus', 'tvc_sim_drive',
                                 'tvc_controller', 'tvc_recorder'})


def test_every_socket_of_a_replay_is_on_loopback(plant_rig):
    out, _ = plant_rig
    proc = _tvc('replay', str(out), '--playback-duration', '1', '--start-delay', '0.5')
    seen = _watch(proc)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr[-3000:]
    _assert_loopback_only(seen, {'parent'})


# ---- a second host -----------------------------------------------------------------------------
RIG_ADDRESS, PEER_ADDRESS = '10.213.0.1', '10.213.0.2'
PEER_SCRIPT = r'''
import json, sys, time
import rclpy
from sensor_msgs.msg import JointState
from tvc_ros.qos import topic_qos
seconds = float(sys.argv[1])
rclpy.init()
node = rclpy.create_node('bench_host')
heard = {'samples': 0}
node.create_subscription(JointState, '/tvc/motor/joint_states',
                         lambda m: heard.__setitem__('samples', heard['samples'] + 1),
                         topic_qos('/tvc/motor/joint_states'))
pub = node.create_publisher(JointState, '/tvc/motor/torque_command',
                            topic_qos('/tvc/motor/torque_command'))
nodes, topics, sent = set(), set(), 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.005)
    pub.publish(JointState(name=['pitch_motor_joint', 'yaw_motor_joint'], effort=[0.0, 0.0]))
    sent += 1
    nodes |= {n for n, _ in node.get_node_names_and_namespaces()}
    topics |= {t for t, _ in node.get_topic_names_and_types()}
print(json.dumps({'nodes': sorted(nodes - {'bench_host'}), 'topics': sorted(topics),
                  'samples': heard['samples'], 'sent': sent}))
node.destroy_node()
rclpy.shutdown()
'''


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


def _namespaces_refused() -> str:
    """Why two network namespaces cannot be made here ('' if they can)."""
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    probe = f'tvc-probe-{os.getpid()}'
    made = _ip('netns', 'add', probe, check=False)
    if made.returncode != 0:
        return f'ip netns add refused: {made.stderr.strip() or made.returncode}'
    _ip('netns', 'del', probe, check=False)
    return ''


@pytest.fixture
def two_hosts():
    """Two network namespaces, the rig's and a bench host's, joined by a veth pair and nothing
    else: no route leaves either, and multicast goes over the pair only."""
    refused = _namespaces_refused()
    if refused:
        pytest.skip(f'a second host needs network namespaces: {refused}')
    rig, peer = f'tvc-rig-{os.getpid()}', f'tvc-host-{os.getpid()}'
    try:
        _ip('netns', 'add', rig)
        _ip('netns', 'add', peer)
        _ip('link', 'add', 'tvcrig0', 'netns', rig, 'type', 'veth', 'peer', 'name', 'tvchost0',
            'netns', peer)
        for ns, dev, address in ((rig, 'tvcrig0', RIG_ADDRESS), (peer, 'tvchost0', PEER_ADDRESS)):
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'addr', 'add', f'{address}/30', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        yield rig, peer
    finally:
        for ns in (rig, peer):
            _ip('netns', 'del', ns, check=False)


def _bench_host_meets(rig_ns, peer_ns, out, rig_range):
    """A realtime rig in ``rig_ns`` (its processes with ``rig_range``, '' = the default) and a
    bench host in ``peer_ns`` that discovers by SUBNET with the rig's address as its static
    peer, listens and publishes identity-less torque commands throughout: what the host found
    and heard, and the bag's torque commands without an identity."""
    env = dict(os.environ)
    env.pop(RANGE, None)
    if rig_range:
        env[RANGE] = rig_range
    rig = subprocess.Popen(['ip', 'netns', 'exec', rig_ns, sys.executable, '-m', 'tvc_core.cli',
                            'hil', '--scenario', 'robust', '--duration', '4', '--out', str(out),
                            '--json'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env)
    host_env = {**os.environ, RANGE: 'SUBNET', 'ROS_STATIC_PEERS': RIG_ADDRESS}
    host = subprocess.run(['ip', 'netns', 'exec', peer_ns, sys.executable, '-c', PEER_SCRIPT,
                           '6'], capture_output=True, text=True, env=host_env, timeout=120)
    _, stderr = rig.communicate(timeout=120)
    assert rig.returncode == 0, stderr[-3000:]
    assert host.returncode == 0, host.stderr[-3000:]
    found = json.loads(host.stdout.strip().splitlines()[-1])
    anonymous = sum(1 for m in BagReader(str(out)).messages('/tvc/motor/torque_command')
                    if peek_header(m.data)[1] == '')
    print(f'\nMEASURED bench host, rig {rig_range or "default"}: {len(found["nodes"])} nodes '
          f'found ({", ".join(found["nodes"])}), {found["samples"]} samples heard, '
          f'{found["sent"]} commands sent, {anonymous} of them in the bag')
    return found, anonymous


def test_a_second_host_cannot_discover_a_default_rig(two_hosts, tmp_path):
    found, anonymous = _bench_host_meets(*two_hosts, tmp_path / 'default', '')
    assert not set(found['nodes']) & RIG_NODES, found['nodes']
    assert found['samples'] == 0 and anonymous == 0
    assert not RIG_TOPICS & set(found['topics']), found['topics']


def test_a_second_host_discovers_a_rig_opened_with_subnet(two_hosts, tmp_path):
    """The control: the same host, the same test, a rig opened on purpose."""
    found, _ = _bench_host_meets(*two_hosts, tmp_path / 'subnet', 'SUBNET')
    assert RIG_NODES <= set(found['nodes']), found['nodes']
    assert RIG_TOPICS <= set(found['topics']) and found['samples'] > 0
