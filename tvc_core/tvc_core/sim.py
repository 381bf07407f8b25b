"""Closed-loop simulation of the two channels, sample by sample, as the ROS suite runs it.

Timeline of one sample k (period T, t_k = k T), the same in ``tvc sim`` and in the lockstep
HIL run:

1. the sensors sample the true state x_k at t_k;
2. the controller reads them with the latest autopilot reference (stamped at or before t_k,
   extrapolated to t_k) and computes the command u_k;
3. the plant holds the command computed one sample earlier, u_{k-1} (one sample of computation
   delay), and the disturbance at mid-interval, and integrates exactly to t_{k+1}.
"""

from __future__ import annotations

import gc
import math
from array import array
import time as _time
import warnings
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from .controllers import INTERNAL_NAMES, PaperGains
from .interface import DiagnosticRecord
from .model import disturbance_torque
from .params import ChannelConfig, ParameterError
from .plant_effects import make_plant
from .reference import Profile
from .sensors import ChannelSensors, sensor_seeds
from .supervision import SupervisedController

__all__ = ['ChannelRun', 'SimResult', 'simulate', 'SimulatedChannel', 'ChannelStepConstants',
           'decimation', 'period_ns', 'HISTORY_COLUMNS', 'can_fork']


def period_ns(period_s: float) -> int:
    """A sample period in integer nanoseconds (all stamps of the suite are integer ns)."""
    ns = int(round(period_s * 1e9))
    if ns <= 0:
        raise ParameterError(f'period {period_s!r} s: must be at least 1 ns')
    return ns


def decimation(loop_rate_hz: float, rate_hz: float, what: str) -> int:
    """Samples of the loop between two samples of a device at ``rate_hz`` (1 if faster)."""
    if rate_hz >= loop_rate_hz:
        ratio = rate_hz / loop_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ParameterError(f'{what} = {rate_hz:g} Hz: must be an integer multiple or '
                                 f'divisor of the loop rate {loop_rate_hz:g} Hz')
        return 1
    ratio = loop_rate_hz / rate_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise ParameterError(f'{what} = {rate_hz:g} Hz: must be an integer multiple or '
                             f'divisor of the loop rate {loop_rate_hz:g} Hz')
    return int(round(ratio))


class ChannelStepConstants(NamedTuple):
    """What :meth:`SimulatedChannel.measure` and :meth:`SimulatedChannel.advance` read besides
    the plant and the sensors, for the compiled mirror of them (tvc_campaign.kernel)."""

    period_ns: int
    delay: int              # commands queued ahead of the one the plant applies
    sensor_every: int       # loop samples per sensor sample
    dist_amplitude: float   # the disturbance w(t) (DisturbanceParams)
    dist_frequency: float
    dist_phase: float
    dist_start: float
    dist_end: float


