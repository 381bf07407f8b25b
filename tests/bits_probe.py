"""The bits of the offline simulation, as hashes: the first seconds of every row of the results
table on the scalar loop and on the compiled one, with their metrics; the realistic plant; the
golden log's replayed commands; a campaign's draws, and two of its runs' table rows (compiled).

tests/test_portability.py runs this under the CPU variants one machine can emulate (other BLAS
kernels, other SIMD loops, the C library without FMA, numba's generic target) and compares each
with tests/data/bits.json, the bits every machine must give:

    .venv/bin/python tests/bits_probe.py            # the hashes and the environment, as JSON
    .venv/bin/python tests/bits_probe.py --write    # and write them to tests/data/bits.json

Regenerate the file only when a change is meant to move the results (with the pins,
``scripts/results_table.py --write``), and say so in the commit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path
import sys
import warnings

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BITS = ROOT / 'tests' / 'data' / 'bits.json'
DURATION_S = 3.0          # of each row: thousands of samples of every path of the loop
CAMPAIGN_RUNS = range(2)
sys.path.insert(0, str(ROOT / 'scripts'))
sys.path.insert(0, str(ROOT / 'tests'))


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def run_digest(run) -> str:
    """Every history of every channel of a simulate() result."""
    parts = []
    for _, ch in sorted(run.channels.items()):
        parts += [ch.t, ch.ref, ch.state, ch.measured, ch.command_nm, ch.applied_nm,
                  ch.friction_nm, ch.shaft_torque_nm, ch.disturbance_nm, ch.at_stop,
                  ch.adaptive] + [ch.internals[k] for k in sorted(ch.internals)]
    return digest(*parts)


def table_digest(rows: list[dict]) -> str:
    """A campaign's rows, every value (numbers by their bits, arrays by theirs)."""
    h = hashlib.sha256()
    for row in rows:
        for key in sorted(row):
            value = row[key]
            if isinstance(value, np.ndarray):
                value = value.astype(np.float64).tobytes().hex()
            elif isinstance(value, float):
                value = value.hex()
            h.update(f'{key}={value};'.encode())
    return h.hexdigest()[:16]


def probe() -> dict[str, str]:
    from results_table import measure, ROWS
    from test_golden import replayed_commands
    from tvc_campaign.kernel import simulate_compiled
    from tvc_campaign.runs import run_batch
    from tvc_campaign.spec import draw, load_spec
    from tvc_core.params import apply_plant_overrides_file
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for name, controller, sensors in ROWS:
            sc = scenario(name, sensors)
            args = dict(controller=controller, duration_s=min(sc.duration_s, DURATION_S),
                        seed=0, literal_gains=sc.literal_gains, scenario=name)
            run = simulate(sc.channels, **args)
            out[f'{name}/{controller}/{sensors}'] = run_digest(run)
            out[f'{name}/{controller}/{sensors}/metrics'] = hashlib.sha256(repr(sorted(
                measure(name, controller, sensors, run=run).items())).encode()).hexdigest()[:16]
            compiled = simulate_compiled(sc.channels, **args)
            assert set(compiled.meta['engine'].values()) == {'compiled'}
            out[f'{name}/{controller}/{sensors}/compiled'] = run_digest(compiled)
        sc = scenario('step')
        plants = apply_plant_overrides_file(str(ROOT / 'config' / 'plant-realistic.yaml'),
                                            sc.channels)
        for controller in ('smc', 'pid'):
            out[f'step/{controller}/realistic-plant'] = run_digest(simulate(
                sc.channels, plant_configs=plants, controller=controller,
                duration_s=DURATION_S, seed=0))
    commands, recorded = replayed_commands()
    out['golden/commands'] = digest(commands)
    out['golden/commands-are-the-recorded'] = str(bool(np.array_equal(commands, recorded)))
    for spec_name in ('robust-dispersion', 'realistic-effects'):
        spec = load_spec(str(ROOT / 'campaigns' / f'{spec_name}.yaml'))
        out[f'campaign/{spec_name}/draws'] = hashlib.sha256(repr(
            [draw(spec, run) for run in range(200)]).encode()).hexdigest()[:16]
    spec = load_spec(str(ROOT / 'campaigns' / 'robust-dispersion.yaml'))
    out['campaign/robust-dispersion/table'] = table_digest(
        run_batch(spec, list(CAMPAIGN_RUNS), 'compiled'))
    return out


def environment() -> dict:
    """What this process runs on, to show a variant took effect: OpenBLAS's kernels, numpy's
    dispatched loops, numba's target CPU, and a digest of the C library's exp, sin and log
    (which differs between its FMA and its plain variants)."""
    import math
    import random
    import numba
    from numpy._core import _multiarray_umath as npy
    from threadpoolctl import threadpool_info
    rng = random.Random(0)
    xs = [rng.uniform(-30.0, 30.0) for _ in range(20000)]
    libm = hashlib.sha256(repr([(math.exp(x), math.sin(x), math.log(abs(x) + 1e-3))
                                for x in xs]).encode()).hexdigest()[:16]
    return {'openblas': sorted({i.get('architecture', '') for i in threadpool_info()
                                if i.get('internal_api') == 'openblas'}),
            'numpy_dispatch_on': [f for f in npy.__cpu_dispatch__ if npy.__cpu_features__.get(f)],
            'numba_cpu': numba.config.CPU_NAME or 'host', 'libm': libm}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--write', action='store_true', help=f'write {BITS.relative_to(ROOT)}')
    args = ap.parse_args()
    bits = probe()
    print(json.dumps({'bits': bits, 'environment': environment()}))
    if args.write:
        BITS.write_text(json.dumps(bits, indent=1, sort_keys=True) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
