"""Dispersion campaigns (``tvc campaign``): the controllers against plants they do not know.

A spec (YAML) names the scenario, the controllers to compare on the same draws, the number of
runs, a seed, and distributions in the sections and keys of a ``--plant-params`` file::

    scenario: robust
    controllers: [smc, pid]
    runs: 1000
    seed: 1
    params: {}                 # optional: nominal overrides (as --params), for both sides;
                               # tvc campaign --params FILE lays FILE's over these
    plant:                     # the true plant; the controllers keep the nominal values
      common:                  # one draw for both channels; pitch: / yaw: draw per channel
        actuator:
          nozzle_inertia_kg_m2: {scale: [0.7, 1.3]}        # uniform factor on the nominal
          shaft_stiffness_n_per_m: {normal: [2.0e8, 2.0e7]} # mean, standard deviation
          deadzone_upper_nm: {uniform: [10.0, 30.0]}
        sensors:
          transducer_offset_rad: {normal: [0.0, 2.6e-4], truncate: [-7.9e-4, 7.9e-4]}
          extra_delay_samples: {choice: [0, 1]}

Distributions (:data:`DISTRIBUTIONS`): ``scale: [lo, hi]``, ``uniform: [lo, hi]``,
``normal: [mean, sd]`` with an optional ``truncate: [lo, hi]``, ``integers: [lo, hi]``
(inclusive), ``choice: [v1, v2, ...]`` with optional ``weights``, ``value: v``. Optional keys:
``duration_s``, ``sensors`` ('realistic' or 'ideal').

Reproducible run by run: each drawn value comes from a generator seeded with
``SeedSequence(seed, spawn_key=(run, crc32(key)))`` -- the campaign seed, the run index and the
parameter's name alone -- so a run's plant is the same whatever the workers, their number, the
engine, or the other dispersions of the spec; the sensor noise of run i is seeded the same
way. Every run is ``simulate()`` on the compiled loop (:mod:`tvc_campaign.kernel`, the same bits as
``tvc sim``), and its row carries the ``tvc sim ... --plant-params FILE`` command, with FILE
written beside the results, that prints the same metrics.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import zlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from tvc_core.controllers import CONTROLLER_KINDS
from tvc_core.errors import UserError
from tvc_core.options import SEED_MAX
from tvc_core.params import (apply_overrides, ChannelConfig, check_value, CHANNEL_NAMES,
                             ParameterError, PLANT_SECTIONS, read_yaml)
from tvc_core.scenarios import SCENARIOS

__all__ = ['CampaignSpec', 'Dispersion', 'DISTRIBUTIONS', 'HEADLINE_METRICS', 'load_spec',
           'parse_spec', 'draw', 'run_one', 'run_batch', 'run_campaign', 'summarize',
           'code_fingerprint']

DISTRIBUTIONS = ('scale', 'uniform', 'normal', 'integers', 'choice', 'value')
# the per-run figures the summary gives percentiles of (the worst of the channels)
HEADLINE_METRICS = ('max_abs_error_deg', 'rms_error_after_2s_deg', 'peak_torque_nm',
                    'settling_time_s')
PERCENTILES = (50, 90, 99)
ENVELOPE_WINDOW = 10              # samples per point of the stored error envelope
WORST_RUNS = 5
BATCH_RUNS = 8                    # runs per task (each with every controller)
_SPEC_KEYS = ('scenario', 'controllers', 'runs', 'seed', 'duration_s', 'sensors', 'params',
              'plant')
_NOISE_KEY = 'sensor noise'       # the stream the run's sensor-noise seed is drawn from


@dataclass(frozen=True)
class Dispersion:
    """One dispersed parameter: ``part`` ('common' or a channel), section, name, distribution."""

    part: str
    section: str
    name: str
    kind: str
    args: tuple
    truncate: tuple | None = None
    weights: tuple | None = None

    @property
    def key(self) -> str:
        """The parameter's dotted name in a parameter file, e.g. common.actuator.x."""
        return f'{self.part}.{self.section}.{self.name}'

    def describe(self) -> str:
        text = f'{self.kind} {list(self.args)}' if self.kind != 'value' else f'{self.args[0]!r}'
        if self.truncate:
            text += f' truncated to {list(self.truncate)}'
        if self.weights:
            text += f' weights {list(self.weights)}'
        return text


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec (see the module docstring)."""

    scenario: str
    controllers: tuple
    runs: int
    seed: int
    dispersions: tuple
    duration_s: float | None = None
    sensors: str = 'realistic'
    params_json: str = ''          # nominal overrides, as JSON ('' = none)
    source: str = ''               # the spec file

    @property
    def params(self) -> dict:
        return json.loads(self.params_json) if self.params_json else {}

    def identity(self) -> dict:
        """What must not change for a campaign to resume (everything but the run count)."""
        d = dataclasses.asdict(self)
        d.pop('runs')
        d.pop('source')
        d['dispersions'] = [dataclasses.asdict(x) for x in self.dispersions]
        return json.loads(json.dumps(d))


# ---- the spec ---------------------------------------------------------------------------------

def load_spec(path: str, params_path: str | None = None) -> CampaignSpec:
    """Read and validate a spec file, with the overrides of the ``--params`` file
    ``params_path`` (if given) on top of its ``params``: a key in both takes the file's value,
    as if it had been written into the spec. ParameterError names the file and the key."""
    data = read_yaml(path)

    def parsed(data: Any) -> CampaignSpec:
        try:
            return parse_spec(data, source=os.path.abspath(path))
        except ParameterError as exc:
            raise ParameterError(f'{path}: {exc}') from None
    spec = parsed(data)                  # the spec's own errors first
    if params_path is None:
        return spec
    extra = read_yaml(params_path)
    try:
        # what the file sets, over the values the spec gives: a rule between two keys sees both
        apply_overrides(extra, _nominal(spec))
        return parse_spec({**data, 'params': _merged(spec.params, extra or {})},
                          source=os.path.abspath(path))
    except ParameterError as exc:
        raise ParameterError(f'{params_path}: {exc}') from None


def _merged(base: dict, extra: dict) -> dict:
    """``base`` with ``extra`` laid over it, mapping by mapping; an empty section (None) of
    ``extra`` leaves ``base``'s as it is, as it overrides nothing."""
    out = dict(base)
    for key, value in extra.items():
        if isinstance(out.get(key), dict) and (value is None or isinstance(value, dict)):
            out[key] = _merged(out[key], value or {})
        else:
            out[key] = value
    return out


