"""tvc_canopen_driver: a CiA 402 (CANopen) torque drive per channel behind the suite's contract.

It publishes and subscribes exactly what the plant node does on the loop -- the motor encoder and
nozzle transducer as sensor_msgs/JointState (position rad; on the motor topic also the drive's
velocity actual in rad/s and torque actual in N m), the latched ``/tvc/drive/commander``, and
``/diagnostics`` -- and takes the torque commands through the same drive logic
(:class:`tvc_core.drive.Drive`: the one controller it obeys, watchdog, stale-command rule,
saturation). What the plant node integrates, a drive on the CAN bus does
(:class:`tvc_canopen_driver.master.DriveMaster`).

The cycle (``rate_hz``, at ``cycle_phase`` of the wall clock's periods, as the plant's): take the
queued commands, choose the torque of the interval that starts at this sample, send it to each
drive (RPDO: controlword, target torque), SYNC; the drives sample at the SYNC and answer with
their TPDOs; the sample goes out, stamped with the SYNC's scheduled time, as soon as all of
them are in (from python-can's receive thread). A late tick sends one
SYNC for the newest due sample; the SYNC counter tells the drives how many periods passed.

The CiA 402 state machine follows the drive logic: operation enabled while a controller
commands the drive, switched on (no torque) once the watchdog tripped, ready to switch on
when no controller is bound; a drive fault is reset once per new binding (an arming). A drive
whose heartbeat stops is an ERROR on /diagnostics, so are its EMCY messages; its samples stop,
and the controller's sensor timeout takes the channels to their safe state.

Bus selection: ``can_interface``, ``can_channel``, ``can_bitrate`` (any python-can interface:
``socketcan``/``can0``, ``pcan``/``PCAN_USBBUS1``, ``kvaser``/``0``, ``socketcand``/
``HOST:PORT/CHANNEL``),
``node_ids`` (one per channel, in channel order).
"""

from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from tvc_core.cdr import JointStateEncoder
from tvc_core.cia402 import Cia402Params, wanted_state
from tvc_core.drive import Drive
from tvc_core.interface import (DiagnosticRecord, DIAGNOSTICS_TOPIC, motor_joint,
                                MOTOR_STATES_TOPIC, nozzle_joint, NOZZLE_STATES_TOPIC, relative,
                                TORQUE_COMMAND_TOPIC)
from tvc_core.params import CHANNEL_NAMES, DriveParams, InputParams, ParameterError
from tvc_core.timing import CycleSchedule, LoopStats, next_cycle_ns
from tvc_ros.node import TvcNode
from tvc_ros.params import declare, install_parameter_hooks, ParameterSet
from tvc_ros.polling import Poller
from tvc_ros.qos import loop_topic_qos, topic_qos
from tvc_ros.runner import main_for

from .bus import open_network
from .master import DriveMaster
from .sim_drive import EDS_PATH

__all__ = ['CanopenDriverNode', 'main', 'NODE_NAME']

NODE_NAME = 'tvc_canopen_driver'
_EMCY_HOLD_S = 5.0           # an EMCY keeps its axis at ERROR on /diagnostics this long


