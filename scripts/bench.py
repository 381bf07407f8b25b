#!/usr/bin/env python3
"""Benchmarks of tvc-hil: prints figures, asserts nothing (the tests assert behaviour).

    .venv/bin/python scripts/bench.py            # offline figures and the ROS suite's
    .venv/bin/python scripts/bench.py --offline  # only tvc_core: simulation and controller

Offline: wall time of a 20 s two-channel ``robust`` run (target < 0.5 s, 40x real time), with
the channels in one process and in one process each (as ``tvc sim`` runs them), the whole
``tvc sim --scenario robust --json`` process beside it (target < 0.5 s: start-up, imports,
metrics included), and the controller's compute time per channel-step (target < 15 us): the
law alone, and with its reference guard and sensor supervision as the node runs it; the same run
on the realistic plant (config/plant-realistic.yaml) and the cost of a plant step of each. ROS
(real processes, this machine): a 20 s ``realtime`` run -- controller period jitter p50/p99/max,
sensor-to-command latency, deadline misses, recorder drops, CPU per node -- and 20 s
``lockstep`` runs (target: 3x real time, all topics recorded): speed, the time of a step split
into the plant's work, the controller's and the plant's wait, CPU per process over the run.
CANopen (``--canopen``): the SYNC round trip through the loopback bus server and the simulated
drives at 500 and 1000 Hz, and a 20 s ``tvc hil --drive canopen`` run.
Bags (offline): reading the JointState topics of a 20 s ``tvc sim --out`` bag for ``tvc report``,
with tvc_core.cdr's reader and with mcap_ros2's DecoderFactory in its place.
Campaigns (``--campaign``): one run's CPU time on the scalar and the compiled loop, the target
(1000 runs of the 20 s robust scenario, both channels, one controller, in under 60 s with
``tvc campaign``) and runs per second against the number of workers, local and on Dask.
Figures are the best of a few repetitions where noted; the machine's load is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import measurements

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def offline(repeats: int) -> dict:
    from tvc_core.controllers import SlidingModeController
    from tvc_core.scenarios import scenario
    from tvc_core.sensors import SensorSample
    from tvc_core.sim import simulate
    from tvc_core.supervision import SupervisedController
    sc = scenario('robust')
    out = {}
    result = None
    # the whole simulate() call (set-up, loop, histories as arrays), as tvc sim makes it:
    # both channels in this process, and one process per channel (tvc sim's default here)
    for jobs in (1, 2):
        walls, loops = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = simulate(sc.channels, duration_s=20.0, jobs=jobs)
            walls.append(time.perf_counter() - t0)
            loops.append(result.meta['loop_wall_time_s'])
        out[f'jobs{jobs}'] = {'sim_20s_two_channels_s': min(walls), 'sim_runs_s': walls,
                              'loop_only_s': min(loops), 'real_time_factor': 20.0 / min(walls),
                              'processes': result.meta['processes']}
    # the whole command, as a user runs it: a new process each time, with the bytecode caches
    # an installed package has (a shell with PYTHONDONTWRITEBYTECODE, as some CI images set,
    # would recompile every module on every run); one run first writes them
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONDONTWRITEBYTECODE'}
    command = [sys.executable, '-m', 'tvc_core.cli', 'sim', '--scenario', 'robust', '--json']
    whole = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True, env=env)
        whole.append(time.perf_counter() - t0)
    out['tvc_sim_process_s'] = sorted(whole[1:])
    run = result.channels['pitch']
    # the recorded inputs as Python floats, as the loop and the nodes give them (numpy
    # scalars would make the arithmetic twice as slow)
    samples = [SensorSample(float(t), float(m), float(n)) for t, (m, n) in
               zip(run.t, run.measured)]
    refs = [tuple(float(v) for v in r) for r in run.ref]
    cfg = sc.channels['pitch']
    for label, make in (('law_us_per_channel_step',
                         lambda: SlidingModeController(cfg.actuator, cfg.smc, 1e-3)),
                        ('node_step_us_per_channel_step',
                         lambda: SupervisedController('smc', cfg, 1e-3))):
        best = float('inf')
        for _ in range(repeats):
            ctrl = make()
            if label.startswith('law'):
                t0 = time.perf_counter()
                for y, r in zip(samples, refs):
                    ctrl.update(y, r)
            else:                    # the references at 100 Hz, as in the run
                from tvc_core.reference import ReferenceSample
                refs100 = [ReferenceSample(y.stamp_s, *r) for y, r in zip(samples, refs)]
                t0 = time.perf_counter()
                for k, y in enumerate(samples):
                    if k % 10 == 0:
                        ctrl.set_reference(refs100[k])
                    ctrl.step(y)
            best = min(best, (time.perf_counter() - t0) / len(samples) * 1e6)
        out[label] = best
    out.update(realistic_plant(sc, result, repeats))
    return out


def realistic_plant(sc, paper_run, repeats: int) -> dict:
    """The same 20 s run on the plant of config/plant-realistic.yaml, and the cost of one plant
    step of each (each plant replaying the commands of its own run)."""
    from tvc_core.params import apply_overrides_file
    from tvc_core.plant_effects import make_plant
    from tvc_core.sim import simulate
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                        'plant-realistic.yaml')
    real = apply_overrides_file(path, sc.channels)
    walls = []
    for _ in range(min(repeats, 3)):
        t0 = time.perf_counter()
        run = simulate(real, duration_s=20.0, jobs=2)
        walls.append(time.perf_counter() - t0)
    out = {'realistic_sim_20s_two_channels_s': min(walls), 'realistic_sim_runs_s': walls}
    for label, cfg, result in (('plant_paper_us_per_step', sc.channels['pitch'], paper_run),
                               ('plant_realistic_us_per_step', real['pitch'], run)):
        r = result.channels['pitch']
        commands = [0.0] + r.command_nm[:-1].tolist()     # what the drive applied
        disturbance = r.disturbance_nm.tolist()
        best = float('inf')
        for _ in range(min(repeats, 3)):
            plant = make_plant(cfg.actuator, cfg.effects, 1e-3)
            t0 = time.perf_counter()
            for u, w in zip(commands, disturbance):
                plant.step(u, w)
            best = min(best, (time.perf_counter() - t0) / len(commands) * 1e6)
        out[label] = best
    return out


def bag_reading(repeats: int) -> dict:
    import numpy as np
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from tvc_core.bag import arrays as bag_arrays
    from tvc_core.bag import BagReader, joint_state_arrays_many, message_definition
    from tvc_core.cdr import decode_joint_state
    from tvc_core.recorded_run import read_run
    joint_state = 'sensor_msgs/msg/JointState'
    decoder = DecoderFactory().decoder_for('cdr', Schema(
        id=1, name=joint_state, encoding='ros2msg',
        data=message_definition(joint_state)[0].encode()))

    def decode_with_mcap_ros2(buf: bytes) -> tuple:
        """What decode_joint_state returns, through mcap_ros2's generic decoder."""
        m = decoder(buf)
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id,
                tuple(m.name), np.asarray(m.position, float), np.asarray(m.velocity, float),
                np.asarray(m.effort, float))

    def best(call) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            call()
            times.append(time.perf_counter() - t0)
        return min(times)

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        run = os.path.join(tmp, 'run')
        subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'sim', '--scenario', 'robust',
                        '--duration', '20', '--out', run], check=True, capture_output=True)
        reader = BagReader(run)
        topics = [t.name for t in reader.topics if t.type == joint_state]
        payloads = [m.data for m in reader.messages(topics)]
        out['messages'] = reader.message_count
        out['joint_state_messages'] = len(payloads)
        out['read_in_log_time_order_s'] = best(lambda: list(reader.messages(topics)))
        for label, decode in (('cdr', decode_joint_state), ('mcap_ros2', decode_with_mcap_ros2)):
            out[f'decode_{label}_us_per_message'] = best(
                lambda: [decode(p) for p in payloads]) / len(payloads) * 1e6
            # the report's own code, with this decoder in it
            bag_arrays.decode_joint_state = decode
            try:
                out[f'joint_state_arrays_{label}_s'] = best(
                    lambda: joint_state_arrays_many(reader, topics))
                out[f'report_input_{label}_s'] = best(lambda: read_run(run))
            finally:
                bag_arrays.decode_joint_state = decode_joint_state
    return out


