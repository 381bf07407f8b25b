"""The effects of a real EMA that the paper's plant leaves out, on the plant side only.

Each effect is a parameter of :class:`~tvc_core.params.EffectsParams` (the ``effects`` section of
a channel), off by default, and each is a published model:

* **Current loop** -- the drive's current loop closes as a first-order lag of bandwidth wc: a PI
  controller with pole-zero cancellation and back-EMF feed-forward (the internal-model design of
  L. Harnefors and H.-P. Nee, IEEE Trans. Ind. Appl. 34(1), 1998), on the DC-motor equivalent
  winding L di/dt = v - R i - Ke th_m'. While the voltage it needs, v = L wc (i* - i) + R i +
  Ke th_m', exceeds the drive's limit V, the voltage saturates, L di/dt = +-V - R i - Ke th_m',
  and the current lags further (the integrator is kept at R i: no wind-up). The PWM is averaged
  out (state-space averaging, R. D. Middlebrook and S. Cuk, IEEE PESC 1976);
  docs/realistic-ema.md gives the size of the ripple this leaves out.
* **Torque constant** -- the true Kt (and, in SI units, the back-EMF constant Ke) is the nominal
  one times a scale (magnet temperature drift). The drive computes its current set-point
  i* = u / Kt_nominal and limits it to the current limit.
* **Motor friction** -- Coulomb plus Stribeck plus viscous friction at the motor shaft,
  F = [Fc + (Fs - Fc) exp(-(th_m'/ws)^2)] sgn(th_m') + Vm th_m' (B. Armstrong-Helouvry,
  P. Dupont and C. Canudas de Wit, Automatica 30(7), 1994, the Gaussian Stribeck curve; Vm is
  the paper's), with true sticking: a motor at rest stays at rest while the net torque on it is
  within Fs, and a motor whose rate reaches zero sticks if friction can hold it (the stick-slip
  switch of D. Karnopp, J. Dyn. Sys. Meas. Control 107(1), 1985, with an exact stick state, as
  in R. I. Leine et al., Nonlinear Dynamics 16, 1998).
* **Backlash** -- the dead-zone model of backlash (M. Nordin and P.-O. Gutman, Automatica 38(10),
  2002): the gear's play and its contact stiffness in series with the shaft, so that the force
  the actuator passes is the series stiffness times the deflection beyond the half-play. The
  gear is assumed massless (the screw's inertia is in Jm) and undamped in contact. The paper's
  own dead-zone (its U-, U+) keeps its meaning as a gap in the deflection and adds to the play.
* **Flexseal hysteresis** -- Dahl's model (P. R. Dahl, "A solid friction model", Aerospace Corp.
  TOR-0158(3107-18)-1, 1968, with exponent 1): dT/d th_n = sigma (1 - T sgn(th_n') / Tc), a
  rate-independent hysteresis torque T on the nozzle besides the paper's Vn th_n' + Bn th_n.
  Over a monotone piece of nozzle motion it has the exact solution
  T = s Tc + (T0 - s Tc) exp(-sigma |d th_n| / Tc), s = sgn(d th_n).

How it is integrated. Backlash and gear stiffness alone leave the plant piecewise linear: they
are folded into the shaft stiffness and the dead-zone edges of the paper's plant
(:func:`transmission_actuator`) and :class:`~tvc_core.model.ChannelPlant` integrates them
exactly. With any other effect on, :class:`EffectsPlant` adds the motor current to the state
(th_m, th_m', th_n, th_n', i). Its regions -- dead-zone zone, nozzle free or on a stop, motor
slipping either way or stuck, voltage free or saturated either way -- are each linear in that
state, with the Coulomb friction as a constant input, and are integrated exactly by their matrix
exponentials, as in the paper's plant. The two torques that are nonlinear inside a region, the
Stribeck excess (Fs - Fc) exp(-(th_m'/ws)^2) and the Dahl torque, enter as inputs that vary
linearly over a piece: a predictor with them held, then a corrector with their first-order-hold
response (the exponential time-differencing scheme ETD2RK of S. M. Cox and P. C. Matthews,
J. Comput. Phys. 176, 2002), second order in the piece length. The corrector's change to the
state is the embedded estimate of the predictor's local error: where it exceeds the tolerances
(``_LOCAL_TOLERANCE``), the piece is also taken as two halves and kept (as the two halves) only
if both agree within them (step doubling). A piece is halved, down to dt / ``substeps``, where
its region changes (at its middle or end), where the nozzle reverses with the hysteresis on, or
where the step-doubling test fails; at the finest level the region at the start of a piece holds,
and a motor rate that crossed zero is tested for sticking. The error of the scheme against an
independent DOP853 solution is measured in ``tests/test_plant_effects.py`` (figures in
docs/realistic-ema.md).
"""

