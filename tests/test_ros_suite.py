"""The ROS 2 node suite end to end: layout, lockstep, realtime, replay and bags.

The HIL runs are module fixtures (one lockstep and one realtime run of the robust scenario,
20 s each), shared by the tests that read them.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from tvc_core.bag import BagReader, joint_state_arrays_many
from tvc_core.interface import TOPICS, TORQUE_COMMAND_TOPIC
from tvc_core.params import DriveParams, SupervisorParams
from tvc_core.recorded_run import read_run
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

from conftest import recorded_so_far, wait_until

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {'tvc_plant_node': 'plant_node', 'tvc_controller_node': 'controller_node',
            'tvc_autopilot_node': 'autopilot_node', 'tvc_bringup': 'recorder',
            'tvc_core': 'tvc', 'tvc_canopen_driver': 'canopen_driver'}


def tvc(*args, timeout=600):
    return subprocess.run([sys.executable, '-m', 'tvc_core.cli', *args], capture_output=True,
                          text=True, timeout=timeout)


def hil(tmp_path_factory, clock):
    out = tmp_path_factory.mktemp(f'hil-{clock}') / 'run'
    proc = tvc('hil', '--scenario', 'robust', '--clock', clock, '--duration', '20',
               '--out', str(out), '--json')
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stdout[-2000:]
    return out, json.loads(lines[0])


@pytest.fixture(scope='module')
def lockstep(tmp_path_factory):
    return hil(tmp_path_factory, 'lockstep')


@pytest.fixture(scope='module')
def realtime(tmp_path_factory):
    return hil(tmp_path_factory, 'realtime')


def test_colcon_workspace_has_the_ros2_run_layout(colcon_workspace):
    """`colcon build` in ros2_ws/ installs each executable where `ros2 run` looks for it."""
    install = colcon_workspace
    for pkg, exe in PACKAGES.items():
        assert (install / pkg / 'lib' / pkg / exe).is_file(), (pkg, exe)
    for pkg in (*PACKAGES, 'tvc_ros', 'tvc_campaign'):
        assert (install / pkg / 'share' / pkg / 'package.xml').is_file()
        assert (install / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages'
                / pkg).is_file()
    for pkg, cfg in (('tvc_plant_node', 'plant.yaml'),
                     ('tvc_controller_node', 'controller.yaml'),
                     ('tvc_autopilot_node', 'autopilot.yaml'),
                     ('tvc_canopen_driver', 'canopen_driver.yaml')):
        assert (install / pkg / 'share' / pkg / 'config' / cfg).is_file()
    assert (install / 'tvc_canopen_driver' / 'share' / 'tvc_canopen_driver' / 'eds'
            / 'tvc_cia402_drive.eds').is_file()
    assert (install / 'tvc_bringup' / 'share' / 'tvc_bringup' / 'launch'
            / 'tvc_hil.launch.py').is_file()
    # the installed executable runs: it reads its parameters and refuses a bad one by name
    site = [str(p) for p in install.glob('*/lib/python3.11/site-packages')]
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(site)}
    exe = install / 'tvc_plant_node' / 'lib' / 'tvc_plant_node' / 'plant_node'
    run = subprocess.run([str(exe), '--ros-args', '-p', 'pitch.actuator.nozzle_limit_rad:=-1.0'],
                         capture_output=True, text=True, timeout=60, env=env)
    assert run.returncode == 2, run.stdout + run.stderr
    assert 'pitch.actuator.nozzle_limit_rad' in run.stderr + run.stdout


def test_launch_file_compiles():
    src = (ROOT / 'tvc_bringup' / 'launch' / 'tvc_hil.launch.py').read_text()
    compile(src, 'tvc_hil.launch.py', 'exec')


def test_config_files_are_the_generated_defaults():
    from tvc_bringup.cli import default_parameters
    for pkg, node, name in (('tvc_plant_node', 'tvc_plant', 'plant.yaml'),
                            ('tvc_controller_node', 'tvc_controller', 'controller.yaml'),
                            ('tvc_autopilot_node', 'tvc_autopilot', 'autopilot.yaml'),
                            ('tvc_canopen_driver', 'tvc_canopen_driver', 'canopen_driver.yaml')):
        assert (ROOT / pkg / 'config' / name).read_text() == default_parameters(node), name


def test_lockstep_run_equals_tvc_sim(lockstep):
    """The nodes add nothing but transport: same nozzle trajectory as tvc sim, to 1e-9 rad."""
    out, report = lockstep
    run = read_run(str(out))
    sc = scenario('robust')
    sim = simulate(sc.channels, duration_s=20.0, seed=0)
    for ch in ('pitch', 'yaw'):
        a = run.channels[ch].state[:, 2]
        b = sim.channels[ch].state[:, 2]
        assert len(a) == len(b) == 20001
        assert np.max(np.abs(a - b)) < 1e-9
        assert np.max(np.abs(run.channels[ch].command_nm - sim.channels[ch].command_nm)) < 1e-9
    assert report['spec_met'] is True
    assert report['timing']['recorder']['drops'] == 0


def test_lockstep_with_plant_params_equals_tvc_sim(tmp_path):
    """tvc hil --plant-params: the plant node gets the true plant (heavier nozzle, another
    dead-zone, a transducer offset, one more sample of delay), the controller keeps the
    nominal one -- the same trajectory as tvc sim with the same file -- and the report
    names the differences."""
    plant = tmp_path / 'plant.yaml'
    plant.write_text('common:\n  actuator: {nozzle_inertia_kg_m2: 12.0, deadzone_upper_nm: 28.0}\n'
                     '  sensors: {transducer_offset_rad: 3.0e-4, extra_delay_samples: 1}\n')
    out = tmp_path / 'run'
    proc = tvc('hil', '--scenario', 'robust', '--clock', 'lockstep', '--duration', '3',
               '--plant-params', str(plant), '--out', str(out), '--json')
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report['plant_differs']['yaw.actuator.nozzle_inertia_kg_m2'] == [9.2, 12.0]
    from tvc_core.params import apply_plant_overrides_file
    sc = scenario('robust')
    sim = simulate(sc.channels, duration_s=3.0, seed=0,
                   plant_configs=apply_plant_overrides_file(str(plant), sc.channels))
    run = read_run(str(out))
    for ch in ('pitch', 'yaw'):
        assert np.max(np.abs(run.channels[ch].state[:, 2] - sim.channels[ch].state[:, 2])) \
            < 1e-9
    controller = (out / 'params' / 'tvc_controller.yaml').read_text()
    assert 'nozzle_inertia_kg_m2: 9.2' in controller and 'transducer_offset' not in controller


def test_separate_processes_talk_over_topics(lockstep):
    out, report = lockstep
    logs = {p.stem: p.read_text() for p in (out / 'logs').glob('*.log')}
    assert set(logs) == {'tvc_plant', 'tvc_controller', 'tvc_autopilot', 'tvc_recorder'}
    stats = {p.stem: json.loads(p.read_text()) for p in (out / 'stats').glob('*.json')}
    assert {'tvc_plant', 'tvc_controller', 'tvc_recorder'} <= set(stats)
    # every node's traffic reached the recorder through DDS
    reader = BagReader(str(out))
    names = {t.name for t in reader.topics}
    assert {t.name for t in TOPICS} <= names
    diag_sources = set()
    for m in reader.decoded('/diagnostics'):
        diag_sources |= {s.name.split(':')[0] for s in m.message.status}
    assert {'tvc_plant', 'tvc_controller', 'tvc_autopilot'} <= diag_sources


@pytest.mark.parametrize('which', ['lockstep', 'realtime'])
def test_every_bag_decodes_and_its_counts_match(which, request):
    out, _ = request.getfixturevalue(which)
    reader = BagReader(str(out), strict=True)
    meta = reader.metadata
    assert meta['version'] == 9
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    seen = {}
    for m in reader.decoded():
        seen[m.topic] = seen.get(m.topic, 0) + 1
        assert m.message is not None
    assert seen == {k: v for k, v in counts.items() if v}
    assert sum(seen.values()) == meta['message_count']
    assert meta['files'][0]['message_count'] == meta['message_count']


def wait_for_log(bringup, node, text, timeout_s=60.0):
    """Until ``node``'s log holds ``text`` (the node is up and got that far)."""
    path = Path(bringup.path('logs', f'{node}.log'))
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text():
            return
        assert bringup.alive(node), bringup.last_words(node)
        time.sleep(0.05)
    raise AssertionError(f'{node} did not log {text!r} in {timeout_s:g} s')