def can_round_trip(rate_hz: float, seconds: float = 4.0) -> dict:
    """The SYNC cycle of the CANopen path without ROS: the bus server and the simulated drives
    as processes, the master here (all under SCHED_FIFO 50 where permitted): RPDOs + SYNC out,
    four TPDOs back, as the driver node does it."""
    import threading
    import numpy as np
    from tvc_canopen_driver.bus import bus_channel, free_port, open_network
    from tvc_canopen_driver.master import DriveMaster
    from tvc_canopen_driver.sim_drive import EDS_PATH
    from tvc_core.cia402 import Cia402Params, OPERATION_ENABLED
    env = {**os.environ, 'TVC_RT_PRIORITY': '50'}
    os.environ['TVC_RT_PRIORITY'] = '50'
    from tvc_core.timing import realtime_priority
    scheduling = realtime_priority()
    port = free_port()
    channel = bus_channel(port)
    procs = [subprocess.Popen([sys.executable, '-m', 'tvc_canopen_driver.bus', '--port',
                               str(port)], env=env, stdout=subprocess.DEVNULL)]
    time.sleep(1.0)
    procs.append(subprocess.Popen([sys.executable, '-m', 'tvc_canopen_driver.sim_drive',
                                   '--channel', channel, '--rate', str(rate_hz)], env=env,
                                  stdout=subprocess.DEVNULL))
    master = None
    try:
        master = DriveMaster(open_network('socketcand', channel, 0), [1, 2], Cia402Params(),
                             1.0 / rate_hz, EDS_PATH)
        master.configure(20.0)
        arrived = threading.Event()
        master.on_sample = lambda sample: arrived.set()
        trips, period = [], 1.0 / rate_hz
        due = time.monotonic()
        for k in range(int(seconds * rate_hz)):
            due += period
            while time.monotonic() < due:
                time.sleep(0.0001)
            t0 = time.monotonic()
            arrived.clear()
            master.update_states()
            master.heartbeat(t0)
            master.cycle(k, (0.0, 0.0), OPERATION_ENABLED)
            if arrived.wait(period):
                trips.append(time.monotonic() - t0)
        q = np.percentile(np.asarray(trips) * 1e6, [50, 90, 99]) if trips else [None] * 3
        return {'rate_hz': rate_hz, 'cycles': int(seconds * rate_hz),
                'within_a_period': len(trips), 'round_trip_p50_us': q[0],
                'round_trip_p90_us': q[1], 'round_trip_p99_us': q[2],
                'lost_samples': master.lost_samples, 'scheduling': scheduling}
    finally:
        if master is not None:
            master.shutdown()
        for p in reversed(procs):
            p.terminate()
            p.wait(10)


