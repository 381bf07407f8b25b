#!/usr/bin/env python3
"""Tune the ``cascade`` baseline on the dispersions the SMC is judged on; write its parameter file.

The score of a gain set is the number of runs that meet their scenario's specification over the
first ``--robust-runs`` draws of ``campaigns/robust-dispersion.yaml`` (the paper's plant,
dispersed) and the first ``--realistic-runs`` draws of ``campaigns/realistic-effects.yaml`` (the
realistic EMA, dispersed), each run exactly as ``tvc campaign`` runs it (``runs.run_one``, the
scalar engine: the compiled kernel knows only the built-in laws); ties are broken by the worst
case, the largest of each run's metrics over its specification bound. The search is a coordinate
search from the defaults of ``CascadeGains``: each parameter in turn is multiplied by the factors
of ``--steps`` (or set, for one at 0), kept when the score improves, until a pass changes nothing
or ``--budget`` evaluations are spent. The draws used here are the first runs of each campaign;
the campaigns then judge the tuning on all of their runs (docs/control-laws.md says so).

    .venv/bin/python scripts/tune_cascade.py --out config/cascade.yaml
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import sys
import time

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CAMPAIGNS = ('campaigns/robust-dispersion.yaml', 'campaigns/realistic-effects.yaml')
# the parameters searched, in this order (the others keep their defaults)
SEARCHED = ('position_bandwidth_rad_s', 'velocity_bandwidth_rad_s', 'velocity_integral_rad_s',
            'coulomb_feedforward_nm', 'breakaway_boost_nm', 'antiwindup_rad_s',
            'velocity_feedforward', 'acceleration_feedforward')
# where a parameter at 0 starts when it is searched upwards [its unit]
FROM_ZERO = {'coulomb_feedforward_nm': 0.02, 'breakaway_boost_nm': 0.01,
             'velocity_integral_rad_s': 10.0}


def score(pool, gains: dict, runs: tuple) -> tuple:
    """(passes, -worst): larger is better. The runs are split over the pool's workers."""
    jobs = []
    for i, n in enumerate(runs):
        for r in range(n):
            part = [0] * len(runs)
            part[i] = 1
            jobs.append((gains, tuple(part), r))
    results = pool.map(_evaluate_one, jobs)
    passes = sum(p for p, _ in results)
    worst = max(w for _, w in results)
    return passes, -worst


def _evaluate_one(job) -> tuple:
    gains, which, run = job
    from tvc_campaign.runs import run_one
    from tvc_core.spec import SPECS
    path = CAMPAIGNS[which.index(1)]
    spec = _spec(path, json.dumps(gains, sort_keys=True))
    row = run_one(spec, run, 'cascade', engine='scalar')
    worst = 0.0
    for key, _, bound in SPECS[spec.scenario]:
        for channel in ('pitch', 'yaw'):
            v = row.get(f'{channel}.{key}')
            worst = max(worst, 1e3 if v is None else v / bound)
    return int(row['pass']), worst


_SPECS: dict = {}


def _spec(path: str, gains_json: str):
    key = (path, gains_json)
    if key not in _SPECS:
        from tvc_campaign.spec import load_spec
        spec = load_spec(os.path.join(ROOT, path))
        params = spec.params
        params.setdefault('common', {})['cascade'] = json.loads(gains_json)
        _SPECS[key] = dataclasses.replace(spec, controllers=('cascade',),
                                          params_json=json.dumps(params, sort_keys=True))
    return _SPECS[key]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--robust-runs', type=int, default=8)
    p.add_argument('--realistic-runs', type=int, default=32)
    p.add_argument('--steps', default='0.5,0.7,1.4,2', help='factors tried on each parameter')
    p.add_argument('--budget', type=int, default=60, help='gain sets evaluated at most')
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--out', help='write the tuning as a --params file here')
    args = p.parse_args(argv)
    from tvc_core.cascade import CascadeGains
    defaults = dataclasses.asdict(CascadeGains())
    gains = {k: defaults[k] for k in SEARCHED}
    runs = (args.robust_runs, args.realistic_runs)
    total = sum(runs)
    factors = [float(f) for f in args.steps.split(',')]
    t0 = time.perf_counter()
    log = []
    with multiprocessing.get_context('fork').Pool(args.workers) as pool:
        best = score(pool, gains, runs)
        log.append((dict(gains), best))
        print(f'start: {best[0]}/{total} pass, worst {-best[1]:.3g}', flush=True)
        evaluated = 1
        improved = True
        while improved and evaluated < args.budget:
            improved = False
            for key in SEARCHED:
                base = gains[key]
                tries = [base * f for f in factors] if base > 0 else [FROM_ZERO.get(key, 0.0)]
                if base > 0 and key in FROM_ZERO:
                    tries.append(0.0)
                for value in tries:
                    if evaluated >= args.budget:
                        break
                    candidate = dict(gains, **{key: round(value, 6)})
                    try:
                        CascadeGains(**candidate)
                    except (ValueError, TypeError):
                        continue                  # outside the parameter's range
                    s = score(pool, candidate, runs)
                    evaluated += 1
                    log.append((candidate, s))
                    if s > best:
                        best, gains, improved = s, candidate, True
                        print(f'{key} = {value:.4g}: {s[0]}/{total} pass, worst {-s[1]:.3g} '
                              f'({time.perf_counter() - t0:.0f} s)', flush=True)
    print(f'best: {best[0]}/{total} pass, worst {-best[1]:.3g}; {evaluated} gain sets in '
          f'{time.perf_counter() - t0:.0f} s', flush=True)
    print(json.dumps(gains))
    if args.out:
        header = (f'# The cascade baseline (tvc_core.cascade), tuned by scripts/tune_cascade.py\n'
                  f'# --robust-runs {args.robust_runs} --realistic-runs {args.realistic_runs} '
                  f'--steps {args.steps} --budget {args.budget}:\n'
                  f'# {best[0]} of {total} tuning runs pass (the first runs of\n'
                  f'# {CAMPAIGNS[0]} and {CAMPAIGNS[1]}).\n'
                  f'# Use: tvc sim --controller cascade --params {args.out}\n')
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(header)
            yaml.safe_dump({'common': {'cascade': gains}}, f, sort_keys=False)
        print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
