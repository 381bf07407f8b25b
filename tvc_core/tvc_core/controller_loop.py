"""The controller of both channels as its node runs it, without ROS: inputs in, commands out.

:class:`ControllerLoop` holds one :class:`~tvc_core.supervision.SupervisedController` per channel
and the trust boundary of their inputs (:mod:`tvc_core.inputs`), and takes the decisions the
node only wires to topics:

``realtime`` (:meth:`ControllerLoop.tick`, at every period)
    Samples that stopped coming are a dropout of every channel (zero torque; a channel that was
    driving resumes by itself on a consistent stream). Otherwise the law runs on every sample
    that came since the last tick, oldest first (the observer and the adaptive laws see the
    plant's regular sample stream whatever the phase of the two timers), and the command of the
    newest goes out; with no new sample the last command is repeated.
``lockstep`` (:meth:`ControllerLoop.lockstep_answers`, after every input)
    Each stamp is answered once both of its sensor samples and the reference due at it are in:
    the same inputs always give the same command.

A command answers a sample: it carries that sample's stamp. Commands are sent only while the
controller commands the drive (from an arm to a disarm), so a controller that was never armed
cannot take a free drive; and it does not arm while the drive obeys another controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from .authority import SourceBinding
from .inputs import InputError, ReferenceInput, SensorStream, StampWindow
from .interface import DiagnosticRecord, DRIVE_COMMANDER_TOPIC
from .params import ChannelConfig, InputParams
from .reference import ReferenceSample
from .sensors import SensorSample
from .supervision import ARMED, FAULT, SupervisedController

__all__ = ['ControllerLoop', 'LoopOutput']

MAX_SAMPLES_PER_TICK = 10      # realtime: queued samples the law catches up on in one period
NOT_HEARD = f'the drive has not said yet whom it obeys ({DRIVE_COMMANDER_TOPIC})'
# lockstep: answers kept for a retransmitted sample (the plant waits for at most two)
LOCKSTEP_ANSWERS_KEPT = 4


@dataclass(frozen=True)
class LoopOutput:
    """What the node publishes for one answered sample."""

    stamp_ns: int
    torques_nm: tuple
    state_values: tuple | None      # /tvc/controller/state; None when only repeating
    send_command: bool


class ControllerLoop:
    """Both channels' supervised controllers behind the trust boundary of their inputs.

    Parameters
    ----------
    kind : str
        A law that may drive an actuator (:func:`tvc_core.controllers.check_hil_name`).
    configs : sequence of ChannelConfig
        One per channel, in the order of ``channels``.
    channels : sequence of str
        Channel names.
    motor_joints, nozzle_joints : sequence of str
        The joints of each channel.
    period_s : float
        Control period.
    inputs : InputParams
        Message size, stamp window, sender release, messages per tick.
    token : str
        This controller's session token (its commands carry it).
    lockstep : bool
        Answer every stamp instead of ticking on the wall clock.
    auto_arm : bool
        Arm each channel on its first consistent sample with a reference.
    delay_samples : int
        Computation delay the observers model.
    reference_period_ns : int
        Lockstep: the autopilot's period, to know which reference a step needs.
    expected_drive, expected_autopilot : str
        Accept samples / references only from these nodes ('' = the first sender).
    rho_count : int
        Adaptive parameters per channel in the state (NaN where a law has fewer).
    """

    def __init__(self, kind: str, configs: Sequence[ChannelConfig], channels: Sequence[str],
                 motor_joints: Sequence[str], nozzle_joints: Sequence[str], period_s: float,
                 inputs: InputParams, token: str, *, lockstep: bool = False,
                 auto_arm: bool = False, delay_samples: int = 1,
                 reference_period_ns: int = 10_000_000, expected_drive: str = '',
                 expected_autopilot: str = '', rho_count: int = 25) -> None:
        self.kind = kind
        self.names = list(channels)
        self.period_s = period_s
        self.lockstep = lockstep
        self.token = token
        self.params = inputs
        self.channels = [SupervisedController(kind, cfg, period_s, delay_samples=delay_samples,
                                              auto_arm=auto_arm) for cfg in configs]
        self.rho_count = rho_count
        sensor_window = None if lockstep else StampWindow(inputs.max_stamp_lead_s,
                                                          inputs.max_sample_age_s)
        self.sensors = SensorStream(motor_joints, nozzle_joints,
                                    SourceBinding('sensor samples', inputs.source_release_s,
                                                  expected_drive),
                                    sensor_window, inputs.max_message_bytes)
        timeout = configs[0].supervisor.reference_timeout_s
        self.references = ReferenceInput(
            nozzle_joints, SourceBinding('references', inputs.source_release_s,
                                         expected_autopilot),
            None if lockstep else StampWindow(inputs.max_stamp_lead_s, timeout),
            inputs.max_message_bytes)
        self.reference_period_ns = reference_period_ns
        # whom the drive says it obeys ('' = none); None until it has said it: until then no
        # channel arms, so that a controller started beside a bound one cannot take the drive
        self.drive_commander: str | None = None
        for cc in self.channels:
            cc.arm_blocked = NOT_HEARD
        self.commanding = False            # armed by someone, and not disarmed since
        self.states = [cc.state for cc in self.channels]
        self.events: list[tuple[str, str]] = []    # (level, text) for the node's log
        self.steps = 0
        self.held = 0                      # realtime ticks without a new sample
        self.last_stamp: int | None = None
        self.last_command: LoopOutput | None = None
        self.latest_reference_ns = -1
        self.pending_references: list[tuple[int, list]] = []   # lockstep, by stamp
        self.last_answered: LoopOutput | None = None
        self.answers: dict[int, LoopOutput] = {}     # lockstep: the latest, by stamp

    # ---- configuration and arming --------------------------------------------------------
    def reconfigure(self, configs: Sequence[ChannelConfig]) -> None:
        for cc, cfg in zip(self.channels, configs):
            cc.reconfigure(cfg)

    def drive_has_no_commander_topic(self) -> None:
        """The drive publishes no /tvc/drive/commander (a driver that predates it): arming is
        then the operator's call alone."""
        if self.drive_commander is None:
            self.set_drive_commander('')
            self.events.append(('WARN', f'the drive does not publish {DRIVE_COMMANDER_TOPIC}: '
                                        'it cannot say whether another controller commands it'))

    def set_drive_commander(self, token: str) -> None:
        """What the drive reports it obeys; a controller the drive does not obey stops."""
        self.drive_commander = token
        other = token and token != self.token
        for cc in self.channels:
            cc.arm_blocked = f'the drive obeys another controller ({token})' if other else ''
        if other and self.commanding:
            self.disarm(f'the drive obeys another controller ({token})')
            self.events.append(('ERROR', f'the drive obeys {token}, not this controller: '
                                         'disarmed'))

    def arm(self) -> tuple[bool, str]:
        silent = [w for w, a in self.sensors.arrival_s.items() if a is None]
        if silent:
            return False, f'no {" or ".join(silent)} sensor sample yet'
        results = [cc.arm() for cc in self.channels]
        if any(ok for ok, _ in results):
            self.commanding = True
        self._log_states()
        return all(ok for ok, _ in results), '; '.join(
            f'{ch}: {why}' for ch, (_, why) in zip(self.names, results))

    def disarm(self, reason: str = 'disarmed on request') -> None:
        for cc in self.channels:
            cc.disarm(reason)
        self.commanding = False
        self._log_states()

    # ---- inputs ------------------------------------------------------------------------------
    def offer_sensor(self, which: str, data: bytes, now_ns: int, now_s: float) -> str:
        """Take one serialized sample of topic ``which`` ('motor' or 'nozzle'); '' or why it
        was refused."""
        try:
            self.sensors.offer(which, data, self._window_clock(now_ns), now_s)
        except InputError as exc:
            return str(exc)
        return ''

    def offer_reference(self, data: bytes, now_ns: int, now_s: float) -> str:
        try:
            stamp, refs = self.references.offer(data, self._window_clock(now_ns), now_s)
        except InputError as exc:
            return str(exc)
        self.latest_reference_ns = max(self.latest_reference_ns, stamp)
        if self.lockstep:     # a step uses the reference due at its own stamp
            self.pending_references.append((stamp, refs))
            self.pending_references.sort(key=lambda r: r[0])
        else:
            self._use_reference(stamp, refs, now_s)
        return ''

    def _window_clock(self, now_ns: int) -> int | None:
        return None if self.lockstep else now_ns

    def _use_reference(self, stamp: int, refs, now_s: float | None = None) -> None:
        """Hand a reference to each channel's guard; what it refused or clamped is recorded
        with the input (a WARN on /diagnostics)."""
        for ch, cc, (angle, rate, acc) in zip(self.names, self.channels, refs):
            result = cc.set_reference(ReferenceSample(stamp * 1e-9, angle, rate, acc))
            if result.reason:
                record = self.references.record
                text = f'{ch}: {result.reason}'
                if result.accepted:
                    record.note('guard', text, now_s, f'guard {ch}')
                else:
                    record.refuse('guard', text, now_s, f'guard {ch}')

    # ---- realtime ------------------------------------------------------------------------------
    def tick(self, now_s: float) -> list[LoopOutput]:
        """One realtime period: the outputs to publish, oldest first (``now_s`` monotonic)."""
        timeout_s = self.channels[0].cfg.supervisor.sensor_timeout_periods * self.period_s
        ages = self.sensors.ages(now_s)
        if any(a is None or a > timeout_s for a in ages.values()):
            # silence is a fault once both sensors have spoken; before that (start-up,
            # discovery) an unarmed channel just waits
            started = all(a is not None for a in ages.values())
            what = ', '.join(f'{w} {"never" if a is None else f"{a * 1e3:.1f} ms ago"}'
                             for w, a in ages.items())
            for cc in self.channels:
                if started or cc.state == ARMED:
                    cc.dropout(f'sensor samples stale (last new: {what})', now_s)
            self._log_states()
            return []
        new = self.sensors.new_stamps(self.last_stamp, MAX_SAMPLES_PER_TICK)
        if not new:
            # no new sample this period: hold the last command rather than run the law twice
            # on one measurement (the staleness check above bounds how long)
            self.held += 1
            if self.last_command is not None and self.commanding:
                return [LoopOutput(self.last_command.stamp_ns, self.last_command.torques_nm,
                                   None, True)]
            return []
        out = []
        for i, stamp in enumerate(new):
            self.sensors.pair_with_latest_nozzle(stamp)
            out.append(self._control(stamp, send=i == len(new) - 1))
        self.last_stamp = new[-1]
        self.last_command = out[-1]
        self.sensors.forget(new[-1], keep_last=True)
        return out

    # ---- lockstep ------------------------------------------------------------------------------
    def lockstep_answers(self) -> list[LoopOutput]:
        """Answer every stamp whose samples and due reference are in, in order; a stamp already
        answered that comes again (the plant retransmitted it) gets the same answer, while it
        is one of the last ``LOCKSTEP_ANSWERS_KEPT``."""
        out = []
        motor = self.sensors.samples['motor']
        for stamp in sorted(s for s in motor if s in self.sensors.samples['nozzle']):
            last = self.last_answered
            if last is not None and stamp <= last.stamp_ns:
                again = self.answers.get(stamp)
                if again is not None:
                    out.append(again)
                self.sensors.forget(stamp)
                continue
            due = (stamp // self.reference_period_ns) * self.reference_period_ns
            if self.latest_reference_ns < due:
                break                    # the reference of this step is not in yet
            while self.pending_references and self.pending_references[0][0] <= stamp:
                self._use_reference(*self.pending_references.pop(0), self.sensors.last_offer_s)
            self.last_answered = answer = self._control(stamp, send=True)
            self.answers[stamp] = answer
            if len(self.answers) > LOCKSTEP_ANSWERS_KEPT:
                del self.answers[min(self.answers)]
            out.append(answer)
            self.sensors.forget(stamp)
        return out

    # ---- the law -------------------------------------------------------------------------------
    def _control(self, stamp: int, send: bool) -> LoopOutput:
        t = stamp * 1e-9
        mpos, mvel, npos, nvel = self.sensors.paired(stamp)
        torques, values = [], []
        nan_rho = [math.nan] * self.rho_count
        for c, cc in enumerate(self.channels):
            out = cc.step(SensorSample(t, mpos[c], npos[c], mvel[c], nvel[c]))
            torques.append(out.torque_nm)
            values.extend(out.internals)
            values.extend(cc.last_reference)
            rho = cc.adaptive_parameters if cc.state == ARMED else ()
            values.extend(rho if len(rho) == self.rho_count else nan_rho)
        self._log_states()
        self.steps += 1
        return LoopOutput(stamp, tuple(torques), tuple(values), send and self.commanding)

    def _log_states(self) -> None:
        for c, cc in enumerate(self.channels):
            if cc.state != self.states[c]:
                if cc.state == ARMED:
                    self.commanding = True       # armed by itself (auto_arm, a resume)
                self.events.append(('ERROR' if cc.state == FAULT else 'INFO',
                                    f'{self.names[c]}: {self.states[c]} -> {cc.state}: '
                                    f'{cc.reason}'))
                self.states[c] = cc.state

    # ---- health --------------------------------------------------------------------------------
    def diagnostics(self, node: str, now_s: float, hold_s: float = 5.0, *,
                    hardware_id: str | None = None) -> list[DiagnosticRecord]:
        """Each channel's state, and the inputs: ERROR while a refused sender is recent, WARN
        while another refused input is. Names are ``<node>: <channel>``, hardware ids
        ``<hardware_id>/<channel>`` (``hardware_id`` defaults to ``node``)."""
        hardware_id = node if hardware_id is None else hardware_id
        out = []
        for ch, cc in zip(self.names, self.channels):
            level = {ARMED: 'OK', FAULT: 'ERROR'}.get(cc.state, 'WARN')
            text = cc.reason
            if cc.state == ARMED and cc.reference_problem:
                level, text = 'WARN', cc.reference_problem
            out.append(DiagnosticRecord(f'{node}: {ch}', level, text, f'{hardware_id}/{ch}', {
                'state': cc.state, 'faults': cc.faults, 'controller': self.kind,
                'last_fault': cc.last_fault or 'none',
                'reference_problem': cc.reference_problem or 'none'}))
        level, problems, values = 'OK', [], {}
        inputs = (('sensors', self.sensors.binding, list(self.sensors.inputs.values())),
                  ('references', self.references.binding, [self.references]))
        for what, binding, parts in inputs:
            values[f'{what}_from'] = binding.bound or 'none'
            values[f'refused_{what}'] = sum(p.record.refused for p in parts)
            for p in parts:
                recent = p.record.recent(now_s, hold_s)
                if 'sender' in recent:          # the authority problem first, and an ERROR
                    problems.append(recent.pop('sender'))
                    level = 'ERROR'
                problems += recent.values()
                if recent and level == 'OK':
                    level = 'WARN'
        values.update({'steps': self.steps, 'held_periods': self.held,
                       'drive_obeys': ('unknown' if self.drive_commander is None
                                       else self.drive_commander or 'none'),
                       'commanding': self.commanding})
        out.append(DiagnosticRecord(f'{node}: inputs', level,
                                    '; '.join(dict.fromkeys(problems)) or 'all inputs valid',
                                    f'{hardware_id}/inputs', values))
        return out

    def stats(self) -> dict:
        senders = {}
        for what, binding in (('sensors', self.sensors.binding),
                              ('references', self.references.binding)):
            senders[what] = {'bound': binding.bound, 'bindings': binding.bindings,
                             'refused_senders': dict(binding.refused)}
        records = {f'{w} sensors': inp.record for w, inp in self.sensors.inputs.items()}
        records['references'] = self.references.record
        return {'controller': self.kind, 'steps': self.steps, 'held_periods': self.held,
                'states': {ch: cc.state for ch, cc in zip(self.names, self.channels)},
                'faults': {ch: cc.faults for ch, cc in zip(self.names, self.channels)},
                'last_fault': {ch: cc.last_fault for ch, cc in zip(self.names, self.channels)},
                'law_fault': {ch: cc.law_fault for ch, cc in zip(self.names, self.channels)},
                'refused': {k: r.refused for k, r in records.items()},
                'refused_by_reason': {k: dict(r.by_reason) for k, r in records.items()},
                'senders': senders}
