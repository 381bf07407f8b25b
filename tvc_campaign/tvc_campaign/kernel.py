"""The closed loop of :mod:`tvc_core.sim`, compiled with numba: the second form of the loop.

:func:`simulate_compiled` is ``simulate()`` with each channel stepped here instead of in
Python (:func:`run_channels_compiled` is the ``stepper`` it passes). The set-up
is the scalar one -- the very :class:`~tvc_core.sim.SimulatedChannel`,
:class:`~tvc_core.supervision.SupervisedController` and :class:`~tvc_core.reference.Profile`
objects ``simulate()`` builds -- and each of those classes hands this module its constants
through its ``kernel_constants()`` (the plant's also its matrix exponentials,
``transition_matrices()``; the sensors their noise stream, ``upcoming_noise()``; the tracker the
references it produces), so only the stepping is written twice. It
mirrors, line by line and in the same order of floating-point operations, ``ChannelPlant.step``
(exact steps, halving around a change of region, the hard stop), ``ChannelSensors.sample``,
``SimulatedChannel.advance`` (delay line, disturbance), ``SensorSupervisor.check``,
``MotorObserver``, ``FuzzyFriction`` and the ``SlidingModeController`` and ``PidController``
laws; numba compiles without fast-math (no reassociation, no fused multiply-add), so the
trajectories are the scalar ones to the bit. ``tests/test_kernel.py`` asserts it on the three
scenarios and on dispersed plants.

What it does not implement, it hands back: a channel runs the scalar loop instead when

* its parameters set anything the kernel does not know (:func:`unsupported`: a parameter or a
  section of ``ChannelConfig`` that :data:`KERNEL_FIELDS` does not list -- one added after this
  kernel, a new plant effect -- at a value other than its default), or its plant, sensors or law
  are not exactly the classes mirrored here (``smc-literal``, a subclass);
* something happens the kernel does not follow: a sensor fault (the supervisor's safe
  state), a non-finite torque or state (divergence). The kernel stops at once and the
  channel is run again, from the start, by the scalar loop.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
import typing

import numba
import numpy as np

from tvc_core import fpmath
from tvc_core.controllers import (INTERNAL_NAMES, ObserverConstants, PidConstants,
                                  PidController, SlidingModeController, SmcConstants)
from tvc_core.fuzzy import FuzzyConstants
from tvc_core.model import ChannelPlant, PlantStepConstants
from tvc_core.params import ChannelConfig
from tvc_core.reference import ReferenceTracker
from tvc_core.sensors import ChannelSensors
from tvc_core.sim import (ChannelStepConstants, HISTORY_COLUMNS, period_ns, SimResult, simulate,
                          SimulatedChannel)
from tvc_core.supervision import DISARMED, SensorSupervisor, SupervisorConstants

__all__ = ['KERNEL_LAWS', 'KERNEL_FIELDS', 'run_channels_compiled', 'simulate_compiled',
           'unsupported', 'warm_up']

# The laws the kernel mirrors (by name); a channel of any other law runs the scalar loop.
KERNEL_LAWS = ('smc', 'smc-sign', 'pid')

# The parameters whose effect the kernel implements, section by section of ChannelConfig: what
# params.py had when the kernel was written. A parameter not listed here (added since), or a
# section not listed at all, must keep its default for a channel to run compiled. The
# reference's parameters act through the scalar tracker, whose references the kernel takes.
KERNEL_FIELDS = {
    'actuator': ('motor_inertia_kg_m2', 'motor_damping_nm_s_per_rad', 'gear_ratio',
                 'transmission_efficiency', 'screw_lead_m', 'moment_arm_m',
                 'shaft_stiffness_n_per_m', 'nozzle_inertia_kg_m2', 'nozzle_damping_nm_s_per_rad',
                 'nozzle_stiffness_nm_per_rad', 'deadzone_upper_nm', 'deadzone_lower_nm',
                 'torque_constant_nm_per_a', 'max_current_a', 'nozzle_limit_rad'),
    'disturbance': ('amplitude_nm', 'frequency_hz', 'phase_rad', 'start_s', 'end_s'),
    'sensors': ('model', 'encoder_lines', 'encoder_decoding', 'transducer_bits',
                'transducer_range_rad', 'transducer_noise_rad', 'rate_hz',
                'transducer_offset_rad', 'transducer_scale_error', 'encoder_offset_rad',
                'extra_delay_samples'),
    'smc': ('k', 'k_prime', 'eta', 'lambda1', 'lambda3', 'adaptation_band_m_per_s',
            'adaptation_deadzone_m_per_s', 'adaptation_leak_per_s', 'fuzzy_sets',
            'fuzzy_angle_range_rad', 'fuzzy_rate_range_rad_s', 'friction_bound_nm',
            'gamma1_bound_nm', 'observer_bandwidth_rad_s', 'deflection_filter_hz', 'switching',
            'switching_gain_nm'),
    'pid': ('kp_nm_per_rad', 'ki_nm_per_rad_s', 'kd_nm_s_per_rad', 'setpoint_weight',
            'integral_limit_nm', 'integral_band_rad'),
    'reference': ('profile', 'amplitude_rad', 'offset_rad', 'start_s', 'period_s', 'chirp_f0_hz',
                  'chirp_f1_hz', 'chirp_duration_s', 'rate_limit_rad_s', 'accel_limit_rad_s2',
                  'limit_margin_rad'),
    'supervisor': ('sensor_timeout_periods', 'reference_timeout_s', 'max_reference_rate_rad_s',
                   'max_reference_accel_rad_s2', 'max_motor_rate_rad_s', 'max_disagreement_rad',
                   'frozen_samples'),
    'effects': (),      # the real EMA's effects: the scalar EffectsPlant integrates them
    'laws': ('values',),  # plug-in laws' sections: the laws of KERNEL_LAWS never read them
}

_LAW_SMC, _LAW_PID = 0, 1
# why the kernel stopped (it then hands the channel to the scalar loop)
_RAN, _FAULT, _NOT_FINITE = 0, 1, 2


def _joined(name: str, *parts: type, leading: tuple = ()) -> type:
    """The type of one argument of the kernel: a named tuple of the fields ``leading`` and those
    of the constants ``parts`` (the NamedTuple types the mirrored classes hand over), each name
    once."""
    names = dict.fromkeys([*leading, *(f for part in parts for f in part._fields)])
    return collections.namedtuple(name, list(names), module=__name__)


# the plant with its channel (SimulatedChannel: timing, delay line, disturbance)
_PLANT_PARTS = (PlantStepConstants, ChannelStepConstants)
_Plant = _joined('_Plant', *_PLANT_PARTS)
# the law (SlidingModeController or PidController, the other one's fields at zero) with its
# observer and fuzzy system, and the supervisor
_LAW_PARTS = (ObserverConstants, SmcConstants, FuzzyConstants, PidConstants,
              SupervisorConstants)
_Law = _joined('_Law', *_LAW_PARTS, leading=('kind',))
_FIELD_TYPE = {name: tp for part in _PLANT_PARTS + _LAW_PARTS
               for name, tp in typing.get_type_hints(part).items()}
# a history row and the internals, by name: the kernel writes each quantity where the scalar
# loop's names put it (an argument, not a global, which numba would freeze into its cache)
_Row = collections.namedtuple('_Row', HISTORY_COLUMNS, module=__name__)
_Internals = collections.namedtuple('_Internals', INTERNAL_NAMES, module=__name__)
_ROW = _Row(*range(len(HISTORY_COLUMNS)))
_INTERNALS = _Internals(*range(len(INTERNAL_NAMES)))


def _filled(cls: type, *constants, **extra):
    """``cls`` from the constants the classes handed over, each value of its field's type (one
    signature for numba to compile); a name several of them hand over (the law's and its
    observer's N) must have one value, else None; a field none of them has (the other law's)
    is zero."""
    values = dict(extra)
    for c in constants:
        for name, value in c._asdict().items():
            value = _FIELD_TYPE[name](value)
            if values.setdefault(name, value) != value:
                return None
    return cls(**{name: values[name] if name in values else _FIELD_TYPE[name]()
                  for name in cls._fields})


def unsupported(cfg: ChannelConfig) -> list[str]:
    """The parameters of ``cfg`` the kernel does not implement that are not at their default
    (the channel then runs the scalar loop); [] if it can run compiled. Every section of
    ``cfg`` is looked at: one :data:`KERNEL_FIELDS` does not name is implemented in none of its
    parameters."""
    out = []
    for section in dataclasses.fields(cfg):
        value = getattr(cfg, section.name)
        known = KERNEL_FIELDS.get(section.name, ())
        default = type(value)()
        for f in dataclasses.fields(value):
            if f.name not in known and getattr(value, f.name) != getattr(default, f.name):
                out.append(f'{section.name}.{f.name}')
    return out


def _mirrored(loop, ctrl) -> bool:
    """Whether the channel's objects are exactly the classes this kernel mirrors."""
    return (type(loop) is SimulatedChannel and type(loop.plant) is ChannelPlant
            and type(loop.sensors) is ChannelSensors and ctrl.kind in KERNEL_LAWS
            and type(ctrl.law) in (SlidingModeController, PidController)
            and type(ctrl.supervisor) is SensorSupervisor and type(ctrl.tracker) is
            ReferenceTracker and ctrl.state == DISARMED and ctrl.auto_arm
            and not ctrl.arm_blocked
            # a channel as set up: nothing stepped, queued or resting on a stop yet
            and loop.sample_index == 0 and loop.last_sample is None and not any(loop.pending)
            and loop.plant.at_stop == 0)


