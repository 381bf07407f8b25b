"""The control laws against their equations, on states computed by hand (tvc_core.controllers).

Every expected value is written out here from docs/controller.md's equations (21)-(26) of the
reduced law, the observer, the fuzzy system (16)-(18) and the PID, with the Table II constants
typed in as numbers (docs/model.md): nothing is taken from the objects under test but
the torque and the internals they return. The states are chosen so that every term of the law
moves the torque by far more than the tolerance, so a term that goes missing fails here.
"""

import math

import numpy as np
import pytest

from tvc_core.controllers import MotorObserver, PidController, SlidingModeController
from tvc_core.model import ActuatorConstants
from tvc_core.params import ActuatorParams, PidGains, SmcGains
from tvc_core.sensors import SensorSample

# Table II (fixed typos), typed in
JM, VM, NG, ETA_M, LB, H, KR, JN = 1.78e-5, 1.0e-3, 3.0, 0.85, 6.0e-3, 0.3447, 2.0e8, 9.2
N = LB / (2 * math.pi * NG * H * ETA_M)           # (10)
HM = LB / (2 * math.pi * NG)                       # (13)
J_EQ = JM + N * JN * HM / H                        # rigid actuator seen by the motor
LIMIT_NM = 20.0 * 0.075                            # 20 A x 0.075 N m/A
T = 1e-3
# the SMC's gains (docs/controller.md, the departures, item 6) and its estimator settings
K, K_PRIME, ETA, LAMBDA1, LAMBDA3 = 30.0, 1.0, 80.0, 3.0e7, 5.0e5
BAND_M_S, GAMMA1_BOUND, RHO_BOUND, OBSERVER_BW, DEFL_HZ = 5.0e-3, 50.0, 30.0, 600.0, 0.5
FUZZY_SETS, FUZZY_ANGLE, FUZZY_RATE = 5, math.radians(6.0), math.radians(6.0)
B = N * HM / J_EQ                                  # (24), (26)


def test_constants_are_table_ii():
    """The derived constants docs/controller.md quotes, from the typed-in Table II."""
    assert N == pytest.approx(1.0864e-3, rel=1e-4)
    assert HM == pytest.approx(3.1831e-4, rel=1e-4)
    assert J_EQ == pytest.approx(2.70e-5, rel=5e-3)
    d = ActuatorConstants.of(ActuatorParams())
    assert (d.N, d.Hm, d.H) == pytest.approx((N, HM, H), rel=1e-12)
    assert d.J_eq == pytest.approx(J_EQ, rel=1e-12)
    assert d.nozzle_per_motor_rad == pytest.approx(HM / H, rel=1e-12)
    assert d.nozzle_stiffness == pytest.approx(H * H * KR, rel=1e-12)
    assert ActuatorParams().torque_limit_nm == pytest.approx(LIMIT_NM, rel=1e-12)


def test_default_gains_are_the_documented_ones():
    g = SmcGains()
    assert (g.k, g.k_prime, g.eta, g.lambda1, g.lambda3) == (K, K_PRIME, ETA, LAMBDA1, LAMBDA3)
    assert (g.adaptation_band_m_per_s, g.gamma1_bound_nm, g.friction_bound_nm) == (
        BAND_M_S, GAMMA1_BOUND, RHO_BOUND)
    assert (g.observer_bandwidth_rad_s, g.deflection_filter_hz, g.fuzzy_sets) == (
        OBSERVER_BW, DEFL_HZ, FUZZY_SETS)
    assert (g.fuzzy_angle_range_rad, g.fuzzy_rate_range_rad_s) == pytest.approx(
        (FUZZY_ANGLE, FUZZY_RATE), rel=1e-15)
    assert (g.switching, g.switching_gain_nm) == ('continuous', 30.0)
    p = PidGains()
    assert (p.kp_nm_per_rad, p.ki_nm_per_rad_s, p.kd_nm_s_per_rad, p.setpoint_weight,
            p.integral_limit_nm) == (73.2, 1830.0, 2.34, 1.0, 0.3)
    assert p.integral_band_rad == pytest.approx(math.radians(0.01), rel=1e-15)


# ---- the fuzzy system, eqs. (16)-(18) -----------------------------------------------------------
def membership(v, r, j):
    """Gaussian set j of M over +-r: centres evenly spaced, neighbours crossing at 0.5."""
    spacing = 2 * r / (FUZZY_SETS - 1)
    centre = -r + j * spacing
    sigma = spacing / (2 * math.sqrt(2 * math.log(2)))
    v = min(max(v, -r), r)
    return math.exp(-(v - centre) ** 2 / (2 * sigma ** 2))


