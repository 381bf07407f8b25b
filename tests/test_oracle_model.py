"""The plant against the model equations written out here (tvc_core.model).

The right-hand side below is eqs. (4) and (8)-(15) as docs/model.md and the paper state them,
with Table II's values typed in as numbers: it shares no code with
``ChannelPlant`` (not even ``derivatives()``). scipy's DOP853 integrates it; the plant's exact
matrix-exponential steps must land on the same trajectory.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tvc_core.model import ChannelPlant, PlantState
from tvc_core.params import ActuatorParams

JM, VM, NG, ETA_M, LB, H, KR, JN, VN = 1.78e-5, 1.0e-3, 3.0, 0.85, 6.0e-3, 0.3447, 2.0e8, 9.2, 55.0
N = LB / (2 * math.pi * NG * H * ETA_M)           # (10)
HM = LB / (2 * math.pi * NG)                       # (13)
U_MAX = 1.5                                        # 20 A x 0.075 N m/A
LIMIT = math.radians(10.0)
DT = 1e-3


def deadzone(v, upper, lower):
    """D(v) of eq. (4)."""
    return v - upper if v >= upper else (v - lower if v <= lower else 0.0)


def rhs(x, u, w, bn, upper, lower):
    """Eqs. (8)-(15): Jm th_m'' = u - N D(Tl) - Vm th_m', Jn th_n'' = D(Tl) - Fn - w."""
    th_m, w_m, th_n, w_n = x
    u = min(max(u, -U_MAX), U_MAX)
    tl = H * KR * (HM * th_m - H * th_n)            # (11), (14), (15): x_m = Hm th_m, x_n = H th_n
    d = deadzone(tl, upper, lower)                  # (4)
    fn = VN * w_n + bn * th_n                       # (12)
    return [w_m, (u - N * d - VM * w_m) / JM, w_n, (d - fn - w) / JN]


def reference(x0, torques, disturbances, bn, upper=0.0, lower=0.0):
    x, out = list(x0), [list(x0)]
    for u, w in zip(torques, disturbances):
        sol = solve_ivp(lambda t, y: rhs(y, u, w, bn, upper, lower), (0.0, DT), x,
                        method='DOP853', rtol=1e-12, atol=1e-15, max_step=DT / 50)
        x = list(sol.y[:, -1])
        out.append(x)
    return np.array(out)


def plant_run(params, x0, torques, disturbances):
    plant = ChannelPlant(params, DT)
    plant.x = list(x0)
    out = [list(x0)]
    for u, w in zip(torques, disturbances):
        out.append(list(plant.step(u, w)))
    return np.array(out), plant


INPUTS = np.repeat(np.random.default_rng(11).uniform(-0.06, 0.06, 8), 6)
WIND = 8.0 * np.sin(0.25 * np.arange(len(INPUTS)))


def test_linear_plant_follows_the_equations():
    """Bn = 5 N m/rad, no dead-zone, a disturbance: to 1e-10 rad of nozzle angle."""
    x0 = [0.02, 1.0, 0.02 * HM / H, 0.0]
    ref = reference(x0, INPUTS, WIND, bn=5.0)
    ours, plant = plant_run(ActuatorParams(nozzle_stiffness_nm_per_rad=5.0), x0, INPUTS, WIND)
    assert np.max(np.abs(ours[:, 2] - ref[:, 2])) < 1e-10
    assert np.max(np.abs(ours[:, 0] - ref[:, 0])) < 1e-8
    assert np.max(np.abs(ours[:, 3] - ref[:, 3])) < 1e-7
    assert np.max(np.abs(ref[:, 2])) > 1e-5           # it moved


