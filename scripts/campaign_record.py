#!/usr/bin/env python3
"""A campaign's figures for the docs: runs ``tvc campaign`` and writes its summary to a dated
measurement file, optionally copying its figures to docs/figures.

    .venv/bin/python scripts/campaign_record.py campaigns/robust-dispersion.yaml \\
        --figures-prefix campaign_
    .venv/bin/python scripts/campaign_record.py campaigns/realistic-effects.yaml \\
        --params config/smc-realistic-ema.yaml

The measurement file, docs/measurements/campaign-<spec>[-<params>]-DATE.md and .json, holds
per controller the pass rate, the pass rate of every line of the specification, the
percentiles of the headline metrics, the worst runs with the command that reproduces each (DIR
standing for the campaign's directory: ``tvc campaign SPEC --out DIR`` writes the same plants),
the dispersed parameters, and the wall and CPU time of the command. ``--figures-prefix P``
copies every figure the campaign drew (``figures/NAME.png``) to ``docs/figures/PNAME.png``.
The results of a campaign depend on the code alone (the draws on the seed and the run index);
its time on the machine.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import measurements

ROOT = Path(__file__).resolve().parents[1]


def markdown(summary: dict, wall_s: float, cpu_s: float) -> str:
    c = summary['campaign']
    spec = os.path.relpath(os.path.abspath(c['spec']), ROOT)
    out = [f'`tvc campaign` of `{spec}`: scenario {c["scenario"]}, '
           f'{c["runs_done"]} runs x {", ".join(c["controllers"])}, seed {c["seed"]}, '
           f'{c["duration_s"]:g} s, {c["sensors"]} sensors; {wall_s:.0f} s of wall time and '
           f'{cpu_s:.0f} s of CPU for the whole command on {c.get("workers", 1)} worker(s).', '',
           '## Dispersed', '']
    out += [f'* `{key}`: {text}' for key, text in summary['dispersed'].items()]
    ctrls = summary['controllers']
    names = list(ctrls)
    out += ['', '## Results', '', '| | ' + ' | '.join(n.upper() for n in names) + ' |',
            '|---|' + '---|' * len(names)]
    out.append('| specification met | ' + ' | '.join(
        f'{100 * ctrls[n]["pass_rate"]:.4g} % ({ctrls[n]["passed"]} of {ctrls[n]["runs"]})'
        for n in names) + ' |')
    for line in ctrls[names[0]]['spec_lines']:
        out.append(f'| {line} | ' + ' | '.join(
            f'{100 * ctrls[n]["spec_lines"][line]:.4g} %' for n in names) + ' |')
    for metric in ctrls[names[0]]['metrics']:
        ps = [ctrls[n]['metrics'][metric] for n in names]
        keys = [k for k in ps[0] if k != 'undefined']
        out.append(f'| {metric} {" / ".join(keys)} | ' + ' | '.join(
            ' / '.join(measurements.fmt(p[k]) for k in keys)
            + (f' ({p["undefined"]} undefined)' if p.get('undefined') else '') for p in ps)
            + ' |')
    engines = [measurements.fmt(ctrls[n]['engines']) for n in names]
    out.append('| engines | ' + ' | '.join(engines) + ' |')
    for n in names:
        out += ['', f'## The worst runs of {n.upper()}', '']
        for w in ctrls[n]['worst']:
            state = 'pass' if w['pass'] else 'fails ' + ', '.join(w['failed'])
            plant = ', '.join(f'{k.split(".")[-1]} ({k.split(".")[0]}) {measurements.fmt(v)}'
                              for k, v in w['plant'].items())
            out.append(f'* run {w["run"]}: {state}; max error '
                       f'{measurements.fmt(w["max_abs_error_deg"])} deg; {plant}.  \n'
                       f'  `{w["command"]}`')
    return '\n'.join(out) + '\n'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('spec', help='the campaign spec (campaigns/*.yaml)')
    ap.add_argument('--params', metavar='FILE', help='passed on to tvc campaign --params')
    ap.add_argument('--runs', type=int, help='passed on to tvc campaign --runs')
    ap.add_argument('--controllers', metavar='LAWS',
                    help='passed on to tvc campaign --controllers')
    ap.add_argument('--figures-prefix', metavar='P',
                    help='copy figures/NAME.png to docs/figures/PNAME.png')
    args = ap.parse_args()
    started = measurements.start()
    name = 'campaign-' + Path(args.spec).stem
    if args.params:
        name += '-' + Path(args.params).stem
    if args.controllers:
        name += '-' + args.controllers.replace(',', '-').replace(':', '.')
    tvc = Path(sys.executable).with_name('tvc')
    with tempfile.TemporaryDirectory(prefix='tvc-campaign-record-') as tmp:
        out = os.path.join(tmp, 'campaign')
        command = [str(tvc), 'campaign', args.spec, '--out', out, '--json']
        command += ['--params', args.params] if args.params else []
        command += ['--runs', str(args.runs)] if args.runs else []
        command += ['--controllers', args.controllers] if args.controllers else []
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            print(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else
                  f'tvc campaign exited {proc.returncode}', file=sys.stderr)
            return proc.returncode
        cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
        summary = json.loads(proc.stdout)
        summary['campaign'].pop('out', None)            # a temporary directory
        summary.pop('files', None)
        for ctrl in summary['controllers'].values():    # the commands name the run's own files
            for w in ctrl['worst']:
                w['command'] = w['command'].replace(out, 'DIR')
        if args.figures_prefix:
            for figure in sorted(Path(out, 'figures').glob('*.png')):
                dest = ROOT / 'docs' / 'figures' / f'{args.figures_prefix}{figure.name}'
                shutil.copyfile(figure, dest)
                print(f'wrote {dest.relative_to(ROOT)}', file=sys.stderr)
        measurements.record(name, started, {'summary': summary, 'command_wall_s': wall,
                                            'command_cpu_s': cpu}, markdown(summary, wall, cpu))
    return 0


if __name__ == '__main__':
    sys.exit(main())