def parse_spec(data: Any, source: str = '') -> CampaignSpec:
    """A :class:`CampaignSpec` from the spec's mapping; ParameterError names the bad key."""
    if not isinstance(data, dict):
        raise ParameterError('expected a mapping with keys ' + ', '.join(_SPEC_KEYS))
    unknown = sorted(set(data) - set(_SPEC_KEYS), key=str)
    if unknown:
        raise ParameterError(f'{unknown[0]}: unknown key; known: ' + ', '.join(_SPEC_KEYS))
    scenario = data.get('scenario')
    if scenario not in SCENARIOS:
        raise ParameterError(f'scenario = {scenario!r}: not one of ' + ', '.join(SCENARIOS))
    controllers = data.get('controllers', ['smc'])
    if isinstance(controllers, str):
        controllers = [controllers]
    if not (isinstance(controllers, list) and controllers
            and all(c in CONTROLLER_KINDS for c in controllers)
            and len(set(controllers)) == len(controllers)):
        raise ParameterError(f'controllers = {controllers!r}: expected a list of distinct '
                             'names from ' + ', '.join(CONTROLLER_KINDS))
    runs = _integer('runs', data.get('runs', 100), 1, 10_000_000)
    seed = _integer('seed', data.get('seed', 0), 0, SEED_MAX)
    duration = data.get('duration_s')
    if duration is not None and (isinstance(duration, bool) or not isinstance(
            duration, (int, float)) or not 0.0 < duration <= 1e6):
        raise ParameterError(f'duration_s = {duration!r}: expected a number in (0, 1e6] s')
    sensors = data.get('sensors', 'realistic')
    if sensors not in ('realistic', 'ideal'):
        raise ParameterError(f"sensors = {sensors!r}: not one of 'realistic', 'ideal'")
    params = data.get('params') or {}
    nominal = _scenario_channels(scenario, sensors)
    try:
        nominal = apply_overrides(params, nominal)
    except ParameterError as exc:
        raise ParameterError(f'params.{exc}') from None
    dispersions = _dispersions(data.get('plant'), nominal)
    spec = CampaignSpec(scenario=scenario, controllers=tuple(controllers), runs=runs,
                        seed=seed, dispersions=dispersions,
                        duration_s=None if duration is None else float(duration),
                        sensors=sensors, params_json=json.dumps(params, sort_keys=True)
                        if params else '', source=source)
    # the extremes of each distribution are checked above; the rules spanning several
    # parameters (a dead-zone edge, the transducer range) on the first run's plant
    try:
        plants = apply_overrides(draw(spec, 0)[0], nominal, PLANT_SECTIONS)
    except ParameterError as exc:
        raise ParameterError(f'plant (run 0): {exc}') from None
    # and what only a set-up checks (a sensor rate that does not divide the loop's): the
    # first sample of run 0 of each controller, before anything is written
    from tvc_core.scenarios import scenario as scenario_of
    from tvc_core.sim import simulate
    for controller in spec.controllers:
        try:
            simulate(nominal, plant_configs=plants, controller=controller, duration_s=1e-3,
                     literal_gains=scenario_of(spec.scenario).literal_gains,
                     record_adaptive=False)
        except ParameterError as exc:
            raise ParameterError(f'run 0 ({controller}): {exc}') from None
    return spec


