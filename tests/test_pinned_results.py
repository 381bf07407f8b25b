"""The results of docs/results.md, pinned: every row of its table within a few per cent of the
numbers ``scripts/results_table.py --write`` recorded in tests/data/pinned_results.json.

The specification tests (test_closed_loop.py) hold the runs to the paper's bounds, which are
1.4 to 90 times looser than what the controller achieves; these hold them to what it achieved,
so a regression by a factor of ten fails here whatever the bounds allow. The runs are
deterministic (seeded sensors, exact plant), so the pins move only when the code does: then
regenerate them on purpose and say so in the commit. The table in docs/results.md is the one the
pins give, to the digit.
"""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PINS = json.loads((ROOT / 'tests' / 'data' / 'pinned_results.json').read_text())
_spec = importlib.util.spec_from_file_location('results_table',
                                               ROOT / 'scripts' / 'results_table.py')
results_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results_table)

REL = 0.03
# below these a figure is at the resolution of the sensors and the sampling: absolute slack
ABS = {'settling_time_s': 2e-3, 'overshoot_pct': 2e-3, 'steady_state_error_pct': 5e-4,
       'max_abs_error_deg': 1e-5, 'rms_error_deg': 1e-5, 'rms_error_after_2s_deg': 1e-5,
       'peak_torque_nm': 1e-3, 'peak_current_a': 1e-2, 'chattering': 5e-3,
       'friction_error_rms_nm': 1e-2, 'max_abs_nozzle_deg': 1e-5, 'saturated_pct': 0.0,
       'peak_unsaturated_torque_nm': 1e-3}


@pytest.mark.parametrize('row', list(PINS['rows']))
def test_each_result_is_the_pinned_one(row, scenario_runs):
    scenario, controller, sensors = row.split('/')
    got = results_table.measure(scenario, controller, sensors,
                                run=scenario_runs(scenario, controller, sensors))
    pinned = PINS['rows'][row]
    assert set(got) == set(pinned)
    off = {}
    for key, want in pinned.items():
        value = got[key]
        if isinstance(want, float) and value is not None:
            if value != pytest.approx(want, rel=REL, abs=ABS[key]):
                off[key] = (value, want)
        elif value != want:
            off[key] = (value, want)
    assert not off, f'{row}: (now, pinned) {off}'


def test_the_results_table_is_the_pinned_one():
    doc = (ROOT / 'docs' / 'results.md').read_text()
    assert results_table.table(PINS['rows']) in doc, \
        'docs/results.md results table differs from the pins: scripts/results_table.py --write'
    assert list(PINS['rows']) == ['/'.join(r) for r in results_table.ROWS]


def test_the_pins_are_tight_enough_to_catch_a_tenfold_regression():
    """Every figure of a run on realistic sensors; with ideal ones some are at the level of
    rounding (an overshoot of 4e-4 %) and only the absolute slack holds them."""
    for row, pinned in PINS['rows'].items():
        if not row.endswith('/realistic'):
            continue
        for key, want in pinned.items():
            if isinstance(want, float) and want > 0.0 and key in ABS:
                assert 10 * want > want * (1 + REL) + ABS[key], (row, key)
