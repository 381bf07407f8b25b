"""Style: flake8 at ament's 99 columns over every package, the scripts and the tests; no path of
a developer's machine anywhere in the tree."""

from pathlib import Path
import re
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ['tvc_core', 'tvc_ros', 'tvc_plant_node', 'tvc_controller_node', 'tvc_autopilot_node',
           'tvc_bringup', 'tvc_canopen_driver', 'tvc_campaign', 'scripts/bench.py',
           'scripts/results_table.py', 'scripts/mutation.py', 'scripts/mutation_survivors.py',
           'scripts/named_mutants.py', 'scripts/measurements.py', 'scripts/campaign_record.py',
           'scripts/attack_bench.py', 'scripts/effects_sweep.py', 'scripts/tune_cascade.py',
           'tests']


def test_flake8_is_clean():
    proc = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                           *TARGETS], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


# the places a developer's files live; the project names its files by their path in the tree
MACHINE_PATHS = re.compile(r'(?<![\w.])/(?:work|home|root|Users|farm)/')


def test_no_path_of_a_developers_machine():
    files = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split('\0')
    found = []
    for name in filter(None, files):
        path = ROOT / name
        if path.suffix in ('.png', '.mcap', '.whl') or not path.is_file():
            continue
        for number, line in enumerate(path.read_text(errors='replace').splitlines(), 1):
            if MACHINE_PATHS.search(line):
                found.append(f'{name}:{number}: {line.strip()}')
    assert not found, '\n'.join(found)
