"""Killed and interrupted processes of a HIL run.

* ``kill -9`` of the controller mid-run: the drive's watchdog takes the torque away within its
  timeout, the nozzle stays inside its limit, and a restarted controller resumes tracking.
* SIGINT to ``tvc hil``: every child process ends and the bag is closed; SIGKILL of ``tvc hil``
  itself: the children get SIGTERM from the kernel (parent-death signal) and close the bag too.
"""

import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
import warnings

import numpy as np

from tvc_core.bag import BagReader, joint_state_arrays_many
from tvc_core.cdr import decode_clock, decode_joint_state
from tvc_core.recorded_run import CUSTOM_KEY, read_run

from conftest import recorded_so_far, wait_until
from test_accounting import MISSING


def tvc_hil(out, *extra):
    return [sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario', 'robust', '--clock',
            'realtime', '--out', str(out), '--json', *extra]


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                   # a zombie is not alive either
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split()[2] != 'Z'
    except OSError:
        return False


def drive_stalls(run_dir):
    """(start, end) in scenario time of each stall the plant logged ('drive stalled X ms')."""
    epoch_ns = json.loads(BagReader(str(run_dir)).custom_data[CUSTOM_KEY])['epoch_ns']
    out = []
    for line in (Path(run_dir) / 'logs' / 'tvc_plant.log').read_text().splitlines():
        m = re.search(r'\[(\d+\.\d+)\] \[[^]]*tvc_plant\]: drive stalled ([\d.]+) ms', line)
        if m:
            end = float(m.group(1)) - epoch_ns * 1e-9
            out.append((end - float(m.group(2)) * 1e-3, end))
    return out


