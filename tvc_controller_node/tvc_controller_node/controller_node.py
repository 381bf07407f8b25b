"""tvc_controller_node: the sliding-mode controller (or the PID baseline) for both channels.

It takes the motor encoder and nozzle transducer of each channel (sensor_msgs/JointState) and
the autopilot's reference (trajectory_msgs/JointTrajectory) as serialized messages, runs
:class:`tvc_core.controller_loop.ControllerLoop` -- the trust boundary of those inputs, then per
channel the same supervised controller ``tvc sim`` runs -- and publishes the motor torque
commands, its internals for plotting, and its health.

Clock modes
-----------
``realtime``
    A timer at ``rate_hz`` on ``cycle_phase`` of the wall clock's periods takes every queued
    input itself and runs the law on the samples that came since the last tick; samples older
    than ``supervisor.sensor_timeout_periods`` periods put the channels in their safe state.
``lockstep``
    The controller answers every sensor sample once both sensor messages of a stamp and the
    reference due at that stamp (``lockstep_reference_period_s``) are in. The same inputs
    always give the same command.

Arming: the motor is driven only while armed, and the commands are sent only while this
controller commands the drive (from an arm to a disarm). ``auto_arm`` arms each channel on its
first consistent sample with a valid reference; ``~/arm`` (std_srvs/SetBool) arms or disarms by
hand. After a data fault only ``~/arm`` drives again. Arming is refused while the drive reports
(``/tvc/drive/commander``) that it obeys another controller.
"""

from __future__ import annotations

import dataclasses
import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from tvc_core.cdr import JointStateEncoder
from tvc_core.controller_loop import ControllerLoop
from tvc_core.controllers import check_hil_name, resolve
from tvc_core.interface import (CONTROLLER_STATE_TOPIC, controller_state_names,
                                DIAGNOSTICS_TOPIC, DRIVE_COMMANDER_TOPIC, motor_joint,
                                MOTOR_STATES_TOPIC, nozzle_joint, NOZZLE_STATES_TOPIC,
                                REFERENCE_TOPIC, relative, TORQUE_COMMAND_TOPIC)
from tvc_core.params import CHANNEL_NAMES, InputParams
from tvc_core.scenarios import scenario
from tvc_core.timing import LoopStats
from tvc_ros.node import TvcNode
from tvc_ros.params import channel_parameter_sets, declare, install_parameter_hooks, ParameterSet
from tvc_ros.polling import Poller
from tvc_ros.qos import loop_topic_qos, topic_qos
from tvc_ros.runner import main_for

__all__ = ['ControllerNode', 'main']