class CanopenDriverNode(TvcNode):
    """Both channels' CiA 402 drives behind one :class:`Drive`."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.rate_hz = declare(self, 'rate_hz', 1000.0, 'SYNC and sensor publishing rate [Hz]',
                               low=1.0, high=10000.0)
        cycle_phase = declare(self, 'cycle_phase', 0.0, 'where in each period of the wall '
                              'clock the SYNC goes out, as a fraction of the period',
                              low=0.0, high=0.999)
        interface = declare(self, 'can_interface', 'socketcand', 'python-can interface: '
                            'socketcan, pcan, kvaser, socketcand (the suite\'s bus server), ...')
        channel = declare(self, 'can_channel', '127.0.0.1:29536/tvc', 'python-can channel of '
                          'that interface: can0, PCAN_USBBUS1, 0, HOST:PORT/CHANNEL for '
                          'socketcand, ...')
        bitrate = declare(self, 'can_bitrate', 1000000, 'CAN bitrate [bit/s] (ignored by '
                          'socketcand and virtual: the server\'s bus has its own)',
                          low=10000, high=1000000)
        node_ids = declare(self, 'node_ids', [1, 2], 'CANopen node id of each channel\'s '
                           f'drive, in the order {", ".join(CHANNEL_NAMES)}')
        eds = declare(self, 'eds_file', '', "EDS file of the drives; '' = the shipped "
                      'tvc_cia402_drive.eds')
        timeout = declare(self, 'configure_timeout_s', 10.0, 'how long the drives have to '
                          'answer at start-up [s]', low=0.1, high=600.0)
        commander = declare(self, 'commander_node', '', 'obey only this controller node (fully '
                            "qualified name); '' = the first controller that commands")
        self.stats_file = declare(self, 'stats_file', '', 'write timing and counts as JSON here '
                                  'on exit')
        ids = list(node_ids)
        if len(ids) != len(CHANNEL_NAMES) or len(set(ids)) != len(ids) or \
                not all(1 <= n <= 127 for n in ids):
            raise ParameterError(f'node_ids = {ids}: one distinct id in [1, 127] per channel '
                                 f'({", ".join(CHANNEL_NAMES)})')
        self.canopen = ParameterSet(self, Cia402Params, 'canopen.', Cia402Params()).value
        self.drive_params = ParameterSet(self, DriveParams, 'drive.', DriveParams(),
                                         tunable=('command_timeout_s',
                                                  'max_command_age_periods'))
        inputs = ParameterSet(self, InputParams, 'input.', InputParams()).value
        install_parameter_hooks(self, [self.drive_params],
                                lambda: self.drive.reconfigure(self.drive_params.value))
        self.period_s = 1.0 / self.rate_hz
        self.period_ns = int(round(self.period_s * 1e9))
        limit_nm = self.canopen.max_torque_per_mille * self.canopen.rated_torque_nm / 1000.0
        motors = [motor_joint(ch) for ch in CHANNEL_NAMES]
        self.drive = Drive(motors, [limit_nm] * len(motors), self.period_s,
                           self.drive_params.value, inputs, self.qualified_node_name(commander),
                           hardware_id=f'{self.get_fully_qualified_name()}/drive')
        self.max_per_tick = inputs.max_messages_per_tick
        self.master = DriveMaster(open_network(interface, channel, bitrate), ids, self.canopen,
                                  self.period_s, eds or EDS_PATH)
        self.bus_text = f'{interface} {channel}'
        try:
            self.master.configure(timeout)
        except Exception:
            self.master.shutdown()
            raise
        self.encoders = [JointStateEncoder(names, self.token)
                         for names in (motors, [nozzle_joint(ch) for ch in CHANNEL_NAMES])]
        self.pub_motor = self.create_publisher(JointState, relative(MOTOR_STATES_TOPIC),
                                               topic_qos(MOTOR_STATES_TOPIC))
        self.pub_nozzle = self.create_publisher(JointState, relative(NOZZLE_STATES_TOPIC),
                                                topic_qos(NOZZLE_STATES_TOPIC))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              topic_qos(DIAGNOSTICS_TOPIC))
        self.bindings_seen = 0
        self.emcy_seen = 0
        self.stats = LoopStats(self.period_s)
        self.steps = self.published = self.missed_cycles = self.early_ticks = 0
        self.lock = threading.Lock()      # the Drive, between the cycle and the samples
        self.master.on_sample = self._on_sample
        self.poller = Poller(self)
        self.poll_cmd = self.poller.subscribe(JointState, relative(TORQUE_COMMAND_TOPIC),
                                              loop_topic_qos(TORQUE_COMMAND_TOPIC, False),
                                              raw=True)
        phase_ns = int(cycle_phase * self.period_ns)
        first = next_cycle_ns(time.time_ns(), self.period_ns, phase_ns)
        self.schedule = CycleSchedule(first + self.period_ns, self.period_ns)
        self.create_cycle_timer(self.period_s, phase_ns, self._tick)
        self.create_timer(0.5, self._publish_diagnostics, clock=self.steady)
        self._publish_commander()
        self.get_logger().info(
            f'CiA 402 drives {", ".join(f"{c}: node {n}" for c, n in zip(CHANNEL_NAMES, ids))}'
            f' on {self.bus_text}, SYNC at {self.rate_hz:g} Hz, cyclic synchronous torque')

    # ---- the cycle ---------------------------------------------------------------------------
    def _tick(self) -> None:
        t0 = time.perf_counter()
        self.stats.tick(t0)
        now_s, now_ns = time.monotonic(), time.time_ns()
        owed = self.schedule.owed(now_ns)
        if owed < 1:
            self.early_ticks += 1
            return
        drive, master = self.drive, self.master
        if owed > 1:            # the samples due meanwhile are gone: a drive keeps its time
            if owed - 1 >= drive.params.stall_periods:
                drive.stalled((owed - 1) * self.period_s, self.schedule.stamp()
                              + (owed - 1) * self.period_ns, now_s)
            for _ in range(owed - 1):
                self.schedule.take()
            self.missed_cycles += owed - 1
            master.skip(owed - 1)
        with self.lock:
            for data, _ in self.poll_cmd.take(self.max_per_tick):
                drive.offer(data, now_s)
            ns = self.schedule.take()
            applied = drive.command_for(ns, now_s)
        if drive.authority.bindings != self.bindings_seen:
            self.bindings_seen = drive.authority.bindings
            master.allow_fault_reset()
        wanted = wanted_state(bool(drive.authority.bound), drive.watchdog_tripped)
        master.update_states()
        master.cycle(ns, applied.torques_nm, wanted)
        self.steps += 1
        master.heartbeat(now_s)
        drive.authority.expire(now_s)
        self._publish_commander()
        self.log_events(drive.events)
        self.log_events(master.events)
        if master.emcy_count != self.emcy_seen:
            self._log_emcy()
            self._publish_diagnostics()
        self.stats.work(time.perf_counter() - t0)

    def _on_sample(self, sample) -> None:
        """The drives' TPDOs of one SYNC are in (python-can's receive thread): publish."""
        ns, axes = sample.stamp_ns, sample.axes
        motor = self.encoders[0].encode(ns, [a.motor_angle_rad for a in axes],
                                        [a.motor_rate_rad_s for a in axes],
                                        [a.torque_nm for a in axes])
        nozzle = self.encoders[1].encode(ns, [a.nozzle_angle_rad for a in axes])
        with self.lock:
            self.pub_motor.publish(motor)
            self.pub_nozzle.publish(nozzle)
            self.drive.sampled(ns)
            self.published += 1
            self.stats.latency(max(0.0, (time.time_ns() - ns) * 1e-9))

    def _log_emcy(self) -> None:
        new = self.master.emcy_count - self.emcy_seen
        for _, node_id, code, register, text in list(self.master.emcy)[-new:]:
            self.get_logger().error(f'EMCY from drive node {node_id}: 0x{code:04X} {text} '
                                    f'(error register 0x{register:02X})')
        self.emcy_seen = self.master.emcy_count

    # ---- health ------------------------------------------------------------------------------
    def _publish_commander(self) -> None:
        self.publish_commander(self.drive.authority.bound)

    def _axis_records(self, now_s: float) -> list[DiagnosticRecord]:
        node = self.get_fully_qualified_name()
        out = []
        for ch, axis in zip(CHANNEL_NAMES, self.master.axes):
            emcy = [e for e in self.master.emcy if e[1] == axis.id]
            last = emcy[-1] if emcy else None
            recent = last is not None and last[2] & 0xFF00 and now_s - last[0] <= _EMCY_HOLD_S
            if axis.silent:
                level, text = 'ERROR', f'drive node {axis.id} silent (no heartbeat)'
            elif axis.state == 'fault':
                level, text = 'ERROR', f'drive node {axis.id} in fault' + (
                    f': EMCY 0x{last[2]:04X} {last[4]}' if last else '')
            elif recent:
                level, text = 'ERROR', f'EMCY 0x{last[2]:04X} from drive node {axis.id}: ' \
                    f'{last[4]}'
            else:
                level, text = 'OK', axis.state
            age = 'never' if axis.heartbeat_s is None else \
                f'{(now_s - axis.heartbeat_s) * 1e3:.0f}'
            out.append(DiagnosticRecord(f'{self.get_name()}: {ch} drive', level, text,
                                        f'{node}/node{axis.id}', {
                                            'node_id': axis.id, 'nmt_state': axis.nmt_state,
                                            'cia402_state': axis.state,
                                            'statusword': f'0x{axis.statusword:04X}',
                                            'heartbeat_age_ms': age,
                                            'fault_resets': axis.sm.resets,
                                            'last_emcy': 'none' if last is None else
                                            f'0x{last[2]:04X} {last[4]}',
                                            'bus': self.bus_text}))
        return out

    def _publish_diagnostics(self) -> None:
        now_s = time.monotonic()
        records = self._axis_records(now_s)
        drive = self.drive.diagnostics(f'{self.get_name()}: drive', now_s)
        drive.values.update({'lost_samples': self.master.lost_samples,
                             'missed_cycles': self.missed_cycles})
        self.publish_diagnostics(self.pub_diag, time.time_ns(), records + [drive])

    def destroy_node(self) -> None:
        self.write_stats(self.stats_file, {
            'clock_mode': 'realtime', 'steps': self.steps,
            'sensor_messages_published': self.published,
            'lost_samples': self.master.lost_samples, 'missed_cycles': self.missed_cycles,
            'early_ticks': self.early_ticks, **self.drive.stats(),
            'axes': {str(a.id): {'state': a.state, 'nmt_state': a.nmt_state,
                                 'fault_resets': a.sm.resets, 'boots': a.boots}
                     for a in self.master.axes},
            'emcy': [f'node {n}: 0x{c:04X} {t}' for _, n, c, _, t in self.master.emcy],
            'timing': self.stats.report()})
        self.master.shutdown()
        self.poller.destroy()
        super().destroy_node()


def main(args=None) -> None:
    main_for(CanopenDriverNode, NODE_NAME, args)


if __name__ == '__main__':
    main()
