"""One channel's controller behind its guards: reference validation, sensor supervision, arming.

:class:`SupervisedController` is what both ``tvc sim`` and the controller node run per channel,
so the offline run and the ROS run take the same decisions:

* references pass :class:`~tvc_core.reference.ReferenceGuard` (non-finite rejected and the last
  valid kept, angle clamped inside the hard stop, rate and acceleration clamped); a reference
  older than ``reference_timeout_s`` is replaced by a hold at the last commanded angle;
* every sensor sample passes :class:`SensorSupervisor` (non-finite, an encoder jump no motor
  can make, a frozen transducer, transducer and encoder disagreeing beyond what the shaft can
  twist); :class:`tvc_core.inputs.SensorStream` decides when the samples stopped coming;
* the motor is driven only while ARMED. A fault drops to FAULT at once: zero torque, the
  drive's safe state (with a suspect sensor nothing can be held reliably; the nozzle coasts to
  rest on its friction). FAULT clears to DISARMED after ``rearm_samples`` consistent samples,
  and only an explicit :meth:`arm` drives again. ``auto_arm`` arms once, on the first
  consistent sample with a valid reference (what the bring-up asks for). A dropout (the samples
  stop coming, :meth:`SupervisedController.dropout`) is treated as a communication fault: zero
  torque at once, and a channel that was driving resumes by itself on a consistent stream, after
  as many consistent samples as the dropout lost (at least :data:`MIN_RESUME_SAMPLES`, at most
  ``rearm_samples``): a short host stall costs about its own length of zero torque, not
  ``rearm_samples`` periods, while a long outage is confirmed as long as a fault is.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .controllers import ControlOutput, INTERNAL_NAMES, LawContext, make_controller, PaperGains
from .model import ActuatorConstants
from .params import ChannelConfig
from .reference import GuardResult, ReferenceSample, ReferenceTracker
from .sensors import SensorSample

__all__ = ['SupervisedController', 'SensorSupervisor', 'SupervisorConstants', 'DISARMED', 'ARMED',
           'FAULT', 'MIN_RESUME_SAMPLES']

DISARMED, ARMED, FAULT = 'disarmed', 'armed', 'fault'
_NAN_INTERNALS = (math.nan,) * len(INTERNAL_NAMES)
# the fewest consistent samples a dropout resumes on: enough for the supervisor's checks of
# each sample against the one before to have run on the stream that came back
MIN_RESUME_SAMPLES = 5


class SupervisorConstants(NamedTuple):
    """What :meth:`SensorSupervisor.check` reads, for the compiled mirror of it
    (tvc_campaign.kernel)."""

    nozzle_per_motor_rad: float
    noisy: bool                      # the frozen-transducer check is on
    period_s: float
    max_motor_rate_rad_s: float
    max_disagreement_rad: float      # of nozzle angle
    frozen_samples: int


class SensorSupervisor:
    """Consistency checks on one channel's sensor samples; :meth:`check` returns a fault."""

    def __init__(self, cfg: ChannelConfig, period_s: float) -> None:
        self.limits = cfg.supervisor
        self.nozzle_per_motor_rad = ActuatorConstants.of(cfg.actuator).nozzle_per_motor_rad
        self.noisy = cfg.sensors.model == 'realistic' and cfg.sensors.transducer_noise_rad > 0.0
        self.period_s = period_s
        self.reset()

    def reset(self) -> None:
        self.last: SensorSample | None = None
        self.offset: float | None = None     # transducer minus encoder at the first sample
        self.identical_readings = 0

    def check(self, y: SensorSample) -> str:
        """'' if ``y`` is consistent with the samples before it, else the reason."""
        p = self.limits
        if not (math.isfinite(y.motor_angle_rad) and math.isfinite(y.nozzle_angle_rad)):
            return 'non-finite sensor value'
        if not math.isfinite(y.stamp_s):
            return 'non-finite sample stamp'
        last = self.last
        if last is not None and y.stamp_s < last.stamp_s:
            return (f'sample stamped {1e3 * (last.stamp_s - y.stamp_s):.3f} ms before the '
                    'previous one')
        self.last = y
        disagreement = y.nozzle_angle_rad - self.nozzle_per_motor_rad * y.motor_angle_rad
        if self.offset is None:
            self.offset = disagreement
        if last is not None:
            dt = max(y.stamp_s - last.stamp_s, self.period_s)
            jump = abs(y.motor_angle_rad - last.motor_angle_rad)
            if jump > p.max_motor_rate_rad_s * dt:
                return (f'encoder jump of {jump:.3g} rad in {dt * 1e3:.3g} ms (more than '
                        f'{p.max_motor_rate_rad_s:g} rad/s)')
            if self.noisy:
                same = y.nozzle_angle_rad == last.nozzle_angle_rad
                self.identical_readings = self.identical_readings + 1 if same else 0
                if self.identical_readings >= p.frozen_samples:
                    return f'nozzle transducer frozen for {self.identical_readings} samples'
        if abs(disagreement - self.offset) > p.max_disagreement_rad:
            return (f'transducer and encoder disagree by '
                    f'{math.degrees(disagreement - self.offset):.3f} deg of nozzle angle '
                    f'(limit {math.degrees(p.max_disagreement_rad):.3f})')
        return ''

    def kernel_constants(self) -> SupervisorConstants:
        """The constants :meth:`check` reads."""
        p = self.limits
        return SupervisorConstants(
            nozzle_per_motor_rad=self.nozzle_per_motor_rad, noisy=self.noisy,
            period_s=self.period_s, max_motor_rate_rad_s=p.max_motor_rate_rad_s,
            max_disagreement_rad=p.max_disagreement_rad, frozen_samples=p.frozen_samples)


