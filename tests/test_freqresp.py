"""tvc freqresp: the dwell analysis against closed forms, and the measured response of the SMC on
the paper's plant with ideal sensors against its linearised closed loop computed by
python-control (an independent statement of the plant and of the law, docs/controller.md)."""

import cmath
import json
import dataclasses
import math
import subprocess
import sys

import control
import numpy as np
import pytest

from tvc_core.freqresp import (dwell_gain, DwellPoint, dwell_times, measure_frequency_response,
                               summarize_response)
from tvc_core.params import ActuatorParams, SmcGains
from tvc_core.scenarios import scenario


def test_a_dwell_of_a_known_first_order_lag_gives_its_gain_and_phase():
    f, tau = 3.0, 0.02
    w = 2 * math.pi * f
    g = 1.0 / complex(1.0, w * tau)
    t = np.arange(0.0, sum(dwell_times(f)) + 5e-4, 1e-3)
    ref = 0.01 * np.sin(w * t)
    angle = 0.01 * abs(g) * np.sin(w * t + cmath.phase(g))
    assert dwell_gain(t, ref, angle, f, dwell_times(f)[0]) == pytest.approx(g, abs=1e-9)


def test_bandwidth_phase_and_peak_of_a_second_order_response():
    """wn^2 / (s^2 + 2 zeta wn s + wn^2) at zeta 0.3: the -3 dB and -90 deg frequencies and the
    resonance peak 1 / (2 zeta sqrt(1 - zeta^2)) at wn sqrt(1 - 2 zeta^2) are closed forms."""
    zeta, fn = 0.3, 6.4
    freqs = np.geomspace(0.5, 50.0, 400)
    pts = [DwellPoint(float(f), 0.1, 1.0 / complex(1.0 - (f / fn) ** 2, 2 * zeta * f / fn), 0.0)
           for f in freqs]
    r = summarize_response(pts)
    x = 1.0 - 2.0 * zeta ** 2
    bandwidth = fn * math.sqrt(x + math.sqrt(x * x + 1.0))
    assert r.bandwidth_hz == pytest.approx(bandwidth, rel=1e-4)
    assert r.phase_90_hz == pytest.approx(fn, rel=1e-4)
    assert r.resonance_peak_db == pytest.approx(
        20 * math.log10(1.0 / (2 * zeta * math.sqrt(1 - zeta ** 2))), abs=1e-3)
    assert r.resonance_hz == pytest.approx(fn * math.sqrt(1 - 2 * zeta ** 2), rel=0.01)


def linearised_smc_closed_loop(period_s: float, bn: float,
                               lambda1: float | None = None) -> control.StateSpace:
    """The closed loop of the reduced SMC (docs/controller.md) on the paper's two-mass plant
    (MODEL.md), linearised at rest -- adaptation band and torque limit not reached, the fuzzy
    regressor at its value at rest -- with ideal sensors, one sample of computation delay, at
    ``period_s``: a discrete state space from (r, r', r'') to the nozzle angle."""
    p, g = ActuatorParams(), SmcGains()
    if lambda1 is not None:
        g = dataclasses.replace(g, lambda1=lambda1)
    Jm, Vm, Jn, Vn = (p.motor_inertia_kg_m2, p.motor_damping_nm_s_per_rad,
                      p.nozzle_inertia_kg_m2, p.nozzle_damping_nm_s_per_rad)
    H, Kr, Lb, Ng, eta_m = (p.moment_arm_m, p.shaft_stiffness_n_per_m, p.screw_lead_m,
                            p.gear_ratio, p.transmission_efficiency)
    N = Lb / (2 * math.pi * Ng * H * eta_m)
    Hm = Lb / (2 * math.pi * Ng)
    # the plant, x = (th_m, th_m', th_n, th_n'); Tl = H Kr (Hm th_m - H th_n)
    A = np.array([[0, 1, 0, 0],
                  [-N * H * Kr * Hm / Jm, -Vm / Jm, N * H * Kr * H / Jm, 0],
                  [0, 0, 0, 1],
                  [H * Kr * Hm / Jn, 0, -(H * Kr * H + bn) / Jn, -Vn / Jn]])
    plant = control.sample_system(control.ss(A, [[0], [1 / Jm], [0], [0]], np.eye(4),
                                             np.zeros((4, 1))), period_s, method='zoh')
    Ad, Bd = plant.A, plant.B[:, 0]
    # the law's constants
    T = period_s
    J_eq = Jm + N * Jn * Hm / H
    mass, b = J_eq / Hm, N * Hm / J_eq
    alpha = 1 - math.exp(-2 * math.pi * g.deflection_filter_hz * T)
    pole = math.exp(-g.observer_bandwidth_rad_s * T)
    ga, gr = 1 - pole * pole, (1 - pole) ** 2 / T
    # the fuzzy regressor at rest: Gaussians of spacing s crossing at 0.5 around the centre
    mu = np.array([2.0 ** (-4 * (i - (g.fuzzy_sets - 1) / 2) ** 2) for i in range(g.fuzzy_sets)])
    xi2 = (np.sum(mu ** 2) / np.sum(mu) ** 2) ** 2
    c1, c3 = T * g.lambda1 * b * xi2, T * g.lambda3 * b

    # z = (x (4), d_hat, th_hat, w_hat, q = F_hat, q_prev, gamma1, u_{k-1}, u_{k-2})
    def step(z, r):
        x, d, th, w, q, q_prev, gam, u1, u2 = z[:4], *z[4:]
        d = d + alpha * (H * x[2] - Hm * x[0] - d)                       # deflection filter
        acc = (u2 - Vm * w - N * (q_prev + gam)) / J_eq                 # observer: predict,
        th_p, w_p = th + T * (w + 0.5 * T * acc), w + T * acc
        inn = x[0] - th_p                                               # correct
        th, w = th_p + ga * inn, w_p + gr * inn
        e = H * r[0] - Hm * th - g.k_prime * d                          # (2, 19)
        e_dot = H * r[1] - Hm * w
        s = e_dot + g.k * e
        u = mass * (H * r[2] + g.k * e_dot) + Vm * w + N * q + mass * g.eta * s + N * gam
        x_next = Ad @ x + Bd * u1                                       # u_{k-1} acts now
        return np.concatenate([x_next, [d, th, w, q + c1 * s, q, gam + c3 * s, u, u1]])

    n = 12
    Acl = np.column_stack([step(col, np.zeros(3)) for col in np.eye(n)])
    Bcl = np.column_stack([step(np.zeros(n), col) for col in np.eye(3)])
    C = np.zeros((1, n))
    C[0, 2] = 1.0
    return control.ss(Acl, Bcl, C, np.zeros((1, 3)), period_s)


