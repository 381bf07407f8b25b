"""The CiA 402 path without ROS (issue #9): state machines, scaling, the master and the simulated
drive on an in-process CAN bus, the loopback bus server.

The master (tvc_canopen_driver.master) and the simulated drive (tvc_canopen_driver.sim_drive)
talk over python-can's ``virtual`` interface here -- the same canopen code as over the bus
server, without processes -- so every test takes well under a second of bus traffic.
"""

import math
import socket
import subprocess
import sys
import threading
import time

import pytest

from tvc_core.cia402 import (Cia402Params, Cia402Scaling, DriveStateMachine, FAULT,
                             MasterStateMachine, OPERATION_ENABLED, READY_TO_SWITCH_ON,
                             state_of, STATES, statusword_of, SWITCH_ON_DISABLED, SWITCHED_ON,
                             wanted_state)
from tvc_core.scenarios import scenario
from tvc_core.sim import SimulatedChannel
from tvc_canopen_driver.bus import (bus_channel, BusError, free_port, open_network, PdoCodec,
                                    serve)
from tvc_canopen_driver.master import DriveMaster, MasterError
from tvc_canopen_driver.sim_drive import EDS_PATH, SimulatedDrive

from conftest import wait_until

PERIOD = 2e-3
_bus_names = iter(range(10**6))


def test_statusword_coding_agrees_with_the_canopen_library():
    from canopen.profiles.p402 import State402
    for name, (mask, value) in State402.SW_MASK.items():
        ours = name.lower()
        assert ours in STATES, name
        assert state_of(value) == ours
        assert statusword_of(ours) & mask == value


def test_drive_state_machine_makes_the_library_transitions():
    """Every transition of canopen's CiA 402 table made by a controlword is made by the one the
    table gives (but 16, quick stop back to enabled, which this torque drive does not offer;
    the automatic ones, 0, 1 and 14, are no controlword's)."""
    from canopen.profiles.p402 import State402
    setup = {SWITCH_ON_DISABLED: [], READY_TO_SWITCH_ON: [0x06], SWITCHED_ON: [0x06, 0x07],
             OPERATION_ENABLED: [0x06, 0x07, 0x0F], 'quick stop active': [0x06, 0x07, 0x0F, 0x02]}
    checked = 0
    for (src, dst), cw in State402.TRANSITIONTABLE.items():
        src, dst = src.lower(), dst.lower()
        if src in ('start', 'not ready to switch on', 'fault reaction active') or \
                (src, dst) == ('quick stop active', OPERATION_ENABLED):
            continue
        sm = DriveStateMachine()
        if src == FAULT:
            sm.fault(0x8130)
        else:
            for word in setup[src]:
                sm.controlword(word)
        assert sm.state == src
        sm.controlword(cw)
        assert sm.state == dst, (src, dst, hex(cw))
        checked += 1
    assert checked >= 12


def test_master_reaches_every_wanted_state_and_resets_a_fault_once_per_arming():
    for wanted in (OPERATION_ENABLED, SWITCHED_ON, READY_TO_SWITCH_ON, SWITCH_ON_DISABLED):
        drive, master = DriveStateMachine(), MasterStateMachine()
        drive.mode = 10
        for _ in range(5):
            drive.controlword(master.controlword(drive.state, wanted))
        assert drive.state == wanted
    drive.fault(0x8130)
    for _ in range(5):                       # no arming: the fault stays
        drive.controlword(master.controlword(drive.state, OPERATION_ENABLED))
    assert drive.state == FAULT
    master.reset_allowed = True              # an arming: one rising edge of bit 7
    for _ in range(6):
        drive.controlword(master.controlword(drive.state, OPERATION_ENABLED))
    assert drive.state == OPERATION_ENABLED and drive.torque_enabled and master.resets == 1
    drive.fault(0x8130)
    for _ in range(6):                       # the same arming: not reset again
        drive.controlword(master.controlword(drive.state, OPERATION_ENABLED))
    assert drive.state == FAULT and master.resets == 1
    assert wanted_state(True, False) == OPERATION_ENABLED
    assert wanted_state(True, True) == SWITCHED_ON
    assert wanted_state(False, False) == READY_TO_SWITCH_ON


