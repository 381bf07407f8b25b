"""Closed-loop frequency response of the nozzle angle to its reference, from sine dwells.

A dwell runs the closed loop (:func:`tvc_core.sim.simulate`, the plant and controller ``tvc sim``
runs) on a sine reference of one frequency and amplitude, lets the transient die out, and takes
the first Fourier coefficient of the reference and of the true nozzle angle over a whole number
of periods:

.. math::

    G(j\\omega) = \\frac{\\sum_k \\theta_n(t_k) e^{-j\\omega t_k}}
                       {\\sum_k \\theta_{ref}(t_k) e^{-j\\omega t_k}}

From the points (:class:`FrequencyResponse`): the -3 dB bandwidth (the first frequency where
|G| falls below 1/sqrt(2), interpolated in log frequency between the dwells around it), the
frequency of -90 deg phase (likewise), and the resonance peak (the largest |G| in dB, and where).
Two amplitudes tell a linear loop from a saturating or friction-bound one: at 0.1 deg the
drive's torque limit is far, at 1 deg it is reached above a few hertz.

The reference is sampled at the loop rate (the autopilot's 100 Hz would alias the dwells above
50 Hz); the controller's reference guard still applies its rate and acceleration limits, as on a
rig.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ['DwellPoint', 'FrequencyResponse', 'DEFAULT_FREQUENCIES_HZ', 'DEFAULT_AMPLITUDES_DEG',
           'first_harmonic', 'dwell_gain', 'summarize_response', 'measure_frequency_response',
           'dwell_times', 'dwell_of_run']

DEFAULT_FREQUENCIES_HZ = tuple(float(f) for f in np.round(np.geomspace(0.5, 100.0, 24), 4))
DEFAULT_AMPLITUDES_DEG = (0.1, 1.0)
SETTLE_S = 1.0              # at least this long, and a whole period, before the measurement
MEASURE_S = 1.0             # at least this long, and two whole periods, measured


def dwell_times(frequency_hz: float) -> tuple[float, float]:
    """(settling time, measured time) of a dwell [s]: whole periods, at least
    :data:`SETTLE_S` and :data:`MEASURE_S` (and one and two periods)."""
    period = 1.0 / frequency_hz
    settle = period * max(1, math.ceil(SETTLE_S / period - 1e-9))
    measure = period * max(2, math.ceil(MEASURE_S / period - 1e-9))
    return settle, measure


def first_harmonic(t: np.ndarray, x: np.ndarray, frequency_hz: float) -> complex:
    """Complex amplitude of ``x`` at ``frequency_hz`` over the samples given (a whole number of
    periods, evenly sampled): (2/n) sum x e^{-j w t}."""
    w = 2.0 * math.pi * frequency_hz
    return complex(2.0 / len(t) * np.sum(x * np.exp(-1j * w * t)))


def dwell_gain(t: np.ndarray, ref: np.ndarray, angle: np.ndarray, frequency_hz: float,
               settle_s: float) -> complex:
    """G(jw) of one dwell: nozzle over reference, from ``settle_s`` on, the last sample (the
    end of the last whole period, where the first measured one began) left out."""
    keep = np.nonzero(t >= t[0] + settle_s - 1e-9)[0][:-1]
    tt, r, y = t[keep], ref[keep], angle[keep]
    return first_harmonic(tt, y, frequency_hz) / first_harmonic(tt, r, frequency_hz)


@dataclass(frozen=True)
class DwellPoint:
    """One dwell: its frequency, amplitude and what it measured."""

    frequency_hz: float
    amplitude_deg: float
    gain: complex
    saturated_pct: float          # of the measured samples, the drive at its torque limit

    @property
    def magnitude_db(self) -> float:
        return 20.0 * math.log10(abs(self.gain))

    @property
    def phase_deg(self) -> float:
        return math.degrees(math.atan2(self.gain.imag, self.gain.real))


@dataclass(frozen=True)
class FrequencyResponse:
    """The response at one amplitude: its points and the figures read from them."""

    amplitude_deg: float
    frequency_hz: tuple
    magnitude_db: tuple
    phase_deg: tuple              # unwrapped from the lowest frequency
    saturated_pct: tuple
    bandwidth_hz: float | None    # first -3 dB crossing; None if none within the dwells
    phase_90_hz: float | None     # first -90 deg crossing
    resonance_peak_db: float      # largest |G| [dB] (0 dB or below: no resonance)
    resonance_hz: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _crossing(f: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First frequency where ``y`` falls through ``level``, interpolated in log frequency."""
    below = np.nonzero(y < level)[0]
    if len(below) == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(f[0])
    a, b = y[i - 1], y[i]
    frac = (a - level) / (a - b)
    return float(10.0 ** (math.log10(f[i - 1]) + frac * (math.log10(f[i]) - math.log10(f[i - 1]))))