def regressor(th_n, w_n):
    """xi of (18), l1 major, the double sum written out."""
    mu = [[membership(th_n, FUZZY_ANGLE, a) * membership(w_n, FUZZY_RATE, b)
           for b in range(FUZZY_SETS)] for a in range(FUZZY_SETS)]
    total = sum(sum(row) for row in mu)
    return [mu[a][b] / total for a in range(FUZZY_SETS) for b in range(FUZZY_SETS)]


def test_neighbouring_sets_cross_at_one_half():
    spacing = 2 * FUZZY_ANGLE / (FUZZY_SETS - 1)
    assert membership(-FUZZY_ANGLE + spacing / 2, FUZZY_ANGLE, 0) == pytest.approx(0.5)
    assert membership(0.0, FUZZY_ANGLE, 2) == 1.0


def test_fuzzy_estimate_is_eq_17_with_the_partition_typed_in():
    """Two inputs with different ranges (so the angle sets cannot stand in for the rate sets):
    F_hat = rho^T xi with xi of (18) written out; inputs beyond a range count as its end."""
    from tvc_core.fuzzy import FuzzyFriction
    ra, rr, m = math.radians(4.0), math.radians(15.0), 4
    f = FuzzyFriction(m, ra, rr, bound_nm=30.0)
    f.rho = [0.3 * i - 2.0 for i in range(m * m)]

    def mu(v, r, j):
        spacing = 2 * r / (m - 1)
        sigma = spacing / (2 * math.sqrt(2 * math.log(2)))
        v = min(max(v, -r), r)
        return math.exp(-(v - (-r + j * spacing)) ** 2 / (2 * sigma ** 2))
    for th, w in ((0.01, -0.1), (-0.05, 0.2), (0.5, -3.0), (-0.07, 0.0)):
        prod = [mu(th, ra, a) * mu(w, rr, b) for a in range(m) for b in range(m)]
        want = sum(r * p for r, p in zip(f.rho, prod)) / sum(prod)
        assert f.evaluate(th, w) == pytest.approx(want, rel=1e-12), (th, w)


def test_a_fresh_fuzzy_system_estimates_nothing_and_refuses_one_set():
    from tvc_core.fuzzy import FuzzyFriction
    f = FuzzyFriction(5, FUZZY_ANGLE, FUZZY_RATE, 30.0)
    assert f.rho == [0.0] * 25 and f.parameters == [0.0] * 25
    f.adapt(1.0)                                  # before any evaluation: nothing to adapt
    assert f.rho == [0.0] * 25
    assert f.evaluate(0.01, 0.02) == 0.0
    with pytest.raises(ValueError, match='^sets = 1: need at least 2 membership functions$'):
        FuzzyFriction(1, FUZZY_ANGLE, FUZZY_RATE, 30.0)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_projection_stops_each_consequent_at_the_bound_on_its_own_side(sign):
    from tvc_core.fuzzy import FuzzyFriction
    f = FuzzyFriction(5, FUZZY_ANGLE, FUZZY_RATE, 30.0)
    for _ in range(3):
        f.evaluate(0.0, 0.0)
        f.adapt(sign * 1e12)                     # xi of a corner rule is 2e-10 here
    assert f.rho == [sign * 30.0] * 25
    assert f.evaluate(0.03, -0.01) == pytest.approx(sign * 30.0, rel=1e-12)
    f.reset()
    assert f.rho == [0.0] * 25


# ---- the observer -------------------------------------------------------------------------------
def observer_step(angle, rate, applied, load, measured):
    """Predict with J_eq th'' = u - Vm th' - N L over one period, correct with the count."""
    pole = math.exp(-OBSERVER_BW * T)
    acc = (applied - VM * rate - N * load) / J_EQ
    pred_angle = angle + T * rate + 0.5 * T * T * acc
    pred_rate = rate + T * acc
    innovation = measured - pred_angle
    return (pred_angle + (1 - pole ** 2) * innovation,
            pred_rate + (1 - pole) ** 2 / T * innovation)


def test_observer_predicts_with_the_torque_of_one_sample_before_and_corrects():
    obs = MotorObserver(ActuatorParams(), T, OBSERVER_BW, delay_samples=1)
    assert obs.update(0.25, 3.0) == (0.25, 0.0)          # the first count is taken as it is
    angle, rate = 0.25, 0.0
    commands = [0.4, -0.9, 1.2, 0.3]
    applied = [0.0, 0.0] + commands                     # one sample of delay, then the command
    for k, (measured, load) in enumerate([(0.2501, 2.0), (0.2507, -1.0), (0.2504, 0.5),
                                          (0.2490, 0.0)]):
        obs.command(commands[k])
        got = obs.update(measured, load)
        angle, rate = observer_step(angle, rate, applied[k + 1], load, measured)
        assert got == pytest.approx((angle, rate), rel=1e-12, abs=1e-15), k
    obs.reset()
    assert obs.update(-1.0, 0.0) == (-1.0, 0.0)


