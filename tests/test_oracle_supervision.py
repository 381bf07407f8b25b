"""Sensor supervision and arming, sample by sample, with the limits typed in as numbers.

The defaults under test (docs/safety.md, "Fail-safe"): an encoder step implying more than
5000 rad/s, a transducer reading repeated 50 times, transducer and encoder disagreeing by more
than 0.0035 rad of nozzle angle from their offset at the first sample; a fault clears to
DISARMED after 100 consistent samples, a dropout resumes by itself.
"""

import dataclasses
import math

import pytest

from tvc_core.params import ChannelConfig, SensorParams
from tvc_core.reference import ReferenceSample
from tvc_core.sensors import SensorSample
from tvc_core.supervision import ARMED, DISARMED, FAULT, SensorSupervisor, SupervisedController

T = 1e-3
RATIO = 6.0e-3 / (2 * math.pi * 3.0) / 0.3447        # Hm / H: nozzle radians per motor radian
MAX_RATE, FROZEN, DISAGREE, REARM = 5000.0, 50, 0.0035, 100


def test_the_limits_are_the_documented_ones():
    p = ChannelConfig().supervisor
    assert (p.max_motor_rate_rad_s, p.frozen_samples, p.max_disagreement_rad) == (
        MAX_RATE, FROZEN, DISAGREE)
    assert (p.sensor_timeout_periods, p.reference_timeout_s) == (50, 0.5)
    assert (p.max_reference_rate_rad_s, p.max_reference_accel_rad_s2) == (1.0, 100.0)


def live(k, motor=0.0, offset=0.0):
    """Sample k of a consistent stream: the transducer follows the motor and moves a little."""
    return SensorSample(k * T, motor, RATIO * motor + offset + 1e-7 * (k % 3))


def supervisor(model='realistic'):
    cfg = ChannelConfig()
    cfg = dataclasses.replace(cfg, sensors=SensorParams(model=model))
    return SensorSupervisor(cfg, T)


def test_a_consistent_stream_passes():
    s = supervisor()
    for k in range(500):
        assert s.check(live(k, 0.01 * k, offset=1e-3)) == '', k


def test_a_transducer_repeating_its_reading_50_times_is_frozen():
    s = supervisor()
    assert s.check(SensorSample(0.0, 0.0, 1e-4)) == ''
    for k in range(1, FROZEN):                        # 49 repeats: a quiet transducer
        assert s.check(SensorSample(k * T, 0.0, 1e-4)) == '', k
    why = s.check(SensorSample(FROZEN * T, 0.0, 1e-4))   # the 50th repeat
    assert why == f'nozzle transducer frozen for {FROZEN} samples'
    assert s.check(SensorSample((FROZEN + 1) * T, 0.0, 1.1e-4)) == ''   # it moved again