@pytest.mark.parametrize('upper, lower', [(20.0, -15.0), (0.5, 0.0), (0.0, -15.0)])
def test_deadzone_plant_follows_the_equations_across_both_edges(upper, lower):
    """U+ = 20, U- = -15 N m (the robust scenario), and a dead-zone on one side only (the
    other edge at 0): the shaft torque crosses both edges."""
    x0 = [0.0, 0.0, 0.0, 0.0]
    ref = reference(x0, INPUTS, WIND, bn=5.0, upper=upper, lower=lower)
    params = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=upper,
                            deadzone_lower_nm=lower)
    ours, _ = plant_run(params, x0, INPUTS, WIND)
    tl = H * KR * (HM * ref[:, 0] - H * ref[:, 2])
    assert tl.max() > upper and tl.min() < lower, 'the run must cross both edges'
    assert np.max(np.abs(ours[:, 2] - ref[:, 2])) < 1e-7
    assert np.max(np.abs(ours[:, 0] - ref[:, 0])) < 1e-5        # of a motor angle of 0.5 rad


@pytest.mark.parametrize('tl0', [25.0, -19.0, 10.0])
def test_a_preloaded_shaft_pushes_the_nozzle_by_its_torque_past_the_gap(tl0):
    """Shaft torque Tl0 held by the initial state: over 10 us (the shaft mode is at 315 Hz)
    the nozzle starts with the acceleration D(Tl0) / Jn of eq. (4)."""
    upper, lower, h = 20.0, -15.0, 1e-5
    plant = ChannelPlant(ActuatorParams(nozzle_stiffness_nm_per_rad=0.0, deadzone_upper_nm=upper,
                                        deadzone_lower_nm=lower), h)
    plant.x = [tl0 / (H * KR * HM), 0.0, 0.0, 0.0]
    plant.step(0.0)
    acc = deadzone(tl0, upper, lower) / JN
    assert plant.x[2] == pytest.approx(0.5 * acc * h * h, rel=1e-3, abs=1e-18)
    assert plant.x[3] == pytest.approx(acc * h, rel=1e-3, abs=1e-18)


@pytest.mark.parametrize('sign', [1, -1])
def test_torque_is_held_at_its_limit_by_the_plant(sign):
    """A command of +-10 N m drives the plant as +-1.5 N m does, no more."""
    x0 = [0.0] * 4
    big, plant = plant_run(ActuatorParams(), x0, [sign * 10.0] * 20, [0.0] * 20)
    limit, _ = plant_run(ActuatorParams(), x0, [sign * U_MAX] * 20, [0.0] * 20)
    assert np.array_equal(big, limit)
    assert plant.last_torque_nm == sign * U_MAX
    ref = reference(x0, [sign * U_MAX] * 20, [0.0] * 20, bn=5.0)
    assert np.max(np.abs(limit[:, 2] - ref[:, 2])) < 1e-9


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_a_non_finite_torque_is_applied_as_zero(bad):
    """A drive refuses a non-finite set-point: the sample runs as with 0 N m (a moving motor
    shows the difference)."""
    plant, twin = ChannelPlant(ActuatorParams(), DT), ChannelPlant(ActuatorParams(), DT)
    plant.x, twin.x = [0.01, 5.0, 0.0, 0.0], [0.01, 5.0, 0.0, 0.0]
    plant.step(bad)
    twin.step(0.0)
    assert plant.x == twin.x and plant.last_torque_nm == 0.0


@pytest.mark.parametrize('upper', [0.0, 20.0])      # the plant without a dead-zone, and with one
def test_a_new_plant_rests_at_zero_and_its_time_advances_a_period_a_step(upper):
    plant = ChannelPlant(ActuatorParams(deadzone_upper_nm=upper), DT)
    assert plant.x == [0.0] * 4 and plant.state == PlantState() and plant.t == 0.0
    assert (plant.at_stop, plant.stop_hits, plant.last_torque_nm) == (0, 0, 0.0)
    for k in range(1, 6):
        plant.step(0.3)
        assert plant.t == pytest.approx(k * DT, rel=1e-12, abs=0.0)


