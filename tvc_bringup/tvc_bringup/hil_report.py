"""The report of a ``tvc hil`` run: the report of its bag (as ``tvc report`` gives it) with the
run's timing, what the nodes refused and any error; written as metrics.json and figures/ into
the run directory and printed."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field

from tvc_core.bag import BagError
from tvc_core.interface import TORQUE_COMMAND_TOPIC
from tvc_core.report import print_report, run_report
from tvc_core.timing import StealRecord

from .hil_options import HilOptions

__all__ = ['RunRecord', 'report_run', 'intrusion_warnings', 'window_timing', 'timing_summary',
           'read_json', 'long_period_warnings', 'LONG_PERIOD_US']


@dataclass
class RunRecord:
    """What a run leaves for its report."""

    run_dir: str
    epoch_ns: int                 # scenario time 0 on the wall clock (0 in lockstep)
    stats: dict                   # node or process -> its statistics file
    drive_stats: str              # the statistics file of what answered as the drive
    steal: StealRecord            # the host's stalls during the run
    status: int = 0               # the exit status so far
    error: str = ''
    notes: list = field(default_factory=list)


def report_run(record: RunRecord, options: HilOptions) -> int:
    """Report the run (its bag, timing, refusals, error): metrics.json and figures/ in the run
    directory, the report printed (one JSON object with ``--json``); the exit status."""
    run_dir, error = record.run_dir, record.error
    try:
        obj = run_report(run_dir, options.namespace)
        chans = obj.pop('_channels')
    except BagError as exc:
        obj, chans = {'source': 'tvc report', 'bag': run_dir, 'channels': {}, 'spec': {},
                      'spec_met': False, 'warnings': [f'no report: {exc}']}, None
    obj['timing'] = timing_summary(record.stats, options.rate_hz)
    notes = list(record.notes)
    if not options.lockstep:
        notes.extend(long_period_warnings(obj['timing']))
        epoch_ns, duration = record.epoch_ns, options.duration_s
        obj['timing']['scenario'] = window_timing(
            run_dir, epoch_ns, duration, options.rate_hz, options.namespace,
            read_json(record.drive_stats).get('commanders'))
        steal = record.steal.report(epoch_ns, epoch_ns + int(duration * 1e9), epoch_ns)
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
        record.drive_stats, record.stats['tvc_controller'])
    # a law that failed in the loop: its name and the first bad sample, per channel
    faults = read_json(record.stats['tvc_controller']).get('law_fault') or {}
    faults = {ch: why for ch, why in faults.items() if why} if isinstance(faults, dict) else {}
    if faults:
        obj['controller_faults'] = faults
    obj['run_dir'] = run_dir
    if error:
        obj['error'] = error
        obj['spec_met'] = False
    _write(obj, chans, options, run_dir)
    if options.json:
        print(json.dumps(obj))
    else:
        print_report(obj)
        print(f'run directory {run_dir}')
    if error:
        print(f'tvc hil: error: {error}', file=sys.stderr)
    return record.status


def _write(obj: dict, chans: dict | None, options: HilOptions, run_dir: str) -> None:
    """figures/ and metrics.json into the run directory; what fails is a warning of ``obj``."""
    try:
        if chans:
            from tvc_core.plots import save_figures
            save_figures(chans, os.path.join(run_dir, 'figures'),
                         f'{options.scenario}, {options.clock}:')
    except OSError as exc:
        obj['warnings'].append(f'figures not drawn: {exc.strerror or exc}')
    try:
        with open(os.path.join(run_dir, 'metrics.json'), 'w', encoding='utf-8') as f:
            json.dump(obj, f, indent=2)
    except OSError as exc:
        obj['warnings'].append(f'metrics.json not written: {exc.strerror or exc}')


def read_json(path: str) -> dict:
    try:
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


# a realtime period this long is no scheduling delay of the loop's own: the process (or the
# host) stood still
LONG_PERIOD_US = 100_000.0


def long_period_warnings(timing: dict) -> list[str]:
    """One line per realtime loop (plant, controller) whose longest period was
    :data:`LONG_PERIOD_US` or more: every sample of that time was late or lost."""
    out = []
    for key, what in (('plant', 'the plant (the drive)'), ('controller', 'the controller')):
        loop = timing.get(key) or {}
        longest, work = loop.get('period_max_us'), loop.get('work_max_us')
        if longest is not None and longest >= LONG_PERIOD_US:
            why = (f'its own work took {work / 1000:.0f} ms' if work is not None and
                   work >= LONG_PERIOD_US / 2 else 'its process or the host was held, not '
                   'its work')
            out.append(f'{what} stood still for {longest / 1000:.0f} ms once (its longest '
                       f'period): {why}')
    return out


def intrusion_warnings(drive_stats: str, controller_stats: str) -> list[str]:
    """One warning per refused sender the drive or the controller counted (from their
    statistics files)."""
    out = []
    plant = read_json(drive_stats)
    for token, n in (plant.get('refused_senders') or {}).items():
        out.append(f'the drive refused {n} torque commands from '
                   f'{token or "a sender with no identity"}')
    ctrl = read_json(controller_stats)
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
                      for m in reader.messages(namespace + TORQUE_COMMAND_TOPIC)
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
        data = read_json(path)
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
