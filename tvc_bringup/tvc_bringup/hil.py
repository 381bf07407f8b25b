"""``tvc hil``: plant, controller, autopilot and recorder as separate processes, one scenario.

The bring-up writes one ROS parameter file per node from the scenario (tvc_core.scenarios),
starts the recorder first and the nodes after it, runs the scenario, stops every process
cleanly (SIGINT, then SIGTERM, then SIGKILL, the recorder last so it sees every message),
and prints the report of the bag it wrote -- the same report as ``tvc report``.

Run directory ``bags/<run>/`` (or ``--out``): the bag itself (``metadata.yaml``,
``<run>_0.mcap``) plus ``params/`` (the parameter files), ``logs/`` (each node's output),
``stats/`` (timing and counts each node wrote on exit) and ``figures/``.

The parts: the command line (:mod:`.hil_options`), the processes (:mod:`.processes`), the rig's
parameter files and drive (:mod:`.rig`), the arming client (:mod:`.arming`) and the report
(:mod:`.hil_report`); this module runs them in order.

``--namespace NS`` puts the rig's nodes in NS (``-r __ns:=``; in lockstep also ``-r
/clock:=NS/clock``, as rclpy's time source subscribes to the absolute /clock), arms
``NS/tvc_controller/arm`` and records only the rig's topics and /diagnostics. ``--foxglove``
adds ``tvc_view`` (tvc_bringup.view), the live Foxglove WebSocket server.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
from dataclasses import dataclass

import yaml

from tvc_core.errors import UserError
from tvc_core.params import apply_overrides_file, apply_plant_overrides_file
from tvc_core.interface import rig_topic_regex
from tvc_core.recorded_run import CUSTOM_KEY, hil_custom_data, plant_record
from tvc_core.scenarios import scenario
from tvc_core.timing import cpu_steal_ticks, next_cycle_ns, postponed_epoch_ns, StealRecord

from .arming import arm_controller, ScenarioStart
from .hil_options import add_hil_arguments, FREEZE_S, HilOptions
from .hil_report import read_json, report_run, RunRecord
from .processes import Bringup, NODES, PROCESSES, wait_for_file
from .rig import (CANOPEN_CONTROLLER_PHASE, DRIVE_NODES, node_parameters, PARAMETER_FILE_KEY,
                  rig_ros_args, start_drive)

__all__ = ['verb_hil', 'run_hil', 'RunConfig']


def verb_hil(subparsers) -> None:
    p = subparsers.add_parser(
        'hil', help='run plant, controller, autopilot and recorder as processes, then report',
        description='Start the plant, controller, autopilot and recorder as separate ROS 2 '
        'processes on one of the paper\'s scenarios, record every topic to bags/<run>/, stop '
        'them cleanly and print the report of the bag.')
    add_hil_arguments(p)
    p.set_defaults(func=run_hil)


@dataclass(frozen=True)
class RunConfig:
    """What a run starts: the options, the channels the controller and the autopilot are given,
    the true plant's (``--plant-params``), and scenario time 0 on the wall clock."""

    options: HilOptions
    channels: dict
    plants: dict
    epoch_ns: int

    @classmethod
    def of(cls, options: HilOptions) -> 'RunConfig':
        channels = scenario(options.scenario, options.sensors).channels
        if options.params:
            channels = apply_overrides_file(options.params, channels)
        # the plant node gets the true plant; the controller and the autopilot keep `channels`
        plants = apply_plant_overrides_file(options.plant_params, channels) \
            if options.plant_params else channels
        # scenario time 0 on a sample of the plant (which samples at phase 0 of its periods),
        # as in tvc sim
        epoch_ns = 0 if options.lockstep else next_cycle_ns(
            time.time_ns() + int(options.startup_s * 1e9), int(round(1e9 / options.rate_hz)))
        return cls(options, channels, plants, epoch_ns)

    def record(self) -> dict:
        """What the bag records of the run (its custom data)."""
        o = self.options
        custom = hil_custom_data(source='tvc hil', scenario=o.scenario, controller=o.controller,
                                 clock=o.clock, seed=o.seed, rate_hz=o.rate_hz, drive=o.drive,
                                 sensors=o.sensors, duration_s=o.duration_s,
                                 epoch_ns=self.epoch_ns, namespace=o.namespace,
                                 channels=self.channels, plants=self.plants)
        if o.plant_params:
            custom.update(plant_record(self.channels, self.plants,
                                       os.path.abspath(o.plant_params)))
        return custom