def test_scaling_is_the_drive_units():
    s = Cia402Scaling(Cia402Params())
    assert s.torque_to_drive(0.75) == 500 and s.torque_from_drive(500) == 0.75
    assert s.torque_to_drive(math.nan) == 0 and s.torque_to_drive(1e9) == 32767
    assert s.position_from_drive(16384) == pytest.approx(2 * math.pi)
    assert s.nozzle_from_drive(-32768) == pytest.approx(-math.radians(10.0))
    with pytest.raises(BusError, match='byte-aligned'):
        from canopen import import_od
        PdoCodec([(0x6040, 0, 12)], import_od(EDS_PATH, 1))


class Bench:
    """The master and the simulated drives on one in-process virtual bus."""

    def __init__(self, params=Cia402Params(), channels=None):
        name = f'tvc-test-{next(_bus_names)}'
        sc = channels or scenario('sine').channels
        self.configs = [sc['pitch'], sc['yaw']]
        self.slave_net = open_network('virtual', name, 0)
        self.drive = SimulatedDrive(self.slave_net, [1, 2], self.configs, PERIOD, [11, 12],
                                    time.time_ns())
        self.master = DriveMaster(open_network('virtual', name, 0), [1, 2], params, PERIOD,
                                  EDS_PATH)
        self.samples = []
        self.arrived = threading.Event()
        self.master.on_sample = lambda s: (self.samples.append(s), self.arrived.set())
        self.k = 0

    def cycle(self, torques=(0.0, 0.0), wanted=OPERATION_ENABLED):
        self.arrived.clear()
        self.master.update_states()
        self.master.heartbeat(time.monotonic())
        self.master.cycle(self.k, torques, wanted)
        self.k += 1
        assert self.arrived.wait(1.0), 'no TPDOs for this SYNC'
        return self.samples[-1]

    def close(self):
        self.master.shutdown()
        self.drive.stop.set()
        self.slave_net.disconnect()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def test_master_maps_the_pdos_by_sdo_and_the_drive_follows_the_torque(bench):
    """The EDS maps nothing: the drive sends what the master mapped at start-up. Enabled,
    each axis integrates the torque it was sent, in thousandths of the rated torque, from the
    SYNC after the command, exactly as the plant does."""
    bench.master.configure(5.0)
    axis = bench.drive.axes[0]
    assert [names for _, _, names in axis.rpdo] == [('controlword', 'target_torque')]
    assert [names for _, _, names in axis.tpdo] == [
        ('statusword', 'position_actual', 'torque_actual'),
        ('velocity_actual', 'analogue_input')]
    for _ in range(6):
        s = bench.cycle()
    assert [a.state for a in s.axes] == [OPERATION_ENABLED] * 2
    start = [a.motor_angle_rad for a in s.axes]
    torques = [(0.1, -0.05)] * 30 + [(0.0, 0.0)] * 5
    got = [bench.cycle(t) for t in torques]
    # the same channels driven directly by the torque the drive produces (per mille quantised)
    scale = Cia402Scaling(Cia402Params())
    for c, cfg in enumerate(bench.configs):
        ref = SimulatedChannel(cfg, PERIOD, 0, delay_samples=0)     # from rest, as the drive
        x0 = ref.plant.x[0]
        applied = [scale.torque_from_drive(scale.torque_to_drive(t[c])) for t in torques]
        motion = []
        for u in applied:
            motion.append(ref.plant.x[0] - x0)
            ref.advance(u)
        measured = [s.axes[c].motor_angle_rad - start[c] for s in got]
        count = 2 * math.pi / 16384
        # a sample is the plant one period after its command, quantised to an encoder count
        assert max(abs(m - r) for m, r in zip(measured[1:], motion[1:])) < 2 * count + 1e-4
        assert got[10].axes[c].torque_nm == pytest.approx(applied[9])
    assert got[-1].axes[0].motor_angle_rad > start[0] and got[-1].axes[1].motor_angle_rad < \
        start[1]


