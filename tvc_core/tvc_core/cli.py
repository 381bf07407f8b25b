"""The ``tvc`` command: ``tvc sim`` runs the closed loop offline, ``tvc report`` analyses a bag.

Other packages add verbs through the ``tvc.verbs`` entry-point group (``tvc_bringup`` adds
``hil``, ``replay``, ``record`` and ``bag``); each entry point names a function that takes the
argparse sub-parsers and registers its verb, like ros2cli's verb extensions.

Errors in what the user gave (a parameter out of range, a damaged bag) end with one line on
stderr naming the problem and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from importlib import metadata

from .params import ParameterError

__all__ = ['main', 'verb_sim', 'verb_report', 'run_report', 'UserError', 'ros_environment']


class UserError(Exception):
    """A problem in what the user asked for; printed as one line, exit status 2."""


def ros_environment() -> None:
    """Keep DDS discovery on this machine unless the user chose otherwise (SUBNET)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _round(value, digits: int = 6):
    if isinstance(value, float):
        return float(f'{value:.{digits}g}') if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _round(v, digits) for k, v in value.items()}
    return value


def report_object(header: dict, channels: dict, scenario: str | None) -> dict:
    """The JSON object ``tvc sim --json`` and ``tvc report --json`` print."""
    from .metrics import channel_metrics, trace_of_run
    from .spec import check_spec
    obj = dict(header)
    obj['channels'] = {}
    obj['spec'] = {}
    for name, run in channels.items():
        m = channel_metrics(trace_of_run(run))
        m['stop_contacts'] = int(run.stop_hits)
        obj['channels'][name] = _round(m)
        if scenario:
            obj['spec'][name] = check_spec(scenario, m)
    obj['spec_met'] = all(all(v.values()) for v in obj['spec'].values()) if obj['spec'] \
        else None
    return obj


def print_report(obj: dict, stream=sys.stdout) -> None:
    """Human-readable form of :func:`report_object`."""
    head = ', '.join(f'{k} {v}' for k, v in obj.items()
                     if k not in ('channels', 'spec', 'spec_met', 'warnings') and v is not None)
    print(head, file=stream)
    keys = [k for k in next(iter(obj['channels'].values()))
            if k not in ('reference_kind', 'ground_truth')]
    names = list(obj['channels'])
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
    for w in obj.get('warnings', []):
        print(f'warning: {w}', file=stream)


def _load_overrides(path: str, channels: dict) -> dict:
    """Apply a YAML file ``{common: {...}, pitch: {...}, yaw: {...}}`` to the channel configs."""
    import yaml
    from .params import ChannelConfig, from_mapping
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream) or {}
    except OSError as exc:
        raise ParameterError(f'{path}: cannot read: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(data, dict):
        raise ParameterError(f'{path}: expected a mapping with keys common, '
                             + ', '.join(channels))
    unknown = sorted(set(data) - set(channels) - {'common'})
    if unknown:
        raise ParameterError(f'{path}: {unknown[0]}: unknown section; known: common, '
                             + ', '.join(channels))
    out = {}
    for name, cfg in channels.items():
        try:
            cfg = from_mapping(ChannelConfig, data.get('common'), 'common.', cfg)
            out[name] = from_mapping(ChannelConfig, data.get(name), f'{name}.', cfg)
        except ParameterError as exc:
            raise ParameterError(f'{path}: {exc}') from None
    return out


def verb_sim(subparsers) -> None:
    from .scenarios import SCENARIOS
    from .sim import CONTROLLERS
    p = subparsers.add_parser(
        'sim', help='run a scenario closed loop, offline, and print its metrics',
        description='Run one of the paper\'s experiments on both channels offline (plant, '
        'sensors and controller in one process, the same code the ROS nodes run) and print '
        'the metrics. With --out, also write the run as a rosbag2 MCAP bag and figures.')
    p.add_argument('--scenario', choices=SCENARIOS, default='robust')
    p.add_argument('--controller', choices=CONTROLLERS, default='smc',
                   help='smc: the sliding-mode controller (default); smc-sign: the same with '
                   'a sign() switching term; pid: the PID baseline; smc-literal: the law '
                   'exactly as printed in the paper (unstable)')
    p.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                   help='controller and plant sample rate (default 1000)')
    p.add_argument('--sensors', choices=('realistic', 'ideal'), default='realistic')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='simulated time (default: the scenario\'s, 1 s step, 20 s otherwise)')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensor noise')
    p.add_argument('--params', metavar='FILE', help='YAML overrides: {common: ..., pitch: '
                   '..., yaw: ...} with the sections of ChannelConfig')
    p.add_argument('--autopilot-rate', type=float, default=100.0, metavar='HZ',
                   help='rate of the reference samples (default 100)')
    p.add_argument('--substeps', type=int, default=64,
                   help='exact sub-intervals of a sample in which the plant changes region')
    p.add_argument('--out', metavar='DIR', help='write DIR/ as a bag (metadata.yaml, '
                   'DIR_0.mcap) with figures/ and metrics.json')
    p.add_argument('--json', action='store_true', help='print exactly one JSON object')
    p.set_defaults(func=_run_sim)