def canopen(duration: float) -> dict:
    """The CANopen path: the SYNC round trip alone at 500 and 1000 Hz, then a ``robust``
    ``tvc hil --drive canopen`` run."""
    out = {f'round_trip_{int(r)}hz': can_round_trip(r) for r in (500.0, 1000.0)}
    out.update(ros(duration, drive='canopen'))
    return out


def ros(duration: float, lockstep_runs: int = 3, drive: str = 'plant') -> dict:
    """Realtime (and, with the plant, ``lockstep_runs`` lockstep) ``tvc hil`` runs of the
    robust scenario; per clock mode, a list of one entry per run."""
    from tvc_bringup.hil_options import STARTUP_S
    out = {}
    clocks = ['realtime'] + (['lockstep'] * lockstep_runs if drive == 'plant' else [])
    node = 'plant' if drive == 'plant' else 'canopen_driver'
    for clock in clocks:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'hil', '--scenario',
                                   'robust', '--clock', clock, '--duration', str(duration),
                                   '--drive', drive, '--out', os.path.join(tmp, 'run'),
                                   '--json'], capture_output=True, text=True)
            wall = time.monotonic() - t0
            if proc.returncode != 0:
                out.setdefault(clock, []).append({'error': proc.stderr.strip().splitlines()[-1:]})
                continue
            report = json.loads(proc.stdout)
            timing = report['timing']
            entry = {'load_1min': os.getloadavg()[0], 'wall_s': wall,
                     'spec_met': report['spec_met'],
                     'max_abs_error_deg': {c: report['channels'][c]['max_abs_error_deg']
                                           for c in report['channels']},
                     'rms_error_after_2s_deg': {c: report['channels'][c]['rms_error_after_2s_deg']
                                                for c in report['channels']},
                     'recorder_messages': timing['recorder']['messages'],
                     'recorder_drops': timing['recorder']['drops']}
            span = duration + (STARTUP_S[drive] if clock == 'realtime' else 0.0)
            for who in (node, 'controller', 'recorder'):
                cpu = timing.get(who, {}).get('cpu_s')
                if cpu is not None:
                    entry[f'cpu_{who}_pct'] = 100.0 * cpu / max(span, 1e-9)
            if drive == 'canopen':
                stats = timing.get(node, {})
                entry.update({f'driver_{k}': stats.get(k) for k in (
                    'mean_rate_hz', 'jitter_p50_us', 'jitter_p99_us', 'latency_p50_us',
                    'latency_p99_us', 'work_p50_us', 'work_p99_us')})
            w = timing.get('scenario', {})
            if w:
                entry.update({'scenario_rate_hz': w.get('rate_hz'),
                              'scenario_longest_gap_ms': w.get('longest_gap_ms'),
                              'scenario_gaps_over_5_ms': w.get('gaps_over_5_ms')})
            c = timing.get('controller', {})
            entry.update({k: c.get(k) for k in (
                'mean_rate_hz', 'rate_error_pct', 'deadline_misses', 'period_p50_us',
                'period_p99_us', 'period_max_us', 'jitter_p50_us', 'jitter_p99_us',
                'jitter_max_us', 'latency_p50_us', 'latency_p99_us', 'latency_max_us',
                'work_p50_us', 'work_p99_us')})
            delays = timing.get(node, {}).get('command_delay_samples')
            if delays:
                total = sum(delays.values())
                entry['command_delay_samples_pct'] = {k: 100.0 * v / total
                                                      for k, v in delays.items()}
            if clock == 'lockstep':
                p = timing.get('plant', {})
                entry['steps'] = p.get('steps')
                if p.get('mean_rate_hz'):
                    stepping = (p['steps'] - 1) / p['mean_rate_hz']
                    entry['stepping_wall_s'] = stepping
                    # the run's steps per second of wall time against its own rate
                    entry['lockstep_speed_x_real_time'] = \
                        p['mean_rate_hz'] / report.get('rate_hz', 1000.0)
                    # one step: the plant's work (a command in, a step integrated and
                    # published), the controller's (the law and its two messages), and what
                    # is left of the period for the plant to wait for the answer
                    entry['step_us'] = 1e6 / p['mean_rate_hz']
                    entry['plant_work_mean_us'] = p.get('work_mean_us')
                    entry['controller_work_mean_us'] = c.get('work_mean_us')
                    if p.get('work_mean_us') is not None:
                        entry['plant_wait_mean_us'] = entry['step_us'] - p['work_mean_us']
                    for who in ('plant', 'controller', 'recorder'):
                        cpu = timing.get(who, {}).get('cpu_after_start_s')
                        if cpu is not None:      # the recorder's includes the wait for start
                            entry[f'cpu_{who}_pct'] = 100.0 * cpu / stepping
            out.setdefault(clock, []).append(entry)
    return out


