"""Style: flake8 at ament's 99 columns over every package, the scripts and the tests."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ['tvc_core', 'tvc_ros', 'tvc_plant_node', 'tvc_controller_node', 'tvc_autopilot_node',
           'tvc_bringup', 'tvc_canopen_driver', 'tvc_campaign', 'scripts/bench.py',
           'scripts/results_table.py', 'scripts/mutation.py', 'scripts/mutation_survivors.py',
           'scripts/named_mutants.py', 'tests']


def test_flake8_is_clean():
    proc = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                           *TARGETS], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
