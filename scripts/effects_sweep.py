#!/usr/bin/env python3
"""Where each controller breaks: each EMA effect alone on the paper's plant, swept.

    .venv/bin/python scripts/effects_sweep.py [--out docs/figures] [--jobs 2] [--json FILE]

For each effect of the plant's ``effects`` section (tvc_core.params.EffectsParams), over values
from harmless to past failure, it runs the three scenarios with SMC and PID
(``tvc_core.sim.simulate``, the pitch channel, seed 0, realistic sensors) on the paper's plant
with that effect alone on, checks the specification (``tvc_core.spec``) and prints, per effect
and controller, the first value at which each scenario misses it, with the line it misses. The
figure (``effects_sweep.png``) draws the worst spec ratio of each run -- each line's metric over
its bound, the largest of the scenario's lines; above 1 the specification is missed -- against
the effect's value. It also runs SMC and PID on the realistic plant
(``config/plant-realistic.yaml``) on the three scenarios. ``--json`` writes every run. The
tables, the run count and the time go to a dated measurement file,
docs/measurements/effects-sweep-DATE.md and .json (``--no-record``: not).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import sys
import time

import measurements

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REALISTIC = os.path.join(ROOT, 'config', 'plant-realistic.yaml')
SCENARIOS = ('step', 'sine', 'robust')
CONTROLLERS = ('smc', 'pid')

# (effects key, axis label, values from harmless to severe, other effects set with it)
SWEEPS = (
    ('current_loop_bandwidth_hz', 'current-loop bandwidth [Hz]',
     (2000.0, 1000.0, 500.0, 200.0, 100.0, 50.0, 20.0, 10.0, 5.0, 3.0), {}),
    ('voltage_limit_v', 'drive voltage limit [V] (1 kHz current loop)',
     (48.0, 28.0, 20.0, 16.0, 12.0, 10.0, 8.0, 6.0), {'current_loop_bandwidth_hz': 1000.0}),
    ('torque_constant_scale', 'torque constant, true / nominal',
     (1.0, 0.95, 0.9, 0.85, 0.8, 0.7, 0.6, 0.5), {}),
    ('coulomb_friction_nm', 'Coulomb friction at the motor [N m] (static 1.5x)',
     (0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2), {}),
    ('backlash_rad', 'gear backlash at its output [rad]',
     (1e-3, 3e-3, 0.01, 0.03, 0.1, 0.2, 0.3, 0.5), {}),
    ('gear_stiffness_nm_per_rad', 'gear contact stiffness [N m/rad]',
     (1e5, 1e4, 1e3, 300.0, 100.0, 30.0, 10.0, 3.0), {}),
    ('flexseal_hysteresis_nm', 'flexseal hysteresis torque [N m] (Dahl, 0.1 deg)',
     (1.0, 3.0, 10.0, 20.0, 30.0, 50.0, 100.0), {}),
)
LOG_AXES = {'current_loop_bandwidth_hz', 'coulomb_friction_nm', 'backlash_rad',
            'gear_stiffness_nm_per_rad', 'flexseal_hysteresis_nm'}


def effects_of(key: str, value: float, extra: dict):
    from tvc_core.params import EffectsParams, from_mapping
    changes = dict(extra, **{key: value})
    if key == 'flexseal_hysteresis_nm':     # the loop closes within 0.1 deg, as in the file
        changes['flexseal_hysteresis_stiffness_nm_per_rad'] = value / math.radians(0.1)
    return from_mapping(EffectsParams, changes)


def run_one(task: tuple) -> dict:
    """One closed-loop run; its metrics, spec verdicts and worst spec ratio."""
    from tvc_core.metrics import channel_metrics, trace_of_run
    from tvc_core.params import apply_overrides_file
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    from tvc_core.spec import SPECS, check_spec
    sweep, value, name, controller = task
    sc = scenario(name)
    if sweep == 'realistic':
        cfg = apply_overrides_file(REALISTIC, sc.channels)['pitch']
    else:
        key, _, _, extra = next(s for s in SWEEPS if s[0] == sweep)
        cfg = dataclasses.replace(sc.channels['pitch'], effects=effects_of(key, value, extra))
    t0 = time.perf_counter()
    result = simulate({'pitch': cfg}, controller=controller, duration_s=sc.duration_s,
                      literal_gains=sc.literal_gains, scenario=name)
    m = channel_metrics(trace_of_run(result.channels['pitch']))
    verdict = check_spec(name, m)
    ratios = {f'{k} {op} {bound:g}': (math.inf if m.get(k) is None else m[k] / bound)
              for k, op, bound in SPECS[name]}
    return {'sweep': sweep, 'value': value, 'scenario': name, 'controller': controller,
            'metrics': m, 'spec': verdict, 'spec_met': all(verdict.values()),
            'worst_ratio': max(ratios.values()), 'worst_line': max(ratios, key=ratios.get),
            'diverged': result.diverged, 'wall_s': time.perf_counter() - t0}


def tasks() -> list:
    out = [('realistic', 0.0, s, c) for s in SCENARIOS for c in CONTROLLERS]
    for key, _, values, _ in SWEEPS:
        out += [(key, v, s, c) for v in values for s in SCENARIOS for c in CONTROLLERS]
    return out


def first_failures(results: list) -> list:
    """Rows (effect, controller, scenario, first failing value or None, line missed)."""
    rows = []
    for key, _, values, _ in SWEEPS:
        for c in CONTROLLERS:
            for s in SCENARIOS:
                runs = {r['value']: r for r in results
                        if (r['sweep'], r['controller'], r['scenario']) == (key, c, s)}
                fail = next((v for v in values if not runs[v]['spec_met']), None)
                rows.append((key, c, s, fail, runs[fail]['worst_line'] if fail is not None
                             else ''))
    return rows


def markdown(results: list) -> str:
    lines = ['| plant | scenario | controller | settling [s] | overshoot [%] | ss error [%] | '
             'max err [deg] | RMS err after 2 s [deg] | peak torque [N m] | spec met |',
             '|---|---|---|---|---|---|---|---|---|---|']

    def fmt(v):
        return '-' if v is None else f'{v:.3g}'
    for r in results:
        if r['sweep'] != 'realistic':
            continue
        m = r['metrics']
        lines.append(f"| realistic | {r['scenario']} | {r['controller']} | "
                     + ' | '.join(fmt(m.get(k)) for k in (
                         'settling_time_s', 'overshoot_pct', 'steady_state_error_pct',
                         'max_abs_error_deg', 'rms_error_after_2s_deg', 'peak_torque_nm'))
                     + f" | {'yes' if r['spec_met'] else 'no: ' + r['worst_line']} |")
    lines += ['', '| effect (alone) | controller | ' + ' | '.join(
        f'{s}: first value that misses' for s in SCENARIOS) + ' |',
        '|---|---|' + '---|' * len(SCENARIOS)]
    rows = first_failures(results)
    for key, _, values, _ in SWEEPS:
        for c in CONTROLLERS:
            cells = []
            for s in SCENARIOS:
                _, _, _, fail, line = next(r for r in rows if r[:3] == (key, c, s))
                cells.append(f'none up to {values[-1]:g}' if fail is None
                             else f'{fail:g} ({line.split()[0]})')
            lines.append(f'| {key} | {c} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def figure(results: list, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(4, 2, figsize=(11, 13))
    colours = {'step': 'tab:blue', 'sine': 'tab:green', 'robust': 'tab:red'}
    for ax, (key, label, values, _) in zip(axes.flat, SWEEPS):
        for s in SCENARIOS:
            for c, style in zip(CONTROLLERS, ('-', '--')):
                runs = {r['value']: r for r in results
                        if (r['sweep'], r['scenario'], r['controller']) == (key, s, c)}
                ratio = [min(runs[v]['worst_ratio'], 1e3) for v in values]
                ax.plot(values, ratio, style, marker='o', ms=3, color=colours[s],
                        label=f'{s}, {c}')
        ax.axhline(1.0, color='k', lw=0.8)
        ax.set_yscale('log')
        if key in LOG_AXES:
            ax.set_xscale('log')
        if values[0] > values[-1]:
            ax.invert_xaxis()            # severity grows to the right
        ax.set_xlabel(label)
        ax.set_ylabel('worst spec ratio (>1 misses)')
        ax.grid(True, which='both', alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    axes.flat[-1].axis('off')
    fig.suptitle('Each EMA effect alone on the paper\'s plant: SMC (solid), PID (dashed)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default=os.path.join(ROOT, 'docs', 'figures'),
                    help='directory of the figure')
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    ap.add_argument('--json', metavar='FILE', help='write every run as JSON')
    ap.add_argument('--no-record', action='store_true', help='do not write the dated '
                    'measurement files docs/measurements/effects-sweep-DATE.md and .json')
    args = ap.parse_args()
    started = measurements.start()
    work = tasks()
    t0 = time.perf_counter()
    with multiprocessing.get_context('fork').Pool(args.jobs) as pool:
        results = []
        for i, r in enumerate(pool.imap_unordered(run_one, work), 1):
            results.append(r)
            print(f'\r{i}/{len(work)} runs, {time.perf_counter() - t0:.0f} s', end='',
                  file=sys.stderr, flush=True)
    print(file=sys.stderr)
    order = {t: i for i, t in enumerate(work)}
    results.sort(key=lambda r: order[(r['sweep'], r['value'], r['scenario'], r['controller'])])
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(results, f, indent=1, default=float)
    os.makedirs(args.out, exist_ok=True)
    figure(results, os.path.join(args.out, 'effects_sweep.png'))
    tables = markdown(results)
    print(tables)
    took = f'{len(work)} runs in {time.perf_counter() - t0:.0f} s with {args.jobs} processes'
    print(f'\n{took}', file=sys.stderr)
    if not args.no_record:
        measurements.record('effects-sweep', started, {
            'runs': len(work), 'jobs': args.jobs, 'first_failures': first_failures(results),
            'results': results}, f'{took}; the figure: `{os.path.relpath(args.out, ROOT)}/'
            f'effects_sweep.png`.\n\n{tables}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
