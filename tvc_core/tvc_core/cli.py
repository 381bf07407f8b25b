"""The ``tvc`` command: ``tvc sim`` runs the closed loop offline, ``tvc report`` analyses a bag.

``tvc bag info``/``tvc bag reindex`` inspect and repair bags. Other packages add verbs through
the ``tvc.verbs`` entry-point group (``tvc_bringup`` adds ``hil``, ``replay``, ``record``,
``params``, ``view`` and ``conformance``; ``tvc_campaign`` adds ``campaign``); each entry point
names a function that takes the argparse sub-parsers and registers its verb, like ros2cli's
verb extensions.

Errors in what the user gave (a parameter out of range, a damaged bag) end with one line on
stderr naming the problem and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from .errors import BagError, UserError
from .options import add_run_options, check_workload, law_name, number, SEED_MAX
from .params import apply_overrides_file, apply_plant_overrides_file, differences, \
    ParameterError
from .report import bag_info, print_report, report_object, run_report, size_text, stamp_text

__all__ = ['main', 'build_parser']


def verb_sim(subparsers) -> None:
    from .controllers import check_name
    p = subparsers.add_parser(
        'sim', help='run a scenario closed loop, offline, and print its metrics',
        description='Run one of the paper\'s experiments on both channels offline (plant, '
        'sensors and controller in one process, the same code the ROS nodes run) and print '
        'the metrics. With --out, also write the run as a rosbag2 MCAP bag and figures.')
    add_run_options(p, law_name(check_name),
                    'smc: the sliding-mode controller (default); '
                    'smc-sign: the same with a sign() switching term; pid: the PID baseline; '
                    'smc-literal: the law exactly as printed in the paper (unstable); or a '
                    "law installed in the tvc.controllers entry-point group (tvc controllers "
                    "lists them), or one named 'module:Class'")
    p.add_argument('--substeps', type=number(int, 2, 4096), default=64,
                   help='exact sub-intervals of a sample in which the plant changes region '
                   '(with effects on, their local error tolerances scale as 64 / N)')
    p.add_argument('--jobs', type=number(int, 1, 1024), default=None, metavar='N',
                   help='processes to step the channels in (they share nothing but the '
                   'clock; the run is the same to the bit); default: one per channel, up to '
                   'the number of CPUs')
    p.add_argument('--out', metavar='DIR', help='write DIR/ as a bag (metadata.yaml, '
                   'DIR_0.mcap) with figures/ and metrics.json')
    _add_spec_line_option(p)
    p.set_defaults(func=_run_sim)


def _add_spec_line_option(p) -> None:
    from .spec import SPEC_OPS
    p.add_argument('--spec-line', action='append', default=[], metavar='"METRIC OP BOUND"',
                   help='judge the run on this line too (repeatable), e.g. '
                   '"hunting_amplitude_deg <= 0" or "settling_time_s < 0.25"; OP one of '
                   + ', '.join(SPEC_OPS) + "; a line on a metric the scenario's spec judges "
                   'replaces its line')


def _spec_lines(args) -> tuple:
    from .spec import parse_spec_line, SpecError
    try:
        return tuple(parse_spec_line(text) for text in args.spec_line)
    except SpecError as exc:
        raise UserError(f'--spec-line: {exc}') from None


def _run_sim(args) -> int:
    import dataclasses
    lines = _spec_lines(args)
    from .scenarios import scenario
    from .sim import simulate
    sc = scenario(args.scenario, args.sensors)
    channels = sc.channels
    if args.params:
        channels = apply_overrides_file(args.params, channels)
    if args.rate != 1000.0:
        channels = {n: dataclasses.replace(c, sensors=dataclasses.replace(
            c.sensors, rate_hz=max(c.sensors.rate_hz, args.rate)))
            for n, c in channels.items()}
    plants = apply_plant_overrides_file(args.plant_params, channels) if args.plant_params \
        else None
    duration = sc.duration_s if args.duration is None else args.duration
    check_workload(duration * args.rate, args.long, f'--duration {duration:g} at --rate '
                   f'{args.rate:g}')
    jobs = min(len(channels), os.cpu_count() or 1) if args.jobs is None else args.jobs
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        # the history of the adaptive parameters only goes into a bag and its figures
        result = simulate(channels, controller=args.controller, rate_hz=args.rate,
                          duration_s=duration, seed=args.seed,
                          autopilot_rate_hz=args.autopilot_rate, substeps=args.substeps,
                          literal_gains=sc.literal_gains, scenario=args.scenario, jobs=jobs,
                          record_adaptive=bool(args.out), plant_configs=plants)
    header = {'source': 'tvc sim', 'scenario': args.scenario, 'controller': args.controller,
              'rate_hz': args.rate, 'sensors': args.sensors, 'seed': args.seed,
              'duration_s': duration, 'wall_time_s': round(result.wall_time_s, 4),
              'processes': result.meta['processes']}
    if plants is not None:
        header['plant_params'] = os.path.abspath(args.plant_params)
        header['plant_differs'] = differences(channels, plants)
    if result.diverged:
        header['diverged'] = result.diverged
    if result.meta['faults']:
        header['controller_faults'] = result.meta['faults']
    obj = report_object(header, result.channels, args.scenario, lines)
    obj['warnings'] = result.meta['warnings'] + [str(w.message) for w in caught]
    if args.out:
        from .recorded_run import write_run
        out = os.path.abspath(args.out)
        write_run(result, out, channels, plants, header.get('plant_params', ''))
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
    p.add_argument('--namespace', metavar='NS', default=None,
                   help="the rig's namespace (tvc hil --namespace), when the bag holds several "
                   "rigs' topics; by default the one its topics show")
    _add_spec_line_option(p)
    p.set_defaults(func=_run_report)


def _run_report(args) -> int:
    ns = None if args.namespace is None else '/' + args.namespace.strip('/')
    obj = run_report(args.bag, '' if ns == '/' else ns, _spec_lines(args))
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


def verb_freqresp(subparsers) -> None:
    from .controllers import check_name
    from .freqresp import DEFAULT_AMPLITUDES_DEG
    from .params import CHANNEL_NAMES
    p = subparsers.add_parser(
        'freqresp', help='closed-loop frequency response (Bode) from sine dwells, offline',
        description='Measure the closed-loop response of the nozzle angle to its reference '
        'from sine dwells (tvc sim\'s plant and controller, the sine scenario\'s actuator: '
        'Bn = 5 N m/rad, no dead-zone) at each frequency and amplitude; print the -3 dB '
        'bandwidth, the -90 deg phase frequency, the resonance peak and the points. With '
        '--out, also write bode.png and freqresp.json.')
    p.add_argument('--controller', type=law_name(check_name), default='smc',
                   help="the law, named as tvc sim's --controller (tvc controllers lists them)")
    p.add_argument('--sensors', choices=('realistic', 'ideal'), default='realistic')
    p.add_argument('--params', metavar='FILE', help='YAML overrides, as tvc sim --params')
    p.add_argument('--plant-params', metavar='FILE', help='the true plant, as tvc sim '
                   '--plant-params (config/plant-realistic.yaml, say)')
    p.add_argument('--amplitudes', type=number(float, 1e-4, 8.0, unit='deg'), nargs='+',
                   default=list(DEFAULT_AMPLITUDES_DEG), metavar='DEG',
                   help='dwell amplitudes (default 0.1 1)')
    p.add_argument('--frequencies', type=number(float, 0.01, 400.0, unit='Hz'), nargs='+',
                   default=None, metavar='HZ',
                   help='dwell frequencies (default 24, log-spaced from 0.5 to 100 Hz)')
    p.add_argument('--channel', choices=CHANNEL_NAMES, default='pitch',
                   help='the channel measured (both run the dwell)')
    p.add_argument('--rate', type=number(float, 100.0, 100000.0, unit='Hz'), default=1000.0,
                   metavar='HZ', help='loop rate (default 1000); the reference is sampled at '
                   'it')
    p.add_argument('--seed', type=number(int, 0, SEED_MAX), default=0,
                   help='seed of the sensor noise')
    p.add_argument('--json', action='store_true', help='print exactly one JSON object')
    p.add_argument('--out', metavar='DIR', help='write DIR/bode.png and DIR/freqresp.json')
    p.add_argument('--bag', metavar='BAG', help='instead of simulating: the one dwell a '
                   'recorded sine run holds (tvc hil --scenario sine, a --params file setting '
                   'the period and amplitude), per channel')
    p.add_argument('--namespace', metavar='NS', default=None,
                   help="with --bag: the rig's namespace, as tvc report's")
    p.set_defaults(func=_run_freqresp)


def _run_freqresp_bag(args) -> int:
    from .freqresp import dwell_of_run
    from .recorded_run import read_run
    ns = None if args.namespace is None else '/' + args.namespace.strip('/')
    run = read_run(args.bag, '' if ns == '/' else ns)
    points = {}
    for name, ch in run.channels.items():
        try:
            pt = dwell_of_run(ch.t, ch.ref[:, 0], ch.state[:, 2])
        except ValueError as exc:
            raise UserError(f'{args.bag}: {name}: {exc}') from None
        points[name] = {'frequency_hz': pt.frequency_hz, 'amplitude_deg': pt.amplitude_deg,
                        'magnitude_db': pt.magnitude_db, 'phase_deg': pt.phase_deg}
    obj = {'source': 'tvc freqresp', 'bag': os.path.abspath(args.bag),
           'ground_truth': run.header.get('ground_truth'), 'points': points,
           'warnings': run.warnings}
    if args.json:
        print(json.dumps(obj))
        return 0
    for name, pt in points.items():
        print(f'{name}: {pt["frequency_hz"]:.4g} Hz, {pt["amplitude_deg"]:.4g} deg: '
              f'|G| {pt["magnitude_db"]:.3f} dB, phase {pt["phase_deg"]:.2f} deg')
    for w in run.warnings:
        print(f'warning: {w}')
    return 0


def _run_freqresp(args) -> int:
    if args.bag:
        return _run_freqresp_bag(args)
    from .freqresp import DEFAULT_FREQUENCIES_HZ, measure_frequency_response
    from .scenarios import scenario
    sc = scenario('sine', args.sensors)
    channels = sc.channels
    if args.params:
        channels = apply_overrides_file(args.params, channels)
    plants = apply_plant_overrides_file(args.plant_params, channels) if args.plant_params \
        else None
    freqs = tuple(sorted(set(args.frequencies or DEFAULT_FREQUENCIES_HZ)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        responses = measure_frequency_response(
            channels, controller=args.controller, plant_configs=plants, frequencies_hz=freqs,
            amplitudes_deg=tuple(args.amplitudes), channel=args.channel, rate_hz=args.rate,
            seed=args.seed, literal_gains=sc.literal_gains)
    obj = {'source': 'tvc freqresp', 'controller': args.controller, 'sensors': args.sensors,
           'channel': args.channel, 'rate_hz': args.rate, 'seed': args.seed,
           'params': os.path.abspath(args.params) if args.params else None,
           'plant_params': os.path.abspath(args.plant_params) if args.plant_params else None,
           'responses': [r.as_dict() for r in responses],
           'warnings': sorted({str(w.message) for w in caught})}
    if args.out:
        from .plots import save_bode
        os.makedirs(args.out, exist_ok=True)
        plant = os.path.basename(args.plant_params) if args.plant_params else "paper's plant"
        obj['figure'] = save_bode(
            [(f'{r.amplitude_deg:g} deg', r) for r in responses],
            os.path.join(os.path.abspath(args.out), 'bode.png'),
            f'{args.controller}, {plant}, {args.sensors} sensors: nozzle angle / reference')
        with open(os.path.join(args.out, 'freqresp.json'), 'w', encoding='utf-8') as f:
            json.dump(obj, f, indent=2)
    if args.json:
        print(json.dumps(obj))
        return 0
    for r in responses:
        def hz(v):
            return '-' if v is None else f'{v:.3g} Hz'
        print(f'amplitude {r.amplitude_deg:g} deg: -3 dB bandwidth {hz(r.bandwidth_hz)}, '
              f'-90 deg phase at {hz(r.phase_90_hz)}, resonance peak '
              f'{r.resonance_peak_db:.2f} dB at {r.resonance_hz:.3g} Hz')
        print(f'  {"f [Hz]":>9s} {"|G| [dB]":>9s} {"phase [deg]":>12s} {"saturated [%]":>14s}')
        for f, m, ph, sat in zip(r.frequency_hz, r.magnitude_db, r.phase_deg,
                                 r.saturated_pct):
            print(f'  {f:9.4g} {m:9.3f} {ph:12.2f} {sat:14.1f}')
    if args.out:
        print(f'wrote {obj["figure"]}')
    return 0


def verb_controllers(subparsers) -> None:
    p = subparsers.add_parser(
        'controllers', help='list the control laws a controller may be named by',
        description='List the built-in control laws and those installed in the '
        'tvc.controllers entry-point group, with the class each names and its parameter '
        "section. A law not installed is named 'module:Class'; --check NAME builds it on the "
        'robust scenario to show it keeps the interface.')
    p.add_argument('--check', metavar='LAW', help='resolve and build LAW (a name or '
                   "'module:Class'), or say in one line why not")
    p.add_argument('--json', action='store_true', help='print exactly one JSON object')
    p.set_defaults(func=_run_controllers)


def _run_controllers(args) -> int:
    from .controllers import available_laws, make_controller, resolve
    from .scenarios import scenario
    laws = {}
    names = list(available_laws().items())
    if args.check:
        names = [(args.check, None)]
    for name, where in names:
        try:
            cls = resolve(name)
            if args.check:
                make_controller(name, scenario('robust').channels['pitch'], 1e-3)
            laws[name] = {'class': where or f'{cls.__module__}:{cls.__qualname__}',
                          'params_section': cls.params_section, 'hil': name != 'smc-literal'}
        except UserError as exc:
            if args.check:
                raise
            laws[name] = {'class': where, 'error': str(exc)}
    if args.json:
        print(json.dumps({'controllers': laws}))
        return 0
    for name, d in laws.items():
        text = d.get('error') or (d['class'] + (f", section {d['params_section']}"
                                                if d['params_section'] else ''))
        print(f'{name:14s} {text}' + ('' if d.get('hil', True) else ' (offline only)'))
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


def verb_bag(subparsers) -> None:
    p = subparsers.add_parser(
        'bag', help='inspect a bag (info) or repair it (reindex); no ROS needed',
        description='Inspect or repair a rosbag2 (mcap) bag without ROS: info prints what '
        'ros2 bag info does, plus whether the MCAP was cut short and what else is wrong; '
        'reindex rebuilds metadata.yaml and repairs a cut-short MCAP from its complete chunks.')
    sub = p.add_subparsers(dest='bag_command', metavar='COMMAND')
    sub.required = True
    info = sub.add_parser('info', help='topics, types, counts, times, damage of a bag',
                          description='Print the files, size, duration, start and end time, '
                          'message count and topics of a bag (like ros2 bag info), whether the '
                          'MCAP was cut short, and any problem found. Exit status 0 when the '
                          'bag opens, even with problems; 2 when it cannot be read at all.')
    info.add_argument('bag', help='bag directory (or its .mcap file)')
    info.add_argument('--json', action='store_true', help='print exactly one JSON object')
    info.add_argument('-t', '--topic-name', action='store_true',
                      help='only the topic names, one a line (as ros2 bag info -t)')
    info.add_argument('-v', '--verbose', action='store_true',
                      help="also each file (count, times, size) and each topic's offered QoS")
    info.set_defaults(func=_run_bag_info)
    reindex = sub.add_parser('reindex', help='rebuild metadata.yaml, repair a cut-short MCAP',
                             description='Rebuild metadata.yaml from the MCAP. A cut-short MCAP '
                             '(a killed recorder) is first rewritten from its complete chunks '
                             'with a proper summary; the original is kept as '
                             '<name>.mcap.damaged.')
    reindex.add_argument('bag', help='bag directory (or its .mcap file)')
    reindex.set_defaults(func=_run_bag_reindex)


def _run_bag_info(args) -> int:
    obj = bag_info(args.bag)
    if args.json:
        print(json.dumps(obj))
        return 0
    if args.topic_name:
        for t in obj['topics']:
            print(t['name'])
        return 0
    rows = [('Files', ', '.join(obj['files'])), ('Bag size', size_text(obj['size_bytes'])),
            ('Storage id', obj['storage_identifier']), ('ROS Distro', obj['ros_distro'] or '-'),
            ('Duration', f'{obj["duration_ns"] / 1e9:.9f}s'),
            ('Start', stamp_text(obj['start_ns'])), ('End', stamp_text(obj['end_ns'])),
            ('Messages', str(obj['message_count']))]
    offset = obj['log_time_offset_ns']
    if offset and obj['start_ns'] is not None:
        rows.insert(6, ('Stamps start', f'{_seconds(obj["start_ns"] - offset)} s of simulation '
                        f'time (log time = stamp + {_seconds(offset)} s, the wall clock at 0)'))
    for row in rows:
        print(f'{row[0] + ":":19s}{row[1]}')
    width = max([len(t['name']) for t in obj['topics']] + [0])
    lines = [f'Topic: {t["name"]:{width}s} | Type: {t["type"]} | Count: {t["message_count"]} | '
             f'Serialization Format: {t["serialization_format"]}' for t in obj['topics']]
    print(f'{"Topic information:":19s}' + ('\n' + ' ' * 19).join(lines or ['none']))
    if args.verbose:
        files = [f'{f["path"]} | Count: {f["message_count"]} | Start: '
                 f'{stamp_text(f["start_ns"])} | End: {stamp_text(f["end_ns"])} | Size: '
                 f'{size_text(f["size_bytes"])}' for f in obj['file_details']]
        print(f'{"File information:":19s}' + ('\n' + ' ' * 19).join(files))
        qos = [f'{t["name"]}: ' + ('; '.join(
            f'{p.get("reliability")}, {p.get("durability")}, {p.get("history")} '
            f'{p.get("depth")}' for p in _profiles(obj['offered_qos_profiles'][t['name']]))
            or 'none') for t in obj['topics']]
        print(f'{"Offered QoS:":19s}' + ('\n' + ' ' * 19).join(qos or ['none']))
    print(f'{"Truncated:":19s}' + ('yes (cut short: the data up to the last complete '
                                   'chunk reads)' if obj['truncated'] else 'no'))
    print(f'{"metadata.yaml:":19s}' + ('present' if obj['metadata_yaml'] else 'missing'))
    print(f'{"Problems:":19s}' + ('\n' + ' ' * 19).join(obj['problems'] or ['none']))
    print(f'{"Warnings:":19s}' + ('\n' + ' ' * 19).join(obj['warnings'] or ['none']))
    if obj['repair']:
        print(f'{"Repair:":19s}{obj["repair"]}')
    return 0


def _seconds(ns: int) -> str:
    sign, ns = ('-' if ns < 0 else ''), abs(ns)
    return f'{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'


def _profiles(text: str) -> list[dict]:
    """The offered QoS profiles of a channel's YAML string ([] when it does not parse)."""
    import yaml
    try:
        loaded = yaml.safe_load(text or '[]')
    except yaml.YAMLError:
        return []
    return [p for p in loaded if isinstance(p, dict)] if isinstance(loaded, list) else []