def _integer(key: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ParameterError(f'{key} = {value!r}: expected an integer in [{low}, {high}]')
    return value


@lru_cache(maxsize=8)
def _scenario_channels(name: str, sensors: str) -> dict:
    from tvc_core.scenarios import scenario
    return scenario(name, sensors).channels


def _numbers(key: str, value: Any, count: int | None, what: str) -> tuple:
    ok = isinstance(value, list) and (count is None or len(value) == count) and value and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in value)
    if not ok:
        raise ParameterError(f'{key} = {value!r}: expected {what}')
    return tuple(value)


def _dispersions(plant: Any, nominal: dict) -> tuple:
    if plant is None:
        return ()
    if not isinstance(plant, dict):
        raise ParameterError('plant: expected a mapping with keys common, '
                             + ', '.join(CHANNEL_NAMES))
    out = []
    for part, sections in plant.items():
        if part not in ('common', *CHANNEL_NAMES):
            raise ParameterError(f'plant.{part}: unknown section; known: common, '
                                 + ', '.join(CHANNEL_NAMES))
        if not isinstance(sections, dict):
            raise ParameterError(f'plant.{part}: expected a mapping of sections')
        for section, params in sections.items():
            if section not in PLANT_SECTIONS:
                raise ParameterError(f'plant.{part}.{section}: not a section of the plant; '
                                     'allowed ' + ', '.join(PLANT_SECTIONS))
            if not isinstance(params, dict):
                raise ParameterError(f'plant.{part}.{section}: expected a mapping of '
                                     'parameters')
            fields = {f.name: f for f in dataclasses.fields(getattr(ChannelConfig(), section))}
            for name, dist in params.items():
                key = f'plant.{part}.{section}.{name}'
                if name not in fields:
                    raise ParameterError(f'{key}: unknown parameter; known: '
                                         + ', '.join(sorted(fields)))
                out.append(_dispersion(key, part, section, fields[name], dist, nominal))
    return tuple(out)


