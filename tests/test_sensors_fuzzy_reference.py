"""Sensors, the fuzzy system of eqs. (16)-(18) and (24), references and their guard."""

import math
import warnings

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tvc_core.fuzzy import FuzzyFriction
from tvc_core.params import ReferenceParams, SensorParams
from tvc_core.reference import (Profile, ReferenceClampWarning, ReferenceGuard,
                                ReferenceSample)
from tvc_core.sensors import ChannelSensors, sensor_seeds

LIMIT = math.radians(10.0)


# ---- sensors ---------------------------------------------------------------------------------
def test_encoder_counts_16384_per_turn_and_quantises():
    s = ChannelSensors(SensorParams(), 1)
    assert s.counts_per_rev == 16384
    q = 2 * math.pi / 16384
    assert s.encoder_count(2 * math.pi) == 16384
    assert s.encoder_count(0.5 * q) == 0 and s.encoder_count(-0.5 * q) == -1
    y = s.sample(0.0, [1.0, 5.0, 0.01, 0.1])
    assert abs(y.motor_angle_rad - 1.0) < q and (y.motor_angle_rad / q).is_integer()
    assert math.isnan(y.motor_rate_rad_s) and math.isnan(y.nozzle_rate_rad_s)


def test_transducer_resolution_noise_and_clipping():
    p = SensorParams()
    s = ChannelSensors(p, 7)
    lsb = 2 * p.transducer_range_rad / 2 ** 16
    readings = np.array([s.sample(0.0, [0.0, 0.0, 0.02, 0.0]).nozzle_angle_rad
                         for _ in range(20000)])
    assert np.allclose((readings + p.transducer_range_rad) / lsb,
                       np.round((readings + p.transducer_range_rad) / lsb))
    assert np.mean(readings) == pytest.approx(0.02, abs=1e-6)
    assert np.std(readings) == pytest.approx(math.radians(1e-3), rel=0.05)
    far = s.sample(0.0, [0.0, 0.0, 1.0, 0.0]).nozzle_angle_rad
    assert far <= p.transducer_range_rad


def test_sensors_are_deterministic_per_seed_and_channel():
    a, b = sensor_seeds(0, 2)
    assert a != b and sensor_seeds(0, 2) == [a, b]
    x = [0.3, 0.0, 0.01, 0.0]
    s1, s2 = ChannelSensors(SensorParams(), a), ChannelSensors(SensorParams(), a)
    assert [s1.sample(0, x) for _ in range(100)] == [s2.sample(0, x) for _ in range(100)]
    other = ChannelSensors(SensorParams(), b)
    mine = ChannelSensors(SensorParams(), a)
    assert [mine.sample(0, x) for _ in range(100)] != [other.sample(0, x) for _ in range(100)]


def test_ideal_sensors_report_the_truth():
    s = ChannelSensors(SensorParams(model='ideal'), 0)
    y = s.sample(0.5, [1.0, 2.0, 0.01, 0.02])
    assert (y.motor_angle_rad, y.motor_rate_rad_s, y.nozzle_angle_rad, y.nozzle_rate_rad_s) \
        == (1.0, 2.0, 0.01, 0.02)


# ---- fuzzy system -----------------------------------------------------------------------------
def brute_force(f: FuzzyFriction, th, dth):
    """Eqs. (16) and (18) written out as printed, with the double sums."""
    M = f.sets

    def mu(v, axis, j):
        """Gaussian set j of M evenly spaced over +-r, neighbours crossing at 0.5."""
        r = f.ranges[axis]
        spacing = 2.0 * r / (M - 1)
        sigma = spacing / (2.0 * math.sqrt(2.0 * math.log(2.0)))
        v = min(max(v, -r), r)
        return math.exp(-(v - (-r + j * spacing)) ** 2 / (2.0 * sigma * sigma))
    den = sum(mu(th, 0, a) * mu(dth, 1, b) for a in range(M) for b in range(M))
    xi = [mu(th, 0, a) * mu(dth, 1, b) / den for a in range(M) for b in range(M)]
    return xi, sum(r * x for r, x in zip(f.rho, xi))


@settings(max_examples=100, deadline=None)
@given(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.integers(2, 9),
       st.lists(st.floats(-0.01, 0.01), min_size=1, max_size=20))
def test_fuzzy_matches_eqs_16_18_and_24(th, dth, sets, gains):
    f = FuzzyFriction(sets, math.radians(6), math.radians(6), bound_nm=30.0)
    for g in gains:
        f.evaluate(th, dth)
        rho_before = list(f.rho)
        xi, _ = brute_force(f, th, dth)
        f.adapt(g)                                                 # rho += g xi  (24)
        assert np.allclose(f.rho, np.array(rho_before) + g * np.array(xi), atol=1e-15)
    xi, expected = brute_force(f, th, dth)
    assert sum(xi) == pytest.approx(1.0)
    assert f.evaluate(th, dth) == pytest.approx(expected, abs=1e-12)
    assert np.allclose(f.regressor(), xi)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2),
                          st.floats(-50.0, 50.0)), min_size=1, max_size=60))
