"""The offline simulation gives the same bits on every x86-64 machine: tests/bits_probe.py, run
under each CPU variant this machine can emulate, gives tests/data/bits.json to the bit.

Each variant stands for what another machine would run:

* ``OPENBLAS_CORETYPE``: OpenBLAS's kernels for another CPU (numpy's ``@`` and ``linalg`` run
  on them; the loop uses neither any more: tvc_core.linalg);
* ``NPY_DISABLE_CPU_FEATURES``: numpy's loops for a CPU without the dispatch groups this one
  has (in numpy 2.4 those are named ``X86_V3``, ``X86_V4``...; single features such as ``AVX2``
  are not disabled by name);
* ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX``: the C library's exp, sin, log... of a
  CPU without FMA (the loop uses none of them: tvc_core.fpmath);
* ``NUMBA_CPU_NAME=generic``: numba's code for a generic x86-64 rather than this CPU.

Each case also checks that its variant took effect (the reported BLAS kernels, numpy's
dispatch, numba's target, the C library's own results), so a setting that no longer does
anything fails here instead of passing unseen. A variant this CPU cannot run (OpenBLAS's
SkylakeX kernels without AVX-512) is skipped with the reason.
"""

from concurrent.futures import ThreadPoolExecutor
import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = ROOT / 'tests' / 'bits_probe.py'
BITS = json.loads((ROOT / 'tests' / 'data' / 'bits.json').read_text())


def _cpu_flags() -> set[str]:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('flags'):
                return set(line.split(':', 1)[1].split())
    except OSError:
        pass
    return set()


def _numpy_dispatch() -> list[str]:
    from numpy._core import _multiarray_umath as npy
    return [f for f in npy.__cpu_dispatch__ if npy.__cpu_features__.get(f)]


FLAGS = _cpu_flags()
VARIANTS = {
    'as is': ({}, ''),
    'OpenBLAS Prescott kernels': ({'OPENBLAS_CORETYPE': 'Prescott'}, ''),
    'OpenBLAS Sandybridge kernels': ({'OPENBLAS_CORETYPE': 'Sandybridge'},
                                     '' if 'avx' in FLAGS else 'this CPU has no AVX'),
    'OpenBLAS Haswell kernels': ({'OPENBLAS_CORETYPE': 'Haswell'},
                                 '' if 'avx2' in FLAGS else 'this CPU has no AVX2'),
    'OpenBLAS SkylakeX kernels': ({'OPENBLAS_CORETYPE': 'SkylakeX'},
                                  '' if 'avx512f' in FLAGS else 'this CPU has no AVX-512'),
    'numpy baseline loops': ({'NPY_DISABLE_CPU_FEATURES': ','.join(_numpy_dispatch())},
                             '' if _numpy_dispatch() else 'numpy dispatches nothing here'),
    'C library without FMA': ({'GLIBC_TUNABLES': 'glibc.cpu.hwcaps=-AVX2,-FMA,-AVX'},
                              '' if 'fma' in FLAGS else 'this CPU has no FMA: as is already'),
    'numba generic target': ({'NUMBA_CPU_NAME': 'generic'}, ''),
}


def _probe(env_changes: dict) -> dict:
    env = dict(os.environ, **env_changes)
    proc = subprocess.run([sys.executable, str(PROBE)], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.fixture(scope='module')
def probed():
    """Every runnable variant's probe, two at a time (they are independent processes)."""
    runnable = {name: env for name, (env, why) in VARIANTS.items() if not why}
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(_probe, env) for name, env in runnable.items()}
        return {name: f.result() for name, f in futures.items()}


@pytest.mark.parametrize('variant', list(VARIANTS))
def test_every_variant_gives_the_same_bits(variant, probed):
    env_changes, why_not = VARIANTS[variant]
    if why_not:
        pytest.skip(f'{variant}: {why_not}')
    got = probed[variant]
    base = probed['as is']['environment']
    env = got['environment']
    # the variant took effect
    if 'OPENBLAS_CORETYPE' in env_changes:
        wanted = env_changes['OPENBLAS_CORETYPE'].lower()
        assert [a.lower() for a in env['openblas']] == [wanted] or \
            env['openblas'] != base['openblas'], env
    if 'NPY_DISABLE_CPU_FEATURES' in env_changes:
        assert env['numpy_dispatch_on'] == [], env
    if 'GLIBC_TUNABLES' in env_changes:
        assert env['libm'] != base['libm'], 'the C library gave the same results: no effect'
    if 'NUMBA_CPU_NAME' in env_changes:
        assert env['numba_cpu'] == 'generic', env
    # and changed no bit of the simulation
    bits = got['bits']
    assert bits.keys() == BITS.keys()
    differ = sorted(k for k in BITS if bits[k] != BITS[k])
    assert not differ, f'{variant}: {len(differ)} of {len(BITS)} differ from ' \
        f'tests/data/bits.json: {differ}'


def test_the_bits_hold_what_they_should():
    """The reference itself: the compiled loop is the scalar one on every row, and the golden
    log's commands are the recorded ones."""
    compiled = [k for k in BITS if k.endswith('/compiled')]
    assert len(compiled) == 15                     # every row of the results table
    for key in compiled:
        assert BITS[key] == BITS[key.removesuffix('/compiled')], key
    assert BITS['golden/commands-are-the-recorded'] == 'True'
