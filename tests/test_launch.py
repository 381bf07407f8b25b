"""The launch file under Jazzy's own launch: what ``ros2 launch tvc_bringup tvc_hil.launch.py``
does after ``colcon build`` of ros2_ws/.

Jazzy's ``launch`` and ``launch_ros`` are not on PyPI. CI has wheels of them, built unchanged
from their sources, in ``../shared/vendor/ros2-launch`` beside the clone, with a stand-in for
``composition_interfaces`` and ``ros2_launch.py`` (what ``ros2 launch FILE ARGS`` does); they are
installed into a temporary directory, not the venv. A clone without them skips these tests;
tests/test_launch_file.py checks the launch file's decisions without launch.
"""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tvc_core.bag import BagReader
from tvc_core.recorded_run import read_run
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
VENDOR = ROOT.parent / 'shared' / 'vendor' / 'ros2-launch'
OSRF_PYCOMMON = 'osrf-pycommon==2.0.2'       # launch's one dependency the venv lacks


class LaunchRun:
    """One ``ros2 launch`` in its own process group (a terminal's Ctrl-C reaches the group)."""

    def __init__(self, cmd, cwd, env, log):
        self.log = log
        with open(log, 'w') as out:
            self.proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                         start_new_session=True)

    def output(self):
        return Path(self.log).read_text(errors='replace')

    def wait_for(self, text, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output():
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.1)
        return False

    def interrupt(self):
        os.killpg(self.proc.pid, signal.SIGINT)

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


class Launcher:
    def __init__(self, install, target):
        self.install = install
        self.launch_file = (install / 'tvc_bringup' / 'share' / 'tvc_bringup' / 'launch'
                            / 'tvc_hil.launch.py')
        self.pythonpath = os.pathsep.join([str(target), str(VENDOR / 'stand-ins')])
        self.runs = []

    def start(self, *arguments, cwd, path=None):
        """``ros2 launch tvc_bringup tvc_hil.launch.py ARGUMENTS`` in ``cwd``, after sourcing
        the install's setup.bash as a user does."""
        env = {**os.environ, 'PYTHONPATH': os.pathsep.join(
            p for p in (self.pythonpath, os.environ.get('PYTHONPATH')) if p)}
        if path is not None:
            env['PATH'] = path
        cmd = ['bash', '-c', 'source "$0/setup.bash" && exec "$@"', str(self.install),
               sys.executable, str(VENDOR / 'ros2_launch.py'), str(self.launch_file),
               *arguments]
        run = LaunchRun(cmd, cwd, env, Path(cwd) / f'launch-{len(self.runs)}.log')
        self.runs.append(run)
        return run