from __future__ import annotations

import dataclasses
import math
from operator import mul

import numpy as np

from . import fpmath
from .linalg import expm, matmul
from .model import ChannelPlant, deadzone
from .params import ActuatorParams, EffectsParams

__all__ = ['EffectsPlant', 'make_plant', 'transmission_actuator', 'dahl_torque']

# Local error tolerances of a piece where a nonlinear torque acts, on the motor angle [rad],
# motor rate [rad/s], nozzle angle [rad] and nozzle rate [rad/s], at 64 substeps (in proportion
# to 64 / substeps otherwise): the nozzle's are the motor's times about the rigid nozzle-per-motor
# ratio (1e-3), the rates' the angles' per millisecond.
_LOCAL_TOLERANCE = (1e-8, 1e-5, 1e-11, 1e-8)

# Region codes, combined into one key: ((stop * 3 + zone) * 4 + slip) * 3 + volt.
# stop 0 free, 1 on +limit, 2 on -limit; zone 0 engaged above U+, 1 gap, 2 engaged below U-
# (as model.ChannelPlant numbers them); slip 0 no friction, 1 forwards, 2 backwards, 3 stuck;
# volt 0 current loop linear (or ideal), 1 voltage at +V, 2 at -V.
_SLIP_NONE, _SLIP_FORWARD, _SLIP_BACKWARD, _STUCK = 0, 1, 2, 3
_KEYS = 3 * 3 * 4 * 3
_FREE_NOZZLE_KEYS = 3 * 4 * 3       # the keys below this have the nozzle free (stop 0)


