"""``tvc hil``: plant, controller, autopilot and recorder as separate processes, one scenario.

The bring-up writes one ROS parameter file per node from the scenario (tvc_core.scenarios),
starts the recorder first and the nodes after it, runs the scenario, stops every process
cleanly (SIGINT, then SIGTERM, then SIGKILL, the recorder last so it sees every message),
and prints the report of the bag it wrote -- the same report as ``tvc report``.

Run directory ``bags/<run>/`` (or ``--out``): the bag itself (``metadata.yaml``,
``<run>_0.mcap``) plus ``params/`` (the parameter files), ``logs/`` (each node's output),
``stats/`` (timing and counts each node wrote on exit) and ``figures/``.

Children start in their own session (a terminal's Ctrl-C reaches only ``tvc hil``, which stops
them in order) and with a parent-death signal, so none outlives a killed ``tvc hil``.

``--namespace NS`` puts the rig's nodes in NS (``-r __ns:=``; in lockstep also ``-r
/clock:=NS/clock``, as rclpy's time source subscribes to the absolute /clock), arms
``NS/tvc_controller/arm`` and records only the rig's topics and /diagnostics. ``--foxglove``
adds ``tvc_view`` (tvc_bringup.view), the live Foxglove WebSocket server.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import yaml

from tvc_core.bag import BagError
from tvc_core.controllers import HIL_CONTROLLER_KINDS
from tvc_core.errors import UserError
from tvc_core.interface import rig_topic_regex
from tvc_core.options import add_run_options, check_workload, number
from tvc_core.params import ChannelConfig, CHANNEL_NAMES, PLANT_SECTIONS, to_mapping
from tvc_core.recorded_run import CUSTOM_KEY, hil_custom_data, plant_record, run_name
from tvc_core.scenarios import scenario
from tvc_core.timing import cpu_steal_ticks, next_cycle_ns, StealRecord

__all__ = ['Bringup', 'NODES', 'PROCESSES', 'DRIVE_NODES', 'node_parameters', 'start_drive',
           'verb_hil', 'PARAMETER_FILE_KEY', 'rig_ros_args']

# node name -> python module
NODES = {
    'tvc_recorder': 'tvc_bringup.recorder',
    'tvc_plant': 'tvc_plant_node.plant_node',
    'tvc_controller': 'tvc_controller_node.controller_node',
    'tvc_autopilot': 'tvc_autopilot_node.autopilot_node',
    'tvc_canopen_driver': 'tvc_canopen_driver.driver_node',
}
# started only when asked for (tvc hil --foxglove), and not watched for an early exit
OPTIONAL_NODES = {'tvc_view': 'tvc_bringup.view'}
# processes that are not ROS nodes (--drive canopen): name -> python module
PROCESSES = {
    'tvc_can_bus': 'tvc_canopen_driver.bus',
    'tvc_sim_drive': 'tvc_canopen_driver.sim_drive',
}
# what stands for the drive behind the contract, per --drive
DRIVE_NODES = {'plant': 'tvc_plant', 'canopen': 'tvc_canopen_driver'}
STOP_ORDER = ('tvc_view', 'tvc_autopilot', 'tvc_controller', 'tvc_plant', 'tvc_canopen_driver',
              'tvc_sim_drive', 'tvc_can_bus', 'tvc_recorder')
REALTIME_LONG_S = 60.0     # realtime runs longer than this need --long
# A parameter file's node key: ``/**`` applies it to the node it is given to whatever its name
# and namespace (a file keyed ``tvc_plant`` is silently ignored under ``__ns:=/left``).
PARAMETER_FILE_KEY = '/**'
# the loop rate of --drive canopen unless --rate says otherwise: what a SYNC round trip through
# Python CAN holds here (README, "Swap in a real drive")
CANOPEN_RATE_HZ = 500.0
CANOPEN_CONTROLLER_PHASE = 0.65    # of the period: after the TPDOs, before the next SYNC
STARTUP_S = {'plant': 3.0, 'canopen': 6.0}      # default --startup per --drive


def node_parameters(node: str, channels: dict[str, ChannelConfig], extra: dict) -> dict:
    """The ROS parameter file content of ``node`` for these channel configurations."""
    from tvc_ros.params import excluded_fields, NODE_SECTIONS
    params = dict(extra)
    sections = NODE_SECTIONS.get(node, ((), ()))[0]
    excluded = excluded_fields(node)
    for ch in CHANNEL_NAMES:
        tree = to_mapping(channels[ch])
        if sections:
            params[ch] = {sec: {k: v for k, v in tree[sec].items()
                                if f'{sec}.{k}' not in excluded} for sec in sections}
    return {PARAMETER_FILE_KEY: {'ros__parameters': params}}


def rig_ros_args(namespace: str, lockstep: bool) -> list[str]:
    """The remapping arguments that put a node in the rig of ``namespace`` ('' = none): the
    node's namespace, and in lockstep the rig's own clock (rclpy's time source subscribes to the
    absolute /clock, so two lockstep rigs would otherwise share one)."""
    if not namespace:
        return []
    args = ['-r', f'__ns:={namespace}']
    if lockstep:
        args += ['-r', f'/clock:={namespace}/clock']
    return args


def _parent_death_signal() -> None:     # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


class Bringup:
    """The processes of one HIL run."""

    def __init__(self, run_dir: str, env: dict | None = None,
                 ros_args: list[str] | None = None) -> None:
        self.run_dir = run_dir
        self.ros_args = list(ros_args or [])
        from tvc_ros.runner import ros_environment
        self.env = ros_environment(dict(os.environ if env is None else env))
        self.env['PYTHONUNBUFFERED'] = '1'
        self.procs: dict[str, subprocess.Popen] = {}
        self.pids: dict[str, list[int]] = {}
        self.logs = {}
        for sub in ('params', 'logs', 'stats'):
            os.makedirs(os.path.join(run_dir, sub), exist_ok=True)

    def path(self, *parts: str) -> str:
        return os.path.join(self.run_dir, *parts)

    def start(self, node: str, params: dict, env: dict | None = None) -> subprocess.Popen:
        """Start ROS node ``node`` with the parameter file of ``params``."""
        module = {**NODES, **OPTIONAL_NODES}[node]
        pfile = self.path('params', f'{node}.yaml')
        with open(pfile, 'w', encoding='utf-8') as f:
            yaml.safe_dump(params, f, sort_keys=False)
        return self.start_process(node, ['-m', module, '--ros-args', '--params-file', pfile,
                                         *self.ros_args], env)

    def start_process(self, node: str, argv: list[str], env: dict | None = None
                      ) -> subprocess.Popen:
        """Start ``python argv`` as the process ``node`` of the run."""
        name = f'{node}.log'
        n = 1
        while os.path.exists(self.path('logs', name)):      # a restarted node: a new log
            n += 1
            name = f'{node}.{n}.log'
        log = open(self.path('logs', name), 'w', encoding='utf-8')
        self.logs[node] = log
        proc = subprocess.Popen([sys.executable, *argv], stdout=log, stderr=subprocess.STDOUT,
                                env={**self.env, **(env or {})},
                                start_new_session=True, preexec_fn=_parent_death_signal)
        self.procs[node] = proc
        self.pids.setdefault(node, []).append(proc.pid)
        tmp = self.path('pids.json.tmp')
        with open(tmp, 'w', encoding='utf-8') as f:
            json.dump(self.pids, f)
        os.replace(tmp, self.path('pids.json'))     # readers never see a half-written file
        return proc

    def kill(self, node: str) -> None:
        """SIGKILL, as a crash would: no clean-up in the node."""
        p = self.procs.get(node)
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()

    def freeze(self, node: str, seconds: float) -> None:
        """SIGSTOP now and SIGCONT ``seconds`` later, as a process that stalls would."""
        p = self.procs.get(node)
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGSTOP)
        threading.Timer(seconds, lambda: p.poll() is None and p.send_signal(signal.SIGCONT)
                        ).start()

    def alive(self, node: str) -> bool:
        p = self.procs.get(node)
        return p is not None and p.poll() is None

    def stop(self, node: str, grace_s: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; the exit status (negative: the signal)."""
        p = self.procs.get(node)
        if p is None:
            return None
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            if p.poll() is not None:
                break
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        code = p.poll()
        log = self.logs.pop(node, None)
        if log is not None:
            log.close()
        return code

    def stop_all(self) -> dict:
        return {n: self.stop(n) for n in STOP_ORDER if n in self.procs}

    def started(self) -> list[str]:
        """The processes of the run, in start order."""
        return list(self.procs)

    def last_words(self, node: str) -> str:
        """The last line a node logged, for a one-line error."""
        tail = self.log_tail(node, 1)
        return tail or 'no output'

    def log_tail(self, node: str, lines: int = 5) -> str:
        try:
            with open(self.path('logs', f'{node}.log'), encoding='utf-8') as f:
                return ''.join(f.readlines()[-lines:]).strip()
        except OSError:
            return ''