def test_projection_keeps_the_estimate_bounded(steps):
    f = FuzzyFriction(5, math.radians(6), math.radians(6), bound_nm=30.0)
    for th, dth, g in steps:
        f.evaluate(th, dth)
        f.adapt(g)
        assert max(abs(r) for r in f.rho) <= 30.0
        assert abs(f.evaluate(th, dth)) <= 30.0 + 1e-9


# ---- references -------------------------------------------------------------------------------
def derivative_check(profile, t0, t1):
    ts = np.linspace(t0, t1, 4001)
    vals = np.array([profile.raw(t) for t in ts])
    dt = ts[1] - ts[0]
    num_rate = np.gradient(vals[:, 0], dt)
    num_acc = np.gradient(vals[:, 1], dt)
    inner = slice(5, -5)
    return vals, num_rate[inner], num_acc[inner], inner


@pytest.mark.parametrize('params', [
    ReferenceParams(profile='sine', amplitude_rad=0.1, period_s=8.0),
    ReferenceParams(profile='chirp', amplitude_rad=0.05, chirp_f0_hz=0.1, chirp_f1_hz=2.0,
                    chirp_duration_s=4.0),
    ReferenceParams(profile='step', amplitude_rad=0.05, rate_limit_rad_s=0.2,
                    accel_limit_rad_s2=2.0),
])
def test_rates_and_accelerations_are_the_derivatives(params):
    p = Profile(params, LIMIT)
    vals, rate, acc, inner = derivative_check(p, 0.05, 3.0)
    assert np.allclose(vals[inner, 1], rate, atol=2e-3 * max(1e-3, np.max(np.abs(rate))))
    if params.profile != 'step':      # the trapezoid's acceleration jumps; skip the corners
        assert np.allclose(vals[inner, 2], acc, atol=5e-3 * np.max(np.abs(acc)))


def test_point_to_point_respects_its_limits_and_arrives():
    p = Profile(ReferenceParams(profile='step', amplitude_rad=0.1, rate_limit_rad_s=0.3,
                                accel_limit_rad_s2=3.0), LIMIT)
    vals = np.array([p.raw(t) for t in np.linspace(0, 2, 2001)])
    assert np.max(np.abs(vals[:, 1])) <= 0.3 + 1e-12
    assert np.max(np.abs(vals[:, 2])) <= 3.0 + 1e-12
    assert vals[-1, 0] == pytest.approx(0.1)
    assert np.all(np.diff(vals[:, 0]) >= -1e-15)


def test_step_is_taken_at_its_start_time():
    p = Profile(ReferenceParams(profile='step', amplitude_rad=0.01, start_s=0.0), LIMIT)
    assert p(0.0).angle_rad == 0.01
    q = Profile(ReferenceParams(profile='step', amplitude_rad=0.01, start_s=0.5), LIMIT)
    assert q(0.499).angle_rad == 0.0 and q(0.5).angle_rad == 0.01


def test_reference_beyond_the_limit_is_clamped_with_a_warning():
    params = ReferenceParams(profile='sine', amplitude_rad=math.radians(15.0), period_s=2.0)
    with pytest.warns(ReferenceClampWarning, match='clamped'):
        p = Profile(params, LIMIT)
    allowed = LIMIT - params.limit_margin_rad
    samples = [p(t) for t in np.linspace(0, 4, 801)]
    assert max(abs(s.angle_rad) for s in samples) == pytest.approx(allowed)
    assert p.clamped
    clamped = [s for s in samples if abs(s.angle_rad) == allowed]
    assert all(s.rate_rad_s == 0.0 and s.accel_rad_s2 == 0.0 for s in clamped)


def test_no_warning_inside_the_limit():
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        Profile(ReferenceParams(profile='sine', amplitude_rad=math.radians(6.0)), LIMIT)


def test_extrapolation_is_second_order():
    r = ReferenceSample(1.0, 0.1, 0.2, -0.4)
    assert r.at(1.01) == pytest.approx((0.1 + 0.002 - 0.00002, 0.2 - 0.004, -0.4))
    assert r.at(0.5) == (0.1, 0.2, -0.4)


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True,
       allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_guard_never_lets_a_bad_reference_through(angle, rate, accel):
    g = ReferenceGuard(math.radians(9.5), max_rate_rad_s=2.0, max_accel_rad_s2=100.0)
    good = g.check(ReferenceSample(0.0, 0.05, 0.1, 0.0))
    assert good.accepted and not good.clamped
    res = g.check(ReferenceSample(0.01, angle, rate, accel))
    s = res.sample
    assert all(math.isfinite(v) for v in (s.angle_rad, s.rate_rad_s, s.accel_rad_s2))
    assert abs(s.angle_rad) <= math.radians(9.5)
    assert abs(s.rate_rad_s) <= 2.0 and abs(s.accel_rad_s2) <= 100.0
    if not all(math.isfinite(v) for v in (angle, rate, accel)):
        assert not res.accepted and s == good.sample and res.reason
    elif abs(angle) > math.radians(9.5):
        assert res.clamped and 'clamped' in res.reason