def campaign(runs: int, scaling_runs: int, repeats: int) -> dict:
    """Dispersion campaigns: one run's cost on the scalar and the compiled loop, the target
    (``runs`` runs of the 20 s robust scenario, both channels, SMC, as ``tvc campaign`` runs
    them here), and runs per second against the number of workers (local processes and a Dask
    LocalCluster on 127.0.0.1)."""
    import dataclasses
    import shutil
    from tvc_campaign.campaign import run_campaign
    from tvc_campaign.runs import one_blas_thread
    from tvc_campaign.spec import draw, load_spec
    from tvc_campaign.kernel import simulate_compiled
    from tvc_core.params import apply_overrides, PLANT_SECTIONS
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    one_blas_thread()
    spec_path = os.path.join(os.path.dirname(__file__), '..', 'campaigns',
                             'robust-dispersion.yaml')
    spec = dataclasses.replace(load_spec(spec_path), controllers=('smc',))
    sc = scenario('robust')
    out = {}
    overrides, seed = draw(spec, 0)
    plants = apply_overrides(overrides, sc.channels, PLANT_SECTIONS)
    for engine, run in (('scalar', simulate), ('compiled', simulate_compiled)):
        for kind in ('smc', 'pid'):
            run(sc.channels, plant_configs=plants, controller=kind, duration_s=0.01)
            cpu = []
            for _ in range(repeats if engine == 'compiled' else 2):
                t0 = time.process_time()
                run(sc.channels, plant_configs=plants, controller=kind, duration_s=20.0,
                    seed=seed, record_adaptive=False)
                cpu.append(time.process_time() - t0)
            out[f'{engine}_{kind}_cpu_s_per_run'] = min(cpu)
    tmp = tempfile.mkdtemp(prefix='tvc-bench-campaign-')
    try:
        import yaml
        with open(spec_path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
        data.update(controllers=['smc'], runs=runs)
        smc_spec = os.path.join(tmp, 'robust-smc.yaml')
        with open(smc_spec, 'w', encoding='utf-8') as f:
            yaml.safe_dump(data, f, sort_keys=False)
        import resource
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'campaign', smc_spec,
                               '--out', os.path.join(tmp, 'target'), '--json'],
                              capture_output=True, text=True, timeout=1800)
        whole = time.perf_counter() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)       # the command and its workers
        cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr[-2000:])
        summary = json.loads(proc.stdout)
        out['target'] = {'runs': runs, 'command_wall_s': whole, 'command_cpu_s': cpu,
                         'runs_wall_s': summary['campaign']['wall_time_s'],
                         'runs_per_s': summary['campaign']['runs_per_s'],
                         'workers': summary['campaign']['workers'],
                         'engines': summary['controllers']['smc']['engines'],
                         'smc_pass_rate': summary['controllers']['smc']['pass_rate']}
        small = dataclasses.replace(spec, runs=scaling_runs)
        scaling = {}
        for workers in (1, 2):
            s = run_campaign(small, os.path.join(tmp, f'local{workers}'), jobs=workers,
                             progress=False, figures=False)
            scaling[f'local_{workers}'] = s['campaign']['runs_per_s']
        from distributed import Client, LocalCluster
        from tvc_campaign.kernel import warm_up
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              host='127.0.0.1', dashboard_address='127.0.0.1:0',
                              silence_logs=40) as cluster:
                with Client(cluster) as client:       # workers started and compiled first
                    client.run(warm_up)
                s = run_campaign(small, os.path.join(tmp, f'dask{workers}'),
                                 scheduler=cluster.scheduler_address, progress=False,
                                 figures=False)
            scaling[f'dask_{workers}'] = s['campaign']['runs_per_s']
        out['runs_per_s_by_workers'] = scaling
        out['scaling_runs'] = scaling_runs
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def replay_rate(rates=(1.0, 2.0, 4.0, 8.0), runs: int = 3, duration: float = 20.0) -> dict:
    """``tvc replay -r R`` on a ``duration`` s robust bag of ``tvc sim --out`` (about 6,100
    messages a second, as the suite records), as a subscriber of /tvc/reference in this process
    sees it: the achieved rate (bag time over wall time between the first and the last
    reference received), how late the latest reference came against the bag's timing divided
    by R (counted from the first), and the wall time of the whole command. Run it alone (under
    ``heavy``): it measures this machine."""
    import threading
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory
    from tvc_core.cdr import peek_header
    tmp = tempfile.mkdtemp(prefix='tvc-bench-replay-')
    bag = os.path.join(tmp, 'robust')
    subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'sim', '--scenario', 'robust',
                    '--duration', str(duration), '--out', bag], check=True, capture_output=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('tvc_bench_replay', context=context)
    received = []
    node.create_subscription(
        JointTrajectory, '/tvc/reference',
        lambda data: received.append((time.monotonic_ns(), peek_header(data)[0])),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    out = {'bag_s': duration, 'runs': {}}
    try:
        for rate in rates:
            entries = []
            for _ in range(runs):
                received.clear()
                t0 = time.perf_counter()
                proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'replay', bag,
                                       '-r', f'{rate:g}', '--disable-keyboard-controls'],
                                      capture_output=True, text=True, stdin=subprocess.DEVNULL)
                wall = time.perf_counter() - t0
                got = sorted(received)
                if proc.returncode != 0 or len(got) < 2:
                    entries.append({'error': proc.stderr[-300:] or 'nothing received'})
                    continue
                recv0, stamp0 = got[0]
                late_ms = [((r - recv0) - (s - stamp0) / rate) * 1e-6 for r, s in got]
                span_s = (got[-1][1] - stamp0) * 1e-9
                entries.append({
                    'achieved_rate': round(span_s / ((got[-1][0] - recv0) * 1e-9), 3),
                    'latest_late_ms': round(max(late_ms), 1),
                    'late_at_end_ms': round(late_ms[-1], 1),
                    'references_received': len(got), 'command_wall_s': round(wall, 2),
                    'summary': proc.stdout.strip().splitlines()[-1:],
                    'warnings': [line for line in proc.stderr.splitlines()
                                 if 'behind' in line or 'keep up' in line]})
            out['runs'][f'{rate:g}'] = entries
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def replay_lines(res: dict) -> list[str]:
    load, replay = res['machine']['loadavg_1_5_15'], res['replay']
    lines = [f'load {load[0]:.2f} before, {res["machine"]["loadavg_after"][0]:.2f} after']
    for rate, entries in replay['runs'].items():
        ok = [e for e in entries if 'error' not in e]
        if not ok:
            lines.append(f'tvc replay -r {rate}: failed: {entries[0]["error"]}')
            continue

        def span(key, unit=''):
            values = sorted(e[key] for e in ok)
            return f'{values[0]:g}-{values[-1]:g}{unit}'
        lines.append(f'tvc replay -r {rate} of a {replay["bag_s"]:g} s robust bag: achieved '
                     f'rate {span("achieved_rate")} over {len(ok)} runs, the latest reference '
                     f'{span("latest_late_ms", " ms")} late, the whole command '
                     f'{span("command_wall_s", " s")}; its summary: {ok[-1]["summary"]}'
                     + (f'; warned: {ok[-1]["warnings"]}' if ok[-1]['warnings'] else ''))
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--offline', action='store_true', help='skip the ROS runs')
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--canopen', action='store_true', help='also the CANopen path: the SYNC '
                    'round trip and a tvc hil --drive canopen run (run under flock '
                    '/tmp/tvc-realtime.lock)')
    ap.add_argument('--lockstep-runs', type=int, default=3)
    ap.add_argument('--json', action='store_true')
    ap.add_argument('--campaign', action='store_true', help='only the dispersion-campaign '
                    'figures (a few minutes)')
    ap.add_argument('--campaign-runs', type=int, default=1000)
    ap.add_argument('--scaling-runs', type=int, default=240)
    ap.add_argument('--replay', action='store_true', help='only tvc replay\'s achieved rate '
                    'at -r 1, 2, 4, 8 on a 20 s robust bag (--repeats runs each)')
    ap.add_argument('--no-record', action='store_true', help='do not write the dated '
                    'measurement files docs/measurements/bench[-campaign|-replay]-DATE.md and '
                    '.json')
    args = ap.parse_args()
    started = measurements.start()
    load = os.getloadavg()
    # the figures depend on how the interpreter was built (docs/speed.md): say which one
    python = f'{os.path.realpath(sys.executable)} {sys.version.split()[0]}'
    res = {'machine': {'cpus': os.cpu_count(), 'loadavg_1_5_15': load, 'python': python}}
    if args.replay:
        res['replay'] = replay_rate(runs=args.repeats, duration=args.duration)
        res['machine']['loadavg_after'] = os.getloadavg()
        lines = replay_lines(res)
        name, body = 'bench-replay', '\n'.join(f'- {line}' for line in lines) + '\n'
    elif args.campaign:
        res['campaign'] = campaign(args.campaign_runs, args.scaling_runs, args.repeats)
        res['machine']['loadavg_after'] = os.getloadavg()
        name, lines, body = 'bench-campaign', campaign_lines(res), campaign_markdown(res)
    else:
        res['offline'] = offline(args.repeats)
        res['bag'] = bag_reading(min(args.repeats, 3))
        if not args.offline:
            res['ros'] = ros(args.duration, args.lockstep_runs)
        if args.canopen:
            res['canopen'] = canopen(args.duration)
        name, lines, body = 'bench', bench_lines(res, args.repeats), bench_markdown(
            res, args.repeats)
    print(json.dumps(res, indent=2) if args.json else '\n'.join(lines))
    if not args.no_record:
        measurements.record(name, started, res, body)
    return 0


