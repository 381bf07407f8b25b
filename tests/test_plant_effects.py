"""The plant's EMA effects: off by default and bit for bit the paper's plant, each effect's
model, and the integration against an independent event-located DOP853 solution of the same
equations written out here."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tvc_core.model import ChannelPlant
from tvc_core.params import ActuatorParams, apply_overrides_file, ChannelConfig, \
    EffectsParams, ParameterError, from_mapping
from tvc_core.plant_effects import EffectsPlant, dahl_torque, make_plant

ROBUST = ActuatorParams(deadzone_upper_nm=20.0, deadzone_lower_nm=-15.0)
REALISTIC = Path(__file__).parents[1] / 'config' / 'plant-realistic.yaml'
# every effect on, sized so that a short open-loop run visits every region: the motor sticks
# and slips both ways, the drive's voltage saturates, the shaft crosses the dead-zone and the
# play, the flexseal hysteresis builds up and reverses
ALL_ON = EffectsParams(torque_constant_scale=0.9, current_loop_bandwidth_hz=800.0,
                       voltage_limit_v=0.8, winding_resistance_ohm=0.3,
                       winding_inductance_h=3e-4, coulomb_friction_nm=0.02,
                       static_friction_ratio=1.5, stribeck_rate_rad_s=5.0, backlash_rad=2e-3,
                       gear_stiffness_nm_per_rad=300.0, flexseal_hysteresis_nm=5.0,
                       flexseal_hysteresis_stiffness_nm_per_rad=2e4)


def realistic(channel='pitch'):
    """The channel configuration of the shipped realistic plant file, on the defaults."""
    return apply_overrides_file(str(REALISTIC), {channel: ChannelConfig()})[channel]


class Reference:
    """The plant with effects, written out independently of tvc_core.plant_effects, solved by
    DOP853 (rtol 1e-12) with the friction's stick and slip switches located as events.

    State y = (th_m, th_m', th_n, th_n', i, T_hyst). The nozzle is kept off its stops."""

    def __init__(self, p: ActuatorParams, e: EffectsParams):
        self.p, self.e = p, e
        self.N = p.screw_lead_m / (2 * math.pi * p.gear_ratio * p.moment_arm_m
                                   * p.transmission_efficiency)
        self.Hm = p.screw_lead_m / (2 * math.pi * p.gear_ratio)
        lead = p.screw_lead_m / (2 * math.pi)
        kr = p.shaft_stiffness_n_per_m
        self.k_series = kr if e.gear_stiffness_nm_per_rad == 0 else \
            1 / (1 / kr + lead ** 2 / e.gear_stiffness_nm_per_rad)
        gap = 0.5 * e.backlash_rad * lead
        H = p.moment_arm_m
        self.d_hi = p.deadzone_upper_nm / (H * kr) + gap      # deflection edges of the play
        self.d_lo = p.deadzone_lower_nm / (H * kr) - gap
        self.kt = p.torque_constant_nm_per_a * e.torque_constant_scale
        self.fs = e.coulomb_friction_nm * e.static_friction_ratio
        # the motor starts at rest, held if friction can
        self.mode = 'stuck' if e.coulomb_friction_nm else 'slip'
        self.direction = 0.0

    def transmitted(self, y):
        d = self.Hm * y[0] - self.p.moment_arm_m * y[2]
        if d >= self.d_hi:
            return self.p.moment_arm_m * self.k_series * (d - self.d_hi)
        if d <= self.d_lo:
            return self.p.moment_arm_m * self.k_series * (d - self.d_lo)
        return 0.0

    def net_motor_torque(self, y):
        return self.kt * y[4] - self.N * self.transmitted(y)

    def rhs(self, t, y, i_ref, w):
        p, e = self.p, self.e
        tq = self.transmitted(y)
        if self.mode == 'stuck':
            dth_m = dw_m = 0.0
        else:
            strib = e.coulomb_friction_nm + (self.fs - e.coulomb_friction_nm) * math.exp(
                -(y[1] / e.stribeck_rate_rad_s) ** 2)
            dth_m = y[1]
            dw_m = (self.kt * y[4] - self.N * tq - p.motor_damping_nm_s_per_rad * y[1]
                    - self.direction * strib) / p.motor_inertia_kg_m2
        dw_n = (tq - p.nozzle_damping_nm_s_per_rad * y[3] - p.nozzle_stiffness_nm_per_rad * y[2]
                - y[5] - w) / p.nozzle_inertia_kg_m2
        wc = 2 * math.pi * e.current_loop_bandwidth_hz
        R, L = e.winding_resistance_ohm, e.winding_inductance_h
        v = L * wc * (i_ref - y[4]) + R * y[4] + self.kt * y[1]      # PI + back-EMF feed-forward
        if e.voltage_limit_v:
            v = min(max(v, -e.voltage_limit_v), e.voltage_limit_v)
        di = (v - R * y[4] - self.kt * y[1]) / L if wc else 0.0
        tc, sigma = e.flexseal_hysteresis_nm, e.flexseal_hysteresis_stiffness_nm_per_rad
        dhyst = sigma * (y[3] - abs(y[3]) * y[5] / tc) if tc else 0.0
        return [dth_m, dw_m, y[3], dw_n, di, dhyst]

    def sample(self, y, i_ref, w, dt):
        """Integrate one held sample, switching stick and slip at the located events."""
        t = 0.0
        y = list(y)
        if not self.e.current_loop_bandwidth_hz:
            y[4] = i_ref                  # an ideal current loop
        if self.mode == 'stuck' and abs(self.net_motor_torque(y)) > self.fs:
            # the held torque changed at the sample: it breaks the motor free
            self.direction = math.copysign(1.0, self.net_motor_torque(y))
            self.mode, y[1] = 'slip', self.direction * 1e-12
        while t < dt:
            def stop_or_break(_, yy, *args):
                if not self.e.coulomb_friction_nm:
                    return 1.0
                if self.mode == 'stuck':
                    return abs(self.net_motor_torque(yy)) - self.fs
                return yy[1]
            stop_or_break.terminal = True
            if self.mode != 'stuck':
                stop_or_break.direction = -self.direction
            sol = solve_ivp(self.rhs, (t, dt), y, method='DOP853', rtol=1e-12, atol=1e-15,
                            max_step=dt / 50, args=(i_ref, w), events=stop_or_break)
            assert sol.t[-1] > t, 'no progress'
            y = list(sol.y[:, -1])
            t = sol.t[-1]
            if sol.status == 1:           # an event: stick, or slip the way the torque pushes
                net = self.net_motor_torque(y)
                if self.mode != 'stuck' and abs(net) <= self.fs:
                    self.mode, y[1] = 'stuck', 0.0
                else:
                    # leaves rest by a rate far below any that matters, so that the restarted
                    # solver does not find the same zero again
                    self.mode, self.direction = 'slip', math.copysign(1.0, net)
                    y[1] = self.direction * 1e-12
        return y


def open_loop_inputs(n=80):
    rng = np.random.default_rng(3)
    torques = np.repeat(rng.uniform(-0.05, 0.05, n // 8), 8)     # held pieces, reversing
    return torques, [10.0 * math.sin(0.3 * k) for k in range(n)]


def run_reference(p, e, torques, ws, dt=1e-3):
    ref = Reference(p, e)
    y = [0.0] * 6
    out = [y]
    for u, w in zip(torques, ws):
        u = min(max(u, -p.torque_limit_nm), p.torque_limit_nm)
        y = ref.sample(y, u / p.torque_constant_nm_per_a, w, dt)
        out.append(y)
    return np.array(out)


def run_plant(p, e, torques, ws, substeps, dt=1e-3):
    plant = EffectsPlant(p, e, dt, substeps)
    out = [list(plant.x) + [plant.current_a, plant.hysteresis_nm]]
    for u, w in zip(torques, ws):
        plant.step(u, w)
        out.append(list(plant.x) + [plant.current_a, plant.hysteresis_nm])
    return np.array(out), plant


def regions_visited(plant):
    """(stop, zone, slip, volt) codes of the regions the plant discretised."""
    out = set()
    for key in plant._cache:
        rest, volt = divmod(key, 3)
        mech, slip = divmod(rest, 4)
        out.add(divmod(mech, 3) + (slip, volt))
    return out


def test_every_effect_off_is_the_papers_exact_plant():
    assert ChannelConfig().effects.all_off
    plant = make_plant(ROBUST, EffectsParams(), 1e-3)
    assert type(plant) is ChannelPlant and plant.params is ROBUST


def test_the_effects_integrator_with_nothing_on_gives_the_exact_plant():
    """The augmented regions reproduce the paper's plant: the same mechanics."""
    torques, ws = open_loop_inputs()
    exact = ChannelPlant(ROBUST, 1e-3)
    ours, _ = run_plant(ROBUST, EffectsParams(), torques, ws, 64)
    nozzle = [0.0] + [exact.step(u, w)[2] for u, w in zip(torques, ws)]
    assert np.max(np.abs(ours[:, 2] - nozzle)) < 1e-14