def linear_response(sys: control.StateSpace, f: float) -> complex:
    """theta_n / theta_ref for r = R e^{jwt}, r' = jw r, r'' = -w^2 r."""
    w = 2 * math.pi * f
    g = sys(cmath.exp(1j * w * sys.dt))[0]
    return complex(g[0] + 1j * w * g[1] - w * w * g[2])


def smc_channels(lambda1=None):
    channels = scenario('sine', 'ideal').channels
    if lambda1 is None:
        return channels
    return {n: dataclasses.replace(c, smc=dataclasses.replace(c.smc, lambda1=lambda1))
            for n, c in channels.items()}


def test_the_measured_smc_response_is_the_linearised_closed_loop():
    """0.1 deg dwells on the sine scenario's plant (Bn = 5 N m/rad), ideal sensors, against
    python-control's linear loop. With the fuzzy estimate's adaptation off the loop is linear
    below the torque limit (reached above about 25 Hz at 0.1 deg): within 0.01 dB and 0.1 deg
    from 2 to 20 Hz. As shipped, the fuzzy system learns the nozzle's friction as a function of
    angle and rate, which a linearisation at rest cannot hold: within 0.1 dB and 1 deg up to
    4 Hz (docs/acceptance.md gives the whole comparison)."""
    lin_off = linearised_smc_closed_loop(1e-3, 5.0, lambda1=0.0)
    lin = linearised_smc_closed_loop(1e-3, 5.0)
    for loop in (lin_off, lin):         # stable; the one mode on the unit circle is q - gamma1
        assert np.all(np.abs(loop.poles()) < 1.0 + 1e-9)       # (both integrate s), unobservable
    for lin_sys, lambda1, freqs, db, deg in ((lin_off, 0.0, (2.0, 6.0, 10.0, 20.0), 0.01, 0.1),
                                             (lin, None, (0.5, 2.0, 4.0), 0.1, 1.0)):
        (measured,) = measure_frequency_response(smc_channels(lambda1), controller='smc',
                                                 frequencies_hz=freqs, amplitudes_deg=(0.1,))
        for f, mag, ph in zip(freqs, measured.magnitude_db, measured.phase_deg):
            g = linear_response(lin_sys, f)
            assert mag == pytest.approx(20 * math.log10(abs(g)), abs=db), (lambda1, f)
            assert ph == pytest.approx(math.degrees(cmath.phase(g)), abs=deg), (lambda1, f)


def test_tvc_freqresp_prints_the_figures_and_writes_the_bode_plot(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'freqresp', '--controller', 'pid',
                           '--frequencies', '2', '20', '--amplitudes', '0.1', '1', '--json',
                           '--out', str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert [r['amplitude_deg'] for r in obj['responses']] == [0.1, 1.0]
    for r in obj['responses']:
        assert r['frequency_hz'] == [2.0, 20.0] and r['bandwidth_hz'] is not None
        assert set(r) >= {'magnitude_db', 'phase_deg', 'phase_90_hz', 'resonance_peak_db'}
    assert (tmp_path / 'bode.png').stat().st_size > 10_000
    assert json.loads((tmp_path / 'freqresp.json').read_text())['responses'] == obj['responses']
    bad = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'freqresp', '--frequencies',
                          '0'], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_a_recorded_sine_run_gives_the_dwell_of_the_same_frequency(tmp_path):
    """tvc sim --out writes the bag tvc hil --clock lockstep writes (the same trajectories,
    docs/ros2.md); tvc freqresp --bag reads its one dwell: the simulated dwell's G."""
    params = tmp_path / 'dwell.yaml'
    params.write_text('common:\n  reference:\n    profile: sine\n    amplitude_rad: '
                      f'{math.radians(0.1)!r}\n    period_s: 0.2\n')
    cli = [sys.executable, '-m', 'tvc_core.cli']
    sim = subprocess.run([*cli, 'sim', '--scenario', 'sine', '--duration', '3', '--params',
                          str(params), '--autopilot-rate', '1000', '--out',
                          str(tmp_path / 'run')], capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    proc = subprocess.run([*cli, 'freqresp', '--bag', str(tmp_path / 'run'), '--json'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    point = json.loads(proc.stdout)['points']['pitch']
    (dwell,) = measure_frequency_response(scenario('sine').channels, frequencies_hz=(5.0,),
                                          amplitudes_deg=(0.1,))
    assert point['frequency_hz'] == pytest.approx(5.0, rel=1e-4)
    assert point['magnitude_db'] == pytest.approx(dwell.magnitude_db[0], abs=0.01)
    assert point['phase_deg'] == pytest.approx(dwell.phase_deg[0], abs=0.1)