class ControllerNode(TvcNode):
    """Both channels' controllers, supervisors and arming."""

    def __init__(self, defaults=None, **node_kwargs) -> None:
        super().__init__('tvc_controller', **node_kwargs)
        base = defaults or scenario('robust').channels
        kind = check_hil_name(declare(
            self, 'controller', 'smc', "'smc' (sliding mode, continuous), 'smc-sign' (with a "
            "sign() term), 'pid' (baseline), a law installed in the tvc.controllers entry-point "
            "group or 'module:Class'"))
        law = resolve(kind)
        self.rate_hz = declare(self, 'rate_hz', 1000.0, 'control rate [Hz]', low=1.0,
                               high=100000.0)
        self.clock_mode = declare(self, 'clock_mode', 'realtime', "'realtime' (timer on the "
                                  "wall clock) or 'lockstep' (answer every sensor sample)",
                                  choices=('realtime', 'lockstep'))
        auto_arm = declare(self, 'auto_arm', False, 'arm on the first consistent sample with a '
                           'reference')
        delay = declare(self, 'delay_samples', 1, 'computation delay the observer models '
                        '[samples]', low=0, high=10)
        ref_period_s = declare(self, 'lockstep_reference_period_s', 0.01, 'lockstep: period of '
                               'the autopilot, to know which reference a step needs [s]',
                               low=1e-6, high=10.0)
        cycle_phase = declare(self, 'cycle_phase', 0.5, 'realtime: where in each period of the '
                              'wall clock the control tick falls, as a fraction of the period: '
                              'after the samples the plant takes at its cycle_phase (0), early '
                              'enough for the command to be in before its next one',
                              low=0.0, high=0.999)
        drive = declare(self, 'drive_node', '', "accept sensor samples only from this node; '' "
                        '= the first drive that publishes')
        autopilot = declare(self, 'autopilot_node', '', "accept references only from this "
                            "node; '' = the first autopilot that publishes")
        self.stats_file = declare(self, 'stats_file', '', 'write timing statistics as JSON here '
                                  'on exit')
        self.lockstep = self.clock_mode == 'lockstep'
        self.params = channel_parameter_sets(self, 'tvc_controller', base)
        # a plug-in law's own section, read-only: <channel>.<section>.<field>
        section = law.params_section if law.Params is not None and \
            law.params_section not in ('smc', 'pid') else None
        self.law_params = [] if section is None else [
            ParameterSet(self, law.Params, f'{ch}.{section}.',
                         base[ch].laws.get(section) or law.Params()) for ch in CHANNEL_NAMES]
        self.law_section = section
        inputs = ParameterSet(self, InputParams, 'input.', InputParams()).value
        self.max_per_tick = inputs.max_messages_per_tick
        self.period_s = 1.0 / self.rate_hz
        motors = [motor_joint(ch) for ch in CHANNEL_NAMES]
        sets = base[CHANNEL_NAMES[0]].smc.fuzzy_sets
        self.loop = ControllerLoop(
            kind, self._configs(), CHANNEL_NAMES, motors,
            [nozzle_joint(ch) for ch in CHANNEL_NAMES], self.period_s, inputs, self.token,
            lockstep=self.lockstep, auto_arm=auto_arm, delay_samples=delay,
            reference_period_ns=int(round(1e9 * ref_period_s)),
            expected_drive=self.qualified_node_name(drive),
            expected_autopilot=self.qualified_node_name(autopilot), rho_count=sets * sets)
        install_parameter_hooks(self, self.params, self._apply_parameters)

        self.pub_cmd = self.create_publisher(JointState, relative(TORQUE_COMMAND_TOPIC),
                                             loop_topic_qos(TORQUE_COMMAND_TOPIC, self.lockstep))
        self.pub_state = self.create_publisher(JointState, relative(CONTROLLER_STATE_TOPIC),
                                               loop_topic_qos(CONTROLLER_STATE_TOPIC,
                                                              self.lockstep))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              topic_qos(DIAGNOSTICS_TOPIC))
        self.encode_cmd = JointStateEncoder(motors, self.token).encode
        self.encode_state = JointStateEncoder(controller_state_names(sets), self.token).encode
        self.create_subscription(String, relative(DRIVE_COMMANDER_TOPIC), self._on_drive_commander,
                                 topic_qos(DRIVE_COMMANDER_TOPIC))
        self.create_service(SetBool, '~/arm', self._on_arm)
        sensor_qos = loop_topic_qos(MOTOR_STATES_TOPIC, self.lockstep)
        ref_qos = loop_topic_qos(REFERENCE_TOPIC, self.lockstep)
        sensors = {'motor': relative(MOTOR_STATES_TOPIC), 'nozzle': relative(NOZZLE_STATES_TOPIC)}
        self.stats = LoopStats(self.period_s)
        self.next_graph_check_s = 0.0
        if self.lockstep:           # every sample is answered as it comes
            for which, name in sensors.items():
                self.create_subscription(JointState, name,
                                         lambda data, w=which: self._on_lockstep_sensor(w, data),
                                         sensor_qos, raw=True)
            self.create_subscription(JointTrajectory, relative(REFERENCE_TOPIC),
                                     self._on_lockstep_reference, ref_qos, raw=True)
        else:                       # the timer takes every input itself
            self.poller = Poller(self)
            self.polled = [(which, self.poller.subscribe(JointState, name, sensor_qos, raw=True))
                           for which, name in sensors.items()]
            self.polled.append(('reference', self.poller.subscribe(
                JointTrajectory, relative(REFERENCE_TOPIC), ref_qos, raw=True)))
            self.create_cycle_timer(self.period_s, int(cycle_phase * self.period_s * 1e9),
                                    self._tick)
        self.create_timer(0.5, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(f'law {kind} ({law.__module__}:{law.__qualname__}) at '
                               f'{self.rate_hz:g} Hz, {self.clock_mode}, auto_arm '
                               f'{auto_arm}, identity {self.token}')

    def _configs(self) -> list:
        """The channels' configurations from the parameters (with the law's own section)."""
        configs = [ps.value for ps in self.params]
        if self.law_section is None:
            return configs
        return [dataclasses.replace(cfg, laws=cfg.laws.with_section(self.law_section, lp.value))
                for cfg, lp in zip(configs, self.law_params)]

    def _apply_parameters(self) -> None:
        self.loop.reconfigure(self._configs())

    # ---- inputs ------------------------------------------------------------------------------
    def _offer(self, which: str, data: bytes, now_ns: int, now_s: float) -> None:
        if which == 'reference':
            why = self.loop.offer_reference(data, now_ns, now_s)
        else:
            why = self.loop.offer_sensor(which, data, now_ns, now_s)
        if why:
            self.get_logger().warning(why, throttle_duration_sec=1.0)

    def _on_drive_commander(self, msg: String) -> None:
        self.loop.set_drive_commander(msg.data)
        self.log_events(self.loop.events)

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        self._check_drive_commander_topic(time.monotonic())
        if request.data:
            response.success, response.message = self.loop.arm()
        else:
            self.loop.disarm()
            response.success, response.message = True, 'disarmed'
        self.log_events(self.loop.events)
        self.get_logger().info(f'arm request {request.data}: {response.message}')
        return response

    # ---- outputs -----------------------------------------------------------------------------
    def _publish(self, outputs) -> int | None:
        """Publish the outputs, each command before its internals: the drive waits for the
        command (before its next sample in realtime, to integrate in lockstep), the internals
        only go to the log. The wall-clock time just after the last command went out [ns]
        (None: no command)."""
        sent_ns = None
        for out in outputs:
            if out.send_command:
                self.pub_cmd.publish(self.encode_cmd(out.stamp_ns, effort=out.torques_nm))
                sent_ns = time.time_ns()
            if out.state_values is not None:
                self.pub_state.publish(self.encode_state(out.stamp_ns, out.state_values))
        self.log_events(self.loop.events)
        return sent_ns

    def _check_drive_commander_topic(self, now_s: float) -> None:
        """Once the drive's samples flow, its endpoints are known: a drive with no publisher on
        /tvc/drive/commander will never say whom it obeys (looked up every 50 ms until then)."""
        if self.loop.drive_commander is not None or now_s < self.next_graph_check_s or \
                None in self.loop.sensors.arrival_s.values():
            return
        self.next_graph_check_s = now_s + 0.05
        if not self.count_publishers(self.resolve_topic_name(relative(DRIVE_COMMANDER_TOPIC))):
            self.loop.drive_has_no_commander_topic()

    def _tick(self) -> None:
        t0 = time.perf_counter()
        self.stats.tick(t0)
        now_ns, now_s = time.time_ns(), time.monotonic()
        for which, sub in self.polled:
            for data, _ in sub.take(self.max_per_tick):
                self._offer(which, data, now_ns, now_s)
        self._check_drive_commander_topic(now_s)
        outputs = self.loop.tick(now_s)
        sent_ns = self._publish(outputs)
        if sent_ns is not None and outputs[-1].state_values is not None:   # not a held command
            self.stats.latency(max(0.0, (sent_ns - outputs[-1].stamp_ns) * 1e-9))
        self.stats.work(time.perf_counter() - t0)

    def _on_lockstep_sensor(self, which: str, data: bytes) -> None:
        now_s = time.monotonic()
        self._offer(which, data, 0, now_s)
        self._check_drive_commander_topic(now_s)
        self._lockstep_answer()

    def _on_lockstep_reference(self, data: bytes) -> None:
        self._offer('reference', data, 0, time.monotonic())
        self._lockstep_answer()

    def _lockstep_answer(self) -> None:
        t0 = time.perf_counter()
        outputs = self.loop.lockstep_answers()
        if outputs:
            self.stats.tick(t0)
            self._publish(outputs)
            self.stats.work(time.perf_counter() - t0)

    # ---- health ------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        records = self.loop.diagnostics(self.diagnostic_name, time.monotonic(),
                                        hardware_id=self.get_fully_qualified_name())
        records[-1].values.update({'deadline_misses': self.stats.misses,
                                   'mean_rate_hz': f'{self.stats.rate_hz or 0.0:.2f}'})
        self.publish_diagnostics(self.pub_diag, self._now_ns(), records)

    def _now_ns(self) -> int:
        """Lockstep: the plant's time, as the newest sample answered says (no use_sim_time
        needed, which would add rclpy's /clock subscription: a Python callback per step)."""
        if self.lockstep:
            last = self.loop.last_answered
            return 0 if last is None else last.stamp_ns
        return self.get_clock().now().nanoseconds

    def destroy_node(self) -> None:
        self.write_stats(self.stats_file, {'clock_mode': self.clock_mode, **self.loop.stats(),
                                           'timing': self.stats.report()})
        if not self.lockstep:
            self.poller.destroy()
        super().destroy_node()


def main(args=None) -> None:
    main_for(ControllerNode, 'tvc_controller', args)


if __name__ == '__main__':
    main()
