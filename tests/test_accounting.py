"""Every published message is accounted for: a bag that misses what a writer published says so.

A realtime ``tvc hil`` run whose recorder is stopped (SIGSTOP) for 2 s mid-run: the sensor
samples sent meanwhile (best effort) are lost to it, and so are the reliable commands that fell
out of their writer's 1 s history. The writers' counts on /diagnostics and the bag then
disagree, and the report and ``tvc bag info`` say the bag is incomplete, per topic and writer,
with as many messages as the recorder's own drop count (from the gaps of sequence numbers)
found missing on those topics.

(What it loses depends on the machine: over UDP the samples sent while it stood still wait in
its socket buffer, 8 MiB, and the rest is dropped; the reliable ones are repaired from their
writers' 1 s history.)
"""

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from conftest import wait_until
from tvc_core.interface import MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC
from tvc_core.report import bag_info

STOP_AT_S, STOPPED_S = 1.5, 2.0
MISSING = re.compile(r'^the bag is incomplete: (\S+) misses (\d+) of the (\d+) messages (\S+) ')


def recorder_pid(out: Path) -> int | None:
    try:
        return json.loads((out / 'pids.json').read_text())['tvc_recorder'][-1]
    except (OSError, ValueError, KeyError):
        return None


def epoch_of(out: Path) -> int | None:
    import yaml
    try:
        return yaml.safe_load((out / 'params' / 'tvc_plant.yaml').read_text())[
            '/**']['ros__parameters']['epoch_ns']
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return None


def test_a_recorder_stopped_for_two_seconds_leaves_a_bag_that_says_what_it_misses(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen([sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario', 'robust',
                             '--duration', '5', '--out', str(out), '--json'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        epoch = wait_until(lambda: epoch_of(out), 60.0, 'the plant of tvc hil')
        pid = wait_until(lambda: recorder_pid(out), 60.0, 'the recorder of tvc hil')
        time.sleep(max(0.0, (epoch - time.time_ns()) * 1e-9 + STOP_AT_S))
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STOPPED_S)               # the fault itself: 2 s stopped
        os.kill(pid, signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr[-3000:]
    report = json.loads(stdout)
    drops = json.loads((out / 'stats' / 'tvc_recorder.json').read_text())['drops']
    print(f'\nMEASURED recorder stopped {STOPPED_S:g} s: drops {drops}; warnings '
          f'{[w for w in report["warnings"] if "incomplete" in w]}')
    missing = {}
    for w in report['warnings']:
        m = MISSING.match(w)
        if m:
            missing[m.group(1)] = missing.get(m.group(1), 0) + int(m.group(2))
    # the recorder lost what its socket buffer could not hold while it stood still: some of
    # the best-effort sensor samples at least (it saw the gaps)
    assert drops[MOTOR_STATES_TOPIC] + drops[NOZZLE_STATES_TOPIC] > 0, drops
    # and the accounting finds as many missing, topic by topic, as the recorder counted lost
    # (a drop before the writer's first count after the recorder's first message, or after
    # its last, is the recorder's alone)
    for topic, n in drops.items():
        if n:
            assert abs(missing.get(topic, 0) - n) <= 0.02 * n + 5, (topic, n, missing)
    for topic in missing:
        assert drops.get(topic, 0) > 0, (topic, missing, drops)
    # tvc bag info says the same
    assert [w for w in bag_info(str(out))['warnings'] if 'incomplete' in w] == \
        [w for w in report['warnings'] if w.startswith('the bag is incomplete: /')]