def test_observer_error_poles_are_both_at_exp_minus_bandwidth_times_period():
    obs = MotorObserver(ActuatorParams(), T, OBSERVER_BW)
    pole = math.exp(-OBSERVER_BW * T)
    assert obs.angle_gain == pytest.approx(1 - pole ** 2, rel=1e-12)
    assert obs.rate_gain == pytest.approx((1 - pole) ** 2 / T, rel=1e-12)
    # estimation error of a double integrator: e+ = (I - L C) A e
    A = np.array([[1.0, T], [0.0, 1.0]])
    L = np.array([[obs.angle_gain], [obs.rate_gain]])
    err = (np.eye(2) - L @ np.array([[1.0, 0.0]])) @ A
    assert np.allclose(np.linalg.eigvals(err), [pole, pole], atol=1e-6)


# ---- the sliding-mode law, eqs. (19)-(26) -------------------------------------------------------
def smc_at(rho, gamma1, friction, deflection, obs_angle, obs_rate, applied,
           switching='continuous'):
    """A controller put in a given state: adaptive parameters, filters and observer."""
    c = SlidingModeController(ActuatorParams(), SmcGains(switching=switching), T)
    c.fuzzy.rho = list(rho)
    c.fuzzy._rho_max = max(map(abs, rho))
    c.gamma1, c.friction, c.deflection = gamma1, friction, deflection
    c.observer.angle, c.observer.rate, c.observer.started = obs_angle, obs_rate, True
    c.observer.pending = [applied, 0.0]
    return c


def smc_expected(rho, gamma1, friction, deflection, obs_angle, obs_rate, applied, y, ref,
                 switching='continuous'):
    """u of (20)-(23) and the adapted rho, gamma1, term by term."""
    alpha = 1 - math.exp(-2 * math.pi * DEFL_HZ * T)
    d = deflection + alpha * (H * y.nozzle_angle_rad - HM * y.motor_angle_rad - deflection)
    load = friction if switching == 'sign' else friction + gamma1
    th_m, w_m = observer_step(obs_angle, obs_rate, applied, load, y.motor_angle_rad)
    x_m, v_m = HM * th_m, HM * w_m
    th_n, w_n = (x_m + d) / H, v_m / H
    r, r_dot, r_ddot = ref
    e = H * r - x_m - K_PRIME * d                                   # (2), (3)
    e_dot = H * r_dot - v_m
    s = e_dot + K * e                                               # (19)
    xi = regressor(th_n, w_n)
    f_hat = sum(p * x for p, x in zip(rho, xi))                     # (17)
    if switching == 'sign':
        robust = 30.0 if s > 0 else (-30.0 if s < 0 else 0.0)
    else:
        robust = gamma1
    terms = {
        'feedforward (21)': J_EQ / HM * (H * r_ddot + K * e_dot),
        'motor damping (21)': VM * w_m,
        'friction feed-forward N F_hat (21)': N * f_hat,
        'reaching eta s (22)': J_EQ / HM * ETA * s,
        'robust N gamma1 (23)': N * robust,
    }
    u_raw = sum(terms.values())
    s_a = min(max(s, -BAND_M_S), BAND_M_S)
    frozen = (u_raw > LIMIT_NM and s_a > 0) or (u_raw < -LIMIT_NM and s_a < 0)
    rho_next = list(rho) if frozen else [p + T * LAMBDA1 * B * s_a * x for p, x in zip(rho, xi)]
    rho_next = [min(max(p, -RHO_BOUND), RHO_BOUND) for p in rho_next]
    g1 = gamma1 if frozen or switching == 'sign' else gamma1 + T * LAMBDA3 * B * s_a  # (26)
    g1 = min(max(g1, -GAMMA1_BOUND), GAMMA1_BOUND)
    return dict(u_raw=u_raw, terms=terms, e=e, s=s, f_hat=f_hat, th_m=th_m, w_m=w_m, th_n=th_n,
                w_n=w_n, d=d, rho=rho_next, gamma1=g1)


RHO = [0.4 * math.sin(1.7 * i) - 0.1 for i in range(FUZZY_SETS ** 2)]
STATES = {
    # rho, gamma1, previous F_hat, deflection filter, observer angle/rate, torque applied,
    # sample (t, th_m, th_n), reference (angle, rate, acceleration)
    'tracking': (RHO, 0.8, 0.35, 2.0e-7, 300.0, 12.0, 0.2, SensorSample(1.0, 300.013, 0.27706),
                 (0.2771, 0.011, -0.05)),
    'reversing': ([-r for r in RHO], -1.3, -0.6, -1.0e-6, -150.0, -40.0, -0.6,
                  SensorSample(2.0, -150.05, -0.13852), (-0.1386, -0.02, 0.4)),
    'saturating up': (RHO, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                      (math.radians(5.0), 0.0, 0.0)),
    'saturating down': (RHO, 0.5, 0.2, 0.0, 10.0, 5.0, 1.5, SensorSample(0.0, 10.006, 0.00924),
                        (-math.radians(5.0), 0.0, 0.0)),
    # a hard braking reference: saturated one way while s pushes the other (adaptation runs)
    'braking down': (RHO, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                     (1e-4, 0.0, -1000.0)),
    'braking up': (RHO, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                   (-1e-4, 0.0, 1000.0)),
    'at rest': ([0.0] * 25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                (0.0, 0.0, 0.0)),          # s = 0 exactly: sign() is 0, no torque
}


