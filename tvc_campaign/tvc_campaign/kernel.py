"""The closed loop of :mod:`tvc_core.sim`, compiled with numba: the second form of the loop.

:func:`simulate_compiled` is ``simulate()`` with each channel stepped here instead of in
Python (:func:`run_channels_compiled` is the ``stepper`` it passes). The set-up
is the scalar one -- the very :class:`~tvc_core.sim.SimulatedChannel`,
:class:`~tvc_core.supervision.SupervisedController` and :class:`~tvc_core.reference.Profile`
objects ``simulate()`` builds -- and this module reads every constant from them (the plant's
matrix exponentials, the sensors' resolution and noise stream, the laws' gains and derived
coefficients, the references the tracker produces), so only the stepping is written twice. It
mirrors, line by line and in the same order of floating-point operations, ``ChannelPlant.step``
(exact steps, halving around a change of region, the hard stop), ``ChannelSensors.sample``,
``SimulatedChannel.advance`` (delay line, disturbance), ``SensorSupervisor.check``,
``MotorObserver``, ``FuzzyFriction`` and the ``SlidingModeController`` and ``PidController``
laws; numba compiles without fast-math (no reassociation, no fused multiply-add), so the
trajectories are the scalar ones to the bit. ``tests/test_kernel.py`` asserts it on the three
scenarios and on dispersed plants.

What it does not implement, it hands back: a channel runs the scalar loop instead when

* its parameters set anything the kernel does not know (:data:`KERNEL_FIELDS`: a parameter
  added to ``params.py`` after this kernel -- a new plant effect -- at a value other than its
  default), or its plant, sensors or law are not exactly the classes mirrored here
  (``smc-literal``, a subclass);
* something happens the kernel does not follow: a sensor fault (the supervisor's safe
  state), a non-finite torque or state (divergence). The kernel stops at once and the
  channel is run again, from the start, by the scalar loop.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import NamedTuple

import numba
import numpy as np

from tvc_core.controllers import INTERNAL_NAMES, PidController, SlidingModeController
from tvc_core.model import ChannelPlant
from tvc_core.params import ChannelConfig
from tvc_core.reference import ReferenceTracker
from tvc_core.sensors import ChannelSensors
from tvc_core.sim import HISTORY_COLUMNS, period_ns, SimResult, simulate, SimulatedChannel
from tvc_core.supervision import DISARMED, SensorSupervisor

__all__ = ['KERNEL_FIELDS', 'run_channels_compiled', 'simulate_compiled', 'unsupported',
           'warm_up']

# The parameters whose effect the kernel implements, section by section: what params.py had
# when the kernel was written. A parameter not listed here (added since) must keep its default
# for a channel to run compiled. The reference section is not listed: the kernel takes the
# references from the scalar tracker itself.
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
            'fuzzy_sets', 'fuzzy_angle_range_rad', 'fuzzy_rate_range_rad_s', 'friction_bound_nm',
            'gamma1_bound_nm', 'observer_bandwidth_rad_s', 'deflection_filter_hz', 'switching',
            'switching_gain_nm'),
    'pid': ('kp_nm_per_rad', 'ki_nm_per_rad_s', 'kd_nm_s_per_rad', 'setpoint_weight',
            'integral_limit_nm', 'integral_band_rad'),
    'supervisor': ('sensor_timeout_periods', 'reference_timeout_s', 'max_reference_rate_rad_s',
                   'max_reference_accel_rad_s2', 'max_motor_rate_rad_s', 'max_disagreement_rad',
                   'frozen_samples'),
    'effects': (),      # the real EMA's effects: the scalar EffectsPlant integrates them
}

_LAW_SMC, _LAW_PID = 0, 1
# why the kernel stopped (it then hands the channel to the scalar loop)
_RAN, _FAULT, _NOT_FINITE = 0, 1, 2


class _Plant(NamedTuple):
    """ChannelPlant's constants, as the kernel takes them."""

    tl_m: float
    tl_n: float
    upper: float
    lower: float
    has_deadzone: bool
    limit_rad: float
    torque_limit_nm: float
    H: float
    Hm: float
    Kr: float
    Bn: float
    finest: int
    # SimulatedChannel and the disturbance
    period_ns: int
    delay: int
    sensor_every: int
    dist_amplitude: float
    dist_frequency: float
    dist_phase: float
    dist_start: float
    dist_end: float