@pytest.mark.parametrize('side', [1, -1])
def test_the_hard_stop_is_inelastic_and_counted(side):
    """Full torque towards +-10 deg: the nozzle never passes the limit, rests on it with no
    rate, and every arrival on it is counted (the ringing shaft lifts it off now and then, at
    times within one sample: the count can exceed the arrivals seen between samples)."""
    plant = ChannelPlant(ActuatorParams(), DT)
    arrivals, previous = 0, 0.0
    for _ in range(600):
        plant.step(side * U_MAX)
        assert side * plant.x[2] <= LIMIT
        if side * plant.x[2] == LIMIT:
            assert plant.x[3] == 0.0
            arrivals += side * previous < LIMIT
        previous = plant.x[2]
    assert plant.stop_hits >= arrivals >= 2 and plant.at_stop == side
    assert plant.x[2] == side * LIMIT and plant.x[3] == 0.0
    hits = plant.stop_hits
    for _ in range(200):
        plant.step(-side * U_MAX)
        assert side * plant.x[2] >= -LIMIT
    assert plant.at_stop == 0 and side * plant.x[2] < LIMIT - 1e-4
    assert plant.stop_hits == hits                     # leaving the stop is no contact
    plant.reset()
    assert plant.stop_hits == 0 and plant.x == [0.0] * 4 and plant.t == 0.0


def test_a_disturbance_holds_the_nozzle_on_the_stop_only_while_it_presses():
    plant = ChannelPlant(ActuatorParams(), DT)
    plant.x = [LIMIT * H / HM, 0.0, LIMIT, 0.0]        # at the stop, shaft relaxed
    plant.at_stop = 1
    plant.step(0.0, -20.0)                             # w < 0 pushes the nozzle up: stays
    assert plant.at_stop == 1 and plant.x[2] == LIMIT
    plant.step(0.0, 20.0)                              # and now away from it
    assert plant.at_stop == 0 and plant.x[2] < LIMIT


def test_shaft_mode_of_the_equations_is_315_hz_with_damping_0006():
    """Linearise the typed-in equations (Bn = 5): the structural pair of docs/model.md."""
    eps = 1e-9
    A = np.zeros((4, 4))
    for j in range(4):
        x = np.zeros(4)
        x[j] = eps
        A[:, j] = np.array(rhs(x, 0.0, 0.0, 5.0, 0.0, 0.0)) / eps
    ev = np.linalg.eigvals(A)
    osc = ev[np.argmax(np.abs(ev.imag))]
    assert abs(osc) / (2 * math.pi) == pytest.approx(315.0, abs=2.0)
    assert -osc.real / abs(osc) == pytest.approx(0.006, abs=0.001)
    plant = ChannelPlant(ActuatorParams(), DT)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(plant._continuous(0)[0])),
                       np.sort_complex(ev), rtol=1e-6, atol=1e-6)


def test_the_disturbance_is_a_sine_on_its_closed_window():
    from tvc_core.model import disturbance_torque
    from tvc_core.params import DisturbanceParams
    p = DisturbanceParams(amplitude_nm=1.0, frequency_hz=0.3, phase_rad=0.4, start_s=2.0,
                          end_s=4.0)
    w = lambda t: math.sin(2 * math.pi * 0.3 * t + 0.4)        # noqa: E731
    for t in (2.0, 3.1, 4.0):                                  # the window's ends included
        assert disturbance_torque(t, p) == pytest.approx(w(t), rel=1e-12), t
    assert disturbance_torque(1.999, p) == 0.0 and disturbance_torque(4.001, p) == 0.0


def test_a_plant_reports_on_its_own_state_and_resets_whole():
    plant = ChannelPlant(ActuatorParams(nozzle_stiffness_nm_per_rad=5.0), DT)
    plant.x = [0.0, 0.0, 0.01, 0.2]
    assert plant.friction_nm() == pytest.approx(VN * 0.2 + 5.0 * 0.01)
    assert plant.shaft_torque_nm() == pytest.approx(H * KR * (-H * 0.01))
    plant.at_stop, plant.last_torque_nm = 1, 1.2
    plant.reset()
    assert (plant.at_stop, plant.last_torque_nm, plant.stop_hits) == (0, 0.0, 0)


