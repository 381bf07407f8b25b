"""The trust boundary without ROS: who is obeyed, which stamps count, what a bad message costs.

Each of the hostile inputs found on a shared bench (issue 7) is reproduced here on the core
objects the nodes run -- tvc_core.authority, .inputs, .drive, .controller_loop -- with serialized
messages built by tvc_core.cdr, on a clock the test owns (so nothing depends on load).
"""

import math

from hypothesis import given, settings, strategies as st
import pytest

from tvc_core import cdr, inputs
from tvc_core.authority import session_token, SourceBinding, token_node
from tvc_core.controller_loop import ControllerLoop
from tvc_core.drive import Drive
from tvc_core.inputs import InputError, SensorStream, StampWindow
from tvc_core.interface import motor_joint, nozzle_joint
from tvc_core.model import ActuatorConstants
from tvc_core.params import ActuatorParams, CHANNEL_NAMES, DriveParams, InputParams
from tvc_core.scenarios import scenario

MOTORS = [motor_joint(ch) for ch in CHANNEL_NAMES]
NOZZLES = [nozzle_joint(ch) for ch in CHANNEL_NAMES]
RATIO = ActuatorConstants.of(ActuatorParams()).nozzle_per_motor_rad
PERIOD_NS = 1_000_000
T0 = 1_700_000_000 * 10**9          # the wall clock at the start of every test here

DRIVE = session_token('/tvc_plant')
AUTOPILOT = session_token('/tvc_autopilot')
CONTROLLER = session_token('/tvc_controller')
ROGUE = session_token('/rogue_script')


def sample_bytes(which, stamp_ns, value, token=DRIVE):
    names = MOTORS if which == 'motor' else NOZZLES
    return cdr.JointStateEncoder(names, token).encode(stamp_ns, [value, value])


def reference_bytes(stamp_ns, angle, rate=0.0, token=AUTOPILOT):
    return cdr.JointTrajectoryEncoder(NOZZLES, token).encode(stamp_ns, [angle, angle],
                                                             [rate, rate], [0.0, 0.0])


def big_reference(stamp_ns, points, token=AUTOPILOT):
    """A valid trajectory of ``points`` points, serialized by rclpy."""
    from rclpy.serialization import serialize_message
    from tvc_ros.messages import reference_message
    msg = reference_message(stamp_ns, NOZZLES, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], token)
    msg.points = msg.points * points
    return serialize_message(msg)


def command_bytes(stamp_ns, torques, token=CONTROLLER):
    return cdr.JointStateEncoder(MOTORS, token).encode(stamp_ns, effort=torques)


# ---- authority ---------------------------------------------------------------------------------
def test_a_binding_obeys_the_first_sender_until_it_falls_silent():
    b = SourceBinding('torque commands', release_after_s=0.5)
    assert b.check(CONTROLLER, 0.0) == ''
    b.accept(CONTROLLER, 0.0)
    why = b.check(ROGUE, 0.1)
    assert ROGUE in why and CONTROLLER in why, why
    assert b.check('', 0.2).endswith('without a sender identity (header.frame_id) refused')
    assert 'not a session token' in b.check('tvc_controller', 0.2)
    assert b.check(CONTROLLER, 0.3) == ''
    b.accept(CONTROLLER, 0.3)
    assert b.refused == {ROGUE: 1, '': 1, 'tvc_controller': 1}
    assert b.check(ROGUE, 0.79) != ''            # 0.49 s after the bound one was heard
    assert b.check(ROGUE, 0.81) == ''            # silent 0.51 s: released, the next may bind
    assert b.bound == ''


def test_a_refused_message_does_not_keep_a_binding_alive_nor_binds():
    b = SourceBinding('references', release_after_s=0.5)
    assert b.check(AUTOPILOT, 0.0) == ''
    assert b.bound == ''                         # only a message that passed everything binds
    b.accept(AUTOPILOT, 0.0)
    for t in (0.2, 0.4, 0.5):
        assert b.check(ROGUE, t)
    assert b.expire(0.51) and b.bound == ''


