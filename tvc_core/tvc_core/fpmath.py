"""exp, sin and cos from IEEE-754 arithmetic alone: the same bits on every machine.

The C library's elementary functions are not the same everywhere. glibc picks, by CPU, a
variant built with fused multiply-adds or one without; other versions and other C libraries
compute them otherwise; each rounds its last bit its own way. In a closed loop with a sign
law one such bit grows into another trajectory (docs/testing.md, "Same results on every
machine"). No library on PyPI computes them portably at the cost of a C call, so they are
written here: only +, -, *, / (each correctly rounded by IEEE 754, the same on every
machine), exact scalings by powers of two, and integers. They are accurate to about one unit
in the last place, not correctly rounded.

The constants (ln 2, pi/2, the table of 2^(j/64), the Taylor coefficients) are computed at
import with integer arithmetic, not typed in. :func:`exp` and :func:`sin_medium` read
nothing but floats, ints and tuples of this module, so numba compiles the very same source
for the campaign kernel (without fast-math: no reassociation, no contraction into fused
multiply-adds).
"""

from __future__ import annotations

import math
from math import floor, ldexp

__all__ = ['LN2', 'MEDIUM_RAD', 'cos', 'exp', 'sin', 'sin_medium']

_BITS = 1400    # fixed-point bits of the integer constants: pi/2 for any double's reduction


def _atan_inv(n: int, bits: int) -> int:
    """atan(1/n) * 2^bits, from its series, in integers (an error of a few units)."""
    total, term, k, n2 = 0, (1 << bits) // n, 1, n * n
    while term:
        total += term // k if k % 4 == 1 else -(term // k)
        term //= n2
        k += 2
    return total


def _ln2_fixed(bits: int) -> int:
    """ln 2 * 2^bits = 2 atanh(1/3) * 2^bits, in integers."""
    total, term, k = 0, (1 << bits) // 3, 1
    while term:
        total += term // k
        term //= 9
        k += 2
    return 2 * total


def _head(value: int, bits: int, width: int) -> tuple[float, int]:
    """The first ``width`` significant bits of ``value`` / 2^bits as a float (exact), and the
    integer rest."""
    shift = value.bit_length() - width
    head = (value >> shift) << shift
    return head / (1 << bits), value - head


# pi/2 = P1 + P2 + P3: two pieces of 33 bits, whose products with a quadrant count of up to
# 20 bits are exact, and the rest, rounded
_PIO2 = (4 * _atan_inv(5, _BITS + 8) - _atan_inv(239, _BITS + 8)) >> 7     # Machin, * 2 / 4
_P1, _rest = _head(_PIO2, _BITS, 33)
_P2, _rest = _head(_rest, _BITS, 33)
_P3 = _rest / (1 << _BITS)
_TWO_OVER_PI = (1 << (2 * _BITS)) // _PIO2 / (1 << _BITS)
MEDIUM_RAD = ldexp(_P1, 19)     # |x| below: sin_medium reduces (its quadrant count < 2^20)

_LN2_FIXED = _ln2_fixed(200)
LN2 = _LN2_FIXED / (1 << 200)                        # ln 2, correctly rounded
# ln 2 / 64 as a head of 36 bits (its product with |k| < 2^17 is exact) and a tail
_LN2_64_HI, _rest = _head(_LN2_FIXED, 206, 36)
_LN2_64_LO = _rest / (1 << 206)
_INV_LN2_64 = (64 << 200) / _LN2_FIXED


def _pow2_table() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """2^(j/64), j = 0..63, as a correctly rounded head and the rounded rest: the 64th root
    of 2^j taken as six exact integer square roots."""
    bits = 120
    heads, tails = [], []
    for j in range(64):
        v = 1 << (j + 64 * bits)
        for _ in range(6):
            v = math.isqrt(v)        # floor(sqrt(floor(sqrt(n)))) = floor(n^(1/4)), and so on
        head = v / (1 << bits)
        num, den = head.as_integer_ratio()
        tails.append((v * den - num * (1 << bits)) / (den << bits))
        heads.append(head)
    return tuple(heads), tuple(tails)