def test_the_fast_zone_prediction_is_the_zone_of_the_full_step():
    """_zone_after (the dead-zone region after a step, from the two angles alone) is an
    economy of the integrator: it must agree with the region of the state the step gives."""
    params = ActuatorParams(deadzone_upper_nm=20.0, deadzone_lower_nm=-15.0)
    plant = ChannelPlant(params, DT)
    rng = np.random.default_rng(5)
    zones = set()
    for _ in range(300):
        tl = rng.uniform(-40.0, 45.0)
        x = [tl / (H * KR * HM), rng.uniform(-30, 30), 0.0, rng.uniform(-0.05, 0.05)]
        u, w = rng.uniform(-1.5, 1.5), rng.uniform(-10, 10)
        for level in range(3):
            mats = plant._levels[level][plant._zone(x)]
            assert plant._zone_after(mats, x, u, w) == plant._zone(plant._apply(mats, x, u, w))
        zones.add(plant._zone(x))
    assert zones == {0, 1, 2}


def test_the_derived_constants_and_the_plant_s_own_functions_follow_the_equations():
    from tvc_core.model import ActuatorConstants, deadzone as plant_deadzone
    d = ActuatorConstants.of(ActuatorParams())
    assert (d.N, d.Hm, d.H) == pytest.approx((N, HM, H), rel=1e-12)
    assert d.nozzle_per_motor_rad == pytest.approx(HM / H, rel=1e-12)
    assert d.J_eq == pytest.approx(JM + N * JN * HM / H, rel=1e-12)
    assert d.nozzle_stiffness == pytest.approx(H * H * KR, rel=1e-12)
    for v in (25.0, 20.0, 19.0, 0.0, -15.0, -16.5):
        assert plant_deadzone(v, 20.0, -15.0) == deadzone(v, 20.0, -15.0), v
    plant = ChannelPlant(ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=20.0,
                                        deadzone_lower_nm=-15.0), DT)
    rng = np.random.default_rng(9)
    states = np.column_stack([rng.uniform(-40, 45, 50) / (H * KR * HM), rng.uniform(-9, 9, 50),
                              rng.uniform(-1e-4, 1e-4, 50), rng.uniform(-0.1, 0.1, 50)])
    tl = H * KR * (HM * states[:, 0] - H * states[:, 2])
    assert np.allclose(plant.shaft_torque_nm(states.T), tl, rtol=1e-12)   # variables as rows
    assert np.allclose(plant.transmitted_torque_nm(states.T),
                       [deadzone(v, 20.0, -15.0) for v in tl], rtol=1e-12, atol=1e-9)
    for x in states[:10]:
        x = list(x)
        assert plant.transmitted_torque_nm(x) == pytest.approx(
            deadzone(H * KR * (HM * x[0] - H * x[2]), 20.0, -15.0), rel=1e-12, abs=1e-9)
        for u, w in ((0.7, 3.0), (-9.0, -2.0)):                  # -9 N m: held at -1.5
            assert plant.derivatives(x, u, w) == pytest.approx(
                rhs(x, u, w, 5.0, 20.0, -15.0), rel=1e-9, abs=1e-9)


def test_the_plant_checks_its_period_and_refines_to_64_pieces_by_default():
    assert ChannelPlant(ActuatorParams(), DT)._finest == 6
    for bad in (0.0, -1e-3, math.inf, math.nan):
        with pytest.raises(ValueError, match='must be a positive, finite sample period'):
            ChannelPlant(ActuatorParams(), bad)


def test_substeps_are_rounded_up_to_a_power_of_two_from_2_on():
    """`tvc sim --substeps` takes 2..4096: 2 is halving once, 3 and 4 twice, 65 seven times."""
    for substeps, halvings in ((2, 1), (3, 2), (4, 2), (64, 6), (65, 7)):
        assert ChannelPlant(ActuatorParams(), DT, substeps)._finest == halvings, substeps
    for bad in (1, 0, -4):
        with pytest.raises(ValueError, match=rf'^substeps = {bad}: must be >= 2 \(it is rounded '
                                             r'up to a power of two\)$'):
            ChannelPlant(ActuatorParams(), DT, bad)


