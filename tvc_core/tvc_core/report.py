"""Reports of runs and bags: the metrics object ``tvc sim``/``tvc report`` print, its text form,
and what ``tvc bag info`` shows. A library API: the CLI and ``tvc hil`` call it.
"""

from __future__ import annotations

import math
import os
import sys

__all__ = ['report_object', 'print_report', 'run_report', 'bag_info', 'stamp_text',
           'size_text']


def _round(value, digits: int = 6):
    if isinstance(value, float):
        return float(f'{value:.{digits}g}') if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _round(v, digits) for k, v in value.items()}
    return value


def report_object(header: dict, channels: dict, scenario: str | None,
                  spec_lines: tuple = ()) -> dict:
    """The JSON object ``tvc sim --json`` and ``tvc report --json`` print; ``spec_lines``
    (:func:`tvc_core.spec.parse_spec_line`) judge the run besides, or instead of, the
    scenario's own lines on the same metrics."""
    from .metrics import channel_metrics, trace_of_run
    from .spec import check_spec
    obj = dict(header)
    obj['channels'] = {}
    obj['spec'] = {}
    for name, run in channels.items():
        m = channel_metrics(trace_of_run(run))
        m['stop_contacts'] = int(run.stop_hits)
        obj['channels'][name] = _round(m)
        if scenario or spec_lines:
            obj['spec'][name] = check_spec(scenario or '', m, spec_lines)
            if header.get('complete') is not None:     # a bag: did it record the whole run?
                obj['spec'][name]['bag_covers_the_scenario'] = bool(header['complete'])
    obj['spec_met'] = all(all(v.values()) for v in obj['spec'].values()) if obj['spec'] \
        else None
    return obj


def print_report(obj: dict, stream=sys.stdout) -> None:
    """Human-readable form of :func:`report_object`."""
    head = ', '.join(f'{k} {v}' for k, v in obj.items()
                     if k not in ('channels', 'spec', 'spec_met', 'warnings', 'timing')
                     and v is not None and not isinstance(v, dict))
    print(head, file=stream)
    differs = obj.get('plant_differs') or {}
    if differs:
        print('the plant differs from the controller\'s parameters (nominal -> plant): '
              + '; '.join(f'{k} {_text(a)} -> {_text(b)}' for k, (a, b) in differs.items()),
              file=stream)
    channels = obj.get('channels') or {}
    # a run stopped before anything was recorded has no channels: its warnings say why
    keys = [k for k in next(iter(channels.values()), {})
            if k not in ('reference_kind', 'ground_truth')]
    names = list(channels)
    if names:
        print(f'{"metric":28s}' + ''.join(f'{n:>14s}' for n in names), file=stream)
    for k in keys:
        cells = []
        for n in names:
            v = obj['channels'][n].get(k)
            cells.append(f'{"-":>14s}' if v is None else f'{v:>14.6g}')
        print(f'{k:28s}' + ''.join(cells), file=stream)
    for n, checks in obj.get('spec', {}).items():
        for rule, ok in checks.items():
            print(f'spec {n:6s} {rule:34s} {"pass" if ok else "FAIL"}', file=stream)
    for line in _timing_lines(obj.get('timing') or {}):
        print(line, file=stream)
    for n, why in (obj.get('controller_faults') or {}).items():
        print(f'fault {n}: {why}; the channel was held at zero torque from then on',
              file=stream)
    for w in obj.get('warnings', []):
        print(f'warning: {w}', file=stream)


def _text(value) -> str:
    return f'{value:.6g}' if isinstance(value, float) else str(value)


def _timing_lines(t: dict) -> list[str]:
    """The timing a recorded HIL run carries (``tvc hil`` measures it), a line per node."""
    lines = []
    c = t.get('controller') or {}
    w = t.get('scenario') or {}
    if w.get('rate_hz'):
        lines.append(f'controller over the scenario: {w["rate_hz"]} Hz ({w["rate_error_pct"]} %), '
                     f'longest gap between commands {w["longest_gap_ms"]} ms')
    if c:
        lines.append(f'controller node, start to end: {c.get("mean_rate_hz")} Hz, period '
                     f'p50/p99/max {c.get("period_p50_us")}/{c.get("period_p99_us")}/'
                     f'{c.get("period_max_us")} us, deadline misses {c.get("deadline_misses")}')
    delays = (t.get('plant') or {}).get('command_delay_samples') or {}
    total = sum(delays.values())
    if total:
        lines.append('age of the command the drive applied: ' + ', '.join(
            f'{k} sample{"" if k == "1" else "s"} {100.0 * v / total:.1f} %'
            for k, v in delays.items()) + ' (tvc sim: always 1)')
    r = t.get('recorder') or {}
    if r:
        lines.append(f'recorder {r.get("messages")} messages, {r.get("drops")} dropped')
    steal = t.get('vm_steal')
    if steal is not None:
        lines.append(f'taken by the host (VM steal) over the scenario: {steal["cpu_ms"]} ms of '
                     f'CPU in {len(steal["bursts"])} bursts')
    return lines