def arm_controller(deadline_s: float, alive=lambda: True, namespace: str = '') -> str:
    """Call <namespace>/tvc_controller/arm until it succeeds (the sensors must be live) or time
    runs out; '' on success, else the last refusal. Runs its own rclpy context."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import SetBool
    from tvc_ros.runner import ros_environment
    ros_environment()
    ctx = rclpy.Context()
    # tvc hil keeps its own SIGINT/SIGTERM handlers (it stops the children in order)
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('_tvc_hil_arm', context=ctx, enable_rosout=False,
                             start_parameter_services=False)
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    service = f'{namespace}/tvc_controller/arm'
    reason = f'the controller offers no {service} service'
    try:
        client = node.create_client(SetBool, service)
        end = time.monotonic() + deadline_s
        while time.monotonic() < end and alive():
            if not client.wait_for_service(timeout_sec=0.2):
                continue
            future = client.call_async(SetBool.Request(data=True))
            executor.spin_until_future_complete(future, timeout_sec=2.0)
            result = future.result()
            if result is not None and result.success:
                return ''
            reason = result.message if result is not None else 'no answer'
            time.sleep(0.2)
        return reason
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def start_drive(b: Bringup, drive: str, plants: dict[str, ChannelConfig], *, rate_hz: float,
                seed: int, sensors: str, scenario_name: str, epoch_ns: int, stats: dict,
                env: dict | None = None, can_log: bool = True,
                plant_extra: dict | None = None) -> None:
    """Start what answers on the drive side of the contract: the plant node (``drive``
    'plant'), or the loopback CAN bus, a simulated CiA 402 drive per channel and the driver
    node ('canopen'); ``plants`` are the true plant's parameters."""
    if drive == 'plant':
        b.start('tvc_plant', node_parameters('tvc_plant', plants, {
            'rate_hz': rate_hz, 'seed': seed, 'stats_file': stats['tvc_plant'],
            'epoch_ns': epoch_ns, **(plant_extra or {})}), env)
        return
    from tvc_canopen_driver.bus import bus_channel, free_port, LOOPBACK
    port = free_port()
    log = ['--log', b.path('can.log')] if can_log else []
    bus = b.start_process('tvc_can_bus', ['-m', PROCESSES['tvc_can_bus'], '--port', str(port),
                                          *log], env)
    if not wait_for_port(LOOPBACK, port, 15.0, [bus]):
        raise UserError(f'the CAN bus server did not start: {b.last_words("tvc_can_bus")}')
    channel = bus_channel(port)
    pfile = b.path('params', 'tvc_sim_drive.yaml')
    with open(pfile, 'w', encoding='utf-8') as f:
        yaml.safe_dump({ch: {sec: to_mapping(plants[ch])[sec] for sec in PLANT_SECTIONS}
                        for ch in CHANNEL_NAMES}, f, sort_keys=False)
    b.start_process('tvc_sim_drive', [
        '-m', PROCESSES['tvc_sim_drive'], '--interface', 'socketcand', '--channel', channel,
        '--node-ids', '1', '2', '--rate', str(rate_hz), '--scenario', scenario_name,
        '--sensors', sensors, '--params', pfile, '--seed', str(seed), '--epoch-ns',
        str(epoch_ns), '--stats', stats['tvc_sim_drive']], env)
    b.start('tvc_canopen_driver', {PARAMETER_FILE_KEY: {'ros__parameters': {
        'rate_hz': rate_hz, 'can_interface': 'socketcand', 'can_channel': channel,
        'node_ids': [1, 2], 'stats_file': stats['tvc_canopen_driver'],
        'canopen': canopen_parameters(plants)}}}, env)