def test_replay_into_a_fresh_controller_reproduces_the_commands(lockstep, tmp_path):
    """Golden log through ROS: replay the sensor and reference topics into a new lockstep
    controller node and record what it commands."""
    out, _ = lockstep
    from tvc_bringup.processes import Bringup
    from tvc_bringup.rig import node_parameters
    b = Bringup(str(tmp_path / 'replay'))
    channels = scenario('robust').channels
    try:
        b.start('tvc_recorder', {'tvc_recorder': {'ros__parameters': {
            'output': str(tmp_path / 'replay'),
            'topics': ['/tvc/motor/torque_command']}}})
        b.start('tvc_controller', node_parameters('tvc_controller', channels, {
            'clock_mode': 'lockstep', 'auto_arm': True}))
        # up, and the recorder has matched the controller's command publisher
        wait_for_log(b, 'tvc_recorder', 'recording /tvc/motor/torque_command')
        proc = tvc('replay', str(out), '--rate', '1', '--start-delay', '2', '--topics',
                   '/tvc/reference', '/tvc/motor/joint_states', '/tvc/nozzle/joint_states')
        assert proc.returncode == 0, proc.stderr[-2000:]
        # until the recorder has every answer on disk (it finishes a chunk every 0.5 s): a busy
        # controller may still be answering the last samples when the replay ends
        wait_until(lambda: recorded_so_far(tmp_path / 'replay') >= 20001, 120.0, lambda:
                   f'{recorded_so_far(tmp_path / "replay")} of 20001 commands recorded',
                   interval_s=0.5)
    finally:
        b.stop_all()
    new = joint_state_arrays_many(BagReader(str(tmp_path / 'replay')),
                                  ['/tvc/motor/torque_command'])['/tvc/motor/torque_command']
    old = joint_state_arrays_many(BagReader(str(out)),
                                  ['/tvc/motor/torque_command'])['/tvc/motor/torque_command']
    assert len(new[0]) == len(old[0]) == 20001
    assert np.array_equal(new[0], old[0])
    assert np.array_equal(new[4], old[4])