def test_an_expected_node_is_the_only_one_that_may_bind():
    b = SourceBinding('torque commands', 0.5, expected_node='/tvc_controller')
    assert 'only /tvc_controller is trusted' in b.check(ROGUE, 0.0)
    assert b.check(session_token('/tvc_controller'), 0.0) == ''
    assert token_node(CONTROLLER) == '/tvc_controller' and token_node('junk') == ''


# ---- stamps and sizes --------------------------------------------------------------------------
def stream(**kw):
    params = InputParams(**kw)
    return SensorStream(MOTORS, NOZZLES, SourceBinding('sensor samples', 0.5),
                        StampWindow(params.max_stamp_lead_s, params.max_sample_age_s),
                        params.max_message_bytes)


def test_a_sample_stamped_an_hour_ahead_is_refused_and_later_samples_still_count():
    s = stream()
    now = T0
    s.offer('motor', sample_bytes('motor', now, 0.0), now, 0.0)
    with pytest.raises(InputError, match='1 h ahead'):
        s.offer('motor', sample_bytes('motor', now + 3600 * 10**9, 0.0), now, 0.0)
    assert s.newest['motor'] == now
    for k in range(1, 5):
        assert s.offer('motor', sample_bytes('motor', now + k * PERIOD_NS, 0.0),
                       now + k * PERIOD_NS, 0.001 * k) == now + k * PERIOD_NS
    assert s.inputs['motor'].record.by_reason == {'stamp': 1}


def test_samples_too_old_or_out_of_order_are_refused():
    s = stream()
    s.offer('motor', sample_bytes('motor', T0, 0.0), T0, 0.0)
    with pytest.raises(InputError, match='behind'):
        s.offer('motor', sample_bytes('motor', T0 - 25 * PERIOD_NS, 0.0), T0, 0.0)
    s.offer('motor', sample_bytes('motor', T0 + PERIOD_NS, 0.0), T0 + PERIOD_NS, 0.001)
    with pytest.raises(InputError, match='before the newest'):
        s.offer('motor', sample_bytes('motor', T0 + 500_000, 0.0), T0 + PERIOD_NS, 0.001)


def test_an_oversized_message_is_refused_before_it_is_decoded(monkeypatch):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.frame_id = DRIVE
    msg.name = [f'joint_{i}' for i in range(10_000)] + MOTORS
    msg.position = [0.0] * len(msg.name)
    data = serialize_message(msg)

    def decoding(*args, **kwargs):
        raise AssertionError('an oversized message was decoded')
    monkeypatch.setattr(inputs, 'decode_joint_state', decoding)
    s = stream()
    with pytest.raises(InputError, match='refused undecoded'):
        s.offer('motor', data, T0, 0.0)
    assert s.inputs['motor'].record.by_reason == {'oversized': 1}
    assert s.binding.bound == ''


def test_a_thousand_point_reference_is_refused_undecoded():
    loop = controller_loop()
    why = loop.offer_reference(big_reference(T0, 1000), T0, 0.0)
    assert 'refused undecoded' in why
    assert loop.references.binding.bound == ''


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.binary(max_size=300))
def test_any_bytes_are_refused_with_one_line_or_accepted(data):
    s = stream()
    try:
        s.offer('motor', data, T0, 0.0)
    except InputError as exc:
        assert '\n' not in str(exc) and str(exc)


# ---- the drive ---------------------------------------------------------------------------------
def drive(lockstep=False, **kw):
    return Drive(MOTORS, [1.5, 1.5], 1e-3, DriveParams(**kw), InputParams(), lockstep=lockstep)