def _dispersion(key: str, part: str, section: str, f: dataclasses.Field, dist: Any,
                nominal: dict) -> Dispersion:
    if not isinstance(dist, dict):
        raise ParameterError(f'{key} = {dist!r}: expected a distribution, one of '
                             + ', '.join(f'{{{d}: ...}}' for d in DISTRIBUTIONS))
    kinds = [k for k in dist if k in DISTRIBUTIONS]
    extra = sorted(set(dist) - set(DISTRIBUTIONS) - {'truncate', 'weights'}, key=str)
    if extra or len(kinds) != 1:
        bad = extra[0] if extra else '/'.join(kinds) or '(none)'
        raise ParameterError(f'{key}: {bad}: expected exactly one distribution of '
                             + ', '.join(DISTRIBUTIONS) + ' (normal may add truncate, choice '
                             'may add weights)')
    kind = kinds[0]
    typ = {'float': float, 'int': int}.get(f.type, f.type)
    if 'truncate' in dist and kind != 'normal':
        raise ParameterError(f'{key}: truncate goes with normal only')
    if 'weights' in dist and kind != 'choice':
        raise ParameterError(f'{key}: weights go with choice only')
    allowed = {float: ('scale', 'uniform', 'normal', 'choice', 'value'),
               int: ('integers', 'choice', 'value')}.get(typ, ('choice', 'value'))
    if kind not in allowed:
        raise ParameterError(f'{key}: {kind} does not suit a parameter of type '
                             f'{getattr(typ, "__name__", typ)}; use ' + ', '.join(allowed))
    value = dist[kind]
    truncate = weights = None
    name = f'{part}.{section}.{f.name}'

    def check(v: Any) -> None:
        try:
            check_value(name, v, f)
        except ParameterError as exc:
            raise ParameterError(f'{key}: {kind} {value!r} reaches {exc}') from None

    channels = CHANNEL_NAMES if part == 'common' else (part,)
    nominals = {getattr(getattr(nominal[c], section), f.name) for c in channels}
    if kind == 'scale':
        args = _numbers(key, value, 2, '[lo, hi], factors on the nominal value')
        if len(nominals) > 1:
            raise ParameterError(f'{key}: scale needs one nominal value, and the channels have '
                                 f'{sorted(nominals)}; give it per channel')
        if not 0.0 <= args[0] <= args[1]:
            raise ParameterError(f'{key} = {value!r}: expected 0 <= lo <= hi')
        for a in args:
            check(a * next(iter(nominals)))
    elif kind in ('uniform', 'integers'):
        what = '[lo, hi]' if kind == 'uniform' else '[lo, hi], integers (both included)'
        args = _numbers(key, value, 2, what)
        if args[0] > args[1] or (kind == 'integers' and not all(isinstance(a, int)
                                                                for a in args)):
            raise ParameterError(f'{key} = {value!r}: expected {what} with lo <= hi')
        for a in args:
            check(a)
    elif kind == 'normal':
        args = _numbers(key, value, 2, '[mean, standard deviation]')
        if args[1] < 0.0:
            raise ParameterError(f'{key} = {value!r}: the standard deviation must be >= 0')
        if 'truncate' in dist:
            truncate = _numbers(f'{key}.truncate', dist['truncate'], 2, '[lo, hi]')
            if not truncate[0] <= args[0] <= truncate[1] or truncate[0] == truncate[1]:
                raise ParameterError(f'{key}.truncate = {dist["truncate"]!r}: expected lo < hi '
                                     'around the mean')
            for a in truncate:
                check(a)
        else:                     # a draw beyond 6 sd is as good as never; beyond, refuse
            for a in (args[0] - 6.0 * args[1], args[0] + 6.0 * args[1]):
                try:
                    check_value(name, a, f)
                except ParameterError as exc:
                    raise ParameterError(f'{key}: normal {value!r} can draw values out of '
                                         f'range ({exc}); add truncate: [lo, hi]') from None
    elif kind == 'choice':
        if not isinstance(value, list) or not value:
            raise ParameterError(f'{key} = {value!r}: expected a list of values')
        args = tuple(value)
        for a in args:
            check(a)
        if 'weights' in dist:
            weights = _numbers(f'{key}.weights', dist['weights'], len(args),
                               f'{len(args)} weights, one per value')
            if any(w < 0 for w in weights) or sum(weights) <= 0:
                raise ParameterError(f'{key}.weights = {dist["weights"]!r}: expected '
                                     'non-negative weights with a positive sum')
    else:
        args = (value,)
        check(value)
    if typ is float:
        args = tuple(float(a) if isinstance(a, int) and not isinstance(a, bool) else a
                     for a in args)
    return Dispersion(part, section, f.name, kind, args, truncate, weights)