class SimulatedChannel:
    """The simulated hardware of one channel: plant, sensors and the command delay line.

    The plant node of the ROS suite runs this very class; :func:`simulate` runs it together
    with a controller in one process.
    """

    def __init__(self, cfg: ChannelConfig, period_s: float, seed: int, substeps: int = 64,
                 delay_samples: int = 1) -> None:
        self.cfg = cfg
        self.period_ns = period_ns(period_s)
        self.period_s = period_s
        self.plant = make_plant(cfg.actuator, cfg.effects, period_s, substeps)
        self.sensors = ChannelSensors(
            cfg.sensors, seed, nozzle_per_motor_rad=self.plant.constants.nozzle_per_motor_rad)
        self.sensor_every = decimation(1.0 / period_s, cfg.sensors.rate_hz,
                                       'sensors.rate_hz')
        # commands not yet applied, oldest first: the computation delay the loop has, and
        # whatever the rig adds to it
        self.pending = [0.0] * (delay_samples + cfg.sensors.extra_delay_samples)
        self.sample_index = 0
        self.last_sample = None

    @property
    def time_ns(self) -> int:
        return self.sample_index * self.period_ns

    @property
    def time_s(self) -> float:
        return self.sample_index * self.period_ns * 1e-9

    def measure(self):
        """Sensor sample at the current time (held between samples of a slower sensor)."""
        if self.last_sample is None or self.sample_index % self.sensor_every == 0:
            self.last_sample = self.sensors.sample(self.time_s, self.plant.x)
        return self.last_sample

    def advance(self, command_nm: float, time_s: float | None = None) -> float:
        """Queue ``command_nm``, integrate one sample with the command due now; return the
        torque the drive produced from it (saturated; zero for a non-finite command).

        The disturbance is evaluated at mid-interval of the plant's own time, or of
        ``time_s`` (the scenario time of this sample) when the caller keeps another clock.
        """
        pend = self.pending
        if pend:
            pend.append(command_nm)
            applied = pend.pop(0)
        else:
            applied = command_nm
        t_mid = ((self.sample_index + 0.5) * self.period_ns * 1e-9 if time_s is None
                 else time_s + 0.5 * self.period_s)
        w = disturbance_torque(t_mid, self.cfg.disturbance)
        self.disturbance_nm = w
        self.plant.step(applied, w)
        self.sample_index += 1
        return self.plant.last_torque_nm      # what the drive produced (saturated)

    def step(self, command_nm: float, time_s: float | None = None) -> tuple:
        """:meth:`advance`, and the loads of the interval as :data:`SIM_LOAD_QUANTITIES`
        orders them: torque applied over it, shaft torque D(Tl) and friction at its start,
        disturbance over it, and whether the nozzle rests on a stop at its end."""
        x = list(self.plant.x)
        applied = self.advance(command_nm, time_s)
        plant = self.plant
        return (applied, plant.transmitted_torque_nm(x), plant.friction_nm(x),
                self.disturbance_nm, float(plant.at_stop))

    def kernel_constants(self) -> ChannelStepConstants:
        """The constants of the channel's timing, delay line and disturbance, now."""
        d = self.cfg.disturbance
        return ChannelStepConstants(
            period_ns=self.period_ns, delay=len(self.pending), sensor_every=self.sensor_every,
            dist_amplitude=d.amplitude_nm, dist_frequency=d.frequency_hz, dist_phase=d.phase_rad,
            dist_start=d.start_s, dist_end=d.end_s)

    def status(self, name: str, hardware_id: str, steps: int) -> DiagnosticRecord:
        """The channel's health: ERROR while the nozzle rests on a hard stop."""
        plant = self.plant
        level, text = ('ERROR', 'nozzle on its hard stop') if plant.at_stop else ('OK', 'running')
        return DiagnosticRecord(name, level, text, hardware_id, {
            'nozzle_angle_deg': f'{math.degrees(plant.x[2]):.4f}',
            'applied_torque_nm': f'{plant.last_torque_nm:.4f}',
            'stop_hits': plant.stop_hits, 'steps': steps})


# One row of the loop's history per sample, in the order the loop writes it (contiguous groups:
# reference, true state, measurements); ChannelRun is cut from it by these names.
HISTORY_COLUMNS = ('t_s', 'ref_angle_rad', 'ref_rate_rad_s', 'ref_accel_rad_s2',
                   'motor_angle_rad', 'motor_rate_rad_s', 'nozzle_angle_rad', 'nozzle_rate_rad_s',
                   'measured_motor_angle_rad', 'measured_nozzle_angle_rad', 'command_nm',
                   'applied_nm', 'disturbance_nm', 'at_stop')
_COLUMN = {name: i for i, name in enumerate(HISTORY_COLUMNS)}


@dataclass
class ChannelRun:
    """Time histories of one channel (one row per controller sample)."""

    name: str
    t: np.ndarray
    ref: np.ndarray              # (n, 3): reference angle, rate, accel [rad, rad/s, rad/s^2]
    state: np.ndarray            # (n, 4): true th_m, th_m', th_n, th_n' at t_k
    measured: np.ndarray         # (n, 2): encoder motor angle, transducer nozzle angle [rad]
    command_nm: np.ndarray       # u_k computed at t_k
    applied_nm: np.ndarray       # torque the motor produced over [t_k, t_k+1)
    friction_nm: np.ndarray      # true Fn at t_k
    shaft_torque_nm: np.ndarray  # true D(Tl) at t_k
    disturbance_nm: np.ndarray   # w over [t_k, t_k+1)
    at_stop: np.ndarray          # +1 / -1 while the nozzle rests on a hard stop, else 0
    internals: dict = field(default_factory=dict)
    adaptive: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    torque_constant_nm_per_a: float = 0.075
    torque_limit_nm: float = 1.5
    nozzle_limit_rad: float = math.radians(10.0)
    moment_arm_m: float = 0.3447
    reference_profile: str = 'step'
    reference_amplitude_rad: float = 0.0
    reference_start_s: float = 0.0
    stop_hits: int = 0

    @property
    def nozzle_angle_rad(self) -> np.ndarray:
        return self.state[:, 2]

    @property
    def error_rad(self) -> np.ndarray:
        return self.ref[:, 0] - self.state[:, 2]


