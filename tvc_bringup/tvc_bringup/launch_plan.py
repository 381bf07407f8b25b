"""What ``ros2 launch tvc_bringup tvc_hil.launch.py`` starts and how its run ends, decided
without launch (the launch file only turns the decisions into actions; the tests check them
here without ROS 2's launch, and under it in tests/test_launch.py).

:data:`ARGUMENTS` are the launch arguments. :func:`plan_rig` checks their values and returns the
:class:`RigPlan`: the nodes with their parameter files and overrides, the rosbag2 command, the
bag directory and what it keeps in custom data (what ``tvc report`` judges the bag by, as for
``tvc hil``). Anything that cannot work is one :class:`~tvc_core.errors.UserError` line before
any process starts. :class:`RigSupervisor` is told of every process exit and says whom to stop
next and whether the run failed: a lockstep run ends when the plant is done (the other nodes
stopped, then the recorder, last, so the bag holds everything and is closed); a process that
exits on its own before that ends the run, and the run fails.
"""

from __future__ import annotations

from argparse import ArgumentTypeError
from dataclasses import dataclass, field
import json
import os
import shutil
import time
from typing import Callable, Mapping

import yaml

from tvc_core.controllers import available_laws, check_hil_name, LawError
from tvc_core.errors import UserError
from tvc_core.interface import rig_topic_regex
from tvc_core.params import apply_overrides, CHANNEL_NAMES
from tvc_core.recorded_run import CUSTOM_KEY, hil_custom_data, run_name
from tvc_core.scenarios import scenario
from tvc_core.timing import next_cycle_ns

from .cli import CONFIG_FILES, CONFIG_SCENARIO
from .hil_options import ros_namespace, STARTUP_S
from .rig import PARAMETER_FILE_KEY

__all__ = ['Argument', 'ARGUMENTS', 'NodeLaunch', 'RigPlan', 'plan_rig', 'RigSupervisor',
           'Step', 'ROSBAG2']


@dataclass(frozen=True)
class Argument:
    """A launch argument: its name, default value (text, as launch has it) and description."""

    name: str
    default: str
    description: str
    choices: tuple[str, ...] | None = None


ARGUMENTS = (
    Argument('clock_mode', 'realtime', "'realtime' (wall clock) or 'lockstep' (the plant owns "
             'time; the run ends when duration_s is simulated)', ('realtime', 'lockstep')),
    Argument('duration_s', '0.0', 'lockstep: simulated seconds to run, then stop (0 = until '
             'Ctrl-C)'),
    Argument('controller', 'smc', "the control law: smc, smc-sign, pid, a law installed in "
             "the tvc.controllers entry-point group (tvc controllers lists them) or "
             "'module:Class'"),
    Argument('plant', 'true', 'false when a real drive publishes the sensors (realtime only)'),
    Argument('record', 'true', 'record the run (false: no recorder at all)'),
    Argument('recorder', 'tvc', "'tvc' (the suite's recorder) or 'rosbag2' (ros2 bag record "
             '-s mcap)', ('tvc', 'rosbag2')),
    Argument('bag', '', 'bag directory to record into; default: a new bags/<run> in the working '
             'directory, named as tvc hil names its runs (with the namespace)'),
    Argument('namespace', '', 'namespace of the rig: its nodes, topics and /clock'),
)
ROSBAG2 = 'rosbag2'           # the name of the ``ros2 bag record`` process
RECORDER = 'tvc_recorder'


@dataclass(frozen=True)
class NodeLaunch:
    """One node to start: ``parameters`` override its package's parameter file ``config``."""

    name: str
    package: str
    executable: str
    config: tuple[str, str] | None       # (package, file name) in that package's share/config
    parameters: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RigPlan:
    """What the launch file starts, and how the run ends."""

    namespace: str
    nodes: tuple[NodeLaunch, ...]
    rosbag2_cmd: tuple[str, ...] | None
    bag: str                       # the bag directory ('' when nothing records)
    ends_with: str | None          # the process whose clean exit ends the run (lockstep plant)
    recorder: str | None           # the process stopped last (RECORDER, ROSBAG2 or None)
    custom: dict                   # custom_data['tvc'] of the bag

    @property
    def processes(self) -> list[str]:
        return [n.name for n in self.nodes] + ([ROSBAG2] if self.rosbag2_cmd else [])


def _flag(name: str, text: str) -> bool:
    low = text.strip().lower()
    if low in ('true', '1'):
        return True
    if low in ('false', '0'):
        return False
    raise UserError(f'{name}:={text!r}: expected true or false')


def _read_parameters(path: str) -> dict:
    """The ``ros__parameters`` of a parameter file keyed ``/**``."""
    try:
        with open(path, encoding='utf-8') as f:
            return yaml.safe_load(f)[PARAMETER_FILE_KEY]['ros__parameters']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise UserError(f'{path}: not a parameter file keyed {PARAMETER_FILE_KEY} ({exc})') \
            from None


