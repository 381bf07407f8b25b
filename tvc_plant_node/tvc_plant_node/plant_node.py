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
    sample per period and integrates it with the torque the drive applies. A late tick takes
    the samples it owes, each stamped with its time; a tick ``drive.stall_periods`` late is a
    stall: the missed time passes with the torque off, unseen, and the drive resynchronises on
    new commands (tvc_core.plant_loop decides which).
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

from tvc_core.interface import (CLOCK_TOPIC, CONTROLLER_STATE_TOPIC, DIAGNOSTICS_TOPIC,
                                MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, REFERENCE_TOPIC,
                                relative, SIM_LOADS_TOPIC, SIM_STATES_TOPIC, TORQUE_COMMAND_TOPIC)
from tvc_core.params import CHANNEL_NAMES, DriveParams, InputParams
from tvc_core.plant_loop import PlantLoop
from tvc_core.scenarios import scenario
from tvc_core.timing import LoopStats, next_cycle_ns
from tvc_ros.node import TvcNode
from tvc_ros.params import (channel_parameter_sets, declare, install_epoch_hook,
                            install_parameter_hooks, ParameterSet)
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
                                'scenario time 0 (the disturbance schedule); 0 = the start; '
                                'postponed by whole periods while the scenario has not begun',
                                low=0, high=2**63 - 1, read_only=self.clock_mode == 'lockstep')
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
        self.loop = PlantLoop([ps.value for ps in self.params], self.period_s, seed, substeps,
                              self.drive_params.value, inputs,
                              self.qualified_node_name(commander), self.lockstep,
                              f'{self.get_fully_qualified_name()}/drive', self.token)
        self.drive, self.period_ns = self.loop.drive, self.loop.period_ns
        self.pubs = [self.create_publisher(JointState, relative(t),
                                           loop_topic_qos(t, self.lockstep))
                     for t in LOOP_TOPICS]
        self.by_topic = dict(zip(LOOP_TOPICS, self.pubs))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              topic_qos(DIAGNOSTICS_TOPIC))
        cmd_qos = loop_topic_qos(TORQUE_COMMAND_TOPIC, self.lockstep)
        self.stats = LoopStats(self.period_s)
        self.retransmissions = 0      # lockstep: sensor samples republished for lack of answer
        if self.lockstep:             # each command releases one step
            self.create_subscription(JointState, relative(TORQUE_COMMAND_TOPIC),
                                     self._on_lockstep_command, cmd_qos, raw=True)
            self.pub_clock = self.by_topic[CLOCK_TOPIC] = self.create_publisher(
                ClockMsg, CLOCK_TOPIC, loop_topic_qos(CLOCK_TOPIC, True))
            self.loop.start_lockstep(self.duration_s)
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
            phase_ns = int(cycle_phase * self.period_ns)
            first = next_cycle_ns(now, self.period_ns, phase_ns)
            self.loop.start_realtime(first + self.period_ns, self.epoch_ns or now)
            install_epoch_hook(self, lambda: self.loop.epoch_ns,
                               lambda ns: setattr(self.loop, 'epoch_ns', ns), self.period_ns)
            self.create_cycle_timer(self.period_s, phase_ns, self._realtime_tick)
        self.create_timer(0.5, self._publish_diagnostics, clock=self.steady)
        self._publish_commander()
        self.get_logger().info(
            f'{self.clock_mode} plant at {self.rate_hz:g} Hz, channels {", ".join(CHANNEL_NAMES)}'
            f', sensors {", ".join(ps.value.sensors.model for ps in self.params)}')

    def _apply_parameters(self) -> None:
        self.loop.reconfigure([ps.value for ps in self.params], self.drive_params.value)

    def _realtime_tick(self) -> None:
        self.stats.tick(time.perf_counter())
        t0 = time.perf_counter()
        if not self.loop.realtime_tick(time.time_ns(), time.monotonic(), self._commands,
                                       self._publish):
            return
        self._publish_commander()
        self.log_events(self.drive.events)
        self.stats.work(time.perf_counter() - t0)

    def _commands(self):
        return (data for data, _ in self.poll_cmd.take(self.loop.max_per_tick))

    def _publish(self, topic: str, data: bytes) -> None:
        self.by_topic[topic].publish(data)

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
                waiting = self.loop.waiting_steps()
                self.get_logger().warning(
                    f'lockstep: no answer to step {waiting[0]} after {self.retransmit_s:g} s, '
                    f'republishing the sensors of steps {", ".join(map(str, waiting))}')
                self.loop.resend(self._publish)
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
        progress = self.loop.lockstep_advance(self._publish, self.stats)
        if progress.done:
            self._lockstep_finish()
        elif progress.published:
            self.step_sent_s = time.monotonic()

    def _lockstep_finish(self) -> None:
        for pub in self.pubs + [self.pub_clock]:
            pub.wait_for_all_acked(Duration(seconds=4.0))
        self.get_logger().info(f'lockstep: {self.duration_s:g} s simulated in '
                               f'{self.loop.step_index} steps, done')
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
        records = self.loop.statuses(self.diagnostic_name, self.get_fully_qualified_name(),
                                     time.monotonic())
        ns = self.loop.step_index * self.period_ns if self.lockstep else time.time_ns()
        self.publish_diagnostics(self.pub_diag, ns, records)

    def destroy_node(self) -> None:
        self.write_stats(self.stats_file, {
            'clock_mode': self.clock_mode, **self.loop.counts(),
            'retransmissions': self.retransmissions, 'timing': self.stats.report()})
        if not self.lockstep:
            self.poller.destroy()
        super().destroy_node()


def main(args=None) -> None:
    main_for(PlantNode, 'tvc_plant', args)


if __name__ == '__main__':
    main()
