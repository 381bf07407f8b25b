"""A campaign's summary: pass rates per controller and per line of the specification,
percentiles of the headline metrics, the worst runs with their plants and commands."""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from .runs import HEADLINE_METRICS
from .spec import CampaignSpec

__all__ = ['summarize', 'print_summary', 'PERCENTILES', 'WORST_RUNS']

PERCENTILES = (50, 90, 99)
WORST_RUNS = 5


def _percentiles(values: list) -> dict:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    out = {f'p{p}': (float(np.percentile(finite, p)) if finite else None) for p in PERCENTILES}
    out['max'] = max(finite) if finite else None
    out['undefined'] = len(values) - len(finite)     # e.g. never settled
    return out


def summarize(spec: CampaignSpec, table, out: str = '') -> dict:
    """The campaign's summary from its table: pass rates per controller and per spec line,
    percentiles of the headline metrics, the worst runs with their plants and commands."""
    rows = table.to_pylist() if hasattr(table, 'to_pylist') else list(table)
    lines = [c[len('spec.'):] for c in (rows[0] if rows else {}) if c.startswith('spec.')]
    controllers = {}
    for ctrl in spec.controllers:
        mine = [r for r in rows if r['controller'] == ctrl]
        n = len(mine)
        worst = sorted(mine, key=lambda r: (r['pass'], -(r['max_abs_error_deg'] or math.inf)))
        controllers[ctrl] = {
            'runs': n, 'passed': sum(r['pass'] for r in mine),
            'pass_rate': (sum(r['pass'] for r in mine) / n) if n else None,
            'spec_lines': {line: sum(r[f'spec.{line}'] for r in mine) / n if n else None
                           for line in lines},
            'metrics': {m: _percentiles([r[m] for r in mine]) for m in HEADLINE_METRICS},
            'engines': {e: sum(r['engine'] == e for r in mine)
                        for e in sorted({r['engine'] for r in mine})},
            'worst': [{'run': r['run'], 'pass': r['pass'],
                       'failed': [line for line in lines if not r[f'spec.{line}']],
                       **{m: r[m] for m in HEADLINE_METRICS},
                       'plant': {d.key: r[d.key] for d in spec.dispersions},
                       'command': r.get('command', '')} for r in worst[:WORST_RUNS]]}
    return {'campaign': {'spec': spec.source, 'scenario': spec.scenario,
                         'controllers': list(spec.controllers), 'runs': spec.runs,
                         'runs_done': len({r['run'] for r in rows}), 'seed': spec.seed,
                         'duration_s': spec.run_duration_s, 'sensors': spec.sensors,
                         'out': out},
            'dispersed': {d.key: d.describe() for d in spec.dispersions},
            'controllers': controllers,
            'files': {'table': os.path.join(out, 'runs.parquet'),
                      'summary': os.path.join(out, 'summary.json'),
                      'error_envelope': os.path.join(out, 'error_envelope.npz'),
                      'plants': os.path.join(out, 'runs')}}


def print_summary(summary: dict, stream=None) -> None:
    """The human-readable form of :func:`summarize`."""
    stream = stream or sys.stdout
    c = summary['campaign']
    rate = f', {c["runs_per_s"]} runs/s' if c.get('runs_per_s') else ''
    workers = c.get('workers', 1)
    print(f'campaign {c["scenario"]}: {c["runs_done"]} runs x {", ".join(c["controllers"])}, '
          f'seed {c["seed"]}; {c.get("runs_this_time", 0)} of them run now, in '
          f'{c.get("wall_time_s", 0):.1f} s on {workers} worker{"s" if workers > 1 else ""}'
          f'{rate}', file=stream)
    for key, text in summary['dispersed'].items():
        print(f'  dispersed {key}: {text}', file=stream)

    def cell(p: dict) -> str:
        return '/'.join('-' if p[k] is None else f'{p[k]:.4g}' for k in ('p50', 'p99', 'max'))
    print(f'{"controller":12s}{"pass":>8s}  ' + '  '.join(
        f'{m + " p50/p99/max":>34s}' for m in HEADLINE_METRICS), file=stream)
    for name, s in summary['controllers'].items():
        rate = '-' if s['pass_rate'] is None else f'{100.0 * s["pass_rate"]:.1f} %'
        cells = '  '.join(f'{cell(s["metrics"][m]):>34s}' for m in HEADLINE_METRICS)
        print(f'{name:12s}{rate:>8s}  {cells}', file=stream)
    for name, s in summary['controllers'].items():
        print(f'{name}: ' + '; '.join(f'{line} {100.0 * r:.1f} %' for line, r in
                                      s['spec_lines'].items() if r is not None), file=stream)
        engines = s.get('engines', {})
        from .kernel import KERNEL_LAWS
        if engines.get('scalar') and name not in KERNEL_LAWS:
            print(f'  ran on the scalar engine ({engines["scalar"]} runs): the compiled kernel '
                  f'knows only {", ".join(KERNEL_LAWS)}', file=stream)
        for w in s['worst'][:3]:
            state = 'pass' if w['pass'] else 'FAIL ' + ', '.join(w['failed'])
            plant = ', '.join(f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}'
                              for k, v in w['plant'].items())
            print(f'  worst run {w["run"]}: max error {w["max_abs_error_deg"]} deg, {state}; '
                  f'{plant}\n    {w["command"]}', file=stream)
    print(f'results in {c["out"]} (runs.parquet, summary.json, figures/)', file=stream)