# ---- draws ------------------------------------------------------------------------------------

def _stream(seed: int, run: int, key: str) -> np.random.Generator:
    """The generator of one parameter of one run: from the campaign seed, the run index and
    the parameter's name alone."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        seed, spawn_key=(run, zlib.crc32(key.encode())))))


def draw(spec: CampaignSpec, run: int) -> tuple[dict, int]:
    """Run ``run``'s plant: the overrides ``{part: {section: {name: value}}}`` (a
    ``--plant-params`` file's content) and the seed of its sensor noise."""
    from scipy.special import ndtr, ndtri
    base = _nominal(spec)
    overrides: dict = {}
    for d in spec.dispersions:
        rng = _stream(spec.seed, run, d.key)
        if d.kind == 'value':
            value = d.args[0]
        elif d.kind == 'scale':
            nominal = getattr(getattr(base[CHANNEL_NAMES[0] if d.part == 'common' else d.part],
                                      d.section), d.name)
            value = nominal * float(rng.uniform(d.args[0], d.args[1]))
        elif d.kind == 'uniform':
            value = float(rng.uniform(d.args[0], d.args[1]))
        elif d.kind == 'integers':
            value = int(rng.integers(d.args[0], d.args[1], endpoint=True))
        elif d.kind == 'choice':
            p = None if d.weights is None else np.asarray(d.weights) / sum(d.weights)
            value = d.args[int(rng.choice(len(d.args), p=p))]
        elif d.truncate is None or d.args[1] == 0.0:
            value = float(rng.normal(d.args[0], d.args[1]))
        else:                     # inverse CDF between the truncation points
            mean, sd = d.args
            lo, hi = (ndtr((t - mean) / sd) for t in d.truncate)
            value = float(np.clip(mean + sd * ndtri(rng.uniform(lo, hi)), *d.truncate))
        overrides.setdefault(d.part, {}).setdefault(d.section, {})[d.name] = value
    noise_seed = int(np.random.SeedSequence(spec.seed, spawn_key=(
        run, zlib.crc32(_NOISE_KEY.encode()))).generate_state(1, np.uint32)[0]) >> 1
    return overrides, noise_seed


@lru_cache(maxsize=8)
def _nominal(spec: CampaignSpec) -> dict:
    return apply_overrides(spec.params, _scenario_channels(spec.scenario, spec.sensors))


# ---- one run ----------------------------------------------------------------------------------

def _duration(spec: CampaignSpec) -> float:
    from tvc_core.scenarios import scenario
    return scenario(spec.scenario).duration_s if spec.duration_s is None else spec.duration_s


