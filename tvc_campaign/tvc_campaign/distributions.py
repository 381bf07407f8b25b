"""The distributions a campaign spec may give a plant parameter: one table of kinds.

Each kind (:data:`KINDS`) checks what a spec writes for it and draws from it, side by side:
``scale: [lo, hi]`` (a uniform factor on the nominal value), ``uniform: [lo, hi]``,
``normal: [mean, sd]`` with an optional ``truncate: [lo, hi]``, ``integers: [lo, hi]``
(inclusive), ``choice: [v1, v2, ...]`` with optional ``weights``, ``value: v``.

A kind is checked at its extremes (the ends of a range, every value of a choice, 6 standard
deviations of an untruncated normal) against the parameter's own range, so no draw can leave
it. Each value is drawn from the generator of one parameter of one run (:func:`stream`): the
campaign seed, the run index and the parameter's dotted name alone.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from tvc_core import fpmath
from tvc_core.params import CHANNEL_NAMES, check_value, ParameterError

__all__ = ['Dispersion', 'Kind', 'KINDS', 'DISTRIBUTIONS', 'dispersion', 'stream']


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
        text = KINDS[self.kind].describe(self.args)
        if self.truncate:
            text += f' truncated to {list(self.truncate)}'
        if self.weights:
            text += f' weights {list(self.weights)}'
        return text


@dataclass(frozen=True)
class Given:
    """What a spec gives one parameter, as a kind checks it."""

    key: str                  # where it stands in the spec: plant.<part>.<section>.<name>
    kind: str
    value: Any                # the kind's own entry, e.g. [lo, hi]
    options: dict             # the entry's other keys (truncate, weights)
    nominals: set             # the nominal values of the channels it disperses
    problem: Callable[[Any], str]   # why a value is not one of the parameter's ('' if it is)

    def reaches(self, v: Any) -> None:
        """ParameterError if the distribution reaches ``v`` and ``v`` is out of range."""
        problem = self.problem(v)
        if problem:
            raise ParameterError(f'{self.key}: {self.kind} {self.value!r} reaches {problem}')


def _numbers(key: str, value: Any, what: str, count: int | None = 2) -> tuple:
    """``value`` as a tuple of ``count`` finite numbers, else ParameterError naming ``key``."""
    ok = isinstance(value, list) and (count is None or len(value) == count) and value and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        for v in value)
    if not ok:
        raise ParameterError(f'{key} = {value!r}: expected {what}')
    return tuple(value)


class Kind:
    """One kind of distribution: the parameter types it suits, the options it takes, how it
    checks what a spec gives it and how it draws a value."""

    name = ''
    suits: tuple = ()                 # parameter types ('float', 'int'); () = every type
    options: dict = {}                # option -> the refusal when another kind is given it

    def check(self, given: Given) -> tuple[tuple, tuple | None, tuple | None]:
        """(args, truncate, weights) of a valid entry; else ParameterError naming the key."""
        raise NotImplementedError

    def draw(self, d: Dispersion, rng: np.random.Generator, nominal: Any) -> Any:
        """One value of ``d`` from ``rng``; ``nominal`` is the parameter's nominal value."""
        raise NotImplementedError

    def describe(self, args: tuple) -> str:
        return f'{self.name} {list(args)}'


class _Scale(Kind):
    name, suits = 'scale', ('float',)

    def check(self, given):
        args = _numbers(given.key, given.value, '[lo, hi], factors on the nominal value')
        if len(given.nominals) > 1:
            raise ParameterError(f'{given.key}: scale needs one nominal value, and the channels '
                                 f'have {sorted(given.nominals)}; give it per channel')
        if not 0.0 <= args[0] <= args[1]:
            raise ParameterError(f'{given.key} = {given.value!r}: expected 0 <= lo <= hi')
        for a in args:
            given.reaches(a * next(iter(given.nominals)))
        return args, None, None

    def draw(self, d, rng, nominal):
        return nominal * float(rng.uniform(d.args[0], d.args[1]))


class _Range(Kind):
    """Both ends of [lo, hi] are values of the parameter."""

    what = '[lo, hi]'

    def check(self, given):
        args = _numbers(given.key, given.value, self.what)
        if args[0] > args[1] or not all(isinstance(a, self.type) for a in args):
            raise ParameterError(f'{given.key} = {given.value!r}: expected {self.what} with '
                                 'lo <= hi')
        for a in args:
            given.reaches(a)
        return args, None, None


class _Uniform(_Range):
    name, suits, type = 'uniform', ('float',), (int, float)

    def draw(self, d, rng, nominal):
        return float(rng.uniform(d.args[0], d.args[1]))


class _Integers(_Range):
    name, suits, type = 'integers', ('int',), int
    what = '[lo, hi], integers (both included)'

    def draw(self, d, rng, nominal):
        return int(rng.integers(d.args[0], d.args[1], endpoint=True))


class _Normal(Kind):
    name, suits = 'normal', ('float',)
    options = {'truncate': 'truncate goes with normal only'}
    REACH_SD = 6.0             # a draw beyond 6 sd is as good as never; beyond, refuse

    def check(self, given):
        args = _numbers(given.key, given.value, '[mean, standard deviation]')
        if args[1] < 0.0:
            raise ParameterError(f'{given.key} = {given.value!r}: the standard deviation must '
                                 'be >= 0')
        if 'truncate' not in given.options:
            for a in (args[0] - self.REACH_SD * args[1], args[0] + self.REACH_SD * args[1]):
                problem = given.problem(a)
                if problem:
                    raise ParameterError(f'{given.key}: normal {given.value!r} can draw values '
                                         f'out of range ({problem}); add truncate: [lo, hi]')
            return args, None, None
        raw = given.options['truncate']
        truncate = _numbers(f'{given.key}.truncate', raw, '[lo, hi]')
        if not truncate[0] <= args[0] <= truncate[1] or truncate[0] == truncate[1]:
            raise ParameterError(f'{given.key}.truncate = {raw!r}: expected lo < hi around the '
                                 'mean')
        for a in truncate:
            given.reaches(a)
        return args, truncate, None

    def draw(self, d, rng, nominal):
        mean, sd = d.args
        if d.truncate is None or sd == 0.0:
            return float(rng.normal(mean, sd))
        return truncated_normal(rng, mean, sd, *d.truncate)