def summarize_response(points: list[DwellPoint]) -> FrequencyResponse:
    """The :class:`FrequencyResponse` of the dwells of one amplitude."""
    pts = sorted(points, key=lambda p: p.frequency_hz)
    f = np.array([p.frequency_hz for p in pts])
    mag = np.array([p.magnitude_db for p in pts])
    phase = np.degrees(np.unwrap(np.radians([p.phase_deg for p in pts])))
    peak = int(np.argmax(mag))
    return FrequencyResponse(
        amplitude_deg=pts[0].amplitude_deg, frequency_hz=tuple(float(x) for x in f),
        magnitude_db=tuple(float(x) for x in mag), phase_deg=tuple(float(x) for x in phase),
        saturated_pct=tuple(p.saturated_pct for p in pts),
        bandwidth_hz=_crossing(f, mag, -20.0 * math.log10(math.sqrt(2.0))),
        phase_90_hz=_crossing(f, phase, -90.0),
        resonance_peak_db=float(mag[peak]), resonance_hz=float(f[peak]))


def measure_frequency_response(channels: dict, *, controller: str = 'smc',
                               plant_configs: dict | None = None,
                               frequencies_hz: tuple = DEFAULT_FREQUENCIES_HZ,
                               amplitudes_deg: tuple = DEFAULT_AMPLITUDES_DEG,
                               channel: str = 'pitch', rate_hz: float = 1000.0, seed: int = 0,
                               literal_gains=None) -> list[FrequencyResponse]:
    """One :class:`FrequencyResponse` per amplitude, from a dwell per frequency on ``channel``
    of ``channels`` (the controller's configurations; the plant's are ``plant_configs``, else
    the same). Every channel runs the dwell; the one named is measured."""
    from .params import ReferenceParams
    from .sim import simulate
    if channel not in channels:
        raise ValueError(f'channel {channel!r}: not one of {", ".join(channels)}')
    out = []
    for amplitude in amplitudes_deg:
        points = []
        for f in frequencies_hz:
            settle, measure = dwell_times(f)
            ref = ReferenceParams(profile='sine', amplitude_rad=math.radians(amplitude),
                                  period_s=1.0 / f)

            def with_ref(cfgs):
                return {n: dataclasses.replace(c, reference=ref) for n, c in cfgs.items()}
            run = simulate(with_ref(channels), controller=controller, rate_hz=rate_hz,
                           duration_s=settle + measure, seed=seed, autopilot_rate_hz=rate_hz,
                           literal_gains=literal_gains, scenario='freqresp',
                           record_adaptive=False,
                           plant_configs=None if plant_configs is None
                           else with_ref(plant_configs))
            if run.diverged:
                raise ValueError(f'dwell {f:g} Hz, {amplitude:g} deg: {run.diverged}')
            ch = run.channels[channel]
            keep = ch.t >= settle - 1e-9
            unsat = ch.internals['torque_unsaturated_nm'][keep]
            sat = float(np.mean(np.abs(unsat) > ch.torque_limit_nm * (1 + 1e-12))) * 100.0
            points.append(DwellPoint(f, amplitude, dwell_gain(ch.t, ch.ref[:, 0],
                                                              ch.state[:, 2], f, settle), sat))
        out.append(summarize_response(points))
    return out


def dwell_of_run(t: np.ndarray, ref: np.ndarray, angle: np.ndarray,
                 settle_s: float = SETTLE_S) -> DwellPoint:
    """The dwell point of a recorded sine run (a bag of ``tvc hil``, say): the reference's
    frequency from its upward crossings of its mean, G over the whole periods between the first
    crossing after ``settle_s`` and the last. ValueError if fewer than two periods remain."""
    x = ref - 0.5 * (np.max(ref) + np.min(ref))
    up = np.nonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))[0] + 1
    up = up[t[up] >= t[0] + settle_s]
    if len(up) < 3:
        raise ValueError(f'fewer than two whole periods of a sine reference after '
                         f'{settle_s:g} s: not a dwell')
    first, last = int(up[0]), int(up[-1])
    # the crossing instants interpolated between the samples around them
    cross = t[up - 1] + (t[up] - t[up - 1]) * (-x[up - 1]) / (x[up] - x[up - 1])
    frequency = (len(up) - 1) / float(cross[-1] - cross[0])
    span = slice(first, last)
    tt = t[span]
    gain = first_harmonic(tt, angle[span], frequency) / first_harmonic(tt, ref[span], frequency)
    amplitude = math.degrees(0.5 * float(np.max(ref) - np.min(ref)))
    return DwellPoint(frequency, amplitude, gain, 0.0)