STALL_S = 0.005        # a sample sent 5 periods late, or 5 ms without a command: a stall
# After a stall the loop is judged again from a recovery time after its end, by what the
# fail-safe rules did during it (at the run's 1 kHz):
# - shorter than the drive's limit on a command's age: the drive kept applying the
#   controller's previous command, nothing to recover from but a few late commands: 0.1 s;
# - shorter than the controller's sensor timeout: the torque was off, no channel faulted; the
#   loop recovers as from a small step (settling 0.14 s), twice that: 0.3 s;
# - longer: a dropout fault, the 100-sample resume, then that settling: 0.5 s.
# (Loaded machines showed a dozen 5 ms stalls a run at load 7, three dozen of 5-20 ms at load 9:
# 0.5 s after each left 76-79 % of the run, while the specification held on all the rest.)
STALE_COMMAND_S = DriveParams().max_command_age_periods * 1e-3
SENSOR_TIMEOUT_S = SupervisorParams().sensor_timeout_periods * 1e-3
RECOVERY_S = 0.5


def recovery_s(stall) -> float:
    if stall.duration_s < STALE_COMMAND_S:
        return 0.1
    return 0.3 if stall.duration_s < SENSOR_TIMEOUT_S else RECOVERY_S


def measured_stalls(out):
    """The stalls the run's own messages show -- sensor samples sent late (the plant stamps
    each with its due time) or missing, gaps between commands (the controller sends every
    period), a
    first command after scenario time 0 (the processes took longer than ``--startup`` to come
    up and arm) -- and the scenario's epoch."""
    from tvc_core.cdr import peek_header
    from tvc_core.timing import late_sends, send_gaps, Stall
    reader = BagReader(str(out))
    epoch = json.loads(reader.recorded_metadata['custom_data']['tvc'])['epoch_ns']
    due, sent = zip(*[(peek_header(m.data)[0], m.publish_time_ns)
                      for m in reader.messages('/tvc/motor/joint_states')])
    commands = [m.publish_time_ns for m in reader.messages('/tvc/motor/torque_command')]
    stalls = (late_sends(due, sent, STALL_S, 'the plant')
              # a stall of stall_periods or more the plant passes unseen: its samples are missing
              + send_gaps(due, STALL_S, 'the plant (samples it skipped)')
              + send_gaps(commands, STALL_S, 'the controller'))
    first = min(commands)
    if first > epoch + STALL_S * 1e9:        # started too late (the machine was slow to start)
        stalls.append(Stall(epoch, (first - epoch) * 1e-9, 'the controller (its first command)'))
    return stalls, epoch


