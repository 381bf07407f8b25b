"""Nozzle angle references: step / point-to-point, sine, chirp, hold; and their guard.

A profile gives the angle, rate and acceleration at any time (the rate and acceleration feed
the controller's feed-forward, f1 and its derivative in eq. 21). The autopilot samples a
profile at its own rate; the controller extrapolates the latest sample to its own sample time
(:meth:`ReferenceSample.at`), so a 100 Hz autopilot and a 1 kHz controller work together.

Every reference is kept ``limit_margin_rad`` inside the nozzle's hard stop: a profile that
would go beyond is clamped (with a :class:`ReferenceClampWarning`), never followed into the stop.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from . import fpmath
from .params import ReferenceParams, SupervisorParams

__all__ = ['ReferenceSample', 'Profile', 'ReferenceClampWarning', 'ReferenceGuard',
           'GuardResult', 'ReferenceTracker']


class ReferenceClampWarning(UserWarning):
    """A reference went beyond the allowed range and was clamped."""


@dataclass(frozen=True)
class ReferenceSample:
    """Reference of one channel at ``stamp_s``: angle [rad], rate [rad/s], accel [rad/s^2]."""

    stamp_s: float
    angle_rad: float
    rate_rad_s: float = 0.0
    accel_rad_s2: float = 0.0

    def at(self, t: float) -> tuple[float, float, float]:
        """Second-order extrapolation to time ``t`` (never backwards)."""
        dt = t - self.stamp_s
        if dt <= 0.0:
            return self.angle_rad, self.rate_rad_s, self.accel_rad_s2
        a = self.accel_rad_s2
        return (self.angle_rad + dt * (self.rate_rad_s + 0.5 * dt * a),
                self.rate_rad_s + dt * a, a)


def _trapezoid(t: float, distance: float, vmax: float, amax: float) -> tuple[float, float, float]:
    """Point-to-point move of ``distance`` under rate and acceleration limits (0 = none)."""
    if t < 0.0 or distance == 0.0:                  # not yet, or nowhere to go
        return 0.0, 0.0, 0.0
    if vmax <= 0.0 and amax <= 0.0:                 # a true step, taken at t = 0
        return distance, 0.0, 0.0
    sgn = 1.0 if distance >= 0.0 else -1.0
    d = abs(distance)
    if amax <= 0.0:                                 # rate-limited ramp
        if t * vmax >= d:
            return distance, 0.0, 0.0
        return sgn * vmax * t, sgn * vmax, 0.0
    if vmax <= 0.0 or vmax * vmax / amax > d:       # triangular profile
        vmax = math.sqrt(d * amax)
    ta = vmax / amax
    tc = d / vmax - ta                               # time at constant rate
    if t < ta:
        return sgn * 0.5 * amax * t * t, sgn * amax * t, sgn * amax
    if t < ta + tc:
        return sgn * (0.5 * amax * ta * ta + vmax * (t - ta)), sgn * vmax, 0.0
    if t < 2 * ta + tc:
        r = 2 * ta + tc - t
        return sgn * (d - 0.5 * amax * r * r), sgn * amax * r, -sgn * amax
    return distance, 0.0, 0.0


class Profile:
    """A reference profile of one channel, clamped inside the hard stop.

    Parameters
    ----------
    params : ReferenceParams
        Shape and timing.
    nozzle_limit_rad : float
        The mechanical limit; references stay ``params.limit_margin_rad`` inside it.
    """

    def __init__(self, params: ReferenceParams, nozzle_limit_rad: float) -> None:
        self.params = params
        self.limit_rad = nozzle_limit_rad - params.limit_margin_rad
        self.clamped = False
        peak = abs(params.offset_rad) + abs(params.amplitude_rad)
        if params.profile == 'hold':
            peak = abs(params.offset_rad)
        if peak > self.limit_rad:
            warnings.warn(
                f'reference peak {math.degrees(peak):.3f} deg is beyond the allowed '
                f'+-{math.degrees(self.limit_rad):.3f} deg (hard stop '
                f'{math.degrees(nozzle_limit_rad):.3f} deg minus margin); it will be clamped',
                ReferenceClampWarning, stacklevel=2)

    def raw(self, t: float) -> tuple[float, float, float]:
        """Angle, rate and acceleration of the profile before clamping."""
        p = self.params
        tau = t - p.start_s
        if p.profile == 'hold' or tau < 0.0:
            return p.offset_rad, 0.0, 0.0
        if p.profile == 'step':
            a, v, acc = _trapezoid(tau, p.amplitude_rad, p.rate_limit_rad_s,
                                   p.accel_limit_rad_s2)
            return p.offset_rad + a, v, acc
        if p.profile == 'sine':
            w = 2.0 * math.pi / p.period_s
            A = p.amplitude_rad
            s, co = fpmath.sin(w * tau), fpmath.cos(w * tau)
            return p.offset_rad + A * s, A * w * co, -A * w * w * s
        # linear chirp: phase = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 T)), held at f1 after T
        f0, f1, T = p.chirp_f0_hz, p.chirp_f1_hz, p.chirp_duration_s
        A = p.amplitude_rad
        if tau <= T:
            c = (f1 - f0) / T
            phase = 2.0 * math.pi * (f0 * tau + 0.5 * c * tau * tau)
            dphase = 2.0 * math.pi * (f0 + c * tau)
            ddphase = 2.0 * math.pi * c
        else:
            phase = 2.0 * math.pi * (f0 * T + 0.5 * (f1 - f0) * T + f1 * (tau - T))
            dphase = 2.0 * math.pi * f1
            ddphase = 0.0
        s, co = fpmath.sin(phase), fpmath.cos(phase)
        return (p.offset_rad + A * s, A * co * dphase,
                A * (co * ddphase - s * dphase * dphase))

    def __call__(self, t: float) -> ReferenceSample:
        angle, rate, accel = self.raw(t)
        lim = self.limit_rad
        if angle > lim or angle < -lim:
            self.clamped = True
            return ReferenceSample(t, lim if angle > 0 else -lim, 0.0, 0.0)
        return ReferenceSample(t, angle, rate, accel)


@dataclass(frozen=True)
class GuardResult:
    """Outcome of :meth:`ReferenceGuard.check`: the sample to use and why it changed."""

    sample: ReferenceSample
    accepted: bool        # False: rejected, the last valid reference is kept
    clamped: bool
    reason: str = ''


class ReferenceGuard:
    """Validate references arriving from outside (the autopilot topic).

    Non-finite values are rejected and the last valid reference kept; an angle beyond
    ``limit_rad`` is clamped with its rate and acceleration zeroed; rates and accelerations
    are clamped to what the actuator can follow.
    """

    def __init__(self, limit_rad: float, max_rate_rad_s: float = math.inf,
                 max_accel_rad_s2: float = math.inf) -> None:
        self.limit_rad = limit_rad
        self.max_rate = max_rate_rad_s
        self.max_accel = max_accel_rad_s2
        self.last: ReferenceSample | None = None

    def check(self, sample: ReferenceSample) -> GuardResult:
        values = (sample.stamp_s, sample.angle_rad, sample.rate_rad_s, sample.accel_rad_s2)
        if not all(math.isfinite(v) for v in values):
            keep = self.last or ReferenceSample(sample.stamp_s if math.isfinite(sample.stamp_s)
                                                else 0.0, 0.0)
            return GuardResult(keep, False, False, 'non-finite reference rejected')
        angle, rate, accel = sample.angle_rad, sample.rate_rad_s, sample.accel_rad_s2
        reasons = []
        lim = self.limit_rad
        if abs(angle) > lim:
            reasons.append(f'angle {math.degrees(angle):.3f} deg clamped to '
                           f'+-{math.degrees(lim):.3f} deg')
            angle = math.copysign(lim, angle)
            rate = accel = 0.0
        if abs(rate) > self.max_rate:
            reasons.append(f'rate {math.degrees(rate):.1f} deg/s clamped to '
                           f'+-{math.degrees(self.max_rate):.1f} deg/s')
            rate = math.copysign(self.max_rate, rate)
        if abs(accel) > self.max_accel:
            reasons.append(f'accel {math.degrees(accel):.0f} deg/s^2 clamped')
            accel = math.copysign(self.max_accel, accel)
        out = ReferenceSample(sample.stamp_s, angle, rate, accel)
        self.last = out
        return GuardResult(out, True, bool(reasons), '; '.join(reasons))


class ReferenceTracker:
    """The reference a controller follows, from the samples it is given.

    Every sample passes the :class:`ReferenceGuard`; the last accepted one is extrapolated to
    the time asked for (:meth:`ReferenceSample.at`) and kept inside +-``limit_rad``. A reference
    older than ``timeout_s`` is replaced by a hold at the angle it had reached then (the
    autopilot stopped: the nozzle stays where it was told to be, not where extrapolation goes).

    Parameters
    ----------
    limit_rad : float
        The reference never goes beyond +- this (the hard stop minus the margin).
    limits : SupervisorParams
        Rate and acceleration limits of the guard and ``reference_timeout_s``.
    """

    def __init__(self, limit_rad: float, limits: SupervisorParams) -> None:
        self.limit_rad = limit_rad
        self.guard = ReferenceGuard(limit_rad, limits.max_reference_rate_rad_s,
                                    limits.max_reference_accel_rad_s2)
        self.timeout_s = limits.reference_timeout_s
        self.reference: ReferenceSample | None = None
        self.hold: ReferenceSample | None = None
        self.problem = ''                # why the last sample was changed or refused, or ''

    def reconfigure(self, limits: SupervisorParams) -> None:
        self.guard.max_rate = limits.max_reference_rate_rad_s
        self.guard.max_accel = limits.max_reference_accel_rad_s2
        self.timeout_s = limits.reference_timeout_s

    def set(self, sample: ReferenceSample) -> GuardResult:
        """Pass ``sample`` through the guard; an accepted one becomes the reference."""
        result = self.guard.check(sample)
        if result.accepted:
            self.reference = result.sample
            self.hold = None
        self.problem = result.reason
        return result

    def at(self, t: float) -> tuple[float, float, float]:
        """Angle, rate and acceleration to follow at ``t`` (zeros before any reference)."""
        ref = self.reference
        if ref is None:
            return (0.0, 0.0, 0.0)
        if t - ref.stamp_s > self.timeout_s:
            if self.hold is None:         # stale: hold where the reference last was
                angle = ref.at(ref.stamp_s + self.timeout_s)[0]
                self.hold = ReferenceSample(t, max(-self.limit_rad, min(self.limit_rad, angle)))
                self.problem = 'reference stale: holding the last angle'
            ref = self.hold
        out = ref.at(t)
        lim = self.limit_rad
        if out[0] > lim or out[0] < -lim:
            return (math.copysign(lim, out[0]), 0.0, 0.0)
        return out