def _run_sim(args) -> int:
    import dataclasses
    from .scenarios import scenario
    from .sim import simulate
    sc = scenario(args.scenario, args.sensors)
    channels = sc.channels
    if args.params:
        channels = _load_overrides(args.params, channels)
    if args.rate != 1000.0:
        channels = {n: dataclasses.replace(c, sensors=dataclasses.replace(
            c.sensors, rate_hz=max(c.sensors.rate_hz, args.rate)))
            for n, c in channels.items()}
    duration = sc.duration_s if args.duration is None else args.duration
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        result = simulate(channels, controller=args.controller, rate_hz=args.rate,
                          duration_s=duration, seed=args.seed,
                          autopilot_rate_hz=args.autopilot_rate, substeps=args.substeps,
                          literal_gains=sc.literal_gains, scenario=args.scenario)
    header = {'source': 'tvc sim', 'scenario': args.scenario, 'controller': args.controller,
              'rate_hz': args.rate, 'sensors': args.sensors, 'seed': args.seed,
              'duration_s': duration, 'wall_time_s': round(result.wall_time_s, 4)}
    if result.diverged:
        header['diverged'] = result.diverged
    obj = report_object(header, result.channels, args.scenario)
    obj['warnings'] = result.meta['warnings'] + [str(w.message) for w in caught]
    if args.out:
        from .runbag import write_run
        out = os.path.abspath(args.out)
        write_run(result, out, channels)
        from .plots import save_figures
        save_figures(result.channels, os.path.join(out, 'figures'),
                     f'{args.scenario}, {args.controller}:')
        with open(os.path.join(out, 'metrics.json'), 'w', encoding='utf-8') as f:
            json.dump(obj, f, indent=2)
        obj['out'] = out
    if args.json:
        print(json.dumps(obj))
    else:
        print_report(obj)
        if args.out:
            print(f'wrote {obj["out"]}')
    return 0


def verb_report(subparsers) -> None:
    p = subparsers.add_parser(
        'report', help='metrics and figures of a bag (recorded by the suite or by tvc sim)',
        description='Read a bag written by tvc hil, tvc sim --out or ros2 bag record, and print '
        'the same metrics, in the same JSON shape, as tvc sim; with --out, draw the figures.')
    p.add_argument('bag', help='bag directory (or its .mcap file)')
    p.add_argument('--json', action='store_true', help='print exactly one JSON object')
    p.add_argument('--out', metavar='DIR', help='write the figures and metrics.json into DIR')
    p.set_defaults(func=_run_report)


def run_report(bag: str) -> dict:
    """The report object of a bag (what ``tvc report --json`` prints)."""
    from .runbag import read_run
    run = read_run(bag)
    header = {'source': 'tvc report', 'bag': os.path.abspath(bag)}
    header.update(run.header)
    obj = report_object(header, run.channels, run.header.get('scenario'))
    obj['warnings'] = run.warnings
    obj['_channels'] = run.channels
    return obj


def _run_report(args) -> int:
    obj = run_report(args.bag)
    channels = obj.pop('_channels')
    if args.out:
        from .plots import save_figures
        save_figures(channels, args.out, f'{os.path.basename(os.path.abspath(args.bag))}:')
        with open(os.path.join(args.out, 'metrics.json'), 'w', encoding='utf-8') as f:
            json.dump(obj, f, indent=2)
    if args.json:
        print(json.dumps(obj))
    else:
        print_report(obj)
    return 0


def verb_interface(subparsers) -> None:
    p = subparsers.add_parser('interface', help='print the topic contract as a Markdown table')
    p.set_defaults(func=_run_interface)


def _run_interface(args) -> int:
    from .interface import TOPICS
    print('| topic | type | publisher | QoS | rate | units | content |')
    print('|---|---|---|---|---|---|---|')
    for t in TOPICS:
        q = t.qos
        qos = f'{q.reliability}, {q.durability}, depth {q.depth}'
        print(f'| `{t.name}` | {t.type} | {t.publisher} | {qos} | {t.rate} | {t.units} | '
              f'{t.description} |')
    return 0


_BUILTIN = {'sim': verb_sim, 'report': verb_report, 'interface': verb_interface}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='tvc', description='tvc-hil: thrust-vector-control actuator hardware-in-the-loop '
        'suite. Each verb has its own --help.')
    sub = parser.add_subparsers(dest='verb', metavar='VERB')
    sub.required = True
    registered = set()
    for name, register in _BUILTIN.items():
        register(sub)
        registered.add(name)
    for ep in sorted(metadata.entry_points(group='tvc.verbs'), key=lambda e: e.name):
        if ep.name in registered:
            continue
        try:
            ep.load()(sub)
        except ImportError as exc:   # a verb whose package is broken must not break the rest
            print(f'tvc: verb {ep.name!r} unavailable: {exc}', file=sys.stderr)
        registered.add(ep.name)
    return parser


def main(argv: list[str] | None = None) -> int:
    ros_environment()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, UserError) as exc:
        print(f'tvc {args.verb}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                  # e.g. piped into head
        sys.stderr.close()
        return 0
    except Exception as exc:   # noqa: BLE001 - bag errors come from another module
        from . import bag as _bag
        if isinstance(exc, _bag.BagError):
            print(f'tvc {args.verb}: error: {exc}', file=sys.stderr)
            return 2
        raise


if __name__ == '__main__':
    sys.exit(main())
