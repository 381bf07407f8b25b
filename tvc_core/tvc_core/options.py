"""Numeric command-line options with ranges, and the guard on runs far longer than usual.

Every numeric option of a ``tvc`` verb is parsed by :func:`number` (argparse then refuses a value
out of range with one line naming the option, the value and the range) and a run whose work is
far beyond a normal one must be asked for with ``--long`` (:func:`check_workload`).
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

from .errors import UserError

__all__ = ['number', 'check_workload', 'NORMAL_SAMPLES', 'add_long_flag', 'add_run_options',
           'law_name',
           'SEED_MAX']

SEED_MAX = 2**31 - 1

# A normal run: the 20 s scenarios at 1 kHz are 20,001 samples per channel. Ten times that is
# still seconds of work offline; beyond it, --long says the user meant it.
NORMAL_SAMPLES = 200_000


def number(kind: type, low: float, high: float, *, low_open: bool = False,
           unit: str = '') -> Callable[[str], float]:
    """An argparse ``type`` for a ``kind`` (int or float) in [low, high] (or (low, high])."""
    bracket = '(' if low_open else '['
    shown = (str(low), str(high)) if kind is int else (f'{low:g}', f'{high:g}')
    allowed = f'{bracket}{shown[0]}, {shown[1]}]' + (f' {unit}' if unit else '')

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'{text!r} is not {"an integer" if kind is int else "a number"}; allowed '
                f'{allowed}') from None
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{text!r} is not finite; allowed {allowed}')
        if value < low or (low_open and value == low) or value > high:
            raise argparse.ArgumentTypeError(f'{text} is out of range; allowed {allowed}')
        return value
    parse.__name__ = kind.__name__       # argparse names the type in its messages
    return parse


def add_long_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--long', action='store_true',
                        help=f'allow a run of more than {NORMAL_SAMPLES:,} samples per channel '
                        '(or, for tvc hil, longer than a minute of wall time)')


def check_workload(samples: float, allowed: bool, what: str) -> None:
    """Refuse a run of more than :data:`NORMAL_SAMPLES` samples unless ``allowed``."""
    if samples > NORMAL_SAMPLES and not allowed:
        raise UserError(f'{what} is {samples:,.0f} samples per channel, more than '
                        f'{NORMAL_SAMPLES:,} (ten times a 20 s scenario); add --long if you '
                        'mean it')


def law_name(check: Callable[[str], str]) -> Callable[[str], str]:
    """An argparse ``type`` for a controller's name: ``check`` (a function of
    :mod:`tvc_core.controllers` that returns the name or raises LawError) as one line."""
    def parse(text: str) -> str:
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = 'controller'
    return parse


def add_run_options(parser: argparse.ArgumentParser, controller_name: Callable[[str], str],
                    controller_help: str) -> None:
    """The options ``tvc sim`` and ``tvc hil`` share: what to run and how fast
    (``controller_name``: the argparse ``type`` of ``--controller``, :func:`law_name`)."""
    from .scenarios import SCENARIOS
    parser.add_argument('--scenario', choices=SCENARIOS, default='robust')
    parser.add_argument('--controller', type=controller_name, default='smc', metavar='LAW',
                        help=controller_help)
    parser.add_argument('--sensors', choices=('realistic', 'ideal'), default='realistic')
    parser.add_argument('--rate', type=number(float, 1.0, 100000.0, unit='Hz'),
                        default=1000.0, metavar='HZ',
                        help='controller and plant sample rate (default 1000)')
    parser.add_argument('--duration', type=number(float, 0.0, 1e6, low_open=True, unit='s'),
                        default=None, metavar='S',
                        help="scenario time to run (default: the scenario's, 1 s step, 20 s "
                        'otherwise)')
    parser.add_argument('--seed', type=number(int, 0, SEED_MAX), default=0,
                        help='seed of the sensor noise')
    parser.add_argument('--autopilot-rate', type=number(float, 0.1, 10000.0, unit='Hz'),
                        default=100.0, metavar='HZ',
                        help='rate of the reference samples (default 100)')
    parser.add_argument('--params', metavar='FILE', help='YAML overrides: {common: ..., '
                        'pitch: ..., yaw: ...} with the sections of ChannelConfig')
    parser.add_argument('--plant-params', metavar='FILE', help='YAML overrides of the same '
                        'form for the true plant only (sections actuator, disturbance, '
                        'sensors, on top of --params); the controller keeps its parameters')
    parser.add_argument('--json', action='store_true', help='print exactly one JSON object')
    add_long_flag(parser)
