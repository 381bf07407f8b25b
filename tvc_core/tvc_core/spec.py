"""The specification each scenario must meet (paper Sec. IV, docs/results.md), on metrics."""

from __future__ import annotations

import operator

__all__ = ['SPECS', 'check_spec']

# scenario -> list of (metric key, comparison, bound); metrics from tvc_core.metrics
SPECS = {
    'step': [('settling_time_s', '<', 0.2), ('overshoot_pct', '<', 1.0),
             ('steady_state_error_pct', '<', 1.0), ('peak_torque_nm', '<=', 1.5)],
    'sine': [('max_abs_error_deg', '<', 0.1), ('rms_error_after_2s_deg', '<', 0.02),
             ('peak_torque_nm', '<=', 1.5)],
    'robust': [('max_abs_error_deg', '<', 0.1), ('rms_error_after_2s_deg', '<', 0.04),
               ('peak_torque_nm', '<=', 1.5)],
}

_OPS = {'<': operator.lt, '<=': operator.le}


def check_spec(scenario: str, metrics: dict) -> dict:
    """{'<key> <op> <bound>': bool} for the scenario's specification; {} if it has none."""
    out = {}
    for key, op, bound in SPECS.get(scenario, []):
        value = metrics.get(key)
        out[f'{key} {op} {bound:g}'] = value is not None and bool(_OPS[op](value, bound))
    return out
