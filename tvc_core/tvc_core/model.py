"""Plant of one TVC channel: motor, ball screw, stiff shaft with dead-zone, nozzle (eqs. 4-15).

States, in this order: motor angle th_m [rad], motor rate [rad/s], nozzle angle th_n [rad],
nozzle rate [rad/s]. Inputs: motor torque u [N m] (saturated at the drive's limit) and the
disturbance torque w [N m] at the nozzle.

.. math::

    J_m \\ddot\\theta_m = u - N D(T_l) - V_m \\dot\\theta_m                      (8, 9)

    J_n \\ddot\\theta_n = D(T_l) - F_n - w,\\quad F_n = V_n\\dot\\theta_n + B_n\\theta_n  (11, 12)

    T_l = H K_r (H_m \\theta_m - H \\theta_n)                                     (11, 14, 15)

D is the dead-zone of eq. (4). Between two samples the input is held; the plant is linear in
each of its regions (dead-zone engaged above U+, in the gap, engaged below U-; nozzle free or
resting on a hard stop), so each region is integrated exactly by its matrix exponential. In a
sample in which the region changes, the interval is halved around the change, down to
dt / ``substeps``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import fpmath
from .linalg import expm
from .params import ActuatorParams, DisturbanceParams

__all__ = ['ActuatorConstants', 'ChannelPlant', 'PlantState', 'PlantStepConstants', 'deadzone',
           'disturbance_torque']


@dataclass(frozen=True)
class ActuatorConstants:
    """Constants derived from the actuator parameters (docs/model.md); the paper's symbols."""

    N: float        # motor torque per nozzle torque, Lb / (2 pi Ng H eta_m)        (10)
    Hm: float       # screw travel per motor radian, Lb / (2 pi Ng) [m/rad]         (13)
    H: float        # moment arm [m]
    nozzle_per_motor_rad: float  # nozzle angle per motor angle in a rigid shaft, Hm / H
    J_eq: float     # motor-side inertia of the rigid actuator, Jm + N Jn Hm / H [kg m^2]
    nozzle_stiffness: float  # H^2 Kr: shaft stiffness seen at the nozzle [N m/rad]

    @classmethod
    def of(cls, p: ActuatorParams) -> 'ActuatorConstants':
        H = p.moment_arm_m
        N = p.screw_lead_m / (2.0 * math.pi * p.gear_ratio * H * p.transmission_efficiency)
        Hm = p.screw_lead_m / (2.0 * math.pi * p.gear_ratio)
        return cls(N=N, Hm=Hm, H=H, nozzle_per_motor_rad=Hm / H,
                   J_eq=p.motor_inertia_kg_m2 + N * p.nozzle_inertia_kg_m2 * Hm / H,
                   nozzle_stiffness=H * H * p.shaft_stiffness_n_per_m)


def deadzone(v: float, upper: float, lower: float) -> float:
    """D(v) of eq. (4): v - U+ above U+, 0 in the gap, v - U- below U-."""
    if v >= upper:
        return v - upper
    if v <= lower:
        return v - lower
    return 0.0


def disturbance_torque(t: float, p: DisturbanceParams) -> float:
    """w(t) = A sin(2 pi f t + phase) on [start, end], else 0 (paper Sec. IV: 10 sin t)."""
    if p.amplitude_nm == 0.0 or t < p.start_s or t > p.end_s:
        return 0.0
    return p.amplitude_nm * fpmath.sin(2.0 * math.pi * p.frequency_hz * t + p.phase_rad)


@dataclass
class PlantState:
    """True state of one channel."""

    motor_angle_rad: float = 0.0
    motor_rate_rad_s: float = 0.0
    nozzle_angle_rad: float = 0.0
    nozzle_rate_rad_s: float = 0.0


class PlantStepConstants(NamedTuple):
    """What :meth:`ChannelPlant.step` reads besides its state, inputs and the matrices of
    :meth:`ChannelPlant.transition_matrices`: all that another implementation of the step (the
    compiled loop of tvc_campaign) may take from the plant."""

    tl_m: float             # Tl = tl_m th_m - tl_n th_n [N m/rad]                        (11)
    tl_n: float
    upper: float            # U+, U- of the dead-zone [N m]                                (4)
    lower: float
    has_deadzone: bool
    limit_rad: float        # the hard stop
    torque_limit_nm: float  # the drive's saturation
    H: float                # moment arm [m]
    Hm: float               # screw travel per motor radian [m/rad]                       (13)
    Kr: float               # shaft stiffness [N/m]
    Bn: float               # nozzle stiffness [N m/rad]                                  (12)
    finest: int             # the finest piece of a sample is dt / 2**finest