def _channels(params: dict, base: dict) -> dict:
    """The channel configurations a node runs with: its file's channel sections over ``base``."""
    return apply_overrides({c: params[c] for c in CHANNEL_NAMES if c in params}, base)


def _holds_bag(path: str) -> bool:
    return os.path.isdir(path) and any(
        n == 'metadata.yaml' or n.endswith('.mcap') for n in os.listdir(path))


def new_run_dir(parent: str, name: str, create: bool) -> str:
    """A directory ``parent/name`` that no run used yet (``name-2``, ``name-3``, ... if taken);
    made here when ``create`` (so two launches in the same second cannot both take it)."""
    for n in range(1, 1000):
        path = os.path.join(parent, name if n == 1 else f'{name}-{n}')
        if not create:
            if not os.path.exists(path):
                return path
            continue
        try:
            os.makedirs(parent, exist_ok=True)
            os.mkdir(path)
            return path
        except FileExistsError:
            continue
        except OSError as exc:
            raise UserError(f'cannot create the bag directory {path}: '
                            f'{exc.strerror or exc}') from None
    raise UserError(f'{parent} holds 999 runs named {name}; give bag:=DIR')


def plan_rig(values: Mapping[str, str], config_dir: Callable[[str], str], *,
             which: Callable[[str], str | None] = shutil.which,
             now_ns: int | None = None) -> RigPlan:
    """The plan of the launch arguments ``values`` (text, as launch gives them; missing ones
    take their defaults). ``config_dir(package)`` is that package's share/config directory.
    UserError (one line) for arguments that cannot work, before anything starts: an unknown
    value, lockstep without the plant, ``recorder:=rosbag2`` without ``ros2``, a ``bag`` that
    already holds a bag."""
    args = {a.name: str(values.get(a.name, a.default)) for a in ARGUMENTS}
    for a in ARGUMENTS:
        if a.choices is not None and args[a.name] not in a.choices:
            raise UserError(f'{a.name}:={args[a.name]!r}: expected one of '
                            + ', '.join(a.choices))
    clock, controller = args['clock_mode'], args['controller']
    try:
        check_hil_name(controller)
    except LawError as exc:
        names = ', '.join(n for n in available_laws() if n != 'smc-literal')
        raise UserError(f"controller:={controller!r}: expected one of {names} or "
                        f"'module:Class' ({exc})") from None
    lockstep = clock == 'lockstep'
    try:
        duration_s = float(args['duration_s'])
    except ValueError:
        duration_s = -1.0
    if not 0.0 <= duration_s <= 1e6:
        raise UserError(f"duration_s:={args['duration_s']!r}: expected seconds from 0 to 1e6")
    try:
        namespace = ros_namespace(args['namespace'])
    except ArgumentTypeError as exc:
        raise UserError(f'namespace:={exc}') from None
    plant, record = _flag('plant', args['plant']), _flag('record', args['record'])
    recorder_kind = args['recorder'] if record else ''
    if lockstep and not plant:
        raise UserError('clock_mode:=lockstep needs plant:=true: the plant owns lockstep time '
                        '(a real drive runs realtime)')
    if recorder_kind == 'rosbag2' and which('ros2') is None:
        raise UserError("recorder:=rosbag2 runs `ros2 bag record`, and there is no ros2 on PATH"
                        ' (source a ROS 2 install with rosbag2 and its mcap plugin), or record '
                        'with recorder:=tvc')
    if args['bag'] and record:
        if _holds_bag(args['bag']):
            raise UserError(f"bag:={args['bag']} already holds a bag; choose another directory")
        if os.path.exists(args['bag']) and not os.path.isdir(args['bag']):
            raise UserError(f"bag:={args['bag']} is a file, not a directory")
    files = {node: os.path.join(config_dir(pkg), name)
             for node, (pkg, name) in CONFIG_FILES.items()}
    plant_file = _read_parameters(files['tvc_plant'])
    base = scenario(CONFIG_SCENARIO).channels
    channels = _channels(_read_parameters(files['tvc_controller']), base)
    plants = _channels(plant_file, base)
    rate_hz = float(plant_file.get('rate_hz', 1000.0))
    now_ns = time.time_ns() if now_ns is None else now_ns
    # realtime: scenario time 0 on a sample of the plant, once the processes have started
    # (as tvc hil sets it); lockstep: the plant's time starts at 0
    epoch_ns = 0 if lockstep else next_cycle_ns(now_ns + int(STARTUP_S['plant'] * 1e9),
                                                int(round(1e9 / rate_hz)))
    custom = hil_custom_data(
        source='ros2 launch', scenario=CONFIG_SCENARIO, controller=controller, clock=clock,
        seed=int(plant_file.get('seed', 0)), rate_hz=rate_hz,
        drive='plant' if plant else 'external',
        sensors=plants[CHANNEL_NAMES[0]].sensors.model,
        duration_s=duration_s if lockstep and duration_s > 0.0 else
        scenario(CONFIG_SCENARIO).duration_s,
        epoch_ns=epoch_ns, namespace=namespace, channels=channels, plants=plants,
        started_ns=now_ns)
    bag = ''
    if record:
        bag = os.path.abspath(args['bag']) if args['bag'] else new_run_dir(
            os.path.abspath('bags'), run_name(CONFIG_SCENARIO, clock, controller, namespace,
                                              now_ns * 1e-9),
            create=recorder_kind == 'tvc')     # ros2 bag record wants to create it itself
    timing = {'clock_mode': clock} if lockstep else {'clock_mode': clock, 'epoch_ns': epoch_ns}
    nodes = []
    if recorder_kind == 'tvc':
        regex = rig_topic_regex(namespace)
        nodes.append(NodeLaunch(RECORDER, 'tvc_bringup', 'recorder', None, {
            'output': bag, 'custom_data': json.dumps({CUSTOM_KEY: json.dumps(custom)}),
            # lockstep: log times from the /clock it records anyway
            'log_time': 'clock' if lockstep else 'receive',
            **({'regex': regex} if regex else {})}))
    nodes.append(NodeLaunch('tvc_controller', 'tvc_controller_node', 'controller_node',
                            CONFIG_FILES['tvc_controller'],
                            {'clock_mode': clock, 'auto_arm': True, 'controller': controller}))
    nodes.append(NodeLaunch('tvc_autopilot', 'tvc_autopilot_node', 'autopilot_node',
                            CONFIG_FILES['tvc_autopilot'], dict(timing)))
    if plant:
        extra = dict(timing)
        if lockstep:
            # the first step waits for the sensors' subscribers that were started: the
            # controller, and the recorder when there is one
            extra.update(duration_s=duration_s, lockstep_min_subscribers=2 if record else 1)
        nodes.append(NodeLaunch('tvc_plant', 'tvc_plant_node', 'plant_node',
                                CONFIG_FILES['tvc_plant'], extra))
    rosbag2_cmd = None
    if recorder_kind == 'rosbag2':
        regex = rig_topic_regex(namespace)
        rosbag2_cmd = ('ros2', 'bag', 'record', '-s', 'mcap',
                       *(('-e', regex) if regex else ('-a',)), '-o', bag,
                       '--custom-data', f'{CUSTOM_KEY}={json.dumps(custom)}')
    return RigPlan(namespace=namespace, nodes=tuple(nodes), rosbag2_cmd=rosbag2_cmd, bag=bag,
                   ends_with='tvc_plant' if lockstep else None,
                   recorder={'tvc': RECORDER, 'rosbag2': ROSBAG2}.get(recorder_kind),
                   custom=custom)