class _Sensors(NamedTuple):
    """ChannelSensors' constants."""

    ideal: bool
    count_rad: float
    full_scale_rad: float
    lsb_rad: float
    codes: int
    noise_rad: float
    has_errors: bool
    encoder_offset_motor_rad: float
    transducer_gain: float
    transducer_offset_rad: float


class _Law(NamedTuple):
    """The constants of SlidingModeController or PidController, their observer and the
    supervisor."""

    kind: int
    H: float
    Hm: float
    N: float
    torque_limit_nm: float
    alpha_defl: float
    # observer
    T: float
    J_eq: float
    Vm: float
    angle_gain: float
    rate_gain: float
    observer_delay: int
    # SMC
    k: float
    k_prime: float
    eta: float
    mass: float
    sign_switching: bool
    switching_gain_nm: float
    band: float
    gamma1_bound_nm: float
    rho_step: float
    gamma1_step: float
    sets: int
    range1: float
    range2: float
    c1: float
    c2: float
    friction_bound_nm: float
    # PID
    kp: float
    ki: float
    kd: float
    setpoint_weight: float
    integral_limit_nm: float
    integral_band_rad: float
    nozzle_per_motor_rad: float
    # supervisor
    sup_nozzle_per_motor_rad: float
    sup_noisy: bool
    sup_period_s: float
    max_motor_rate: float
    max_disagreement: float
    frozen_samples: int


def unsupported(cfg: ChannelConfig) -> list[str]:
    """The parameters of ``cfg`` the kernel does not implement that are not at their default
    (the channel then runs the scalar loop); [] if it can run compiled."""
    out = []
    for section, known in KERNEL_FIELDS.items():
        value = getattr(cfg, section)
        default = type(value)()
        for f in dataclasses.fields(value):
            if f.name not in known and getattr(value, f.name) != getattr(default, f.name):
                out.append(f'{section}.{f.name}')
    return out


def _mirrored(loop, ctrl) -> bool:
    """Whether the channel's objects are exactly the classes this kernel mirrors."""
    return (type(loop) is SimulatedChannel and type(loop.plant) is ChannelPlant
            and type(loop.sensors) is ChannelSensors and ctrl.kind in ('smc', 'smc-sign', 'pid')
            and type(ctrl.law) in (SlidingModeController, PidController)
            and type(ctrl.supervisor) is SensorSupervisor and type(ctrl.tracker) is
            ReferenceTracker and ctrl.state == DISARMED and ctrl.auto_arm
            and not ctrl.arm_blocked
            # a channel as set up: nothing stepped, queued or resting on a stop yet
            and loop.sample_index == 0 and loop.last_sample is None and not any(loop.pending)
            and loop.plant.at_stop == 0)


