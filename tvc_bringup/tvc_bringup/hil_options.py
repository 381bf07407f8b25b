"""The command line of ``tvc hil``: its options, and what they resolve to (:class:`HilOptions`).

Bad options end here, before any process starts, with one line (UserError): a fault or a CAN
drive in lockstep, a run longer than usual without ``--long``, a run directory that already
holds a bag.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from dataclasses import dataclass

from tvc_core.controllers import check_hil_name
from tvc_core.errors import UserError
from tvc_core.options import add_run_options, check_workload, law_name, number
from tvc_core.recorded_run import run_name
from tvc_core.scenarios import scenario

from .rig import CANOPEN_RATE_HZ, default_rate_hz, DRIVE_NODES

__all__ = ['HilOptions', 'add_hil_arguments', 'ros_namespace', 'parse_faults', 'FAULTS',
           'FREEZE_S', 'STARTUP_S', 'REALTIME_LONG_S']

FAULTS = ('kill-controller', 'restart-controller', 'kill-recorder', 'kill-plant',
          'stop-autopilot', 'freeze-controller', 'freeze-plant')
FREEZE_S = 0.3         # how long a freeze-* fault holds the process stopped (SIGSTOP)
STARTUP_S = {'plant': 3.0, 'canopen': 6.0}      # default --startup per --drive
REALTIME_LONG_S = 60.0     # realtime runs longer than this need --long


def add_hil_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``tvc hil`` on its sub-parser ``p``."""
    add_run_options(p, law_name(check_hil_name), 'smc: the sliding-mode controller '
                    '(default); smc-sign: with a sign() switching term; pid: the PID baseline; '
                    'or a law installed in the tvc.controllers entry-point group (tvc '
                    "controllers lists them), or one named 'module:Class'")
    p.set_defaults(rate=None)          # 1000 Hz, or CANOPEN_RATE_HZ with --drive canopen
    p.add_argument('--clock', choices=('realtime', 'lockstep'), default='realtime')
    p.add_argument('--out', metavar='DIR', help='run directory (default bags/<run>)')
    p.add_argument('--namespace', type=ros_namespace, default='', metavar='NS',
                   help='run the rig in namespace NS: its nodes, topics (/NS/tvc/...), arm '
                   'service and, in lockstep, its /clock (as /NS/clock); two rigs in different '
                   'namespaces share a domain without hearing each other')
    p.add_argument('--startup', type=number(float, 0.5, 120.0, unit='s'), default=None,
                   metavar='S',
                   help='realtime: seconds for the processes to start before scenario time 0 '
                   f'(default {STARTUP_S["plant"]:g}; {STARTUP_S["canopen"]:g} with --drive '
                   'canopen, whose driver configures the drives by SDO first)')
    p.add_argument('--rt-priority', type=number(int, 0, 99), default=50, metavar='P',
                   help='realtime: SCHED_FIFO priority of the plant and controller (0 = the '
                   'normal time-sharing scheduler); default 50')
    p.add_argument('--foxglove', type=number(int, 1, 65535), nargs='?', const=8765, default=0,
                   metavar='PORT', help='serve the live topics to the Foxglove app on '
                   'ws://localhost:PORT (8765 without a value; docs/foxglove/tvc.json is a '
                   'layout for them)')
    p.add_argument('--drive', choices=tuple(DRIVE_NODES), default='plant',
                   help='what answers on the drive side of the contract: plant (the plant '
                   'node, default) or canopen (the CiA 402 driver node and a simulated CiA 402 '
                   'drive per channel on a loopback CAN bus; realtime only, at '
                   f'{CANOPEN_RATE_HZ:g} Hz unless --rate says otherwise)')
    p.add_argument('--can-log', action=argparse.BooleanOptionalAction, default=True,
                   help='--drive canopen: log every CAN frame to <run>/can.log (candump '
                   'format); default on')
    p.add_argument('--fault', action='append', default=[], metavar='KIND@T',
                   help='realtime: inject a fault at scenario time T [s]; KIND is one of '
                   + ', '.join(FAULTS) + ' (repeatable, e.g. --fault kill-controller@8 '
                   '--fault restart-controller@9)')