@pytest.mark.parametrize('switching', ['continuous', 'sign'])
@pytest.mark.parametrize('name', list(STATES))
def test_smc_law_is_eqs_19_to_26_term_by_term(name, switching):
    rho, g1, fr, defl, oa, orate, applied, y, ref = STATES[name]
    c = smc_at(rho, g1, fr, defl, oa, orate, applied, switching)
    out = c.update(y, ref)
    want = smc_expected(rho, g1, fr, defl, oa, orate, applied, y, ref, switching)
    got = out.as_dict()
    scale = max(abs(v) for v in want['terms'].values())
    assert got['torque_unsaturated_nm'] == pytest.approx(want['u_raw'], rel=1e-9,
                                                         abs=1e-9 * scale)
    if abs(want['u_raw']) > LIMIT_NM:
        assert out.torque_nm == math.copysign(LIMIT_NM, want['u_raw'])
    else:
        assert out.torque_nm == got['torque_unsaturated_nm']
    for key, internal in (('e', 'error_m'), ('s', 'sliding_variable_m_s'),
                          ('f_hat', 'friction_estimate_nm'), ('th_m', 'motor_angle_est_rad'),
                          ('w_m', 'motor_rate_est_rad_s'), ('th_n', 'nozzle_angle_est_rad'),
                          ('w_n', 'nozzle_rate_est_rad_s'), ('d', 'deflection_est_m')):
        assert got[internal] == pytest.approx(want[key], rel=1e-9, abs=1e-15), internal
    assert got['error_rad'] == pytest.approx(ref[0] - want['th_n'], rel=1e-9, abs=1e-15)
    assert c.fuzzy.rho == pytest.approx(want['rho'], rel=1e-9, abs=1e-12)
    assert c.gamma1 == pytest.approx(want['gamma1'], rel=1e-9, abs=1e-12)
    assert got['gamma1_nm'] == c.gamma1
    assert c.friction == got['friction_estimate_nm']
    assert c.observer.pending[-1] == out.torque_nm          # the command the observer expects


def test_every_term_of_the_law_matters_in_the_tracking_state():
    """Each term moves the torque of the 'tracking' state by more than 1e-4 N m, far above the
    tolerance above: dropping one, or flipping its sign, fails that test."""
    rho, g1, fr, defl, oa, orate, applied, y, ref = STATES['tracking']
    want = smc_expected(rho, g1, fr, defl, oa, orate, applied, y, ref)
    assert abs(want['u_raw']) < LIMIT_NM                     # not saturated
    for term, value in want['terms'].items():
        assert abs(value) > 1e-4, term
    assert abs(want['s']) < BAND_M_S                        # adaptation on unclipped s


def test_a_saturating_law_commands_the_limit_and_freezes_adaptation_in_its_direction():
    for name, sign in (('saturating up', 1.0), ('saturating down', -1.0)):
        rho, g1, fr, defl, oa, orate, applied, y, ref = STATES[name]
        want = smc_expected(rho, g1, fr, defl, oa, orate, applied, y, ref)
        assert sign * want['u_raw'] > 2 * LIMIT_NM            # far past the drive's limit
        c = smc_at(rho, g1, fr, defl, oa, orate, applied)
        out = c.update(y, ref)
        assert out.torque_nm == sign * LIMIT_NM
        assert c.observer.pending[-1] == sign * LIMIT_NM
        assert c.fuzzy.rho == list(rho) and c.gamma1 == g1       # frozen


def test_braking_saturated_against_s_adapts_and_rest_commands_nothing():
    for name, sign in (('braking down', -1.0), ('braking up', 1.0)):
        rho, g1, fr, defl, oa, orate, applied, y, ref = STATES[name]
        want = smc_expected(rho, g1, fr, defl, oa, orate, applied, y, ref)
        assert sign * want['u_raw'] > LIMIT_NM and sign * want['s'] < 0.0
        assert want['gamma1'] != g1                           # not frozen
    for switching in ('continuous', 'sign'):
        c = smc_at(*STATES['at rest'][:7], switching=switching)
        out = c.update(*STATES['at rest'][7:])
        assert out.torque_nm == 0.0 and out.as_dict()['sliding_variable_m_s'] == 0.0


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_gamma1_is_projected_onto_its_bound_on_both_sides(sign):
    c = smc_at([0.0] * 25, sign * (GAMMA1_BOUND - 0.01), 0.0, 0.0, 0.0, 0.0, 0.0)
    c.update(SensorSample(0.0, 0.0, 0.0), (sign * 1e-4, 0.0, 0.0))   # not saturating
    assert c.gamma1 == sign * GAMMA1_BOUND