def canopen_parameters(channels: dict[str, ChannelConfig]) -> dict:
    """The driver's ``canopen.*`` parameters that match the simulated drives of these channels
    (one set for both axes: UserError if the channels' drives differ)."""
    def of(cfg: ChannelConfig) -> dict:
        s, a = cfg.sensors, cfg.actuator
        return {'rated_torque_nm': a.torque_limit_nm,
                'encoder_increments_per_rev': s.encoder_lines * s.encoder_decoding,
                'transducer_full_scale_rad': s.transducer_range_rad}
    values = [of(channels[ch]) for ch in CHANNEL_NAMES]
    if any(v != values[0] for v in values[1:]):
        raise UserError('--drive canopen: the channels\' torque limits, encoders and '
                        'transducers must be alike (one canopen.* parameter set for both)')
    return values[0]


def wait_for_port(host: str, port: int, timeout_s: float, procs: list[subprocess.Popen]
                  ) -> bool:
    """Wait until a server accepts connections on ``host``:``port``."""
    import socket
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            if any(p.poll() is not None for p in procs):
                return False
            time.sleep(0.05)
    return False


def wait_for_file(path: str, timeout_s: float, procs: list[subprocess.Popen]) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if os.path.exists(path):
            return True
        if any(p.poll() is not None for p in procs):
            return False
        time.sleep(0.05)
    return False