def run_hil(args) -> int:
    """Start the processes, run the scenario, stop them, report; the exit status.

    Bad options end at once with one line (UserError). Once processes run, a failure (a node
    that exits early, a recorder that cannot write, a controller that cannot be armed) stops
    the run safely, and the report of what was recorded is still printed, with the error in
    it; the exit status is then 1.
    """
    options = HilOptions.from_args(args)
    config = RunConfig.of(options)
    bringup = Bringup(options.run_dir, ros_args=rig_ros_args(options.namespace,
                                                             options.lockstep))
    return report_run(HilRun(config, bringup).execute(), options)


@contextlib.contextmanager
def _signals_noted():
    """SIGINT and SIGTERM noted (the run stops its children in order), not raised; yields the
    holder of the signal received."""
    stopping = {'signal': None}

    def on_signal(signum, frame):
        stopping['signal'] = signum
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopping
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _steal_ticks() -> int | None:
    try:
        with open('/proc/stat', encoding='ascii') as f:
            return cpu_steal_ticks(f.readline())
    except OSError:
        return None


# the nodes that keep scenario time 0 of a realtime run with the plant node, postponed together
# when the controller arms late (the first two also read it from their parameter files)
EPOCH_NODES = ('tvc_plant', 'tvc_autopilot', 'tvc_recorder')
# what a node gets to come up before scenario time 0 when tvc hil starts it
NODE_START_S = 1.5


def _set_epoch_in_parameter_file(path: str, epoch_ns: int) -> None:
    """The run directory's parameter file of a node says the scenario time 0 it ran with."""
    with open(path, encoding='utf-8') as f:
        params = yaml.safe_load(f)
    params[PARAMETER_FILE_KEY]['ros__parameters']['epoch_ns'] = epoch_ns
    with open(path + '.new', 'w', encoding='utf-8') as f:
        yaml.safe_dump(params, f, sort_keys=False)
    os.replace(path + '.new', path)