def test_defaults_model_one_sample_of_delay():
    assert len(MotorObserver(ActuatorParams(), T, OBSERVER_BW).pending) == 2
    assert len(SlidingModeController(ActuatorParams(), SmcGains(), T).observer.pending) == 2
    pid = PidController(ActuatorParams(), PidGains(), T)
    assert len(pid.observer.pending) == 2
    pole = math.exp(-OBSERVER_BW * T)
    assert pid.observer.angle_gain == pytest.approx(1 - pole ** 2, rel=1e-12)
    assert pid.alpha_defl == pytest.approx(1 - math.exp(-2 * math.pi * DEFL_HZ * T), rel=1e-12)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_adaptation_uses_s_clipped_to_its_band(sign):
    """A reference rate of 0.145 rad/s from rest: s = 50 mm/s, ten times the band, while the
    torque stays inside the limit; the adaptive laws step with s clipped to 5 mm/s."""
    rho, g1 = [0.0] * FUZZY_SETS ** 2, 0.0
    c = smc_at(rho, g1, 0.0, 0.0, 0.0, 0.0, 0.0)
    y, ref = SensorSample(0.0, 0.0, 0.0), (0.0, sign * 0.145, 0.0)
    want = smc_expected(rho, g1, 0.0, 0.0, 0.0, 0.0, 0.0, y, ref)
    assert sign * want['s'] > 9 * BAND_M_S and abs(want['u_raw']) < LIMIT_NM
    c.update(y, ref)
    assert c.gamma1 == pytest.approx(sign * T * LAMBDA3 * B * BAND_M_S, rel=1e-12)   # (26)
    assert sum(c.fuzzy.rho) == pytest.approx(sign * T * LAMBDA1 * B * BAND_M_S, rel=1e-9)


def test_first_sample_starts_the_filters_at_the_measurement():
    c = SlidingModeController(ActuatorParams(), SmcGains(), T)
    y = SensorSample(0.0, 100.0, 100.0 * HM / H + 3e-5)
    out = c.update(y, (0.0, 0.0, 0.0)).as_dict()
    assert out['deflection_est_m'] == pytest.approx(H * y.nozzle_angle_rad - HM * 100.0,
                                                    rel=1e-9)
    assert out['motor_angle_est_rad'] == 100.0 and out['motor_rate_est_rad_s'] == 0.0
    c.reset()
    assert c.gamma1 == 0.0 and c.deflection is None and c.fuzzy.rho == [0.0] * 25
    c.gamma1 = 2.0
    c.resync()
    assert c.gamma1 == 2.0 and c.deflection is None and not c.observer.started


# ---- the PID baseline ---------------------------------------------------------------------------
def pid_expected(integral, deflection, obs_angle, obs_rate, applied, y, ref, gains=PidGains()):
    alpha = 1 - math.exp(-2 * math.pi * DEFL_HZ * T)
    d = deflection + alpha * (H * y.nozzle_angle_rad - HM * y.motor_angle_rad - deflection)
    th_m, w_m = observer_step(obs_angle, obs_rate, applied, 0.0, y.motor_angle_rad)
    th_n, w_n = (HM * th_m + d) / H, HM / H * w_m
    e, e_dot = ref[0] - th_n, ref[1] - w_n
    u_raw = gains.kp_nm_per_rad * (gains.setpoint_weight * ref[0] - th_n) \
        + gains.kd_nm_s_per_rad * e_dot + integral
    u = min(max(u_raw, -LIMIT_NM), LIMIT_NM)
    band = gains.integral_band_rad
    integrate = (band == 0.0 or abs(e) < band) and (u == u_raw or (u_raw > LIMIT_NM) != (e > 0))
    i = integral + T * gains.ki_nm_per_rad_s * e if integrate else integral
    return u_raw, u, min(max(i, -gains.integral_limit_nm), gains.integral_limit_nm), e


def pid_at(integral, deflection, obs_angle, obs_rate, applied, gains=PidGains()):
    c = PidController(ActuatorParams(), gains, T, OBSERVER_BW, DEFL_HZ)
    c.integral, c.deflection = integral, deflection
    c.observer.angle, c.observer.rate, c.observer.started = obs_angle, obs_rate, True
    c.observer.pending = [applied, 0.0]
    return c


