#!/usr/bin/env python3
"""What junk on the loop's topics costs the 1 kHz loop: a clean realtime run beside one run per
flood, each flood sent from this process for 2 s of an 8 s `tvc hil --scenario robust` run.

    .venv/bin/python scripts/attack_bench.py [--runs N] [--only NAME ...]

Prints, per case: the controller's deadline misses (a period over 1.5 ms) and p99 period, the
command rate and longest gap over the scenario window, the CPU time the host took from the VM
meanwhile (steal), and the maximum error of the true nozzle against the scenario's own reference
(the specification is 0.1 deg). The attacker is the one of
tests/test_attacks.py. Every row also goes to a dated measurement file,
docs/measurements/attack-bench-DATE.md and .json (``--no-record``: not).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import measurements

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from test_attacks import attacked_run, max_error_from_scenario_deg  # noqa: E402


START, END = 3.0, 5.0          # scenario time of each flood [s]
CASES = {                      # name: (period [s], what the attacker sends each time)
    'clean': (None, None),
    'rogue torque 1 kHz': (0.001, lambda h, t: h.torque(1.0)),
    '1000-point references + 10,000-name samples, 50 Hz': (0.02, lambda h, t: h.junk()),
    'rogue references 100 Hz': (0.01, lambda h, t: h.reference(t)),
    'forged sensor samples 2 kHz': (0.0005, lambda h, t: h.sample_an_hour_ahead()),
}


def one_run(name: str, work: Path) -> dict:
    period, attack = CASES[name]
    out = work / f'{name.split()[0]}-{time.monotonic_ns()}'
    schedule = [] if attack is None else [(START, END, period, attack)]
    code, stdout, stderr, *_ = attacked_run(out, 5, schedule, until_s=END, timeout_s=180)
    if code != 0:
        return {'case': name, 'error': stderr.strip().splitlines()[-1:]}
    report = json.loads(stdout)
    error = max(max_error_from_scenario_deg(out).values())
    c, w = report['timing']['controller'], report['timing']['scenario']
    return {'case': name, 'run_dir': str(out), 'max_error_deg': round(error, 4),
            'deadline_misses': c['deadline_misses'], 'period_p99_us': c['period_p99_us'],
            'rate_hz': w.get('rate_hz'), 'longest_gap_ms': w.get('longest_gap_ms'),
            'vm_steal_ms': (report['timing'].get('vm_steal') or {}).get('cpu_ms'),
            'refused': sum(int(s.split()[3]) for s in report['warnings']
                           if s.startswith(('the drive refused', 'the controller refused'))
                           and s.split()[3].isdigit())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=1, help='runs of each case')
    parser.add_argument('--only', nargs='+', choices=list(CASES), help='these cases')
    parser.add_argument('--keep', metavar='DIR', help='keep the runs (bags) in DIR')
    parser.add_argument('--no-record', action='store_true', help='do not write the dated '
                        'measurement files docs/measurements/attack-bench-DATE.md and .json')
    args = parser.parse_args()
    started = measurements.start()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', '61')
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        for _ in range(args.runs):
            for name in args.only or CASES:
                rows.append(one_run(name, work))
                if not args.keep:
                    rows[-1].pop('run_dir', None)      # gone with the temporary directory
                print(json.dumps(rows[-1]), flush=True)
    if not args.no_record:
        measurements.record('attack-bench', started, {'rows': rows}, table(rows))
    return 0


def table(rows: list[dict]) -> str:
    """One line per run: the case and its figures."""
    return measurements.cases_table(rows, 'case', 'case', [
        'deadline_misses', 'period_p99_us', 'rate_hz', 'longest_gap_ms', 'max_error_deg',
        'vm_steal_ms', 'refused', 'error'])


if __name__ == '__main__':
    sys.exit(main())