@pytest.fixture(scope='session')
def launch_install(tmp_path_factory):
    """Jazzy's launch and launch_ros installed into a temporary directory."""
    if not (VENDOR / 'ros2_launch.py').is_file():
        pytest.skip(f'no ROS 2 launch here: its wheels are not in {VENDOR} (CI has them beside '
                    'the clone); tests/test_launch_file.py checks the launch file without it')
    target = tmp_path_factory.mktemp('launch-packages')
    proc = subprocess.run(
        [sys.executable, '-m', 'pip', 'install', '--quiet', '--disable-pip-version-check',
         '--no-deps', '--target', str(target), *map(str, sorted(VENDOR.glob('*.whl'))),
         OSRF_PYCOMMON], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return target


@pytest.fixture
def ros2_launch(colcon_workspace, launch_install):
    launcher = Launcher(colcon_workspace, launch_install)
    yield launcher
    for run in launcher.runs:       # whatever a failed test left running
        run.kill()


def finished(output, process):
    """Where in ``output`` launch says ``process`` (e.g. 'recorder-1') has exited cleanly."""
    mark = f'[INFO] [{process}]: process has finished cleanly'
    assert mark in output, output[-3000:]
    return output.index(mark)


def launched(output):
    """The processes launch started (e.g. ['recorder-1', 'controller_node-2', ...])."""
    return [line.split('[')[2].split(']')[0] for line in output.splitlines()
            if 'process started with pid' in line]


def report(bag):
    proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'report', str(bag), '--json'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bags(cwd):
    return sorted(p for p in (Path(cwd) / 'bags').iterdir()) if (Path(cwd) / 'bags').is_dir() \
        else []


def test_a_lockstep_launch_ends_when_the_plant_is_done(ros2_launch, tmp_path):
    """The plant finishes; the controller and autopilot are stopped, then the recorder, which
    closes the bag; launch exits 0; the bag, new in bags/, is judged against the scenario and
    holds the trajectory tvc sim computes."""
    run = ros2_launch.start('clock_mode:=lockstep', 'duration_s:=3.0', cwd=tmp_path)
    assert run.wait(180) == 0, run.output()[-4000:]
    out = run.output()
    assert launched(out) == ['recorder-1', 'controller_node-2', 'autopilot_node-3',
                             'plant_node-4']
    assert 'lockstep: 3 s simulated in 3001 steps, done' in out
    plant = finished(out, 'plant_node-4')
    recorder = finished(out, 'recorder-1')
    assert plant < finished(out, 'controller_node-2') < recorder
    assert plant < finished(out, 'autopilot_node-3') < recorder
    assert "recording all topics except those '^/rosout$|^/parameter_events$' finds" in out
    [bag] = bags(tmp_path)
    assert bag.name.startswith('robust-lockstep-smc-') and (bag / 'metadata.yaml').is_file()
    obj = report(bag)
    assert obj['spec'] and obj['spec_met'] is True, obj
    assert obj['scenario'] == 'robust' and obj['controller'] == 'smc', obj
    sim = simulate(scenario('robust').channels, duration_s=3.0, seed=0)
    got = read_run(str(bag))
    for ch in ('pitch', 'yaw'):
        a, b = got.channels[ch].state[:, 2], sim.channels[ch].state[:, 2]
        assert len(a) == len(b) == 3001 and np.max(np.abs(a - b)) < 1e-9


def test_two_namespaced_rigs_run_at_once_each_into_its_own_judged_bag(ros2_launch, tmp_path):
    runs = {ns: ros2_launch.start('clock_mode:=lockstep', 'duration_s:=3.0',
                                  f'namespace:={ns}', cwd=tmp_path) for ns in ('left', 'right')}
    for ns, run in runs.items():
        assert run.wait(240) == 0, run.output()[-4000:]
        assert (f"recording the topics '^/{ns}/|^/diagnostics$' finds except those"
                in run.output())
    found = {b.name.rsplit('-', 1)[1]: b for b in bags(tmp_path)}
    assert set(found) == {'left', 'right'}, found
    for ns, bag in found.items():
        topics = {t.name for t in BagReader(str(bag)).topics}
        assert f'/{ns}/tvc/reference' in topics
        assert all(t.startswith(f'/{ns}/') or t == '/diagnostics' for t in topics), topics
        obj = report(bag)
        assert obj['spec'] and obj['spec_met'] is True, (ns, obj)


def test_a_realtime_launch_ends_cleanly_on_ctrl_c_with_a_readable_bag(ros2_launch, tmp_path):
    run = ros2_launch.start(cwd=tmp_path)
    assert run.wait_for('disarmed -> armed', 60), run.output()[-4000:]
    time.sleep(3.0)        # past scenario time 0 (3 s after the launch)
    run.interrupt()
    assert run.wait(60) == 0, run.output()[-4000:]
    out = run.output()
    for process in launched(out):
        finished(out, process)
    [bag] = bags(tmp_path)
    assert bag.name.startswith('robust-realtime-smc-')
    obj = report(bag)
    # judged against the scenario: shorter than it, so not met, and it says why
    assert obj['spec'] and obj['spec_met'] is False, obj
    assert any('the bag is incomplete' in w for w in obj['warnings']), obj['warnings']


@pytest.mark.parametrize('clock', ['lockstep', 'realtime'])
def test_record_false_starts_no_recorder_in_either_clock_mode(ros2_launch, tmp_path, clock):
    if clock == 'lockstep':
        run = ros2_launch.start('record:=false', 'clock_mode:=lockstep', 'duration_s:=1.0',
                                cwd=tmp_path)
        assert run.wait(120) == 0, run.output()[-4000:]       # no second subscriber awaited
        assert 'lockstep: 1 s simulated in 1001 steps, done' in run.output()
    else:
        run = ros2_launch.start('record:=false', cwd=tmp_path)
        assert run.wait_for('disarmed -> armed', 60), run.output()[-4000:]
        run.interrupt()
        assert run.wait(60) == 0, run.output()[-4000:]
    assert launched(run.output()) == ['controller_node-1', 'autopilot_node-2', 'plant_node-3']
    assert bags(tmp_path) == []


def test_plant_false_starts_the_rest_and_records_them(ros2_launch, tmp_path):
    """No plant (a real drive would publish the sensors): the controller waits disarmed."""
    run = ros2_launch.start('plant:=false', cwd=tmp_path)
    assert run.wait_for('recording /tvc/reference', 60), run.output()[-4000:]
    run.interrupt()
    assert run.wait(60) == 0, run.output()[-4000:]
    assert launched(run.output()) == ['recorder-1', 'controller_node-2', 'autopilot_node-3']
    [bag] = bags(tmp_path)
    counts = {t.name: t.message_count for t in BagReader(str(bag)).topics}
    assert counts.get('/tvc/reference', 0) > 0 and not counts.get('/tvc/motor/joint_states')


def _path_without_ros2():
    return os.pathsep.join(d for d in os.environ.get('PATH', '').split(os.pathsep)
                           if d and not shutil.which('ros2', path=d))


@pytest.mark.parametrize('arguments, message', [
    (('recorder:=rosbag2',), 'recorder:=rosbag2 runs `ros2 bag record`, and there is no ros2 '
     'on PATH'),
    (('plant:=false', 'clock_mode:=lockstep'), 'clock_mode:=lockstep needs plant:=true')])
def test_what_cannot_work_is_one_error_line_before_anything_starts(ros2_launch, tmp_path,
                                                                   arguments, message):
    run = ros2_launch.start(*arguments, cwd=tmp_path, path=_path_without_ros2())
    assert run.wait(60) == 1, run.output()[-4000:]
    out = run.output()
    errors = [line for line in out.splitlines() if '[ERROR]' in line]
    assert len(errors) == 1 and message in errors[0], out
    assert launched(out) == [] and 'Traceback' not in out and bags(tmp_path) == []


def test_a_recorder_that_cannot_start_ends_the_run_with_one_line(ros2_launch, tmp_path):
    """Its bag directory cannot be made (under a file): the lockstep plant would wait for it
    for ever; the other nodes are stopped and launch exits 1, saying which node ended it."""
    (tmp_path / 'file').write_text('')
    run = ros2_launch.start('clock_mode:=lockstep', 'duration_s:=1.0', 'bag:=file/bag',
                            cwd=tmp_path)
    assert run.wait(120) == 1, run.output()[-4000:]
    out = run.output()
    for process in ('controller_node-2', 'autopilot_node-3', 'plant_node-4'):
        finished(out, process)
    assert out.strip().splitlines()[-1].endswith(
        'tvc_recorder exited early (exit status 2), so the rig was stopped'), out[-2000:]