@pytest.mark.parametrize('side', [1, -1])
def test_a_coasting_nozzle_meets_each_stop_once_and_rests_on_it(side):
    """Little shaft coupling (a dead-zone of +-1e4 N m, its widest; the motor at rest, Tl
    passes the edge by at most 2.4e3 N m): the nozzle coasts at its own inertia and friction
    into the stop, stops dead there, and its spring Bn pulls it off again -- one contact."""
    params = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=1e4,
                            deadzone_lower_nm=-1e4)
    plant = ChannelPlant(params, DT)
    angle = side * math.radians(9.9)
    plant.x = [angle * H / HM, 0.0, angle, side * 0.2]            # the shaft relaxed
    seen = []
    for _ in range(200):
        plant.step(0.0)
        seen.append(plant.x[2])
        assert abs(plant.x[2]) <= LIMIT
    assert plant.stop_hits == 1
    assert max(side * a for a in seen) > LIMIT - 1e-6           # it got there
    assert plant.at_stop == 0 and abs(plant.x[2]) < LIMIT         # and was pulled off


def test_the_stop_rules_at_their_edges():
    plant = ChannelPlant(ActuatorParams(), DT)
    for side in (1, -1):
        plant.reset()
        x = plant._enforce_stop([1.0, 2.0, side * LIMIT, side * 0.1])   # arriving exactly
        assert x == [1.0, 2.0, side * LIMIT, 0.0] and plant.at_stop == side
        assert plant.stop_hits == 1
        plant.reset()
        x = plant._enforce_stop([1.0, 2.0, side * LIMIT, -side * 0.1])  # leaving exactly
        assert x == [1.0, 2.0, side * LIMIT, -side * 0.1] and plant.at_stop == 0
        x = plant._enforce_stop([1.0, 2.0, side * 1.0001 * LIMIT, -side * 0.1])   # beyond
        assert x == [1.0, 2.0, side * LIMIT, 0.0] and plant.stop_hits == 1
        assert plant._enforce_stop([0.0, 0.0, 0.0, 5.0]) == [0.0, 0.0, side * LIMIT, 0.0]


@pytest.mark.parametrize('side', [1, -1])
def test_the_nozzle_stays_on_a_stop_while_the_net_torque_presses_it_there(side):
    """On the stop the net torque is D(Tl) - Bn th_n - w. With Bn th_n = 0.87 N m pulling off,
    a disturbance pressing with 1.5 N m holds it; one pressing with 0.5 N m does not."""
    params = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=1e4,
                            deadzone_lower_nm=-1e4)
    for w, stays in ((-1.5, True), (-0.5, False)):
        plant = ChannelPlant(params, DT)
        plant.x = [side * LIMIT * H / HM, 0.0, side * LIMIT, 0.0]   # the shaft relaxed
        plant.at_stop = side
        plant.step(0.0, side * w)
        assert (plant.at_stop == side) is stays, (side, w)
        assert (plant.x[2] == side * LIMIT) is stays
        assert plant.stop_hits == 0                 # resting on it, or leaving it, is no contact


def on_stop_reference(side, u, w, tl0, bn, dt, steps):
    """The nozzle held on the stop at side * LIMIT from rest, the shaft preloaded to Tl0 and the
    motor at rest: eq. (8) with th_n = +-limit (the nozzle rows vanish) until the net torque
    D(Tl) - Bn th_n - w stops pressing it there (no dead-zone: D(Tl) = Tl), then eqs. (8)-(15)
    free. The state at time t, the motor angle it starts at, and the time it leaves (or None)."""
    lim = side * LIMIT

    def pinned(t, y):
        tl = H * KR * (HM * y[0] - H * lim)
        return [y[1], (u - N * tl - VM * y[1]) / JM]

    def pressing(t, y):
        return side * (H * KR * (HM * y[0] - H * lim) - bn * lim - w)
    pressing.terminal = True

    th0 = (tl0 / (H * KR) + H * lim) / HM
    end = steps * dt
    on = solve_ivp(pinned, (0.0, end), [th0, 0.0], method='DOP853', rtol=1e-12, atol=1e-15,
                   max_step=dt / 50, events=pressing, dense_output=True)
    leaves = on.t_events[0][0] if on.t_events[0].size else None
    if leaves is None:
        return (lambda t: [*on.sol(t), lim, 0.0]), th0, None
    off = solve_ivp(lambda t, y: rhs(y, u, w, bn, 0.0, 0.0), (leaves, end),
                    [*on.y[:, -1], lim, 0.0], method='DOP853', rtol=1e-12, atol=1e-15,
                    max_step=dt / 50, dense_output=True)
    return (lambda t: [*on.sol(t), lim, 0.0] if t <= leaves else list(off.sol(t))), th0, leaves