def _disturbance_in_range(dist, duration_s: float) -> bool:
    """Whether the disturbance's phase stays where the kernel's sine (fpmath.sin_medium)
    reduces it, over a run of ``duration_s``; beyond, the channel runs the scalar loop."""
    if dist.amplitude_nm == 0.0:
        return True
    t_end = min(dist.end_s, duration_s)
    return abs(2.0 * math.pi * dist.frequency_hz * t_end) + abs(dist.phase_rad) \
        < 0.5 * fpmath.MEDIUM_RAD


def _pack(loop, ctrl, n: int):
    """The kernel's arguments for one channel, from the constants its classes hand over; None
    if they disagree on one the kernel holds once."""
    plant, sensors, law = loop.plant, loop.sensors, ctrl.law
    phi, gam = plant.transition_matrices()
    p = _filled(_Plant, plant.kernel_constants(), loop.kernel_constants())
    s = sensors.kernel_constants()
    samples = 0 if s.ideal else (n + loop.sensor_every - 1) // loop.sensor_every
    noise = sensors.upcoming_noise(samples)
    smc = isinstance(law, SlidingModeController)
    parts = [law.observer.kernel_constants(), law.kernel_constants(),
             ctrl.supervisor.kernel_constants()]
    if smc:
        parts.append(law.fuzzy.kernel_constants())
    lw = _filled(_Law, *parts, kind=_LAW_SMC if smc else _LAW_PID)
    steps = np.array(law.fuzzy.steps if smc else [1.0], dtype=np.float64)
    if p is None or lw is None:
        return None
    return phi, gam, p, s, noise, lw, steps