@pytest.mark.parametrize('integral, deflection, oa, orate, applied, y, ref, gains', [
    (0.1, 1e-7, 300.0, 2.0, 0.1, SensorSample(1.0, 300.002, 0.27700), (0.27701, 0.004, 0.0),
     PidGains()),                                    # inside the band: integrates
    (-0.05, 0.0, 10.0, -1.0, -0.2, SensorSample(1.0, 9.999, 0.00923), (0.0095, 0.0, 0.0),
     PidGains(setpoint_weight=0.7)),                 # outside: holds the integral
    (0.2999, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (1.5e-4, 0.0, 0.0),
     PidGains(kp_nm_per_rad=0.0)),                   # integral clamped at 0.3 N m
    (-0.2999, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (-1.5e-4, 0.0, 0.0),
     PidGains(kp_nm_per_rad=0.0)),                   # and at -0.3 N m
    (0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (-0.05, 0.0, 0.0),
     PidGains(integral_band_rad=0.0)),               # saturated with e < 0
    (0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (0.05, 0.0, 0.0),
     PidGains(integral_band_rad=0.0)),               # saturated with e > 0: no wind-up
    (0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (1e-4, 0.0, 0.0),
     PidGains(integral_band_rad=0.0)),               # band 0: integrates everywhere
])
def test_pid_is_its_equation(integral, deflection, oa, orate, applied, y, ref, gains):
    c = pid_at(integral, deflection, oa, orate, applied, gains)
    out = c.update(y, ref)
    u_raw, u, i_next, e = pid_expected(integral, deflection, oa, orate, applied, y, ref, gains)
    got = out.as_dict()
    assert got['torque_unsaturated_nm'] == pytest.approx(u_raw, rel=1e-9, abs=1e-12)
    assert out.torque_nm == pytest.approx(u, rel=1e-9, abs=1e-12)
    assert abs(out.torque_nm) <= LIMIT_NM
    assert c.integral == pytest.approx(i_next, rel=1e-9, abs=1e-15)
    assert got['error_rad'] == pytest.approx(e, rel=1e-9, abs=1e-15)
    assert got['error_m'] == pytest.approx(H * e, rel=1e-9, abs=1e-15)
    assert c.observer.pending[-1] == out.torque_nm


def test_pid_first_sample_and_its_internals():
    c = PidController(ActuatorParams(), PidGains(), T)
    y = SensorSample(0.0, 10.0, 10.0 * HM / H + 1e-5)
    out = c.update(y, (0.0, 0.0, 0.0)).as_dict()
    assert c.deflection == pytest.approx(H * y.nozzle_angle_rad - HM * 10.0, rel=1e-9)
    assert out['nozzle_angle_est_rad'] == pytest.approx(y.nozzle_angle_rad, rel=1e-12)
    for name in ('sliding_variable_m_s', 'friction_estimate_nm', 'gamma1_nm'):
        assert math.isnan(out[name]), name
    c.reset()
    assert c.deflection is None and c.integral == 0.0


def test_pid_cases_above_cover_each_branch():
    cases = [(0.1, 1e-7, 300.0, 2.0, 0.1, SensorSample(1.0, 300.002, 0.27700),
              (0.27701, 0.004, 0.0), PidGains()),
             (0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0), (0.05, 0.0, 0.0),
              PidGains(integral_band_rad=0.0))]
    for saturated in (pid_expected(0.0, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                                   (r, 0.0, 0.0), PidGains(integral_band_rad=0.0))
                      for r in (0.05, -0.05)):
        assert abs(saturated[0]) > LIMIT_NM and abs(saturated[1]) == LIMIT_NM
    clamped = pid_expected(0.2999, 0.0, 0.0, 0.0, 0.0, SensorSample(0.0, 0.0, 0.0),
                           (1.5e-4, 0.0, 0.0), PidGains(kp_nm_per_rad=0.0))
    assert clamped[2] == 0.3
    inside = pid_expected(*cases[0])
    assert inside[2] != 0.1 and abs(inside[0]) < LIMIT_NM     # integrated, unsaturated
    wound = pid_expected(*cases[1])
    assert wound[0] > LIMIT_NM and wound[2] == 0.0            # saturated: held
    c = pid_at(0.2, 0.0, 0.0, 0.0, 0.0)
    c.resync()
    assert c.integral == 0.2 and c.deflection is None
    c.reset()
    assert c.integral == 0.0


