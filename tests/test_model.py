"""Plant: modes, exact integration against an independent solver, hard stop, saturation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tvc_core.model import ChannelPlant, deadzone, disturbance_torque
from tvc_core.params import ActuatorParams, DisturbanceParams

ROBUST = ActuatorParams(deadzone_upper_nm=20.0, deadzone_lower_nm=-15.0)


def test_deadzone_eq4():
    assert deadzone(25.0, 20.0, -15.0) == 5.0
    assert deadzone(10.0, 20.0, -15.0) == 0.0
    assert deadzone(-20.0, 20.0, -15.0) == -5.0
    assert deadzone(3.0, 0.0, 0.0) == 3.0


def test_disturbance_window():
    p = DisturbanceParams(amplitude_nm=10.0, frequency_hz=1 / (2 * math.pi), start_s=5.0,
                          end_s=10.0)
    assert disturbance_torque(4.99, p) == 0.0
    assert disturbance_torque(7.0, p) == pytest.approx(10 * math.sin(7.0))
    assert disturbance_torque(10.01, p) == 0.0


def test_structural_mode_315_hz():
    plant = ChannelPlant(ActuatorParams(), 1e-3)
    A, _ = plant._continuous(0)
    ev = np.linalg.eigvals(A)
    osc = ev[np.abs(ev.imag) > 0][0]
    assert abs(osc) / (2 * math.pi) == pytest.approx(315.0, abs=2.0)
    assert -osc.real / abs(osc) == pytest.approx(0.006, abs=0.001)


def reference_solution(params, x0, torques, dt, w_of_t):
    """Integrate the continuous model with a tight-tolerance solver, sample by sample."""
    plant = ChannelPlant(params, dt)
    x = list(x0)
    out = [x]
    for k, u in enumerate(torques):
        sol = solve_ivp(lambda t, y: plant.derivatives(y, u, w_of_t(k)), (0.0, dt), x,
                        method='DOP853', rtol=1e-12, atol=1e-15, max_step=dt / 50)
        x = list(sol.y[:, -1])
        out.append(x)
    return np.array(out)


def open_loop(params, substeps):
    dt = 1e-3
    rng = np.random.default_rng(3)
    torques = np.repeat(rng.uniform(-0.05, 0.05, 10), 8)      # held pieces, reversing
    w = lambda k: 10.0 * math.sin(0.3 * k)                     # noqa: E731
    ref = reference_solution(params, [0.0] * 4, torques, dt, w)
    plant = ChannelPlant(params, dt, substeps=substeps)
    ours = [list(plant.x)]
    for k, u in enumerate(torques):
        ours.append(list(plant.step(u, w(k))))
    return ref, np.array(ours), plant


def test_linear_plant_is_integrated_exactly():
    """No dead-zone: one matrix exponential per sample, within 1e-10 rad of DOP853."""
    ref, ours, _ = open_loop(ActuatorParams(), 2)
    assert np.max(np.abs(ref[:, 2] - ours[:, 2])) < 1e-10
    assert np.max(np.abs(ref[:, 0] - ours[:, 0])) < 1e-7


def test_deadzone_plant_converges_to_an_independent_solver():
    """Dead-zone crossings both ways: the default 64 substeps are within 1e-7 rad of DOP853,
    and the error falls as the substeps grow."""
    errors = []
    for substeps in (16, 64, 256):
        ref, ours, plant = open_loop(ROBUST, substeps)
        errors.append(np.max(np.abs(ref[:, 2] - ours[:, 2])))
    assert errors[1] < 1e-7
    assert errors[0] > errors[1] > errors[2]
    tl = [plant.shaft_torque_nm(x) for x in ours]
    assert min(tl) < -15.0 and max(tl) > 20.0, 'the run must cross the dead-zone both ways'


def rerun(params, torques, w, dt, split):
    """Integrate recorded inputs with sample period dt, each sample split in ``split``."""
    plant = ChannelPlant(params, dt / split)
    nozzle = [0.0]
    for u, wk in zip(torques, w):
        for _ in range(split):
            plant.step(u, wk)
        nozzle.append(plant.x[2])
    return np.array(nozzle)


@pytest.mark.parametrize('name', ['sine', 'robust'])
def test_halving_the_step_changes_a_20s_run_by_less_than_1e_4_deg(scenario_runs, name):
    run = scenario_runs(name).channels['pitch']
    params = ROBUST if name == 'robust' else ActuatorParams()
    full = rerun(params, run.applied_nm, run.disturbance_nm, 1e-3, 1)
    half = rerun(params, run.applied_nm, run.disturbance_nm, 1e-3, 2)
    assert len(full) > 20000
    assert np.max(np.abs(np.degrees(full - half))) < 1e-4
    # and the re-integration reproduces the closed-loop run itself
    assert np.max(np.abs(full[:-1] - run.state[:, 2])) < 1e-9


def test_substeps_do_not_change_the_closed_loop(scenario_runs):
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    sc = scenario('robust')
    a = simulate(sc.channels, duration_s=20.0, substeps=32)
    b = simulate(sc.channels, duration_s=20.0, substeps=64)
    diff = a.channels['pitch'].state[:, 2] - b.channels['pitch'].state[:, 2]
    assert np.max(np.abs(np.degrees(diff))) < 1e-4


def test_hard_stop_holds_and_releases():
    p = ActuatorParams()
    plant = ChannelPlant(p, 1e-3)
    for _ in range(400):
        plant.step(1.5)                        # full torque towards +limit
        assert plant.x[2] <= p.nozzle_limit_rad
    assert plant.at_stop == 1 and plant.stop_hits >= 1
    assert plant.x[2] == p.nozzle_limit_rad and plant.x[3] == 0.0
    for _ in range(400):
        plant.step(-1.5)
        assert abs(plant.x[2]) <= p.nozzle_limit_rad
    assert plant.x[2] < p.nozzle_limit_rad     # released and moving back


def test_torque_is_saturated_and_non_finite_commands_are_dropped():
    plant = ChannelPlant(ActuatorParams(), 1e-3)
    plant.step(100.0)
    assert plant.last_torque_nm == 1.5
    plant.step(-100.0)
    assert plant.last_torque_nm == -1.5
    plant.step(math.nan)
    assert plant.last_torque_nm == 0.0
    assert all(math.isfinite(v) for v in plant.x)


def test_invalid_construction():
    with pytest.raises(ValueError, match='dt'):
        ChannelPlant(ActuatorParams(), 0.0)
    with pytest.raises(ValueError, match='substeps'):
        ChannelPlant(ActuatorParams(), 1e-3, substeps=1)