def _pack(loop, ctrl, n: int):
    plant, sens, law, sup = loop.plant, loop.sensors, ctrl.law, ctrl.supervisor
    dist = loop.cfg.disturbance
    levels = plant._levels
    phi = np.array([[m[0] for m in level] for level in levels], dtype=np.float64)
    gam = np.array([[m[1] for m in level] for level in levels], dtype=np.float64)
    p = _Plant(tl_m=plant._tl_m, tl_n=plant._tl_n, upper=plant._upper, lower=plant._lower,
               has_deadzone=plant._has_deadzone, limit_rad=plant.limit_rad,
               torque_limit_nm=plant.torque_limit_nm, H=plant.constants.H,
               Hm=plant.constants.Hm, Kr=plant.params.shaft_stiffness_n_per_m,
               Bn=plant.params.nozzle_stiffness_nm_per_rad, finest=plant._finest,
               period_ns=loop.period_ns, delay=len(loop.pending),
               sensor_every=loop.sensor_every, dist_amplitude=dist.amplitude_nm,
               dist_frequency=dist.frequency_hz, dist_phase=dist.phase_rad,
               dist_start=dist.start_s, dist_end=dist.end_s)
    s = _Sensors(ideal=sens.ideal, count_rad=sens.count_rad, full_scale_rad=sens.full_scale_rad,
                 lsb_rad=sens.lsb_rad, codes=sens.codes, noise_rad=sens.noise_rad,
                 has_errors=sens.has_errors,
                 encoder_offset_motor_rad=sens.encoder_offset_motor_rad,
                 transducer_gain=sens.transducer_gain,
                 transducer_offset_rad=sens.transducer_offset_rad)
    samples = 0 if sens.ideal else (n + loop.sensor_every - 1) // loop.sensor_every
    noise = sens.upcoming_noise(samples)
    obs, limits = law.observer, sup.limits
    smc = isinstance(law, SlidingModeController)
    g = law.gains
    fuzzy = law.fuzzy if smc else None
    centres = np.array(fuzzy.centres if smc else [[0.0], [0.0]], dtype=np.float64)
    c = law.constants
    lw = _Law(kind=_LAW_SMC if smc else _LAW_PID, H=c.H, Hm=c.Hm, N=c.N,
              torque_limit_nm=law.torque_limit_nm, alpha_defl=law.alpha_defl,
              T=obs.period_s, J_eq=obs.J_eq, Vm=obs.Vm, angle_gain=obs.angle_gain,
              rate_gain=obs.rate_gain, observer_delay=len(obs.pending),
              k=g.k if smc else 0.0, k_prime=g.k_prime if smc else 0.0,
              eta=g.eta if smc else 0.0, mass=law.mass if smc else 0.0,
              sign_switching=law.sign_switching if smc else False,
              switching_gain_nm=g.switching_gain_nm if smc else 0.0,
              band=g.adaptation_band_m_per_s if smc else 0.0,
              gamma1_bound_nm=g.gamma1_bound_nm if smc else 0.0,
              rho_step=law.rho_step if smc else 0.0,
              gamma1_step=law.gamma1_step if smc else 0.0,
              sets=fuzzy.sets if smc else 1,
              range1=fuzzy.ranges[0] if smc else 0.0, range2=fuzzy.ranges[1] if smc else 0.0,
              c1=fuzzy.inv_two_sigma2[0] if smc else 0.0,
              c2=fuzzy.inv_two_sigma2[1] if smc else 0.0,
              friction_bound_nm=fuzzy.bound if smc else 0.0,
              kp=0.0 if smc else g.kp_nm_per_rad, ki=0.0 if smc else g.ki_nm_per_rad_s,
              kd=0.0 if smc else g.kd_nm_s_per_rad,
              setpoint_weight=0.0 if smc else g.setpoint_weight,
              integral_limit_nm=0.0 if smc else g.integral_limit_nm,
              integral_band_rad=0.0 if smc else g.integral_band_rad,
              nozzle_per_motor_rad=c.nozzle_per_motor_rad,
              sup_nozzle_per_motor_rad=sup.nozzle_per_motor_rad, sup_noisy=sup.noisy,
              sup_period_s=sup.period_s, max_motor_rate=limits.max_motor_rate_rad_s,
              max_disagreement=limits.max_disagreement_rad,
              frozen_samples=limits.frozen_samples)
    return phi, gam, p, s, noise, lw, centres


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
        if not _mirrored(loop, ctrl) or unsupported(loop.cfg) or unsupported(ctrl.cfg):
            continue
        refs = _references(ctrl, profile, n, period_ns(T), ap_every, loop.sensor_every,
                           loop.period_ns)
        if refs is None:
            continue
        phi, gam, p, s, noise, lw, centres = _pack(loop, ctrl, n)
        n_rho = lw.sets * lw.sets if (record_adaptive and lw.kind == _LAW_SMC) else 0
        rows = np.empty((n, len(HISTORY_COLUMNS)))
        internals = np.empty((n, len(INTERNAL_NAMES)))
        adaptive = np.empty((n, n_rho))
        status, stop_hits = _loop(n, period_ns(T), np.array(loop.plant.x, dtype=np.float64),
                                  phi, gam, p, s, noise, lw, centres, refs, rows, internals,
                                  adaptive)
        if status != _RAN:
            continue
        engines[name] = 'compiled'
        results.append({'channels': {name: (rows, internals, adaptive if record_adaptive
                                            else np.zeros((0, 0)), stop_hits)},
                        'stopped_at': None, 'diverged': []})
    return results, engines


# ---- the kernel: each function mirrors the scalar method named in its docstring ------------