def _run_bag_reindex(args) -> int:
    from .bag import reindex
    from .bag import open_bag
    reader, _ = open_bag(args.bag)
    mcap = reader.path
    bag_dir = reader.bag_dir if reader.bag_dir is not None else mcap.parent
    meta_path = bag_dir / 'metadata.yaml'
    old = meta_path.read_text(encoding='utf-8') if meta_path.is_file() else None

    def damaged():
        return {k for p in reader.paths for k in p.parent.glob(p.name + '.damaged*')}
    kept_before = damaged()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        info = reindex(args.bag)
    for w in caught:
        print(f'warning: {w.message}', file=sys.stderr)
    if reader.truncated:
        kept = sorted(damaged() - kept_before)
        print(f'repaired {mcap} (cut short): rewrote the {info["message_count"]} messages of '
              'its complete chunks with a summary'
              + (f'; the damaged original is kept as {kept[-1].name}' if kept else ''))
        if not info['message_count']:
            print('warning: no chunk was complete: the repaired bag holds no message',
                  file=sys.stderr)
    new = meta_path.read_text(encoding='utf-8')
    state = 'it was missing' if old is None else 'unchanged' if old == new \
        else 'it disagreed with the MCAP'
    print(f'wrote {meta_path}: {info["message_count"]} messages on '
          f'{len(info["topics_with_message_count"])} topics, '
          f'{info["duration"]["nanoseconds"] / 1e9:.9g} s ({state})')
    return 0