_REFERENCES: dict = {}


def _references(ctrl, profile, n: int, step_ns: int, ap_every: int, sensor_every: int,
                sample_ns: int) -> np.ndarray | None:
    """The reference the controller follows at each sample, (n, 3): a copy of the channel's
    tracker fed its profile at the autopilot's rate and asked at each sensor sample's stamp,
    as the loop does; None if it has no reference at the first sample (the controller would
    not arm). It depends only on the controller's parameters (which also make the profile)
    and the timing, so it is kept for the next run of a campaign."""
    key = (ctrl.cfg, n, step_ns, ap_every, sensor_every, sample_ns)
    if key in _REFERENCES:
        return _REFERENCES[key]
    tracker, profile = copy.deepcopy(ctrl.tracker), copy.copy(profile)
    out = np.empty((n, 3))
    stamp = 0.0
    for k in range(n):
        if k % ap_every == 0:
            tracker.set(profile(k * step_ns * 1e-9))
        if k % sensor_every == 0:         # SimulatedChannel.measure holds between samples
            stamp = k * sample_ns * 1e-9
        if k == 0 and tracker.reference is None:
            out = None
            break
        out[k] = tracker.at(stamp)
    if len(_REFERENCES) >= 16:
        _REFERENCES.clear()
    _REFERENCES[key] = out
    return out


