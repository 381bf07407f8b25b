"""Outside readers do not disturb the loop: a realtime ``tvc hil`` run with a bench user's reader.

On a bench someone runs ``ros2 topic echo``, a plotting script or a Foxglove bridge on the
loop's topics, and it gets suspended (Ctrl-Z) or killed. The reader here is such a process, an
ordinary ROS 2 one (rmw_fastrtps's defaults in its LOCALHOST mode, not the suite's profile): it
joins the domain at scenario time 2 s, subscribes to the loop's three JointState topics with
their contract QoS (the sensors best effort, the commands reliable), decodes what it hears for
1.5 s, then exits, is killed (SIGKILL) or is stopped (SIGSTOP) until the run ends. The drive's
stalls and the loop's refused stamps must stay as in a clean run.

The three cases share one rig (a reader of each kind at once: a realtime run is the expensive
part); each test checks its own reader really read all three topics before it went, and the
loop. ``scripts/reader_bench.py`` runs each case alone, several times, for the figures.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from conftest import wait_until
from test_attacks import max_error_from_scenario_deg

JOIN_S, READ_S = 2.0, 1.5          # scenario time the reader joins at; how long it reads
DURATION_S = 6.0
READER_CASES = ('exits', 'killed', 'stopped')
# started with the rig, so that its imports are done before it is to join (a loaded machine
# takes seconds over them); it reads the scenario's time 0 from the plant's parameter file
READER = r'''
import json, sys, time
params, read_s, slow_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
import rclpy
import yaml
from sensor_msgs.msg import JointState
from tvc_ros.qos import topic_qos
while True:
    try:
        with open(params) as f:
            epoch_ns = yaml.safe_load(f)['/**']['ros__parameters']['epoch_ns']
        break
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        time.sleep(0.05)
join_ns = epoch_ns + int(float(sys.argv[4]) * 1e9)
time.sleep(max(0.0, (join_ns - time.time_ns()) * 1e-9))
rclpy.init()
node = rclpy.create_node('bench_reader')
heard = {}
def on(topic):
    def cb(msg):
        heard[topic] = heard.get(topic, 0) + 1
        if slow_s:
            time.sleep(slow_s)
    return cb
for topic in ('/tvc/motor/joint_states', '/tvc/nozzle/joint_states',
              '/tvc/motor/torque_command'):
    node.create_subscription(JointState, topic, on(topic), topic_qos(topic))
print(f'joined {(time.time_ns() - epoch_ns) * 1e-9:.3f}', flush=True)
end = time.monotonic() + read_s
told = False
while read_s < 0 or time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
    if not told and len(heard) == 3:
        print('heard all', flush=True)
        told = True
print(json.dumps(heard), flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def wait_for_epoch(out: Path, proc, timeout_s: float = 60.0) -> int:
    path = out / 'params' / 'tvc_plant.yaml'
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        try:
            return yaml.safe_load(path.read_text())['/**']['ros__parameters']['epoch_ns']
        except (OSError, TypeError, KeyError, yaml.YAMLError):
            time.sleep(0.05)
    raise AssertionError(f'tvc hil did not start its plant: {proc.poll()}')


def outside_reader_env() -> dict:
    """A bench user's environment: ROS 2's defaults, on this machine (not the suite's profile)."""
    env = {k: v for k, v in os.environ.items() if k != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def start_reader(out: Path, case: str):
    """A reader process of ``case`` that joins the run into ``out`` at scenario time
    ``JOIN_S``."""
    read_s = READ_S if case == 'exits' else -1.0
    slow_s = 0.002 if case == 'slow' else 0.0
    params = str(out / 'params' / 'tvc_plant.yaml')
    return subprocess.Popen([sys.executable, '-c', READER, params, str(read_s), str(slow_s),
                             str(JOIN_S)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=outside_reader_env())


def read_during_run(out: Path, cases, *, duration_s: float = DURATION_S,
                    hil_env: dict | None = None, extra: tuple = ()) -> dict:
    """A realtime robust run into ``out`` with an outside reader of each of ``cases`` at once
    ('exits', 'killed', 'stopped', 'slow': reads for the whole run taking 2 ms per message; a
    single name, or none for the clean run); the loop's figures, and per reader ``joined_s``
    (scenario time) and ``heard_all`` (it heard every topic before it went)."""
    cases = tuple(c for c in ((cases,) if isinstance(cases, str) else cases) if c != 'none')
    proc = subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario', 'robust',
                             '--duration', str(duration_s), '--out', str(out), '--json', *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=hil_env)
    readers, lines, seen = {}, {}, {}
    try:
        for case in cases:
            readers[case] = reader = start_reader(out, case)
            lines[case] = said = []
            threading.Thread(target=lambda r=reader, said=said: said.extend(r.stdout),
                             daemon=True).start()
        epoch = wait_for_epoch(out, proc)
        for case in cases:          # joined, and heard every topic (or ended, or timed out)
            said = lines[case]
            try:
                wait_until(lambda: len(said) >= 2 or readers[case].poll() is not None,
                           DURATION_S + 60.0, f'the {case} reader')
            except AssertionError:
                pass
            joined = next((float(x.split()[1]) for x in said if x.startswith('joined')), None)
            seen[case] = {'joined_s': joined,
                          'heard_all': any(x.startswith('heard all') for x in said)}
        for case, reader in readers.items():
            if case in ('killed', 'stopped') and seen[case]['joined_s'] is not None:
                time.sleep(max(0.0, (epoch + int((seen[case]['joined_s'] + READ_S) * 1e9)
                                     - time.time_ns()) * 1e-9))
                reader.send_signal(signal.SIGKILL if case == 'killed' else signal.SIGSTOP)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
        for reader in readers.values():
            if reader.poll() is None:
                reader.send_signal(signal.SIGCONT)
                reader.kill()
            reader.wait()
    assert proc.returncode == 0, stderr[-3000:]
    report = json.loads(stdout)
    plant = json.loads((out / 'stats' / 'tvc_plant.json').read_text())
    ctrl = json.loads((out / 'stats' / 'tvc_controller.json').read_text())
    stamps = sum(part.get('stamp', 0) for part in ctrl['refused_by_reason'].values())
    stamps += plant['refused_by_reason'].get('stamp', 0)
    timing = report['timing']
    return {'cases': '+'.join(cases) or 'none', 'readers': seen, 'stalls': plant['stalls'],
            'watchdog_trips': plant['watchdog_trips'], 'refused_stamp': stamps,
            'recorder_drops': timing['recorder']['drops'],
            'max_error_deg': round(max(max_error_from_scenario_deg(out).values()), 4),
            'plant_period_max_us': timing['plant']['period_max_us'],
            'controller_period_max_us': timing['controller']['period_max_us'],
            'plant_jitter_p99_us': timing['plant'].get('jitter_p99_us'),
            'controller_latency_p99_us': timing['controller'].get('latency_p99_us'),
            'vm_steal_ms': (timing.get('vm_steal') or {}).get('cpu_ms'),
            'vm_steal_bursts': len((timing.get('vm_steal') or {}).get('bursts') or ()),
            'armed_late': any('armed only after' in w for w in report['warnings']),
            'spec_met': report['spec_met'], 'warnings': report['warnings'],
            'run_dir': str(out)}


# what a clean run shows (scripts/reader_bench.py, docs/safety.md): at most one stall of the
# drive and two samples refused for their stamp. A VM that stood still on the host's behalf
# (steal, measured) can add a stall per burst and a refused sample per millisecond.
CLEAN_STALLS, CLEAN_REFUSED = 1, 2
# a reader that held a writer's thread (Fast DDS's shared memory did, for 2 s) shows as a plant
# period far beyond any scheduling delay of a clean run
HELD_US = 1_000_000


@pytest.fixture(scope='module')
def read_rig(tmp_path_factory):
    """One realtime run with a reader of each case."""
    figures = read_during_run(tmp_path_factory.mktemp('readers') / 'run', READER_CASES)
    print(f'\nMEASURED outside readers {"+".join(READER_CASES)}: {json.dumps(figures)}')
    return figures


@pytest.mark.parametrize('case', READER_CASES)
def test_an_outside_reader_does_not_disturb_the_loop(case, read_rig):
    figures = read_rig
    reader = figures['readers'][case]
    # the reader was a real one: it joined with time left to read (a loaded machine may delay
    # it) and heard all three topics before it went
    assert reader['joined_s'] is not None and reader['joined_s'] < DURATION_S - READ_S, figures
    assert reader['heard_all'], figures
    assert figures['plant_period_max_us'] < HELD_US, figures
    assert figures['controller_period_max_us'] < HELD_US, figures
    assert figures['stalls'] <= CLEAN_STALLS + figures['vm_steal_bursts'], figures
    assert figures['refused_stamp'] <= CLEAN_REFUSED + (figures['vm_steal_ms'] or 0.0), figures