def test_the_drive_obeys_only_the_controller_it_is_bound_to():
    d = drive()
    d.sampled(T0)
    assert d.offer(command_bytes(T0, [0.3, -0.3]), 0.0) == T0
    d.sampled(T0 + PERIOD_NS)
    assert d.offer(command_bytes(T0, [1.5, -1.5], ROGUE), 0.0005) is None
    assert d.offer(command_bytes(T0 + PERIOD_NS, [1.5, -1.5], ROGUE), 0.0006) is None
    applied = d.command_for(T0 + PERIOD_NS, 0.001)
    assert applied.torques_nm == (0.3, -0.3) and applied.command_stamp_ns == T0
    record = d.diagnostics('tvc_plant: drive', 0.001)
    assert record.level == 'ERROR' and ROGUE in record.message, record
    assert d.stats()['refused_senders'] == {ROGUE: 2}


def test_the_drive_applies_a_command_only_to_intervals_after_its_sample():
    d = drive()
    for k in range(3):
        d.sampled(T0 + k * PERIOD_NS)
    assert d.offer(command_bytes(T0 + 3 * PERIOD_NS, [0.1, 0.1]), 0.0) is None   # not taken
    assert d.future_refused == 1
    d.offer(command_bytes(T0 + PERIOD_NS, [0.1, 0.1]), 0.0)
    d.offer(command_bytes(T0 + 2 * PERIOD_NS, [0.2, 0.2]), 0.0)
    # the interval starting at sample 2 takes the answer to sample 1, never the one to 2
    assert d.command_for(T0 + 2 * PERIOD_NS, 0.0).torques_nm == (0.1, 0.1)
    assert d.command_for(T0 + 3 * PERIOD_NS, 0.0).torques_nm == (0.2, 0.2)


def test_the_drive_refuses_a_command_that_answers_an_old_sample():
    d = drive(max_command_age_periods=5)
    for k in range(200):
        d.sampled(T0 + k * PERIOD_NS)
    d.offer(command_bytes(T0, [0.4, 0.4]), 0.0)          # computed from a sample 199 ms old
    off = d.command_for(T0 + 199 * PERIOD_NS, 0.001)
    assert off.torques_nm == (0.0, 0.0) and off.why_off == 'newest command too old'
    assert d.stale_refused == 1
    d.offer(command_bytes(T0 + 195 * PERIOD_NS, [0.4, 0.4]), 0.002)
    assert d.command_for(T0 + 199 * PERIOD_NS, 0.002).torques_nm == (0.4, 0.4)


def test_the_drive_watchdog_and_saturation():
    d = drive()
    d.sampled(T0)
    d.offer(command_bytes(T0, [5.0, math.nan]), 0.0)
    assert d.command_for(T0 + PERIOD_NS, 0.01).torques_nm == (1.5, 0.0)
    assert d.saturated == [1, 0] and d.nonfinite == [0, 1]
    assert d.command_for(T0 + PERIOD_NS, 0.051).torques_nm == (0.0, 0.0)
    assert d.watchdog_tripped and d.diagnostics('d', 0.051).level == 'ERROR'


def test_after_a_stall_the_drive_waits_for_a_command_from_after_it():
    d = drive()
    d.sampled(T0)
    d.offer(command_bytes(T0, [0.2, 0.2]), 0.0)
    resync = T0 + 300 * PERIOD_NS
    d.stalled(0.3, resync, 0.3)
    d.sampled(resync)
    d.offer(command_bytes(T0, [0.2, 0.2]), 0.3)
    assert d.command_for(resync, 0.3).why_off in ('resynchronising after a stall',
                                                  'newest command too old')
    d.offer(command_bytes(resync, [0.1, 0.1]), 0.3005)
    d.sampled(resync + PERIOD_NS)
    assert d.command_for(resync + PERIOD_NS, 0.301).torques_nm == (0.1, 0.1)
    assert d.diagnostics('d', 0.301).level == 'ERROR'       # for a while after the stall


