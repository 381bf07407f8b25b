"""tvc_core.fpmath: exp, sin and cos of IEEE arithmetic alone, against the C library (itself
within one unit in the last place of the truth) and exact values; the constants it derives
against their known values; the compiled copies (numba) against the Python functions, bit for
bit; and the sampler of the campaigns' truncated normals against scipy.stats."""

from fractions import Fraction
import math
import random

import numpy as np
import pytest
from scipy import stats

from tvc_core import fpmath


def ulps(got: float, want: float) -> float:
    return 0.0 if got == want else abs(got - want) / math.ulp(want)


def worst(fn, ref, xs) -> float:
    return max(ulps(fn(x), ref(x)) for x in xs)


RNG = random.Random(19)
RANGES = {
    'exp': [RNG.uniform(-745.0, 709.7) for _ in range(20000)]
    + [RNG.uniform(-1.0, 1.0) for _ in range(20000)],
    'trig, |x| < 10': [RNG.uniform(-10.0, 10.0) for _ in range(20000)],
    'trig, medium': [RNG.uniform(-8e5, 8e5) for _ in range(20000)],
    'trig, huge': [RNG.uniform(-1.0, 1.0) * 10.0 ** RNG.uniform(6.0, 308.0)
                   for _ in range(5000)],
    'trig, near k pi/2': [k * math.pi / 2 for k in range(-3000, 3000)],
}


def test_exp_within_two_units_of_the_c_library():
    # the C library is within one unit of e^x, fpmath within one of it
    assert worst(fpmath.exp, math.exp, RANGES['exp']) <= 2.0


@pytest.mark.parametrize('where', [k for k in RANGES if k.startswith('trig')])
def test_sin_and_cos_within_two_units_of_the_c_library(where):
    xs = RANGES[where]
    assert worst(fpmath.sin, math.sin, xs) <= 2.0
    assert worst(fpmath.cos, math.cos, xs) <= 2.0


def test_exact_values_and_the_edges():
    assert fpmath.exp(0.0) == 1.0 and fpmath.exp(-0.0) == 1.0
    assert ulps(fpmath.exp(1.0), math.e) <= 1.0
    assert fpmath.exp(709.78) < math.inf and fpmath.exp(709.79) == math.inf
    assert fpmath.exp(-745.1) == 5e-324 and fpmath.exp(-746.0) == 0.0
    assert fpmath.exp(math.inf) == math.inf and fpmath.exp(-math.inf) == 0.0
    assert math.isnan(fpmath.exp(math.nan))
    for zero in (0.0, -0.0):
        assert math.copysign(1.0, fpmath.sin(zero)) == math.copysign(1.0, zero)
        assert fpmath.cos(zero) == 1.0
    assert fpmath.sin(1e-300) == 1e-300 and fpmath.cos(1e-300) == 1.0
    assert fpmath.sin(1e22) == -0.8522008497671888     # a classic of argument reduction
    for bad in (math.inf, -math.inf, math.nan):
        assert math.isnan(fpmath.sin(bad)) and math.isnan(fpmath.cos(bad))


def test_the_medium_and_the_exact_reduction_agree_where_they_meet():
    """Just below MEDIUM_RAD sin_medium reduces; the exact integer reduction gives the same
    within a unit there."""
    for x in np.linspace(fpmath.MEDIUM_RAD * 0.9, fpmath.MEDIUM_RAD, 2000)[:-1]:
        x = float(x)
        for q in (0, 1):
            assert ulps(fpmath.sin_medium(x, q), fpmath._sin_exact(x, q)) <= 1.0


def test_the_derived_constants():
    assert fpmath.LN2 == 0.6931471805599453
    pio2 = Fraction(fpmath._P1) + Fraction(fpmath._P2) + Fraction(fpmath._P3)
    assert float(pio2) == math.pi / 2
    # P1 and P2 carry 33 bits, so their products with a quadrant count under 2^20 are exact
    for piece in (fpmath._P1, fpmath._P2):
        num, den = piece.as_integer_ratio()
        assert num.bit_length() <= 33
    assert fpmath._POW2_HI[0] == 1.0 and fpmath._POW2_HI[32] == math.sqrt(2.0)
    assert all(ulps(h, 2.0 ** (j / 64)) <= 0.5 for j, h in enumerate(fpmath._POW2_HI))


def test_numba_compiles_the_same_bits():
    numba = pytest.importorskip('numba')
    exp = numba.njit(fpmath.exp)
    sin_medium = numba.njit(fpmath.sin_medium)
    for x in RANGES['exp'][:5000]:
        assert exp(x) == fpmath.exp(x)
    for x in RANGES['trig, medium'][:5000] + RANGES['trig, near k pi/2']:
        for q in (0, 1):
            assert sin_medium(x, q) == fpmath.sin_medium(x, q)


@pytest.mark.parametrize('mean, sd, lo, hi', [
    (0.0, 2.618e-4, -7.854e-4, 7.854e-4),     # the shipped campaign's transducer offset (3 sd)
    (1.0, 2.0, 0.5, 1.5),                     # narrower than sd: the uniform proposal
    (0.0, 1.0, 0.0, 4.0),                     # one-sided
])
def test_truncated_normal_draws_follow_the_truncated_normal(mean, sd, lo, hi):
    from tvc_campaign.distributions import truncated_normal
    rng = np.random.default_rng(7)
    xs = np.array([truncated_normal(rng, mean, sd, lo, hi) for _ in range(4000)])
    assert np.all((xs >= lo) & (xs <= hi))
    law = stats.truncnorm((lo - mean) / sd, (hi - mean) / sd, loc=mean, scale=sd)
    assert stats.kstest(xs, law.cdf).pvalue > 1e-3