def test_all_effects_against_an_independent_solver():
    """Every region visited; at the default 64 substeps within 2e-7 rad of the nozzle angle
    of DOP853, and closer with more substeps."""
    torques, ws = open_loop_inputs()
    ref = run_reference(ROBUST, ALL_ON, torques, ws)
    errors = {}
    for substeps in (64, 256):
        ours, plant = run_plant(ROBUST, ALL_ON, torques, ws, substeps)
        errors[substeps] = np.max(np.abs(ours - ref), axis=0)
    assert errors[64][2] < 2e-7 and errors[64][0] < 2e-5      # nozzle, motor angle [rad]
    assert errors[256][2] < errors[64][2] / 10
    visited = regions_visited(plant)
    for i, codes in ((1, {0, 1, 2}), (2, {1, 2, 3}), (3, {0, 1, 2})):   # zone, slip, volt
        assert {r[i] for r in visited} == codes
    assert np.ptp(ref[:, 5]) > 0.1 * ALL_ON.flexseal_hysteresis_nm


def test_backlash_is_a_gap_in_the_deflection_with_the_series_stiffness():
    e = EffectsParams(backlash_rad=0.01, gear_stiffness_nm_per_rad=1000.0)
    plant = make_plant(ActuatorParams(), e, 1e-3)
    assert type(plant) is ChannelPlant                      # still piecewise linear: exact
    half_play = 0.5 * 0.01 * ActuatorParams().screw_lead_m / (2 * math.pi)
    hm = plant.constants.Hm
    x = lambda d: [d / hm, 0.0, 0.0, 0.0]                   # noqa: E731 - motor deflection d
    assert plant.transmitted_torque_nm(x(0.99 * half_play)) == 0.0
    assert plant.transmitted_torque_nm(x(-0.99 * half_play)) == 0.0
    k_series = 1 / (1 / 2e8 + (6e-3 / (2 * math.pi)) ** 2 / 1000.0)
    slope = (plant.transmitted_torque_nm(x(2 * half_play))
             - plant.transmitted_torque_nm(x(1.5 * half_play))) / (0.5 * half_play)
    assert slope == pytest.approx(0.3447 * k_series, rel=1e-9)