def verb_hil(subparsers) -> None:
    p = subparsers.add_parser(
        'hil', help='run plant, controller, autopilot and recorder as processes, then report',
        description='Start the plant, controller, autopilot and recorder as separate ROS 2 '
        'processes on one of the paper\'s scenarios, record every topic to bags/<run>/, stop '
        'them cleanly and print the report of the bag.')
    add_run_options(p, HIL_CONTROLLER_KINDS, 'smc: the sliding-mode controller (default); '
                    'smc-sign: with a sign() switching term; pid: the PID baseline')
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
    p.set_defaults(func=run_hil)


def ros_namespace(text: str) -> str:
    """An argparse type: a ROS namespace ('left', '/lab/left'), returned as '/left'."""
    import argparse
    import re
    name = text.strip('/')
    if name and not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*', name):
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace (letters, digits and '
                                         '_ in /-separated tokens that start with a letter)')
    return '/' + name if name else ''


FAULTS = ('kill-controller', 'restart-controller', 'kill-recorder', 'kill-plant',
          'stop-autopilot', 'freeze-controller', 'freeze-plant')
FREEZE_S = 0.3         # how long a freeze-* fault holds the process stopped (SIGSTOP)


def parse_faults(specs: list[str]) -> list[tuple[float, str]]:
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