@pytest.mark.parametrize('side', [1, -1])
@pytest.mark.parametrize('u, tl0, leaves_ms', [(1.5, 30.0, None), (-1.5, 25.0, 0.161),
                                               (-1.5, 6300.0, 1.217)])
@pytest.mark.parametrize('dt', [DT, DT / 4])
def test_on_a_stop_the_motor_follows_eq_8_and_the_nozzle_leaves_when_the_net_torque_does(
        side, u, tl0, leaves_ms, dt):
    """Pressed on by the motor (+1.5 N m), the nozzle stays pinned and only the motor moves
    (to 1e-10 rad of the reference); pulled off (-1.5 N m), it leaves in the sample in which
    D(Tl) - Bn th_n - w passes zero (at 0.16 or 1.22 ms, well inside a sample of 1 ms and of
    0.25 ms) and follows the free equations from there: to 2e-8 rad of nozzle angle (the plant
    finds the instant to within dt / 64)."""
    bn, steps = 5.0, round(0.01 / dt)
    at, th0, leaves = on_stop_reference(side, side * u, 0.0, side * tl0, bn, dt, steps)
    if leaves_ms is None:
        assert leaves is None
        leaves_in = steps + 1
    else:
        assert leaves == pytest.approx(leaves_ms * 1e-3, abs=1e-6)
        leaves_in = math.ceil(leaves / dt)                 # the sample it leaves in
        assert 0.1 < leaves / dt - (leaves_in - 1) < 0.9      # well inside it
    plant = ChannelPlant(ActuatorParams(nozzle_stiffness_nm_per_rad=bn), dt)
    plant.x, plant.at_stop = [th0, 0.0, side * LIMIT, 0.0], side
    for k in range(1, steps + 1):
        plant.step(side * u)
        ref = at(k * dt)
        on = k < leaves_in
        assert plant.at_stop == (side if on else 0), k
        if on:
            assert plant.x[2:] == [side * LIMIT, 0.0]
            assert plant.x[0] == pytest.approx(ref[0], rel=0.0, abs=1e-10), k
            assert plant.x[1] == pytest.approx(ref[1], rel=0.0, abs=1e-6), k
        else:
            assert side * plant.x[2] < LIMIT
            assert plant.x[2] == pytest.approx(ref[2], rel=0.0, abs=2e-8), k
            assert plant.x[3] == pytest.approx(ref[3], rel=0.0, abs=1e-5), k
    assert plant.stop_hits == 0


def test_in_the_gap_the_nozzle_moves_on_its_own_and_the_motor_only_against_its_damping():
    """A dead-zone of +-1e4 N m (its widest) and the shaft relaxed, both ends moving together:
    D(Tl) = 0, so the nozzle is a mass on its friction Bn, Vn and the disturbance, and the
    motor is driven by u against Vm alone -- for the 10 ms that Tl takes to come near an edge
    (the shaft is stiff: 1e4 N m is 4e-4 rad of nozzle against the motor)."""
    upper, lower, steps = 1e4, -1e4, 10
    x0 = [0.1 * H / HM, 0.02 * H / HM, 0.1, 0.02]
    torques, wind = INPUTS[:steps], WIND[:steps] + 3.0
    ref = reference(x0, torques, wind, bn=5.0, upper=upper, lower=lower)
    tl = H * KR * (HM * ref[:, 0] - H * ref[:, 2])
    assert np.max(np.abs(tl)) < 0.5 * upper                   # in the gap all the way
    params = ActuatorParams(nozzle_stiffness_nm_per_rad=5.0, deadzone_upper_nm=upper,
                            deadzone_lower_nm=lower)
    ours, _ = plant_run(params, x0, torques, wind)
    assert np.max(np.abs(ours[:, 2] - ref[:, 2])) < 1e-12
    assert np.max(np.abs(ours[:, 3] - ref[:, 3])) < 1e-10
    assert np.max(np.abs(ours[:, 0] - ref[:, 0])) < 1e-10
    assert np.max(np.abs(ref[:, 2] - 0.1)) > 1e-4           # it moved