@dataclass(frozen=True)
class Step:
    """What to do after a process exit: whom to stop now, and the error once all have ended."""

    stop: tuple[str, ...] = ()
    error: str = ''


class RigSupervisor:
    """How a launched rig ends, told of each process exit (:meth:`exited`).

    The first exit before launch shuts down (Ctrl-C) ends the run: every other process is
    stopped, then ``last`` (the recorder) once they have all exited. That is how a lockstep run
    ends (``ends_with``, the plant, exits 0 when done); a process that exits with another status
    first ended it early, and the run fails. When every process has exited, the step carries
    the error if the run failed or any exit status was not 0.
    """

    def __init__(self, processes: list[str], *, ends_with: str | None = None,
                 last: str | None = None) -> None:
        self.running = list(processes)
        self.ends_with, self.last = ends_with, last
        self.codes: dict[str, int] = {}
        self.stopping = False
        self.early = ''                 # the process that ended the run early
        self.stopped: set[str] = set()  # those already told to stop

    def exited(self, name: str, code: int, shutting_down: bool = False) -> Step:
        """``name`` exited with ``code``; ``shutting_down``: launch itself is stopping them."""
        if name in self.running:
            self.running.remove(name)
        self.codes[name] = code
        if not self.stopping and not shutting_down:
            self.stopping = True
            # a node stopped by a signal from outside launch exits 0 (a terminal's Ctrl-C
            # reaches the nodes before launch shuts down): that ends the run, it does not fail it
            if code != 0:
                self.early = name
        stop = []
        if self.stopping and not shutting_down:
            first = [n for n in self.running if n != self.last and n not in self.stopped]
            stop += first
            if self.last in self.running and self.last not in self.stopped and all(
                    n == self.last for n in self.running):
                stop.append(self.last)
            self.stopped.update(stop)
        if self.running:
            return Step(tuple(stop))
        return Step(tuple(stop), self._error())

    def _error(self) -> str:
        bad = {n: c for n, c in self.codes.items() if c != 0 and n != self.early}
        status = ', '.join(f'{n} {c}' for n, c in bad.items())
        if self.early:
            return (f'{self.early} exited early (exit status {self.codes[self.early]}), so the '
                    'rig was stopped' + (f'; exit status of the others: {status}' if bad else ''))
        return f'exit status: {status}' if bad else ''
