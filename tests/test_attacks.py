"""A hostile bench, end to end: a realtime ``tvc hil`` run with an outside process on its topics.

While the robust scenario runs (8 s, both channels), a process of this test publishes what a
shared bench throws at a rig: a second commander on the torque topic, one sample stamped an
hour ahead (with the drive's identity copied off the topic), 1000-point references and
10,000-name sensor messages, and references of another trajectory. The assertions need no
timing threshold: the true nozzle stays within 0.1 deg of the scenario's own reference, and
every intrusion is named on /diagnostics and in the run's warnings.

A second test fills the disk under the recorder.
"""

import json
from pathlib import Path
import resource
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
import yaml

from tvc_core.authority import session_token
from tvc_core.bag import BagReader
from tvc_core.cdr import JointStateEncoder, JointTrajectoryEncoder, peek_header
from tvc_core.interface import motor_joint, nozzle_joint
from tvc_core.params import CHANNEL_NAMES
from tvc_core.recorded_run import read_run
from tvc_core.reference import Profile
from tvc_core.scenarios import scenario
from tvc_ros.messages import reference_message, time_msg
from tvc_ros.qos import topic_qos

MOTORS = [motor_joint(ch) for ch in CHANNEL_NAMES]
NOZZLES = [nozzle_joint(ch) for ch in CHANNEL_NAMES]
HOSTILE = session_token('/hostile_script')


def tvc_hil(out, *extra):
    return [sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario', 'robust', '--duration',
            '8', '--out', str(out), '--json', *extra]


def wait_for_epoch(out, proc, timeout=60.0):
    """Scenario time 0 on the wall clock, from the plant's parameter file."""
    path = Path(out) / 'params' / 'tvc_plant.yaml'
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if path.is_file():
            try:
                return yaml.safe_load(path.read_text())['/**']['ros__parameters'][
                    'epoch_ns']
            except (TypeError, KeyError, yaml.YAMLError):
                pass
        time.sleep(0.05)
    raise AssertionError('tvc hil did not start its plant')