def test_a_lockstep_drive_applies_exactly_the_answer_to_the_sample_before():
    d = drive(lockstep=True)
    assert d.command_for(0, 0.0).torques_nm == (0.0, 0.0)      # nothing before sample 0
    d.sampled(0)
    d.sampled(PERIOD_NS)
    d.offer(command_bytes(PERIOD_NS, [0.1, 0.1]), 0.0)
    assert not d.answered(0) and d.answered(PERIOD_NS)
    # the interval from sample 1 waits for the answer to sample 0, never takes the newer one
    assert d.command_for(PERIOD_NS, 0.0).why_off
    d.offer(command_bytes(0, [0.3, 0.3]), 0.0)
    assert d.command_for(PERIOD_NS, 0.0).torques_nm == (0.3, 0.3)
    assert d.command_for(2 * PERIOD_NS, 0.0).torques_nm == (0.1, 0.1)
    assert d.command_for(3 * PERIOD_NS, 0.0).torques_nm == (0.0, 0.0)


# ---- the controller ----------------------------------------------------------------------------
def controller_loop(token=CONTROLLER, drive_says='', **kw):
    """A ControllerLoop; ``drive_says`` is what the drive reports it obeys ('' = free, None =
    nothing heard yet)."""
    sc = scenario('robust')
    params = InputParams(**kw.pop('inputs', {}))
    loop = ControllerLoop('smc', [sc.channels[ch] for ch in CHANNEL_NAMES], CHANNEL_NAMES,
                          MOTORS, NOZZLES, 1e-3, params, token, **kw)
    if drive_says is not None:
        loop.set_drive_commander(drive_says)
    return loop


class Bench:
    """A drive and an autopilot feeding one ControllerLoop on a clock the test owns."""

    def __init__(self, loop):
        self.loop, self.k, self.commands = loop, 0, []

    @property
    def now_ns(self):
        return T0 + self.k * PERIOD_NS

    def period(self, ref=0.0, extra=()):
        """One period: the drive's sample, a reference every 10 ms, anything ``extra``
        (callables of the bench), then the controller's tick half a period later."""
        now, now_s = self.now_ns, self.k * 1e-3
        motor = 0.0
        noise = 1e-6 * ((self.k * 7919) % 5 - 2)     # a live transducer moves
        self.loop.offer_sensor('motor', sample_bytes('motor', now, motor), now, now_s)
        self.loop.offer_sensor('nozzle', sample_bytes('nozzle', now, RATIO * motor + noise),
                               now, now_s)
        if self.k % 10 == 0:
            self.loop.offer_reference(reference_bytes(now, ref), now, now_s)
        for inject in extra:
            inject(self)
        out = self.loop.tick(now_s + 0.0005)
        self.commands += [(self.k, o) for o in out if o.send_command]
        self.k += 1
        return out

    def run(self, periods, **kw):
        for _ in range(periods):
            self.period(**kw)


def test_arming_needs_both_sensors_and_a_reference():
    loop = controller_loop()
    assert loop.arm() == (False, 'no motor or nozzle sensor sample yet')
    loop.offer_sensor('motor', sample_bytes('motor', T0, 0.0), T0, 0.0)
    loop.offer_sensor('nozzle', sample_bytes('nozzle', T0, 0.0), T0, 0.0)
    ok, why = loop.arm()
    assert not ok and 'no valid reference yet' in why
    loop.offer_reference(reference_bytes(T0, 0.0), T0, 0.0)
    assert loop.arm()[0] and loop.commanding


def test_a_controller_never_armed_sends_no_command():
    bench = Bench(controller_loop())
    bench.run(200)
    assert bench.commands == []
    ok, _ = bench.loop.arm()
    assert ok
    bench.run(5)
    assert len(bench.commands) == 5 and all(o.stamp_ns == T0 + k * PERIOD_NS
                                            for k, o in bench.commands)


def test_no_channel_arms_before_the_drive_has_said_whom_it_obeys():
    loop = controller_loop(auto_arm=True, drive_says=None)
    bench = Bench(loop)
    bench.run(100)
    assert bench.commands == [] and 'has not said' in loop.arm()[1]
    loop.drive_has_no_commander_topic()           # a driver without the topic: the operator's call
    assert loop.arm()[0]


def test_a_second_controller_refuses_to_arm_while_the_drive_obeys_another():
    second = controller_loop(session_token('/tvc_controller'), auto_arm=True,
                             drive_says=CONTROLLER)
    bench = Bench(second)
    bench.run(100)
    assert bench.commands == [] and all(cc.state == 'disarmed' for cc in second.channels)
    ok, why = second.arm()
    assert not ok and CONTROLLER in why
    second.set_drive_commander('')                      # the other one let go of the drive
    assert second.arm()[0]


