"""The specification (docs/results.md), asserted on the defaults of ``tvc sim`` (seed 0)."""

import dataclasses
import math

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from tvc_core.analysis import divergence_rate, zero_dynamics_roots
from tvc_core.metrics import channel_metrics, trace_of_run
from tvc_core.params import ParameterError, ReferenceParams
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate
from tvc_core.spec import check_spec

CHANNELS = ('pitch', 'yaw')


def metrics(run, channel):
    return channel_metrics(trace_of_run(run.channels[channel]))


@pytest.mark.parametrize('sensors', ['realistic', 'ideal'])
@pytest.mark.parametrize('name', ['step', 'sine', 'robust'])
def test_smc_meets_the_specification(scenario_runs, name, sensors):
    run = scenario_runs(name, 'smc', sensors)
    assert not run.diverged
    for ch in CHANNELS:
        m = metrics(run, ch)
        checks = check_spec(name, m)
        assert checks and all(checks.values()), (ch, checks, m)


def test_step_numbers(scenario_runs):
    m = metrics(scenario_runs('step'), 'pitch')
    assert m['reference_kind'] == 'step'
    assert m['settling_time_s'] < 0.2
    assert m['overshoot_pct'] < 1.0
    assert m['steady_state_error_pct'] < 1.0
    assert m['peak_current_a'] <= 20.0


@pytest.mark.parametrize('name, rms_bound', [('sine', 0.02), ('robust', 0.04)])
def test_tracking_numbers(scenario_runs, name, rms_bound):
    for ch in CHANNELS:
        m = metrics(scenario_runs(name), ch)
        assert m['reference_kind'] == 'tracking'
        assert m['max_abs_error_deg'] < 0.1
        assert m['rms_error_after_2s_deg'] < rms_bound


def test_smc_beats_pid_on_robust_max_error(scenario_runs):
    for ch in CHANNELS:
        smc = metrics(scenario_runs('robust', 'smc'), ch)['max_abs_error_deg']
        pid = metrics(scenario_runs('robust', 'pid'), ch)['max_abs_error_deg']
        assert smc < pid


def test_pid_baseline_is_tuned_to_the_step_specification(scenario_runs):
    for ch in CHANNELS:
        checks = check_spec('step', metrics(scenario_runs('step', 'pid'), ch))
        assert all(checks.values()), checks


@pytest.mark.parametrize('name', ['sine', 'robust'])
def test_continuous_term_is_chattering_free_beside_sign_switching(scenario_runs, name):
    smooth = metrics(scenario_runs(name, 'smc'), 'pitch')['chattering']
    switching = metrics(scenario_runs(name, 'smc-sign'), 'pitch')['chattering']
    assert switching > 20.0 * smooth


def test_fuzzy_estimate_follows_the_friction(scenario_runs):
    """Fig. 6a: after learning, F_hat follows Fn (+-5 N m) to within 1 N m RMS."""
    run = scenario_runs('sine').channels['pitch']
    late = run.t > 8.0
    err = run.internals['friction_estimate_nm'][late] - run.friction_nm[late]
    assert np.sqrt(np.mean(err ** 2)) < 1.0
    assert np.max(np.abs(run.friction_nm[late])) > 4.0


def test_limits_hold_in_every_run(scenario_runs):
    """Judged on what the controller asks for, not on what the clamping plant lets through:
    in the specification's scenarios no law even computes a torque past the drive's limit
    (the largest, 1.28 N m, is the PID's on the step), and the nozzle never meets its stop."""
    for name in ('step', 'sine', 'robust'):
        for controller in ('smc', 'pid', 'smc-sign'):
            run = scenario_runs(name, controller)
            for ch in CHANNELS:
                r = run.channels[ch]
                assert np.max(np.abs(r.internals['torque_unsaturated_nm'])) <= r.torque_limit_nm
                assert np.max(np.abs(r.command_nm)) <= r.torque_limit_nm
                assert np.max(np.abs(r.applied_nm)) <= r.torque_limit_nm
                assert np.max(np.abs(r.state[:, 2])) < r.nozzle_limit_rad
                assert r.stop_hits == 0 and not np.any(r.at_stop)


def test_runs_are_deterministic_per_seed(scenario_runs):
    sc = scenario('robust')
    a = simulate(sc.channels, duration_s=2.0, seed=5)
    b = simulate(sc.channels, duration_s=2.0, seed=5)
    c = simulate(sc.channels, duration_s=2.0, seed=6)
    pa, pb, pc = (r.channels['pitch'].state[:, 2] for r in (a, b, c))
    assert np.array_equal(pa, pb)
    assert not np.array_equal(pa, pc)


def test_paper_law_as_printed_diverges():
    """Eqs. (19)-(27) with k' = 1.98, perfect states at 1 us, an unlimited drive: the shaft
    winds up at about the rate of the unstable zero dynamics, e^(1600 t)."""
    sc = scenario('step', 'ideal')
    c = sc.channels['pitch']
    c = dataclasses.replace(
        c, actuator=dataclasses.replace(c.actuator, max_current_a=1e4,
                                        nozzle_limit_rad=math.radians(28.0)),
        sensors=dataclasses.replace(c.sensors, rate_hz=1e6,
                                    transducer_range_rad=math.radians(30.0)))
    run = simulate({'pitch': c}, controller='smc-literal', rate_hz=1e6, duration_s=0.004,
                   literal_gains=sc.literal_gains, record_adaptive=False)
    r = run.channels['pitch']
    deflection = np.abs(r.state[:, 0] * 3.1831e-4 - r.state[:, 2] * 0.3447)
    i1, i2 = 1000, 2000                         # 1 ms and 2 ms
    rate = math.log(deflection[i2] / deflection[i1]) / 1e-3
    predicted = divergence_rate(1.98, c.actuator)
    assert predicted == pytest.approx(1620.0, rel=0.01)
    assert 0.7 * predicted < rate < 2.0 * predicted
    assert np.max(np.abs(r.shaft_torque_nm)) > 1e4          # N m: the shaft is winding up
    # the reduced law of this project, same conditions, stays put
    ok = simulate({'pitch': c}, controller='smc', rate_hz=1e6, duration_s=0.004,
                  record_adaptive=False).channels['pitch']
    assert np.max(np.abs(ok.shaft_torque_nm)) < 1e3