def test_killed_controller_leaves_the_plant_safe_and_a_restart_resumes(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.run(tvc_hil(out, '--duration', '10', '--fault', 'kill-controller@4',
                                  '--fault', 'restart-controller@5'),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    injected = {m.group(1): float(m.group(2)) for w in report['warnings']
                for m in [re.search(r'fault injected: (\S+) at t = ([\d.]+) s', w)] if m}
    kill_s, restart_s = injected['kill-controller'], injected['restart-controller']
    assert 4.0 <= kill_s < 4.5 and 5.0 <= restart_s < 5.5, injected
    # every node's published counts against the bag: the killed controller counted what it
    # sent up to its last count (once a second), the restarted one is a writer of its own, and
    # the bag holds all of it -- a shortfall is named only on a topic the recorder itself
    # dropped messages of (a loaded machine)
    drops = json.loads((out / 'stats' / 'tvc_recorder.json').read_text())['drops']
    for w in report['warnings']:
        m = MISSING.match(w)
        if m:
            assert drops.get(m.group(1), 0) > 0, (w, drops)
    run = read_run(str(out))
    epoch = 0.0
    for ch in ('pitch', 'yaw'):
        r = run.channels[ch]
        t = r.t - epoch
        cmd_ok = np.isfinite(r.command_nm)
        # the last command before the kill, and the first after the restart
        before = t[cmd_ok & (t < restart_s)]
        after = t[cmd_ok & (t > restart_s)]
        assert before.size and after.size
        t_last, t_back = before.max(), after.min()
        # nothing commands once the controller is killed (the command's latency aside); a
        # restart is a cold start of a Python process: 1-2 s idle, 2.2 s once in CI at load 7;
        # what matters is that it comes back and tracks within the run
        assert t_last < kill_s + 0.2 and restart_s < t_back < restart_s + 3.0, (t_last, t_back)
        if t_last < kill_s - 0.1:
            # the controller fell silent before it was killed (in CI once 0.5 s: the machine
            # did not run it); the watchdog must then have acted from its last command on
            warnings.warn(f'the last command came {kill_s - t_last:.3f} s before the kill')
        # the drive disables the torque within its 50 ms watchdog
        idle = (t > t_last) & (t < t_back)
        zero = t[idle & (r.applied_nm == 0.0)]
        assert zero.size
        print(f'\nMEASURED kill -9 controller ({ch}): zero torque '
              f'{1e3 * (zero.min() - t_last):.1f}'
              f' ms after the last command; restarted controller commands after '
              f'{t_back - t_last:.3f} s; max |nozzle| '
              f'{np.degrees(np.max(np.abs(r.state[:, 2]))):.2f} deg')
        # watchdog timeout + the command's latency (stamp to arrival) + one plant period; or
        # the plant itself stood still from then on (Fast DDS has held the plant's tick for 2 s
        # once, as the killed reader's shared-memory port timed out): a drive stall passes
        # with the torque off, unseen, and the plant says so in its log
        if zero.min() - t_last > 0.05 + 0.005:
            stall = [(a, b) for a, b in drive_stalls(out) if a <= t_last + 0.055
                     and b >= zero.min() - 0.055]
            assert stall, (zero.min() - t_last, drive_stalls(out))
            warnings.warn(f'the plant stood still {1e3 * (stall[0][1] - stall[0][0]):.0f} ms '
                          f'from t = {stall[0][0]:.3f} s, when the controller was killed: '
                          'torque off for the stall')
        assert np.all(r.applied_nm[idle & (t >= zero.min())] == 0.0)
        # the nozzle never passes its limit, and tracking comes back after the restart
        assert np.max(np.abs(r.state[:, 2])) <= r.nozzle_limit_rad
        late = t > t_back + 1.0
        err = np.degrees(np.abs(r.ref[late, 0] - r.state[late, 2]))
        assert late.any() and np.max(err) < 0.1, np.max(err)
    logs = sorted(p.name for p in (out / 'logs').glob('tvc_controller*.log'))
    assert logs == ['tvc_controller.2.log', 'tvc_controller.log']
    pids = json.loads((out / 'pids.json').read_text())
    assert len(pids['tvc_controller']) == 2
    assert not any(alive(p) for ps in pids.values() for p in ps)


def _wait_for_recording(out, proc, messages=1000, timeout_s=60.0):
    """Until the run's bag holds ``messages`` (the run is under way, whatever the machine)."""
    wait_until(lambda: proc.poll() is not None or recorded_so_far(out) > messages, timeout_s,
               lambda: f'{recorded_so_far(out)} messages recorded', interval_s=0.2)
    assert proc.poll() is None, 'tvc hil ended before the test could stop it'


def _wait_for_pids(out, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        f = out / 'pids.json'
        if f.exists():
            pids = json.loads(f.read_text())
            if {'tvc_plant', 'tvc_controller', 'tvc_autopilot', 'tvc_recorder'} <= set(pids):
                return pids
        time.sleep(0.1)
    raise AssertionError('the bring-up did not start its nodes')


def test_sigint_to_tvc_hil_ends_every_process_and_closes_the_bag(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen(tvc_hil(out, '--duration', '20'), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    pids = _wait_for_pids(out)
    _wait_for_recording(out, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr[-2000:]
    assert not any(alive(p) for ps in pids.values() for p in ps)
    reader = BagReader(str(out), strict=True)          # closed properly: summary, metadata
    assert not reader.truncated
    assert reader.metadata['message_count'] > 1000
    report = json.loads(stdout)
    assert any('interrupted' in w for w in report['warnings'])


def test_sigkill_of_tvc_hil_leaves_no_orphan(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen(tvc_hil(out, '--duration', '20'), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    pids = _wait_for_pids(out)
    _wait_for_recording(out, proc)
    proc.kill()
    proc.wait()
    end = time.monotonic() + 20.0
    while time.monotonic() < end and any(alive(p) for ps in pids.values() for p in ps):
        time.sleep(0.1)
    left = {name: p for name, ps in pids.items() for p in ps if alive(p)}
    assert not left, left
    reader = BagReader(str(out))                        # the recorder closed it on SIGTERM
    assert not reader.truncated and reader.metadata is not None
    assert math.isfinite(reader.metadata['message_count'])


def test_killed_recorder_leaves_a_bag_that_reports(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.run(tvc_hil(out, '--duration', '6', '--fault', 'kill-recorder@3'),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert any('cut short' in w for w in report['warnings']), report['warnings']
    assert report['samples'] > 1000
    reader = BagReader(str(out))
    assert reader.truncated
    assert not Path(out, 'metadata.yaml').exists()


def test_a_frozen_controller_and_a_frozen_plant_apply_no_stale_or_future_command(tmp_path):
    """SIGSTOP the controller for 0.3 s, later the plant: every torque the drive applied in the
    whole run came from a command that answered one of the 10 samples before the interval
    (never a later one, never an older one), and the frozen plant did not replay the missed
    time: it resumed at the current sample, with an ERROR, instead of a burst of old ones."""
    out = tmp_path / 'run'
    proc = subprocess.run(tvc_hil(out, '--duration', '8', '--fault', 'freeze-controller@3',
                                  '--fault', 'freeze-plant@6'),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    reader = BagReader(str(out))
    period = 1_000_000
    arrays = joint_state_arrays_many(reader, ['/tvc/motor/torque_command', '/tvc/sim/loads'])
    cmd_stamps, cmd_names, _, _, cmd_effort = arrays['/tvc/motor/torque_command']
    load_stamps, load_names, load_values, _, _ = arrays['/tvc/sim/loads']
    pitch_cmd = np.clip(cmd_effort[:, list(cmd_names).index('pitch_motor_joint')], -1.5, 1.5)
    applied = load_values[:, list(load_names).index('pitch/applied_torque_nm')]
    by_stamp = dict(zip(cmd_stamps.tolist(), pitch_cmd.tolist()))
    epoch = json.loads(reader.custom_data[CUSTOM_KEY])['epoch_ns']
    for stamp, torque in zip(load_stamps.tolist(), applied.tolist()):
        # the whole run, its end included: a stopping controller waits for the recorder to
        # acknowledge its last commands (tests/test_shutdown.py)
        if torque != 0.0:
            sources = [by_stamp.get(stamp - k * period) for k in range(1, 11)]
            assert torque in sources, (stamp, torque)
    plant = json.loads((out / 'stats' / 'tvc_plant.json').read_text())
    assert plant['stalls'] >= 1 and plant['stale_commands_refused'] > 0
    # the frozen plant published no backlog: every sample left within the stall limit of its
    # stamp, and the samples of the frozen time are missing, not replayed
    samples = [(m.publish_time_ns, decode_joint_state(m.data).stamp_ns)
               for m in reader.messages('/tvc/motor/joint_states')]
    stamps = np.array(sorted(s for _, s in samples))
    late = [(p - s) * 1e-6 for p, s in samples if s > epoch + 5.9e9]
    print(f'\nMEASURED frozen plant: longest sample gap {np.max(np.diff(stamps)) * 1e-6:.1f} '
          f'ms, latest publication after 5.9 s {max(late):.1f} ms after its stamp')
    # (one sample may be in flight: taken before the SIGSTOP, published after the SIGCONT;
    # the controller refuses it, 20 ms behind its clock)
    assert sorted(late)[-2] < 20.0
    assert np.max(np.diff(stamps)) > 0.25e9
    assert any('stalled' in w for w in report['warnings'])
    errors = [s.message for m in reader.decoded('/diagnostics') for s in m.message.status
              if s.level == 2 and s.name.endswith('drive')]
    assert any('stalled' in e for e in errors)
    for ch in ('pitch', 'yaw'):
        r = report['channels'][ch]
        assert r['max_abs_nozzle_deg'] <= 10.0


# Long enough for the plant to step past the 1000-deep history lockstep had (STALL_STEPS at
# the pace the run is measured to step), and never longer than STALL_MAX_S, short of what Fast
# DDS's shared memory survives: with the recorder stopped 2 s, the controller's writer once never
# delivered to it again (CHANGELOG.md, 2026-12-15), whatever the history.
STALL_STEPS = 1250
LOCKSTEP_HISTORY_BEFORE = 1000
STALL_MIN_S, STALL_MAX_S = 0.8, 0.95


def lockstep_pace(out) -> float:
    """Steps per second of a lockstep run being recorded, from the wall-clock publish times of
    its last recorded /clock messages."""
    from tvc_core.bag import BagWarning
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        sent = sorted(m.publish_time_ns for m in BagReader(str(out)).messages('/clock'))[-500:]
    return (len(sent) - 1) / ((sent[-1] - sent[0]) * 1e-9)


def test_a_stalled_recorder_loses_no_lockstep_step(tmp_path):
    """Lockstep records every step: SIGSTOP the recorder for STALL_STEPS steps while the plant
    steps.
    With the 1000-deep history lockstep had, this lost 2,000 steps of every topic: the plant
    stepped on, and its writers let go of what the recorder had not acknowledged. The history
    now holds more than such a stall: every topic of the bag holds every step, and the recorder
    counted no drop."""
    out = tmp_path / 'run'
    proc = subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario', 'robust',
                             '--clock', 'lockstep', '--duration', '12', '--out', str(out),
                             '--json'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        # the recorder, once the plant steps: the bag's first chunks are on disk
        end = time.monotonic() + 120.0
        recorder = None
        while time.monotonic() < end and proc.poll() is None:
            try:
                recorder = json.loads((out / 'pids.json').read_text())['tvc_recorder'][0]
            except (OSError, ValueError, KeyError):
                pass
            if recorder and sum(p.stat().st_size for p in out.glob('*.mcap')) > 300_000:
                break
            time.sleep(0.02)
        assert recorder and proc.poll() is None, 'the lockstep run did not start stepping'
        pace = lockstep_pace(out)
        stall_s = min(max(STALL_STEPS / pace, STALL_MIN_S), STALL_MAX_S)
        stopped_ns = time.time_ns()
        os.kill(recorder, signal.SIGSTOP)
        time.sleep(stall_s)
        os.kill(recorder, signal.SIGCONT)
        resumed_ns = time.time_ns()
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr[-2000:]
    report = json.loads(stdout)
    steps = report['timing']['plant']['steps']
    assert steps == 12001
    counts = json.loads((out / 'stats' / 'tvc_recorder.json').read_text())
    assert sum(counts['drops'].values()) == 0, counts['drops']
    # every step's stamp on every loop topic
    reader = BagReader(str(out))
    clock = {decode_clock(m.data) for m in reader.messages('/clock')}
    assert len(clock) == steps
    for topic in ('/tvc/motor/joint_states', '/tvc/nozzle/joint_states', '/tvc/sim/joint_states',
                  '/tvc/sim/loads', '/tvc/motor/torque_command', '/tvc/controller/state'):
        stamps = {decode_joint_state(m.data).stamp_ns for m in reader.messages(topic)}
        assert stamps == clock, (topic, len(stamps), sorted(clock - stamps)[:5])
    # the stop fell while the plant stepped: steps went out while the recorder stood still,
    # more than the old history held where the machine steps fast enough for that within
    # STALL_MAX_S, and reached the bag all the same
    during = sum(stopped_ns <= m.publish_time_ns <= resumed_ns
                 for m in reader.messages('/tvc/sim/joint_states'))
    print(f'\nMEASURED lockstep at {pace:.0f} steps/s with the recorder stopped {stall_s:.2f} s: '
          f'{during} steps published meanwhile, {steps} steps recorded, 0 drops')
    assert during > 0.5 * pace * stall_s, (during, pace, stall_s)
    if pace * STALL_MAX_S > 1.2 * LOCKSTEP_HISTORY_BEFORE:
        assert during > LOCKSTEP_HISTORY_BEFORE, (during, pace, stall_s)
    else:
        warnings.warn(f'the machine stepped {pace:.0f} steps/s: the {stall_s:.2f} s stall held '
                      f'{during} steps, not more than the old history of '
                      f'{LOCKSTEP_HISTORY_BEFORE}')