_POW2_HI, _POW2_LO = _pow2_table()
# Taylor coefficients 1/n!, correctly rounded: exp's on |r| <= ln2/128; sin's and cos's on
# |r| <= pi/4 (the first term left out is below 1e-19 of the result)
_E2, _E3, _E4, _E5, _E6 = (1 / math.factorial(n) for n in range(2, 7))
_S3, _S5, _S7, _S9, _S11, _S13, _S15, _S17 = (
    (-1) ** (n // 2) / math.factorial(n) for n in range(3, 18, 2))
_C4, _C6, _C8, _C10, _C12, _C14, _C16 = (
    (-1) ** (n // 2) / math.factorial(n) for n in range(4, 17, 2))
_EXP_OVER = 709.782712893384       # exp(x) overflows above (ln of the largest double)
_EXP_UNDER = -745.2                # exp(x) is below half the smallest subnormal under this
_TINY = 2.0 ** -27                 # sin x = x and cos x = 1 to the last bit below this


def exp(x: float) -> float:
    """e^x: x = k ln2/64 + r, e^x = 2^(k // 64) 2^(k % 64 / 64) e^r, e^r by its Taylor series
    to r^6 (|r| <= ln2/128). NaN for NaN, inf above 709.78, 0 below -745.2."""
    if not x < _EXP_OVER:
        return x if x != x else math.inf
    if x < _EXP_UNDER:
        return 0.0
    k = floor(x * _INV_LN2_64 + 0.5)
    head = x - k * _LN2_64_HI        # exact: k * HI is exact, and x lies within k * HI +- half
    tail = k * _LN2_64_LO
    r = head - tail
    lost = (head - r) - tail         # what r's rounding dropped
    p = r + r * r * (_E2 + r * (_E3 + r * (_E4 + r * (_E5 + r * _E6))))    # e^r - 1
    t = _POW2_HI[k & 63]
    y = t + (_POW2_LO[k & 63] + t * (p + lost))
    m = k >> 6
    if m > 1000:
        return ldexp(y, m - 1) * 2.0           # inf, not OverflowError, if it rounds over
    return ldexp(y, m)


def sin_medium(x: float, quarters: int = 0) -> float:
    """sin(x + quarters pi/2) for |x| < :data:`MEDIUM_RAD` (``quarters`` = 1: cos x).

    x = n pi/2 + r, with r as a double-double hi + lo (pi/2 in three pieces, 119 bits), then
    the Taylor series of sin r (to r^17) or cos r (to r^16), as (n + quarters) mod 4 says."""
    if -_TINY < x < _TINY:
        turn = quarters & 3
        return x if turn == 0 else (1.0 if turn == 1 else (-x if turn == 2 else -1.0))
    fn = float(floor(x * _TWO_OVER_PI + 0.5))
    t = x - fn * _P1                 # exact: fn * P1 is exact and near x
    a = fn * _P2                     # exact
    s = t - a                        # two-sum: s + e = t - a exactly
    bb = s - t
    lo = ((t - (s - bb)) - (a + bb)) - fn * _P3
    hi = s + lo
    lo = lo - (hi - s)               # fast two-sum: hi + lo = s + lo, |s| >= |lo|
    z = hi * hi
    turn = (int(fn) + quarters) & 3
    if turn == 0 or turn == 2:       # sin(hi + lo) = sin hi + lo cos hi
        q = _S3 + z * (_S5 + z * (_S7 + z * (_S9 + z * (_S11 + z * (_S13 + z * (
            _S15 + z * _S17))))))
        y = hi + (hi * z * q + lo * (1.0 - 0.5 * z))
    else:                            # cos(hi + lo) = cos hi - lo sin hi; 1 - w is exact
        half = 0.5 * z
        w = 1.0 - half
        q = _C4 + z * (_C6 + z * (_C8 + z * (_C10 + z * (_C12 + z * (_C14 + z * _C16)))))
        y = w + (((1.0 - w) - half) + (z * z * q - hi * lo))
    return y if turn < 2 else -y


def _sin_exact(x: float, quarters: int) -> float:
    """sin(x + quarters pi/2) for any finite x: reduced exactly in integers (pi/2 to 1400
    bits), then the series of :func:`sin_medium` on the rest, to first order in its tail."""
    num, den = x.as_integer_ratio()
    scaled = (num << _BITS) // den         # x * 2^_BITS, exact: den is 2^33 at most here
    n = (scaled + (_PIO2 >> 1)) // _PIO2
    rem = scaled - n * _PIO2               # |rem| <= pi/4 * 2^_BITS
    hi = rem / (1 << _BITS)
    hnum, hden = hi.as_integer_ratio()
    lo = (rem * hden - hnum * (1 << _BITS)) / (hden << _BITS)
    turns = n + quarters
    return sin_medium(hi, turns) + lo * sin_medium(hi, turns + 1)


def sin(x: float) -> float:
    """sin x for any float; NaN for NaN and the infinities."""
    if -MEDIUM_RAD < x < MEDIUM_RAD:
        return sin_medium(x)
    return _sin_exact(x, 0) if math.isfinite(x) else math.nan


def cos(x: float) -> float:
    """cos x for any float; NaN for NaN and the infinities."""
    if -MEDIUM_RAD < x < MEDIUM_RAD:
        return sin_medium(x, 1)
    return _sin_exact(x, 1) if math.isfinite(x) else math.nan
