"""Adaptive fuzzy friction estimate of the paper, eqs. (16)-(18) and (24).

M Gaussian membership functions on each input (nozzle angle and nozzle rate), M x M rules
"IF th_n is A^l1 AND th_n' is A^l2 THEN Fn is B^l1l2", singleton fuzzification, product
inference and centre-of-gravity defuzzification:

.. math::

    \\hat F_n = \\rho^T \\xi(\\theta),\\qquad
    \\xi^{l_1 l_2} = \\frac{\\mu_{A^{l_1}}(\\theta_n)\\,\\mu_{A^{l_2}}(\\dot\\theta_n)}
                          {\\sum_{l_1}\\sum_{l_2}\\mu_{A^{l_1}}(\\theta_n)\\,\\mu_{A^{l_2}}(\\dot\\theta_n)}

With product inference the denominator factorises, so xi is the outer product of the two
normalised membership vectors. Neighbouring sets cross at 0.5, so in units of the spacing s
the membership of set i is 2^(-4 (u - i)^2), u = (theta - c_0) / s, and each is the next one
times 2^(8 (u - i) - 4): two exponentials per input, at the nearest centre, give all M, the
rest exact powers of two (:func:`memberships`). The adaptive law (24) is integrated with
forward Euler and projected onto the box |rho| <= bound, which bounds the estimate (xi sums
to one).
"""

from __future__ import annotations

import math
from operator import mul
from typing import NamedTuple

from .fpmath import exp, LN2

__all__ = ['FuzzyFriction', 'FuzzyConstants', 'memberships', 'ratio_steps']


def ratio_steps(sets: int) -> tuple[float, ...]:
    """2^(4 - 8k), k = 0..sets-1: the factor from set j + k - 1 to set j + k (and from
    j - k + 1 to j - k) besides 2^(+-8 d), as :func:`memberships` takes them (exact)."""
    return tuple(math.ldexp(1.0, 4 - 8 * k) for k in range(sets))


def memberships(u: float, steps: tuple[float, ...]) -> list[float]:
    """mu_i = 2^(-4 (u - i)^2), i = 0..M-1, of a position ``u`` in [0, M - 1] in units of
    the spacing (eq. 16 with neighbours crossing at 0.5), ``steps`` = ratio_steps(M): from
    the nearest centre j, whose membership needs one exponential, by the ratio
    2^(8 (u - i) - 4) to the next set (one exponential more, and its inverse); NaN for a
    NaN position."""
    if u != u:
        return [u] * len(steps)
    j = int(u + 0.5)
    d = u - j                                      # |d| <= 1/2
    peak = exp(-4.0 * LN2 * d * d)
    up = exp(8.0 * LN2 * d)
    down = 1.0 / up
    m = peak
    right = [peak]
    for f in steps[1:len(steps) - j]:
        m = m * up * f
        right.append(m)
    m = peak
    left = []
    for f in steps[1:j + 1]:
        m = m * down * f
        left.append(m)
    left.reverse()
    return left + right


class FuzzyConstants(NamedTuple):
    """What :meth:`FuzzyFriction.evaluate` and :meth:`FuzzyFriction.adapt` read besides rho and
    the ratio steps, for the compiled mirror of them (tvc_campaign.kernel)."""

    sets: int                   # M
    range1: float               # the inputs are clipped to +- these: angle [rad], rate [rad/s]
    range2: float
    inv_spacing1: float         # 1 / the spacing of each input's centres
    inv_spacing2: float
    friction_bound_nm: float    # the projection bound of rho


class FuzzyFriction:
    """M x M Gaussian fuzzy system with an adaptable consequent vector rho.

    Parameters
    ----------
    sets : int
        M, membership functions per input.
    angle_range_rad, rate_range_rad_s : float
        The centres span +- these (the paper: 6 deg and 6 deg/s); inputs are clipped to them.
    bound_nm : float
        Projection bound: every rho, and so the estimate, stays within +- this.
    """

    def __init__(self, sets: int, angle_range_rad: float, rate_range_rad_s: float,
                 bound_nm: float) -> None:
        if sets < 2:
            raise ValueError(f'sets = {sets!r}: need at least 2 membership functions')
        self.sets = sets
        self.bound = bound_nm
        self.ranges = (angle_range_rad, rate_range_rad_s)
        # centres at -r + i s, s = 2 r / (M - 1): u = (v + r) / s
        self.inv_spacing = tuple((sets - 1) / (2.0 * r) for r in self.ranges)
        self.steps = ratio_steps(sets)
        self.rho = [0.0] * (sets * sets)      # l1 major: rho[l1 * M + l2]
        self._products = [0.0] * (sets * sets)  # mu_l1 mu_l2 of the last evaluation
        self._inv_total = 0.0                   # 1 / sum of the products
        self._rho_max = 0.0                     # an upper bound of max |rho|

    def evaluate(self, nozzle_angle_rad: float, nozzle_rate_rad_s: float) -> float:
        """F_hat = rho^T xi (eq. 17); remembers xi for the next :meth:`adapt`."""
        (r1, r2), (s1, s2), steps = self.ranges, self.inv_spacing, self.steps
        v = r1 if nozzle_angle_rad > r1 else (-r1 if nozzle_angle_rad < -r1 else nozzle_angle_rad)
        m1 = memberships((v + r1) * s1, steps)
        v = r2 if nozzle_rate_rad_s > r2 else (-r2 if nozzle_rate_rad_s < -r2
                                               else nozzle_rate_rad_s)
        m2 = memberships((v + r2) * s2, steps)
        # product inference; the denominator of (18) factorises into the two sums
        self._inv_total = inv = 1.0 / (sum(m1) * sum(m2))
        self._products = prod = [a * b for a in m1 for b in m2]
        return sum(map(mul, self.rho, prod)) * inv                          # (16), (17)

    def regressor(self) -> list[float]:
        """xi of the last evaluation (eq. 18), l1 major."""
        inv = self._inv_total
        return [p * inv for p in self._products]

    def adapt(self, gain: float) -> None:
        """rho += gain * xi, projected onto |rho| <= bound (eq. 24, ``gain`` = T lam1 b s)."""
        g = gain * self._inv_total
        self.rho = rho = [r + g * p for r, p in zip(self.rho, self._products)]
        # xi sums to one, so no rho moved by more than |gain|; clip only when a bound is near
        self._rho_max += abs(gain)
        if self._rho_max > self.bound:
            hi = self.bound
            self.rho = rho = [hi if r > hi else (-hi if r < -hi else r) for r in rho]
            self._rho_max = max(map(abs, rho))

    def reset(self) -> None:
        self.rho = [0.0] * (self.sets * self.sets)
        self._rho_max = 0.0

    @property
    def parameters(self) -> list[float]:
        """rho flattened row by row (l1 major); a new list after every change, never mutated."""
        return self.rho

    def kernel_constants(self) -> FuzzyConstants:
        """The constants :meth:`evaluate` and :meth:`adapt` read (with :attr:`steps`)."""
        return FuzzyConstants(sets=self.sets, range1=self.ranges[0], range2=self.ranges[1],
                              inv_spacing1=self.inv_spacing[0],
                              inv_spacing2=self.inv_spacing[1], friction_bound_nm=self.bound)