def run_hil(args) -> int:
    """Start the processes, run the scenario, stop them, report; the exit status.

    Bad options end at once with one line (UserError). Once processes run, a failure (a node
    that exits early, a recorder that cannot write, a controller that cannot be armed) stops
    the run safely, and the report of what was recorded is still printed, with the error in
    it; the exit status is then 1.
    """
    from tvc_core.params import apply_overrides_file, apply_plant_overrides_file
    from tvc_core.report import print_report, run_report
    faults = parse_faults(args.fault)
    lockstep = args.clock == 'lockstep'
    if faults and lockstep:
        raise UserError('--fault needs --clock realtime (lockstep time is the plant\'s)')
    if args.drive == 'canopen' and lockstep:
        raise UserError('--drive canopen needs --clock realtime (a CAN bus has no lockstep)')
    if args.rate is None:
        args.rate = CANOPEN_RATE_HZ if args.drive == 'canopen' else 1000.0
    if args.startup is None:
        args.startup = STARTUP_S[args.drive]
    sc = scenario(args.scenario, args.sensors)
    channels = sc.channels
    if args.params:
        channels = apply_overrides_file(args.params, channels)
    # the plant node gets the true plant; the controller and the autopilot keep `channels`
    plants = apply_plant_overrides_file(args.plant_params, channels) if args.plant_params \
        else channels
    duration = sc.duration_s if args.duration is None else args.duration
    if lockstep:
        check_workload(duration * args.rate, args.long, f'--duration {duration:g} at --rate '
                       f'{args.rate:g}')
    elif duration > REALTIME_LONG_S and not args.long:
        raise UserError(f'--duration {duration:g}: a realtime run of more than '
                        f'{REALTIME_LONG_S:g} s of wall time; add --long if you mean it')
    run_dir = os.path.abspath(args.out or os.path.join(
        'bags', run_name(args.scenario, args.clock, args.controller, args.namespace)))
    if os.path.exists(os.path.join(run_dir, 'metadata.yaml')):
        raise UserError(f'{run_dir} already holds a bag; choose another --out')
    b = Bringup(run_dir, ros_args=rig_ros_args(args.namespace, lockstep))
    stats = {n: b.path('stats', f'{n}.json') for n in list(NODES) + list(PROCESSES)}
    # scenario time 0 on a sample of the plant (which samples at phase 0 of its periods), as
    # in tvc sim
    epoch_ns = 0 if lockstep else next_cycle_ns(time.time_ns() + int(args.startup * 1e9),
                                                int(round(1e9 / args.rate)))
    custom = hil_custom_data(source='tvc hil', scenario=args.scenario,
                             controller=args.controller, clock=args.clock, seed=args.seed,
                             rate_hz=args.rate, drive=args.drive, sensors=args.sensors,
                             duration_s=duration, epoch_ns=epoch_ns, namespace=args.namespace,
                             channels=channels, plants=plants)
    if args.plant_params:
        custom.update(plant_record(channels, plants, os.path.abspath(args.plant_params)))
    stopping = {'signal': None}

    def on_signal(signum, frame):
        stopping['signal'] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    status, error, notes = 0, '', []
    run = _Run(args, b, channels, plants, stats, custom, duration, epoch_ns, faults, stopping,
               notes)
    try:
        run.start()
        status = run.lockstep() if lockstep else run.realtime()
    except UserError as exc:
        status, error = 1, str(exc)
    finally:
        codes = b.stop_all()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad:
        notes.append('exit status: ' + ', '.join(f'{n} {c}' for n, c in bad.items()))
    if stopping['signal'] is not None:
        notes.append(f'interrupted by signal {stopping["signal"]}; reporting what was recorded')
        status = 130
    recorder_failure = _read_json(stats['tvc_recorder']).get('failure')
    drive_stats = stats[DRIVE_NODES[args.drive]]
    if recorder_failure and not error:
        status, error = 1, f'the recorder stopped: {recorder_failure}'
    try:
        obj = run_report(run_dir, args.namespace)
        chans = obj.pop('_channels')
    except BagError as exc:
        obj, chans = {'source': 'tvc report', 'bag': run_dir, 'channels': {}, 'spec': {},
                      'spec_met': False, 'warnings': [f'no report: {exc}']}, None
    obj['timing'] = timing_summary(stats, args.rate)
    if not lockstep:
        obj['timing']['scenario'] = window_timing(
            run_dir, epoch_ns, duration, args.rate, args.namespace,
            _read_json(drive_stats).get('commanders'))
        steal = run.steal.report(epoch_ns, epoch_ns + int(duration * 1e9), epoch_ns)
        if steal is not None:
            obj['timing']['vm_steal'] = steal
            if steal['cpu_ms'] > 0.0:
                notes.append(
                    f'the host took {steal["cpu_ms"]:g} ms of CPU from this VM during the '
                    'scenario (steal, /proc/stat), at t = ' + ', '.join(
                        f'{t:g}' for t, _ in steal['bursts'][:8])
                    + (' ...' if len(steal['bursts']) > 8 else '')
                    + ' s: every process stood still then, whatever its priority')
    obj['warnings'] = obj.get('warnings', []) + notes + intrusion_warnings(
        drive_stats, stats['tvc_controller'])
    obj['run_dir'] = run_dir
    if error:
        obj['error'] = error
        obj['spec_met'] = False
    try:
        if chans:
            from tvc_core.plots import save_figures
            save_figures(chans, os.path.join(run_dir, 'figures'),
                         f'{args.scenario}, {args.clock}:')
    except OSError as exc:
        obj['warnings'].append(f'figures not drawn: {exc.strerror or exc}')
    try:
        with open(os.path.join(run_dir, 'metrics.json'), 'w', encoding='utf-8') as f:
            json.dump(obj, f, indent=2)
    except OSError as exc:
        obj['warnings'].append(f'metrics.json not written: {exc.strerror or exc}')
    if args.json:
        print(json.dumps(obj))
    else:
        print_report(obj)
        print(f'run directory {run_dir}')
    if error:
        print(f'tvc hil: error: {error}', file=sys.stderr)
    return status