def command(spec: CampaignSpec, controller: str, noise_seed: int, plant_file: str,
            params_file: str = '') -> str:
    """The ``tvc sim`` command that runs one row of the campaign and prints its metrics."""
    import shlex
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
    from .kernel import simulate_compiled
    from tvc_core.report import report_object
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    overrides, noise_seed = draw(spec, run)
    nominal = _nominal(spec)
    plants = apply_overrides(overrides, nominal, PLANT_SECTIONS)
    run_loop = simulate_compiled if engine == 'compiled' else simulate
    result = run_loop(nominal, plant_configs=plants, controller=controller,
                      duration_s=_duration(spec), seed=noise_seed,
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


def _one_blas_thread() -> None:
    """One BLAS thread in this process for good: the runs are parallel already, and
    OpenBLAS's threads on tiny matrices cost more than they give (the plant's expm took
    10-100 times longer with them on a busy 2-core machine)."""
    if not _LIMITED:
        from threadpoolctl import threadpool_limits
        _LIMITED.append(threadpool_limits(1))


def run_batch(spec: CampaignSpec, runs: list[int], engine: str = 'compiled') -> list[dict]:
    """The rows of ``runs``, every controller of the spec on each (a task of the campaign; it
    runs where the engine puts it: here, a local process or a Dask worker)."""
    _one_blas_thread()
    return [run_one(spec, run, c, engine) for run in runs for c in spec.controllers]


def code_fingerprint() -> str:
    """What a run's result depends on besides its inputs: the source of tvc_core (the loop)
    and of this package (the kernel, the draws) and the versions of the numerical libraries.
    Every Dask worker must have the same for the same bits."""
    import numba
    import scipy
    import tvc_core
    h = hashlib.sha256()
    for package in (tvc_core.__file__, __file__):
        here = os.path.dirname(os.path.abspath(package))
        for name in sorted(os.listdir(here)):
            if name.endswith('.py'):
                with open(os.path.join(here, name), 'rb') as f:
                    h.update(name.encode() + b'\0' + f.read())
    h.update(f'numpy {np.__version__} scipy {scipy.__version__} numba {numba.__version__}'
             .encode())
    return h.hexdigest()[:16]


# ---- the campaign ---------------------------------------------------------------------------

class _Store:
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
            _write_atomic(ident, json.dumps(mine, indent=2))
        self.params_file = ''
        if spec.params:
            self.params_file = os.path.join(self.out, 'params.yaml')
            import yaml
            _write_atomic(self.params_file, yaml.safe_dump(spec.params, sort_keys=False))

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
            _write_atomic(self.plant_file(run), f'# run {run} of {self.spec.source}\n'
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


def _write_atomic(path: str, text: str) -> None:
    with open(path + '.tmp', 'w', encoding='utf-8') as f:
        f.write(text)
    os.replace(path + '.tmp', path)


def _local_pool(jobs: int):
    """``jobs`` worker processes, forked when that is safe (they inherit the compiled kernel),
    else spawned."""
    import multiprocessing
    from tvc_core.sim import can_fork
    ctx = multiprocessing.get_context('fork' if can_fork() else 'spawn')
    return ctx.Pool(jobs, initializer=_one_blas_thread)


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
                        'scipy and numba on every worker')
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
    store = _Store(out, spec)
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


def _finish(store: _Store, spec: CampaignSpec, table, envelopes: dict, summary: dict,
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
    _write_atomic(os.path.join(store.out, 'summary.json'), json.dumps(summary, indent=2))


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
                         'duration_s': _duration(spec), 'sensors': spec.sensors,
                         'out': out},
            'dispersed': {d.key: d.describe() for d in spec.dispersions},
            'controllers': controllers,
            'files': {'table': os.path.join(out, 'runs.parquet'),
                      'summary': os.path.join(out, 'summary.json'),
                      'error_envelope': os.path.join(out, 'error_envelope.npz'),
                      'plants': os.path.join(out, 'runs')}}


def print_summary(summary: dict, stream=None) -> None:
    """The human-readable form of :func:`summarize`."""
    import sys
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
        for w in s['worst'][:3]:
            state = 'pass' if w['pass'] else 'FAIL ' + ', '.join(w['failed'])
            plant = ', '.join(f'{k} {v:.4g}' if isinstance(v, float) else f'{k} {v}'
                              for k, v in w['plant'].items())
            print(f'  worst run {w["run"]}: max error {w["max_abs_error_deg"]} deg, {state}; '
                  f'{plant}\n    {w["command"]}', file=stream)
    print(f'results in {c["out"]} (runs.parquet, summary.json, figures/)', file=stream)