def test_a_change_restarts_the_frozen_count_and_ideal_sensors_are_not_checked():
    s = supervisor()
    for k in range(3 * FROZEN):
        value = 1e-4 if (k // (FROZEN - 1)) % 2 == 0 else 2e-4     # 48 repeats, then a change
        assert s.check(SensorSample(k * T, 0.0, value)) == '', k
    ideal = supervisor('ideal')
    for k in range(3 * FROZEN):
        assert ideal.check(SensorSample(k * T, 0.0, 0.0)) == ''
    silent = supervisor()
    silent.noisy = False
    for k in range(3 * FROZEN):
        assert silent.check(SensorSample(k * T, 0.0, 0.0)) == ''


def test_an_encoder_jump_beyond_5000_rad_s_is_a_fault():
    s = supervisor()
    assert s.check(SensorSample(0.0, 0.0, 0.0)) == ''
    ok = MAX_RATE * T * 0.999
    assert s.check(SensorSample(T, ok, RATIO * ok + 1e-7)) == ''
    why = s.check(SensorSample(2 * T, ok + MAX_RATE * T * 1.01, RATIO * ok))
    assert why.startswith('encoder jump of 5.05 rad in 1 ms (more than 5000 rad/s)'), why


def test_the_jump_limit_scales_with_the_gap_but_never_below_one_period():
    s = supervisor()
    s.check(SensorSample(0.0, 0.0, 0.0))
    step = MAX_RATE * 0.01 * 0.9                    # 10 ms later: 45 rad is possible
    assert s.check(SensorSample(0.01, step, RATIO * step)) == ''
    s2 = supervisor()
    s2.check(SensorSample(0.0, 0.0, 0.0))
    big = MAX_RATE * T * 1.5                        # 0.1 ms later: still judged over 1 ms
    assert s2.check(SensorSample(1e-4, big, RATIO * big)).startswith('encoder jump')


def test_transducer_and_encoder_disagreeing_beyond_their_first_offset_is_a_fault():
    s = supervisor()
    assert s.check(SensorSample(0.0, 1.0, RATIO * 1.0 + 0.002)) == ''    # the offset: 2 mrad
    assert s.check(SensorSample(T, 1.0, RATIO * 1.0 + 0.002 + 0.99 * DISAGREE)) == ''
    why = s.check(SensorSample(2 * T, 1.0, RATIO * 1.0 + 0.002 - 1.01 * DISAGREE))
    assert why == ('transducer and encoder disagree by '
                   f'{math.degrees(-1.01 * DISAGREE):.3f} deg of nozzle angle '
                   f'(limit {math.degrees(DISAGREE):.3f})')


@pytest.mark.parametrize('sample, reason', [
    (SensorSample(0.0, math.nan, 0.0), 'non-finite sensor value'),
    (SensorSample(0.0, 0.0, math.inf), 'non-finite sensor value'),
    (SensorSample(math.nan, 0.0, 0.0), 'non-finite sample stamp'),
])
def test_non_finite_samples_are_faults(sample, reason):
    assert supervisor().check(sample) == reason


def test_a_sample_stamped_before_the_previous_one_is_a_fault_and_not_remembered():
    s = supervisor()
    s.check(SensorSample(1.0, 0.0, 0.0))
    assert s.check(SensorSample(0.9975, 0.0, 0.0)) == \
        'sample stamped 2.500 ms before the previous one'
    assert s.last.stamp_s == 1.0
    s.reset()
    assert s.last is None and s.offset is None and s.identical_readings == 0


# ---- arming and faults -----------------------------------------------------------------------
def controller(**kw):
    cc = SupervisedController('smc', ChannelConfig(), T, **kw)
    return cc


def test_disarmed_at_start_zero_torque_until_a_reference_arms_it():
    cc = controller(auto_arm=True)
    assert (cc.state, cc.reason) == (DISARMED, 'not armed yet')
    out = cc.step(live(0))
    assert out.torque_nm == 0.0 and all(math.isnan(v) for v in out.internals)
    assert cc.state == DISARMED                                  # no reference yet
    cc.set_reference(ReferenceSample(0.0, math.radians(1.0)))
    out = cc.step(live(1))
    assert cc.state == ARMED and out.torque_nm != 0.0
    assert cc.last_reference == (math.radians(1.0), 0.0, 0.0)


def test_without_auto_arm_only_an_arm_drives_and_a_disarm_holds():
    cc = controller(auto_arm=False)
    assert cc.arm() == (False, 'no valid reference yet')
    cc.set_reference(ReferenceSample(0.0, 0.01))
    assert cc.step(live(0)).torque_nm == 0.0 and cc.state == DISARMED
    assert cc.arm() == (True, 'armed') and cc.state == ARMED
    assert cc.step(live(1)).torque_nm != 0.0
    cc.disarm()
    assert (cc.state, cc.reason) == (DISARMED, 'disarmed on request')
    assert cc.step(live(2)).torque_nm == 0.0 and not cc.auto_arm
    cc.arm_blocked = 'the drive obeys another controller'
    assert cc.arm() == (False, 'the drive obeys another controller')


def armed():
    cc = controller(auto_arm=False)
    cc.set_reference(ReferenceSample(0.0, 0.01))
    cc.arm()
    for k in range(10):
        cc.step(live(k))
    return cc


def test_a_bad_sample_faults_at_once_and_100_consistent_ones_clear_to_disarmed():
    cc = armed()
    out = cc.step(SensorSample(10 * T, math.nan, 0.0))
    assert out.torque_nm == 0.0 and cc.state == FAULT
    assert (cc.faults, cc.reason) == (1, 'non-finite sensor value')
    assert cc.last_fault == 'non-finite sensor value (t = 0.010 s)' and cc.fault_time_s == 0.01
    assert cc.arm()[0] is False                                 # not while in fault
    for k in range(11, 11 + REARM - 1):
        assert cc.step(live(k)).torque_nm == 0.0 and cc.state == FAULT, k
    cc.step(live(11 + REARM - 1))                               # the 100th consistent one
    assert cc.state == DISARMED
    assert cc.reason == 'fault cleared: consistent stream; re-arm to drive'
    assert cc.faults == 1
    assert cc.arm() == (True, 'armed')


def test_a_bad_sample_in_fault_restarts_the_count():
    cc = armed()
    cc.step(SensorSample(10 * T, math.nan, 0.0))
    for k in range(11, 60):
        cc.step(live(k))
    cc.step(SensorSample(60 * T, 0.0, math.nan))
    assert cc.faults == 1                                      # still the same fault
    for k in range(61, 61 + REARM - 1):
        cc.step(live(k))
    assert cc.state == FAULT
    cc.step(live(61 + REARM - 1))
    assert cc.state == DISARMED


def test_a_dropout_resumes_a_driving_channel_by_itself():
    cc = armed()
    cc.dropout('sensor samples stale', 0.05)
    assert cc.state == FAULT and cc.resume_when_consistent and cc.faults == 1
    cc.dropout('sensor samples stale', 0.06)                    # again, while in it
    assert cc.resume_when_consistent and cc.faults == 1
    for k in range(100, 100 + REARM):
        cc.step(live(k))
    assert cc.state == ARMED
    assert cc.reason == 'resumed after a sensor dropout: consistent stream'
    idle = controller(auto_arm=False)
    idle.dropout('sensor samples stale', 0.0)
    for k in range(REARM):
        idle.step(live(k))
    assert idle.state == DISARMED                             # it was not driving


def test_a_dropout_does_not_resume_while_another_controller_commands_the_drive():
    cc = armed()
    cc.dropout('sensor samples stale', 0.05)
    cc.arm_blocked = 'the drive obeys another controller'
    for k in range(100, 100 + REARM):
        cc.step(live(k))
    assert cc.state == DISARMED


def test_a_law_that_computes_a_non_finite_torque_faults_the_channel():
    cc = armed()
    cc.law.gamma1 = math.nan
    out = cc.step(live(20))
    assert out.torque_nm == 0.0 and cc.state == FAULT
    assert cc.reason.startswith("controller 'smc' computed a non-finite torque (nan) at the "
                                'sample stamped ')


def test_a_fault_resets_the_law_on_the_next_arm():
    cc = armed()
    assert cc.law.gamma1 != 0.0
    cc.fault('test', 0.1)
    for k in range(200, 200 + REARM):
        cc.step(live(k))
    cc.arm()
    assert cc.law.gamma1 == 0.0 and cc.law.deflection is None


def test_reconfigure_takes_new_limits_and_gains_but_keeps_the_state():
    cc = armed()
    cfg = ChannelConfig()
    new = dataclasses.replace(cfg, smc=dataclasses.replace(cfg.smc, k=10.0),
                              supervisor=dataclasses.replace(cfg.supervisor, frozen_samples=5,
                                                             reference_timeout_s=0.1))
    cc.reconfigure(new)
    assert cc.state == ARMED and cc.law.gains.k == 10.0
    assert cc.supervisor.limits.frozen_samples == 5 and cc.tracker.timeout_s == 0.1


def test_a_reference_is_clamped_by_the_guard_before_the_tracker_sees_it():
    """15 deg asked, 9.5 deg (the stop minus the margin) followed, rate and acceleration
    zeroed; the guard's own result says so."""
    cc = controller(auto_arm=True)
    result = cc.set_reference(ReferenceSample(0.0, math.radians(15.0), 0.3, 2.0))
    assert result.accepted and result.clamped
    assert result.sample.angle_rad == pytest.approx(math.radians(9.5), rel=1e-12)
    assert (result.sample.rate_rad_s, result.sample.accel_rad_s2) == (0.0, 0.0)
    assert result.reason == 'angle 15.000 deg clamped to +-9.500 deg'
    assert cc.reference_problem == result.reason
    assert cc.tracker.reference == result.sample
    fast = cc.set_reference(ReferenceSample(0.01, 0.0, -3.0, -500.0))
    assert fast.sample.rate_rad_s == -1.0 and fast.sample.accel_rad_s2 == -100.0
    assert fast.reason.startswith('rate -171.9 deg/s clamped to +-57.3 deg/s; accel ')
    bad = cc.set_reference(ReferenceSample(0.02, math.nan))
    assert not bad.accepted and bad.sample == fast.sample
    assert bad.reason == 'non-finite reference rejected'
    assert cc.tracker.at(0.02) == pytest.approx((-0.015, -2.0, -100.0))   # extrapolated 10 ms


def test_edges_of_the_sample_checks():
    """A repeated stamp is no fault; a jump of exactly the limit passes; a silent transducer
    (no noise configured) is never judged frozen; a reading that changes restarts the count."""
    s = supervisor()
    s.check(SensorSample(0.0, 0.0, 1e-4))
    assert s.check(SensorSample(0.0, 0.0, 1.1e-4)) == ''
    assert s.check(SensorSample(0.001, 5.0, 5.0 * RATIO + 1e-4)) == ''   # 5000 rad/s x 1 ms
    slow = supervisor()
    slow.check(SensorSample(0.0, 0.0, 0.0))
    assert 'in 999 ms' in slow.check(SensorSample(0.999, 6000.0, 6000.0 * RATIO))
    cfg = dataclasses.replace(ChannelConfig(), sensors=SensorParams(transducer_noise_rad=0.0))
    quiet = SensorSupervisor(cfg, T)
    for k in range(3 * FROZEN):
        assert quiet.check(SensorSample(k * T, 0.0, 0.0)) == ''
    s = supervisor()
    for k in range(FROZEN + 1):
        s.check(SensorSample(k * T, 0.0, 1e-4))
    k0 = FROZEN + 1
    assert s.check(SensorSample(k0 * T, 0.0, 2e-4)) == ''            # it moved
    for k in range(1, FROZEN):
        assert s.check(SensorSample((k0 + k) * T, 0.0, 2e-4)) == '', k
    assert 'frozen' in s.check(SensorSample((k0 + FROZEN) * T, 0.0, 2e-4))


def test_a_fresh_channel_has_no_history():
    cc = controller()
    assert (cc.faults, cc.fault_time_s, cc.last_fault) == (0, None, '')
    assert cc.last_reference == (0.0, 0.0, 0.0) and cc.arm_blocked == ''
    cc.fault('first', 0.5)
    cc.fault('again', 0.6)                          # still the same fault: counted once
    assert cc.faults == 1 and cc.last_fault == 'first (t = 0.500 s)'
    for k in range(REARM):
        cc.step(live(k))
    cc.fault('second', 0.9)
    assert cc.faults == 2 and cc.fault_time_s == 0.9


def test_a_dropout_during_a_data_fault_does_not_resume_by_itself():
    cc = armed()
    cc.step(SensorSample(10 * T, math.nan, 0.0))            # bad data: FAULT
    cc.dropout('sensor samples stale', 0.02)                # and then the samples stop
    assert cc.reason == 'sensor samples stale' and not cc.resume_when_consistent
    for k in range(100, 100 + REARM):
        cc.step(live(k))
    assert cc.state == DISARMED                             # an explicit arm is needed


def test_arm_says_armed_and_the_law_failing_keeps_its_internals():
    cc = armed()
    assert cc.reason == 'armed'
    cc.law.gamma1 = math.nan
    out = cc.step(live(20))
    assert len(out.internals) == 11 and math.isnan(out.internals[-1])   # u_raw: NaN


def test_a_channel_builds_its_law_with_the_delay_and_literal_gains_given():
    from tvc_core.controllers import PaperGains
    cc = SupervisedController('smc', ChannelConfig(), T, delay_samples=2)
    assert len(cc.law.observer.pending) == 3
    lit = SupervisedController('smc-literal', ChannelConfig(), T, literal_gains=PaperGains.step())
    assert lit.law.gains == PaperGains.step()


@pytest.mark.parametrize('kind', ['pid', 'smc-sign', 'smc-literal'])
def test_reconfigure_takes_each_kind_of_gains(kind):
    cc = SupervisedController(kind, ChannelConfig(), T)
    cfg = ChannelConfig()
    new = dataclasses.replace(cfg, pid=dataclasses.replace(cfg.pid, kp_nm_per_rad=5.0),
                              smc=dataclasses.replace(cfg.smc, eta=9.0))
    cc.reconfigure(new)                                     # the printed law has no retune
    assert cc.cfg is new
    if kind == 'pid':
        assert cc.law.gains.kp_nm_per_rad == 5.0
    elif kind == 'smc-sign':
        assert cc.law.gains.eta == 9.0 and cc.law.gains.switching == 'sign'
