"""The acceptance metrics (tvc_core.metrics: response time, rise, hunting, reversal) against
closed forms: a pure second-order step response, an injected limit cycle, a known glitch at
each reversal of a sine."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from tvc_core.metrics import (channel_metrics, HOLD_S, hunting, HUNTING_FLOOR_RAD, reversal,
                              REVERSAL_WINDOW_S, response_times, Trace)
from tvc_core.spec import check_spec, parse_spec_line, spec_lines, SpecError

DT = 1e-4


def second_order_step(t, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    phi = math.acos(zeta)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * t + phi)


def step_trace(angle_of_t, size_rad, duration_s=3.0, t_step=0.0):
    t = np.arange(0.0, duration_s + DT / 2, DT)
    ref = np.where(t >= t_step, size_rad, 0.0)
    ang = np.where(t >= t_step, size_rad * angle_of_t(np.maximum(t - t_step, 0.0)), 0.0)
    return Trace(t=t, ref_angle_rad=ref, nozzle_angle_rad=ang, torque_nm=0.1 * ang / size_rad)


@pytest.mark.parametrize('size_deg', [0.1, 0.5])
def test_response_and_rise_time_of_a_second_order_step(size_deg):
    """A 6.4 Hz, zeta 0.7 second-order step (the Vega P80 EMA's): its overshoot, 4.6 %, is
    under 5 %, so it is within 5 % from the moment it first reaches 95 %; both instants are the
    roots of the closed form."""
    zeta, wn = 0.7, 2.0 * math.pi * 6.4
    y = lambda t: second_order_step(t, zeta, wn)           # noqa: E731
    t95 = brentq(lambda t: y(np.array(t)) - 0.95, 1e-4, 0.1)
    t90 = brentq(lambda t: y(np.array(t)) - 0.90, 1e-4, 0.1)
    m = channel_metrics(step_trace(y, math.radians(size_deg), duration_s=3.5, t_step=0.2))
    assert m['reference_kind'] == 'step'
    assert m['response_time_5pct_s'] == pytest.approx(t95, abs=2 * DT)
    assert m['rise_time_90pct_s'] == pytest.approx(t90, abs=2 * DT)
    assert 0.071 < t95 < 0.073                # the 72 ms of the P80 specification
    # settled long before the hold: no hunting, nothing moves over it
    assert m['hunting_amplitude_deg'] == 0.0 and m['hunting_period_s'] is None
    assert m['hold_nozzle_p2p_deg'] < 1e-9 and m['hold_torque_p2p_nm'] < 1e-9


def test_response_time_of_an_underdamped_step_counts_its_overshoot():
    """zeta 0.3: 37 % overshoot; the 5 % time is when the envelope's last excursion ends, the
    last root of |y - 1| = 0.05."""
    zeta, wn = 0.3, 40.0
    y = lambda t: second_order_step(t, zeta, wn)           # noqa: E731
    t = np.arange(0.0, 1.0, 1e-6)
    outside = np.nonzero(np.abs(y(t) - 1.0) > 0.05)[0]
    want = t[outside[-1]]
    t5, t90 = response_times(t[::100], y(t[::100]), 0.0, 0.0, 1.0)
    assert t5 == pytest.approx(want, abs=2e-4)
    assert t90 == pytest.approx(brentq(lambda s: y(np.array(s)) - 0.9, 1e-4, 0.08), abs=2e-4)


def test_a_step_that_never_gets_there_has_no_response_time():
    m = channel_metrics(step_trace(lambda t: 0.5 * (1.0 - np.exp(-t / 0.05)), 0.01))
    assert m['response_time_5pct_s'] is None and m['rise_time_90pct_s'] is None


@pytest.mark.parametrize('amplitude_deg,period_s', [(0.01, 0.25), (0.003, 0.9), (0.05, 0.05)])
def test_an_injected_limit_cycle_is_found_with_its_amplitude_and_period(amplitude_deg, period_s):
    size = math.radians(0.1)
    a = math.radians(amplitude_deg)
    y = lambda t: second_order_step(t, 0.7, 40.0) + a / size * np.sin(  # noqa: E731
        2.0 * math.pi * t / period_s) * (t > 0.5)
    m = channel_metrics(step_trace(y, size))
    assert m['hunting_amplitude_deg'] == pytest.approx(amplitude_deg, rel=1e-3)
    assert m['hunting_period_s'] == pytest.approx(period_s, rel=0.01)
    assert m['hold_nozzle_p2p_deg'] == pytest.approx(2 * amplitude_deg, rel=1e-3)
    assert m['hold_torque_p2p_nm'] == pytest.approx(0.1 * 2 * a / size, rel=1e-3)
    assert check_spec('step-0.1', m)['hunting_amplitude_deg <= 0'] is False


def test_a_stick_slip_limit_cycle_is_hunting_too():
    """A sawtooth (slow creep, sudden slip) of 0.01 deg peak to peak every 0.4 s."""
    t = np.arange(0.0, HOLD_S, 1e-3)
    x = math.radians(0.01) * ((t / 0.4) % 1.0)
    h = hunting(t, x, np.zeros_like(t))
    assert h.hunting and h.amplitude_rad == pytest.approx(math.radians(0.005), rel=1e-2)
    assert h.period_s == pytest.approx(0.4, rel=0.02)


def test_noise_a_decaying_transient_or_a_stuck_offset_are_not_hunting():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, HOLD_S, 1e-3)
    noise = rng.normal(0.0, HUNTING_FLOOR_RAD / 6.0, len(t))
    assert not hunting(t, noise, noise).hunting                  # under the transducer's floor
    decaying = 1e-3 * np.exp(-3.0 * t) * np.sin(2 * math.pi * 5 * t)
    assert not hunting(t, decaying, decaying).hunting
    stuck = np.full_like(t, 1e-3)
    h = hunting(t, stuck, stuck)
    assert not h.hunting and h.nozzle_p2p_rad == 0.0 and h.period_s is None


def test_a_short_step_has_no_hold():
    m = channel_metrics(step_trace(lambda t: second_order_step(t, 0.7, 40.0), 0.01,
                                   duration_s=1.0))
    assert m['hunting_amplitude_deg'] is None and m['hold_nozzle_p2p_deg'] is None
    assert m['response_time_5pct_s'] is not None


def test_reversal_finds_the_glitch_after_each_velocity_reversal():
    """ref = A sin(w t), the nozzle a constant 0.002 deg behind, with a 0.03 deg glitch 50 ms
    after each reversal of the reference's velocity (at t = (2 j + 1) pi / (2 w))."""
    A, period = math.radians(6.0), 8.0
    w = 2.0 * math.pi / period
    t = np.arange(0.0, 20.0 + 5e-4, 1e-3)
    ref = A * np.sin(w * t)
    reversals = [(2 * j + 1) * period / 4 for j in range(10) if (2 * j + 1) * period / 4 < 20]
    e0, g = math.radians(0.002), math.radians(0.03)
    err = np.full_like(t, e0)
    for tr in reversals:
        err += g * np.exp(-((t - tr - 0.05) / 0.01) ** 2)
    rev = reversal(t, ref, err)
    assert rev.times_s == pytest.approx(reversals, abs=1e-3)
    assert rev.peak_error_rad == pytest.approx(e0 + g, rel=1e-6)
    assert rev.rms_elsewhere_rad == pytest.approx(e0, rel=1e-9)
    m = channel_metrics(Trace(t=t, ref_angle_rad=ref, nozzle_angle_rad=ref - err,
                              torque_nm=np.zeros_like(t)))
    assert m['reference_kind'] == 'tracking'
    assert m['reversal_peak_error_deg'] == pytest.approx(math.degrees(e0 + g), rel=1e-6)
    assert m['rms_error_away_from_reversals_deg'] == pytest.approx(0.002, rel=1e-9)
    assert m['response_time_5pct_s'] is None and m['hunting_amplitude_deg'] is None
    # a reversal too close to an end for a whole window is not measured
    short = t < reversals[0] + 0.5 * REVERSAL_WINDOW_S
    assert reversal(t[short], ref[short], err[short]) is None


def test_spec_lines_parse_and_lay_over_the_scenarios():
    assert parse_spec_line('hunting_amplitude_deg <= 0') == ('hunting_amplitude_deg', '<=', 0.0)
    for bad in ('hunting <= 0', 'settling_time_s < x', 'settling_time_s = 1',
                'settling_time_s < nan', 'settling_time_s<0.1'):
        with pytest.raises(SpecError):
            parse_spec_line(bad)
    lines = spec_lines('step', (('settling_time_s', '<', 0.3), ('hunting_amplitude_deg', '<=',
                                                                0.0)))
    assert ('settling_time_s', '<', 0.3) in lines and ('settling_time_s', '<', 0.2) not in lines
    assert lines[-1] == ('hunting_amplitude_deg', '<=', 0.0) and len(lines) == 5
    verdict = check_spec('step', {'settling_time_s': 0.25}, (('settling_time_s', '<', 0.3),))
    assert verdict['settling_time_s < 0.3'] is True


def test_a_campaign_spec_carries_its_lines_into_each_row_and_its_command(tmp_path):
    from tvc_campaign.runs import command
    from tvc_campaign.spec import parse_spec
    from tvc_core.params import ParameterError
    spec = parse_spec({'scenario': 'step', 'runs': 1, 'duration_s': 0.05,
                       'spec': ['hunting_amplitude_deg <= 0', 'settling_time_s < 0.3']})
    assert spec.spec_lines == (('hunting_amplitude_deg', '<=', 0.0),
                               ('settling_time_s', '<', 0.3))
    assert 'spec_lines' in spec.identity()
    assert 'spec_lines' not in parse_spec({'scenario': 'step', 'runs': 1}).identity()
    cmd = command(spec, 'smc', 7, 'plant.yaml')
    assert "--spec-line 'hunting_amplitude_deg <= 0' --spec-line 'settling_time_s < 0.3'" in cmd
    with pytest.raises(ParameterError, match='spec: spec line'):
        parse_spec({'scenario': 'step', 'spec': ['hunting < 1']})


def test_tvc_sim_judges_a_run_on_the_lines_given():
    import json
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'sim', '--scenario', 'step',
                           '--duration', '0.3', '--json', '--spec-line', 'settling_time_s < 0.5',
                           '--spec-line', 'hunting_amplitude_deg <= 0'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    spec = json.loads(proc.stdout)['spec']['pitch']
    assert spec['settling_time_s < 0.5'] is True and 'settling_time_s < 0.2' not in spec
    assert spec['hunting_amplitude_deg <= 0'] is False           # 0.3 s: no hold to judge
    bad = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'sim', '--spec-line', 'x < 1'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'x is not a metric' in bad.stderr