def truncated_normal(rng: np.random.Generator, mean: float, sd: float, lo: float,
                     hi: float) -> float:
    """A draw of the normal (mean, sd) conditioned on [lo, hi], an interval holding the mean:
    by rejection, exact, and the same bits on every machine (an inverse CDF would need
    scipy.special's ndtr, which calls the C library's functions). From the normal itself when
    the interval is at least sd wide (it then holds a third of the mass or more), else from a
    uniform on it, kept with probability exp(-(x - mean)^2 / (2 sd^2)) (at least e^-1/2)."""
    if hi - lo >= sd:
        while True:
            x = float(rng.normal(mean, sd))
            if lo <= x <= hi:
                return x
    while True:
        x = float(rng.uniform(lo, hi))
        z = (x - mean) / sd
        if float(rng.uniform()) < fpmath.exp(-0.5 * z * z):
            return x


class _Choice(Kind):
    name = 'choice'
    options = {'weights': 'weights go with choice only'}

    def check(self, given):
        if not isinstance(given.value, list) or not given.value:
            raise ParameterError(f'{given.key} = {given.value!r}: expected a list of values')
        args = tuple(given.value)
        for a in args:
            given.reaches(a)
        if 'weights' not in given.options:
            return args, None, None
        raw = given.options['weights']
        weights = _numbers(f'{given.key}.weights', raw, f'{len(args)} weights, one per value',
                           len(args))
        if any(w < 0 for w in weights) or sum(weights) <= 0:
            raise ParameterError(f'{given.key}.weights = {raw!r}: expected non-negative '
                                 'weights with a positive sum')
        return args, None, weights

    def draw(self, d, rng, nominal):
        p = None if d.weights is None else np.asarray(d.weights) / sum(d.weights)
        return d.args[int(rng.choice(len(d.args), p=p))]


class _Value(Kind):
    name = 'value'

    def check(self, given):
        given.reaches(given.value)
        return (given.value,), None, None

    def draw(self, d, rng, nominal):
        return d.args[0]

    def describe(self, args):
        return f'{args[0]!r}'


KINDS = {k.name: k for k in (_Scale(), _Uniform(), _Normal(), _Integers(), _Choice(),
                             _Value())}
DISTRIBUTIONS = tuple(KINDS)
_OPTIONS = {option: (kind, refusal) for kind in KINDS.values()
            for option, refusal in kind.options.items()}


def dispersion(key: str, part: str, section: str, f: dataclasses.Field, dist: Any,
               nominal: dict) -> Dispersion:
    """The :class:`Dispersion` of what the spec gives parameter ``f`` of ``section`` at ``key``
    (``part``: 'common' or a channel; ``nominal``: the channels' nominal configurations);
    ParameterError naming the key when it is not one valid distribution."""
    if not isinstance(dist, dict):
        raise ParameterError(f'{key} = {dist!r}: expected a distribution, one of '
                             + ', '.join(f'{{{d}: ...}}' for d in DISTRIBUTIONS))
    kinds = [k for k in dist if k in KINDS]
    extra = sorted(set(dist) - set(KINDS) - set(_OPTIONS), key=str)
    if extra or len(kinds) != 1:
        bad = extra[0] if extra else '/'.join(kinds) or '(none)'
        raise ParameterError(f'{key}: {bad}: expected exactly one distribution of '
                             + ', '.join(DISTRIBUTIONS) + ' (' + ', '.join(
                                 f'{owner.name} may add {option}'
                                 for option, (owner, _) in _OPTIONS.items()) + ')')
    kind = KINDS[kinds[0]]
    for option, (owner, refusal) in _OPTIONS.items():
        if option in dist and owner is not kind:
            raise ParameterError(f'{key}: {refusal}')
    typ = getattr(f.type, '__name__', f.type)      # 'float', 'int', 'str'
    allowed = [k.name for k in KINDS.values() if not k.suits or typ in k.suits]
    if kind.name not in allowed:
        raise ParameterError(f'{key}: {kind.name} does not suit a parameter of type {typ}; '
                             'use ' + ', '.join(allowed))
    name = f'{part}.{section}.{f.name}'

    def problem(v: Any) -> str:
        try:
            check_value(name, v, f)
        except ParameterError as exc:
            return str(exc)
        return ''

    channels = CHANNEL_NAMES if part == 'common' else (part,)
    nominals = {getattr(getattr(nominal[c], section), f.name) for c in channels}
    args, truncate, weights = kind.check(Given(
        key, kind.name, dist[kind.name], {o: dist[o] for o in kind.options if o in dist},
        nominals, problem))
    if typ == 'float':
        args = tuple(float(a) if isinstance(a, int) and not isinstance(a, bool) else a
                     for a in args)
    return Dispersion(part, section, f.name, kind.name, args, truncate, weights)


def stream(seed: int, run: int, key: str) -> np.random.Generator:
    """The generator of one parameter of one run: from the campaign seed, the run index and
    the parameter's name alone."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        seed, spawn_key=(run, zlib.crc32(key.encode())))))