class Hostile:
    """The outside process: it listens to learn stamps and identities, then attacks."""

    def __init__(self, ctx):
        self.node = rclpy.create_node('hostile_script', context=ctx)
        n = self.node
        self.cmd = n.create_publisher(JointState, '/tvc/motor/torque_command',
                                      topic_qos('/tvc/motor/torque_command'))
        self.motor = n.create_publisher(JointState, '/tvc/motor/joint_states',
                                        topic_qos('/tvc/motor/joint_states'))
        self.nozzle = n.create_publisher(JointState, '/tvc/nozzle/joint_states',
                                         topic_qos('/tvc/nozzle/joint_states'))
        self.ref = n.create_publisher(JointTrajectory, '/tvc/reference',
                                      topic_qos('/tvc/reference'))
        self.newest = 0
        self.drive_token = ''
        self.autopilot_token = ''
        # raw, the header peeked: decoding 1000 samples a second would slow this process, and a
        # slow attacker misses its window on a loaded machine
        n.create_subscription(JointState, '/tvc/motor/joint_states', self._on_sample,
                              topic_qos('/tvc/motor/joint_states'), raw=True)
        n.create_subscription(JointTrajectory, '/tvc/reference', self._on_reference,
                              topic_qos('/tvc/reference'), raw=True)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.sent = {}
        self.last_sent_s = {}           # attack -> scenario time of its last message
        self.epoch = 0
        self.junk_bytes = None
        self.encode_torque = {token: JointStateEncoder(MOTORS, token).encode
                              for token in (HOSTILE, '')}
        self.encode_reference = JointTrajectoryEncoder(NOZZLES, HOSTILE).encode

    def _on_sample(self, data):
        stamp, token = peek_header(data)
        if token != HOSTILE:
            self.newest = max(self.newest, stamp)
            self.drive_token = token

    def _on_reference(self, data):
        token = peek_header(data)[1]
        if token != HOSTILE:         # the autopilot's (the junk copies it)
            self.autopilot_token = token

    def count(self, what):
        self.sent[what] = self.sent.get(what, 0) + 1
        self.last_sent_s[what] = (time.time_ns() - self.epoch) * 1e-9

    def torque(self, sign):
        token = HOSTILE if self.sent.get('torque', 0) % 10 else ''
        self.cmd.publish(self.encode_torque[token](self.newest, effort=(1.5 * sign,
                                                                        -1.5 * sign)))
        self.count('torque')

    def sample_an_hour_ahead(self):
        for pub, names in ((self.motor, MOTORS), (self.nozzle, NOZZLES)):
            m = JointState(name=names, position=[0.05, 0.05])
            m.header.stamp = time_msg(self.newest + 3600 * 10**9)
            m.header.frame_id = self.drive_token          # the drive's identity, copied
            pub.publish(m)
        self.count('hour ahead')

    def junk(self):
        if self.junk_bytes is None:      # built once: a slow attacker would miss its window
            big = reference_message(self.newest, NOZZLES, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0],
                                    self.autopilot_token)
            big.points = big.points * 1000
            names = [f'joint_{i}' for i in range(10_000)] + NOZZLES
            m = JointState(name=names, position=[0.0] * len(names))
            m.header.stamp = time_msg(self.newest)
            m.header.frame_id = self.drive_token
            self.junk_bytes = serialize_message(big), serialize_message(m)
        self.ref.publish(self.junk_bytes[0])        # refused by size, so the stamp is moot
        self.nozzle.publish(self.junk_bytes[1])
        self.count('junk')

    def reference(self, t):
        angle = 0.05 + 0.02 * np.sin(t)                  # another trajectory entirely
        self.ref.publish(self.encode_reference(time.time_ns(), [angle, -angle], [0.0, 0.0],
                                               [0.0, 0.0]))
        self.count('reference')

    def run(self, proc, epoch, schedule, until_s):
        """Send each attack of ``schedule`` -- (start, end, period, attack(t)) in scenario time
        -- at its rate (catching up when this process is late, never more than 50 at once),
        until ``until_s`` or the end of ``proc``."""
        schedule = [list(entry) for entry in schedule]
        self.epoch = epoch
        while proc.poll() is None:
            t = (time.time_ns() - epoch) * 1e-9
            if t > until_s:
                return
            for entry in schedule:
                start, end, every, attack = entry
                due = 0
                while entry[0] <= min(t, end) and due < 50:
                    attack(entry[0])
                    entry[0] += every
                    due += 1
            time.sleep(0.0005)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def attacked_run(out, startup_s, schedule, until_s, timeout_s=120):
    """A realtime ``tvc hil`` run into ``out`` with a Hostile sending ``schedule`` (entries
    (start, end, period, attack(hostile, t)) in scenario time) until ``until_s``; its
    (returncode, stdout, stderr, counts sent, scenario time of each attack's last message)."""
    proc = subprocess.Popen(tvc_hil(out, '--startup', str(startup_s)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    hostile = None
    try:
        epoch = wait_for_epoch(out, proc)
        hostile = Hostile(ctx)
        hostile.run(proc, epoch, [(a, b, every, lambda t, f=f: f(hostile, t))
                                  for a, b, every, f in schedule], until_s=until_s)
        stdout, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
        if hostile is not None:
            hostile.close()
        rclpy.shutdown(context=ctx)
    return proc.returncode, stdout, stderr, hostile.sent, hostile.last_sent_s


def max_error_from_scenario_deg(out) -> dict:
    """Per channel, the largest |scenario's own reference - true nozzle| of a run [deg]."""
    run = read_run(str(out))
    sc = scenario('robust')
    errors = {}
    for ch in CHANNEL_NAMES:
        r, cfg = run.channels[ch], sc.channels[ch]
        profile = Profile(cfg.reference, cfg.actuator.nozzle_limit_rad)
        own = np.array([profile(t).angle_rad for t in r.t])
        errors[ch] = float(np.degrees(np.max(np.abs(own - r.state[:, 2]))))
    return errors


@pytest.fixture(scope='module')
def attacked(tmp_path_factory):
    out = tmp_path_factory.mktemp('attack') / 'run'
    # a start-up margin for a busy machine: a rig armed after scenario time 0 misses the start
    # of the sine whatever the attack (tvc hil warns about it)
    code, stdout, stderr, sent, last_s = attacked_run(out, 6, [
        (1.0, 3.0, 0.001, lambda h, t: h.torque(1.0 if int(t * 10) % 2 else -1.0)),
        (3.5, 3.6, 1.0, lambda h, t: h.sample_an_hour_ahead()),
        (4.0, 6.0, 0.02, lambda h, t: h.junk()),
        (5.0, 7.0, 0.01, lambda h, t: h.reference(t))], until_s=8.5)
    assert code == 0, stderr[-3000:]
    # every attack must have reached the rig while it ran (8 s), or the assertions on what it
    # refused say nothing: CI once saw the references sent in one late burst, after the
    # controller had stopped
    assert last_s['reference'] < 7.5 and last_s['junk'] < 7.0, last_s
    return out, json.loads(stdout), sent


def test_the_hostile_script_really_sent_everything(attacked):
    _, _, sent = attacked
    # (at their rates: a busy machine may slow this process down, not stop it)
    assert sent['torque'] > 1000 and sent['hour ahead'] == 1
    assert sent['junk'] > 10 and sent['reference'] > 20     # of 100 and 200 (CI: 91 and 50)


def test_the_nozzle_follows_the_scenarios_own_reference_throughout(attacked):
    out, report, _ = attacked
    assert not [w for w in report['warnings'] if 'armed only after' in w]
    run = read_run(str(out))
    for ch, error in max_error_from_scenario_deg(out).items():
        print(f'\nMEASURED under attack, {ch}: max |scenario reference - true nozzle| '
              f'{error:.4f} deg')
        assert error < 0.1, error
        assert run.channels[ch].t[-1] > 7.99
    # the report agrees, unless the recorder could not keep up (it then says so: on a machine
    # loaded beyond its two cores it drops samples, and the bag is incomplete)
    assert report['spec_met'] is True or report['complete'] is False, report['spec']


def test_the_timing_counts_the_controllers_commands_only(attacked):
    _, report, sent = attacked
    # at most one command a period came from the controller; the 2000 rogue ones do not count
    assert report['timing']['scenario']['commands'] <= 8 * 1000 + 1 < 8000 + sent['torque']


def test_every_intrusion_is_in_the_run_warnings(attacked):
    _, report, _ = attacked
    warnings = '\n'.join(report['warnings'])
    assert 'the drive refused' in warnings and HOSTILE in warnings
    assert 'a sender with no identity' in warnings             # the untokened commands
    assert 'references messages from ' + HOSTILE in warnings
    assert 'oversized' in warnings and 'stamp' in warnings


def test_every_intrusion_is_on_diagnostics(attacked):
    out, _, _ = attacked
    errors = []
    for m in BagReader(str(out)).decoded('/diagnostics'):
        errors += [(s.name, s.message) for s in m.message.status
                   if s.level == DiagnosticStatus.ERROR[0]]    # rclpy: bytes; the bag: int
    drive = [text for name, text in errors if name.endswith('drive')]
    inputs = [text for name, text in errors if name.endswith('inputs')]
    assert any(HOSTILE in text for text in drive), drive[:3]
    assert any(HOSTILE in text for text in inputs), inputs[:3]


def _tiny_filesystem(path, size='3m'):
    """A 3 MB tmpfs at ``path`` (root only); None where it cannot be mounted."""
    path.mkdir()
    proc = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                          capture_output=True)
    return path if proc.returncode == 0 else None


def test_a_full_disk_stops_the_run_safely_with_one_line_and_its_json(tmp_path):
    mount = _tiny_filesystem(tmp_path / 'tiny')
    out = (mount or tmp_path) / 'run'

    def file_size_limit():      # no tmpfs here: a file-size limit fails writes the same way
        resource.setrlimit(resource.RLIMIT_FSIZE, (3 << 20, 3 << 20))
    limit = None if mount is not None else file_size_limit
    try:
        proc = subprocess.run(tvc_hil(out), capture_output=True, text=True, timeout=300,
                              preexec_fn=limit)
        logs = ''.join(p.read_text(errors='replace') for p in (out / 'logs').glob('*.log'))
    finally:
        if mount is not None:
            subprocess.run(['umount', '-l', str(mount)], capture_output=True)
    assert proc.returncode == 1, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith('tvc hil: error')]
    assert len(lines) == 1 and 'recorder' in lines[0], proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr
    report = json.loads(proc.stdout)
    assert report['error'] and report['spec_met'] is False
    assert 'Traceback' not in logs and 'recording stopped' in logs
