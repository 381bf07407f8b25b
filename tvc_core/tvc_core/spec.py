"""The specification each scenario must meet (paper Sec. IV, docs/results.md, and the acceptance
figures of docs/acceptance.md), on metrics.

A line is (metric key, comparison, bound). Each scenario carries its lines in :data:`SPECS`; a
run can be judged on other lines or other bounds too (``tvc sim --spec-line``, a campaign spec's
``spec:``): :func:`parse_spec_line` reads one, :func:`spec_lines` lays them over the scenario's,
a line on the same metric replacing the scenario's.
"""

from __future__ import annotations

import math
import operator

from .metrics import METRIC_KEYS

__all__ = ['SPECS', 'SPEC_OPS', 'check_spec', 'parse_spec_line', 'spec_lines', 'SpecError']

# The small steps: the paper's step figures (overshoot and steady-state error within 1 %, in
# 0.2 s to the 2 % band, hence well within it to 5 %) and no hunting over the hold.
_SMALL_STEP = [('response_time_5pct_s', '<', 0.2), ('overshoot_pct', '<', 1.0),
               ('steady_state_error_pct', '<', 1.0), ('hunting_amplitude_deg', '<=', 0.0),
               ('peak_torque_nm', '<=', 1.5)]

# scenario -> list of (metric key, comparison, bound); metrics from tvc_core.metrics
SPECS = {
    'step': [('settling_time_s', '<', 0.2), ('overshoot_pct', '<', 1.0),
             ('steady_state_error_pct', '<', 1.0), ('peak_torque_nm', '<=', 1.5)],
    'sine': [('max_abs_error_deg', '<', 0.1), ('rms_error_after_2s_deg', '<', 0.02),
             ('peak_torque_nm', '<=', 1.5)],
    'robust': [('max_abs_error_deg', '<', 0.1), ('rms_error_after_2s_deg', '<', 0.04),
               ('peak_torque_nm', '<=', 1.5)],
    'step-0.1': _SMALL_STEP,
    'step-0.5': _SMALL_STEP,
}

_OPS = {'<': operator.lt, '<=': operator.le}
SPEC_OPS = tuple(_OPS)


class SpecError(ValueError):
    """A spec line that does not parse or names no metric."""


def parse_spec_line(text: str) -> tuple[str, str, float]:
    """``'hunting_amplitude_deg <= 0'`` -> ('hunting_amplitude_deg', '<=', 0.0)."""
    parts = str(text).split()
    if len(parts) != 3 or parts[1] not in _OPS:
        raise SpecError(f'spec line {text!r}: expected "METRIC OP BOUND" with OP one of '
                        + ', '.join(_OPS))
    key, op, bound = parts
    if key not in METRIC_KEYS:
        raise SpecError(f'spec line {text!r}: {key} is not a metric; known: '
                        + ', '.join(METRIC_KEYS))
    try:
        value = float(bound)
    except ValueError:
        raise SpecError(f'spec line {text!r}: bound {bound!r} is not a number') from None
    if not math.isfinite(value):
        raise SpecError(f'spec line {text!r}: bound {bound!r} is not finite')
    return key, op, value


def spec_lines(scenario: str, extra: tuple = ()) -> list[tuple[str, str, float]]:
    """The scenario's lines with ``extra``'s laid over them: a line on a metric the scenario
    judges replaces the scenario's, any other is added."""
    extra = list(extra)
    given = {key for key, _, _ in extra}
    return [line for line in SPECS.get(scenario, []) if line[0] not in given] + extra


def check_spec(scenario: str, metrics: dict, extra: tuple = ()) -> dict:
    """{'<key> <op> <bound>': bool} for the scenario's specification (with ``extra``'s lines,
    :func:`spec_lines`); {} if it has none. A metric that is undefined fails its line."""
    out = {}
    for key, op, bound in spec_lines(scenario, extra):
        value = metrics.get(key)
        out[f'{key} {op} {bound:g}'] = value is not None and bool(_OPS[op](value, bound))
    return out