def ros_namespace(text: str) -> str:
    """An argparse type: a ROS namespace ('left', '/lab/left'), returned as '/left'."""
    name = text.strip('/')
    if name and not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*', name):
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace (letters, digits and '
                                         '_ in /-separated tokens that start with a letter)')
    return '/' + name if name else ''


def parse_faults(specs: list[str]) -> list[tuple[float, str]]:
    """``--fault KIND@T`` options as (T, KIND), in the order of T."""
    out = []
    for spec in specs:
        kind, _, when = spec.partition('@')
        try:
            t = float(when)
        except ValueError:
            t = math.nan
        if kind not in FAULTS or not math.isfinite(t) or t < 0.0:
            raise UserError(f'--fault {spec!r}: expected KIND@T with KIND one of '
                            f'{", ".join(FAULTS)} and T >= 0 seconds')
        out.append((t, kind))
    return sorted(out)


@dataclass(frozen=True)
class HilOptions:
    """What the user asked of one ``tvc hil`` run, every default resolved."""

    scenario: str
    controller: str
    sensors: str
    clock: str                    # 'realtime' or 'lockstep'
    drive: str                    # a key of rig.DRIVE_NODES
    seed: int
    rate_hz: float
    autopilot_rate_hz: float
    duration_s: float
    startup_s: float
    namespace: str                # '' or '/NS'
    faults: tuple                 # (scenario time [s], kind), in time order
    foxglove_port: int            # 0: no live view
    can_log: bool
    rt_priority: int
    params: str | None            # --params FILE
    plant_params: str | None      # --plant-params FILE
    run_dir: str
    json: bool

    @property
    def lockstep(self) -> bool:
        return self.clock == 'lockstep'

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> 'HilOptions':
        """The options of ``args`` (left as they are); UserError for a combination the run
        cannot make."""
        faults = parse_faults(args.fault)
        lockstep = args.clock == 'lockstep'
        if faults and lockstep:
            raise UserError('--fault needs --clock realtime (lockstep time is the plant\'s)')
        if args.drive == 'canopen' and lockstep:
            raise UserError('--drive canopen needs --clock realtime (a CAN bus has no lockstep)')
        rate = default_rate_hz(args.drive) if args.rate is None else args.rate
        duration = (scenario(args.scenario, args.sensors).duration_s if args.duration is None
                    else args.duration)
        if lockstep:
            check_workload(duration * rate, args.long, f'--duration {duration:g} at --rate '
                           f'{rate:g}')
        elif duration > REALTIME_LONG_S and not args.long:
            raise UserError(f'--duration {duration:g}: a realtime run of more than '
                            f'{REALTIME_LONG_S:g} s of wall time; add --long if you mean it')
        run_dir = os.path.abspath(args.out or os.path.join(
            'bags', run_name(args.scenario, args.clock, args.controller, args.namespace)))
        if os.path.exists(os.path.join(run_dir, 'metadata.yaml')):
            raise UserError(f'{run_dir} already holds a bag; choose another --out')
        return cls(scenario=args.scenario, controller=args.controller, sensors=args.sensors,
                   clock=args.clock, drive=args.drive, seed=args.seed, rate_hz=rate,
                   autopilot_rate_hz=args.autopilot_rate, duration_s=duration,
                   startup_s=STARTUP_S[args.drive] if args.startup is None else args.startup,
                   namespace=args.namespace, faults=tuple(faults), foxglove_port=args.foxglove,
                   can_log=args.can_log, rt_priority=args.rt_priority, params=args.params,
                   plant_params=args.plant_params, run_dir=run_dir, json=args.json)
