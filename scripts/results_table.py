#!/usr/bin/env python3
"""The results table of docs/results.md, regenerated: each row a ``tvc sim`` run (1 kHz, seed 0,
pitch).

    .venv/bin/python scripts/results_table.py           # print the table
    .venv/bin/python scripts/results_table.py --write   # and update docs/results.md and the pins

``--write`` replaces the table under "## The table" in docs/results.md and writes every metric of
every row, unrounded, to tests/data/pinned_results.json, which tests/test_pinned_results.py
holds the runs to (within a few per cent: the runs are deterministic, so any change is a change
of the code). Regenerate only when a change is meant to move the results, and say so in the
commit.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import warnings

ROOT = Path(__file__).resolve().parents[1]
PINS = ROOT / 'tests' / 'data' / 'pinned_results.json'
RESULTS = ROOT / 'docs' / 'results.md'

ROWS = [('step', 'smc', 'realistic'), ('step', 'smc', 'ideal'), ('step', 'pid', 'realistic'),
        ('step', 'pid', 'ideal'), ('step', 'smc-sign', 'realistic'),
        ('sine', 'smc', 'realistic'), ('sine', 'smc', 'ideal'), ('sine', 'pid', 'realistic'),
        ('sine', 'pid', 'ideal'), ('sine', 'smc-sign', 'realistic'),
        ('robust', 'smc', 'realistic'), ('robust', 'smc', 'ideal'),
        ('robust', 'pid', 'realistic'), ('robust', 'pid', 'ideal'),
        ('robust', 'smc-sign', 'realistic')]
CHANNEL = 'pitch'
COLUMNS = [('settling [s]', 'settling_time_s'), ('overshoot [%]', 'overshoot_pct'),
           ('ss error [%]', 'steady_state_error_pct'), ('max err [deg]', 'max_abs_error_deg'),
           ('RMS err after 2 s [deg]', 'rms_error_after_2s_deg'),
           ('peak torque [N m]', 'peak_torque_nm'), ('peak current [A]', 'peak_current_a'),
           ('chattering [N m/s]', 'chattering'),
           ('friction est. RMS err [N m]', 'friction_error_rms_nm')]
HEADER = ('| scenario | controller | sensors | ' + ' | '.join(c for c, _ in COLUMNS)
          + ' | spec met |')


def measure(scenario_name: str, controller: str, sensors: str, run=None) -> dict:
    """The metrics of one row (the pitch channel), with the peak commanded torque and the
    specification of both channels; ``run`` a finished simulate() result, else one is made."""
    from tvc_core.metrics import channel_metrics, trace_of_run
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    from tvc_core.spec import check_spec
    import numpy as np
    if run is None:
        sc = scenario(scenario_name, sensors)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            run = simulate(sc.channels, controller=controller, duration_s=sc.duration_s,
                           seed=0, literal_gains=sc.literal_gains, scenario=scenario_name)
    ch = run.channels[CHANNEL]
    m = channel_metrics(trace_of_run(ch))
    unsat = ch.internals['torque_unsaturated_nm']
    m['peak_unsaturated_torque_nm'] = float(np.max(np.abs(unsat)))
    m['stop_contacts'] = int(ch.stop_hits)
    m['spec_met'] = all(all(check_spec(scenario_name, channel_metrics(trace_of_run(r))).values())
                        for r in run.channels.values())
    return m


def cell(value) -> str:
    return '-' if value is None else f'{value:.3g}'


def table(results: dict) -> str:
    lines = [HEADER, '|' + '---|' * (len(COLUMNS) + 4)]
    for key, m in results.items():
        s, c, x = key.split('/')
        lines.append(f'| {s} | {c} | {x} | ' + ' | '.join(cell(m[k]) for _, k in COLUMNS)
                     + f' | {"yes" if m["spec_met"] else "no"} |')
    return '\n'.join(lines)


def table_span(text: str) -> tuple[int, int]:
    """(start, end) of the results table in the text of docs/results.md."""
    start = text.index(HEADER)
    end = text.index('\n\n', start)
    return start, end


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--write', action='store_true',
                    help='update docs/results.md and tests/data/pinned_results.json')
    args = ap.parse_args()
    results = {'/'.join(row): measure(*row) for row in ROWS}
    text = table(results)
    print(text)
    if args.write:
        doc = RESULTS.read_text()
        start, end = table_span(doc)
        RESULTS.write_text(doc[:start] + text + doc[end:])
        PINS.write_text(json.dumps({'channel': CHANNEL, 'rows': results}, indent=1) + '\n')
        print(f'wrote {RESULTS.relative_to(ROOT)} and {PINS.relative_to(ROOT)}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
