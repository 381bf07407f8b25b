"""A campaign's spec: what it runs, and the plant each run draws.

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

The distributions are those of :mod:`tvc_campaign.distributions`. Optional keys:
``duration_s``, ``sensors`` ('realistic' or 'ideal'), ``spec`` (lines to judge each run on
besides the scenario's, ``"METRIC OP BOUND"`` as ``tvc sim --spec-line``: a line on a metric
the scenario judges replaces its line)::

    duration_s: 3.0
    spec: ['hunting_amplitude_deg <= 0', 'response_time_5pct_s < 0.15']

Reproducible run by run: each drawn value comes from a generator seeded with
``SeedSequence(seed, spawn_key=(run, crc32(key)))`` -- the campaign seed, the run index and the
parameter's name alone -- so a run's plant is the same whatever the workers, their number, the
engine, or the other dispersions of the spec; the sensor noise of run i is seeded the same
way (:func:`draw`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import zlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from tvc_core.controllers import check_name, LawError
from tvc_core.options import SEED_MAX
from tvc_core.params import (apply_overrides, ChannelConfig, CHANNEL_NAMES, ParameterError,
                             PLANT_SECTIONS, read_yaml)
from tvc_core.scenarios import scenario as scenario_of, SCENARIOS
from tvc_core.sim import simulate
from tvc_core.spec import parse_spec_line, SpecError

from .distributions import dispersion, KINDS, stream

__all__ = ['CampaignSpec', 'load_spec', 'parse_spec', 'draw', 'nominal_channels']

_SPEC_KEYS = ('scenario', 'controllers', 'runs', 'seed', 'duration_s', 'sensors', 'params',
              'plant', 'spec')
_NOISE_KEY = 'sensor noise'       # the stream the run's sensor-noise seed is drawn from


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
    spec_lines: tuple = ()         # (metric, op, bound) besides the scenario's

    @property
    def params(self) -> dict:
        return json.loads(self.params_json) if self.params_json else {}

    @property
    def run_duration_s(self) -> float:
        """The simulated time of each run: the spec's, else the scenario's."""
        return (scenario_of(self.scenario).duration_s if self.duration_s is None
                else self.duration_s)

    def identity(self) -> dict:
        """What must not change for a campaign to resume (everything but the run count)."""
        d = dataclasses.asdict(self)
        d.pop('runs')
        d.pop('source')
        if not d['spec_lines']:           # as a campaign written before there were any
            d.pop('spec_lines')
        d['dispersions'] = [dataclasses.asdict(x) for x in self.dispersions]
        return json.loads(json.dumps(d))


def load_spec(path: str, params_path: str | None = None, *,
              controllers: list | None = None) -> CampaignSpec:
    """Read and validate a spec file, with the overrides of the ``--params`` file
    ``params_path`` (if given) on top of its ``params``: a key in both takes the file's value,
    as if it had been written into the spec; ``controllers``, if given, instead of the spec's
    (as if written there). ParameterError names the file and the key."""
    data = read_yaml(path)
    if controllers is not None and isinstance(data, dict):
        data = {**data, 'controllers': controllers}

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
        apply_overrides(extra, nominal_channels(spec))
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
            and all(isinstance(c, str) for c in controllers)
            and len(set(controllers)) == len(controllers)):
        raise ParameterError(f'controllers = {controllers!r}: expected a list of distinct '
                             "names of laws (tvc controllers lists them) or 'module:Class'")
    for c in controllers:
        try:
            check_name(c)
        except LawError as exc:
            raise ParameterError(f'controllers = {controllers!r}: expected a list of distinct '
                                 f'names of laws; {exc}') from None
    runs = _integer('runs', data.get('runs', 100), 1, 10_000_000)
    seed = _integer('seed', data.get('seed', 0), 0, SEED_MAX)
    duration = data.get('duration_s')
    if duration is not None and (isinstance(duration, bool) or not isinstance(
            duration, (int, float)) or not 0.0 < duration <= 1e6):
        raise ParameterError(f'duration_s = {duration!r}: expected a number in (0, 1e6] s')
    sensors = data.get('sensors', 'realistic')
    if sensors not in ('realistic', 'ideal'):
        raise ParameterError(f"sensors = {sensors!r}: not one of 'realistic', 'ideal'")
    lines = data.get('spec') or []
    if isinstance(lines, str):
        lines = [lines]
    if not isinstance(lines, list):
        raise ParameterError(f'spec = {lines!r}: expected a list of "METRIC OP BOUND" lines')
    try:
        spec_lines = tuple(parse_spec_line(line) for line in lines)
    except SpecError as exc:
        raise ParameterError(f'spec: {exc}') from None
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
                        if params else '', source=source, spec_lines=spec_lines)
    # the extremes of each distribution are checked above; the rules spanning several
    # parameters (a dead-zone edge, the transducer range) on the first run's plant
    try:
        plants = apply_overrides(draw(spec, 0)[0], nominal, PLANT_SECTIONS)
    except ParameterError as exc:
        raise ParameterError(f'plant (run 0): {exc}') from None
    # and what only a set-up checks (a sensor rate that does not divide the loop's): the
    # first sample of run 0 of each controller, before anything is written
    for controller in spec.controllers:
        try:
            simulate(nominal, plant_configs=plants, controller=controller, duration_s=1e-3,
                     literal_gains=scenario_of(spec.scenario).literal_gains,
                     record_adaptive=False)
        except (ParameterError, LawError) as exc:
            raise ParameterError(f'run 0 ({controller}): {exc}') from None
    return spec


def _integer(key: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ParameterError(f'{key} = {value!r}: expected an integer in [{low}, {high}]')
    return value


@lru_cache(maxsize=8)
def _scenario_channels(name: str, sensors: str) -> dict:
    return scenario_of(name, sensors).channels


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
                out.append(dispersion(key, part, section, fields[name], dist, nominal))
    return tuple(out)


def draw(spec: CampaignSpec, run: int) -> tuple[dict, int]:
    """Run ``run``'s plant: the overrides ``{part: {section: {name: value}}}`` (a
    ``--plant-params`` file's content) and the seed of its sensor noise."""
    base = nominal_channels(spec)
    overrides: dict = {}
    for d in spec.dispersions:
        nominal = getattr(getattr(base[CHANNEL_NAMES[0] if d.part == 'common' else d.part],
                                  d.section), d.name)
        value = KINDS[d.kind].draw(d, stream(spec.seed, run, d.key), nominal)
        overrides.setdefault(d.part, {}).setdefault(d.section, {})[d.name] = value
    noise_seed = int(np.random.SeedSequence(spec.seed, spawn_key=(
        run, zlib.crc32(_NOISE_KEY.encode()))).generate_state(1, np.uint32)[0]) >> 1
    return overrides, noise_seed


@lru_cache(maxsize=8)
def nominal_channels(spec: CampaignSpec) -> dict:
    """The channels of the spec's scenario with its ``params``: what the controllers are given,
    and what each run's draws change for the plant."""
    for name in spec.controllers:     # a law named module:Class declares its section on import
        check_name(name)              # (in a worker process too)
    return apply_overrides(spec.params, _scenario_channels(spec.scenario, spec.sensors))
