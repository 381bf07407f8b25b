"""One run of a campaign: its row of results, the ``tvc sim`` command that reproduces it, and
the batch of runs a worker takes.

Every run is ``simulate()`` on the compiled loop (:mod:`tvc_campaign.kernel`, the same bits as
``tvc sim``), and its row carries the ``tvc sim ... --plant-params FILE`` command, with FILE
written beside the results, that prints the same metrics.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import sys

import numpy as np

from tvc_core.params import apply_overrides, PLANT_SECTIONS
from tvc_core.report import report_object
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

from .kernel import simulate_compiled
from .spec import CampaignSpec, draw, nominal_channels

__all__ = ['HEADLINE_METRICS', 'ENVELOPE_WINDOW', 'command', 'run_one', 'run_batch',
           'one_blas_thread', 'code_fingerprint']

# the per-run figures the summary gives percentiles of (the worst of the channels)
HEADLINE_METRICS = ('max_abs_error_deg', 'rms_error_after_2s_deg', 'peak_torque_nm',
                    'settling_time_s')
ENVELOPE_WINDOW = 10              # samples per point of the stored error envelope


def command(spec: CampaignSpec, controller: str, noise_seed: int, plant_file: str,
            params_file: str = '') -> str:
    """The ``tvc sim`` command that runs one row of the campaign and prints its metrics."""
    parts = ['tvc', 'sim', '--scenario', spec.scenario, '--controller', controller,
             '--seed', str(noise_seed)]
    if spec.sensors != 'realistic':
        parts += ['--sensors', spec.sensors]
    if spec.duration_s is not None:
        parts += ['--duration', repr(spec.duration_s)]
    if params_file:
        parts += ['--params', params_file]
    parts += ['--plant-params', plant_file, '--json']
    return ' '.join(shlex.quote(p) for p in parts)


def run_one(spec: CampaignSpec, run: int, controller: str, engine: str = 'compiled') -> dict:
    """One row: run ``run`` of the campaign with ``controller``.

    The metrics are those ``tvc sim --json`` prints (:func:`tvc_core.report.report_object`),
    per channel and the worst of the channels; the spec verdict per line; the error envelope
    (per channel, the largest |error| of every :data:`ENVELOPE_WINDOW` samples, in deg).
    """
    overrides, noise_seed = draw(spec, run)
    nominal = nominal_channels(spec)
    plants = apply_overrides(overrides, nominal, PLANT_SECTIONS)
    run_loop = simulate_compiled if engine == 'compiled' else simulate
    result = run_loop(nominal, plant_configs=plants, controller=controller,
                      duration_s=spec.run_duration_s, seed=noise_seed,
                      literal_gains=scenario(spec.scenario).literal_gains,
                      scenario=spec.scenario, record_adaptive=False)
    obj = report_object({}, result.channels, spec.scenario)
    engines = set(result.meta['engine'].values())
    row = {'run': run, 'controller': controller, 'noise_seed': noise_seed,
           'engine': engines.pop() if len(engines) == 1 else 'mixed',
           'diverged': result.diverged or '', 'pass': bool(obj['spec_met'])}
    for d in spec.dispersions:
        row[d.key] = overrides[d.part][d.section][d.name]
    names = list(result.channels)
    for key in next(iter(obj['channels'].values())):
        values = [obj['channels'][c][key] for c in names]
        if key in ('reference_kind', 'ground_truth'):
            continue
        for c, v in zip(names, values):
            row[f'{c}.{key}'] = v
        if key in HEADLINE_METRICS:       # the worst channel; None (never settled) is worst
            row[key] = None if any(v is None for v in values) else max(values)
    for line in next(iter(obj['spec'].values())):
        for c in names:
            row[f'{c}.spec.{line}'] = bool(obj['spec'][c][line])
        row[f'spec.{line}'] = all(obj['spec'][c][line] for c in names)
    for c, r in result.channels.items():
        err = np.abs(np.degrees(r.error_rad))
        pad = (-len(err)) % ENVELOPE_WINDOW
        err = np.concatenate([err, np.full(pad, np.nan)]) if pad else err
        row[f'{c}.error_envelope_deg'] = np.nanmax(err.reshape(-1, ENVELOPE_WINDOW),
                                                   axis=1).astype(np.float32)
    return row


_LIMITED = []


def one_blas_thread() -> None:
    """One BLAS thread in this process for good: the runs are parallel already, and
    OpenBLAS's threads on tiny matrices cost more than they give (the plant's expm took
    10-100 times longer with them on a busy 2-core machine)."""
    if not _LIMITED:
        from threadpoolctl import threadpool_limits
        _LIMITED.append(threadpool_limits(1))


def run_batch(spec: CampaignSpec, runs: list[int], engine: str = 'compiled') -> list[dict]:
    """The rows of ``runs``, every controller of the spec on each (a task of the campaign; it
    runs where the engine puts it: here, a local process or a Dask worker)."""
    one_blas_thread()
    return [run_one(spec, run, c, engine) for run in runs for c in spec.controllers]


def code_fingerprint() -> str:
    """What a run's result depends on besides its inputs: the source of tvc_core (the loop)
    and of this package (the kernel, the draws), the versions of numpy (its random streams) and
    numba (its code), and Python's (its ``sum`` of floats changed in 3.12). Not the CPU, the
    BLAS or the C library: the loop uses none of what differs between them
    (docs/testing.md). Every Dask worker must have the same."""
    import numba
    import tvc_core
    h = hashlib.sha256()
    for package in (tvc_core.__file__, __file__):
        here = os.path.dirname(os.path.abspath(package))
        for name in sorted(os.listdir(here)):
            if name.endswith('.py'):
                with open(os.path.join(here, name), 'rb') as f:
                    h.update(name.encode() + b'\0' + f.read())
    h.update(f'numpy {np.__version__} numba {numba.__version__} python '
             f'{sys.implementation.name} {sys.version_info[0]}.{sys.version_info[1]}'.encode())
    return h.hexdigest()[:16]