def _slip_of(key: int) -> int:
    return (key // 3) % 4


def transmission_actuator(p: ActuatorParams, e: EffectsParams) -> ActuatorParams:
    """The actuator with the gear's backlash and contact stiffness folded into the shaft.

    The dead-zone model of backlash (Nordin and Gutman 2002): the engaged stiffness is the
    gear's contact stiffness (taken to the nut through the screw lead) in series with Kr, and
    the dead-zone edges of eq. (4), as deflections of the actuator, widen by the half-play.
    Returns ``p`` itself when neither is set.
    """
    if e.backlash_rad == 0.0 and e.gear_stiffness_nm_per_rad == 0.0:
        return p
    lead_m_per_rad = p.screw_lead_m / (2.0 * math.pi)      # nut travel per screw radian
    kr = p.shaft_stiffness_n_per_m
    ks = kr if e.gear_stiffness_nm_per_rad == 0.0 else \
        1.0 / (1.0 / kr + lead_m_per_rad * lead_m_per_rad / e.gear_stiffness_nm_per_rad)
    half_play_m = 0.5 * e.backlash_rad * lead_m_per_rad
    arm = p.moment_arm_m
    # edge deflections d+- = U+- / (H Kr) +- half play; as torques of the series shaft H Ks d+-
    upper = arm * ks * (p.deadzone_upper_nm / (arm * kr) + half_play_m)
    lower = arm * ks * (p.deadzone_lower_nm / (arm * kr) - half_play_m)
    return dataclasses.replace(p, shaft_stiffness_n_per_m=ks, deadzone_upper_nm=upper,
                               deadzone_lower_nm=lower)


def dahl_torque(torque_nm: float, angle_step_rad: float, saturation_nm: float,
                stiffness_nm_per_rad: float) -> float:
    """The Dahl hysteresis torque after a monotone angle step (Dahl 1968, exponent 1)."""
    if angle_step_rad == 0.0:
        return torque_nm
    s = saturation_nm if angle_step_rad > 0.0 else -saturation_nm
    return s + (torque_nm - s) * fpmath.exp(-stiffness_nm_per_rad * abs(angle_step_rad)
                                            / saturation_nm)


def make_plant(actuator: ActuatorParams, effects: EffectsParams, dt: float,
               substeps: int = 64) -> ChannelPlant:
    """The plant of one channel: the paper's (exact, as fast as ever) unless an effect is on.

    With every effect off this is ``ChannelPlant(actuator, dt, substeps)`` itself; with only
    backlash and gear stiffness, a ChannelPlant of :func:`transmission_actuator`; otherwise an
    :class:`EffectsPlant`.
    """
    if effects.transmission_only:
        return ChannelPlant(transmission_actuator(actuator, effects), dt, substeps)
    return EffectsPlant(actuator, effects, dt, substeps)


class EffectsPlant(ChannelPlant):
    """The paper's plant with a current loop, motor friction, flexseal hysteresis, Kt scale.

    The same interface as :class:`~tvc_core.model.ChannelPlant` (``x`` is the mechanical
    state; :meth:`step` takes the torque command), and its model of the mechanics: the regions
    of ``ChannelPlant._continuous`` (backlash folded in), augmented with the motor current.
    It computes its own discretisations, lazily, for the regions a run visits.

    Parameters
    ----------
    actuator : ActuatorParams
        The paper's actuator.
    effects : EffectsParams
        The effects to add.
    dt : float
        Sample period [s]: the torque command and the disturbance are held over each step.
    substeps : int
        The finest subdivision of a sample (rounded up to a power of two).

    Attributes
    ----------
    current_a : float
        Motor current (DC-motor equivalent) [A].
    hysteresis_nm : float
        Dahl torque of the flexseal on the nozzle [N m].
    motor_stuck : bool
        The motor is held by static friction.
    """

    def __init__(self, actuator: ActuatorParams, effects: EffectsParams, dt: float,
                 substeps: int = 64) -> None:
        # ChannelPlant.__init__ would discretise all of its regions at once; this plant needs
        # other matrices, so it sets up only what ChannelPlant's model methods read.
        p = transmission_actuator(actuator, effects)
        self._configure(p, dt, substeps)
        self.effects = effects
        self._piece_s = [dt / (1 << j) for j in range(self._finest + 1)]
        self.kt_nominal = p.torque_constant_nm_per_a
        self.kt = p.torque_constant_nm_per_a * effects.torque_constant_scale
        self._wc = 2.0 * math.pi * effects.current_loop_bandwidth_hz
        self._vmax = effects.voltage_limit_v
        self._res = effects.winding_resistance_ohm
        self._ind = effects.winding_inductance_h
        self._fc = effects.coulomb_friction_nm
        self._fs = effects.coulomb_friction_nm * effects.static_friction_ratio
        self._stribeck_rate = effects.stribeck_rate_rad_s
        self._tc = effects.flexseal_hysteresis_nm
        self._sigma = effects.flexseal_hysteresis_stiffness_nm_per_rad
        self._excess = self._fs - self._fc
        self._tol = tuple(t * 64.0 / substeps for t in _LOCAL_TOLERANCE)
        # where a nonlinear torque acts: the Stribeck excess while the motor slips, the Dahl
        # torque while the nozzle is free
        self._nonlinear = [bool((self._tc and key < _FREE_NOZZLE_KEYS) or (
            self._excess and _slip_of(key) in (_SLIP_FORWARD, _SLIP_BACKWARD)))
            for key in range(_KEYS)]
        self._cache: dict = {}
        self.reset()

    # ---- model ----------------------------------------------------------------------------
    def _augmented(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """A (5 x 5) and the input matrix of inputs (i*, w, 1, Stribeck excess, Dahl torque)."""
        rest, volt = divmod(key, 3)
        mech, slip = divmod(rest, 4)
        A4, B4 = self._continuous(mech)          # the paper's mechanics, eqs. (4)-(15)
        stop = mech // 3
        A = np.zeros((5, 5))
        B = np.zeros((5, 5))
        A[:4, :4] = A4
        B[:4, 1:3] = B4[:, 1:3]
        inv_jm = B4[1, 0]
        A[1, 4] = self.kt * inv_jm                        # motor torque Kt i
        if slip in (_SLIP_FORWARD, _SLIP_BACKWARD):
            sign = 1.0 if slip == _SLIP_FORWARD else -1.0
            B[1, 2] -= sign * self._fc * inv_jm          # Coulomb friction
            B[1, 3] = -inv_jm                            # Stribeck excess
        elif slip == _STUCK:                              # the motor is held
            A[0, :] = A[1, :] = 0.0
            B[0, :] = B[1, :] = 0.0
        if stop == 0:
            B[3, 4] = -1.0 / self.params.nozzle_inertia_kg_m2     # Dahl torque on the nozzle
        if self._wc > 0.0:                                # Harnefors and Nee 1998
            if volt == 0:                                 # di/dt = wc (i* - i)
                A[4, 4] = -self._wc
                B[4, 0] = self._wc
            else:                                         # L di/dt = +-V - R i - Ke th_m'
                A[4, 4] = -self._res / self._ind
                A[4, 1] = -self.kt / self._ind
                B[4, 2] = (self._vmax if volt == 1 else -self._vmax) / self._ind
        return A, B

    def _discretise_region(self, key: int) -> list:
        """For each level, the rows of [Phi | Gamma] (held inputs) and the first-order-hold
        matrix of the two nonlinear inputs over dt / 2^level, from the exponential of the Van
        Loan block matrix [[A, B, 0], [0, 0, E], [0, 0, 0]] h: one matrix exponential at the
        finest piece, squared up to the whole sample. Computed at a region's first use."""
        A, B = self._augmented(key)
        M = np.zeros((12, 12))
        M[:5, :5] = A
        M[:5, 5:10] = B
        M[8, 10] = M[9, 11] = 1.0
        E = expm(M * self._piece_s[self._finest])
        levels = [None] * (self._finest + 1)
        for j in range(self._finest, -1, -1):
            h = self._piece_s[j]
            levels[j] = (tuple(tuple(float(v) for v in E[r, :10]) for r in range(5)),
                         tuple((float(E[r, 10]) / h, float(E[r, 11]) / h) for r in range(5)))
            E = matmul(E, E)
        self._cache[key] = levels
        return levels

    def derivatives(self, x, u, w):
        raise NotImplementedError('the effects plant has more states than x; '
                                  'tests/test_plant_effects.py writes its equations '
                                  'independently')

    # ---- regions ----------------------------------------------------------------------------
    def _classify(self, z: list, hysteresis_nm: float, i_ref: float, w: float) -> tuple:
        """(region key, acceptance key, stuck, stop) at state ``z``, from the latches
        ``motor_stuck`` and ``at_stop`` as they are now; changes nothing."""
        th_m, rate_m, th_n, rate_n, current = z
        tl = self._tl_m * th_m - self._tl_n * th_n
        if not self._has_deadzone or tl >= self._upper:     # D(Tl) of eq. (4)
            zone, dtl = 0, tl - self._upper
        elif tl <= self._lower:
            zone, dtl = 2, tl - self._lower
        else:
            zone, dtl = 1, 0.0
        stop = self.at_stop
        if stop:            # stays on the stop while the net torque presses it there
            net = dtl - self.params.nozzle_stiffness_nm_per_rad * th_n - w - hysteresis_nm
            if net * stop <= 0.0:
                stop = 0
        stuck = False
        if self._fc == 0.0:
            slip = _SLIP_NONE
        elif self.motor_stuck or rate_m == 0.0:
            net = self.kt * current - self.constants.N * dtl
            if abs(net) <= self._fs:
                slip, stuck = _STUCK, True
            else:
                slip = _SLIP_FORWARD if net > 0.0 else _SLIP_BACKWARD
        else:
            slip = _SLIP_FORWARD if rate_m > 0.0 else _SLIP_BACKWARD
        volt = 0
        if self._vmax > 0.0:
            v = self._ind * self._wc * (i_ref - current) + self._res * current + self.kt * rate_m
            volt = 1 if v > self._vmax else (2 if v < -self._vmax else 0)
        key = (((3 * (0 if not stop else (1 if stop > 0 else 2)) + zone) * 4 + slip) * 3
               + volt)
        direction = (1 if rate_n > 0.0 else (2 if rate_n < 0.0 else 0)) if self._tc else 0
        return key, key * 3 + direction, stuck, stop

    def _stribeck(self, rate: float, slip: int) -> float:
        """The Stribeck excess (Fs - Fc) exp(-(rate/ws)^2), signed as the slip (the Gaussian
        Stribeck curve of Armstrong-Helouvry, Dupont and Canudas de Wit 1994)."""
        if slip not in (_SLIP_FORWARD, _SLIP_BACKWARD):
            return 0.0
        ratio = rate / self._stribeck_rate
        excess = self._excess * fpmath.exp(-(ratio * ratio))
        return excess if slip == _SLIP_FORWARD else -excess

    # ---- integration ------------------------------------------------------------------------
    def _piece(self, z: list, hyst: float, key: int, level: int, i_ref: float,
               w: float) -> tuple:
        """One piece in region ``key``: a predictor with the nonlinear torques held, then the
        corrector with their first-order hold (ETD2RK). The new state and Dahl torque, and
        the corrector's change to the state (the embedded estimate of the predictor's error),
        or None where no nonlinear torque acts."""
        levels = self._cache.get(key) or self._discretise_region(key)
        rows, ramp = levels[level]
        pred = [sum(map(mul, row, z + [i_ref, w, 1.0, 0.0, 0.0])) for row in rows]
        if not self._nonlinear[key]:
            return pred, hyst, None
        slip = _slip_of(key)
        strib0 = self._stribeck(z[1], slip) if self._excess else 0.0
        if strib0 or hyst:
            pred = [a + r[8] * strib0 + r[9] * hyst for a, r in zip(pred, rows)]
        d_strib = self._stribeck(pred[1], slip) - strib0 if self._excess else 0.0
        tc = self._tc
        if tc and key < _FREE_NOZZLE_KEYS:
            d_hyst = dahl_torque(hyst, pred[2] - z[2], tc, self._sigma) - hyst
        else:
            d_hyst = 0.0
        fix = [r0 * d_strib + r1 * d_hyst for r0, r1 in ramp]
        new = [a + b for a, b in zip(pred, fix)]
        if tc and key < _FREE_NOZZLE_KEYS:
            hyst = dahl_torque(hyst, new[2] - z[2], tc, self._sigma)
        return new, hyst, fix

    def _within(self, a: list, b: list | None = None) -> bool:
        """|a| (or |a - b|) within the local tolerances, component by component."""
        tol = self._tol
        if b is None:
            return (abs(a[0]) <= tol[0] and abs(a[1]) <= tol[1] and abs(a[2]) <= tol[2]
                    and abs(a[3]) <= tol[3])
        return (abs(a[0] - b[0]) <= tol[0] and abs(a[1] - b[1]) <= tol[1]
                and abs(a[2] - b[2]) <= tol[2] and abs(a[3] - b[3]) <= tol[3])

    def step(self, torque_nm: float, w_nm: float = 0.0) -> list[float]:
        """Advance one sample with the torque command and disturbance held; return the state."""
        lim = self.torque_limit_nm
        if not math.isfinite(torque_nm):
            torque_nm = 0.0      # a drive refuses a non-finite set-point
        u = lim if torque_nm > lim else (-lim if torque_nm < -lim else torque_nm)
        i_ref = u / self.kt_nominal           # the drive's current set-point, within its limit
        if self._wc == 0.0:
            self.current_a = i_ref            # an ideal current loop
        z, self.hysteresis_nm = self._integrate(self.x + [self.current_a], self.hysteresis_nm,
                                                i_ref, w_nm, 0)
        self.x = z[:4]
        self.current_a = z[4]
        self.last_torque_nm = self.kt * self.current_a
        self.t += self.dt
        return self.x

    def _integrate(self, z: list, hyst: float, i_ref: float, w: float, level: int) -> tuple:
        """One interval of dt / 2^level, whole where one region holds it and the nonlinear
        torques are within the tolerances, else in halves; at the finest level, the region at
        its start holds.

        Where a nonlinear torque acts, a piece whose corrector changed it by more than the
        tolerances is also taken in two halves, and kept whole (as the two halves) only if
        the two agree within them (step doubling)."""
        key, accept, self.motor_stuck, self.at_stop = self._classify(z, hyst, i_ref, w)
        new, new_hyst, fix = self._piece(z, hyst, key, level, i_ref, w)
        if level == self._finest:
            return self._events(z, new, hyst, new_hyst, key)
        lim = self.limit_rad
        if ((self.at_stop or -lim <= new[2] <= lim)
                and self._classify(new, new_hyst, i_ref, w)[1] == accept):
            mid, mid_hyst, _ = self._piece(z, hyst, key, level + 1, i_ref, w)
            if self._classify(mid, mid_hyst, i_ref, w)[1] == accept:
                if fix is None or self._within(fix):
                    return self._on_stop(new), new_hyst
                end, end_hyst, _ = self._piece(mid, mid_hyst, key, level + 1, i_ref, w)
                if self._within(new, end):
                    return self._on_stop(end), end_hyst
        z, hyst = self._integrate(z, hyst, i_ref, w, level + 1)
        return self._integrate(z, hyst, i_ref, w, level + 1)

    def _events(self, start: list, z: list, start_hyst: float, hyst: float,
                key: int) -> tuple:
        """The end of a finest piece: a motor rate that crossed zero sticks if friction can
        hold the motor (Karnopp); the nozzle stops inelastically at its limit."""
        slip = _slip_of(key)
        if (slip == _SLIP_FORWARD and z[1] <= 0.0) or (slip == _SLIP_BACKWARD and z[1] >= 0.0):
            tl = self._tl_m * z[0] - self._tl_n * z[2]
            net = self.kt * z[4] - self.constants.N * deadzone(tl, self._upper, self._lower)
            if abs(net) <= self._fs:
                z[1] = 0.0
                self.motor_stuck = True
        lim = self.limit_rad
        if self.at_stop:
            self._on_stop(z)
        elif z[2] > lim or (z[2] >= lim and z[3] > 0.0) or \
                z[2] < -lim or (z[2] <= -lim and z[3] < 0.0):
            self.at_stop = 1 if z[2] > 0.0 else -1
            self.stop_hits += 1
            z[2], z[3] = self.at_stop * lim, 0.0
            if self._tc:
                hyst = dahl_torque(start_hyst, z[2] - start[2], self._tc, self._sigma)
        return z, hyst

    def _on_stop(self, z: list) -> list:
        """A nozzle resting on its stop is exactly there (the held region keeps it to
        rounding)."""
        if self.at_stop:
            z[2], z[3] = self.at_stop * self.limit_rad, 0.0
        return z

    def reset(self, state=None) -> None:
        super().reset(state)
        self.current_a = 0.0
        self.hysteresis_nm = 0.0
        self.motor_stuck = False
