"""A campaign's directory: its spec's identity, the finished batches, the drawn plants.

``campaign.json`` (what must not change for the campaign to resume), ``params.yaml`` (the spec's
``params``, which every row's command names), ``runs/run-NNNNNN.yaml`` (each run's plant, a
``--plant-params`` file) and ``parts/part-NNNNNN.parquet`` (one finished batch each).
"""

from __future__ import annotations

import json
import os

from tvc_core.errors import UserError

from .runs import command
from .spec import CampaignSpec, draw

__all__ = ['CampaignStore', 'write_atomic']


class CampaignStore:
    """The campaign directory: spec, finished batches (parts/), drawn plants (runs/), results.

    A batch is written as one Parquet file once all its rows are in (write to a temporary
    name, then rename), so an interrupted campaign keeps every finished batch and resumes
    with the others.
    """

    def __init__(self, out: str, spec: CampaignSpec) -> None:
        self.out = os.path.abspath(out)
        self.spec = spec
        os.makedirs(os.path.join(self.out, 'parts'), exist_ok=True)
        os.makedirs(os.path.join(self.out, 'runs'), exist_ok=True)
        ident = os.path.join(self.out, 'campaign.json')
        mine = {'spec': spec.identity()}
        if os.path.exists(ident):
            with open(ident, encoding='utf-8') as f:
                theirs = json.load(f)
            if theirs.get('spec') != mine['spec']:
                old = theirs.get('spec') if isinstance(theirs.get('spec'), dict) else {}
                differ = [{'params_json': 'params', 'dispersions': 'plant'}.get(k, k)
                          for k in mine['spec'] if old.get(k) != mine['spec'][k]]
                raise UserError(f'{self.out} holds a campaign of another spec (its '
                                f'{", ".join(differ) or "identity"} differ); choose another '
                                '--out (or remove it)')
        else:
            write_atomic(ident, json.dumps(mine, indent=2))
        self.params_file = ''
        if spec.params:
            self.params_file = os.path.join(self.out, 'params.yaml')
            import yaml
            write_atomic(self.params_file, yaml.safe_dump(spec.params, sort_keys=False))

    def done(self) -> set[int]:
        import pyarrow.parquet as pq
        done = set()
        for name in os.listdir(os.path.join(self.out, 'parts')):
            if name.endswith('.parquet'):
                done.update(pq.read_table(os.path.join(self.out, 'parts', name),
                                          columns=['run']).column('run').to_pylist())
        return done

    def plant_file(self, run: int) -> str:
        return os.path.join(self.out, 'runs', f'run-{run:06d}.yaml')

    def save(self, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        import yaml
        for run in sorted({r['run'] for r in rows}):
            overrides, _ = draw(self.spec, run)
            write_atomic(self.plant_file(run), f'# run {run} of {self.spec.source}\n'
                         + yaml.safe_dump(overrides, sort_keys=False))
        for r in rows:
            r['command'] = command(self.spec, r['controller'], r['noise_seed'],
                                   self.plant_file(r['run']), self.params_file)
        first = min(r['run'] for r in rows)
        path = os.path.join(self.out, 'parts', f'part-{first:06d}.parquet')
        pq.write_table(pa.Table.from_pylist(rows), path + '.tmp')
        os.replace(path + '.tmp', path)

    def table(self, runs: int):
        """Every finished row of runs < ``runs``, sorted by run and controller."""
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
        parts = sorted(os.listdir(os.path.join(self.out, 'parts')))
        tables = [pq.read_table(os.path.join(self.out, 'parts', p)) for p in parts
                  if p.endswith('.parquet')]
        table = pa.concat_tables(tables, promote_options='default')
        table = table.filter(pc.less(table['run'], runs))
        order = {c: i for i, c in enumerate(self.spec.controllers)}
        key = pa.array([order[c] for c in table['controller'].to_pylist()])
        return table.append_column('_order', key).sort_by(
            [('run', 'ascending'), ('_order', 'ascending')]).drop_columns(['_order'])


def write_atomic(path: str, text: str) -> None:
    with open(path + '.tmp', 'w', encoding='utf-8') as f:
        f.write(text)
    os.replace(path + '.tmp', path)