class _Run:
    """The processes of one ``tvc hil`` run between start and stop."""

    def __init__(self, args, bringup: Bringup, channels, plants, stats, custom, duration,
                 epoch_ns, faults, stopping, notes) -> None:
        self.args, self.b, self.channels, self.stats = args, bringup, channels, stats
        self.plants = plants
        self.custom, self.duration, self.epoch_ns = custom, duration, epoch_ns
        self.faults, self.stopping, self.notes = faults, stopping, notes
        self.is_lockstep = args.clock == 'lockstep'
        self.drive_node = DRIVE_NODES[args.drive]
        # lockstep: the recorder logs on the plant's /clock; the other nodes take the plant's
        # time from the messages themselves (no use_sim_time: no /clock callback per step)
        self.recorder_time = {'log_time': 'clock'} if self.is_lockstep else {}
        self.rt = {} if self.is_lockstep or args.rt_priority <= 0 else \
            {'TVC_RT_PRIORITY': str(args.rt_priority)}
        self.controller_params = None
        self.steal = StealRecord(1.0 / os.sysconf('SC_CLK_TCK'))   # the host's stalls

    def start(self) -> None:
        args, b, run_dir = self.args, self.b, self.b.run_dir
        # a rig in a namespace records its own topics (and the shared /diagnostics)
        only = {'regex': rig_topic_regex(args.namespace)} if args.namespace else {}
        rec = b.start('tvc_recorder', {PARAMETER_FILE_KEY: {'ros__parameters': {
            'output': run_dir, 'custom_data': json.dumps({CUSTOM_KEY: json.dumps(self.custom)}),
            'stats_file': self.stats['tvc_recorder'], **only, **self.recorder_time}}})
        mcap = os.path.join(run_dir, f'{os.path.basename(run_dir)}_0.mcap')
        if not wait_for_file(mcap, 30.0, [rec]):
            raise UserError(f'the recorder did not start: {b.last_words("tvc_recorder")}')
        if args.foxglove:
            b.start('tvc_view', {PARAMETER_FILE_KEY: {'ros__parameters': {
                'port': args.foxglove, 'stats_file': b.path('stats', 'tvc_view.json'),
                **only}}})
        plant_extra = {'clock_mode': args.clock}
        if self.is_lockstep:
            plant_extra.update(duration_s=self.duration, lockstep_min_subscribers=2)

        def drive():
            start_drive(b, args.drive, self.plants, rate_hz=args.rate, seed=args.seed,
                        sensors=args.sensors, scenario_name=args.scenario,
                        epoch_ns=self.epoch_ns, stats=self.stats, env=self.rt,
                        can_log=args.can_log, plant_extra=plant_extra)
        if args.drive == 'canopen':
            drive()           # first: its driver configures the drives by SDO before it runs
        common = {'clock_mode': args.clock, 'rate_hz': args.rate}
        # lockstep: armed by its first consistent sample, i.e. at step 0 as in tvc sim;
        # realtime: armed by this bring-up once the sensors are live (arm_controller)
        self.controller_params = node_parameters('tvc_controller', self.channels, {
            **common, 'controller': args.controller, 'auto_arm': self.is_lockstep,
            'lockstep_reference_period_s': 1.0 / args.autopilot_rate,
            'stats_file': self.stats['tvc_controller']})
        if args.drive == 'canopen':
            # the samples come a CAN round trip after the SYNC: compute later in the period
            self.controller_params[PARAMETER_FILE_KEY]['ros__parameters']['cycle_phase'] = \
                CANOPEN_CONTROLLER_PHASE
        b.start('tvc_controller', self.controller_params, self.rt)
        b.start('tvc_autopilot', node_parameters('tvc_autopilot', self.channels, {
            'clock_mode': args.clock, 'rate_hz': args.autopilot_rate,
            'epoch_ns': self.epoch_ns}))
        if args.drive != 'canopen':
            drive()

    def _check_alive(self, down=()) -> None:
        for n in self.b.started():
            if n not in down and not self.b.alive(n):
                raise UserError(f'{n} exited early: {self.b.last_words(n)} (log: '
                                f'{self.b.path("logs", n + ".log")})')

    def lockstep(self) -> int:
        plant = self.b.procs['tvc_plant']
        limit = time.monotonic() + max(120.0, 30.0 * self.duration)
        while plant.poll() is None and self.stopping['signal'] is None:
            if time.monotonic() > limit:
                raise UserError('the lockstep run did not finish in time; stopped')
            self._check_alive(down=('tvc_plant',))
            time.sleep(0.05)
        if plant.poll() not in (None, 0):
            raise UserError(f'the plant failed: {self.b.last_words("tvc_plant")}')
        return 0

    def realtime(self) -> int:
        args, b = self.args, self.b
        # arm as soon as the sensors are live and a reference is in, and before scenario
        # time 0 (the attempts start now: discovery alone takes a second or so)
        armed = {}

        def arm():
            armed['why'] = arm_controller(max(10.0, args.startup + 5.0),
                                          lambda: all(b.alive(n) for n in b.started()),
                                          args.namespace)
        arming = threading.Thread(target=arm, daemon=True)
        arming.start()
        arming.join(max(0.0, (self.epoch_ns - time.time_ns()) * 1e-9))
        if arming.is_alive():
            arming.join(10.0)
            self.notes.append('the controller was armed only after scenario time 0; raise '
                              '--startup')
        why = armed.get('why', f'no answer from {args.namespace}/tvc_controller/arm')
        if why:
            raise UserError(f'the controller could not be armed: {why}')
        end_ns = self.epoch_ns + int((self.duration + 0.3) * 1e9)
        down = set()                      # nodes a --fault took down on purpose
        pending = list(self.faults)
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
                             kwargs={'namespace': self.args.namespace}, daemon=True).start()