def simulate_compiled(configs: dict, **kwargs) -> SimResult:
    """:func:`tvc_core.sim.simulate` (the same arguments, but ``jobs``) on the compiled loop:
    the same result, to the bit; ``meta['engine']`` says which channels ran compiled."""
    kwargs.pop('jobs', None)
    return simulate(configs, stepper=run_channels_compiled, **kwargs)


def run_channels_compiled(setups: list, n: int, T: float, ap_every: int,
                          record_adaptive: bool) -> tuple[list[dict], dict[str, str]]:
    """Step the channels of ``setups`` (as :func:`tvc_core.sim.simulate` builds them) with the
    kernel; the results, as ``sim._run_channels`` gives them, of those it ran, and the engine
    of every channel ('compiled', or 'scalar' for the caller to run)."""
    results, engines = [], {}
    for name, loop, ctrl, profile in setups:
        engines[name] = 'scalar'
        if not _mirrored(loop, ctrl) or unsupported(loop.cfg) or unsupported(ctrl.cfg) \
                or not _disturbance_in_range(loop.cfg.disturbance, n * T):
            continue
        refs = _references(ctrl, profile, n, period_ns(T), ap_every, loop.sensor_every,
                           loop.period_ns)
        if refs is None:
            continue
        packed = _pack(loop, ctrl, n)
        if packed is None:
            continue
        phi, gam, p, s, noise, lw, steps = packed
        n_rho = lw.sets * lw.sets if (record_adaptive and lw.kind == _LAW_SMC) else 0
        # NaN where the kernel would leave a quantity unwritten: never the scalar loop's value
        rows = np.full((n, len(HISTORY_COLUMNS)), np.nan)
        internals = np.full((n, len(INTERNAL_NAMES)), np.nan)
        adaptive = np.empty((n, n_rho))
        status, stop_hits = _loop(n, period_ns(T), np.array(loop.plant.x, dtype=np.float64),
                                  phi, gam, p, s, noise, lw, steps, refs, rows, internals,
                                  adaptive, _ROW, _INTERNALS)
        if status != _RAN:
            continue
        engines[name] = 'compiled'
        results.append({'channels': {name: (rows, internals, adaptive if record_adaptive
                                            else np.zeros((0, 0)), stop_hits)},
                        'stopped_at': None, 'diverged': []})
    return results, engines


# ---- the kernel: each function mirrors the scalar method named in its docstring ------------

_jit = numba.njit(cache=True, nogil=True)
# the very functions the scalar loop calls, compiled: the same operations, the same bits
_exp = _jit(fpmath.exp)
_sin = _jit(fpmath.sin_medium)


@_jit
def _apply(phi, gam, level, region, x, u, w, out):
    """ChannelPlant._apply."""
    for i in range(4):
        out[i] = (phi[level, region, i, 0] * x[0] + phi[level, region, i, 1] * x[1]
                  + phi[level, region, i, 2] * x[2] + phi[level, region, i, 3] * x[3]
                  + gam[level, region, i, 0] * u + gam[level, region, i, 1] * w
                  + gam[level, region, i, 2])


@_jit
def _zone_of(p, tl):
    """ChannelPlant._zone_of."""
    if tl >= p.upper:
        return 0
    if tl <= p.lower:
        return 2
    return 1


@_jit
def _zone(p, x):
    """ChannelPlant._zone."""
    if not p.has_deadzone:
        return 0 if p.upper == 0.0 else 1
    return _zone_of(p, p.tl_m * x[0] - p.tl_n * x[2])


@_jit
def _region(p, x, w, stop_state):
    """ChannelPlant._region; stop_state[0] is at_stop."""
    stop = 0
    if stop_state[0] != 0:
        tl = p.H * p.Kr * (p.Hm * x[0] - p.H * x[2])
        if tl >= p.upper:
            dtl = tl - p.upper
        elif tl <= p.lower:
            dtl = tl - p.lower
        else:
            dtl = 0.0
        net = dtl - p.Bn * x[2] - w
        if net * stop_state[0] > 0.0:
            stop = 1 if stop_state[0] > 0 else 2
        else:
            stop_state[0] = 0
    return 3 * stop + _zone(p, x)


