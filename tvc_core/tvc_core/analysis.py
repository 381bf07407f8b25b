"""Why the law as printed diverges: the zero dynamics of the error e when k' > 1.

The sliding-mode law drives s, and with it e = x_ref - (1 - k') x_m - k' x_n, to zero. On
e = 0 the motor position is tied to the nozzle's, x_m = (x_ref - k' x_n) / (1 - k'), so the
shaft deflection is x_m - x_n = (x_ref - x_n) / (1 - k') and the nozzle obeys (eqs. 11, 12)

.. math::

    J_n \\ddot\\theta_n + V_n \\dot\\theta_n
        + \\left(B_n + \\frac{H^2 K_r}{1 - k'}\\right)\\theta_n = \\frac{H K_r}{1 - k'} x_{ref}

For k' > 1 the stiffness term is negative: the zero dynamics have a real root near
+sqrt(H^2 K_r / ((k' - 1) J_n)), about +1600 1/s for the paper's k' = 1.98, so the error
stays on the surface while the shaft winds up exponentially -- whatever the sample period.
For 0 <= k' < 1 the roots are a lightly damped pair (zeta ~ 0.002) at the shaft's stiffness.
"""

from __future__ import annotations

import math

import numpy as np

from . import fpmath
from .params import ActuatorParams

__all__ = ['zero_dynamics_roots', 'divergence_rate']


def zero_dynamics_roots(k_prime: float, p: ActuatorParams | None = None) -> np.ndarray:
    """Roots [1/s] of the nozzle's dynamics on e = 0 (no dead-zone), for weight ``k_prime``."""
    p = p or ActuatorParams()
    if k_prime == 1.0:
        raise ValueError("k' = 1: the error does not contain the motor position, the law's "
                         'gain g = [(1 - k\') Hm a1]^-1 is infinite')
    H, Kr = p.moment_arm_m, p.shaft_stiffness_n_per_m
    stiffness = p.nozzle_stiffness_nm_per_rad + H * H * Kr / (1.0 - k_prime)
    return np.roots([p.nozzle_inertia_kg_m2, p.nozzle_damping_nm_s_per_rad, stiffness])


def divergence_rate(k_prime: float, p: ActuatorParams | None = None) -> float:
    """Largest real part of the zero-dynamics roots [1/s]; > 0 means unstable."""
    return float(max(r.real for r in zero_dynamics_roots(k_prime, p)))


def doubling_time_s(k_prime: float, p: ActuatorParams | None = None) -> float:
    """Time in which the unstable zero dynamics double the shaft deflection (inf if stable)."""
    rate = divergence_rate(k_prime, p)
    return fpmath.LN2 / rate if rate > 0.0 else math.inf
