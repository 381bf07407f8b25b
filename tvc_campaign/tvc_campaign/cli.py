"""The ``tvc campaign`` verb (registered through the ``tvc.verbs`` entry points, as
:mod:`tvc_core.cli` describes)."""

from __future__ import annotations

import json
import os
import sys

from tvc_core.errors import UserError
from tvc_core.options import number, SEED_MAX

__all__ = ['verb_campaign']


def verb_campaign(subparsers) -> None:
    p = subparsers.add_parser(
        'campaign', help='run a dispersion campaign: the controllers against many plants',
        description='Run the controllers of a campaign spec (YAML: scenario, controllers, runs, '
        'seed, distributions of plant parameters) against a plant drawn anew for each run, '
        'on local processes or a Dask cluster; write every run (runs.parquet), a summary and '
        'figures into --out. An interrupted campaign resumes when run again with the same '
        '--out. Every run reproduces with the tvc sim command in its row.')
    p.add_argument('spec', help='campaign spec (YAML), e.g. campaigns/robust-dispersion.yaml')
    p.add_argument('--runs', type=number(int, 1, 10_000_000), metavar='N',
                   help="runs (default: the spec's); a larger N extends a finished campaign")
    p.add_argument('--seed', type=number(int, 0, SEED_MAX), metavar='S',
                   help="campaign seed (default: the spec's)")
    p.add_argument('--jobs', type=number(int, 1, 1024), metavar='N', default=None,
                   help='local worker processes (default: the number of CPUs)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='run on the Dask distributed cluster of this scheduler '
                   '(tcp://HOST:8786) instead of local processes')
    p.add_argument('--out', metavar='DIR', help='campaign directory (default '
                   'campaign-<spec name>-seed<S>)')
    p.add_argument('--params', metavar='FILE', help="YAML overrides, as tvc sim's --params "
                   "(a controller's tuning, say), on top of the spec's own params: one "
                   'campaign directory per tuning')
    p.add_argument('--controllers', metavar='LAW[,LAW...]',
                   help="the laws to compare instead of the spec's controllers (names as tvc "
                   "controllers lists them, or module:Class), on the same draws; a law the "
                   'compiled kernel does not know runs on the scalar engine')
    p.add_argument('--engine', choices=('compiled', 'scalar'), default='compiled',
                   help='the compiled loop (default) or the scalar one tvc sim runs: the '
                   'same results, slower')
    p.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    p.set_defaults(func=_run_campaign)


def _run_campaign(args) -> int:
    import dataclasses
    from .campaign import run_campaign
    from .spec import load_spec
    from .summary import print_summary
    controllers = None if args.controllers is None else \
        [c.strip() for c in args.controllers.split(',') if c.strip()]
    spec = load_spec(args.spec, args.params, controllers=controllers)
    spec = dataclasses.replace(spec, runs=args.runs or spec.runs,
                               seed=spec.seed if args.seed is None else args.seed)
    if args.scheduler and args.jobs is not None:
        raise UserError('--jobs and --scheduler: the cluster decides how many workers run; '
                        'give one of them')
    out = args.out or (f'campaign-{os.path.splitext(os.path.basename(args.spec))[0]}'
                       f'-seed{spec.seed}')
    try:
        summary = run_campaign(spec, out, jobs=args.jobs or os.cpu_count() or 1,
                               scheduler=args.scheduler or '', engine=args.engine)
    except KeyboardInterrupt:
        print(f'tvc campaign: interrupted; the finished runs are kept in {os.path.abspath(out)}'
              ': run the same command again to resume', file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
    return 0