def test_dahl_hysteresis_is_rate_independent_and_saturates():
    tc, sigma = 5.0, 2000.0
    one = dahl_torque(0.0, 1e-3, tc, sigma)
    two = dahl_torque(dahl_torque(0.0, 4e-4, tc, sigma), 6e-4, tc, sigma)
    assert one == pytest.approx(two, rel=1e-12)             # any split of a monotone path
    assert dahl_torque(0.0, 1e-9, tc, sigma) == pytest.approx(sigma * 1e-9, rel=1e-6)
    assert dahl_torque(0.0, 1.0, tc, sigma) == pytest.approx(tc)
    back = dahl_torque(tc, -1e-9, tc, sigma)                 # after a reversal: slope 2 sigma
    assert (tc - back) / 1e-9 == pytest.approx(2 * sigma, rel=1e-6)


def test_current_loop_is_first_order_and_the_voltage_limit_slows_it():
    free = EffectsPlant(ActuatorParams(), EffectsParams(current_loop_bandwidth_hz=500.0), 1e-3)
    free.step(0.75)                                         # 10 A
    assert free.current_a == pytest.approx(10.0 * (1 - math.exp(-2 * math.pi * 500 * 1e-3)),
                                           rel=1e-12)
    limited = EffectsPlant(ActuatorParams(), EffectsParams(current_loop_bandwidth_hz=500.0,
                                                           voltage_limit_v=2.0), 1e-3)
    limited.step(0.75)
    assert 0.0 < limited.current_a < 0.5 * free.current_a


def test_friction_holds_the_motor_below_breakaway_and_kt_scales_the_torque():
    e = EffectsParams(coulomb_friction_nm=0.02, static_friction_ratio=1.5,
                      torque_constant_scale=0.9)
    plant = make_plant(ActuatorParams(), e, 1e-3)
    for _ in range(50):
        plant.step(0.029 / 0.9)                             # 0.029 N m < Fs = 0.03 N m
    assert plant.x == [0.0, 0.0, 0.0, 0.0] and plant.motor_stuck
    plant.step(100.0)
    assert plant.last_torque_nm == pytest.approx(0.9 * 1.5)   # the drive's 20 A, a weaker Kt
    assert plant.x[1] > 0.0 and not plant.motor_stuck


def test_hard_stop_holds_and_releases_with_the_effects_on():
    p = ActuatorParams()
    plant = make_plant(p, realistic().effects, 1e-3)
    for _ in range(700):                     # the 26 V limit the motor to 350 rad/s
        plant.step(1.5)
        assert plant.x[2] <= p.nozzle_limit_rad
    assert plant.at_stop == 1 and plant.x[2] == p.nozzle_limit_rad
    for _ in range(300):
        plant.step(-1.5)
    assert plant.x[2] < p.nozzle_limit_rad and plant.at_stop == 0