def test_a_controller_the_drive_stops_obeying_disarms():
    loop = controller_loop()
    bench = Bench(loop)
    bench.run(50)
    loop.arm()
    loop.set_drive_commander(CONTROLLER)
    bench.run(5)
    loop.set_drive_commander(ROGUE)
    assert not loop.commanding and any('obeys' in t for _, t in loop.events)
    n = len(bench.commands)
    bench.run(20)
    assert len(bench.commands) == n


def test_references_from_a_second_autopilot_are_not_followed():
    loop = controller_loop(auto_arm=True)
    bench = Bench(loop)
    rogue = [lambda b: b.loop.offer_reference(reference_bytes(b.now_ns, 0.1, token=ROGUE),
                                              b.now_ns, b.k * 1e-3)]
    bench.run(100, ref=0.01, extra=rogue)
    assert all(cc.tracker.reference.angle_rad == 0.01 for cc in loop.channels)
    diag = loop.diagnostics('tvc_controller', 0.1)[-1]
    assert diag.level == 'ERROR' and ROGUE in diag.message
    assert loop.stats()['senders']['references']['refused_senders'] == {ROGUE: 100}


def test_the_error_names_the_refused_sender_whatever_was_refused_after_it():
    # found by the end-to-end attack: an oversized reference after the rogue ones hid the
    # rogue's name from the ERROR that its refusal raised
    loop = controller_loop(auto_arm=True)
    bench = Bench(loop)
    rogue = [lambda b: b.loop.offer_reference(reference_bytes(b.now_ns, 0.1, token=ROGUE),
                                              b.now_ns, b.k * 1e-3)]
    bench.run(20, ref=0.01, extra=rogue)
    loop.offer_reference(b'\0' * 100_000, bench.now_ns, bench.k * 1e-3)
    diag = loop.diagnostics('tvc_controller', bench.k * 1e-3)[-1]
    assert diag.level == 'ERROR' and ROGUE in diag.message and 'oversized' not in diag.message \
        and 'refused undecoded' in diag.message


def test_a_guard_problem_of_one_channel_does_not_hide_the_other_channels():
    # found by a reviewer: both channels' guard problems were kept under one kind, so a yaw
    # clamp in the same message hid a pitch rejection from the diagnostics
    import math
    loop = controller_loop(auto_arm=True)
    bench = Bench(loop)
    bench.run(20, ref=0.01)
    data = cdr.JointTrajectoryEncoder(NOZZLES, AUTOPILOT).encode(
        bench.now_ns, [math.nan, 0.2], [0.0, 0.0], [0.0, 0.0])
    loop.offer_reference(data, bench.now_ns, bench.k * 1e-3)
    diag = loop.diagnostics('tvc_controller', bench.k * 1e-3)[-1]
    assert 'pitch: non-finite reference rejected' in diag.message, diag.message
    assert 'yaw: angle' in diag.message and 'clamped' in diag.message, diag.message


def test_forged_samples_latch_nothing_and_the_loop_goes_on_at_once():
    loop = controller_loop(auto_arm=True)
    bench = Bench(loop)
    bench.run(50)
    assert all(cc.state == 'armed' for cc in loop.channels)
    forged = [lambda b: b.loop.offer_sensor('motor', sample_bytes('motor', b.now_ns + 3600 * 10**9,
                                                                  0.0), b.now_ns, b.k * 1e-3),
              lambda b: b.loop.offer_sensor('nozzle', sample_bytes('nozzle', b.now_ns, 5.0,
                                                                   ROGUE), b.now_ns, b.k * 1e-3)]
    start = len(bench.commands)
    bench.run(100, extra=forged)
    # every period was answered, from the drive's own samples, and nothing faulted
    assert [o.stamp_ns for _, o in bench.commands[start:]] == \
        [T0 + k * PERIOD_NS for k in range(50, 150)]
    assert all(cc.state == 'armed' and cc.faults == 0 for cc in loop.channels)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(st.lists(st.tuples(st.sampled_from(['motor', 'nozzle', 'reference']),
                          st.sampled_from([DRIVE, AUTOPILOT, ROGUE, '', 'x#1']),
                          st.integers(-10**12, 10**13),
                          st.floats(allow_nan=True, allow_infinity=True, width=32)),
                min_size=1, max_size=60))
