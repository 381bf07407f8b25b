"""The plant of both channels as its node runs it, without ROS: commands in, samples out.

:class:`PlantLoop` holds one :class:`~tvc_core.sim.SimulatedChannel` per channel behind the
:class:`~tvc_core.drive.Drive` a real driver shares, serializes what it publishes, and takes the
decisions the plant node only wires to topics:

``realtime`` (:meth:`PlantLoop.realtime_tick`, at every tick of the wall-clock timer)
    The tick takes the samples the wall clock is owed (:meth:`CycleSchedule.plan
    <tvc_core.timing.CycleSchedule.plan>`): none when it came early; those due since the last
    tick when it came late, each stamped with its due time (lateness shows as latency, never in
    the sampled physics); and when it is ``drive.stall_periods`` late or more, a stall: the
    missed samples pass with the torque off, neither measured nor commanded, and the drive
    resynchronises on new commands.
``lockstep`` (:meth:`PlantLoop.lockstep_advance`, after every command)
    :class:`~tvc_core.timing.LockstepSchedule` orders the work, pipelined by one sample: each
    sample's sensors first -- the controller waits for them -- then /clock and the loads of the
    interval that led to it, which only the autopilot and the recorder need. The sensor
    messages of a sample are kept until it is answered, to be published again
    (:meth:`PlantLoop.resend`) when the answer is long in coming.

Every message comes out serialized (CDR), for the topic of :mod:`tvc_core.interface` it is
published on.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, NamedTuple, Sequence

from .cdr import encode_clock, JointStateEncoder
from .drive import Drive
from .interface import (CLOCK_TOPIC, DiagnosticRecord, motor_joint, MOTOR_STATES_TOPIC,
                        nozzle_joint, NOZZLE_STATES_TOPIC, SIM_LOAD_NAMES, SIM_LOADS_TOPIC,
                        SIM_STATES_TOPIC)
from .params import ChannelConfig, CHANNEL_NAMES, DriveParams, InputParams
from .sensors import sensor_seeds
from .sim import SimulatedChannel
from .timing import CycleSchedule, DONE, INTEGRATE, LockstepSchedule, LoopStats, PUBLISH

__all__ = ['PlantLoop', 'LockstepProgress']

Publish = Callable[[str, bytes], None]      # (topic, serialized message)


class LockstepProgress(NamedTuple):
    """What :meth:`PlantLoop.lockstep_advance` did."""

    published: bool         # a sample went out
    done: bool              # the last sample is answered: the run is over


class PlantLoop:
    """Both channels' simulated actuators and sensors behind one drive.

    Parameters
    ----------
    configs : sequence of ChannelConfig
        The true plant of each channel of :data:`~tvc_core.params.CHANNEL_NAMES`.
    period_s : float
        Sample period.
    seed : int
        Seed of the sensor noise (each channel draws its own stream from it).
    substeps : int
        Finest subdivision of a sample in which the plant changes region.
    drive_params, inputs : DriveParams, InputParams
        The drive's watchdog, command age and stall limits; the size and rate of its inputs.
    commander : str
        The controller node the drive obeys ('' = the first that commands).
    lockstep : bool
        The plant owns time (every command answers one sample).
    hardware_id, token : str
        The drive's diagnostic hardware id; the session token every message carries.
    """

    def __init__(self, configs: Sequence[ChannelConfig], period_s: float, seed: int,
                 substeps: int, drive_params: DriveParams, inputs: InputParams, commander: str,
                 lockstep: bool, hardware_id: str, token: str) -> None:
        self.period_s = period_s
        # the one sample of computation delay is the drive's (it applies the answer to the
        # sample before each interval), in both clock modes
        self.channels = [SimulatedChannel(cfg, period_s, sd, substeps, delay_samples=0)
                         for cfg, sd in zip(configs, sensor_seeds(seed, len(CHANNEL_NAMES)))]
        self.period_ns = self.channels[0].period_ns
        motors = [motor_joint(ch) for ch in CHANNEL_NAMES]
        nozzles = [nozzle_joint(ch) for ch in CHANNEL_NAMES]
        self.drive = Drive(motors, [c.plant.torque_limit_nm for c in self.channels], period_s,
                           drive_params, inputs, commander, lockstep, hardware_id=hardware_id)
        self.max_per_tick = inputs.max_messages_per_tick
        self.ideal = all(cfg.sensors.model == 'ideal' for cfg in configs)
        truth = [j for ch in CHANNEL_NAMES for j in (motor_joint(ch), nozzle_joint(ch))]
        self.encoders = {topic: JointStateEncoder(names, token) for topic, names in (
            (MOTOR_STATES_TOPIC, motors), (NOZZLE_STATES_TOPIC, nozzles),
            (SIM_STATES_TOPIC, truth), (SIM_LOADS_TOPIC, SIM_LOAD_NAMES))}
        self.schedule: CycleSchedule | None = None     # realtime: when the samples are due
        self.epoch_ns = 0
        self.lockstep_schedule: LockstepSchedule | None = None
        self.sent: dict[int, tuple[bytes, bytes]] = {}   # lockstep: sensor messages of a sample
        self.published = 0
        self.caught_up = 0            # realtime: samples taken late, to keep up
        self.early_ticks = 0          # realtime: ticks that came before their sample was due
        self.step_index = 0

    def reconfigure(self, configs: Sequence[ChannelConfig], drive_params: DriveParams) -> None:
        for channel, cfg in zip(self.channels, configs):
            channel.cfg = cfg             # the disturbance is read from cfg at every step
        self.drive.reconfigure(drive_params)

    # ---- one sample ------------------------------------------------------------------------
    def sample(self, ns: int, publish: Publish) -> tuple[bytes, bytes]:
        """Publish the sample stamped ``ns`` (sensors, then the true state); the two sensor
        messages."""
        samples = [c.measure() for c in self.channels]
        motor_vel = [s.motor_rate_rad_s for s in samples] if self.ideal else ()
        nozzle_vel = [s.nozzle_rate_rad_s for s in samples] if self.ideal else ()
        enc = self.encoders
        # effort: the torque actual, i.e. the torque produced over the interval just ended
        motor = enc[MOTOR_STATES_TOPIC].encode(ns, [s.motor_angle_rad for s in samples],
                                               motor_vel,
                                               [c.plant.last_torque_nm for c in self.channels])
        nozzle = enc[NOZZLE_STATES_TOPIC].encode(ns, [s.nozzle_angle_rad for s in samples],
                                                 nozzle_vel)
        publish(MOTOR_STATES_TOPIC, motor)
        publish(NOZZLE_STATES_TOPIC, nozzle)
        pos, vel, effort = [], [], []
        for c in self.channels:
            x = c.plant.x
            pos += [x[0], x[2]]
            vel += [x[1], x[3]]
            effort += [c.plant.last_torque_nm, c.plant.transmitted_torque_nm()]
        publish(SIM_STATES_TOPIC, enc[SIM_STATES_TOPIC].encode(ns, pos, vel, effort))
        self.drive.sampled(ns)
        self.published += 1
        return motor, nozzle

    def integrate(self, ns: int, torques, time_s: float | None) -> bytes:
        """Integrate one sample with ``torques`` (``time_s``: the scenario time of the sample,
        for the disturbance; None: the plant's own); the loads of the interval, serialized for
        :data:`~tvc_core.interface.SIM_LOADS_TOPIC`."""
        loads = []
        for c, channel in enumerate(self.channels):
            loads += channel.step(torques[c], time_s)
        self.step_index += 1
        return self.encoders[SIM_LOADS_TOPIC].encode(ns, loads)

    # ---- realtime ------------------------------------------------------------------------------
    def start_realtime(self, first_ns: int, epoch_ns: int) -> None:
        """Samples due from ``first_ns`` on, one a period; scenario time 0 at ``epoch_ns``."""
        self.schedule = CycleSchedule(first_ns, self.period_ns)
        self.epoch_ns = epoch_ns

    def realtime_tick(self, now_ns: int, now_s: float, commands: Callable[[], Iterable[bytes]],
                      publish: Publish) -> bool:
        """One tick of the wall-clock timer at ``now_ns`` (``now_s`` on the monotonic clock):
        the samples it owes, as the module docstring says, each with the newest commands
        (``commands()``: the serialized ones received since it was last called); False when
        the tick came early and took none."""
        schedule = self.schedule
        plan = schedule.plan(now_ns, self.drive.params.stall_periods)
        if not plan.taken:
            self.early_ticks += 1
            return False
        if plan.unseen:              # the missed time passes with the torque off, unseen
            for _ in range(plan.unseen):
                ns = schedule.take()
                self.integrate(ns, (0.0,) * len(self.channels), (ns - self.epoch_ns) * 1e-9)
            self.drive.stalled(plan.unseen * self.period_s, schedule.stamp(), now_s)
        self.caught_up += plan.taken - 1
        for _ in range(plan.taken):
            for data in commands():
                self.drive.offer(data, now_s)
            ns = schedule.take()
            self.sample(ns, publish)
            applied = self.drive.command_for(ns, now_s)
            publish(SIM_LOADS_TOPIC, self.integrate(ns, applied.torques_nm,
                                                    (ns - self.epoch_ns) * 1e-9))
        self.drive.authority.expire(now_s)
        return True

    # ---- lockstep ------------------------------------------------------------------------------
    def start_lockstep(self, duration_s: float) -> None:
        """Samples from 0 to ``duration_s`` of simulated time (0: until stopped)."""
        last = round(duration_s * 1e9) // self.period_ns if duration_s else None
        self.lockstep_schedule = LockstepSchedule(self.period_ns, last)

    def lockstep_advance(self, publish: Publish, stats: LoopStats) -> LockstepProgress:
        """Do the work the schedule allows, until it waits for an answer (module docstring);
        ``stats`` times each integration."""
        schedule, drive = self.lockstep_schedule, self.drive
        loads = None
        t0 = time.perf_counter()
        integrated = published = False
        while (work := schedule.next(drive.answered)) is not None:
            what, ns = work
            if what == PUBLISH:
                self.sent[ns] = self.sample(ns, publish)
                publish(CLOCK_TOPIC, encode_clock(ns))
                schedule.published()
                self.sent.pop(ns - 2 * self.period_ns, None)   # answered: no retransmission
                published = True
            elif what == INTEGRATE:
                stats.tick(t0)
                loads = self.integrate(ns, drive.command_for(ns, 0.0).torques_nm, None)
                schedule.integrated()
                integrated = True
            if loads is not None and what != INTEGRATE:
                publish(SIM_LOADS_TOPIC, loads)
                loads = None
            if what == DONE:
                return LockstepProgress(published, True)
        if loads is not None:         # the interval after the last sample
            publish(SIM_LOADS_TOPIC, loads)
        if integrated:
            stats.work(time.perf_counter() - t0)
        return LockstepProgress(published, False)

    def waiting_steps(self) -> list[int]:
        """The published steps whose answers the plant still waits for, oldest first."""
        return [ns // self.period_ns for ns in self.lockstep_schedule.waiting_for()]

    def resend(self, publish: Publish) -> None:
        """Publish again the sensor messages of the samples still waiting for an answer."""
        for ns in self.lockstep_schedule.waiting_for():
            motor, nozzle = self.sent[ns]
            publish(MOTOR_STATES_TOPIC, motor)
            publish(NOZZLE_STATES_TOPIC, nozzle)

    # ---- health ------------------------------------------------------------------------------
    def statuses(self, name: str, node: str, now_s: float) -> list[DiagnosticRecord]:
        """Each channel's health (``name: channel``, hardware ``node/channel``) and the
        drive's (``name: drive``)."""
        records = [c.status(f'{name}: {ch}', f'{node}/{ch}', self.step_index)
                   for ch, c in zip(CHANNEL_NAMES, self.channels)]
        records.append(self.drive.diagnostics(f'{name}: drive', now_s))
        return records

    def counts(self) -> dict:
        """The loop's counts and the drive's, for the node's statistics file."""
        return {'steps': self.step_index, 'sensor_messages_published': self.published,
                'samples_caught_up': self.caught_up, 'early_ticks': self.early_ticks,
                **self.drive.stats(), 'stop_hits': [c.plant.stop_hits for c in self.channels]}