def bench_lines(res: dict, repeats: int) -> list[str]:
    o, load, python = res['offline'], res['machine']['loadavg_1_5_15'], res['machine']['python']
    lines = [f'machine: {res["machine"]["cpus"]} CPUs, load {load[0]:.2f} {load[1]:.2f} '
             f'{load[2]:.2f}; {python}']
    for jobs in (1, 2):
        j = o[f'jobs{jobs}']
        lines.append(f'tvc sim robust, 20 s, 2 channels in {j["processes"]} process(es): '
                     f'{j["sim_20s_two_channels_s"]:.3f} s (best of {repeats}; '
                     f'{j["real_time_factor"]:.0f}x real time; the loop alone '
                     f'{j["loop_only_s"]:.3f} s)')
    runs = o['tvc_sim_process_s']
    lines.append(f'whole `tvc sim --scenario robust --json` process: {runs[0]:.3f} s best, '
                 f'{runs[len(runs) // 2]:.3f} s median, {runs[-1]:.3f} s worst of {len(runs)}')
    lines.append(f'SMC law: {o["law_us_per_channel_step"]:.2f} us per channel-step; with guard '
                 f'and supervision: {o["node_step_us_per_channel_step"]:.2f} us')
    lines.append(f'realistic plant (config/plant-realistic.yaml): the same run '
                 f'{o["realistic_sim_20s_two_channels_s"]:.3f} s (best of {min(repeats, 3)}, '
                 f'one process per channel); one plant step '
                 f'{o["plant_realistic_us_per_step"]:.1f} us, the paper\'s '
                 f'{o["plant_paper_us_per_step"]:.1f} us')
    b = res['bag']
    lines.append(f'20 s tvc sim bag, {b["messages"]} messages ({b["joint_state_messages"]} '
                 f'JointState): read in log-time order {b["read_in_log_time_order_s"]:.2f} s; '
                 f'JointState decode {b["decode_cdr_us_per_message"]:.1f} us (cdr.py) / '
                 f'{b["decode_mcap_ros2_us_per_message"]:.1f} us (mcap_ros2) per message; '
                 f'joint_state_arrays {b["joint_state_arrays_cdr_s"]:.2f} / '
                 f'{b["joint_state_arrays_mcap_ros2_s"]:.2f} s; tvc report\'s input (read_run) '
                 f'{b["report_input_cdr_s"]:.2f} / {b["report_input_mcap_ros2_s"]:.2f} s')
    for clock, entries in res.get('ros', {}).items():
        for e in entries:
            lines.append(f'tvc hil {clock}: ' + ', '.join(
                f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}' for k, v in e.items()))
    for what, e in res.get('canopen', {}).items():
        for e in (e if isinstance(e, list) else [e]):
            lines.append(f'canopen {what}: ' + ', '.join(
                f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}' for k, v in e.items()))
    return lines


def bench_markdown(res: dict, repeats: int) -> str:
    """The figures of a bench run as the tables of its measurement file."""
    o, b = res['offline'], res['bag']
    runs = o['tvc_sim_process_s']
    rows = []
    for jobs in (2, 1):
        j = o[f'jobs{jobs}']
        rows.append((f'20 s two-channel `robust` run, the whole `simulate()` call, '
                     f'{j["processes"]} process(es), best of {repeats}',
                     f'{j["sim_20s_two_channels_s"]:.3f} s ({j["real_time_factor"]:.0f}x real '
                     f'time; the loop alone {j["loop_only_s"]:.3f} s)'))
    rows += [
        (f'the whole `tvc sim --scenario robust --json` process, best / median / worst of '
         f'{len(runs)}', f'{runs[0]:.3f} / {runs[len(runs) // 2]:.3f} / {runs[-1]:.3f} s'),
        ('SMC law per channel-step (`SlidingModeController.update`)',
         f'{o["law_us_per_channel_step"]:.2f} us'),
        ('the same with the reference guard and sensor supervision (`SupervisedController.step`)',
         f'{o["node_step_us_per_channel_step"]:.2f} us'),
        ('20 s two-channel `robust` run on `config/plant-realistic.yaml`, one process per '
         f'channel, best of {min(repeats, 3)}', f'{o["realistic_sim_20s_two_channels_s"]:.3f} s'),
        ('one plant step: the paper\'s plant / the realistic plant',
         f'{o["plant_paper_us_per_step"]:.1f} / {o["plant_realistic_us_per_step"]:.1f} us')]
    out = ['## Offline (`tvc_core`)', '', '| figure | measured |', '|---|---|']
    out += [f'| {k} | {v} |' for k, v in rows]
    out += ['', f'## Reading a bag (a 20 s `tvc sim --out` bag: {b["messages"]} messages, '
            f'{b["joint_state_messages"]} of them JointState)', '',
            '| figure | `tvc_core.cdr` | mcap_ros2 `DecoderFactory` |', '|---|---|---|',
            f'| one JointState decoded | {b["decode_cdr_us_per_message"]:.1f} us | '
            f'{b["decode_mcap_ros2_us_per_message"]:.1f} us |',
            f'| `joint_state_arrays_many` of the JointState topics | '
            f'{b["joint_state_arrays_cdr_s"]:.2f} s | '
            f'{b["joint_state_arrays_mcap_ros2_s"]:.2f} s |',
            f'| the report\'s input (`read_run`) | {b["report_input_cdr_s"]:.2f} s | '
            f'{b["report_input_mcap_ros2_s"]:.2f} s |',
            f'| every message in log-time order (mcap\'s reader) | '
            f'{b["read_in_log_time_order_s"]:.2f} s | |']
    for clock, entries in res.get('ros', {}).items():
        out += ['', f'## `tvc hil --scenario robust --clock {clock}` with the plant node', '',
                measurements.runs_table(entries)]
    for what, e in res.get('canopen', {}).items():
        out += ['', f'## CANopen: {what.replace("_", " ")}', '',
                measurements.runs_table(e if isinstance(e, list) else [e])]
    return '\n'.join(out) + '\n'


def campaign_lines(res: dict) -> list[str]:
    c, m = res['campaign'], res['machine']
    lines = [f'machine: {m["cpus"]} CPUs, load {m["loadavg_1_5_15"][0]:.2f} before, '
             f'{m["loadavg_after"][0]:.2f} after; {m["python"]}']
    for kind in ('smc', 'pid'):
        scalar, compiled = c[f'scalar_{kind}_cpu_s_per_run'], c[f'compiled_{kind}_cpu_s_per_run']
        lines.append(f'one 20 s robust run, 2 channels, {kind}: scalar {scalar:.3f} s, compiled '
                     f'{compiled:.4f} s of CPU ({scalar / compiled:.0f}x)')
    t = c['target']
    lines.append(f'target: {t["runs"]} runs (robust, 20 s, 2 channels, smc) with tvc campaign on '
                 f'{t["workers"]} local processes: {t["command_wall_s"]:.1f} s for the whole '
                 f'command, {t["runs_wall_s"]:.1f} s for the runs ({t["runs_per_s"]} runs/s; '
                 f'engines {t["engines"]}; target < 60 s); {t["command_cpu_s"]:.1f} s of CPU '
                 'in all')
    lines.append(f'runs per second ({c["scaling_runs"]} runs) by workers: ' + ', '.join(
        f'{k.replace("_", " ")} {v}' for k, v in c['runs_per_s_by_workers'].items()))
    return lines


def campaign_markdown(res: dict) -> str:
    """The campaign figures as the table of their measurement file."""
    c = res['campaign']
    t = c['target']
    rows = []
    for kind in ('smc', 'pid'):
        scalar, compiled = c[f'scalar_{kind}_cpu_s_per_run'], c[f'compiled_{kind}_cpu_s_per_run']
        rows.append((f'one 20 s `robust` run, both channels, {kind.upper()}: CPU time, scalar '
                     'loop / compiled', f'{scalar:.3f} / {compiled:.4f} s '
                     f'({scalar / compiled:.0f}x)'))
    rows += [(f'{t["runs"]} runs of the 20 s `robust` scenario, SMC, `tvc campaign` on '
              f'{t["workers"]} local processes: the runs',
              f'{t["runs_wall_s"]:.1f} s wall, {t["runs_per_s"]} runs/s (target < 60 s)'),
             ('the same, the whole command (start, runs, table, summary, figures)',
              f'{t["command_wall_s"]:.1f} s wall, {t["command_cpu_s"]:.1f} s of CPU'),
             (f'runs per second by workers ({c["scaling_runs"]} runs)', ', '.join(
                 f'{k.replace("_", " ")} {v}' for k, v in c['runs_per_s_by_workers'].items()))]
    return '\n'.join(['| figure | measured |', '|---|---|']
                     + [f'| {k} | {v} |' for k, v in rows]) + '\n'


if __name__ == '__main__':
    sys.exit(main())