# ---- the law as printed, eqs. (19)-(27) (MODEL.md, "Controller (Theorem 1)") ------
def literal_expected(kp, k, eta, lam, y_prev, y, ref, rho, adaptive):
    """ue + ur with the a1..a6 and f(.) of MODEL.md, rates by backward difference."""
    a1, a2, a3 = 1 / JM, H * HM * KR * N / JM, H * H * KR * N / JM
    a4, a5, a6 = VM / JM, H * HM * KR / JN, KR * H * H / JN
    th_m, th_n = y.motor_angle_rad, y.nozzle_angle_rad
    w_m = (th_m - y_prev.motor_angle_rad) / T
    w_n = (th_n - y_prev.nozzle_angle_rad) / T
    lam1, lam2, lam3, lam4 = lam
    Lam, g1, g2 = adaptive
    x_ref, v_ref, a_ref = H * ref[0], H * ref[1], H * ref[2]
    e = x_ref - (1 - kp) * HM * th_m - kp * H * th_n
    e_dot = v_ref - (1 - kp) * HM * w_m - kp * H * w_n
    s = e_dot + k * e
    f_thm = th_m * (a2 * (1 - kp) * HM - kp * H * a5)
    f_wm = w_m * ((1 - kp) * HM * a4)
    f_thn = th_n * ((kp - 1) * HM * a3 + kp * H * a6)
    f1_dot = a_ref + k * e_dot
    f2 = (1 - kp) * HM * N / JM - kp * H / JN
    g = 1 / ((1 - kp) * HM * a1)
    f_hat = sum(r * x for r, x in zip(rho, regressor(th_n, w_n)))
    ue = g * (f_thm + f_wm + f_thn + f1_dot + f2 * Lam + kp * H / JN * f_hat)
    ur = g * (eta * s + kp * H / JN * g1 + f2 * g2)
    adapted = (Lam + T * lam2 * f2 * s, g1 + T * lam3 * kp * H / JN * s,
               g2 + T * lam4 * f2 * s)
    return ue + ur, e, s, f_hat, adapted


@pytest.mark.parametrize('kp, error', [(1.1, 0.0), (0.5, 0.0), (1.1, 0.1), (1.1, -0.1)])
def test_printed_law_is_eqs_19_to_27(kp, error):
    from tvc_core.controllers import PaperGains, PaperLiteralController
    gains = PaperGains(k=10.0, k_prime=kp, eta=40.0, lambda1=3e5, lambda2=2.0, lambda3=1e4,
                       lambda4=3.0)
    c = PaperLiteralController(ActuatorParams(), gains, T)
    rho = [0.05 * i - 0.4 for i in range(25)]
    c.fuzzy.rho = list(rho)
    c.Lambda, c.gamma1, c.gamma2 = 0.2, -0.3, 0.1
    y0 = SensorSample(0.0, 0.3, 0.3 * HM / H + 2e-7)
    y1 = SensorSample(T, 0.3004, 0.3004 * HM / H - 1e-7)
    ref = (0.0003 + error, 0.001, -0.02)
    first = c.update(y0, ref).as_dict()               # the first sample: rates 0
    assert first['motor_rate_est_rad_s'] == 0.0 and first['nozzle_rate_est_rad_s'] == 0.0
    adaptive = (c.Lambda, c.gamma1, c.gamma2)
    rho_now = list(c.fuzzy.rho)
    out = c.update(y1, ref)
    u, e, s, f_hat, adapted = literal_expected(kp, 10.0, 40.0, (3e5, 2.0, 1e4, 3.0), y0, y1,
                                               ref, rho_now, adaptive)
    got = out.as_dict()
    assert got['torque_unsaturated_nm'] == pytest.approx(u, rel=1e-9)
    assert out.torque_nm == pytest.approx(u if abs(u) <= LIMIT_NM else math.copysign(LIMIT_NM, u),
                                          rel=1e-9)
    assert (got['error_m'], got['sliding_variable_m_s']) == pytest.approx((e, s), rel=1e-9)
    assert got['friction_estimate_nm'] == pytest.approx(f_hat, rel=1e-9, abs=1e-15)
    assert got['error_rad'] == pytest.approx(ref[0] - y1.nozzle_angle_rad, rel=1e-9)
    assert (c.Lambda, c.gamma1, c.gamma2) == pytest.approx(adapted, rel=1e-9)
    if error:
        assert abs(u) > LIMIT_NM and out.torque_nm == math.copysign(LIMIT_NM, u)
    xi = regressor(y1.nozzle_angle_rad, (y1.nozzle_angle_rad - y0.nozzle_angle_rad) / T)
    step = T * 3e5 * kp * H / JN * s                                           # (24)
    assert c.fuzzy.rho == pytest.approx([r + step * x for r, x in zip(rho_now, xi)], rel=1e-9)


