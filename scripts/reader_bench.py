#!/usr/bin/env python3
"""What an outside reader costs the 1 kHz loop: realtime ``tvc hil --scenario robust --duration
6`` runs, each with a bench user's reader process (the one of tests/test_outside_readers.py) that
joins at scenario time 2 s, subscribes to the loop's three JointState topics and decodes them for
1.5 s, then exits, is killed (SIGKILL) or is stopped (SIGSTOP); 'slow' reads the whole run taking
2 ms per message; 'none' is the clean run beside them.

    .venv/bin/python scripts/reader_bench.py [--runs N] [--only CASE ...] [--keep DIR]
        [--profile XML] [--hogs N] [--no-record]

Prints one JSON line per run: the drive's stalls (torque off), the samples and commands refused
for their stamp, the recorder's drops, the maximum error against the scenario's own reference,
the plant's and controller's longest period and the host's steal over the scenario; and writes
them to docs/measurements/reader-bench-DATE.md and .json. ``--hogs N`` runs N busy processes
beside the rig the whole time (what a loaded bench machine does to it).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

import measurements  # noqa: E402
from test_outside_readers import read_during_run  # noqa: E402
from tvc_core.bag import BagError  # noqa: E402

CASES = ('none', 'exits', 'killed', 'stopped', 'slow')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=1, help='runs of each case')
    parser.add_argument('--only', nargs='+', choices=CASES, help='these cases')
    parser.add_argument('--keep', metavar='DIR', help='keep the runs (bags) in DIR')
    parser.add_argument('--profile', metavar='XML', help="the rig's Fast DDS profile instead of "
                        "the suite's (to compare one with another)")
    parser.add_argument('--startup', type=float, default=None,
                        help="tvc hil's --startup [s] (default: tvc hil's)")
    parser.add_argument('--hogs', type=int, default=0, metavar='N',
                        help='N busy processes beside the rig during the runs')
    parser.add_argument('--no-record', action='store_true', help='do not write the dated '
                        'measurement files docs/measurements/reader-bench-DATE.md and .json')
    args = parser.parse_args()
    started = measurements.start()
    extra = () if args.startup is None else ('--startup', str(args.startup))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', '61')
    hil_env = None
    if args.profile:        # applied as it is, as the suite's own is (tvc_ros.runner)
        hil_env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=os.path.abspath(args.profile),
                       ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT')
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.hogs)]
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(args.keep or tmp)
            work.mkdir(parents=True, exist_ok=True)
            for _ in range(args.runs):
                for case in args.only or CASES:
                    out = work / f'{case}-{time.monotonic_ns()}'
                    try:
                        figures = read_during_run(out, case, hil_env=hil_env, extra=extra)
                    except (AssertionError, BagError) as exc:
                        figures = {'cases': case, 'error': str(exc).splitlines()[-1:]}
                    figures.pop('warnings', None)
                    if not args.keep:
                        figures.pop('run_dir', None)
                    rows.append(figures)
                    print(json.dumps(figures), flush=True)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    if not args.no_record:
        setting = (f'profile `{args.profile}`' if args.profile else "the suite's profile") + \
            (f', {args.hogs} busy processes beside the rig' if args.hogs else '')
        figures = {'rows': rows, 'hogs': args.hogs, 'profile': args.profile}
        measurements.record('reader-bench', started, figures,
                            f'Rig: {setting}.\n\n' + table(rows))
    return 0


def table(rows: list[dict]) -> str:
    """One line per run: the reader's case and the loop's figures."""
    return measurements.cases_table(rows, 'cases', 'outside reader', [
        'stalls', 'refused_stamp', 'recorder_drops', 'max_error_deg', 'plant_period_max_us',
        'controller_period_max_us', 'vm_steal_ms', 'spec_met', 'error'])


if __name__ == '__main__':
    sys.exit(main())