@_jit
def _enforce_stop(p, x, stop_state):
    """ChannelPlant._enforce_stop, in place; stop_state = [at_stop, stop_hits]."""
    lim = p.limit_rad
    if stop_state[0] != 0:
        x[2] = stop_state[0] * lim
        x[3] = 0.0
        return
    if x[2] > lim or (x[2] >= lim and x[3] > 0.0):
        if stop_state[0] != 1:
            stop_state[1] += 1
        stop_state[0] = 1
        x[2] = lim
        x[3] = 0.0
        return
    if x[2] < -lim or (x[2] <= -lim and x[3] < 0.0):
        if stop_state[0] != -1:
            stop_state[1] += 1
        stop_state[0] = -1
        x[2] = -lim
        x[3] = 0.0


@_jit
def _integrate(p, phi, gam, x, u, w, stop_state, new, trial, stack):
    """ChannelPlant._integrate from level 0, with an explicit stack in place of the recursion
    (the pieces are taken in the same order), the state updated in place."""
    finest = p.finest
    lim = p.limit_rad
    top = 0
    stack[0] = 0
    while top >= 0:
        level = stack[top]
        top -= 1
        if level < finest and stop_state[0] == 0:
            region = _zone(p, x)
            _apply(phi, gam, level, region, x, u, w, new)
            if -lim <= new[2] <= lim and _zone(p, new) == region:
                _apply(phi, gam, level + 1, region, x, u, w, trial)   # _zone_after
                if _zone_of(p, p.tl_m * trial[0] - p.tl_n * trial[2]) == region:
                    x[:] = new
                    continue
            stack[top + 1] = level + 1          # both halves, the first on top
            stack[top + 2] = level + 1
            top += 2
        elif level < finest:
            for _ in range(1 << (finest - level)):
                _apply(phi, gam, finest, _region(p, x, w, stop_state), x, u, w, new)
                x[:] = new
                _enforce_stop(p, x, stop_state)
        else:
            _apply(phi, gam, level, _region(p, x, w, stop_state), x, u, w, new)
            x[:] = new
            _enforce_stop(p, x, stop_state)


@_jit
def _plant_step(p, phi, gam, x, torque, w, stop_state, new, trial, stack):
    """ChannelPlant.step; returns the applied (saturated) torque."""
    lim = p.torque_limit_nm
    if not math.isfinite(torque):
        torque = 0.0
    u = lim if torque > lim else (-lim if torque < -lim else torque)
    if not p.has_deadzone and stop_state[0] == 0:
        _apply(phi, gam, 0, _region(p, x, w, stop_state), x, u, w, new)
        if -p.limit_rad <= new[2] <= p.limit_rad:
            x[:] = new
            return u
    _integrate(p, phi, gam, x, u, w, stop_state, new, trial, stack)
    return u


@_jit
def _memberships(u, steps, out):
    """fuzzy.memberships, into ``out``."""
    M = steps.shape[0]
    if u != u:
        out[:] = u
        return
    j = int(u + 0.5)
    d = u - j
    peak = _exp(-4.0 * fpmath.LN2 * d * d)
    up = _exp(8.0 * fpmath.LN2 * d)
    down = 1.0 / up
    out[j] = peak
    m = peak
    for k in range(1, M - j):
        m = m * up * steps[k]
        out[j + k] = m
    m = peak
    for k in range(1, j + 1):
        m = m * down * steps[k]
        out[j - k] = m


@_jit
def _fuzzy_evaluate(lw, steps, rho, m1, m2, prod, angle, rate):
    """FuzzyFriction.evaluate; returns (estimate, 1 / sum of the products)."""
    r1, r2 = lw.range1, lw.range2
    M = lw.sets
    v = r1 if angle > r1 else (-r1 if angle < -r1 else angle)
    _memberships((v + r1) * lw.inv_spacing1, steps, m1)
    v = r2 if rate > r2 else (-r2 if rate < -r2 else rate)
    _memberships((v + r2) * lw.inv_spacing2, steps, m2)
    s1 = 0.0
    s2 = 0.0
    for i in range(M):
        s1 += m1[i]
    for i in range(M):
        s2 += m2[i]
    inv = 1.0 / (s1 * s2)
    total = 0.0
    for i in range(M):
        for j in range(M):
            prod[i * M + j] = m1[i] * m2[j]
    for i in range(M * M):
        total += rho[i] * prod[i]
    return total * inv, inv