def test_printed_law_takes_ideal_rates_and_refuses_a_non_finite_torque():
    from tvc_core.controllers import PaperGains, PaperLiteralController
    c = PaperLiteralController(ActuatorParams(), PaperGains.continuous(), T)
    y = SensorSample(0.0, 0.1, 0.1 * HM / H, 2.0, 2.0 * HM / H)
    out = c.update(y, (0.0, 0.0, 0.0)).as_dict()
    assert out['motor_rate_est_rad_s'] == 2.0
    assert out['nozzle_rate_est_rad_s'] == pytest.approx(2.0 * HM / H)
    assert out['deflection_est_m'] == pytest.approx(HM * 0.1 - H * 0.1 * HM / H, abs=1e-18)
    unit = PaperLiteralController(ActuatorParams(), PaperGains(
        k=10.0, k_prime=1.0, eta=40.0, lambda1=0.0, lambda2=0.0, lambda3=0.0, lambda4=0.0), T)
    half = SensorSample(T, 0.1 + 2e-3, 0.1 * HM / H, 2.0, math.nan)   # one rate missing
    assert c.update(half, (0.0, 0.0, 0.0)).as_dict()['motor_rate_est_rad_s'] == \
        pytest.approx(2e-3 / T)                            # backward differences for both
    c.resync()
    assert c.update(half, (0.0, 0.0, 0.0)).as_dict()['motor_rate_est_rad_s'] == 0.0
    c.Lambda = c.gamma1 = c.gamma2 = 1.0
    c.reset()
    assert (c.Lambda, c.gamma1, c.gamma2, c.fuzzy.rho) == (0.0, 0.0, 0.0, [0.0] * 25)
    nan_law = unit.update(y, (0.01, 0.0, 0.0))             # g = 1/0 at k' = 1: u is NaN
    assert math.isnan(nan_law.as_dict()['torque_unsaturated_nm'])
    assert nan_law.torque_nm == 0.0                         # not -1.5 N m (copysign of a NaN)
    assert PaperGains.step() == PaperGains(k=15.0, k_prime=1.98, eta=200.0, lambda1=2500.0,
                                           lambda2=0.0, lambda3=50000.0, lambda4=0.0)
    assert PaperGains.continuous() == PaperGains(k=10.0, k_prime=1.1, eta=40.0, lambda1=3e5,
                                                 lambda2=0.0, lambda3=1e4, lambda4=0.0)


def test_the_factory_builds_each_kind_with_its_gains():
    import dataclasses
    from tvc_core.controllers import (CONTROLLER_KINDS, gains_of, HIL_CONTROLLER_KINDS,
                                      make_controller, PaperLiteralController)
    from tvc_core.params import ChannelConfig
    cfg = ChannelConfig()
    assert CONTROLLER_KINDS == ('smc', 'smc-sign', 'pid', 'smc-literal')
    assert HIL_CONTROLLER_KINDS == ('smc', 'smc-sign', 'pid')
    assert gains_of('smc', cfg) is cfg.smc and gains_of('pid', cfg) is cfg.pid
    assert gains_of('smc-sign', cfg) == dataclasses.replace(cfg.smc, switching='sign')
    smc = make_controller('smc', cfg, T, delay_samples=2)
    assert isinstance(smc, SlidingModeController) and smc.gains == cfg.smc
    assert len(smc.observer.pending) == 3
    assert len(make_controller('smc', cfg, T).observer.pending) == 2
    slow = dataclasses.replace(cfg, smc=dataclasses.replace(cfg.smc, deflection_filter_hz=2.0))
    pid2 = make_controller('pid', slow, T, delay_samples=2)
    assert pid2.alpha_defl == pytest.approx(1 - math.exp(-2 * math.pi * 2.0 * T), rel=1e-12)
    assert len(pid2.observer.pending) == 3
    sign = make_controller('smc-sign', cfg, T)
    assert sign.sign_switching and not smc.sign_switching
    pid = make_controller('pid', cfg, T)
    assert isinstance(pid, PidController) and pid.gains == cfg.pid
    assert pid.observer.angle_gain == smc.observer.angle_gain
    literal = make_controller('smc-literal', cfg, T)
    assert isinstance(literal, PaperLiteralController) and literal.gains.k_prime == 1.1
    assert literal.period_s == T
    with pytest.raises(ValueError, match="^controller 'lqr': not one of smc, smc-sign, pid, "):
        make_controller('lqr', cfg, T)


def test_retune_keeps_the_learnt_state_and_takes_the_new_gains():
    c = SlidingModeController(ActuatorParams(), SmcGains(), T)
    c.gamma1, c.fuzzy.rho = 3.0, [1.0] * 25
    c.retune(SmcGains(lambda1=1e6, lambda3=2e5, deflection_filter_hz=2.0,
                      observer_bandwidth_rad_s=300.0, friction_bound_nm=10.0, switching='sign'))
    assert c.gamma1 == 3.0 and c.fuzzy.rho == [1.0] * 25 and c.sign_switching
    assert c.rho_step == pytest.approx(T * 1e6 * B) and c.gamma1_step == pytest.approx(T * 2e5 * B)
    assert c.alpha_defl == pytest.approx(1 - math.exp(-2 * math.pi * 2.0 * T))
    assert c.observer.angle_gain == pytest.approx(1 - math.exp(-300.0 * T) ** 2)
    assert c.fuzzy.bound == 10.0
    p = PidController(ActuatorParams(), PidGains(), T)
    p.integral = 0.1
    p.retune(PidGains(kp_nm_per_rad=10.0))
    assert p.integral == 0.1 and p.gains.kp_nm_per_rad == 10.0
