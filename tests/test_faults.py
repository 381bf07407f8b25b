"""Fault injection into the controller and plant nodes, in this process.

A small rig publishes what a drive and an autopilot would -- sensor samples at 1 kHz on the
wall clock, references at 100 Hz -- into a real ControllerNode (or PlantNode), spins it, and
injects faults: silence, NaN, an encoder jump, a frozen transducer, a disagreement, bad
references, bad parameters. Each test asserts the outcome: the safe state (zero torque), how
fast it comes, the ERROR/WARN on /diagnostics and the way back.
"""

import math
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from tvc_core.authority import session_token
from tvc_core.interface import motor_joint, nozzle_joint
from tvc_core.model import ActuatorConstants
from tvc_core.params import CHANNEL_NAMES, ActuatorParams
from tvc_ros.messages import reference_message, stamp_ns, time_msg
from tvc_ros.qos import topic_qos

from conftest import wait_until

RATIO = ActuatorConstants.of(ActuatorParams()).nozzle_per_motor_rad
MOTORS = [motor_joint('pitch'), motor_joint('yaw')]
NOZZLES = [nozzle_joint('pitch'), nozzle_joint('yaw')]


@pytest.fixture(scope='module')
def ctx(spare_domain_id):
    """A context of its own, in a domain of its own: nothing here meets the HIL tests' nodes
    (the subprocesses inherit ROS_DOMAIN_ID) even if a test failed half-way."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=spare_domain_id)
    yield context
    rclpy.shutdown(context=context)


def published_at(info) -> float:
    """When a message was published, on this process's monotonic clock (from its DDS source
    timestamp, on the wall clock)."""
    return time.monotonic() - (time.time_ns() - info['source_timestamp']) * 1e-9


class Rig:
    """A drive and an autopilot around one node, spun in this thread; each signs what it sends
    with a session token of its own, as the suite's nodes do."""

    def __init__(self, ctx, node):
        self.ctx, self.node = ctx, node
        self.io = rclpy.create_node(f'fault_rig_{id(self)}', context=ctx)
        self.drive_token = session_token('/fault_rig_drive')
        self.autopilot_token = session_token('/fault_rig_autopilot')
        self.controller_token = session_token('/fault_rig_controller')
        self.plant_stamps = []      # stamps of the samples the plant node published
        self.pub_motor = self.io.create_publisher(JointState, '/tvc/motor/joint_states',
                                                  qos_profile_sensor_data)
        self.pub_nozzle = self.io.create_publisher(JointState, '/tvc/nozzle/joint_states',
                                                   qos_profile_sensor_data)
        self.pub_ref = self.io.create_publisher(JointTrajectory, '/tvc/reference',
                                                topic_qos('/tvc/reference'))
        self.pub_cmd = self.io.create_publisher(JointState, '/tvc/motor/torque_command',
                                                topic_qos('/tvc/motor/torque_command'))
        # (when it was sent, on the monotonic clock, from its DDS source timestamp; stamp ns;
        # efforts): the arrival would be when this executor got round to it, later under load
        self.commands = []
        self.loads = []             # (when the plant published it, as above; values by name)
        self.diags = []             # (when it was published, as above; statuses by name)
        self.io.create_subscription(JointState, '/tvc/motor/torque_command', lambda m, info:
                                    self.commands.append((published_at(info),
                                                          stamp_ns(m.header.stamp),
                                                          list(m.effort))),
                                    topic_qos('/tvc/motor/torque_command'))
        self.io.create_subscription(JointState, '/tvc/sim/loads', lambda m, info:
                                    self.loads.append((published_at(info),
                                                       dict(zip(m.name, m.position)))),
                                    topic_qos('/tvc/sim/loads'))
        self.io.create_subscription(JointState, '/tvc/motor/joint_states', lambda m:
                                    self.plant_stamps.append(stamp_ns(m.header.stamp))
                                    if m.header.frame_id != self.drive_token else None,
                                    qos_profile_sensor_data)
        self.io.create_subscription(DiagnosticArray, '/diagnostics', lambda m, info:
                                    self.diags.append((published_at(info), {
                                        s.name: (s.level, s.message,
                                                 {v.key: v.value for v in s.values})
                                        for s in m.status})), topic_qos('/diagnostics'))
        self.arm_client = self.io.create_client(SetBool, '/tvc_controller/arm')
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(node)
        self.ex.add_node(self.io)
        self.k = 0
        self.noise = 0
        self.longest_pause_s = 0.0  # the longest this process stood still between two spins
        self.paused_s = 0.0         # and all of it together
        self._spun = None
        self.sent_at = []           # monotonic time each sample pair left

    def close(self):
        self.ex.shutdown()
        self.io.destroy_node()
        self.node.destroy_node()

    def spin_once(self, timeout_sec):
        """One executor turn; measures how long the process was away since the last one (a
        busy machine stalls it: the time bounds below allow what was measured)."""
        self.ex.spin_once(timeout_sec=timeout_sec)
        now = time.monotonic()
        if self._spun is not None:
            pause = max(0.0, now - self._spun - timeout_sec)
            self.longest_pause_s = max(self.longest_pause_s, pause)
            self.paused_s += pause
        self._spun = now

    def stall_measure(self):
        """Start measuring the pauses from now."""
        self.longest_pause_s, self.paused_s, self._spun = 0.0, 0.0, None

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(timeout_sec=0.001)

    def sample(self, motor=0.0, nozzle=None, noise=True):
        """Publish one consistent pair of sensor samples (the nozzle follows the motor)."""
        self.k += 1
        ns = time.time_ns()
        jitter = 1e-6 * ((self.k * 7919) % 5 - 2) if noise else 0.0   # a live transducer moves
        noz = RATIO * motor + jitter if nozzle is None else nozzle
        for pub, names, value in ((self.pub_motor, MOTORS, motor), (self.pub_nozzle, NOZZLES,
                                                                    noz)):
            m = JointState()
            m.header.stamp = time_msg(ns)
            m.header.frame_id = self.drive_token
            m.name = names
            m.position = [value, value]
            pub.publish(m)
        self.sent_at.append(time.monotonic())
        return ns

    def unanswered(self, stamp, wait=0.1):
        """True if no command answers the sample stamped ``stamp`` within ``wait``."""
        end = time.monotonic() + wait
        while time.monotonic() < end:
            if any(s == stamp for _, s, _ in self.commands):
                return False
            self.spin_once(timeout_sec=0.001)
        return True

    def answer(self, stamp, timeout=2.0):
        """The command the controller computed from the sample stamped ``stamp``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for _, s, e in self.commands:
                if s == stamp:
                    return e
            self.spin_once(timeout_sec=0.001)
        raise AssertionError(f'no command answers the sample stamped {stamp}')

    def reference(self, angle=0.0, rate=0.0, names=NOZZLES, n=None, token=None):
        msg = reference_message(time.time_ns(), names, [angle] * len(names), [rate] * len(names),
                                [0.0] * len(names), token or self.autopilot_token)
        if n is not None:
            msg.points[0].positions = [angle] * n
        self.pub_ref.publish(msg)

    def run(self, seconds, ref=0.0, **sample):
        """Samples at 1 kHz and a reference (angle ``ref``) every 10 ms, spinning between."""
        end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= nxt:
                self.sample(**sample)
                if self.k % 10 == 0:
                    self.reference(ref)
                nxt += 0.001
            self.spin_once(timeout_sec=max(0.0, min(0.0005, nxt - time.monotonic())))

    def run_until(self, condition, what, timeout_s=10.0, ref=0.0, **sample):
        """Run as :meth:`run` does until ``condition()`` holds (its value is returned): how a
        test waits for the node to get somewhere, however slow the machine."""
        return wait_until(condition, timeout_s, what,
                          step=lambda: self.run(0.01, ref=ref, **sample))

    def channel(self, name='pitch'):
        return self.node.loop.channels[0 if name == "pitch" else 1]

    def last_status(self, name):
        for _, statuses in reversed(self.diags):
            if name in statuses:
                return statuses[name]
        return None

    def status(self, name, since, saying=lambda level, text, values: True, step=None,
               timeout_s=10.0):
        """The first status ``name`` published after ``since`` (monotonic) for which
        ``saying(level, text, values)`` holds, waited for with samples and references flowing
        as in :meth:`run` (or ``step()`` between two looks); AssertionError with the last
        status seen if none comes within ``timeout_s``."""
        def found():
            return next((statuses[name] for t, statuses in self.diags if t > since
                         and name in statuses and saying(*statuses[name])), None)
        return wait_until(found, timeout_s, lambda: (
            f'no {name!r} status as awaited published since the event; the last one seen: '
            f'{self.last_status(name)}'), step=step or (lambda: self.run(0.01)))

    def arm(self, on=True):
        # wait for the service with the samples flowing (wait_for_service would block them
        # for as long as discovery takes, and the controller would see the sensors go stale)
        end = time.monotonic() + 3.0
        while not self.arm_client.service_is_ready() and time.monotonic() < end:
            self.run(0.01)
        assert self.arm_client.service_is_ready(), 'no /tvc_controller/arm service'
        fut = self.arm_client.call_async(SetBool.Request(data=on))
        end = time.monotonic() + 3.0
        while not fut.done() and time.monotonic() < end:
            self.run(0.01)
        return fut.result()


# The rig publishes from this test process, which a busy machine (CI runs the whole suite on
# two cores) has stalled for up to 175 ms; the sensor timeout is therefore 1000 periods here
# (50 by default) so that only the test that silences the sensors on purpose sees it expire,
# and that test uses 200. Time bounds allow a period and the stall the rig measured
# (Rig.longest_pause_s), not a fixed guess.
TIMEOUT_PERIODS = 1000
SILENCE_TIMEOUT_PERIODS = 200


def controller(ctx, timeout_periods=TIMEOUT_PERIODS, **params):
    from tvc_controller_node.controller_node import ControllerNode
    params = {'auto_arm': True, 'pitch.supervisor.sensor_timeout_periods': timeout_periods,
              'yaw.supervisor.sensor_timeout_periods': timeout_periods,
              'input.max_sample_age_s': timeout_periods * 1e-3, **params}
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return Rig(ctx, ControllerNode(context=ctx, parameter_overrides=overrides))


@pytest.fixture
def armed(ctx, request):
    rig = controller(ctx, getattr(request, 'param', TIMEOUT_PERIODS))
    try:
        rig.run(0.3)
        deadline = time.monotonic() + 5.0     # on a loaded machine discovery may take longer
        while time.monotonic() < deadline and not all(
                rig.channel(ch).state == 'armed' for ch in ('pitch', 'yaw')):
            rig.run(0.05)
        assert rig.channel('pitch').state == 'armed', rig.channel('pitch').reason
        yield rig
    finally:
        rig.close()


def measured(fault, **values):
    """Print a measurement for the fault table of docs/safety.md (visible with pytest -s)."""
    print(f'\nMEASURED {fault}: ' + ', '.join(f'{k} {v}' for k, v in values.items()))


def torques_after(rig, t0):
    return [(t, e) for t, _, e in rig.commands if t >= t0]


def holds_reference(rig, angle_rad, channel='pitch'):
    """True once the channel tracks a reference of ``angle_rad`` the rig sent."""
    reference = rig.channel(channel).tracker.reference
    return reference is not None and reference.angle_rad == angle_rad


def until_it_holds(rig, angle_rad):
    """Run with references of ``angle_rad`` until the controller has one."""
    rig.run_until(lambda: holds_reference(rig, angle_rad), lambda: (
        f'no reference of {angle_rad} rad reached the controller: '
        f'{rig.channel().tracker.reference}'), ref=angle_rad)


def test_starts_disarmed_and_arms_on_fresh_samples_with_a_reference(ctx):
    rig = controller(ctx)
    try:
        rig.spin(0.2)
        assert rig.channel().state == 'disarmed'
        for _ in range(30):                 # samples but no reference yet: stays disarmed
            rig.sample()
            rig.spin(0.001)
        assert rig.channel().state == 'disarmed'
        assert not rig.commands             # a controller never armed commands nothing
        rig.run_until(lambda: rig.channel().state == 'armed',   # now with references
                      lambda: f'not armed: {rig.channel().state}, {rig.channel().reason}')
        assert rig.channel().state == 'armed'
    finally:
        rig.close()


def test_without_auto_arm_only_the_service_arms(ctx):
    rig = controller(ctx, auto_arm=False)
    try:
        rig.run(0.3)
        assert rig.channel().state == 'disarmed'
        assert rig.arm(True).success
        assert rig.channel().state == 'armed'
        assert rig.arm(False).success
        rig.run(0.05)
        assert rig.channel().state == 'disarmed'
        # a disarmed controller lets go of the drive: no command answers a later sample
        assert rig.unanswered(rig.sample())
    finally:
        rig.close()


@pytest.mark.parametrize('armed', [SILENCE_TIMEOUT_PERIODS], indirect=True)
def test_silent_sensors_give_the_safe_state_within_the_timeout(armed):
    rig = armed
    rig.run(0.2, ref=0.02)                  # a 0.02 rad error: the law commands torque
    until_it_holds(rig, 0.02)
    t_last = time.monotonic()               # the last sample leaves now: the timeout's origin
    rig.stall_measure()
    last = rig.sample()
    assert abs(rig.answer(last)[0]) > 1e-3
    # the drive goes quiet; the controller sends nothing new (a command answers a sample), so
    # the drive's own rules stop the torque; the controller itself faults at the timeout (the
    # bound below, not this deadline, says how soon it must)
    end = time.monotonic() + 5.0
    while rig.channel().state != 'fault' and time.monotonic() < end:
        rig.spin_once(timeout_sec=0.0005)
    t_fault = time.monotonic()
    stalled = rig.longest_pause_s
    assert rig.channel().state == 'fault' and 'stale' in rig.channel().reason
    timeout = SILENCE_TIMEOUT_PERIODS * 1e-3   # supervisor.sensor_timeout_periods x 1 ms
    # when the controller took the last sample in (DDS delivers it on a thread of its own,
    # which this loop's stall measure does not see: CI once delivered it 63 ms after it left)
    arrived = max(rig.node.loop.sensors.arrival_s.values())
    measured('sensors silent', time_to_fault_ms=round((t_fault - t_last) * 1e3, 1),
             timeout_ms=timeout * 1e3, delivered_after_ms=round((arrived - t_last) * 1e3, 1),
             rig_stalled_ms=round(stalled * 1e3, 1))
    # never before the timeout; after the last sample's arrival within a period by design, plus
    # what this test process measured itself standing still, plus the controller's own timer
    # late in this shared executor (CI measured 207.2 ms once with 1.5 ms of measured stall)
    assert t_last <= arrived < t_fault
    assert timeout - 0.002 < t_fault - t_last
    assert timeout - 0.002 < t_fault - arrived < timeout + 0.01 + stalled
    rig.spin(0.6)
    # until the timeout it repeats the answer to the last sample (a drive refuses it once it is
    # max_command_age_periods old); from the fault on it sends nothing
    assert max(s for t, s, _ in rig.commands if t >= t_last) == last
    assert not [t for t, _, _ in rig.commands if t > t_fault + 0.005]
    level, text, values = rig.status('tvc_controller: pitch', t_fault, lambda level, text, _:
                                     'stale' in text, step=lambda: rig.spin(0.01))
    assert level == b'\x02' and 'stale' in text
    # a dropout is a communication fault: once the stream is back and consistent for 100
    # samples, the channel that was driving resumes by itself
    t_back = time.monotonic()
    rig.stall_measure()
    # until it drives again: the stalls are counted up to there
    rig.run_until(lambda: rig.channel().state == 'armed' and any(
        abs(e[0]) > 1e-3 for _, e in torques_after(rig, t_back)), lambda: (
        f'not driving again: {rig.channel().state}, {rig.channel().reason}'), ref=0.02)
    assert rig.channel().state == 'armed' and 'resumed' in rig.channel().reason
    after = torques_after(rig, t_back)
    assert after and after[0][1] == [0.0, 0.0]        # zero until it resumes
    driving = [t for t, e in after if abs(e[0]) > 1e-3]
    # never before the 100th consistent sample left; after 100 samples at 1 kHz within a few
    # periods plus all the time the rig measured itself standing still
    sent = [t for t in rig.sent_at if t >= t_back]
    assert driving and sent[99] <= driving[0] < t_back + 0.105 + rig.paused_s, (
        driving[0] - sent[99], rig.paused_s)


def test_a_data_fault_needs_an_explicit_re_arm(armed):
    rig = armed
    assert rig.answer(rig.sample(motor=math.nan)) == [0.0, 0.0]
    assert rig.channel().state == 'fault'
    rig.run(0.3, ref=0.02)                  # consistent again: cleared, but not driving
    rig.run_until(lambda: rig.channel().state != 'fault' and holds_reference(rig, 0.02),
                  lambda: f'not cleared: {rig.channel().reason}', ref=0.02)
    assert rig.channel().state == 'disarmed'
    assert rig.answer(rig.sample()) == [0.0, 0.0]
    assert rig.arm(True).success
    rig.run(0.05, ref=0.02)
    assert rig.channel().state == 'armed'
    assert abs(rig.answer(rig.sample())[0]) > 1e-3


@pytest.mark.parametrize('fault, expect', [
    (dict(motor=math.nan), 'non-finite'),
    (dict(nozzle=math.inf), 'non-finite'),
    (dict(motor=1e4), 'encoder jump'),
    (dict(motor=0.0, nozzle=0.01), 'disagree'),
])
def test_bad_samples_fault_at_once(armed, fault, expect):
    """The command computed from the bad sample itself is zero: the safe state comes within
    the sample (then the plant applies it at its next period)."""
    rig = armed
    rig.run(0.1, ref=0.02)
    until_it_holds(rig, 0.02)
    assert abs(rig.answer(rig.sample())[0]) > 1e-3      # driving before
    t0 = time.monotonic()
    bad = rig.sample(**fault)
    assert rig.answer(bad) == [0.0, 0.0]
    assert rig.channel().state == 'fault', rig.channel().reason
    assert expect in rig.channel().reason
    measured(f'bad sample {fault}', periods_to_zero_torque=0,
             wall_ms_to_the_zero_command=round((time.monotonic() - t0) * 1e3, 2),
             reason=rig.channel().reason)
    rig.run(0.05)
    assert rig.channel().state in ('fault', 'disarmed')
    assert rig.answer(rig.sample())[0] == 0.0
    t_zero = next(t for t, s, _ in rig.commands if s == bad)
    assert all(e[0] == 0.0 for t, _, e in rig.commands if t >= t_zero)


def test_frozen_transducer_faults(armed):
    rig = armed
    since_ns = time.time_ns()
    # identical transducer readings, 100 in a row: until the controller has answered 100 (a
    # stalled rig sends fewer in a given time, and the transport may drop some)
    rig.run_until(lambda: sum(s > since_ns for _, s, _ in rig.commands) >= 100,
                  lambda: f'{sum(s > since_ns for _, s, _ in rig.commands)} samples answered',
                  noise=False)
    rig.answer(rig.sample(noise=False))
    assert rig.channel().state == 'fault'
    assert 'frozen' in rig.channel().reason


@pytest.mark.parametrize('inject, why', [
    (lambda r: r.reference(math.nan), 'non-finite'),
    (lambda r: r.reference(1.0), 'clamped'),
    (lambda r: r.reference(0.01, rate=50.0), 'rate'),
    (lambda r: r.reference(0.0, names=['roll_nozzle_joint', NOZZLES[1]]), 'missing'),
    (lambda r: r.reference(0.0, n=1), 'positions'),
])
def test_bad_references_are_refused_or_clamped_with_a_warning(armed, inject, why):
    rig = armed
    t_inject = time.monotonic()
    inject(rig)
    rig.run(0.7)
    cc = rig.channel()
    assert cc.state == 'armed'
    assert abs(cc.tracker.reference.angle_rad) <= cc.tracker.limit_rad
    # the controller's status that names the problem (it publishes every 0.5 s, later when the
    # machine is busy)
    level, text, values = rig.status('tvc_controller: inputs', t_inject,
                                     lambda level, text, _: why in text)
    assert cc.state == 'armed'
    assert all(math.isfinite(v) for _, _, e in rig.commands for v in e)
    assert level == b'\x01' and why in text, text


def test_invalid_parameter_set_is_refused_and_nothing_changes(armed):
    rig = armed
    node = rig.node
    before = rig.channel().law.gains
    res = node.set_parameters([Parameter('pitch.smc.eta', value=-5.0)])[0]
    assert not res.successful and 'pitch.smc.eta' in res.reason
    res = node.set_parameters([Parameter('pitch.smc.k', value='fast')])[0]
    assert not res.successful
    res = node.set_parameters([Parameter('pitch.smc.fuzzy_sets', value=7)])[0]
    assert not res.successful and 'read-only' in res.reason.lower(), res.reason
    assert rig.channel().law.gains is before
    res = node.set_parameters([Parameter('pitch.smc.eta', value=100.0)])[0]
    assert res.successful
    assert rig.channel().law.gains.eta == 100.0
    assert rig.channel().state == 'armed'


@pytest.mark.parametrize('arg, name', [
    ('pitch.smc.eta:=-5.0', 'pitch.smc.eta'),
    ('yaw.actuator.nozzle_limit_rad:=2.0', 'yaw.actuator.nozzle_limit_rad'),
    ('pitch.smc.k:=fast', 'pitch.smc.k'),
    ('controller:=lqr', 'controller'),
])
def test_invalid_parameter_at_start_refuses_to_start(arg, name):
    proc = subprocess.run([sys.executable, '-m', 'tvc_controller_node.controller_node',
                           '--ros-args', '-p', arg], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    out = proc.stdout + proc.stderr
    assert name in out and 'Traceback' not in out


# ---- the plant's drive ------------------------------------------------------------------------
def plant(ctx, **params):
    """A plant node driven by this rig. The rig answers the plant's samples from the same
    stalling test process, so the drive's age and stall limits are relaxed here (they are
    tested in test_trust_boundary.py and, end to end, in test_process_faults.py)."""
    from tvc_plant_node.plant_node import PlantNode
    params = {'drive.max_command_age_periods': 1000, 'drive.stall_periods': 100000, **params}
    return Rig(ctx, PlantNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def command(rig, efforts, token=None, stamp=None):
    """A command answering the newest sample the plant published (as a controller's does)."""
    m = JointState()
    m.header.stamp = time_msg(stamp if stamp is not None else
                              rig.plant_stamps[-1] if rig.plant_stamps else 0)
    m.header.frame_id = rig.controller_token if token is None else token
    m.name = MOTORS
    m.effort = efforts
    rig.pub_cmd.publish(m)


def feed(rig, efforts, seconds, **kwargs):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        command(rig, efforts, **kwargs)
        rig.spin(0.001)


def feed_until_applied(rig, efforts, timeout_s=5.0):
    """Command ``efforts`` until the plant applies them (its last five loads), for at least
    0.3 s: on a loaded machine this process may need longer than that to serve the plant."""
    want = [pytest.approx(max(-1.5, min(1.5, e))) for e in efforts]
    t0 = time.monotonic()
    while True:
        feed(rig, efforts, 0.05)
        last = [[v[f'{ch}/applied_torque_nm'] for ch in CHANNEL_NAMES]
                for _, v in rig.loads[-5:]]
        now = time.monotonic()
        if now - t0 >= 0.3 and last == [want] * 5:
            return
        assert now - t0 < timeout_s, f'the plant did not apply {efforts} in {timeout_s} s: {last}'


def applied(rig, since, channel='pitch'):
    return [v[f'{channel}/applied_torque_nm'] for t, v in rig.loads if t >= since]


def test_drive_watchdog_disables_torque(ctx):
    rig = plant(ctx, **{'drive.command_timeout_s': 0.05})
    try:
        feed_until_applied(rig, [0.2, -0.2])
        t_last = time.monotonic()           # the last command leaves now: the timeout's origin
        command(rig, [0.2, -0.2])
        end = time.monotonic() + 3.0                 # 0.3 s idle; longer under load
        zero = []
        while not zero and time.monotonic() < end:
            rig.spin(0.05)
            zero = [t for t, v in rig.loads if t > t_last and v['pitch/applied_torque_nm'] == 0.0]
        assert zero
        measured('no command at the drive', time_to_zero_torque_ms=round(
            (zero[0] - t_last) * 1e3, 1))
        # the timeout, plus as long as the plant's ticks were seen to stall (the gaps between
        # its 1 kHz loads, by their publication times)
        times = [t for t, _ in rig.loads if t_last - 0.01 <= t <= zero[0]]
        stall = max(b - a for a, b in zip(times, times[1:]))
        assert 0.05 - 0.002 < zero[0] - t_last < 0.05 + stall + 0.01, stall
        assert all(v['pitch/applied_torque_nm'] == 0.0 for t, v in rig.loads if t > zero[0])
        rig.spin(0.6)
        level, text, _ = rig.status('tvc_plant: drive', zero[0], lambda level, text, _:
                                    'watchdog' in text, step=lambda: rig.spin(0.01))
        assert all(v['pitch/applied_torque_nm'] == 0.0 for t, v in rig.loads if t > zero[0])
        assert level == b'\x02' and 'watchdog' in text
    finally:
        rig.close()


def test_drive_saturates_and_flags_and_drops_non_finite_commands(ctx):
    rig = plant(ctx)
    try:
        feed_until_applied(rig, [5.0, -5.0])          # saturated at +-1.5 N m
        feed(rig, [math.nan, 0.1], 0.02)
        wait_until(lambda: rig.node.drive.nonfinite[0] >= 1, 10.0, 'no non-finite command '
                   'reached the drive', step=lambda: feed(rig, [math.nan, 0.1], 0.001))
        assert rig.node.drive.nonfinite[0] >= 1
        t_nan = time.monotonic()
        feed(rig, [5.0, -5.0], 0.6)            # keep the drive fed while diagnostics come
        level, text, values = rig.status('tvc_plant: drive', t_nan, step=lambda: feed(
            rig, [5.0, -5.0], 0.01))
        assert level == b'\x01' and ('saturated' in text or 'non-finite' in text), text
        assert int(values['saturated_commands']) > 0
        assert int(values['nonfinite_commands']) > 0
        for _, v in rig.loads:
            assert abs(v['pitch/applied_torque_nm']) <= 1.5
    finally:
        rig.close()


def only_the_bound_one(values):
    """The drive applied the bound controller's 0.2 N m, never another sender's."""
    assert values and all(a == pytest.approx(0.2) for a in values), values


def test_a_second_controller_refuses_to_arm_and_is_never_obeyed(ctx):
    """A drive obeys one master: while the rig's controller commands the plant, a second
    controller node started with auto_arm (as someone forgot one on the bench) neither arms
    nor moves the nozzle, and the drive names it if it tries."""
    from tvc_controller_node.controller_node import ControllerNode
    rig = plant(ctx)
    second = None
    try:
        feed_until_applied(rig, [0.2, -0.2])     # the drive binds to the rig's controller
        second = ControllerNode(context=ctx, parameter_overrides=[
            Parameter('auto_arm', value=True), Parameter('input.max_sample_age_s', value=1.0)])
        rig.ex.add_node(second)
        t_second = time.monotonic()
        sent = []

        def period():                            # references for it, the drive's samples
            command(rig, [0.2, -0.2])
            if len(sent) % 10 == 0:
                rig.reference(0.01)
            sent.append(1)
            rig.spin(0.001)
        end = t_second + 1.5
        while time.monotonic() < end:
            period()
        assert all(cc.state != 'armed' for cc in second.loop.channels)
        # the drive's word on whom it obeys reaches the second controller through DDS
        wait_until(lambda: second.loop.drive_commander is not None, 10.0,
                   'the second controller never heard whom the drive obeys', step=period)
        assert second.loop.drive_commander == rig.controller_token
        assert all(cc.state != 'armed' for cc in second.loop.channels)
        ok, why = second.loop.arm()
        assert not ok and rig.controller_token in why
        # everything the plant applied since the second controller came up (by publication
        # time: on a loaded machine this executor, serving three nodes, may be a second
        # behind): until a load it published after this point has arrived
        t_fed = time.monotonic()
        feed(rig, [0.2, -0.2], 0.2)
        wait_until(lambda: rig.loads and rig.loads[-1][0] > t_fed, 10.0,
                   'no load published since', step=lambda: feed(rig, [0.2, -0.2], 0.01))
        only_the_bound_one(applied(rig, t_second))
        level, text, values = rig.status('tvc_plant: drive', t_second,
                                         step=lambda: feed(rig, [0.2, -0.2], 0.01))
        assert values['commander'] == rig.controller_token
    finally:
        if second is not None:
            second.destroy_node()
        rig.close()


def test_commands_from_another_sender_are_refused_and_named(ctx):
    rig = plant(ctx)
    intruder = session_token('/forgotten_controller')
    try:
        feed_until_applied(rig, [0.2, -0.2])
        t0 = time.monotonic()

        def period():                            # both: the bound one and an intruder at 1.5
            command(rig, [0.2, -0.2])
            command(rig, [1.5, -1.5], token=intruder)
            command(rig, [1.5, -1.5], token='')
            rig.spin(0.001)
        end = t0 + 0.8
        while time.monotonic() < end:
            period()
        # on until the drive has refused a hundred of each, and a load published after that has
        # arrived (a busy machine serves fewer periods in 0.8 s, and late)

        def refused():
            return rig.node.drive.stats()['refused_senders']
        wait_until(lambda: min(refused().get(intruder, 0), refused().get('', 0)) > 100, 10.0,
                   lambda: f'refused only {refused()}', step=period)
        t_refused = time.monotonic()
        wait_until(lambda: rig.loads and rig.loads[-1][0] > t_refused, 10.0,
                   'no load published since', step=period)
        only_the_bound_one(applied(rig, t0))
        level, text, values = rig.status('tvc_plant: drive', t0, lambda level, text, _:
                                         intruder in text, step=period)
        assert level == b'\x02' and intruder in text, text
        assert refused()[intruder] > 100 and refused()[''] > 100
    finally:
        rig.close()


@pytest.mark.parametrize('which', ['plant', 'autopilot'])
def test_scenario_time_0_is_only_postponed_by_whole_periods_before_it(ctx, which):
    """What tvc hil does when the controller arms late, and nothing else: epoch_ns moves later
    by whole periods of the node's loop while its scenario has not begun; earlier, by a part
    of a period, or once it has begun, it is refused with the reason and nothing changes."""
    if which == 'plant':
        from tvc_plant_node.plant_node import PlantNode as Node
        epoch_of = (lambda n: n.loop.epoch_ns)
    else:
        from tvc_autopilot_node.autopilot_node import AutopilotNode as Node
        epoch_of = (lambda n: n.epoch_ns)
    epoch = time.time_ns() + 3_000_000_000
    epoch -= epoch % 10_000_000
    node = Node(context=ctx, parameter_overrides=[Parameter('epoch_ns', value=epoch)])
    try:
        period = node.period_ns
        for bad, why in ((epoch + period + 1, 'whole number of periods'),
                         (epoch - period, 'postponed, not brought forward')):
            result = node.set_parameters([Parameter('epoch_ns', value=bad)])[0]
            assert not result.successful and why in result.reason, result.reason
            assert epoch_of(node) == epoch
        later = epoch + 100 * period
        assert node.set_parameters([Parameter('epoch_ns', value=later)])[0].successful
        assert epoch_of(node) == later
    finally:
        node.destroy_node()
    began = Node(context=ctx, parameter_overrides=[Parameter('epoch_ns', value=epoch - 10**10)])
    try:
        result = began.set_parameters([Parameter('epoch_ns', value=epoch + 10**10)])[0]
        assert not result.successful and 'moves only before it' in result.reason
    finally:
        began.destroy_node()


def test_the_recorder_notes_a_postponed_scenario_time_0_in_the_bag(ctx, tmp_path):
    """The bag's record follows the loops' time 0 (any later value, while the bag is open):
    metadata.yaml has the postponed one."""
    import json
    from tvc_bringup.recorder import RecorderNode
    from tvc_core.bag import BagReader
    epoch = time.time_ns() - 10**9               # already begun: the record follows anyway
    record = json.dumps({'epoch_ns': epoch, 'scenario': 'step'})
    node = RecorderNode(context=ctx, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'bag')),
        Parameter('custom_data', value=json.dumps({'tvc': record}))])
    try:
        result = node.set_parameters([Parameter('epoch_ns', value=epoch - 1)])[0]
        assert not result.successful and 'only ever postponed' in result.reason
        assert node.set_parameters([Parameter('epoch_ns', value=epoch + 10**9)])[0].successful
    finally:
        node.destroy_node()
    kept = json.loads(BagReader(str(tmp_path / 'bag')).recorded_metadata['custom_data']['tvc'])
    assert kept == {'epoch_ns': epoch + 10**9, 'scenario': 'step'}