_BUILTIN = {'sim': verb_sim, 'report': verb_report, 'freqresp': verb_freqresp,
            'interface': verb_interface, 'bag': verb_bag, 'controllers': verb_controllers}


class _Parser(argparse.ArgumentParser):
    """Refuses bad options with one line (and where to look), not the usage block."""

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def build_parser(entry_points: bool = True, verb: str | None = None) -> argparse.ArgumentParser:
    """The ``tvc`` parser with the built-in verbs and, if ``entry_points``, those of the
    installed packages (``tvc.verbs``): only ``verb``'s when it is one of them (importing the
    others and what they import is start-up time the verb asked for need not pay)."""
    parser = _Parser(
        prog='tvc', description='tvc-hil: thrust-vector-control actuator hardware-in-the-loop '
        'suite. Each verb has its own --help.')
    sub = parser.add_subparsers(dest='verb', metavar='VERB')
    sub.required = True
    registered = set()
    for name, register in _BUILTIN.items():
        register(sub)
        registered.add(name)
    if not entry_points:
        return parser
    from importlib import metadata
    installed = sorted(metadata.entry_points(group='tvc.verbs'), key=lambda e: e.name)
    if any(ep.name == verb for ep in installed):
        installed = [ep for ep in installed if ep.name == verb]
    for ep in installed:
        if ep.name in registered:
            continue
        try:
            ep.load()(sub)
        except ImportError as exc:   # a verb whose package is broken must not break the rest
            print(f'tvc: verb {ep.name!r} unavailable: {exc}', file=sys.stderr)
        registered.add(ep.name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = next((a for a in argv if not a.startswith('-')), None)
    parser = build_parser(entry_points=verb not in _BUILTIN, verb=verb)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, UserError, BagError) as exc:
        print(f'tvc {args.verb}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                  # e.g. piped into head
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())