def test_realtime_keeps_rate_and_meets_the_specification(realtime):
    """Over the 20 s scenario window the controller sends 1000 commands a second to within 1 %
    and the run meets tvc sim's specification. This 2-core VM is sometimes paused as a whole:
    such a stall is measured from the bag (samples sent late, commands missing) and reported;
    the specification must then hold on every sample outside the stalls and a recovery time
    after each (0.1-0.5 s, by what the fail-safe rules did: ``recovery_s``), and the controller's
    typical period must be its own. A run without a measured stall must meet the specification
    whole, lose nothing and fault nothing."""
    from tvc_core.spec import SPECS
    out, report = realtime
    c = report['timing']['controller']
    w = report['timing']['scenario']
    timing = (f"scenario window: {w['commands']} commands, {w['rate_hz']} Hz, longest gap "
              f"{w['longest_gap_ms']} ms, {w['gaps_over_5_ms']} gaps > 5 ms; controller "
              f"period p99 {c['period_p99_us']} us, max {c['period_max_us']} us, "
              f"{c['deadline_misses']} deadline misses, latency p99 {c['latency_p99_us']} us")
    stalls, epoch = measured_stalls(out)
    duration = 20.0
    end = epoch + int(duration * 1e9)
    window = [s for s in stalls if s.end_ns >= epoch and s.start_ns <= end]
    stats = {p.stem: json.loads(p.read_text()) for p in (out / 'stats').glob('*.json')}
    plant, ctrl = stats['tvc_plant'], stats['tvc_controller']
    if plant['stalls']:        # the drive turned the torque off for a stall: its samples show it
        assert any(s.what.startswith('the plant') and s.duration_s >= 0.9 * 20e-3
                   for s in stalls), (plant['stalls'], [s.text(epoch) for s in stalls])
    drops = report['timing']['recorder']['drops']
    faults = {ch: (n, ctrl['last_fault'][ch]) for ch, n in ctrl['faults'].items() if n}
    if not window:
        assert report['spec_met'] is True, (report['spec'], timing)
        assert abs(w['rate_error_pct']) < 1.0, timing
        assert drops == 0, (drops, timing)
        assert not faults, (faults, timing)
        return
    said = '; '.join(s.text(epoch) for s in window)
    warnings.warn(f'the machine stalled during the realtime run: {said} (spec met: '
                  f'{report["spec_met"]}, {drops} messages lost, faults {faults}); {timing}')
    # the loops ran at their rate whenever they ran: the controller's timer skips the periods
    # the machine did not run it (under load gaps of 2-5 ms as well as the stalls), so its rate
    # is judged by its typical period, the median interval between commands
    sent = np.sort([m.publish_time_ns for m in BagReader(str(out)).messages(TORQUE_COMMAND_TOPIC)
                    if epoch <= m.publish_time_ns <= end])
    period_s = float(np.median(np.diff(sent))) * 1e-9
    assert abs(1.0 / period_s - 1000.0) < 10.0, (period_s, timing)
    bounds = {key: bound for key, _, bound in SPECS['robust']}
    run = read_run(str(out))
    for ch, r in run.channels.items():
        t_ns = epoch + np.round(r.t * 1e9).astype(np.int64)
        keep = np.ones(len(r.t), dtype=bool)
        for s in window:
            keep &= ~((t_ns >= s.start_ns) & (t_ns <= s.end_ns + int(recovery_s(s) * 1e9)))
        err = np.degrees(r.ref[:, 0] - r.state[:, 2])
        late = keep & (r.t >= 2.0)
        assert np.sum(keep) > 0.8 * len(keep), (
            f'{ch}: the machine stalled over {100 * (1 - np.mean(keep)):.0f} % of the run: too '
            f'little left to judge the specification on ({said})')
        assert np.max(np.abs(err[keep])) < bounds['max_abs_error_deg'], (ch, said)
        assert np.sqrt(np.mean(err[late] ** 2)) < bounds['rms_error_after_2s_deg'], (ch, said)
        assert np.max(np.abs(r.applied_nm)) <= bounds['peak_torque_nm']
        assert r.stop_hits == 0