def _read_json(path: str) -> dict:
    try:
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def intrusion_warnings(drive_stats: str, controller_stats: str) -> list[str]:
    """One warning per refused sender the drive or the controller counted (from their
    statistics files)."""
    out = []
    plant = _read_json(drive_stats)
    for token, n in (plant.get('refused_senders') or {}).items():
        out.append(f'the drive refused {n} torque commands from '
                   f'{token or "a sender with no identity"}')
    ctrl = _read_json(controller_stats)
    for what, info in (ctrl.get('senders') or {}).items():
        for token, n in (info.get('refused_senders') or {}).items():
            out.append(f'the controller refused {n} {what} messages from '
                       f'{token or "a sender with no identity"}')
    for who, data in (('drive', plant), ('controller', ctrl)):
        for kind, n in _refusals(data).items():
            if kind != 'sender':
                out.append(f'the {who} refused {n} messages: {kind}')
    if plant.get('stalls'):
        out.append(f'the drive stalled {plant["stalls"]} times (torque off, resynchronised)')
    return out


def _refusals(data: dict) -> dict:
    """Refusals by kind over all of a node's inputs."""
    by_reason = data.get('refused_by_reason') or {}
    if by_reason and all(isinstance(v, dict) for v in by_reason.values()):
        total = {}
        for part in by_reason.values():
            for k, n in part.items():
                total[k] = total.get(k, 0) + n
        return total
    return dict(by_reason)