class SupervisedController:
    """Controller of one channel with reference tracking, sensor supervision and arming.

    Parameters
    ----------
    kind : str
        A law's name (:func:`tvc_core.controllers.resolve`): a built-in kind, an entry
        point or ``module:Class``.
    cfg : ChannelConfig
        Nominal model, gains, supervisor and reference margin of the channel.
    period_s : float
        Controller period.
    literal_gains : PaperGains, optional
        Gains of 'smc-literal'.
    delay_samples : int
        Computation delay the observers model.
    auto_arm : bool
        Arm on the first consistent sample that has a valid reference.
    rearm_samples : int
        Consistent samples after which a FAULT clears to DISARMED; the most a dropout resumes
        on.
    """

    def __init__(self, kind: str, cfg: ChannelConfig, period_s: float,
                 literal_gains: PaperGains | None = None, delay_samples: int = 1,
                 auto_arm: bool = True, rearm_samples: int = 100) -> None:
        self.kind = kind
        self.cfg = cfg
        self.period_s = period_s
        self.literal_gains = literal_gains
        self.delay_samples = delay_samples
        self.law = make_controller(kind, cfg, period_s, literal_gains, delay_samples)
        self.torque_limit_nm = cfg.actuator.torque_limit_nm
        self.tracker = ReferenceTracker(
            cfg.actuator.nozzle_limit_rad - cfg.reference.limit_margin_rad, cfg.supervisor)
        self.supervisor = SensorSupervisor(cfg, period_s)
        self.auto_arm = auto_arm
        self.arm_blocked = ''             # why arming is refused whatever the state ('' = not)
        self.rearm_samples = rearm_samples
        self.state = DISARMED
        self.reason = 'not armed yet'
        self.consistent_samples = 0       # in FAULT: consistent samples since the last bad one
        self.resume_when_consistent = False   # re-arm by itself when the fault clears (dropout)
        self.resume_after = rearm_samples     # consistent samples that clear this fault
        self.last_stamp_s: float | None = None    # of the last sample stepped
        self.dropout_from_s: float | None = None  # the last sample's stamp before a dropout
        self.faults = 0
        self.fault_time_s: float | None = None
        self.last_fault = ''
        self.law_fault = ''               # the first failure of the law itself (the guard's)
        self.last_reference = (0.0, 0.0, 0.0)     # the reference of the last step

    @property
    def reference_problem(self) -> str:
        return self.tracker.problem

    @property
    def has_reference(self) -> bool:
        return self.tracker.reference is not None

    def reconfigure(self, cfg: ChannelConfig) -> None:
        """New gains and supervisor limits while running; state and arming are kept."""
        self.cfg = cfg
        retune = getattr(self.law, 'retune', None)
        if retune is not None:
            retune(type(self.law).parameters(LawContext(self.kind, cfg, self.period_s,
                                                        self.delay_samples,
                                                        self.literal_gains)))
        self.tracker.reconfigure(cfg.supervisor)
        self.supervisor.limits = cfg.supervisor

    # ---- inputs ------------------------------------------------------------------------------
    def set_reference(self, sample: ReferenceSample) -> GuardResult:
        return self.tracker.set(sample)

    def arm(self) -> tuple[bool, str]:
        if self.arm_blocked:
            return False, self.arm_blocked
        if self.state == FAULT:
            return False, f'in fault ({self.reason}); wait for a consistent stream'
        if not self.has_reference:
            return False, 'no valid reference yet'
        if self.state != ARMED:
            self.law.reset()
            self.state = ARMED
            self.reason = 'armed'
        return True, 'armed'

    def disarm(self, reason: str = 'disarmed on request') -> None:
        if self.state == ARMED:
            self.state = DISARMED
        self.reason = reason
        self.auto_arm = False            # a disarm holds until an explicit arm

    def fault(self, reason: str, t: float) -> None:
        """Enter the safe state (zero torque) now; only an explicit arm drives again."""
        if self.state != FAULT:
            self.faults += 1
            self.fault_time_s = t
            self.last_fault = f'{reason} (t = {t:.3f} s)'
        self.state = FAULT
        self.reason = reason
        self.consistent_samples = 0
        self.resume_when_consistent = False
        self.resume_after = self.rearm_samples
        self.dropout_from_s = None
        self.auto_arm = False

    def dropout(self, reason: str, t: float) -> None:
        """The samples stopped coming: the safe state now, as for a fault, but a channel that
        was driving resumes by itself once the stream is back and consistent for
        ``rearm_samples`` samples -- as a drive resets a communication fault. Silence is no
        evidence against the sensors; bad data (:meth:`fault`) is."""
        was_armed = self.state == ARMED or (self.state == FAULT and self.resume_when_consistent)
        lost_from_s = self.dropout_from_s if self.resume_when_consistent else self.last_stamp_s
        self.fault(reason, t)
        self.resume_when_consistent = was_armed
        self.dropout_from_s = lost_from_s

    # ---- one sample ----------------------------------------------------------------------------
    def step(self, y: SensorSample) -> ControlOutput:
        """The torque for sample ``y`` (zero unless armed) and the controller's internals."""
        problem = self.supervisor.check(y)
        if problem:
            self.fault(problem, y.stamp_s)
        elif self.state == FAULT:
            if self.consistent_samples == 0 and self.resume_when_consistent and \
                    self.dropout_from_s is not None:
                # the stream is back: confirm it over as many samples as it lost
                lost = round((y.stamp_s - self.dropout_from_s) / self.period_s) - 1
                self.resume_after = min(self.rearm_samples, max(MIN_RESUME_SAMPLES, lost))
            self.consistent_samples += 1
            if self.consistent_samples >= self.resume_after:
                if self.resume_when_consistent and not self.arm_blocked:
                    self.law.resync()
                    self.state = ARMED
                    self.reason = 'resumed after a sensor dropout: consistent stream'
                else:
                    self.state = DISARMED
                    self.reason = 'fault cleared: consistent stream; re-arm to drive'
        if self.state == DISARMED and self.auto_arm and self.has_reference and \
                not self.arm_blocked:
            self.arm()
        self.last_stamp_s = y.stamp_s
        self.last_reference = ref = self.tracker.at(y.stamp_s)
        if self.state != ARMED:
            return ControlOutput(0.0, _NAN_INTERNALS)
        # the fault guard: whatever the law does, a bad answer is zero torque and a FAULT that
        # names the law and the sample (the drive's rules still hold after this)
        try:
            out = self.law.update(y, ref)
            u = out.torque_nm
            bad = '' if len(out.internals) == len(INTERNAL_NAMES) else \
                f'returned {len(out.internals)} internals, not {len(INTERNAL_NAMES)}'
        except Exception as exc:  # noqa: BLE001 - any error of the law is the channel's fault
            bad = f'raised {type(exc).__name__}: {" ".join(str(exc).split())}'
            u, out = 0.0, ControlOutput(0.0, _NAN_INTERNALS)
        if bad or not math.isfinite(u):
            why = (f'controller {self.kind!r} {bad or f"computed a non-finite torque ({u!r})"}'
                   f' at the sample stamped {y.stamp_s:.6f} s (motor {y.motor_angle_rad!r} '
                   f'rad, nozzle {y.nozzle_angle_rad!r} rad)')
            self.law_fault = self.law_fault or why
            self.fault(why, y.stamp_s)
            return ControlOutput(0.0, out.internals if not bad else _NAN_INTERNALS)
        lim = self.torque_limit_nm        # never past the drive's limit, whatever the law says
        if u > lim or u < -lim:
            out = ControlOutput(lim if u > lim else -lim, out.internals)
        return out

    @property
    def adaptive_parameters(self) -> list[float]:
        return self.law.adaptive_parameters