# Regions: index = 3 * stop + zone, zone 0: engaged above U+, 1: gap, 2: engaged below U-;
# stop 0: free, 1: resting on +limit, 2: resting on -limit.
_ZONE_UPPER, _ZONE_GAP, _ZONE_LOWER = 0, 1, 2


def _continuous(p: ActuatorParams, region: int) -> tuple[np.ndarray, np.ndarray]:
    """A and the input matrix for inputs (u, w, 1) of one region (index = 3 * stop + zone)."""
    d = ActuatorConstants.of(p)
    Jm, Jn = p.motor_inertia_kg_m2, p.nozzle_inertia_kg_m2
    HKr = d.H * p.shaft_stiffness_n_per_m
    stop, zone = divmod(region, 3)
    engaged = zone != _ZONE_GAP
    offset = {_ZONE_UPPER: -p.deadzone_upper_nm, _ZONE_GAP: 0.0,
              _ZONE_LOWER: -p.deadzone_lower_nm}[zone]
    # D(Tl) = c_m th_m + c_n th_n + offset, with Tl = H Kr (Hm th_m - H th_n)           (4, 11)
    c_m = HKr * d.Hm if engaged else 0.0
    c_n = -HKr * d.H if engaged else 0.0
    off = offset if engaged else 0.0
    A = np.zeros((4, 4))
    B = np.zeros((4, 3))
    A[0, 1] = 1.0
    A[1, 0] = -d.N * c_m / Jm                       # (8): - N D(Tl)
    A[1, 1] = -p.motor_damping_nm_s_per_rad / Jm     # (9): - Vm th_m'
    A[1, 2] = -d.N * c_n / Jm
    B[1, 0] = 1.0 / Jm
    B[1, 2] = -d.N * off / Jm
    if stop == 0:
        A[2, 3] = 1.0
        A[3, 0] = c_m / Jn                           # (11): D(Tl) - Fn - w
        A[3, 2] = (c_n - p.nozzle_stiffness_nm_per_rad) / Jn
        A[3, 3] = -p.nozzle_damping_nm_s_per_rad / Jn
        B[3, 1] = -1.0 / Jn
        B[3, 2] = off / Jn
    return A, B


@functools.lru_cache(maxsize=16)
def _discretisations(p: ActuatorParams, dt: float, finest: int) -> list:
    """Every region's exact zero-order-hold discretisation x+ = Phi x + Gamma (u, w, 1) for dt,
    dt/2, ..., dt/2^finest, as ``[level][region] -> (Phi, Gamma)`` (one stacked expm call)."""
    regions = [_continuous(p, r) for r in range(9)]
    stack = np.zeros(((finest + 1) * 9, 7, 7))
    for j in range(finest + 1):
        h = dt / (1 << j)
        for r, (A, B) in enumerate(regions):
            stack[9 * j + r, :4, :4] = A * h
            stack[9 * j + r, :4, 4:] = B * h
    E = expm(stack)
    phi, gam = E[:, :4, :4].tolist(), E[:, :4, 4:].tolist()       # as Python floats
    return [[(tuple(map(tuple, phi[9 * j + r])), tuple(map(tuple, gam[9 * j + r])))
             for r in range(9)] for j in range(finest + 1)]