@_jit
def _fuzzy_adapt(lw, rho, prod, inv, rho_max, gain):
    """FuzzyFriction.adapt; returns the new bound on max |rho|."""
    g = gain * inv
    for i in range(lw.sets * lw.sets):
        rho[i] = rho[i] + g * prod[i]
    rho_max += abs(gain)
    if rho_max > lw.friction_bound_nm:
        hi = lw.friction_bound_nm
        biggest = 0.0
        for i in range(lw.sets * lw.sets):
            r = rho[i]
            rho[i] = hi if r > hi else (-hi if r < -hi else r)
            if abs(rho[i]) > biggest or i == 0:
                biggest = abs(rho[i])
        rho_max = biggest
    return rho_max


@_jit
def _observer_update(lw, obs, pending, head, measured, load):
    """MotorObserver.update; obs = [angle, rate, started]; pending[head] is the oldest
    command."""
    if obs[2] == 0.0:
        obs[0] = measured
        obs[1] = 0.0
        obs[2] = 1.0
        return
    T = lw.T
    applied = pending[head]
    acc = (applied - lw.Vm * obs[1] - lw.N * load) / lw.J_eq
    angle = obs[0] + T * (obs[1] + 0.5 * T * acc)
    rate = obs[1] + T * acc
    innovation = measured - angle
    obs[0] = angle + lw.angle_gain * innovation
    obs[1] = rate + lw.rate_gain * innovation


@_jit
def _sample(s, x, noise):
    """ChannelSensors.sample: the encoder's and the transducer's angles of the state ``x``
    (``noise``: the transducer's next unit normal draw); returns (motor, nozzle)."""
    x0, x2 = x[0], x[2]
    if s.has_errors:
        x0 = x[0] + s.encoder_offset_motor_rad
        x2 = s.transducer_gain * x[2] + s.transducer_offset_rad
    if s.ideal:
        return x0, x2
    y_motor = math.floor(x0 / s.count_rad) * s.count_rad
    v = x2 + s.noise_rad * noise
    code = math.floor((v + s.full_scale_rad) / s.lsb_rad + 0.5)
    code = 0.0 if code < 0 else (s.codes - 1.0 if code >= s.codes else code)
    return y_motor, code * s.lsb_rad - s.full_scale_rad