def test_zero_dynamics_stable_for_weights_below_one():
    for kp in (0.0, 0.5, 0.9):
        assert divergence_rate(kp) < 0.0
    assert np.all(np.abs(zero_dynamics_roots(0.0).imag) > 1000)  # lightly damped shaft pair
    with pytest.raises(ValueError):
        zero_dynamics_roots(1.0)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profile=st.sampled_from(['step', 'sine', 'chirp']),
       amplitude_deg=st.floats(-25.0, 25.0), offset_deg=st.floats(-12.0, 12.0),
       period=st.floats(0.2, 10.0), controller=st.sampled_from(['smc', 'pid']))
def test_nozzle_and_torque_stay_within_limits_for_random_references(
        profile, amplitude_deg, offset_deg, period, controller):
    sc = scenario('robust')
    ref = ReferenceParams(profile=profile, amplitude_rad=math.radians(amplitude_deg),
                          offset_rad=math.radians(offset_deg), period_s=period,
                          chirp_f1_hz=3.0, chirp_duration_s=0.6)
    chans = {'pitch': dataclasses.replace(sc.channels['pitch'], reference=ref)}
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        r = simulate(chans, controller=controller, duration_s=0.6,
                     record_adaptive=False).channels['pitch']
    assert np.max(np.abs(r.state[:, 2])) <= r.nozzle_limit_rad
    assert np.max(np.abs(r.command_nm)) <= r.torque_limit_nm      # the law's own clamp
    assert np.max(np.abs(r.applied_nm)) <= r.torque_limit_nm
    assert np.all(np.isfinite(r.state))
    assert r.stop_hits == 0          # the references stay 0.5 deg inside the stop, and so does it


def test_stale_reference_is_replaced_by_a_hold():
    """A reference older than supervisor.reference_timeout_s (0.5 s) is not extrapolated on:
    the controller holds the nozzle where the reference last was."""
    from tvc_core.reference import ReferenceSample
    from tvc_core.sensors import SensorSample
    from tvc_core.supervision import SupervisedController
    cfg = scenario('sine').channels['pitch']
    cc = SupervisedController('smc', cfg, 1e-3)
    cc.set_reference(ReferenceSample(0.0, 0.01, 0.1, 0.0))
    assert cc.tracker.at(0.2) == pytest.approx((0.03, 0.1, 0.0))
    held = cc.tracker.at(2.0)
    assert held[1] == 0.0 and held[2] == 0.0
    assert held[0] == pytest.approx(0.01 + 0.1 * 0.5)      # where it was at the timeout
    assert cc.tracker.at(5.0)[0] == held[0]
    assert 'stale' in cc.reference_problem
    out = cc.step(SensorSample(5.0, 0.0, 0.0))
    assert math.isfinite(out.torque_nm)
    cc.set_reference(ReferenceSample(5.0, -0.02))             # a fresh one takes over
    assert cc.tracker.at(5.01)[0] == pytest.approx(-0.02)


def test_channels_in_parallel_processes_give_the_same_run_to_the_bit():
    from tvc_core.sim import can_fork
    assert can_fork(), 'the test process has other threads: the run would not fork'
    sc = scenario('robust')
    one = simulate(sc.channels, duration_s=1.0, seed=3)
    two = simulate(sc.channels, duration_s=1.0, seed=3, jobs=2)
    assert (one.meta['processes'], two.meta['processes']) == (1, 2)
    for ch in CHANNELS:
        a, b = one.channels[ch], two.channels[ch]
        for field in ('t', 'ref', 'state', 'measured', 'command_nm', 'applied_nm',
                      'friction_nm', 'adaptive'):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (ch, field)
        assert all(np.array_equal(a.internals[k], b.internals[k], equal_nan=True)
                   for k in a.internals)


def test_a_diverging_channel_stops_the_run_alike_in_one_process_or_two(monkeypatch):
    """Every channel stops after the sample at which one of them stopped being finite, as
    one loop over all channels does, and the run says which."""
    from tvc_core import sim
    sc = scenario('robust')
    yaw_cfg = sc.channels['yaw']
    advance = sim.SimulatedChannel.advance

    def poisoned(self, command_nm, time_s=None):
        applied = advance(self, command_nm, time_s)
        if self.cfg is yaw_cfg and self.sample_index == 300:
            self.plant.x = [math.nan] * 4
        return applied
    monkeypatch.setattr(sim.SimulatedChannel, 'advance', poisoned)
    runs = [simulate(sc.channels, duration_s=1.0, jobs=j) for j in (1, 2)]
    assert [r.meta['processes'] for r in runs] == [1, 2]
    for r in runs:
        assert r.diverged == 'yaw: state not finite at t = 0.299000 s'
        assert {len(r.channels[ch].t) for ch in CHANNELS} == {300}
    assert np.array_equal(runs[0].channels['pitch'].state, runs[1].channels['pitch'].state)


def test_jobs_must_be_a_positive_integer():
    sc = scenario('step')
    for bad in (0, -1, 1.5):
        with pytest.raises(ParameterError, match='jobs'):
            simulate(sc.channels, duration_s=0.01, jobs=bad)