def test_after_any_burst_of_bad_input_the_loop_recovers_within_a_bounded_time(burst):
    """Whatever arrives -- any sender, stamp or value, on any input -- once it stops, good data
    brings every channel back to driving within the re-arm time (a sensor dropout resumes by
    itself after ``rearm_samples``; a data fault needs the re-arm the test then gives)."""
    loop = controller_loop(auto_arm=True)
    bench = Bench(loop)
    bench.run(30)
    for which, token, offset, value in burst:
        stamp = bench.now_ns + offset
        if which == 'reference':
            loop.offer_reference(reference_bytes(stamp, value, token=token), bench.now_ns,
                                 bench.k * 1e-3)
        else:
            loop.offer_sensor(which, sample_bytes(which, stamp, value, token), bench.now_ns,
                              bench.k * 1e-3)
        bench.period()
    bench.run(150)                          # good data: a data fault has cleared by now
    loop.arm()
    bench.run(150)
    assert all(cc.state == 'armed' for cc in loop.channels), [cc.reason for cc in loop.channels]
    last = [o.stamp_ns for _, o in bench.commands[-10:]]
    assert last == [T0 + k * PERIOD_NS for k in range(bench.k - 10, bench.k)]


# ---- resuming after a dropout ------------------------------------------------------------------

def moving_sample(i):
    """Sample ``i`` (1 kHz) of a nozzle moving slowly, transducer and encoder agreeing."""
    from tvc_core.sensors import SensorSample
    nozzle = 1e-3 * math.sin(i * 1e-2)
    return SensorSample(i * 1e-3, nozzle / RATIO, nozzle, 0.0, 0.0)


def armed_channel():
    from tvc_core.params import ChannelConfig
    from tvc_core.reference import ReferenceSample
    from tvc_core.supervision import ARMED, SupervisedController
    cc = SupervisedController('smc', ChannelConfig(), 1e-3, auto_arm=True, rearm_samples=100)
    cc.set_reference(ReferenceSample(0.0, 0.0, 0.0, 0.0))
    for i in range(50):
        cc.step(moving_sample(i))
    assert cc.state == ARMED
    return cc


@pytest.mark.parametrize('lost, resumes_after', [(36, 36), (2, 5), (400, 100)])
def test_a_dropout_resumes_after_as_many_consistent_samples_as_it_lost(lost, resumes_after):
    """A 36 ms stall costs about 36 ms of zero torque, not the 100 samples a fault needs; a
    short one at least MIN_RESUME_SAMPLES, a long one at most rearm_samples."""
    from tvc_core.supervision import ARMED, FAULT, MIN_RESUME_SAMPLES
    assert MIN_RESUME_SAMPLES == 5
    cc = armed_channel()
    cc.dropout('sensor samples stale', 0.05 + lost * 1e-3)
    assert cc.state == FAULT
    first = 50 + lost                  # the stream comes back: samples 50 .. first-1 were lost
    states = []
    for i in range(first, first + 150):
        cc.step(moving_sample(i))
        states.append(cc.state)
    assert states.index(ARMED) + 1 == resumes_after, states.index(ARMED)


def test_bad_data_still_needs_the_full_rearm_and_an_arm():
    from tvc_core.supervision import DISARMED, FAULT
    cc = armed_channel()
    cc.fault('encoder jump', 0.05)
    states = []
    for i in range(50, 170):
        cc.step(moving_sample(i))
        states.append(cc.state)
    assert states[98] == FAULT and states[99] == DISARMED and states[-1] == DISARMED