@_jit
def _loop(n, step_ns, x0, phi, gam, p, s, noise, lw, steps, refs, rows, internals, adaptive,
          col, ic):
    """sim._run_channels for one channel (SimulatedChannel.measure/advance, the
    SupervisedController with its SensorSupervisor, the law) from the plant state ``x0``; the
    histories in ``rows``, ``internals`` and ``adaptive``, their columns by name (``col``: of
    HISTORY_COLUMNS, ``ic``: of INTERNAL_NAMES). Returns (status, stop hits): _RAN, or why it
    stopped."""
    x = x0.copy()
    new = np.zeros(4)
    trial = np.zeros(4)
    stack = np.zeros(2 * p.finest + 4, dtype=np.int64)
    stop_state = np.zeros(2, dtype=np.int64)          # at_stop, stop_hits
    delay = p.delay
    plant_pending = np.zeros(max(delay, 1))
    plant_head = 0
    obs = np.zeros(3)
    obs_pending = np.zeros(lw.observer_delay)
    obs_head = 0
    M = lw.sets
    rho = np.zeros(M * M)
    m1 = np.zeros(M)
    m2 = np.zeros(M)
    prod = np.zeros(M * M)
    rho_max = 0.0
    inv_total = 0.0
    gamma1 = 0.0
    friction = 0.0
    integral = 0.0
    deflection = 0.0
    have_deflection = False
    # the sensor sample (held between samples of a slower sensor)
    y_stamp = 0.0
    y_motor = 0.0
    y_nozzle = 0.0
    noise_i = 0
    # SensorSupervisor
    sup_has_last = False
    last_stamp = 0.0
    last_motor = 0.0
    last_nozzle = 0.0
    sup_offset = 0.0
    identical = 0
    lim = lw.torque_limit_nm
    for k in range(n):
        t = k * step_ns * 1e-9
        # SimulatedChannel.measure: a new sample, or the last one held
        if k == 0 or k % p.sensor_every == 0:
            y_stamp = k * p.period_ns * 1e-9
            y_motor, y_nozzle = _sample(s, x, 0.0 if s.ideal else noise[noise_i])
            noise_i += 0 if s.ideal else 1
        x_row0, x_row1, x_row2, x_row3 = x[0], x[1], x[2], x[3]
        # SensorSupervisor.check
        if not (math.isfinite(y_motor) and math.isfinite(y_nozzle)):
            return _FAULT, stop_state[1]
        if sup_has_last and y_stamp < last_stamp:
            return _FAULT, stop_state[1]
        disagreement = y_nozzle - lw.nozzle_per_motor_rad * y_motor
        if k == 0:
            sup_offset = disagreement
        if sup_has_last:
            dt = max(y_stamp - last_stamp, lw.period_s)
            jump = abs(y_motor - last_motor)
            if jump > lw.max_motor_rate_rad_s * dt:
                return _FAULT, stop_state[1]
            if lw.noisy:
                identical = identical + 1 if y_nozzle == last_nozzle else 0
                if identical >= lw.frozen_samples:
                    return _FAULT, stop_state[1]
        if abs(disagreement - sup_offset) > lw.max_disagreement_rad:
            return _FAULT, stop_state[1]
        sup_has_last = True
        last_stamp, last_motor, last_nozzle = y_stamp, y_motor, y_nozzle
        ref_angle, ref_rate, ref_acc = refs[k, 0], refs[k, 1], refs[k, 2]
        ins = internals[k]
        # the law: deflection filter, observer
        H, Hm = lw.H, lw.Hm
        defl = H * y_nozzle - Hm * y_motor
        if not have_deflection:
            deflection = defl
            have_deflection = True
        else:
            deflection += lw.alpha_defl * (defl - deflection)
        if lw.kind == _LAW_SMC:           # SlidingModeController.update
            N, k_s, mass = lw.N, lw.k, lw.mass
            load = friction if lw.sign_switching else friction + gamma1
            _observer_update(lw, obs, obs_pending, obs_head, y_motor, load)
            th_m, w_m = obs[0], obs[1]
            x_m, v_m = Hm * th_m, Hm * w_m
            th_n, w_n = (x_m + deflection) / H, v_m / H
            e = H * ref_angle - x_m - lw.k_prime * deflection
            e_dot = H * ref_rate - v_m
            sv = e_dot + k_s * e
            f_hat, inv_total = _fuzzy_evaluate(lw, steps, rho, m1, m2, prod, th_n, w_n)
            friction = f_hat
            u_e = mass * (H * ref_acc + k_s * e_dot) + lw.Vm * w_m + N * f_hat
            if lw.sign_switching:
                robust = lw.switching_gain_nm if sv > 0.0 else (
                    -lw.switching_gain_nm if sv < 0.0 else 0.0)
            else:
                robust = gamma1
            u_raw = u_e + mass * lw.eta * sv + N * robust
            u = lim if u_raw > lim else (-lim if u_raw < -lim else u_raw)
            band = lw.band
            s_a = sv
            dz = lw.deadzone
            if dz > 0.0 and ref_rate == 0.0 and ref_acc == 0.0:
                s_a = sv - dz if sv > dz else (sv + dz if sv < -dz else 0.0)
                if s_a == 0.0:            # FuzzyFriction.leak, and gamma1's
                    f = lw.leak_factor
                    for i in range(M * M):
                        rho[i] = rho[i] * f
                    rho_max *= f
                    gamma1 *= f
            s_a = band if s_a > band else (-band if s_a < -band else s_a)
            if not ((u_raw > lim and s_a > 0.0) or (u_raw < -lim and s_a < 0.0)):
                rho_max = _fuzzy_adapt(lw, rho, prod, inv_total, rho_max, lw.rho_step * s_a)
                if not lw.sign_switching:
                    gb = lw.gamma1_bound_nm
                    g1 = gamma1 + lw.gamma1_step * s_a
                    gamma1 = gb if g1 > gb else (-gb if g1 < -gb else g1)
            ins[ic.error_rad], ins[ic.error_m] = ref_angle - th_n, e
            ins[ic.sliding_variable_m_s], ins[ic.friction_estimate_nm] = sv, f_hat
            ins[ic.gamma1_nm] = gamma1
        else:                             # PidController.update
            _observer_update(lw, obs, obs_pending, obs_head, y_motor, 0.0)
            th_m, w_m = obs[0], obs[1]
            th_n = (Hm * th_m + deflection) / H
            w_n = lw.nozzle_per_motor_rad * w_m
            e = ref_angle - th_n
            e_dot = ref_rate - w_n
            u_raw = lw.kp * (lw.setpoint_weight * ref_angle - th_n) + lw.kd * e_dot + integral
            u = lim if u_raw > lim else (-lim if u_raw < -lim else u_raw)
            band = lw.integral_band_rad
            if (band == 0.0 or -band < e < band) and (u == u_raw or (u_raw > lim) != (e > 0.0)):
                il = lw.integral_limit_nm
                i = integral + lw.T * lw.ki * e
                integral = il if i > il else (-il if i < -il else i)
            ins[ic.error_rad], ins[ic.error_m] = e, H * e     # the SMC's own stay NaN
        # MotorObserver.command
        obs_pending[obs_head] = u
        obs_head = (obs_head + 1) % lw.observer_delay
        if not math.isfinite(u):          # SupervisedController: the law itself failed
            return _NOT_FINITE, stop_state[1]
        # SimulatedChannel.advance
        if delay > 0:
            applied = plant_pending[plant_head]
            plant_pending[plant_head] = u
            plant_head = (plant_head + 1) % delay
        else:
            applied = u
        t_mid = (k + 0.5) * p.period_ns * 1e-9
        if p.dist_amplitude == 0.0 or t_mid < p.dist_start or t_mid > p.dist_end:
            w = 0.0
        else:
            w = p.dist_amplitude * _sin(2.0 * math.pi * p.dist_frequency * t_mid
                                        + p.dist_phase)
        applied = _plant_step(p, phi, gam, x, applied, w, stop_state, new, trial, stack)
        row = rows[k]
        row[col.t_s], row[col.command_nm], row[col.applied_nm] = t, u, applied
        row[col.ref_angle_rad], row[col.ref_rate_rad_s] = ref_angle, ref_rate
        row[col.ref_accel_rad_s2], row[col.disturbance_nm] = ref_acc, w
        row[col.motor_angle_rad], row[col.motor_rate_rad_s] = x_row0, x_row1
        row[col.nozzle_angle_rad], row[col.nozzle_rate_rad_s] = x_row2, x_row3
        row[col.measured_motor_angle_rad], row[col.measured_nozzle_angle_rad] = y_motor, y_nozzle
        row[col.at_stop] = float(stop_state[0])
        ins[ic.motor_angle_est_rad], ins[ic.motor_rate_est_rad_s] = th_m, w_m
        ins[ic.nozzle_angle_est_rad], ins[ic.nozzle_rate_est_rad_s] = th_n, w_n
        ins[ic.deflection_est_m], ins[ic.torque_unsaturated_nm] = deflection, u_raw
        if adaptive.shape[1]:
            adaptive[k, :] = rho
        if not math.isfinite(x[0] + x[1] + x[2] + x[3]):
            return _NOT_FINITE, stop_state[1]
    return _RAN, stop_state[1]


def warm_up() -> None:
    """Compile the kernel (or load it from numba's cache) now, on a few samples of both laws,
    so that forked workers inherit it instead of compiling it each."""
    from tvc_core.scenarios import scenario
    sc = scenario('step')
    for kind in ('smc', 'pid'):
        simulate_compiled(sc.channels, controller=kind, duration_s=0.005)