class HilRun:
    """The processes of one ``tvc hil`` run between start and stop."""

    def __init__(self, config: RunConfig, bringup: Bringup) -> None:
        self.config, self.o, self.b = config, config.options, bringup
        self.stats = {n: bringup.path('stats', f'{n}.json') for n in [*NODES, *PROCESSES]}
        self.drive_node = DRIVE_NODES[self.o.drive]
        self.epoch_ns = config.epoch_ns
        self.postponed_ns = 0             # how far scenario time 0 moved from the plan
        # lockstep: the recorder logs on the plant's /clock; the other nodes take the plant's
        # time from the messages themselves (no use_sim_time: no /clock callback per step)
        self.recorder_time = {'log_time': 'clock'} if self.o.lockstep else {}
        self.rt = {} if self.o.lockstep or self.o.rt_priority <= 0 else \
            {'TVC_RT_PRIORITY': str(self.o.rt_priority)}
        self.controller_params = None
        self.stopping = {'signal': None}
        self.notes: list[str] = []
        self.steal = StealRecord(1.0 / os.sysconf('SC_CLK_TCK'))   # the host's stalls

    def execute(self) -> RunRecord:
        """Start, run and stop the processes: what the report needs, the error in it (a
        UserError once processes ran is the run's error, not raised)."""
        status, error = 0, ''
        with _signals_noted() as self.stopping:
            try:
                self.start()
                status = self.lockstep() if self.o.lockstep else self.realtime()
            except UserError as exc:
                status, error = 1, str(exc)
            finally:
                codes = self.b.stop_all()
        bad = {n: c for n, c in codes.items() if c not in (0, None)}
        if bad:
            self.notes.append('exit status: ' + ', '.join(f'{n} {c}' for n, c in bad.items()))
        if self.stopping['signal'] is not None:
            self.notes.append(f'interrupted by signal {self.stopping["signal"]}; reporting what '
                              'was recorded')
            status = 130
        recorder_failure = read_json(self.stats['tvc_recorder']).get('failure')
        if recorder_failure and not error:
            status, error = 1, f'the recorder stopped: {recorder_failure}'
        return RunRecord(run_dir=self.b.run_dir, epoch_ns=self.epoch_ns, stats=self.stats,
                         drive_stats=self.stats[self.drive_node], steal=self.steal,
                         status=status, error=error, notes=self.notes)

    def start(self) -> None:
        o, b, run_dir = self.o, self.b, self.b.run_dir
        # a rig in a namespace records its own topics (and the shared /diagnostics)
        only = {'regex': rig_topic_regex(o.namespace)} if o.namespace else {}
        rec = b.start('tvc_recorder', {PARAMETER_FILE_KEY: {'ros__parameters': {
            'output': run_dir,
            'custom_data': json.dumps({CUSTOM_KEY: json.dumps(self.config.record())}),
            'stats_file': self.stats['tvc_recorder'], **only, **self.recorder_time}}})
        mcap = os.path.join(run_dir, f'{os.path.basename(run_dir)}_0.mcap')
        if not wait_for_file(mcap, 30.0, [rec]):
            raise UserError(f'the recorder did not start: {b.last_words("tvc_recorder")}')
        if o.foxglove_port:
            b.start('tvc_view', {PARAMETER_FILE_KEY: {'ros__parameters': {
                'port': o.foxglove_port, 'stats_file': b.path('stats', 'tvc_view.json'),
                **only}}})
        if o.drive == 'canopen':
            self._start_drive()  # first: its driver configures the drives by SDO before it runs
        if not o.lockstep and o.drive != 'canopen':
            # the recorder may have been slow to start: the autopilot and the plant read a
            # time 0 they can still come up before
            self._postpone(time.time_ns() + int(NODE_START_S * 1e9))
        # lockstep: armed by its first consistent sample, i.e. at step 0 as in tvc sim;
        # realtime: armed by this bring-up once the sensors are live (arm_controller)
        self.controller_params = node_parameters('tvc_controller', self.config.channels, {
            'clock_mode': o.clock, 'rate_hz': o.rate_hz, 'controller': o.controller,
            'auto_arm': o.lockstep, 'lockstep_reference_period_s': 1.0 / o.autopilot_rate_hz,
            'stats_file': self.stats['tvc_controller']})
        if o.drive == 'canopen':
            # the samples come a CAN round trip after the SYNC: compute later in the period
            self.controller_params[PARAMETER_FILE_KEY]['ros__parameters']['cycle_phase'] = \
                CANOPEN_CONTROLLER_PHASE
        b.start('tvc_controller', self.controller_params, self.rt)
        b.start('tvc_autopilot', node_parameters('tvc_autopilot', self.config.channels, {
            'clock_mode': o.clock, 'rate_hz': o.autopilot_rate_hz, 'epoch_ns': self.epoch_ns}))
        if o.drive != 'canopen':
            self._start_drive()

    def _start_drive(self) -> None:
        o = self.o
        plant_extra = {'clock_mode': o.clock}
        if o.lockstep:
            plant_extra.update(duration_s=o.duration_s, lockstep_min_subscribers=2)
        start_drive(self.b, o.drive, self.config.plants, rate_hz=o.rate_hz, seed=o.seed,
                    sensors=o.sensors, scenario_name=o.scenario, epoch_ns=self.epoch_ns,
                    stats=self.stats, env=self.rt, can_log=o.can_log, plant_extra=plant_extra)

    def _check_alive(self, down=()) -> None:
        for n in self.b.started():
            if n not in down and not self.b.alive(n):
                raise UserError(f'{n} exited early: {self.b.last_words(n)} (log: '
                                f'{self.b.path("logs", n + ".log")})')

    def lockstep(self) -> int:
        plant = self.b.procs['tvc_plant']
        limit = time.monotonic() + max(120.0, 30.0 * self.o.duration_s)
        while plant.poll() is None and self.stopping['signal'] is None:
            if time.monotonic() > limit:
                raise UserError('the lockstep run did not finish in time; stopped')
            self._check_alive(down=('tvc_plant',))
            time.sleep(0.05)
        if plant.poll() not in (None, 0):
            raise UserError(f'the plant failed: {self.b.last_words("tvc_plant")}')
        return 0

    def realtime(self) -> int:
        o = self.o
        self._arm()
        end_ns = self.epoch_ns + int((o.duration_s + 0.3) * 1e9)
        down = set()                      # nodes a --fault took down on purpose
        pending = list(o.faults)
        while time.time_ns() < end_ns and self.stopping['signal'] is None:
            self.steal.add(time.time_ns(), _steal_ticks())
            now_s = (time.time_ns() - self.epoch_ns) * 1e-9
            while pending and pending[0][0] <= now_s:
                _, kind = pending.pop(0)
                self._inject(kind, down)
                self.notes.append(f'fault injected: {kind} at t = {now_s:.3f} s')
            self._check_alive(down)
            time.sleep(0.01)
        return 0

    def _arm(self) -> None:
        """Arm the controller as soon as the sensors are live and a reference is in (the
        attempts start now: discovery alone takes a second or so). With the plant node, a
        controller not armed just before scenario time 0 has the scenario postponed on the
        plant, the autopilot and the recorder until it is, so the scenario never begins
        unarmed; the simulated CiA 402 drives take their time 0 at start, and a late arming
        there is a warning."""
        o, b = self.o, self.b
        start = None
        if o.drive != 'canopen':
            # a node not started yet reads its file (the recorder's record is in the bag)
            start = ScenarioStart(self.epoch_ns, self._epoch_grid_ns(), EPOCH_NODES,
                                  lambda epoch_ns: [_set_epoch_in_parameter_file(
                                      b.path('params', f'{name}.yaml'), epoch_ns)
                                      for name in EPOCH_NODES[:2]])
        armed = {}

        def alive():
            return self.stopping['signal'] is None and all(b.alive(n) for n in b.started())

        def arm():
            armed['why'] = arm_controller(max(10.0, o.startup_s + 5.0), alive, o.namespace,
                                          start)
        arming = threading.Thread(target=arm, daemon=True)
        arming.start()
        if start is None:
            arming.join(max(0.0, (self.epoch_ns - time.time_ns()) * 1e-9))
            if arming.is_alive():
                arming.join(10.0)
                self.notes.append('the controller was armed only after scenario time 0; '
                                  'raise --startup')
        while arming.is_alive():
            arming.join(0.1)
        if start is not None:
            self.postponed_ns += start.postponed_ns
            self.epoch_ns = start.epoch_ns
        if self.postponed_ns:
            self.notes.append(f'scenario time 0 postponed by {self.postponed_ns * 1e-9:.3f} s: '
                              f'the rig was not up and armed by the time planned (--startup '
                              f'{o.startup_s:g} s)')
        why = armed.get('why', f'no answer from {o.namespace}/tvc_controller/arm')
        if self.stopping['signal'] is not None:
            return
        if why:
            raise UserError(f'the controller could not be armed: {why}')

    def _epoch_grid_ns(self) -> int:
        """Scenario time 0 moves by whole periods of the plant and of the autopilot."""
        return math.lcm(int(round(1e9 / self.o.rate_hz)),
                        int(round(1e9 / self.o.autopilot_rate_hz)))

    def _postpone(self, earliest_ns: int) -> None:
        new = postponed_epoch_ns(self.epoch_ns, earliest_ns, self._epoch_grid_ns())
        self.postponed_ns += new - self.epoch_ns
        self.epoch_ns = new

    def _inject(self, kind: str, down: set) -> None:
        verb, _, node = kind.partition('-')
        name = self.drive_node if node == 'plant' else f'tvc_{node}'
        if verb == 'kill':
            self.b.kill(name)
            down.add(name)
        elif verb == 'stop':
            self.b.stop(name)
            down.add(name)
        elif verb == 'freeze':        # the process stalls as a whole, then goes on
            self.b.freeze(name, FREEZE_S)
        else:                     # restart (only the controller), then arm it
            self.b.start(name, self.controller_params, self.rt)
            down.discard(name)
            threading.Thread(target=arm_controller, args=(30.0,),
                             kwargs={'namespace': self.o.namespace}, daemon=True).start()