def test_master_refuses_a_drive_scaled_otherwise(bench):
    bench.master.params = Cia402Params(rated_torque_nm=3.0)
    with pytest.raises(MasterError, match='0x6076 = 1500 mN m'):
        bench.master.configure(2.0)


def test_a_silent_master_faults_the_drive_and_an_arming_resets_it(bench):
    """The drives consume the master's heartbeat: silence is a fault (torque off, EMCY
    0x8130); the master reports the EMCY and resets the fault once, on a new arming."""
    bench.master.configure(5.0)
    for _ in range(6):
        bench.cycle((0.05, 0.05))
    bench.master.next_heartbeat_s = math.inf        # the master's heartbeat stops
    # until the drives' consumers notice (their watch thread, late on a busy machine)
    wait_until(lambda: all(a.sm.state == FAULT for a in bench.drive.axes), 10.0, lambda: (
        f'the drives did not fault: {[a.sm.state for a in bench.drive.axes]}'))
    bench.master.next_heartbeat_s = 0.0
    s = bench.cycle((0.05, 0.05))
    assert [a.state for a in s.axes] == [FAULT] * 2
    assert [a.torque_nm for a in bench.cycle((0.05, 0.05)).axes] == [0.0, 0.0]

    def codes():
        return {(node, code) for _, node, code, _, _ in bench.master.emcy}
    wait_until(lambda: len(codes()) >= 2, 10.0, lambda: f'EMCY received: {codes()}')
    assert codes() == {(1, 0x8130), (2, 0x8130)}
    for _ in range(8):                              # no arming: the fault stays
        s = bench.cycle((0.05, 0.05))
    assert [a.state for a in s.axes] == [FAULT] * 2
    bench.master.allow_fault_reset()
    for _ in range(8):
        s = bench.cycle((0.05, 0.05))
    assert [a.state for a in s.axes] == [OPERATION_ENABLED] * 2


def test_a_silent_drive_is_a_fault_of_the_driver(bench):
    bench.master.configure(5.0)
    bench.cycle()
    for axis in bench.drive.axes:                  # the drive dies: no heartbeat, no TPDO
        axis.node.nmt.stop_heartbeat()

    def said_silent():                             # the master watches at each heartbeat
        bench.master.heartbeat(time.monotonic())
        return any(level == 'ERROR' and 'drive node 1 silent' in text
                   for level, text in bench.master.events)
    wait_until(said_silent, 10.0, lambda: f'the master said: {list(bench.master.events)}')
    assert any(level == 'ERROR' and 'drive node 1 silent' in text
               for level, text in bench.master.events)


def test_bus_server_is_a_bus_on_loopback_and_logs_candump(tmp_path):
    with pytest.raises(BusError, match='loopback'):
        serve(free_port(), host='0.0.0.0')
    port = free_port()
    log = tmp_path / 'can.log'
    server = subprocess.Popen([sys.executable, '-m', 'tvc_canopen_driver.bus', '--port',
                               str(port), '--log', str(log)])
    try:
        end = time.monotonic() + 10
        while time.monotonic() < end:
            try:
                socket.create_connection(('127.0.0.1', port), 0.2).close()
                break
            except OSError:
                time.sleep(0.05)
        a, b, c = (open_network('socketcand', bus_channel(port), 0) for _ in range(3))
        got = {id(n): [] for n in (b, c)}
        for n in (b, c):
            n.subscribe(0x181, lambda i, d, t, n=n: got[id(n)].append(bytes(d)))
        time.sleep(0.2)                             # the server's rawmode grace
        a.send_message(0x181, b'\x01\x02\x03')
        end = time.monotonic() + 2
        while time.monotonic() < end and not all(got.values()):
            time.sleep(0.01)
        assert list(got.values()) == [[b'\x01\x02\x03']] * 2
        for n in (a, b, c):
            n.disconnect()
    finally:
        server.terminate()
        server.wait(10)
    assert ' 181#010203' in log.read_text()
