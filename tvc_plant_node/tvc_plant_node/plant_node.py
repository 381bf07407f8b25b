"""tvc_plant_node: the simulated actuators, nozzle and sensors of both TVC channels.

It publishes what a real drive publishes -- the motor encoder and nozzle transducer angles as
sensor_msgs/JointState -- and takes motor torque commands through the drive logic a real driver
shares (tvc_core.drive: the one controller it obeys, the watchdog, the stale-command rule,
saturation); a real driver that speaks the same topics replaces it (README, interface table).
Only the simulation's ground truth goes on the ``/tvc/sim/...`` topics.

Clock modes
-----------
``realtime``
    A wall-clock timer at ``rate_hz``, on ``cycle_phase`` of the wall clock's periods, takes one
    sample per period (tvc_core.timing.CycleSchedule) and integrates it with the torque the
    drive applies. A late tick takes the samples it owes, each stamped with its time; a tick
    ``drive.stall_periods`` late is a stall: the missed time passes with the torque off, unseen,
    and the drive resynchronises on new commands.
``lockstep``
    The plant owns time and publishes /clock. Pipelined by one sample
    (tvc_core.timing.LockstepSchedule): it publishes the sensors of step k, integrates to k+1
    at once with the controller's answer to step k-1 (the one sample of computation delay
    ``tvc sim`` models) and publishes step k+1; it waits for the answer to step k only before
    it integrates from k+1. Plant and controller compute at the same time; the trajectory is
    that of a strict ping-pong. The run is deterministic and as fast as the loop allows;
    ``duration_s`` ends it.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from tvc_core.cdr import encode_clock, JointStateEncoder
from tvc_core.drive import Drive
from tvc_core.interface import (CLOCK_TOPIC, CONTROLLER_STATE_TOPIC, DIAGNOSTICS_TOPIC,
                                motor_joint, MOTOR_STATES_TOPIC, nozzle_joint,
                                NOZZLE_STATES_TOPIC, REFERENCE_TOPIC, relative, SIM_LOAD_NAMES,
                                SIM_LOADS_TOPIC, SIM_STATES_TOPIC, TORQUE_COMMAND_TOPIC)
from tvc_core.params import CHANNEL_NAMES, DriveParams, InputParams
from tvc_core.scenarios import scenario
from tvc_core.sensors import sensor_seeds
from tvc_core.sim import SimulatedChannel
from tvc_core.timing import (CycleSchedule, DONE, INTEGRATE, LockstepSchedule, LoopStats,
                             next_cycle_ns, PUBLISH)
from tvc_ros.node import TvcNode
from tvc_ros.params import channel_parameter_sets, declare, install_parameter_hooks, ParameterSet
from tvc_ros.polling import Poller
from tvc_ros.qos import loop_topic_qos, topic_qos
from tvc_ros.runner import main_for

__all__ = ['PlantNode', 'main']

LOOP_TOPICS = (MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, SIM_STATES_TOPIC, SIM_LOADS_TOPIC)


class PlantNode(TvcNode):
    """Both channels' plant and sensors behind one drive."""

    def __init__(self, defaults=None, **node_kwargs) -> None:
        super().__init__('tvc_plant', **node_kwargs)
        base = defaults or scenario('robust').channels
        self.rate_hz = declare(self, 'rate_hz', 1000.0, 'plant step and sensor publishing rate '
                               '[Hz]', low=1.0, high=100000.0)
        self.clock_mode = declare(self, 'clock_mode', 'realtime', "'realtime' (wall clock) or "
                                  "'lockstep' (the plant owns /clock)",
                                  choices=('realtime', 'lockstep'))
        seed = declare(self, 'seed', 0, 'seed of the sensor noise', low=0, high=2**31 - 1)
        substeps = declare(self, 'substeps', 64, 'finest subdivision of a sample that changes '
                           'region (rounded up to a power of two)', low=2, high=4096)
        self.duration_s = declare(self, 'duration_s', 0.0, 'lockstep: simulated time to run, 0 '
                                  '= until stopped [s]', low=0.0, high=1e6)
        self.epoch_ns = declare(self, 'epoch_ns', 0, 'realtime: wall time [ns since 1970] of '
                                'scenario time 0 (the disturbance schedule); 0 = the start',
                                low=0, high=2**63 - 1)
        cycle_phase = declare(self, 'cycle_phase', 0.0, 'realtime: where in each period of the '
                              'wall clock the plant samples, as a fraction of the period',
                              low=0.0, high=0.999)
        self.min_subscribers = declare(self, 'lockstep_min_subscribers', 2, 'lockstep: '
                                       'subscribers the sensor topics need before the first '
                                       'step (controller, recorder)', low=1, high=100)
        self.retransmit_s = declare(self, 'lockstep_retransmit_s', 0.5, 'lockstep: republish a '
                                    'step whose command has not come for this long [s]',
                                    low=0.01, high=60.0)
        commander = declare(self, 'commander_node', '', 'obey only this controller node (fully '
                            "qualified name); '' = the first controller that commands")
        self.stats_file = declare(self, 'stats_file', '', 'write timing and counts as JSON here '
                                  'on exit')
        self.lockstep = self.clock_mode == 'lockstep'
        self.params = channel_parameter_sets(self, 'tvc_plant', base)
        self.drive_params = ParameterSet(self, DriveParams, 'drive.', DriveParams(),
                                         tunable=('command_timeout_s',
                                                  'max_command_age_periods'))
        inputs = ParameterSet(self, InputParams, 'input.', InputParams()).value
        install_parameter_hooks(self, self.params + [self.drive_params], self._apply_parameters)
        self.period_s = 1.0 / self.rate_hz
        # the one sample of computation delay is the drive's (it applies the answer to the
        # sample before each interval), in both clock modes
        self.channels = [SimulatedChannel(ps.value, self.period_s, sd, substeps,
                                          delay_samples=0)
                         for ps, sd in zip(self.params, sensor_seeds(seed, len(CHANNEL_NAMES)))]
        self.period_ns = self.channels[0].period_ns
        motors = [motor_joint(ch) for ch in CHANNEL_NAMES]
        nozzles = [nozzle_joint(ch) for ch in CHANNEL_NAMES]
        self.drive = Drive(motors, [c.plant.torque_limit_nm for c in self.channels],
                           self.period_s, self.drive_params.value, inputs,
                           self.qualified_node_name(commander), self.lockstep,
                           hardware_id=f'{self.get_fully_qualified_name()}/drive')
        self.max_per_tick = inputs.max_messages_per_tick
        self.ideal = all(ps.value.sensors.model == 'ideal' for ps in self.params)
        truth = [j for ch in CHANNEL_NAMES for j in (motor_joint(ch), nozzle_joint(ch))]
        self.encoders = [JointStateEncoder(names, self.token)
                         for names in (motors, nozzles, truth, SIM_LOAD_NAMES)]
        self.pubs = [self.create_publisher(JointState, relative(t),
                                           loop_topic_qos(t, self.lockstep))
                     for t in LOOP_TOPICS]
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              topic_qos(DIAGNOSTICS_TOPIC))
        cmd_qos = loop_topic_qos(TORQUE_COMMAND_TOPIC, self.lockstep)
        self.stats = LoopStats(self.period_s)
        self.published = 0
        self.caught_up = 0            # realtime: samples taken late, to keep up
        self.early_ticks = 0          # realtime: ticks that came before their sample was due
        self.step_index = 0
        self.retransmissions = 0      # lockstep: sensor samples republished for lack of answer
        if self.lockstep:             # each command releases one step
            self.create_subscription(JointState, relative(TORQUE_COMMAND_TOPIC),
                                     self._on_lockstep_command, cmd_qos, raw=True)
            self.pub_clock = self.create_publisher(ClockMsg, CLOCK_TOPIC,
                                                   loop_topic_qos(CLOCK_TOPIC, True))
            last = (round(self.duration_s * 1e9) // self.period_ns if self.duration_s
                    else None)
            self.lockstep_schedule = LockstepSchedule(self.period_ns, last)
            self.sent: dict[int, tuple[bytes, bytes]] = {}   # sensor messages of a sample
            self.started = False
            self.ready_since = None
            self.last_wait_log = 0.0
            self.step_sent_s = 0.0
            self.create_timer(0.05, self._lockstep_supervise, clock=self.steady)
        else:                         # the drive reads its newest set-points at every tick
            self.poller = Poller(self)
            self.poll_cmd = self.poller.subscribe(JointState, relative(TORQUE_COMMAND_TOPIC),
                                                  cmd_qos, raw=True)
            now = time.time_ns()
            self.epoch_ns = self.epoch_ns or now
            phase_ns = int(cycle_phase * self.period_ns)
            first = next_cycle_ns(now, self.period_ns, phase_ns)
            self.schedule = CycleSchedule(first + self.period_ns, self.period_ns)
            self.create_cycle_timer(self.period_s, phase_ns, self._realtime_tick)
        self.create_timer(0.5, self._publish_diagnostics, clock=self.steady)
        self._publish_commander()
        self.get_logger().info(
            f'{self.clock_mode} plant at {self.rate_hz:g} Hz, channels {", ".join(CHANNEL_NAMES)}'
            f', sensors {", ".join(ps.value.sensors.model for ps in self.params)}')

    def _apply_parameters(self) -> None:
        for channel, ps in zip(self.channels, self.params):
            channel.cfg = ps.value        # the disturbance is read from cfg at every step
        self.drive.reconfigure(self.drive_params.value)

    # ---- one sample ------------------------------------------------------------------------
    def _publish_sensors(self, ns: int) -> tuple[bytes, bytes]:
        """Publish the sample stamped ``ns`` (sensors, then the true state); the two sensor
        messages."""
        samples = [c.measure() for c in self.channels]
        motor_vel = [s.motor_rate_rad_s for s in samples] if self.ideal else ()
        nozzle_vel = [s.nozzle_rate_rad_s for s in samples] if self.ideal else ()
        enc, pubs = self.encoders, self.pubs
        # effort: the torque actual, i.e. the torque produced over the interval just ended
        motor = enc[0].encode(ns, [s.motor_angle_rad for s in samples], motor_vel,
                              [c.plant.last_torque_nm for c in self.channels])
        nozzle = enc[1].encode(ns, [s.nozzle_angle_rad for s in samples], nozzle_vel)
        pubs[0].publish(motor)
        pubs[1].publish(nozzle)
        pos, vel, effort = [], [], []
        for c in self.channels:
            x = c.plant.x
            pos += [x[0], x[2]]
            vel += [x[1], x[3]]
            effort += [c.plant.last_torque_nm, c.plant.transmitted_torque_nm()]
        pubs[2].publish(enc[2].encode(ns, pos, vel, effort))
        self.drive.sampled(ns)
        self.published += 1
        return motor, nozzle

    def _integrate(self, ns: int, torques, time_s: float | None) -> bytes:
        """Integrate one sample with ``torques``; the loads of the interval, serialized."""
        loads = []
        for c, channel in enumerate(self.channels):
            loads += channel.step(torques[c], time_s)
        self.step_index += 1
        return self.encoders[3].encode(ns, loads)

    # ---- realtime ------------------------------------------------------------------------------
    def _realtime_tick(self) -> None:
        self.stats.tick(time.perf_counter())
        t0 = time.perf_counter()
        now_s = time.monotonic()
        owed = self.schedule.owed(time.time_ns())
        if owed < 1:
            self.early_ticks += 1
            return
        stalled = owed - 1 >= self.drive.params.stall_periods
        if stalled:                  # the missed time passes with the torque off, unseen
            for _ in range(owed - 1):
                ns = self.schedule.take()
                self._integrate(ns, (0.0,) * len(self.channels), (ns - self.epoch_ns) * 1e-9)
            self.drive.stalled((owed - 1) * self.period_s, self.schedule.stamp(), now_s)
            owed = 1
        self.caught_up += owed - 1
        for _ in range(owed):
            for data, _ in self.poll_cmd.take(self.max_per_tick):
                self.drive.offer(data, now_s)
            ns = self.schedule.take()
            self._publish_sensors(ns)
            applied = self.drive.command_for(ns, now_s)
            self.pubs[3].publish(self._integrate(ns, applied.torques_nm,
                                                 (ns - self.epoch_ns) * 1e-9))
        self.drive.authority.expire(now_s)
        self._publish_commander()
        self.log_events(self.drive.events)
        self.stats.work(time.perf_counter() - t0)

    # ---- lockstep ------------------------------------------------------------------------------
    def _lockstep_missing(self) -> list[str]:
        """Who is not there yet: the first step must not be lost on anyone."""
        n = self.min_subscribers
        # sensors and /clock: the controller (or autopilot) and the recorder; truth: recorder
        wanted = list(zip(self.pubs, (n, n, n - 1, n - 1))) + [(self.pub_clock, n)]
        missing = [f'{p.topic_name} has {p.get_subscription_count()}/{k} subscribers'
                   for p, k in wanted if p.get_subscription_count() < k]
        for name, pubs, subs in ((TORQUE_COMMAND_TOPIC, 1, n), (CONTROLLER_STATE_TOPIC, 1, n - 1),
                                 (REFERENCE_TOPIC, 1, n)):
            name = self.resolve_topic_name(relative(name))
            have_p, have_s = self.count_publishers(name), self.count_subscribers(name)
            if have_p < pubs or have_s < subs:
                missing.append(f'{name} has {have_p}/{pubs} publishers, {have_s}/{subs} '
                               'subscribers')
        return missing

    def _lockstep_supervise(self) -> None:
        now = time.monotonic()
        if self.started:
            if now - self.step_sent_s > self.retransmit_s and not self.finished.done():
                waiting = self.lockstep_schedule.waiting_for()
                self.get_logger().warning(
                    f'lockstep: no answer to step {waiting[0] // self.period_ns} after '
                    f'{self.retransmit_s:g} s, republishing the sensors of steps '
                    f'{", ".join(str(ns // self.period_ns) for ns in waiting)}')
                for ns in waiting:
                    motor, nozzle = self.sent[ns]
                    self.pubs[0].publish(motor)
                    self.pubs[1].publish(nozzle)
                self.retransmissions += 1
                self.step_sent_s = now
            return
        missing = self._lockstep_missing()
        if missing:
            self.ready_since = None
            if now - self.last_wait_log > 2.0:
                self.last_wait_log = now
                self.get_logger().info('lockstep: waiting: ' + '; '.join(missing))
        elif self.ready_since is None:
            self.ready_since = now
        elif now - self.ready_since >= 0.5:         # let the endpoints finish matching
            self.started = True
            self.get_logger().info('lockstep: all participants present, starting')
            self._lockstep_advance()

    def _lockstep_advance(self) -> None:
        """Do the work the schedule allows, until it waits for an answer: each sample's
        sensors first -- the controller waits for them -- then /clock and the loads of the
        interval that led to it, which only the autopilot and the recorder need."""
        schedule, drive = self.lockstep_schedule, self.drive
        loads = None
        t0 = time.perf_counter()
        integrated = published = False
        while (work := schedule.next(drive.answered)) is not None:
            what, ns = work
            if what == PUBLISH:
                self.sent[ns] = self._publish_sensors(ns)
                self.pub_clock.publish(encode_clock(ns))
                schedule.published()
                self.sent.pop(ns - 2 * self.period_ns, None)   # answered: no retransmission
                published = True
            elif what == INTEGRATE:
                self.stats.tick(t0)
                loads = self._integrate(ns, drive.command_for(ns, 0.0).torques_nm, None)
                schedule.integrated()
                integrated = True
            if loads is not None and what != INTEGRATE:
                self.pubs[3].publish(loads)
                loads = None
            if what == DONE:
                self._lockstep_finish()
                return
        if loads is not None:         # the interval after the last sample
            self.pubs[3].publish(loads)
        if published:
            self.step_sent_s = time.monotonic()
        if integrated:
            self.stats.work(time.perf_counter() - t0)

    def _lockstep_finish(self) -> None:
        for pub in self.pubs + [self.pub_clock]:
            pub.wait_for_all_acked(Duration(seconds=4.0))
        self.get_logger().info(f'lockstep: {self.duration_s:g} s simulated in '
                               f'{self.step_index} steps, done')
        self._publish_diagnostics()
        self.finished.set_result(0)

    def _on_lockstep_command(self, data: bytes) -> None:
        self.drive.offer(data, time.monotonic())
        self._publish_commander()
        if self.started and not self.finished.done():
            self._lockstep_advance()

    # ---- health ------------------------------------------------------------------------------
    def _publish_commander(self) -> None:
        self.publish_commander(self.drive.authority.bound)

    def _publish_diagnostics(self) -> None:
        node = self.get_fully_qualified_name()
        now_s = time.monotonic()
        records = [c.status(f'{self.diagnostic_name}: {ch}', f'{node}/{ch}', self.step_index)
                   for ch, c in zip(CHANNEL_NAMES, self.channels)]
        records.append(self.drive.diagnostics(f'{self.diagnostic_name}: drive', now_s))
        ns = self.step_index * self.period_ns if self.lockstep else time.time_ns()
        self.publish_diagnostics(self.pub_diag, ns, records)

    def destroy_node(self) -> None:
        self.write_stats(self.stats_file, {
            'clock_mode': self.clock_mode, 'steps': self.step_index,
            'sensor_messages_published': self.published, 'samples_caught_up': self.caught_up,
            'early_ticks': self.early_ticks, **self.drive.stats(),
            'retransmissions': self.retransmissions,
            'stop_hits': [c.plant.stop_hits for c in self.channels],
            'timing': self.stats.report()})
        if not self.lockstep:
            self.poller.destroy()
        super().destroy_node()


def main(args=None) -> None:
    main_for(PlantNode, 'tvc_plant', args)


if __name__ == '__main__':
    main()