class ChannelPlant:
    """Actuator and nozzle of one channel, integrated exactly between held inputs.

    Parameters
    ----------
    params : ActuatorParams
        Physical parameters.
    dt : float
        Sample period [s]: the input is held over each call of :meth:`step`.
    substeps : int
        The finest subdivision of a sample in which the plant changes region (rounded up to
        a power of two): the interval is halved around the change down to dt / substeps.
    """

    def __init__(self, params: ActuatorParams, dt: float, substeps: int = 64) -> None:
        self._configure(params, dt, substeps)
        # exact discretisations of every region for dt, dt/2, ..., dt/substeps (shared by
        # the channels of one actuator: both channels of a run have the same)
        self._levels = _discretisations(params, dt, self._finest)
        self.x = [0.0, 0.0, 0.0, 0.0]
        self.t = 0.0
        self.at_stop = 0          # 0 free, +1 on the upper stop, -1 on the lower stop
        self.last_torque_nm = 0.0  # applied (saturated) motor torque
        self.stop_hits = 0

    def _configure(self, params: ActuatorParams, dt: float, substeps: int) -> None:
        """What the model methods read: the parameters, constants, limits and the finest level
        of the sample's subdivision (ValueError for a bad ``dt`` or ``substeps``)."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt = {dt!r}: must be a positive, finite sample period')
        if substeps < 2:
            raise ValueError(f'substeps = {substeps!r}: must be >= 2 (it is rounded up to a '
                             'power of two)')
        self.params = params
        self.constants = ActuatorConstants.of(params)
        self.dt = dt
        self.substeps = substeps
        self.torque_limit_nm = params.torque_limit_nm
        self.limit_rad = params.nozzle_limit_rad
        self._upper = params.deadzone_upper_nm
        self._lower = params.deadzone_lower_nm
        self._has_deadzone = self._upper > 0.0 or self._lower < 0.0
        d = self.constants    # Tl = tl_m th_m - tl_n th_n                                 (11)
        self._tl_m = d.H * params.shaft_stiffness_n_per_m * d.Hm
        self._tl_n = d.H * params.shaft_stiffness_n_per_m * d.H
        self._finest = max(1, math.ceil(math.log2(substeps)))

    # ---- model --------------------------------------------------------------------------
    def _continuous(self, region: int) -> tuple[np.ndarray, np.ndarray]:
        """A and the input matrix for inputs (u, w, 1) of one region."""
        return _continuous(self.params, region)

    def shaft_torque_nm(self, x=None):
        """Tl = H Kr (x_m - x_n) (eq. 11); ``x`` a state, or states as rows of an array."""
        x = self.x if x is None else x
        d = self.constants
        return d.H * self.params.shaft_stiffness_n_per_m * (d.Hm * x[0] - d.H * x[2])

    def transmitted_torque_nm(self, x=None):
        """D(Tl): the torque the shaft passes to the nozzle (eq. 4)."""
        tl = self.shaft_torque_nm(x)
        if isinstance(tl, np.ndarray):
            up, lo = self._upper, self._lower
            return np.where(tl >= up, tl - up, np.where(tl <= lo, tl - lo, 0.0))
        return deadzone(tl, self._upper, self._lower)

    def friction_nm(self, x=None):
        """Fn = Vn th_n' + Bn th_n (eq. 12)."""
        x = self.x if x is None else x
        p = self.params
        return p.nozzle_damping_nm_s_per_rad * x[3] + p.nozzle_stiffness_nm_per_rad * x[2]

    def derivatives(self, x: list[float], u: float, w: float) -> list[float]:
        """Continuous-time right-hand side (free nozzle), for independent checks."""
        p = self.params
        u = min(max(u, -self.torque_limit_nm), self.torque_limit_nm)
        dtl = self.transmitted_torque_nm(x)
        return [x[1],
                (u - self.constants.N * dtl - p.motor_damping_nm_s_per_rad * x[1])
                / p.motor_inertia_kg_m2,
                x[3],
                (dtl - self.friction_nm(x) - w) / p.nozzle_inertia_kg_m2]

    # ---- integration -------------------------------------------------------------------
    def _zone(self, x: list[float]) -> int:
        if not self._has_deadzone:
            return _ZONE_UPPER if self._upper == 0.0 else _ZONE_GAP
        return self._zone_of(self._tl_m * x[0] - self._tl_n * x[2])

    def _zone_of(self, tl: float) -> int:
        """Dead-zone region of a shaft torque Tl (eq. 4)."""
        if tl >= self._upper:
            return _ZONE_UPPER
        if tl <= self._lower:
            return _ZONE_LOWER
        return _ZONE_GAP

    def _region(self, x: list[float], w: float) -> int:
        stop = 0
        if self.at_stop:
            # stays on the stop while the net torque presses the nozzle against it
            net = (self.transmitted_torque_nm(x)
                   - self.params.nozzle_stiffness_nm_per_rad * x[2] - w)
            if net * self.at_stop > 0.0:
                stop = 1 if self.at_stop > 0 else 2
            else:
                self.at_stop = 0
        return 3 * stop + self._zone(x)

    @staticmethod
    def _apply(mats: tuple[tuple, tuple], x: list[float], u: float, w: float) -> list[float]:
        (p0, p1, p2, p3), (g0, g1, g2, g3) = mats
        x0, x1, x2, x3 = x
        return [p0[0] * x0 + p0[1] * x1 + p0[2] * x2 + p0[3] * x3 + g0[0] * u + g0[1] * w + g0[2],
                p1[0] * x0 + p1[1] * x1 + p1[2] * x2 + p1[3] * x3 + g1[0] * u + g1[1] * w + g1[2],
                p2[0] * x0 + p2[1] * x1 + p2[2] * x2 + p2[3] * x3 + g2[0] * u + g2[1] * w + g2[2],
                p3[0] * x0 + p3[1] * x1 + p3[2] * x2 + p3[3] * x3 + g3[0] * u + g3[1] * w + g3[2]]

    def _zone_after(self, mats: tuple[tuple, tuple], x: list[float], u: float, w: float) -> int:
        """The dead-zone region after one step of ``mats``, from the two angles alone."""
        (p0, _, p2, _), (g0, _, g2, _) = mats
        x0, x1, x2, x3 = x
        th_m = p0[0] * x0 + p0[1] * x1 + p0[2] * x2 + p0[3] * x3 + g0[0] * u + g0[1] * w + g0[2]
        th_n = p2[0] * x0 + p2[1] * x1 + p2[2] * x2 + p2[3] * x3 + g2[0] * u + g2[1] * w + g2[2]
        return self._zone_of(self._tl_m * th_m - self._tl_n * th_n)

    def _enforce_stop(self, x: list[float]) -> list[float]:
        """Inelastic hard stop: the nozzle never passes +-limit, and rests exactly on it."""
        lim = self.limit_rad
        if self.at_stop:
            return [x[0], x[1], self.at_stop * lim, 0.0]
        if x[2] > lim or (x[2] >= lim and x[3] > 0.0):
            if self.at_stop != 1:
                self.stop_hits += 1
            self.at_stop = 1
            return [x[0], x[1], lim, 0.0]
        if x[2] < -lim or (x[2] <= -lim and x[3] < 0.0):
            if self.at_stop != -1:
                self.stop_hits += 1
            self.at_stop = -1
            return [x[0], x[1], -lim, 0.0]
        return x

    def step(self, torque_nm: float, w_nm: float = 0.0) -> list[float]:
        """Advance one sample with the motor torque and disturbance held; return the state."""
        lim = self.torque_limit_nm
        if not math.isfinite(torque_nm):
            torque_nm = 0.0      # a drive refuses a non-finite set-point
        u = lim if torque_nm > lim else (-lim if torque_nm < -lim else torque_nm)
        self.last_torque_nm = u
        x = self.x
        if not self._has_deadzone and not self.at_stop:
            new = self._apply(self._levels[0][self._region(x, w_nm)], x, u, w_nm)
            if -self.limit_rad <= new[2] <= self.limit_rad:
                self.x = new
                self.t += self.dt
                return new
        self.x = x = self._integrate(x, u, w_nm, 0)
        self.t += self.dt
        return x

    def _integrate(self, x: list[float], u: float, w: float, level: int) -> list[float]:
        """One interval of dt / 2^level: exact in one region, halved where the region changes.

        An interval is taken whole when its region is the same at its start, middle and end
        (and no hard stop is involved); otherwise both halves are integrated the same way, down
        to dt / substeps, where the region at the start of each piece holds. So only the pieces
        around a change of region are refined: a few dozen matrix products per sample instead
        of ``substeps`` everywhere.
        """
        if level < self._finest and not self.at_stop:
            region = self._zone(x)
            new = self._apply(self._levels[level][region], x, u, w)
            if -self.limit_rad <= new[2] <= self.limit_rad and self._zone(new) == region and \
                    self._zone_after(self._levels[level + 1][region], x, u, w) == region:
                return new
            half = self._integrate(x, u, w, level + 1)
            return self._integrate(half, u, w, level + 1)
        if level < self._finest:            # on a stop: the finest pieces, region by region
            for _ in range(1 << (self._finest - level)):
                x = self._enforce_stop(self._apply(self._levels[self._finest][
                    self._region(x, w)], x, u, w))
            return x
        return self._enforce_stop(self._apply(self._levels[level][self._region(x, w)], x, u, w))

    def reset(self, state: PlantState | None = None) -> None:
        s = state or PlantState()
        self.x = [s.motor_angle_rad, s.motor_rate_rad_s, s.nozzle_angle_rad, s.nozzle_rate_rad_s]
        self.t = 0.0
        self.at_stop = 0
        self.stop_hits = 0
        self.last_torque_nm = 0.0

    @property
    def state(self) -> PlantState:
        return PlantState(*self.x)

    # ---- for the compiled mirror of step() (tvc_campaign.kernel) ----------------------------
    def kernel_constants(self) -> PlantStepConstants:
        """The constants :meth:`step` reads (they change only with the parameters)."""
        p = self.params
        return PlantStepConstants(
            tl_m=self._tl_m, tl_n=self._tl_n, upper=self._upper, lower=self._lower,
            has_deadzone=self._has_deadzone, limit_rad=self.limit_rad,
            torque_limit_nm=self.torque_limit_nm, H=self.constants.H, Hm=self.constants.Hm,
            Kr=p.shaft_stiffness_n_per_m, Bn=p.nozzle_stiffness_nm_per_rad, finest=self._finest)

    def transition_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """The exact discretisations :meth:`step` applies, Phi as ``[level, region, 4, 4]`` and
        Gamma (inputs u, w, 1) as ``[level, region, 4, 3]``, for dt / 2**level (level 0 to
        ``finest``) and the regions 3 * stop + zone."""
        levels = self._levels
        return (np.array([[m[0] for m in level] for level in levels], dtype=np.float64),
                np.array([[m[1] for m in level] for level in levels], dtype=np.float64))
