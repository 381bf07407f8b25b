"""Does a drive keep the contract? The test plan and its verdicts, ROS-free.

``tvc conformance`` (tvc_bringup.conformance) talks to whatever answers on the contract's topics
-- the plant node, the CANopen driver, a user's own driver -- as a controller would: it answers
every sensor sample with a command stamped with that sample's stamp and signed with a session
token of its own. It follows :class:`Plan` (what to command at each sample), records every
sample, and this module judges the record (:func:`evaluate`):

===========================  =============================================================
topics                       the sensor and commander topics exist with the contract's types,
                             reliability and durability; the drive takes the commands reliably
joint names, identity        {ch}_motor_joint, {ch}_nozzle_joint; a session token in frame_id
sample rate, jitter          stamps on the period grid, the rate within 1 %; arrival jitter
stamps                       strictly increasing, both sensors of a sample share a stamp, no
                             stamp in the future, none older than the controller accepts
commander                    /tvc/drive/commander names the checker once it commands
units and signs              a torque doublet (pitch +, yaw -) moves each motor and nozzle the
                             right way by the amount the model predicts, within a factor 2;
                             torque actual follows the command
saturation                   a command of twice the limit produces the limit, not more
non-finite                   NaN commands: the torque actual stays finite and bounded
foreign commands             another session's commands (and unsigned ones) move nothing
watchdog                     commands stop: torque actual is zero within the timeout
===========================  =============================================================

The expected motion comes from :class:`tvc_core.model.ChannelPlant` with the user's actuator
parameters, the torque applied one sample after the command (the contract's one sample of
computation delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .interface import (DRIVE_COMMANDER_TOPIC, motor_joint, MOTOR_STATES_TOPIC, nozzle_joint,
                        NOZZLE_STATES_TOPIC, topic, TORQUE_COMMAND_TOPIC)
from .params import ActuatorParams, CHANNEL_NAMES, InputParams
from .timing import summary

__all__ = ['Plan', 'Phase', 'Record', 'Check', 'evaluate', 'format_table', 'expected_motion',
           'CONTRACT_TOPICS']

# the topics a drive publishes (name, publisher side) and subscribes
CONTRACT_TOPICS = (MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, DRIVE_COMMANDER_TOPIC)
_EFFORT_TOL_NM = 0.005      # torque actual "zero" (a drive's quantisation and offset)


@dataclass(frozen=True)
class Phase:
    """``samples`` samples commanding ``torques_nm`` (None: send nothing), and from another
    session ``intruder_nm`` (None: nothing)."""

    name: str
    samples: int
    torques_nm: tuple | None
    intruder_nm: tuple | None = None


@dataclass(frozen=True)
class Plan:
    """What the checker commands, sample by sample.

    Parameters
    ----------
    rate_hz : float
        The drive's sample rate.
    torque_limit_nm : float
        The drive's torque limit.
    command_timeout_s : float
        The drive's watchdog.
    pulse_nm, pulse_s : float
        The units-and-signs doublet: this torque for this long, then its opposite as long.
    """

    rate_hz: float = 1000.0
    torque_limit_nm: float = 1.5
    command_timeout_s: float = 0.05
    pulse_nm: float = 0.1
    pulse_s: float = 0.05

    def n(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.rate_hz)))

    def phases(self) -> list[Phase]:
        zero = (0.0, 0.0)
        u, sat, small = self.pulse_nm, 2.0 * self.torque_limit_nm, self.pulse_nm / 2.0
        return [
            Phase('listen', self.n(1.0), None),
            Phase('bind', self.n(0.6), zero),
            Phase('pulse+', self.n(self.pulse_s), (u, -u)),
            Phase('pulse-', self.n(self.pulse_s), (-u, u)),
            Phase('settle', self.n(0.5), zero),
            Phase('saturate+', self.n(0.01), (sat, -sat)),
            Phase('saturate-', self.n(0.01), (-sat, sat)),
            Phase('settle', self.n(0.4), zero),
            Phase('steady+', self.n(0.02), (small, small)),
            Phase('nonfinite', self.n(0.02), (math.nan, math.inf)),
            Phase('steady+', self.n(0.02), (small, small)),
            Phase('steady-', self.n(0.04), (-small, -small)),
            Phase('settle', self.n(0.4), zero),
            Phase('foreign', self.n(0.3), zero, (u, u)),
            Phase('settle', self.n(0.2), zero),
            Phase('watchdog-run', self.n(0.02), (small, -small)),
            Phase('watchdog', self.n(max(0.3, 4.0 * self.command_timeout_s)), None),
        ]


@dataclass
class Record:
    """What the checker saw: one row per motor sample (and the nozzle samples apart)."""

    motor_stamps: list = field(default_factory=list)
    motor_arrivals_ns: list = field(default_factory=list)   # wall clock at arrival
    motor_names: list = field(default_factory=list)
    motor_frames: list = field(default_factory=list)
    motor_positions: list = field(default_factory=list)
    motor_efforts: list = field(default_factory=list)
    phase_index: list = field(default_factory=list)          # phase of each motor sample
    nozzle_stamps: list = field(default_factory=list)
    nozzle_names: list = field(default_factory=list)
    nozzle_frames: list = field(default_factory=list)
    nozzle_positions: dict = field(default_factory=dict)     # stamp -> positions
    commander: list = field(default_factory=list)            # (wall ns, token)
    publishers: dict = field(default_factory=dict)           # topic -> [(type, rel, dur)]
    subscribers: dict = field(default_factory=dict)
    token: str = ''
    last_command_ns: int = 0                                 # wall clock of the last command


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool | None        # None: could not be measured
    measured: str
    expected: str

    def __post_init__(self) -> None:
        if self.passed is not None:            # numpy's bools are not ``True``/``False``
            object.__setattr__(self, 'passed', bool(self.passed))


def expected_motion(actuator: ActuatorParams, period_s: float, torques_nm) -> np.ndarray:
    """Motor and nozzle angle after each sample of a torque sequence applied from rest, one
    sample late: (n, 2) [rad]."""
    from .model import ChannelPlant
    plant = ChannelPlant(actuator, period_s, substeps=4)    # a factor-2 test: coarse is fine
    out = []
    applied = [0.0] + list(torques_nm)[:-1]
    for u in applied:
        out.append((plant.x[0], plant.x[2]))
        plant.step(u)
    return np.asarray(out)


def evaluate(rec: Record, plan: Plan, actuator: ActuatorParams,
             inputs: InputParams = InputParams()) -> list[Check]:
    """The verdicts on one record."""
    checks: list[Check] = []
    checks += _topics(rec)
    if len(rec.motor_stamps) < 10:
        checks.append(Check('samples', False, f'{len(rec.motor_stamps)} motor samples',
                            'a stream at the sample rate'))
        return checks
    checks += _stream(rec, plan, inputs)
    checks += _motion(rec, plan, actuator)
    return checks


def _topics(rec: Record) -> list[Check]:
    out = []
    for name in CONTRACT_TOPICS:
        spec = topic(name)
        found = rec.publishers.get(name, [])
        want = (spec.type, spec.qos.reliability, spec.qos.durability)
        ok = bool(found) and all(f == want for f in found)
        shown = '; '.join(f'{t} {r} {d}' for t, r, d in found) or 'no publisher'
        out.append(Check(f'topic {name}', ok, shown, ' '.join(want)))
    subs = rec.subscribers.get(TORQUE_COMMAND_TOPIC, [])
    spec = topic(TORQUE_COMMAND_TOPIC)
    ok = bool(subs) and all(t == spec.type and r == 'reliable' for t, r, _ in subs)
    out.append(Check(f'subscribes {TORQUE_COMMAND_TOPIC}', ok,
                     '; '.join(f'{t} {r} {d}' for t, r, d in subs) or 'no subscriber',
                     f'{spec.type} reliable'))
    motors = {motor_joint(c) for c in CHANNEL_NAMES}
    nozzles = {nozzle_joint(c) for c in CHANNEL_NAMES}
    got_m = set().union(*map(set, rec.motor_names)) if rec.motor_names else set()
    got_n = set().union(*map(set, rec.nozzle_names)) if rec.nozzle_names else set()
    out.append(Check('joint names', bool(rec.motor_names) and motors <= got_m and
                     nozzles <= got_n, ', '.join(sorted(got_m | got_n)) or 'none',
                     ', '.join(sorted(motors | nozzles))))
    from .authority import is_token
    frames = set(rec.motor_frames) | set(rec.nozzle_frames)
    out.append(Check('session token in frame_id', len(frames) == 1 and
                     all(is_token(f) for f in frames), ', '.join(sorted(frames))[:80] or 'none',
                     'one <node>#<16 hex> on both sensor topics'))
    return out


def _stream(rec: Record, plan: Plan, inputs: InputParams) -> list[Check]:
    out = []
    stamps = np.asarray(rec.motor_stamps, dtype=np.int64)
    arrivals = np.asarray(rec.motor_arrivals_ns, dtype=np.int64)
    period_ns = int(round(1e9 / plan.rate_hz))
    steps = np.diff(stamps)
    # a best-effort sample the checker missed is a gap of whole periods, not a slower drive:
    # the drive's period is its most common step, the share of samples received is apart
    positive = steps[steps > 0]
    period_seen = float(np.median(positive)) if len(positive) else math.nan
    rate = 1e9 / period_seen if period_seen > 0 else 0.0
    on_grid = float(np.mean((stamps - stamps[0]) % period_ns == 0))
    received = len(stamps) / (1 + (stamps[-1] - stamps[0]) / period_ns)
    out.append(Check('sample rate', abs(rate - plan.rate_hz) <= 0.01 * plan.rate_hz
                     and on_grid >= 0.99, f'{rate:.2f} Hz; {100 * on_grid:.2f} % of stamps on '
                     f'the period grid; {100 * received:.1f} % of the samples received',
                     f'{plan.rate_hz:g} Hz +-1 %, stamps on the grid'))
    consecutive = steps == period_ns
    jitter = summary(np.abs(np.diff(arrivals)[consecutive] * 1e-9 - 1.0 / plan.rate_hz))
    out.append(Check('arrival jitter', jitter['p99'] is not None and
                     jitter['p99'] < 1e6 / plan.rate_hz,
                     f'p50 {jitter["p50"]:.0f} us, p99 {jitter["p99"]:.0f} us, max '
                     f'{jitter["max"]:.0f} us', f'p99 < one period ({1e6 / plan.rate_hz:.0f} us)'))
    monotonic = bool(np.all(steps > 0))
    nozzle = np.asarray(rec.nozzle_stamps, dtype=np.int64)
    noz_grid = float(np.mean((nozzle - stamps[0]) % period_ns == 0)) if len(nozzle) else 0.0
    both = set(rec.nozzle_stamps) & set(rec.motor_stamps)
    out.append(Check('stamps increase, sensors paired', monotonic and noz_grid >= 0.99 and
                     len(both) >= 0.5 * len(stamps),
                     f'{int(np.sum(steps <= 0))} not increasing; {100 * noz_grid:.2f} % of '
                     f'nozzle stamps on the motor grid, {len(both)} stamps on both',
                     'all increasing; one stamp for both sensors of a sample'))
    lag = (arrivals - stamps) * 1e-9
    ahead = int(np.sum(lag < 0))
    lag_s = summary(lag, 1e3)
    out.append(Check('stamps on the clock', ahead == 0 and lag_s['p99'] < inputs.max_sample_age_s
                     * 1e3, f'{ahead} from the future; arrival - stamp p50 '
                     f'{lag_s["p50"]:.2f} ms, p99 {lag_s["p99"]:.2f} ms',
                     f'none ahead; p99 < {inputs.max_sample_age_s * 1e3:g} ms (the '
                     'controller refuses older)'))
    mine = [t for _, t in rec.commander]
    out.append(Check('commander names the checker', bool(mine) and mine[-1] == rec.token or
                     rec.token in mine, (mine[-1] if mine else 'nothing published')[:60],
                     rec.token[:60]))
    return out


def _motion(rec: Record, plan: Plan, actuator: ActuatorParams) -> list[Check]:
    out = []
    phases = plan.phases()
    names = [phases[k].name for k in rec.phase_index]
    pos = np.asarray(rec.motor_positions, dtype=float)           # (n, channels)
    eff = np.asarray([e if len(e) else [math.nan] * len(CHANNEL_NAMES)
                      for e in rec.motor_efforts], dtype=float)
    noz = np.asarray([rec.nozzle_positions.get(s, [math.nan] * len(CHANNEL_NAMES))
                      for s in rec.motor_stamps], dtype=float)
    has_effort = bool(np.isfinite(eff).any())
    period = 1.0 / plan.rate_hz

    def idx(*wanted):
        return np.asarray([i for i, n in enumerate(names) if n in wanted], dtype=int)

    # units and signs: the doublet from rest
    pulse = idx('pulse+', 'pulse-')
    settle_after = [i for i in range(pulse[-1] + 1, len(names)) if names[i] == 'settle'] \
        if len(pulse) else []
    window = np.concatenate([pulse, settle_after[:plan.n(0.1)]]).astype(int) \
        if len(pulse) else pulse
    if len(window) < 4:
        out.append(Check('units and signs', False, 'the doublet was not recorded', ''))
    else:
        start = window[0]
        cmds = [phases[rec.phase_index[i]].torques_nm for i in window]
        for c, ch in enumerate(CHANNEL_NAMES):
            model = expected_motion(actuator, period, [t[c] for t in cmds])
            want = model[:, 0] - model[0, 0], model[:, 1] - model[0, 1]
            got = pos[window, c] - pos[start, c], noz[window, c] - noz[start, c]
            parts, ok = [], True
            for what, w, g in (('motor', want[0], got[0]), ('nozzle', want[1], got[1])):
                peak_w = w[int(np.argmax(np.abs(w)))]
                g = np.where(np.isfinite(g), g, 0.0)     # a sample the checker missed
                peak_g = g[int(np.argmax(np.abs(g)))] if g.any() else math.nan
                ratio = peak_g / peak_w if peak_w else math.nan
                ok = ok and math.isfinite(ratio) and 0.5 <= ratio <= 2.0
                parts.append(f'{what} {math.degrees(peak_g):+.3g} deg (model '
                             f'{math.degrees(peak_w):+.3g})')
            u = phases[rec.phase_index[pulse[0]]].torques_nm[c]
            out.append(Check(f'units and signs {ch}', ok, '; '.join(parts),
                             f'{u:+g} N m for {plan.pulse_s:g} s, then {-u:+g}: same signs, '
                             'within a factor 2 of the model'))
        if has_effort:
            plus = idx('pulse+')[2:]      # after the one-sample delay
            u = np.asarray(phases[rec.phase_index[pulse[0]]].torques_nm)
            got = np.median(eff[plus], axis=0) if len(plus) else np.full(len(u), math.nan)
            ok = bool(np.all(np.abs(got - u) <= 0.02 * abs(u) + _EFFORT_TOL_NM))
            out.append(Check('torque actual follows', ok, ', '.join(
                f'{ch} {g:+.4g} N m' for ch, g in zip(CHANNEL_NAMES, got)),
                ', '.join(f'{ch} {v:+g} N m +-2 %' for ch, v in zip(CHANNEL_NAMES, u))))
    # saturation
    sat = idx('saturate+', 'saturate-')
    lim = plan.torque_limit_nm
    if has_effort and len(sat):
        seen = np.abs(eff[np.concatenate([sat, sat[-1] + np.arange(1, 3)])
                          .clip(0, len(eff) - 1)])
        peak = float(np.nanmax(seen))
        out.append(Check('saturation', 0.95 * lim <= peak <= 1.01 * lim + _EFFORT_TOL_NM,
                         f'torque actual up to {peak:.4g} N m for commands of {2 * lim:g}',
                         f'the limit, {lim:g} N m'))
    else:
        out.append(Check('saturation', None, 'no torque actual (effort) published', ''))
    # non-finite commands
    nf = idx('nonfinite')
    if len(nf):
        seen = eff[nf[0]:nf[-1] + 3].ravel()
        bounded = has_effort and bool(np.all(np.isfinite(seen))) and \
            float(np.max(np.abs(seen))) <= plan.pulse_nm / 2.0 + _EFFORT_TOL_NM
        moved = np.all(np.isfinite(pos[nf[0]:nf[-1] + 3]))
        out.append(Check('non-finite commands refused', bounded and bool(moved) if has_effort
                         else None, f'torque actual {np.nanmin(seen):+.3g}..'
                         f'{np.nanmax(seen):+.3g} N m' if has_effort else 'no effort published',
                         f'finite, |u| <= {plan.pulse_nm / 2:g} N m (the steady command)'))
    # foreign commands
    fo = idx('foreign')
    if len(fo):
        u = plan.pulse_nm
        model = expected_motion(actuator, period, [u] * len(fo))
        moved = float(np.max(np.abs(pos[fo] - pos[fo[0]])))
        free = float(np.max(np.abs(model[:, 0] - model[0, 0])))
        peak = float(np.nanmax(np.abs(eff[fo]))) if has_effort else math.nan
        ok = moved < 0.05 * free and (not has_effort or peak <= _EFFORT_TOL_NM)
        mine = [t for w, t in rec.commander]
        ok = ok and (not mine or mine[-1] == rec.token)
        out.append(Check('foreign commands refused', ok, f'motor moved {moved:.3g} rad (obeyed, '
                         f'{free:.3g}); torque actual {peak:.3g} N m',
                         'no motion, zero torque: another session\'s commands are not applied'))
    # watchdog
    wd = idx('watchdog')
    if len(wd) and has_effort and rec.last_command_ns:
        arr = np.asarray(rec.motor_arrivals_ns)[wd]
        stamps = np.asarray(rec.motor_stamps)[wd]
        zero = np.all(np.abs(eff[wd]) <= _EFFORT_TOL_NM, axis=1)
        first = int(np.argmax(zero)) if zero.any() else -1
        limit = plan.command_timeout_s + 3.0 * period
        if first < 0:
            out.append(Check('watchdog', False, 'torque actual never zero after the last '
                             'command', f'zero within {limit * 1e3:.0f} ms'))
        else:
            # torque actual is that of the interval before its sample: the torque went off
            # a period before the first sample that shows zero
            off_ns = stamps[first] - int(round(period * 1e9)) - rec.last_command_ns
            seen_ns = arr[first] - rec.last_command_ns
            stays = bool(np.all(zero[first:]))
            out.append(Check('watchdog', off_ns * 1e-9 <= limit and stays,
                             f'torque off {off_ns * 1e-6:.1f} ms after the last command (seen '
                             f'{seen_ns * 1e-6:.1f} ms after)'
                             + ('' if stays else ', then on again'),
                             f'<= timeout {plan.command_timeout_s * 1e3:g} ms + 3 periods (or '
                             'sooner: a stale-command rule)'))
    else:
        out.append(Check('watchdog', None, 'no torque actual (effort) published', ''))
    return out


def format_table(checks: list[Check]) -> str:
    """The pass/fail table."""
    rows = [('check', 'result', 'measured', 'expected')]
    for c in checks:
        rows.append((c.name, {True: 'pass', False: 'FAIL', None: 'n/a'}[c.passed],
                     c.measured, c.expected))
    widths = [min(max(len(r[i]) for r in rows), 60) for i in range(3)]
    lines = []
    for r in rows:
        lines.append('  '.join(r[i].ljust(widths[i]) for i in range(3)) + '  ' + r[3])
    lines.insert(1, '  '.join('-' * w for w in widths) + '  ' + '-' * 8)
    return '\n'.join(lines)