def test_the_controllers_never_see_the_effects():
    """The same samples give the same commands whatever the plant's effects."""
    from tvc_core.reference import ReferenceSample
    from tvc_core.sensors import SensorSample
    from tvc_core.supervision import SupervisedController
    for kind in ('smc', 'pid'):
        commands = []
        for cfg in (ChannelConfig(), realistic()):
            ctrl = SupervisedController(kind, cfg, 1e-3)
            ctrl.set_reference(ReferenceSample(0.0, 0.01, 0.0, 0.0))
            commands.append([ctrl.step(SensorSample(k * 1e-3, 1e-4 * k, 1e-7 * k)).torque_nm
                             for k in range(200)])
        assert commands[0] == commands[1] and any(commands[0])


def test_the_smc_tuning_for_a_real_ema_lifts_the_bound_that_held_and_nothing_else():
    """config/smc-realistic-ema.yaml: on the realistic plant with 0.035 N m of Coulomb friction
    the step misses the specification with the shipped bounds (the friction estimate sits on
    its 30 N m bound, the motor stuck short) and meets it with the file's; on the paper's robust
    run, where no bound is reached, the file changes nothing, to the bit."""
    from tvc_core.params import apply_overrides
    from tvc_core.report import report_object
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    tuning = str(REALISTIC.parent / 'smc-realistic-ema.yaml')
    sc = scenario('step')
    plants = apply_overrides({'common': {'effects': {'coulomb_friction_nm': 0.035}}},
                             apply_overrides_file(str(REALISTIC), sc.channels))
    tuned = apply_overrides_file(tuning, sc.channels)
    assert {name: (cfg.smc.friction_bound_nm, cfg.smc.gamma1_bound_nm)
            for name, cfg in tuned.items()} == {'pitch': (100.0, 100.0), 'yaw': (100.0, 100.0)}
    for name, cfg in tuned.items():         # the two bounds, and nothing else, changed
        shipped = sc.channels[name].smc
        assert dataclasses.replace(cfg, smc=dataclasses.replace(
            cfg.smc, friction_bound_nm=shipped.friction_bound_nm,
            gamma1_bound_nm=shipped.gamma1_bound_nm)) == sc.channels[name]
    verdicts = []
    for controllers in (sc.channels, tuned):
        run = simulate(controllers, plant_configs=plants, duration_s=1.0,
                       literal_gains=sc.literal_gains)
        verdicts.append((report_object({}, run.channels, 'step')['spec_met'],
                         float(np.abs(run.channels['pitch'].adaptive).max())))
    assert verdicts[0] == (False, 30.0) and verdicts[1][0] and verdicts[1][1] > 30.0
    robust = scenario('robust')
    a, b = (simulate(c, duration_s=4.0).channels['pitch'] for c in
            (robust.channels, apply_overrides_file(tuning, robust.channels)))
    assert np.array_equal(a.command_nm, b.command_nm) and np.array_equal(a.state, b.state)


def test_voltage_limit_without_a_current_loop_is_refused():
    with pytest.raises(ParameterError, match=r'^effects\.voltage_limit_v = 24\.0: needs'):
        from_mapping(ChannelConfig, {'effects': {'voltage_limit_v': 24.0}})


if __name__ == '__main__':
    # docs/realistic-ema.md's figures: each effect alone and all together against DOP853,
    # 80 samples
    torques, ws = open_loop_inputs()
    cases = {'Kt scale 0.9': dict(torque_constant_scale=0.9),
             'current loop 800 Hz': dict(current_loop_bandwidth_hz=800.0),
             'with 0.8 V voltage limit': dict(current_loop_bandwidth_hz=800.0,
                                              voltage_limit_v=0.8),
             'Coulomb only': dict(coulomb_friction_nm=0.02, static_friction_ratio=1.0),
             'Coulomb + Stribeck': dict(coulomb_friction_nm=0.02),
             'backlash + gear stiffness': dict(backlash_rad=2e-3,
                                               gear_stiffness_nm_per_rad=300.0),
             'Dahl hysteresis': dict(flexseal_hysteresis_nm=5.0,
                                     flexseal_hysteresis_stiffness_nm_per_rad=2e4),
             'all of them (ALL_ON)': dataclasses.asdict(ALL_ON)}
    print('| effects on the robust actuator | substeps | max nozzle angle error [rad] | '
          'max motor angle error [rad] | max current error [A] |')
    print('|---|---|---|---|---|')
    for label, kw in cases.items():
        e = EffectsParams(**kw)
        ref = run_reference(ROBUST, e, torques, ws)
        for substeps in (16, 64, 256, 1024):
            ours, _ = run_plant(ROBUST, e, torques, ws, substeps)
            err = np.max(np.abs(ours - ref), axis=0)
            print(f'| {label} | {substeps} | {err[2]:.2g} | {err[0]:.2g} | {err[4]:.2g} |')