def run_report(bag: str, namespace: str | None = None, spec_lines: tuple = ()) -> dict:
    """The report object of a bag (what ``tvc report --json`` prints); ``namespace``: the rig's
    when the bag holds several (see :func:`tvc_core.recorded_run.read_run`); ``spec_lines`` as
    :func:`report_object`'s."""
    from .recorded_run import read_run
    run = read_run(bag, namespace)
    header = {'source': 'tvc report', 'bag': os.path.abspath(bag)}
    header.update(run.header)
    obj = report_object(header, run.channels, run.header.get('scenario'), spec_lines)
    obj['warnings'] = run.warnings
    obj['_channels'] = run.channels
    return obj


def bag_info(path: str) -> dict:
    """What ``tvc bag info --json`` prints."""
    from .bag import log_time_offset_ns, open_bag
    reader, _ = open_bag(path, nothing_to='recover')
    meta = reader.metadata or {}
    distro = meta.get('ros_distro')
    if distro is None:
        distro = reader.recorded_metadata.get('ros_distro')
    problems = reader.problems
    by_type: dict[str, list[str]] = {}
    for t in reader.topics:
        problem = reader.schema_problem(t.name)
        if problem and not any(p.startswith(f'schema {t.type} has encoding') for p in problems):
            by_type.setdefault(t.type, []).append(problem)
    for found in by_type.values():        # one line per schema, not one per topic
        problems.append(found[0] + (f' (and {len(found) - 1} more topics of that type)'
                                    if len(found) > 1 else ''))
    repair = any('tvc bag reindex' in p for p in problems)
    start, end = reader.start_time_ns, reader.end_time_ns
    bag_dir = reader.bag_dir if reader.bag_dir is not None else reader.path.parent
    offset = log_time_offset_ns(reader)
    return {'bag': str(bag_dir.resolve()), 'files': [p.name for p in reader.paths],
            'size_bytes': sum(p.stat().st_size for p in reader.paths),
            'file_details': [{'path': f.name, 'message_count': f.count, 'start_ns': f.start_ns,
                              'end_ns': f.end_ns, 'size_bytes': (reader.paths[i]).stat().st_size}
                             for i, f in enumerate(reader.file_spans)],
            # log time - the clock of the stamps (simulation time of tvc sim and lockstep bags)
            'log_time_offset_ns': offset,
            'storage_identifier': 'mcap', 'ros_distro': str(distro or ''),
            'duration_ns': 0 if start is None else end - start,
            'start_ns': start, 'end_ns': end, 'message_count': reader.message_count,
            'topics': [{'name': t.name, 'type': t.type,
                        'serialization_format': t.serialization_format,
                        'message_count': t.message_count} for t in reader.topics],
            'offered_qos_profiles': {t.name: t.offered_qos_profiles for t in reader.topics},
            'truncated': reader.truncated, 'metadata_yaml': reader.metadata is not None,
            'problems': problems,
            'warnings': bag_warnings(reader),
            'repair': f'tvc bag reindex {bag_dir}' if repair else None}


def bag_warnings(reader) -> list[str]:
    """What a bag that opens holds that no analysis may take for the rig's own run: messages of
    other senders on the loop's topics (:mod:`tvc_core.senders`)."""
    import json
    from .bag import BagError
    from .recorded_run import CUSTOM_KEY
    from .senders import bag_sender_warnings
    try:
        custom = json.loads(reader.custom_data.get(CUSTOM_KEY) or '{}')
    except ValueError:
        custom = {}
    source = str(custom.get('source', '')) if isinstance(custom, dict) else ''
    try:
        return bag_sender_warnings(reader, source)
    except BagError as exc:
        return [f'the senders of the loop topics could not be read: {exc}']


def stamp_text(ns: int | None) -> str:
    import time
    if ns is None:
        return '-'
    sec, frac = divmod(ns, 1_000_000_000)
    return time.strftime('%b %e %Y %H:%M:%S', time.localtime(sec)) + f'.{frac:09d} ' \
        f'({sec}.{frac:09d})'


def size_text(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    return ''