@dataclass
class SimResult:
    """A whole run: settings and one :class:`ChannelRun` per channel."""

    scenario: str
    controller: str
    rate_hz: float
    sensors: str
    seed: int
    duration_s: float
    channels: dict
    wall_time_s: float = 0.0
    diverged: str = ''
    meta: dict = field(default_factory=dict)


def simulate(configs: dict[str, ChannelConfig], *, controller: str = 'smc',
             rate_hz: float = 1000.0, duration_s: float = 20.0, seed: int = 0,
             autopilot_rate_hz: float = 100.0, substeps: int = 64,
             literal_gains: PaperGains | None = None, scenario: str = 'custom',
             delay_samples: int = 1, record_adaptive: bool = True,
             jobs: int = 1, plant_configs: dict[str, ChannelConfig] | None = None,
             stepper: Callable | None = None) -> SimResult:
    """Run the closed loop of every channel in ``configs`` for ``duration_s``.

    Each channel is a :class:`SimulatedChannel` (plant, sensors, one sample of command delay)
    closed by a :class:`~tvc_core.supervision.SupervisedController`, on the timeline of the
    module docstring. The channels share nothing but the clock.

    Parameters
    ----------
    configs : dict of str to ChannelConfig
        The channels to run, by name: the controller's (nominal) parameters of each, and
        the plant's too unless ``plant_configs`` is given.
    plant_configs : dict of str to ChannelConfig, optional
        The true plant of each channel (its ``actuator``, ``disturbance`` and ``sensors``
        sections are used), where it differs from what the controller was given.
    stepper : callable, optional
        Another form of the loop: ``stepper(setups, n, T, ap_every, record_adaptive)``
        returns the results of the channels it stepped and ``{channel: engine}``; the
        channels it leaves ('scalar') run the loop of this module. None: this module's loop
        for all (what the nodes run). :func:`tvc_campaign.kernel.simulate_compiled` passes the
        compiled loop here; ``meta['engine']`` says which loop ran each channel.
    controller : str
        A law's name (:func:`tvc_core.controllers.resolve`): a built-in kind, an entry
        point or ``module:Class``.
    rate_hz : float
        Sample rate of the plant and the controller [Hz].
    duration_s : float
        Simulated time [s]; the run has ``round(duration_s * rate_hz) + 1`` samples.
    seed : int
        Seed of the sensor noise (each channel draws its own stream from it).
    autopilot_rate_hz : float
        Rate at which the reference profile is sampled [Hz]; an integer divisor of
        ``rate_hz``; the controller extrapolates between samples.
    substeps : int
        Finest subdivision of a sample in which the plant changes region.
    literal_gains : PaperGains, optional
        Gains of the 'smc-literal' controller (default: the paper's continuous set).
    scenario : str
        Name recorded in the result.
    delay_samples : int
        Samples between a command's computation and its application.
    record_adaptive : bool
        Keep the history of the adaptive parameters (rho) as well.
    jobs : int
        Processes to step the channels in. With ``jobs`` > 1 up to ``jobs`` forked processes
        step the channels at once; the result is the same, to the bit, as with ``jobs=1``.
        Forking is skipped where it is not safe: a process with other Python threads running
        (an rclpy executor, say) or a platform without ``fork``.

    Returns
    -------
    SimResult
        Settings and one :class:`ChannelRun` per channel. A run whose state leaves the finite
        numbers stops early and says so in ``diverged``.
    """
    call0 = _time.perf_counter()
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise ParameterError(f'rate_hz = {rate_hz!r}: must be a positive, finite rate')
    if not (duration_s > 0.0 and math.isfinite(duration_s)):
        raise ParameterError(f'duration_s = {duration_s!r}: must be positive and finite')
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ParameterError(f'jobs = {jobs!r}: must be an integer >= 1')
    plants = configs if plant_configs is None else plant_configs
    if set(plants) != set(configs):
        raise ParameterError(f'plant_configs: channels {sorted(plants)} are not those of '
                             f'configs {sorted(configs)}')
    T = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz)) + 1
    ap_every = decimation(rate_hz, autopilot_rate_hz, 'autopilot_rate_hz')
    seeds = sensor_seeds(seed, len(configs))
    names = list(configs)
    channel_setups = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        for name, sd in zip(names, seeds):
            cfg = configs[name]
            channel_setups.append((name,
                                   SimulatedChannel(plants[name], T, sd, substeps, delay_samples),
                                   SupervisedController(controller, cfg, T, literal_gains,
                                                        delay_samples),
                                   Profile(cfg.reference, cfg.actuator.nozzle_limit_rad)))
    messages = [str(w.message) for w in caught]
    loop0 = _time.perf_counter()
    if stepper is not None:
        results, engines = stepper(channel_setups, n, T, ap_every, record_adaptive)
        scalar = [setup for setup in channel_setups if engines[setup[0]] == 'scalar']
        groups = [scalar] if scalar else []
        if scalar:
            results.append(_run_channels(scalar, n, T, ap_every, record_adaptive))
    else:
        groups = [channel_setups[i::jobs] for i in range(min(jobs, len(names)))]
        if len(groups) > 1 and not can_fork():
            groups = [channel_setups]
        results = _run_groups(groups, n, T, ap_every, record_adaptive)
        engines = {name: 'scalar' for name in names}
    loop_wall = _time.perf_counter() - loop0
    histories, faults = {}, {}
    for part in results:
        histories.update(part['channels'])
        faults.update(part.get('faults', {}))
    # as one loop over all channels would: stop after the first sample any channel diverged
    stops = [(part['stopped_at'], part['diverged']) for part in results
             if part['stopped_at'] is not None]
    diverged = ''
    rows_kept = n
    if stops:
        first = min(k for k, _ in stops)
        rows_kept = first + 1
        failed = {name for k, why in stops if k == first for name in why}
        diverged = next(f'{name}: state not finite at t = {first * period_ns(T) * 1e-9:.6f} s'
                        for name in reversed(names) if name in failed)
    channels = {}
    for name, loop, _, _ in channel_setups:
        cfg, true = configs[name], plants[name]
        rows, ins, adaptive, stop_hits = histories[name]
        rows, ins, adaptive = rows[:rows_kept], ins[:rows_kept], adaptive[:rows_kept]
        plant = loop.plant

        def cols(*wanted: str) -> np.ndarray:
            idx = [_COLUMN[w] for w in wanted]
            return rows[:, idx[0]] if len(idx) == 1 else rows[:, idx[0]:idx[-1] + 1]
        state = cols('motor_angle_rad', 'motor_rate_rad_s', 'nozzle_angle_rad',
                     'nozzle_rate_rad_s')
        channels[name] = ChannelRun(
            name=name, t=cols('t_s'),
            ref=cols('ref_angle_rad', 'ref_rate_rad_s', 'ref_accel_rad_s2'), state=state,
            measured=cols('measured_motor_angle_rad', 'measured_nozzle_angle_rad'),
            command_nm=cols('command_nm'), applied_nm=cols('applied_nm'),
            disturbance_nm=cols('disturbance_nm'), at_stop=cols('at_stop'),
            friction_nm=plant.friction_nm(state.T),
            shaft_torque_nm=plant.transmitted_torque_nm(state.T),
            internals={key: ins[:, i] for i, key in enumerate(INTERNAL_NAMES)},
            adaptive=adaptive if record_adaptive else np.zeros((0, 0)),
            torque_constant_nm_per_a=true.actuator.torque_constant_nm_per_a,
            torque_limit_nm=true.actuator.torque_limit_nm,
            nozzle_limit_rad=true.actuator.nozzle_limit_rad,
            moment_arm_m=true.actuator.moment_arm_m,
            reference_profile=cfg.reference.profile,
            reference_amplitude_rad=cfg.reference.amplitude_rad,
            reference_start_s=cfg.reference.start_s,
            stop_hits=stop_hits)
    return SimResult(scenario=scenario, controller=controller, rate_hz=rate_hz,
                     sensors=configs[names[0]].sensors.model, seed=seed,
                     duration_s=duration_s, channels=channels,
                     wall_time_s=_time.perf_counter() - call0, diverged=diverged,
                     meta={'warnings': messages, 'autopilot_rate_hz': autopilot_rate_hz,
                           'substeps': substeps, 'delay_samples': delay_samples,
                           'processes': max(1, len(groups)), 'loop_wall_time_s': loop_wall,
                           'engine': engines,
                           # the first fault of each channel that had one (the supervisor's
                           # reason: a law's error names the law and the sample)
                           'faults': {name: faults[name] for name in names if name in faults}})