def test_realtime_loops_keep_their_cycle_and_no_sample_leaves_early(realtime):
    """The plant samples on the wall clock's millisecond grid (scenario time 0 on a sample),
    the autopilot's points on the scenario's 10 ms grid, and no message leaves before the
    time it is stamped with (a plant that took a sample early used to run a period ahead)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    from tvc_ros.messages import stamp_ns
    out, report = realtime
    reader = BagReader(str(out))
    epoch = json.loads(reader.recorded_metadata['custom_data']['tvc'])['epoch_ns']
    assert epoch % 1_000_000 == 0
    for topic, kind, grid in (('/tvc/motor/joint_states', JointState, 1_000_000),
                              ('/tvc/nozzle/joint_states', JointState, 1_000_000),
                              ('/tvc/reference', JointTrajectory, 10_000_000)):
        rows = np.array([(stamp_ns(deserialize_message(m.data, kind).header.stamp),
                          m.publish_time_ns) for m in reader.messages(topic)], dtype=np.int64)
        late = rows[rows[:, 0] >= epoch]
        assert len(late) > 1000, topic
        assert np.all((late[:, 0] - epoch) % grid == 0), topic
        assert np.all(late[:, 1] >= late[:, 0]), (topic, int(np.min(late[:, 1] - late[:, 0])))
    delays = report['timing']['plant']['command_delay_samples']
    assert set(delays) <= {'1', '2', '3', '4+'} and sum(delays.values()) > 15000


def test_a_controller_armed_late_postpones_the_scenario_instead_of_missing_it(tmp_path):
    """``--startup 0.5``: no rig comes up and arms that fast, so scenario time 0 is postponed
    on the plant, the autopilot and the recorder until the controller is armed. The scenario
    then begins armed: the first command goes out before its time 0, the step of the
    reference comes at its time 0, and the bag, the parameter files and the report all name
    the one time 0 the nodes ran with."""
    out = tmp_path / 'run'
    proc = tvc('hil', '--scenario', 'step', '--duration', '1', '--startup', '0.5', '--out',
               str(out), '--json')
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    said = [w for w in report['warnings'] if w.startswith('scenario time 0 postponed by')]
    assert said and not [w for w in report['warnings'] if 'armed only after' in w], \
        report['warnings']
    reader = BagReader(str(out))
    epoch = json.loads(reader.recorded_metadata['custom_data']['tvc'])['epoch_ns']
    import yaml
    for node in ('tvc_plant', 'tvc_autopilot'):
        params = yaml.safe_load((out / 'params' / f'{node}.yaml').read_text())
        assert params['/**']['ros__parameters']['epoch_ns'] == epoch, node
    # the recorder was up before the arming began: it took the new time 0 as a parameter
    assert 'scenario time 0 postponed by' in (out / 'logs' / 'tvc_recorder.log').read_text()
    first_command = min(m.publish_time_ns for m in reader.messages(TORQUE_COMMAND_TOPIC))
    assert first_command < epoch
    from tvc_core.cdr import decode_joint_trajectory
    from tvc_core.interface import REFERENCE_TOPIC
    references = [decode_joint_trajectory(m.data) for m in reader.messages(REFERENCE_TOPIC)]
    before = [r for r in references if r.stamp_ns < epoch]
    assert before and all(p.positions == (0.0, 0.0) for r in before for p in r.points)
    step = min(r.stamp_ns for r in references if any(p.positions[0] for p in r.points))
    assert epoch <= step < epoch + 20_000_000         # the autopilot's 10 ms grid
    assert report['spec_met'] is True, report['spec']


MOVE_EPOCH = '''
import sys, time, rclpy, yaml
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
params = sys.argv[1]                 # the run's params/tvc_autopilot.yaml
def planned():
    try:
        with open(params) as f:
            return yaml.safe_load(f)['/**']['ros__parameters']['epoch_ns']
    except (OSError, TypeError, KeyError):
        return None
while planned() is None:             # the run's autopilot, not a node of an earlier test
    time.sleep(0.05)
rclpy.init()
node = rclpy.create_node('bench_user')
get = node.create_client(GetParameters, '/tvc_autopilot/get_parameters')
put = node.create_client(SetParameters, '/tvc_autopilot/set_parameters')
while not (get.wait_for_service(timeout_sec=0.2) and put.wait_for_service(timeout_sec=0.2)):
    pass
def epoch():
    future = get.call_async(GetParameters.Request(names=['epoch_ns']))
    rclpy.spin_until_future_complete(node, future, timeout_sec=2.0)
    return future.result().values[0].integer_value
while epoch() != planned() or (epoch() - time.time_ns()) * 1e-9 > 2.0:
    time.sleep(0.02)                 # this run's, two seconds before its scenario begins
request = SetParameters.Request(parameters=[
    Parameter('epoch_ns', Parameter.Type.INTEGER, epoch() + 10**9).to_parameter_msg()])
future = put.call_async(request)
rclpy.spin_until_future_complete(node, future, timeout_sec=3.0)
result = future.result().results[0]
print(result.successful, result.reason, flush=True)
'''


def test_a_time_0_moved_by_someone_else_is_named_in_the_report(tmp_path):
    """A process of the bench postpones the autopilot's scenario time 0 by a second (its
    parameter service is open to the domain, as every ROS node's is): the run goes on, and the
    report names the node that kept another time 0 than the bag's record."""
    out = tmp_path / 'run'
    mover = subprocess.Popen([sys.executable, '-c', MOVE_EPOCH,
                              str(out / 'params' / 'tvc_autopilot.yaml')],
                             stdout=subprocess.PIPE, text=True)
    try:
        # time enough for the bench user to find the autopilot before the scenario begins
        proc = tvc('hil', '--scenario', 'step', '--duration', '2', '--startup', '6', '--out',
                   str(out), '--json')
        moved = mover.communicate(timeout=30)[0].strip()
    finally:
        if mover.poll() is None:
            mover.kill()
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert moved.startswith('True'), moved
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    named = [w for w in report['warnings'] if "scenario time 0 is +1.000 s from the bag's" in w]
    assert named and named[0].startswith('tvc_autopilot'), report['warnings']
    assert not [w for w in report['warnings'] if w.startswith('tvc_plant')], report['warnings']
