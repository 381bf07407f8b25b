"""Property-based fuzzing of the input boundaries.

What a misbehaving driver, autopilot, YAML file or ``ros2 param set`` can hand the suite:

* the message decoding and validation (``tvc_core.cdr``, ``tvc_core.inputs``) return
  well-formed values or raise InputError;
* the reference guard never lets a non-finite or out-of-limit reference through;
* a SupervisedController returns a finite torque within the drive limit, and zero unless armed,
  for any sequence of sensor samples, references and arm / disarm / fault requests;
* the parameter loader (``from_mapping`` / ``load_yaml``) gives a valid configuration or a
  one-line ParameterError naming the offending key;
* a ParameterSet on a real rclpy node either refuses a set (value unchanged) or takes it
  (value reflects it and is valid).

Tests marked ``xfail(strict=True)`` pin bugs found by this fuzzing: each carries an explicit
``@example`` (or is a plain test) that reproduces the bug, so it fails deterministically until
the bug is fixed -- then it XPASSes, which fails the suite as a reminder to drop the mark.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import re
import tempfile

from hypothesis import (HealthCheck, assume, event, example, given, note, settings,
                        strategies as st)
import pytest
import yaml

from tvc_core.model import ActuatorConstants
from tvc_core.params import (ChannelConfig, ParameterError, SensorParams, check_value,
                             describe, from_mapping, load_yaml, to_mapping)
from tvc_core.reference import ReferenceGuard, ReferenceSample
from tvc_core.sensors import SensorSample
from tvc_core.supervision import ARMED, FAULT, SupervisedController

SETTINGS = dict(deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# ---- shared strategies --------------------------------------------------------------------------
any_float = st.floats(allow_nan=True, allow_infinity=True)
nasty_floats = st.one_of(any_float, st.sampled_from([math.nan, math.inf, -math.inf, 1e308,
                                                     -1e308, 5e-324, -0.0, 0.0]))
FIELDS = dict(describe(ChannelConfig))                     # 'smc.k' -> dataclasses.Field
# (the plug-in laws' sections are given under their own names, none is installed here)
SECTIONS = {f.name: type(getattr(ChannelConfig(), f.name))
            for f in dataclasses.fields(ChannelConfig) if not f.metadata.get('law_sections')}
SECTION_FIELDS = {s: {f.name: f for f in dataclasses.fields(c)} for s, c in SECTIONS.items()}


def _get(obj, dotted):
    for part in dotted.split('.'):
        obj = getattr(obj, part)
    return obj


def _same(a, b):
    """Equal, with NaN equal to NaN."""
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a)
                      and math.isnan(b))


# =================================================================================================
# messages.py
# =================================================================================================
from builtin_interfaces.msg import Time                                   # noqa: E402
from sensor_msgs.msg import JointState                                     # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint      # noqa: E402

from rclpy.serialization import serialize_message                          # noqa: E402

from tvc_core.cdr import decode_joint_state, decode_joint_trajectory      # noqa: E402
from tvc_core.inputs import InputError as MessageError, joint_values, reference_values  # noqa


def parse_joint_positions(msg, wanted, what, with_velocity=False):
    """What the controller takes from a sensor message: rclpy serializes it, the core's
    decoder and validation read it back."""
    fields = decode_joint_state(serialize_message(msg))
    pos = joint_values(fields.names, fields.position, wanted, what)
    vel = [math.nan] * len(pos)
    if with_velocity and len(fields.velocity):
        vel = joint_values(fields.names, fields.velocity, wanted, what, 'velocities')
    return fields.stamp_ns, pos, vel


def parse_reference(msg, wanted):
    fields = decode_joint_trajectory(serialize_message(msg))
    return fields.stamp_ns, reference_values(fields.joint_names, fields.points, wanted)


JOINTS = ['pitch_motor', 'yaw_motor', 'pitch_nozzle', 'yaw_nozzle']
# what a ROS string can hold: UTF-8 (no lone surrogates) that ends at its first NUL
ros_chars = st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00')
joint_name = st.one_of(st.sampled_from(JOINTS), st.text(ros_chars, max_size=12))
stamps = st.builds(Time, sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
value_lists = st.lists(nasty_floats, max_size=6)


@st.composite
def joint_states(draw):
    names = draw(st.lists(joint_name, max_size=6))
    n = len(names)
    # mostly the right length (so the value checks are reached), sometimes not
    same = st.lists(nasty_floats, min_size=n, max_size=n)
    position = draw(st.one_of(same, same, same, value_lists))
    velocity = draw(st.one_of(same, st.just([]), value_lists))
    msg = JointState(name=names, position=position, velocity=velocity,
                     effort=draw(value_lists))
    msg.header.stamp = draw(stamps)
    msg.header.frame_id = draw(st.text(ros_chars, max_size=5))
    return msg


@st.composite
def wanted_names(draw, names):
    return draw(st.lists(st.sampled_from(list(names) + JOINTS), max_size=4))


def expected_joint_positions(msg, wanted, with_velocity):
    """Independent model of parse_joint_positions: the result, or None for 'must raise'."""
    names = list(msg.name)
    if len(msg.position) != len(names) or any(w not in names for w in wanted):
        return None
    idx = [names.index(w) for w in wanted]
    pos = [msg.position[i] for i in idx]
    if not all(math.isfinite(p) for p in pos):
        return None
    vel = [math.nan] * len(idx)
    if with_velocity and len(msg.velocity):
        if len(msg.velocity) != len(names):
            return None
        vel = [msg.velocity[i] for i in idx]
        if not all(math.isfinite(v) for v in vel):
            return None                 # a measured rate must be a number
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, pos, vel


@settings(max_examples=400, **SETTINGS)
@given(data=st.data(), msg=joint_states(), with_velocity=st.booleans())
def test_parse_joint_positions_returns_validated_values_or_message_error(data, msg,
                                                                         with_velocity):
    wanted = data.draw(wanted_names(msg.name), label='wanted')
    expected = expected_joint_positions(msg, wanted, with_velocity)
    try:
        got = parse_joint_positions(msg, wanted, 'fuzz sensors', with_velocity)
    except MessageError as exc:
        assert expected is None, f'refused a valid message: {exc}'
        assert str(exc).startswith('fuzz sensors: ') and '\n' not in str(exc)
        return
    assert expected is not None, f'accepted an invalid message: {got}'
    stamp, pos, vel = got
    assert type(stamp) is int and stamp == expected[0]
    assert len(pos) == len(vel) == len(wanted)
    assert all(type(p) is float and math.isfinite(p) for p in pos)
    assert pos == expected[1]
    assert all(_same(a, b) for a, b in zip(vel, expected[2]))
    if not with_velocity:
        assert all(math.isnan(v) for v in vel)


@settings(max_examples=50, **SETTINGS)
@example(velocity=math.inf)
@given(velocity=st.sampled_from([math.inf, -math.inf]))
def test_parse_joint_positions_never_returns_infinite_velocity(velocity):
    msg = JointState(name=['pitch_motor'], position=[0.1], velocity=[velocity])
    try:
        _, _, vel = parse_joint_positions(msg, ['pitch_motor'], 'motor sensors', True)
    except MessageError:
        return
    # NaN is the parser's own "rate not measured"; an infinite rate is neither valid nor absent
    assert all(math.isfinite(v) or math.isnan(v) for v in vel), vel


@st.composite
def trajectories(draw):
    names = draw(st.lists(joint_name, max_size=5))
    n = len(names)
    same = st.lists(nasty_floats, min_size=n, max_size=n)
    points = []
    for _ in range(draw(st.sampled_from([1, 1, 1, 0, 2]))):
        points.append(JointTrajectoryPoint(
            positions=draw(st.one_of(same, same, value_lists)),
            velocities=draw(st.one_of(same, st.just([]), value_lists)),
            accelerations=draw(st.one_of(same, st.just([]), value_lists)),
            effort=draw(value_lists)))
    msg = JointTrajectory(joint_names=names, points=points)
    msg.header.stamp = draw(stamps)
    return msg


def expected_reference(msg, wanted):
    if len(msg.points) != 1:
        return None
    p, names = msg.points[0], list(msg.joint_names)
    n = len(names)
    if len(p.positions) != n or len(p.velocities) not in (0, n) \
            or len(p.accelerations) not in (0, n) or any(w not in names for w in wanted):
        return None
    out = []
    for w in wanted:
        i = names.index(w)
        out.append((p.positions[i], p.velocities[i] if len(p.velocities) else 0.0,
                    p.accelerations[i] if len(p.accelerations) else 0.0))
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, out


@settings(max_examples=400, **SETTINGS)
@given(data=st.data(), msg=trajectories())
def test_parse_reference_then_guard_never_passes_bad_references(data, msg):
    wanted = data.draw(wanted_names(msg.joint_names), label='wanted')
    expected = expected_reference(msg, wanted)
    try:
        stamp, refs = parse_reference(msg, wanted)
    except MessageError as exc:
        assert expected is None, f'refused a valid reference: {exc}'
        assert str(exc).startswith('reference: ') and '\n' not in str(exc)
        return
    assert expected is not None, 'accepted an invalid reference'
    assert type(stamp) is int and stamp == expected[0]
    assert len(refs) == len(wanted)
    for got, want in zip(refs, expected[1]):
        assert len(got) == 3 and all(type(v) is float for v in got)
        assert all(_same(a, b) for a, b in zip(got, want))
    # the controller node feeds these through its guard: nothing bad may come out of it
    limit = math.radians(9.5)
    guard = ReferenceGuard(limit, 1.0, 100.0)
    for angle, rate, acc in refs:
        res = guard.check(ReferenceSample(stamp * 1e-9, angle, rate, acc))
        s = res.sample
        assert all(math.isfinite(v) for v in dataclasses.astuple(s))
        assert abs(s.angle_rad) <= limit and abs(s.rate_rad_s) <= 1.0
        assert abs(s.accel_rad_s2) <= 100.0
        assert res.accepted == all(math.isfinite(v) for v in (angle, rate, acc))


# =================================================================================================
# reference.py: ReferenceGuard
# =================================================================================================
ref_samples = st.builds(ReferenceSample, nasty_floats, nasty_floats, nasty_floats, nasty_floats)
plausible_refs = st.builds(ReferenceSample, st.floats(-10, 10), st.floats(-0.3, 0.3),
                           st.floats(-3, 3), st.floats(-300, 300))


@settings(max_examples=300, **SETTINGS)
@given(limit=st.floats(1e-4, 0.6), max_rate=st.one_of(st.floats(1e-3, 100), st.just(math.inf)),
       max_acc=st.one_of(st.floats(1e-3, 1e5), st.just(math.inf)),
       samples=st.lists(st.one_of(ref_samples, plausible_refs), min_size=1, max_size=20))
def test_reference_guard_rejects_non_finite_and_clamps_to_limits(
        limit, max_rate, max_acc, samples):
    guard = ReferenceGuard(limit, max_rate, max_acc)
    last = None
    for sample in samples:
        res = guard.check(sample)
        out = res.sample
        values = (sample.stamp_s, sample.angle_rad, sample.rate_rad_s, sample.accel_rad_s2)
        assert all(math.isfinite(v) for v in dataclasses.astuple(out)), res
        assert abs(out.angle_rad) <= limit, res
        assert abs(out.rate_rad_s) <= max_rate and abs(out.accel_rad_s2) <= max_acc, res
        if not all(math.isfinite(v) for v in values):
            assert not res.accepted and res.reason
            assert guard.last == last, 'a rejected reference replaced the last valid one'
            if last is not None:
                assert out == last, 'rejection did not keep the last valid reference'
            else:
                assert out.angle_rad == 0.0 and out.rate_rad_s == 0.0
            continue
        assert res.accepted and guard.last == out
        assert out.stamp_s == sample.stamp_s
        within = (abs(sample.angle_rad) <= limit and abs(sample.rate_rad_s) <= max_rate
                  and abs(sample.accel_rad_s2) <= max_acc)
        assert res.clamped == (not within) and bool(res.reason) == (not within)
        if within:
            assert out == sample
        elif abs(sample.angle_rad) > limit:
            assert out.angle_rad == math.copysign(limit, sample.angle_rad)
            assert out.rate_rad_s == 0.0 and out.accel_rad_s2 == 0.0
        else:
            assert out.angle_rad == sample.angle_rad
        last = out


# =================================================================================================
# supervisor.py: SupervisedController and SensorSupervisor
# =================================================================================================
CFG_REALISTIC = ChannelConfig()
CFG_IDEAL = dataclasses.replace(ChannelConfig(), sensors=SensorParams(model='ideal'))
RATIO = ActuatorConstants.of(CFG_REALISTIC.actuator).nozzle_per_motor_rad
KINDS = ['smc', 'smc-sign', 'pid', 'smc-literal']

# sensor events. 'walk': a plausible next sample (motor moves a little, the transducer follows
# at the gear ratio) with a random stamp step (incl. 0, backwards and huge, but inside what
# integer-nanosecond ROS stamps can carry); 'raw': any values; 'frozen': the same values again.
stamp_steps = st.one_of(st.sampled_from([1e-3, 1e-3, 1e-3, 0.0, -1e-3, -5.0, 0.5, 1e3, 1e9]),
                        st.floats(-10.0, 10.0))
walk = st.tuples(st.just('walk'), st.one_of(st.just(1e-3), st.just(1e-3), stamp_steps),
                 st.one_of(st.floats(-0.5, 0.5), st.floats(-1e-3, 1e-3)),
                 st.one_of(st.just(0.0), st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3),
                           st.floats(-0.1, 0.1)),
                 st.one_of(st.just(math.nan), nasty_floats), st.one_of(st.just(math.nan),
                                                                       nasty_floats))
raw = st.tuples(st.just('raw'), stamp_steps, nasty_floats, nasty_floats, nasty_floats,
                nasty_floats)
frozen = st.tuples(st.just('frozen'), st.just(1e-3), st.just(0.0), st.just(0.0), st.just(0.0),
                   st.just(0.0))
reference_event = st.tuples(st.just('ref'), st.floats(-1.0, 1.0),
                            st.one_of(nasty_floats, st.floats(-0.3, 0.3)),
                            st.one_of(nasty_floats, st.floats(-3, 3)),
                            st.one_of(nasty_floats, st.floats(-300, 300)), st.just(0.0))
command = st.tuples(st.sampled_from(['arm', 'disarm', 'fault']), *[st.just(0.0)] * 5)
events = st.lists(st.one_of(*[walk] * 8, raw, frozen, reference_event, command),
                  min_size=1, max_size=60)
first_reference = st.one_of(st.just([]), *[st.tuples(st.just('ref'), st.just(0.0),
                                                     st.floats(-0.2, 0.2), st.floats(-0.5, 0.5),
                                                     st.floats(-50, 50), st.just(0.0)).map(
                                                         lambda e: [e])] * 4)

STAMP_BOUND = 1e10     # ROS stamps: int32 seconds + uint32 nanoseconds


def _run_channel(kind, cfg, auto_arm, rearm, evs):
    """Drive a SupervisedController through ``evs``; check the safety properties at each step."""
    cc = SupervisedController(kind, cfg, 1e-3, auto_arm=auto_arm, rearm_samples=rearm)
    limit = cfg.actuator.torque_limit_nm
    sp = cfg.supervisor
    t, motor, nozzle = 0.0, 0.0, 0.0
    explicit_arm = False         # an explicit, successful arm() since the last fault
    faulted = driven = False
    for ev in evs:
        what, a, b, c, d, e = ev
        if what == 'ref':
            before = cc.tracker.reference
            res = cc.set_reference(ReferenceSample(t + a, b, c, d))
            if all(math.isfinite(v) for v in (b, c, d)):
                assert res.accepted and cc.tracker.reference == res.sample
            else:
                assert not res.accepted and cc.tracker.reference == before
            r = cc.tracker.reference
            if r is not None:
                assert abs(r.angle_rad) <= cc.tracker.limit_rad
                assert abs(r.rate_rad_s) <= sp.max_reference_rate_rad_s
                assert abs(r.accel_rad_s2) <= sp.max_reference_accel_rad_s2
            continue
        if what == 'arm':
            prev = cc.state
            ok, why = cc.arm()
            if prev == FAULT or cc.tracker.reference is None:
                assert not ok and why and cc.state == prev
            else:
                assert ok and cc.state == ARMED
            explicit_arm = explicit_arm or ok
            continue
        if what == 'disarm':
            cc.disarm()
            assert cc.state != ARMED
            explicit_arm = False
            continue
        if what == 'fault':
            cc.fault('fuzz', t)
            assert cc.state == FAULT
            explicit_arm, faulted = False, True
            continue
        # a sensor sample
        t = max(-STAMP_BOUND, min(STAMP_BOUND, t + a))
        if what == 'walk':
            motor = motor + b if math.isfinite(motor) else b
            nozzle = RATIO * motor + c
            rates = (d, e)
        elif what == 'raw':
            motor, nozzle, rates = b, c, (d, e)
        else:
            rates = (math.nan, math.nan)
        y = SensorSample(t, motor, nozzle, *rates)
        out = cc.step(y)
        u = out.torque_nm
        note(f'{kind} {y} -> {u} {cc.state} ({cc.reason})')
        assert isinstance(u, float) and math.isfinite(u), (u, cc.state)
        assert abs(u) <= limit, u
        if cc.state != ARMED:
            assert u == 0.0, (u, cc.state)
        if not (math.isfinite(motor) and math.isfinite(nozzle)):
            assert cc.state == FAULT, 'a non-finite sensor value did not fault the channel'
        if cc.state == FAULT:
            explicit_arm, faulted = False, True
        if cc.state == ARMED:
            assert cc.tracker.reference is not None
            assert explicit_arm or (auto_arm and not faulted), \
                'armed without an arm request after a fault'
        ref = cc.last_reference
        assert all(math.isfinite(v) for v in ref) and abs(ref[0]) <= cc.tracker.limit_rad, ref
        driven = driven or u != 0.0
    event(f'torque applied: {driven}; ended {cc.state}')
    return cc


@settings(max_examples=400, **SETTINGS)
@given(kind=st.sampled_from(KINDS), cfg=st.sampled_from([CFG_REALISTIC, CFG_IDEAL]),
       auto_arm=st.booleans(), rearm=st.sampled_from([1, 3, 100]), first=first_reference,
       arm_first=st.booleans(), evs=events)
def test_channel_controller_torque_is_finite_bounded_and_zero_unless_armed(
        kind, cfg, auto_arm, rearm, first, arm_first, evs):
    prelude = [('walk', 1e-3, 0.0, 0.0, math.nan, math.nan), ('arm',) + (0.0,) * 5]
    _run_channel(kind, cfg, auto_arm, rearm, first + (prelude if arm_first else []) + evs)


@settings(max_examples=60, **SETTINGS)
@given(kind=st.sampled_from(KINDS), n=st.integers(3, 20), bad=st.integers(0, 19),
       value=st.sampled_from([math.nan, math.inf, -math.inf]), which=st.sampled_from([1, 2]))
def test_non_finite_sample_faults_a_driving_channel_at_once(kind, n, bad, value, which):
    """A channel that is really driving (armed on a clean stream) drops to FAULT, zero torque."""
    cc = SupervisedController(kind, CFG_REALISTIC, 1e-3)
    cc.set_reference(ReferenceSample(0.0, 0.01))
    bad = min(bad, n - 1)
    for k in range(n):
        sample = [k * 1e-3, 1e-4 * k, RATIO * 1e-4 * k + 1e-6 * (k % 3)]
        if k == bad:
            sample[which] = value
        u = cc.step(SensorSample(*sample)).torque_nm
        if k < bad:
            assert cc.state == ARMED and math.isfinite(u)
        else:
            assert cc.state == FAULT and u == 0.0 and cc.faults == 1
            assert not cc.arm()[0]


@settings(max_examples=20, **SETTINGS)
@example(kind='smc', stamp=math.nan)
@given(kind=st.sampled_from(KINDS), stamp=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_stamp_faults_the_channel(kind, stamp):
    cc = SupervisedController(kind, CFG_REALISTIC, 1e-3)
    cc.set_reference(ReferenceSample(0.0, 0.01))
    assert math.isfinite(cc.step(SensorSample(0.0, 0.0, 0.0)).torque_nm)
    u = cc.step(SensorSample(stamp, 0.0, 0.0)).torque_nm
    assert math.isfinite(u), f'torque {u} for a sample stamped {stamp}'
    assert cc.state == FAULT, f'state {cc.state!r} after a sample stamped {stamp}'
    u = cc.step(SensorSample(2e-3, 0.0, 0.0)).torque_nm     # a good sample afterwards
    assert math.isfinite(u)


@settings(max_examples=20, **SETTINGS)
@example(kind='smc', before=1, after=1)
@given(kind=st.sampled_from(KINDS), before=st.integers(1, 5), after=st.integers(1, 5))
def test_disarm_request_sticks_with_auto_arm(kind, before, after):
    cc = SupervisedController(kind, CFG_REALISTIC, 1e-3, auto_arm=True)
    cc.set_reference(ReferenceSample(0.0, 0.01))
    k = 0
    for _ in range(before):
        cc.step(SensorSample(k * 1e-3, 0.0, 0.0))
        k += 1
    assert cc.state == ARMED
    cc.disarm()
    for _ in range(after):
        u = cc.step(SensorSample(k * 1e-3, 0.0, 0.0)).torque_nm
        k += 1
        assert cc.state != ARMED and u == 0.0, f'{cc.state!r}, torque {u} after disarm()'


@settings(max_examples=20, **SETTINGS)
@example(kind='smc', motor=-1.7e308)
@given(kind=st.sampled_from(['smc', 'smc-sign', 'pid']),
       motor=st.sampled_from([-1.7e308, 1.7e308, 1e308]))
def test_huge_consistent_samples_after_a_huge_stamp_gap_keep_torque_finite(kind, motor):
    cc = SupervisedController(kind, CFG_REALISTIC, 1e-3)
    cc.set_reference(ReferenceSample(0.0, 0.01))
    for t, m in [(0.0, 0.0), (1e305, motor), (2e305, motor), (3e305, motor)]:
        u = cc.step(SensorSample(t, m, RATIO * m)).torque_nm
        assert math.isfinite(u) and abs(u) <= 1.5, f'torque {u} in state {cc.state!r}'


# =================================================================================================
# tvc_core/params.py: from_mapping, load_yaml
# =================================================================================================
# keys without line breaks, so "one line" is testable (see the xfail test for keys with them)
safe_text = st.text(st.characters(blacklist_categories=('Cc', 'Cs', 'Zl', 'Zp')), max_size=8)
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), nasty_floats,
                    st.text(max_size=8))
any_value = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=3),
                                                      st.dictionaries(safe_text, c, max_size=3)),
                         max_leaves=6)


def good_value(f):
    meta = f.metadata
    if meta['choices']:
        return st.sampled_from(meta['choices'])
    low, high = meta['low'], meta['high']
    if f.type == 'int':
        return st.integers(low, high)
    return st.floats(low, high, exclude_min=meta['low_open'])


def edge_value(f):
    meta = f.metadata
    low, high = meta['low'], meta['high']
    if meta['choices']:
        wrong = [c * 2 if isinstance(c, str) else c + 1 for c in meta['choices']]
        return st.one_of(st.sampled_from(wrong),
                         st.sampled_from([str(c).upper() for c in meta['choices']]))
    vals = [low, high, low - 1, high + 1, math.nan, math.inf, -math.inf, True, False,
            str(low), None]
    if f.type == 'float':
        vals += [math.nextafter(low, -math.inf), math.nextafter(high, math.inf),
                 int(high), int(low), high * (1 + 1e-9)]
    else:
        vals += [float(low), float(high), 2**63, -2**63]
    return st.sampled_from(vals)


def field_value(f):
    return st.one_of(good_value(f), good_value(f), edge_value(f), any_value)


unknown_key = st.one_of(safe_text, st.sampled_from(['k ', 'K', 'smc.k', 'kp', 'lambda2', '']))


@st.composite
def section_mapping(draw, section):
    fields = SECTION_FIELDS[section]
    names = draw(st.lists(st.sampled_from(sorted(fields)), unique=True, max_size=4))
    m = {n: draw(field_value(fields[n]), label=f'{section}.{n}') for n in names}
    if draw(st.integers(0, 9)) == 0:
        key = draw(unknown_key)
        if key not in fields:
            m[key] = draw(any_value)
    return m


@st.composite
def config_mappings(draw):
    kind = draw(st.integers(0, 19))
    if kind == 0:
        return draw(st.one_of(scalars, st.lists(scalars, max_size=3)))     # not a mapping
    top = {}
    for s in draw(st.lists(st.sampled_from(sorted(SECTIONS)), unique=True, max_size=4)):
        top[s] = draw(st.one_of(section_mapping(s), section_mapping(s), section_mapping(s),
                                st.none(), scalars, st.lists(scalars, max_size=2)))
    if kind == 1:
        key = draw(unknown_key)
        if key not in SECTIONS:
            top[key] = draw(any_value)
    return top


def oracle(mapping):
    """Independent rule set: the set of offending key paths ('' if the mapping is valid)."""
    if mapping is None:
        return set()
    if not isinstance(mapping, dict):
        return {'<top>'}
    bad = {str(k) for k in mapping if k not in SECTIONS}
    if bad:
        return bad
    merged = {s: to_mapping(getattr(ChannelConfig(), s)) for s in SECTIONS}
    for s, sub in mapping.items():
        if sub is None:
            continue
        if not isinstance(sub, dict):
            bad.add(s)
            continue
        unknown = {f'{s}.{k}' for k in sub if k not in SECTION_FIELDS[s]}
        if unknown:
            bad |= unknown
            continue
        errors = set()
        for name, v in sub.items():
            f = SECTION_FIELDS[s][name]
            meta, key = f.metadata, f'{s}.{name}'
            if f.type == 'float':
                ok = isinstance(v, (int, float)) and not isinstance(v, bool) \
                    and math.isfinite(float(v))
                if ok:
                    v = float(v)
            elif f.type == 'int':
                ok = isinstance(v, int) and not isinstance(v, bool)
            else:
                ok = isinstance(v, str)
            if ok and meta['choices']:
                ok = v in meta['choices']
            elif ok:
                low, high = meta['low'], meta['high']
                ok = not (low is not None and (v <= low if meta['low_open'] else v < low)) \
                    and not (high is not None and v > high)
            if not ok:
                errors.add(key)
            else:
                merged[s][name] = v
        if not errors and s == 'disturbance' and merged[s]['end_s'] < merged[s]['start_s']:
            errors.add('disturbance.end_s')
        if not errors and s == 'effects' and merged[s]['voltage_limit_v'] > 0 \
                and merged[s]['current_loop_bandwidth_hz'] == 0:
            errors.add('effects.voltage_limit_v')
        bad |= errors
    if bad:
        return bad
    if merged['sensors']['transducer_range_rad'] < merged['actuator']['nozzle_limit_rad']:
        bad.add('sensors.transducer_range_rad')
    if merged['reference']['limit_margin_rad'] >= merged['actuator']['nozzle_limit_rad']:
        bad.add('reference.limit_margin_rad')
    return bad


def assert_valid_config(cfg):
    assert isinstance(cfg, ChannelConfig)
    for key, f in describe(ChannelConfig):
        v = _get(cfg, key)
        assert type(v) is {'float': float, 'int': int, 'str': str}[f.type], (key, v)
        assert check_value(key, v, f) == v           # finite, in range, an allowed choice
    assert from_mapping(ChannelConfig, to_mapping(cfg)) == cfg      # the cross rules hold


def assert_names_offending_key(msg, offending, prefix=''):
    assert len(msg.splitlines()) == 1, f'not one line: {msg!r}'
    assert msg.startswith(prefix), msg
    body = msg[len(prefix):]
    # unprintable key names are quoted (repr) so the message stays one line
    forms = set()
    for k in offending:
        head, dot, last = str(k).rpartition('.')
        forms |= {str(k), repr(k), head + dot + repr(last)}
    assert any(body.startswith(k + ':') or body.startswith(k + ' = ') for k in forms), \
        f'{msg!r} does not start with one of {sorted(offending)}'


def _mixed_key_types(m):
    """Unknown keys that cannot be sorted together, at a level from_mapping reads."""
    def unsortable(keys):
        try:
            sorted(keys)
        except TypeError:
            return True
        return False
    if not isinstance(m, dict):
        return False
    return unsortable([k for k in m if k not in SECTIONS]) or any(
        unsortable([k for k in sub if k not in SECTION_FIELDS[n]])
        for n, sub in m.items() if n in SECTIONS and isinstance(sub, dict))


def check_mapping_result(mapping, run, prefix=''):
    offending = oracle(mapping)
    try:
        cfg = run()
    except ParameterError as exc:
        assert offending, f'a valid mapping was refused: {exc}'
        assert_names_offending_key(str(exc), offending, prefix)
        return None
    assert not offending, f'accepted although {sorted(offending)} are wrong: {mapping!r}'
    assert_valid_config(cfg)
    default = ChannelConfig()
    given_keys = {f'{s}.{k}': v for s, sub in (mapping or {}).items() if isinstance(sub, dict)
                  for k, v in sub.items()}
    for key, f in describe(ChannelConfig):
        want = given_keys.get(key, _get(default, key))
        assert _get(cfg, key) == want, (key, _get(cfg, key), want)
    return cfg


@settings(max_examples=600, **SETTINGS)
@given(mapping=config_mappings())
def test_from_mapping_gives_valid_config_or_names_the_offending_key(mapping):
    check_mapping_result(mapping, lambda: from_mapping(ChannelConfig, mapping))


@settings(max_examples=100, **SETTINGS)
@given(mapping=config_mappings(), k=st.floats(1.0, 100.0), kp=st.floats(0.0, 1e3))
def test_from_mapping_on_a_base_keeps_the_base(mapping, k, kp):
    base = from_mapping(ChannelConfig, {'smc': {'k': k}, 'pid': {'kp_nm_per_rad': kp}})
    if oracle(mapping):
        with pytest.raises(ParameterError):
            from_mapping(ChannelConfig, mapping, '', base)
        return
    cfg = from_mapping(ChannelConfig, mapping, '', base)
    assert_valid_config(cfg)
    given_keys = {f'{s}.{n}': v for s, sub in (mapping or {}).items() if isinstance(sub, dict)
                  for n, v in sub.items()}
    for key, _ in describe(ChannelConfig):
        want = given_keys.get(key, _get(base, key))
        assert _get(cfg, key) == want, (key, _get(cfg, key), want)


def _write(text: str | bytes) -> str:
    fd, path = tempfile.mkstemp(suffix='.yaml', prefix='tvc-fuzz-')
    with os.fdopen(fd, 'wb') as fh:
        fh.write(text.encode('utf-8') if isinstance(text, str) else text)
    return path


def _load(text):
    path = _write(text)
    try:
        return load_yaml(path)
    finally:
        os.unlink(path)


@settings(max_examples=200, **SETTINGS)
@given(mapping=config_mappings(), flow=st.booleans())
def test_load_yaml_of_a_dumped_mapping_matches_from_mapping(mapping, flow):
    text = yaml.safe_dump(mapping, default_flow_style=flow)
    path = _write(text)
    try:
        check_mapping_result(mapping, lambda: load_yaml(path), prefix=f'{path}: ')
    finally:
        os.unlink(path)


YAML_TOKENS = [' ', '  ', '\n', '\t', ':', ': ', '- ', '[', ']', '{', '}', ',', '#', '&a ', '*a',
               '!', '!!str ', '!!float ', '|', '>', "'", '"', '%', '@', '`', '?', '.', '0', '1',
               '5', 'e', '-', '+', '.nan', '.inf', 'true', 'null', '~', 'smc', 'k', 'pid',
               'supervisor', 'actuator', 'sensors', 'model', 'ideal', 'x', '\\', 'é', '\x00']
yaml_garbage = st.lists(st.sampled_from(YAML_TOKENS), max_size=40).map(''.join)
yaml_structured = st.builds(
    lambda sec, field, value: f'{sec}:\n  {field}: {value}\n',
    st.sampled_from(sorted(SECTIONS) + ['smcc']),
    st.sampled_from(sorted({k.split('.')[1] for k in FIELDS}) + ['kk']),
    st.one_of(st.sampled_from(['.nan', '-.inf', '1e3', '1.0e3', '0x10', '1_000', '0o17',
                               '1:30', 'yes', 'no', '~', '[]', '{}', '2001-01-01', "'3.0'",
                               '!!float 3', '!!int 3', '!!binary aGk=', '!!set {a}']),
              st.integers(-10**6, 10**6).map(str), st.floats(-1e6, 1e6).map(repr)))


class Yaml12Numbers(yaml.SafeLoader):
    """PyYAML's safe loader, plus the exponent floats of the YAML 1.2 core schema (section
    10.3.2: ``1e3``, ``.5E-1``), which YAML 1.1 leaves as strings and the parameter files read as
    numbers (hypothesis found ``k: 1e3`` read as 1000 while this oracle said a string)."""


Yaml12Numbers.add_implicit_resolver(
    'tag:yaml.org,2002:float', re.compile(r'^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


@settings(max_examples=400, **SETTINGS)
@given(text=st.one_of(yaml_garbage, yaml_structured))
@example(text='smc:\n  k: 1e3\n')
@example(text='smc:\n  k: .e3\n')
def test_load_yaml_of_any_text_gives_valid_config_or_parameter_error(text):
    try:
        data = yaml.load(text, Loader=Yaml12Numbers)
    except yaml.YAMLError:
        data = None
        invalid_yaml = True
    except (ValueError, LookupError, TypeError):
        # a tagged scalar PyYAML cannot construct ('!!float .'): pinned by its own xfail test
        assume(False)
    else:
        invalid_yaml = False
        # from_mapping sorting unknown keys of mixed types is pinned by its own xfail test
        assume(not _mixed_key_types(data))
    path = _write(text)
    try:
        try:
            cfg = load_yaml(path)
        except ParameterError as exc:
            msg = str(exc)
            assert msg.startswith(f'{path}: ')
            if invalid_yaml:
                assert 'not valid YAML' in msg    # (one-line: see the xfail test below)
            else:
                assert_names_offending_key(msg, oracle(data), prefix=f'{path}: ')
            return
        assert not invalid_yaml
        assert not oracle(data if data is not None else {})
        assert_valid_config(cfg)
    finally:
        os.unlink(path)


def test_load_yaml_refuses_unreadable_and_empty_files(tmp_path):
    with pytest.raises(ParameterError, match='cannot read'):
        load_yaml(str(tmp_path / 'missing.yaml'))
    with pytest.raises(ParameterError, match='cannot read'):
        load_yaml(str(tmp_path))                                 # a directory
    assert _load('') == ChannelConfig()
    assert _load('# only a comment\n') == ChannelConfig()
    assert _load('smc:\n  k: 25\n').smc.k == 25.0


@settings(max_examples=30, **SETTINGS)
@example(text='1: a\nx: b\n')
@given(text=st.sampled_from(['1: a\nx: b\n', 'null: 1\nfoo: 2\n', 'smc:\n  1: 2\n  kk: 3\n',
                             '2001-01-01: a\nb: c\n']))
def test_load_yaml_with_unknown_keys_of_mixed_types_raises_parameter_error(text):
    try:
        _load(text)
    except ParameterError as exc:
        assert 'unknown parameter' in str(exc)
    else:
        pytest.fail('accepted unknown keys')


@settings(max_examples=20, **SETTINGS)
@example(digits=400)
@given(digits=st.integers(310, 2000))
def test_huge_integer_for_a_float_parameter_raises_parameter_error(digits):
    with pytest.raises(ParameterError, match=r'smc\.k'):
        from_mapping(ChannelConfig, {'smc': {'k': 10**digits}})
    with pytest.raises(ParameterError, match=r'smc\.k'):
        _load('smc:\n  k: 1' + '0' * digits + '\n')


@settings(max_examples=30, **SETTINGS)
@example(text='smc:\n  k: !!float .\n')
@given(text=st.builds(lambda tag, v: f'smc:\n  k: !!{tag} {v}\n',
                      st.sampled_from(['float', 'int', 'bool', 'timestamp']),
                      st.sampled_from(['.', '""', 'x', '2001-13-45', '::', '-'])))
def test_load_yaml_of_unconstructible_tagged_scalar_raises_parameter_error(text):
    with pytest.raises(ParameterError, match='tvc-fuzz-'):
        _load(text)


@settings(max_examples=30, **SETTINGS)
@example(raw=b'smc:\n  k: \xe9\n')
@given(raw=st.binary(min_size=1, max_size=30).filter(lambda b: _not_utf8(b)))
def test_load_yaml_of_non_utf8_bytes_raises_parameter_error(raw):
    path = _write(raw)
    try:
        with pytest.raises(ParameterError, match='tvc-fuzz-'):
            load_yaml(path)
    finally:
        os.unlink(path)


def _not_utf8(b: bytes) -> bool:
    try:
        b.decode('utf-8')
    except UnicodeDecodeError:
        return True
    return False


@settings(max_examples=2, **SETTINGS)
@example(depth=2000, opener='[')
@given(depth=st.integers(1500, 5000), opener=st.sampled_from(['[', '{a: ']))
def test_load_yaml_of_deeply_nested_text_raises_parameter_error(depth, opener):
    closer = ']' if opener == '[' else '}'
    with pytest.raises(ParameterError):
        _load(opener * depth + closer * depth)


@settings(max_examples=30, **SETTINGS)
@example(text='smc: [1, 2\n')
@given(text=yaml_garbage)
def test_load_yaml_syntax_error_message_is_one_line(text):
    try:
        yaml.safe_load(text)
    except Exception:       # noqa: BLE001 - any failure of PyYAML's is a case for the loader
        pass
    else:
        assume(False)
    with pytest.raises(ParameterError) as info:
        _load(text)
    assert len(str(info.value).splitlines()) == 1, str(info.value)


@settings(max_examples=30, **SETTINGS)
@example(key='a\nb')
@given(key=st.text(min_size=1, max_size=5).map(lambda s: s + '\n'))
def test_unknown_key_message_is_one_line(key):
    with pytest.raises(ParameterError) as info:
        from_mapping(ChannelConfig, {'smc': {key: 1.0}})
    assert len(str(info.value).splitlines()) == 1, str(info.value)


# =================================================================================================
# tvc_ros/params.py: ParameterSet on a real node
# =================================================================================================
import rclpy                                                     # noqa: E402
from rclpy.parameter import Parameter                            # noqa: E402

from tvc_ros.params import ParameterSet, install_parameter_hooks  # noqa: E402

ROS_SECTIONS = ('smc', 'pid', 'supervisor')
ROS_TUNABLE = ('smc.', 'pid.', 'supervisor.')
ROS_FIELDS = {k: f for k, f in describe(ChannelConfig) if k.split('.')[0] in ROS_SECTIONS}
_TYPE_OF = {'float': Parameter.Type.DOUBLE, 'int': Parameter.Type.INTEGER,
            'str': Parameter.Type.STRING}
_counter = itertools.count()


@pytest.fixture(scope='module')
def ros_context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


class _Rig:
    """A node with one ParameterSet per prefix and the hooks installed."""

    def __init__(self, ctx, prefixes):
        self.node = rclpy.create_node(f'tvc_fuzz_params_{os.getpid()}_{next(_counter)}',
                                      context=ctx)
        self.sets = [ParameterSet(self.node, ChannelConfig, p, ChannelConfig(), ROS_SECTIONS,
                                  ROS_TUNABLE) for p in prefixes]
        self.applied = 0
        install_parameter_hooks(self.node, self.sets, self._apply)

    def _apply(self):
        self.applied += 1

    def node_values(self, ps):
        return {k: self.node.get_parameter(ps.prefix + k).value for k in ROS_FIELDS}

    def close(self):
        self.node.destroy_node()


int64 = st.integers(-2**63, 2**63 - 1)
ros_any = st.one_of(
    st.booleans(), int64, nasty_floats, st.text(max_size=6),
    st.lists(st.floats(allow_nan=True), min_size=1, max_size=3),
    st.lists(int64, min_size=1, max_size=3), st.lists(st.text(max_size=3), min_size=1,
                                                      max_size=3),
    st.just(None))      # None: a PARAMETER_NOT_SET (undeclare) request


@st.composite
def ros_assignment(draw, prefixes=('pitch.',)):
    key = draw(st.sampled_from(sorted(ROS_FIELDS)))
    f = ROS_FIELDS[key]
    value = draw(st.one_of(good_value(f), good_value(f), edge_value(f), ros_any))
    return draw(st.sampled_from(prefixes)) + key, key, value


def _parameter(full, value):
    if value is None:
        return Parameter(full, Parameter.Type.NOT_SET)
    return Parameter(full, value=value)


def _names(reason, full):
    return re.search(re.escape(full) + r'(?![\w.])', reason) is not None


def _accepts(key, full, value):
    """Model: (type right, accepted): rclpy checks the type, then the rules of `oracle`."""
    f = ROS_FIELDS[key]
    if value is None or Parameter.Type.from_parameter_value(value) != _TYPE_OF[f.type]:
        return False, False
    section, name = key.split('.')
    return True, not oracle({section: {name: value}})     # the independent rule set above


def _ros_check(rig, ops):
    (ps,) = rig.sets
    for atomic, assignments in ops:
        before_value, before_node, before_applied = ps.value, rig.node_values(ps), rig.applied
        params = [_parameter(full, v) for full, _, v in assignments]
        models = [_accepts(key, full, v) for full, key, v in assignments]
        if atomic:
            results = [rig.node.set_parameters_atomically(params)]
            verdicts = [all(ok for _, ok in models)]
        else:
            results = rig.node.set_parameters(params)
            verdicts = [ok for _, ok in models]
        # apply each result in turn to the expected node values
        expected = dict(before_node)
        groups = [assignments] if atomic else [[a] for a in assignments]
        group_models = [models] if atomic else [[m] for m in models]
        for result, verdict, group, gm in zip(results, verdicts, groups, group_models):
            note(f'{group} -> {result}')
            event(f'set {"accepted" if result.successful else "refused"}')
            assert result.successful == verdict, (group, result)
            if result.successful:
                for full, key, v in group:
                    expected[key] = v
                continue
            assert result.reason
            if all(typed for typed, _ in gm):
                # right types, refused by a range or a rule: the reason names a refused one
                assert any(_names(result.reason, full) for (full, _, _), (_, ok)
                           in zip(group, gm) if not ok), (group, result.reason)
        now = rig.node_values(ps)
        assert all(_same(now[k], expected[k]) for k in ROS_FIELDS), 'node parameters'
        n_ok = sum(r.successful for r in results)
        if n_ok == 0:
            assert ps.value is before_value and rig.applied == before_applied
        else:
            assert rig.applied == before_applied + n_ok
        # .value always is the configuration the node's parameters describe, and valid
        for k in ROS_FIELDS:
            assert _same(_get(ps.value, k), now[k]), (k, _get(ps.value, k), now[k])
        assert_valid_config(ps.value)


ros_ops = st.lists(st.tuples(st.booleans(), st.lists(ros_assignment(), min_size=1, max_size=3)),
                   min_size=1, max_size=6)


@settings(max_examples=80, **SETTINGS)
@given(ops=ros_ops)
def test_parameter_set_refuses_or_reflects_every_set(ros_context, ops):
    rig = _Rig(ros_context, ['pitch.'])
    try:
        _ros_check(rig, ops)
    finally:
        rig.close()


@settings(max_examples=30, **SETTINGS)
@example(ops=[[('pitch.smc.k', 12.0), ('yaw.smc.k', 0.0)], [('yaw.smc.k', 13.0)]])
@given(ops=st.lists(st.lists(st.tuples(
    st.sampled_from(['pitch.smc.k', 'yaw.smc.k', 'pitch.pid.kp_nm_per_rad']),
    st.sampled_from([0.0, 12.0, 13.0, -1.0])), min_size=1, max_size=2), min_size=1, max_size=4))
def test_two_parameter_sets_stay_in_step_with_the_node(ros_context, ops):
    rig = _Rig(ros_context, ['pitch.', 'yaw.'])
    try:
        for assignments in ops:
            rig.node.set_parameters_atomically([Parameter(n, value=v) for n, v in assignments])
            for ps in rig.sets:
                now = rig.node_values(ps)
                for k in ROS_FIELDS:
                    assert _same(_get(ps.value, k), now[k]), (ps.prefix + k, _get(ps.value, k),
                                                              now[k])
    finally:
        rig.close()


@pytest.mark.xfail(strict=True, reason='a value of the wrong type (or an undeclare request) is '
                   "refused by rclpy's descriptor check before the hook runs, with a reason "
                   "that does not name the parameter (\"Wrong parameter type, expected ...\")")
@settings(max_examples=20, **SETTINGS)
@example(value='fast')
@given(value=st.one_of(st.text(max_size=3), st.booleans(), st.integers(0, 10), st.none()))
def test_wrong_type_refusal_names_the_parameter(ros_context, value):
    rig = _Rig(ros_context, ['pitch.'])
    try:
        (result,) = rig.node.set_parameters([_parameter('pitch.smc.k', value)])
        assert not result.successful
        assert 'pitch.smc.k' in result.reason, result.reason
    finally:
        rig.close()