def can_fork() -> bool:
    """Whether a fork now is safe: a platform with fork and no other Python thread alive
    (a forked child keeps only the calling thread; locks held by others would stay held)."""
    import multiprocessing
    import threading
    return ('fork' in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1)


def _run_groups(groups: list, n: int, T: float, ap_every: int,
                record_adaptive: bool) -> list[dict]:
    """Step each group of channels; the first here, the others in forked children."""
    if len(groups) == 1:
        return [_run_channels(groups[0], n, T, ap_every, record_adaptive)]
    import multiprocessing
    ctx = multiprocessing.get_context('fork')
    children = []
    try:
        for group in groups[1:]:
            receive, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(send, group, n, T, ap_every,
                                                    record_adaptive), daemon=True)
            proc.start()
            send.close()
            children.append((proc, receive))
        results = [_run_channels(groups[0], n, T, ap_every, record_adaptive)]
        for proc, receive in children:
            try:
                status, payload = receive.recv()
            except EOFError:
                proc.join()
                raise RuntimeError(f'a simulation process ended without a result (exit code '
                                   f'{proc.exitcode})') from None
            if status != 'ok':
                raise RuntimeError(f'a simulation process failed: {payload}')
            results.append(payload)
        return results
    finally:
        for proc, receive in children:
            receive.close()
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()


