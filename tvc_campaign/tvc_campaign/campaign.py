"""Running a campaign (``tvc campaign``): the controllers against plants they do not know.

:func:`run_campaign` runs (or resumes) a spec (:mod:`tvc_campaign.spec`) into a campaign
directory (:mod:`tvc_campaign.store`), in batches of :data:`BATCH_RUNS` runs
(:mod:`tvc_campaign.runs`) on local processes or the workers of a Dask cluster, then writes the
table of every run (``runs.parquet``), the error envelopes, the summary
(:mod:`tvc_campaign.summary`) and the figures (:mod:`tvc_campaign.figures`).
"""

from __future__ import annotations

import json
import os
import time
from typing import Callable

import numpy as np

from tvc_core.errors import UserError

from .runs import code_fingerprint, ENVELOPE_WINDOW, HEADLINE_METRICS, one_blas_thread, run_batch
from .spec import CampaignSpec
from .store import CampaignStore, write_atomic
from .summary import summarize

__all__ = ['run_campaign', 'BATCH_RUNS']

BATCH_RUNS = 8                    # runs per task (each with every controller)


def _local_pool(jobs: int):
    """``jobs`` worker processes, forked when that is safe (they inherit the compiled kernel),
    else spawned."""
    import multiprocessing
    from tvc_core.sim import can_fork
    ctx = multiprocessing.get_context('fork' if can_fork() else 'spawn')
    return ctx.Pool(jobs, initializer=one_blas_thread)


def _dask_client(address: str):
    """A client of the Dask cluster at ``address``, its workers checked to run this code."""
    try:
        from distributed import Client
        client = Client(address, timeout=20)
    except (OSError, TimeoutError) as exc:
        raise UserError(f'--scheduler {address}: cannot connect: {exc}') from None
    mine = code_fingerprint()
    theirs = client.run(code_fingerprint)
    if not theirs:
        client.close()
        raise UserError(f'--scheduler {address}: the cluster has no worker')
    other = {w: f for w, f in theirs.items() if f != mine}
    if other:
        client.close()
        worker, fp = next(iter(other.items()))
        raise UserError(f'--scheduler {address}: worker {worker} runs other code (fingerprint '
                        f'{fp}, here {mine}): install the same tvc_core, tvc_campaign, numpy, '
                        'numba and Python on every worker')
    return client


def run_campaign(spec: CampaignSpec, out: str, *, jobs: int = 1, scheduler: str = '',
                 engine: str = 'compiled', progress: bool | None = None,
                 figures: bool = True, on_batch: Callable[[int], None] | None = None) -> dict:
    """Run (or resume) ``spec`` into ``out``; the summary (also written as summary.json).

    Parameters
    ----------
    jobs : int
        Local worker processes (1: in this process). Ignored with ``scheduler``.
    scheduler : str
        Address of a Dask distributed scheduler (``tcp://host:8786``): the batches run on its
        workers instead.
    engine : str
        'compiled' (default) or 'scalar': how each run steps the loop (the same results).
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).
    figures : bool
        Draw the figures (figures/).
    on_batch : callable, optional
        Called with the number of finished runs after each batch (for tests).
    """
    store = CampaignStore(out, spec)
    done = store.done()
    todo = [r for r in range(spec.runs) if r not in done]
    batches = [todo[i:i + BATCH_RUNS] for i in range(0, len(todo), BATCH_RUNS)]
    import tqdm
    tqdm.tqdm.monitor_interval = 0        # no monitor thread: worker processes may fork
    t0 = time.perf_counter()
    workers = 1
    finished = spec.runs - len(todo)
    # the first batch also loads the compiled loop (compiles it, the first time ever)
    bar = tqdm.tqdm(total=spec.runs, initial=finished, unit='run',
                    desc='campaign (loading the compiled loop)' if todo else 'campaign',
                    disable=(None if progress is None else not progress), smoothing=0.1)
    client = pool = None
    try:
        if scheduler:
            client = _dask_client(scheduler)
            workers = len(client.scheduler_info()['workers'])
            from distributed import as_completed
            futures = [client.submit(run_batch, spec, b, engine, pure=False) for b in batches]
            results = (f.result() for f in as_completed(futures))
        elif jobs > 1 and len(batches) > 1:
            from .kernel import warm_up
            warm_up()                      # compiled once here, inherited by forked workers
            pool = _local_pool(jobs)
            workers = jobs
            results = pool.imap_unordered(_run_batch_args, [(spec, b, engine) for b in batches])
        else:
            results = (run_batch(spec, b, engine) for b in batches)
        for rows in results:
            store.save(rows)
            finished += len({r['run'] for r in rows})
            bar.set_description('campaign', refresh=False)
            bar.update(len({r['run'] for r in rows}))
            if on_batch is not None:
                on_batch(finished)
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    table, envelopes = _envelopes(spec, store.table(spec.runs))
    summary = summarize(spec, table, out=store.out)
    summary['campaign'].update({'wall_time_s': round(wall, 3), 'runs_this_time': len(todo),
                                'runs_per_s': round(len(todo) / wall, 2) if todo else None,
                                'workers': workers, 'scheduler': scheduler or None,
                                'engine_requested': engine})
    _finish(store, spec, table, envelopes, summary, figures)
    return summary


def _run_batch_args(args) -> list[dict]:
    return run_batch(*args)


def _envelopes(spec: CampaignSpec, table) -> tuple:
    """The table without its error envelopes, and the envelopes per controller as arrays
    (rows, channels, windows)."""
    columns = [c for c in table.column_names if c.endswith('.error_envelope_deg')]
    controllers = np.array(table['controller'].to_pylist())
    stacked = np.stack([np.asarray(table[c].combine_chunks().flatten(), dtype=np.float32)
                        .reshape(table.num_rows, -1) for c in columns], axis=1)
    envelopes = {ctrl: stacked[controllers == ctrl] for ctrl in spec.controllers}
    envelopes['channels'] = np.array([c.split('.')[0] for c in columns])
    return table.drop_columns(columns), envelopes


def _finish(store: CampaignStore, spec: CampaignSpec, table, envelopes: dict, summary: dict,
            figures: bool) -> None:
    import pyarrow.parquet as pq
    np.savez_compressed(os.path.join(store.out, 'error_envelope.npz'),
                        window_s=ENVELOPE_WINDOW * 1e-3, **envelopes)
    pq.write_table(table, os.path.join(store.out, 'runs.parquet'))
    if figures:
        from .figures import save_campaign_figures
        summary['files']['figures'] = save_campaign_figures(
            table.to_pylist(), envelopes, spec, os.path.join(store.out, 'figures'),
            metrics=HEADLINE_METRICS, window_s=ENVELOPE_WINDOW * 1e-3)
    write_atomic(os.path.join(store.out, 'summary.json'), json.dumps(summary, indent=2))