def test_the_fast_zone_prediction_holds_next_to_the_edges_and_with_the_nozzle_deflected():
    """As above, for states whose step ends within 0.5 N m of an edge (the motor angle chosen
    for it, the step being linear in it), with the nozzle anywhere within the stops."""
    params = ActuatorParams(deadzone_upper_nm=20.0, deadzone_lower_nm=-15.0)
    plant = ChannelPlant(params, DT)
    rng = np.random.default_rng(7)

    def tl_after(mats, x, u, w):
        y = plant._apply(mats, x, u, w)
        return H * KR * (HM * y[0] - H * y[2])

    sides = set()
    for _ in range(300):
        x = [rng.uniform(-0.002, 0.002), rng.uniform(-30, 30), rng.uniform(-0.15, 0.15),
             rng.uniform(-0.05, 0.05)]
        x[0] += H * x[2] / HM                          # about the relaxed shaft
        u, w = rng.uniform(-1.5, 1.5), rng.uniform(-10, 10)
        for level in range(3):
            mats = plant._levels[level][plant._zone(x)]
            slope = tl_after(mats, [x[0] + 1e-6, *x[1:]], u, w) - tl_after(mats, x, u, w)
            target = rng.choice([20.0, -15.0]) + rng.uniform(-0.5, 0.5)
            y = [x[0] + 1e-6 * (target - tl_after(mats, x, u, w)) / slope, *x[1:]]
            mats = plant._levels[level][plant._zone(y)]
            zone = plant._zone(plant._apply(mats, y, u, w))
            assert plant._zone_after(mats, y, u, w) == zone
            sides.add(zone)
    assert sides == {0, 1, 2}


def test_a_sample_in_one_region_is_one_matrix_product_and_only_a_crossing_is_refined():
    """The economy _integrate's docstring promises (the plant runs in the rig's 1 kHz loop): a
    free sample that stays in its region is one product of the exact matrices -- so is every
    free sample of a plant without a dead-zone, whatever Tl does -- and a sample that crosses
    one edge of the dead-zone is refined around the crossing only: two products per halving
    (a half kept, a half halved again) and the last piece, not all 64 pieces."""
    products = []

    def counting(plant):
        apply = plant._apply
        plant._apply = lambda *args: products.append(1) or apply(*args)
        return plant

    def step(plant, tl, rate, u):
        plant.x = [tl / (H * KR * HM), rate, 0.0, 0.0]    # the nozzle at 0, at rest
        products.clear()
        before = plant.shaft_torque_nm()
        plant.step(u)
        return before, plant.shaft_torque_nm(), len(products)

    plain = counting(ChannelPlant(ActuatorParams(), DT))
    for tl, u in ((25.0, 0.0), (0.0, -1.5)):
        before, after, n = step(plain, tl, 0.0, u)
        assert after < 0.0 <= before and n == 1, (tl, u)          # Tl changed sign: no matter
    edges = counting(ChannelPlant(ActuatorParams(deadzone_upper_nm=20.0,
                                                 deadzone_lower_nm=-15.0), DT))
    for tl, u in ((2.5, 0.0), (334.0, 1.0), (-329.0, -1.0)):     # the gap, beyond either edge
        before, after, n = step(edges, tl, 0.0, u)
        assert edges._zone_of(before) == edges._zone_of(after) and n == 1, tl
    for tl, rate in ((5.0, 30.0), (5.0, -30.0)):                 # into either engaged zone
        before, after, n = step(edges, tl, rate, 0.0)
        assert edges._zone_of(before) == 1 != edges._zone_of(after)
        assert n == 2 * edges._finest + 1, rate