def _child(send, group, n, T, ap_every, record_adaptive) -> None:
    try:
        result = ('ok', _run_channels(group, n, T, ap_every, record_adaptive))
    except BaseException as exc:                  # reported to the parent, which raises
        result = ('error', f'{type(exc).__name__}: {exc}')
    send.send(result)
    send.close()


def _run_channels(group: list, n: int, T: float, ap_every: int,
                  record_adaptive: bool) -> dict:
    """The loop itself, over the channels of ``group``, sample by sample; the histories as
    arrays, and the sample at which a state stopped being finite (``None`` if none did)."""
    # histories as C doubles: the loop's floats are freed and reused as it goes, instead of
    # millions of them held until the end
    rows = {name: array('d') for name, *_ in group}
    inner = {name: array('d') for name, *_ in group}
    adapt = {name: array('d') for name, *_ in group}
    diverged = []
    stopped_at = None
    # The loop makes no reference cycles; the cyclic collector would only walk the growing
    # histories again and again (a tenth of the run time), so it waits until the end.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        steps = [(name, loop, loop.plant, ctrl, profile, rows[name].extend,
                  inner[name].extend, adapt[name].extend)
                 for name, loop, ctrl, profile in group]
        step_ns = period_ns(T)
        for k in range(n):
            t = k * step_ns * 1e-9
            for name, loop, plant, ctrl, profile, row, internal, adaptive in steps:
                if k % ap_every == 0:
                    ctrl.set_reference(profile(t))
                y = loop.measure()
                x = plant.x
                out = ctrl.step(y)
                ref = ctrl.last_reference
                applied = loop.advance(out.torque_nm)
                row((t, ref[0], ref[1], ref[2], x[0], x[1], x[2], x[3], y.motor_angle_rad,
                     y.nozzle_angle_rad, out.torque_nm, applied, loop.disturbance_nm,
                     plant.at_stop))
                internal(out.internals)
                if record_adaptive:
                    adaptive(ctrl.adaptive_parameters)
                xs = plant.x
                if not math.isfinite(xs[0] + xs[1] + xs[2] + xs[3]):
                    diverged.append(name)
            if diverged:
                stopped_at = k
                break
        channels = {}
        for name, loop, ctrl, _ in group:
            a = np.frombuffer(rows[name], dtype=float).reshape(-1, len(HISTORY_COLUMNS))
            channels[name] = (
                a, np.frombuffer(inner[name], dtype=float).reshape(len(a), len(INTERNAL_NAMES)),
                np.frombuffer(adapt[name], dtype=float).reshape(len(a), -1) if record_adaptive
                else np.zeros((0, 0)), loop.plant.stop_hits)
    finally:
        if gc_was_enabled:
            gc.enable()
    faults = {name: ctrl.last_fault for name, _, ctrl, _ in group if ctrl.faults}
    return {'channels': channels, 'stopped_at': stopped_at, 'diverged': diverged,
            'faults': faults}