_jit = numba.njit(cache=True, nogil=True)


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
def _fuzzy_evaluate(lw, centres, rho, m1, m2, prod, angle, rate):
    """FuzzyFriction.evaluate; returns (estimate, 1 / sum of the products)."""
    r1, r2 = lw.range1, lw.range2
    c1, c2 = lw.c1, lw.c2
    M = lw.sets
    v = r1 if angle > r1 else (-r1 if angle < -r1 else angle)
    for i in range(M):
        m1[i] = math.exp(-c1 * (v - centres[0, i]) * (v - centres[0, i]))
    v = r2 if rate > r2 else (-r2 if rate < -r2 else rate)
    for i in range(M):
        m2[i] = math.exp(-c2 * (v - centres[1, i]) * (v - centres[1, i]))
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
def _loop(n, step_ns, x0, phi, gam, p, s, noise, lw, centres, refs, rows, internals, adaptive):
    """sim._run_channels for one channel (SimulatedChannel.measure/advance, the
    SupervisedController with its SensorSupervisor, the law) from the plant state ``x0``; the
    histories in ``rows``, ``internals`` and ``adaptive``. Returns (status, stop hits): _RAN,
    or why it stopped."""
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
    nan = math.nan
    for k in range(n):
        t = k * step_ns * 1e-9
        # SimulatedChannel.measure -> ChannelSensors.sample
        if k == 0 or k % p.sensor_every == 0:
            y_stamp = k * p.period_ns * 1e-9
            x0, x2 = x[0], x[2]
            if s.has_errors:
                x0 = x[0] + s.encoder_offset_motor_rad
                x2 = s.transducer_gain * x[2] + s.transducer_offset_rad
            if s.ideal:
                y_motor = x0
                y_nozzle = x2
            else:
                y_motor = math.floor(x0 / s.count_rad) * s.count_rad
                v = x2 + s.noise_rad * noise[noise_i]
                noise_i += 1
                code = math.floor((v + s.full_scale_rad) / s.lsb_rad + 0.5)
                code = 0.0 if code < 0 else (s.codes - 1.0 if code >= s.codes else code)
                y_nozzle = code * s.lsb_rad - s.full_scale_rad
        x_row0, x_row1, x_row2, x_row3 = x[0], x[1], x[2], x[3]
        # SensorSupervisor.check
        if not (math.isfinite(y_motor) and math.isfinite(y_nozzle)):
            return _FAULT, stop_state[1]
        if sup_has_last and y_stamp < last_stamp:
            return _FAULT, stop_state[1]
        disagreement = y_nozzle - lw.sup_nozzle_per_motor_rad * y_motor
        if k == 0:
            sup_offset = disagreement
        if sup_has_last:
            dt = max(y_stamp - last_stamp, lw.sup_period_s)
            jump = abs(y_motor - last_motor)
            if jump > lw.max_motor_rate * dt:
                return _FAULT, stop_state[1]
            if lw.sup_noisy:
                identical = identical + 1 if y_nozzle == last_nozzle else 0
                if identical >= lw.frozen_samples:
                    return _FAULT, stop_state[1]
        if abs(disagreement - sup_offset) > lw.max_disagreement:
            return _FAULT, stop_state[1]
        sup_has_last = True
        last_stamp, last_motor, last_nozzle = y_stamp, y_motor, y_nozzle
        ref_angle, ref_rate, ref_acc = refs[k, 0], refs[k, 1], refs[k, 2]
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
            f_hat, inv_total = _fuzzy_evaluate(lw, centres, rho, m1, m2, prod, th_n, w_n)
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
            s_a = band if sv > band else (-band if sv < -band else sv)
            if not ((u_raw > lim and s_a > 0.0) or (u_raw < -lim and s_a < 0.0)):
                rho_max = _fuzzy_adapt(lw, rho, prod, inv_total, rho_max, lw.rho_step * s_a)
                if not lw.sign_switching:
                    gb = lw.gamma1_bound_nm
                    g1 = gamma1 + lw.gamma1_step * s_a
                    gamma1 = gb if g1 > gb else (-gb if g1 < -gb else g1)
            i0, i1, i2, i3, i4 = ref_angle - th_n, e, sv, f_hat, gamma1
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
            i0, i1, i2, i3, i4 = e, H * e, nan, nan, nan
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
            w = p.dist_amplitude * math.sin(2.0 * math.pi * p.dist_frequency * t_mid
                                            + p.dist_phase)
        applied = _plant_step(p, phi, gam, x, applied, w, stop_state, new, trial, stack)
        row = rows[k]
        row[0], row[1], row[2], row[3] = t, ref_angle, ref_rate, ref_acc
        row[4], row[5], row[6], row[7] = x_row0, x_row1, x_row2, x_row3
        row[8], row[9], row[10], row[11] = y_motor, y_nozzle, u, applied
        row[12], row[13] = w, float(stop_state[0])
        ins = internals[k]
        ins[0], ins[1], ins[2], ins[3], ins[4] = i0, i1, i2, i3, i4
        ins[5], ins[6], ins[7], ins[8] = th_m, w_m, th_n, w_n
        ins[9], ins[10] = deflection, u_raw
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