def _steal_ticks() -> int | None:
    try:
        with open('/proc/stat', encoding='ascii') as f:
            return cpu_steal_ticks(f.readline())
    except OSError:
        return None


def window_timing(run_dir: str, epoch_ns: int, duration: float, rate_hz: float,
                  namespace: str = '', commanders: list[str] | None = None) -> dict:
    """Timing over the scenario window [0, duration] from the bag itself: how many commands
    the controller sent (one per tick: new or held) and the longest gap between them, by their
    send times (the DDS source timestamps the recorder keeps as publish times). Only the
    commands of ``commanders`` (the session tokens the drive obeyed) count: anyone else's on
    the topic were not the controller's."""
    import numpy as np
    from tvc_core.bag import BagError, BagReader
    from tvc_core.cdr import CdrError, peek_header

    def sender(data: bytes) -> str:
        try:
            return peek_header(data)[1]
        except CdrError:
            return ''
    try:
        reader = BagReader(run_dir)
        t = np.array([m.publish_time_ns
                      for m in reader.messages(f'{namespace}/tvc/motor/torque_command')
                      if commanders is None or sender(m.data) in commanders])
    except BagError as exc:
        return {'error': str(exc)}
    end = epoch_ns + int(duration * 1e9)
    t = np.sort(t[(t >= epoch_ns) & (t <= end)])
    if len(t) < 2:
        return {'commands': int(len(t))}
    gaps = np.diff(t) * 1e-6
    return {'commands': int(len(t)), 'rate_hz': _r(len(t) / duration),
            'rate_error_pct': _r(100.0 * (len(t) / duration - rate_hz) / rate_hz, 3),
            'longest_gap_ms': _r(float(gaps.max()), 2),
            'gaps_over_5_ms': int(np.sum(gaps > 5.0))}


def _r(v, digits=4):
    return None if v is None else round(float(v), digits)


def _since(data: dict, cpu_at_start_s) -> float | None:
    """CPU seconds a node spent from its loop's start (first tick, first message) to exit."""
    total = data.get('cpu_s')
    return None if total is None or cpu_at_start_s is None else _r(total - cpu_at_start_s)


def timing_summary(stats: dict, rate_hz: float) -> dict:
    """What the nodes wrote about their timing, condensed for the report."""
    out = {}
    for node, path in stats.items():
        data = _read_json(path)
        if not data:
            continue
        key = node.replace('tvc_', '')
        if node == 'tvc_recorder':
            out[key] = {'messages': sum(data['messages'].values()),
                        'drops': sum(data['drops'].values()), 'cpu_s': _r(data.get('cpu_s')),
                        'cpu_after_start_s': _since(data, data.get('cpu_at_first_message_s')),
                        'per_topic': data['messages']}
            continue
        if 'timing' not in data:
            continue                      # the simulated drive and the bus keep no loop timing
        tm = data['timing']
        entry = {'steps': data.get('steps'), 'mean_rate_hz': _r(tm.get('mean_rate_hz')),
                 'deadline_misses': tm.get('deadline_misses'), 'cpu_s': _r(data.get('cpu_s')),
                 'cpu_after_start_s': _since(data, tm.get('cpu_at_first_tick_s'))}
        for name, src in (('period', 'period_us'), ('jitter', 'abs_jitter_us'),
                          ('work', 'work_us'), ('latency', 'latency_us')):
            s = tm.get(src) or {}
            for q in ('p50', 'p99', 'max', 'mean'):
                entry[f'{name}_{q}_us'] = _r(s.get(q), 1)
        if data.get('command_delay_samples'):
            entry['command_delay_samples'] = data['command_delay_samples']
        if node == 'tvc_controller' and tm.get('mean_rate_hz'):
            entry['rate_error_pct'] = _r(100.0 * (tm['mean_rate_hz'] - rate_hz) / rate_hz, 3)
        out[key] = entry
    return out
