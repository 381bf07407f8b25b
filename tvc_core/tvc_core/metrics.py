"""Metrics of a run, computed from the true nozzle angle (or, from a real rig, the transducer).

One function, :func:`channel_metrics`, serves ``tvc sim`` and ``tvc report`` alike: both turn
their data into a :class:`Trace` first, so a run and the bag it wrote give the same figures.
The kind of reference is read from the reference itself: a move that ends on a held value is a
step (settling time, overshoot and steady-state error against the step size); anything else is
tracking (those figures against the reference amplitude, overshoot not defined).

Beside those, the figures an actuator is accepted on (docs/acceptance.md):

* on a step, the **response time** to within 5 % of the final value (the 5 % settling time,
  the figure a TVC actuator's step is specified by) and the **rise time** to 90 %;
* on a step held long enough, **hunting**: over the hold -- the run's last :data:`HOLD_S`,
  beginning at least :data:`HOLD_AFTER_STEP_S` after the step -- the peak-to-peak of the nozzle
  angle and of the torque; a sustained oscillation of the nozzle (at least
  :data:`HUNTING_MIN_CROSSINGS` crossings of its mean, not decaying) whose amplitude exceeds what
  the transducer's own noise and resolution show (:data:`HUNTING_FLOOR_RAD`) is hunting, with
  its amplitude (half the peak-to-peak) and period;
* on tracking, **reversal**: the peak error within +-:data:`REVERSAL_WINDOW_S` of each reversal
  of the reference's velocity (the quadrant glitch of a friction-dominated servo), against the
  RMS error elsewhere (after the first 2 s, as ``rms_error_after_2s_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import SensorParams

__all__ = ['Trace', 'channel_metrics', 'METRIC_KEYS', 'trace_of_run', 'Hunting', 'hunting',
           'response_times', 'Reversal', 'reversal', 'HOLD_S', 'HOLD_AFTER_STEP_S',
           'HUNTING_FLOOR_RAD', 'HUNTING_MIN_CROSSINGS', 'REVERSAL_WINDOW_S']

METRIC_KEYS = ('settling_time_s', 'overshoot_pct', 'steady_state_error_pct', 'max_abs_error_deg',
               'rms_error_deg', 'rms_error_after_2s_deg', 'peak_torque_nm', 'peak_current_a',
               'chattering', 'friction_error_rms_nm', 'max_abs_nozzle_deg', 'saturated_pct',
               'response_time_5pct_s', 'rise_time_90pct_s', 'hold_nozzle_p2p_deg',
               'hold_torque_p2p_nm', 'hunting_amplitude_deg', 'hunting_period_s',
               'reversal_peak_error_deg', 'rms_error_away_from_reversals_deg')

HOLD_S = 2.0                  # the hold over which hunting is looked for [s]
HOLD_AFTER_STEP_S = 1.0       # the hold begins at least this long after the step [s]
HUNTING_MIN_CROSSINGS = 3     # crossings of the mean: one and a half periods at least
# The smallest oscillation amplitude a rig could tell from its transducer: two standard
# deviations of its white noise plus one code of its ADC (the default transducer's).
_SENSOR = SensorParams()
HUNTING_FLOOR_RAD = (2.0 * _SENSOR.transducer_noise_rad
                     + 2.0 * _SENSOR.transducer_range_rad / (1 << _SENSOR.transducer_bits))
REVERSAL_WINDOW_S = 0.25      # half-width of the window around a velocity reversal [s]


@dataclass
class Trace:
    """Samples of one channel that the metrics need (SI units)."""

    t: np.ndarray
    ref_angle_rad: np.ndarray
    nozzle_angle_rad: np.ndarray          # true angle (sim) or transducer (rig)
    torque_nm: np.ndarray                 # applied motor torque
    torque_constant_nm_per_a: float = 0.075
    torque_limit_nm: float = 1.5
    torque_unsaturated_nm: np.ndarray | None = None
    friction_true_nm: np.ndarray | None = None
    friction_est_nm: np.ndarray | None = None
    ground_truth: bool = True
    noise_floor_rad: float = HUNTING_FLOOR_RAD


def trace_of_run(run) -> Trace:
    """The :class:`Trace` of a :class:`~tvc_core.sim.ChannelRun`."""
    return Trace(t=run.t, ref_angle_rad=run.ref[:, 0], nozzle_angle_rad=run.state[:, 2],
                 torque_nm=run.applied_nm, torque_constant_nm_per_a=run.torque_constant_nm_per_a,
                 torque_limit_nm=run.torque_limit_nm,
                 torque_unsaturated_nm=run.internals.get('torque_unsaturated_nm'),
                 friction_true_nm=run.friction_nm,
                 friction_est_nm=run.internals.get('friction_estimate_nm'))


def _reference_kind(t: np.ndarray, ref: np.ndarray,
                    angle: np.ndarray) -> tuple[str, float, float, float]:
    """('step', size, start time, final) or ('tracking', amplitude, start time, centre).

    A step taken at the first sample is measured from where the nozzle started.
    """
    final = ref[-1]
    tail = t >= t[0] + 0.8 * (t[-1] - t[0])
    moved = np.nonzero(np.abs(ref - ref[0]) > 1e-12)[0]
    start = float(t[moved[0]]) if len(moved) else float(t[0])
    initial = ref[0] if len(moved) else angle[0]
    if np.all(np.abs(ref[tail] - final) <= 1e-12) and abs(final - initial) > 1e-9:
        return 'step', float(final - initial), start, float(final)
    centre = 0.5 * (np.max(ref) + np.min(ref))
    return 'tracking', float(0.5 * (np.max(ref) - np.min(ref))), start, float(centre)


def _settling_time(t: np.ndarray, err: np.ndarray, band: float, start: float) -> float | None:
    """Time from ``start`` after which |err| stays within ``band``; None if it never does."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    if last + 1 >= len(t):
        return None
    return max(0.0, float(t[last + 1] - start))


def response_times(t: np.ndarray, angle: np.ndarray, start_s: float, initial: float,
                   final: float) -> tuple[float | None, float | None]:
    """(response time to within 5 % of the final value, rise time to 90 %) of a step [s], from
    the step at ``start_s``; None where the response never gets there. Sample times, as the
    settling time."""
    size = final - initial
    after = t >= start_s
    ta, xa = t[after], angle[after]
    t5 = _settling_time(ta, xa - final, 0.05 * abs(size), start_s)
    reached = np.nonzero((xa - initial) * math.copysign(1.0, size) >= 0.9 * abs(size))[0]
    t90 = float(ta[reached[0]] - start_s) if len(reached) else None
    return t5, t90


@dataclass(frozen=True)
class Hunting:
    """What the hold after a step shows (see the module docstring)."""

    nozzle_p2p_rad: float        # peak-to-peak of the nozzle angle over the hold
    torque_p2p_nm: float         # peak-to-peak of the motor torque over the hold
    hunting: bool                # a sustained oscillation above the noise floor
    amplitude_rad: float         # half the nozzle's peak-to-peak when hunting, else 0
    period_s: float | None       # mean period of the oscillation when hunting


def hunting(t: np.ndarray, angle_rad: np.ndarray, torque_nm: np.ndarray,
            floor_rad: float = HUNTING_FLOOR_RAD) -> Hunting:
    """Hunting over the samples given (the hold): peak-to-peaks, and whether the nozzle angle
    oscillates -- at least :data:`HUNTING_MIN_CROSSINGS` crossings of its mean, counted with a
    hysteresis of a quarter of the amplitude so that noise does not count, and a second half
    whose peak-to-peak is at least half the first's (a decaying transient is not hunting) --
    with an amplitude above ``floor_rad``."""
    if len(t) < 4:
        raise ValueError('a hold needs at least four samples')
    x = angle_rad - float(np.mean(angle_rad))
    p2p = float(np.max(angle_rad) - np.min(angle_rad))
    torque_p2p = float(np.max(torque_nm) - np.min(torque_nm))
    amplitude = 0.5 * p2p
    level = 0.25 * amplitude
    crossings: dict = {1: [], -1: []}        # upward, downward
    side = 0
    for i in np.nonzero(np.abs(x) > level)[0]:
        now = 1 if x[i] > 0.0 else -1
        if side and now != side:
            crossings[now].append(float(t[i]))
        side = now
    half = len(t) // 2
    first = float(np.ptp(angle_rad[:half]))
    second = float(np.ptp(angle_rad[half:]))
    count = len(crossings[1]) + len(crossings[-1])
    sustained = count >= HUNTING_MIN_CROSSINGS and second >= 0.5 * first
    found = bool(sustained and amplitude > floor_rad)
    # the period from crossings in one direction (an offset of the mean shifts those of the
    # other direction): the mean over both directions of their spacing
    spans = [(c[-1] - c[0]) / (len(c) - 1) for c in crossings.values() if len(c) >= 2]
    period = float(np.mean(spans)) if found and spans else None
    return Hunting(p2p, torque_p2p, found, amplitude if found else 0.0, period)


@dataclass(frozen=True)
class Reversal:
    """The error around the reversals of the reference's velocity, and elsewhere."""

    times_s: tuple               # the reversals measured
    peak_error_rad: float        # largest |error| within +-window of any of them
    rms_elsewhere_rad: float | None   # RMS error outside the windows, after the first 2 s


def reversal(t: np.ndarray, ref_rad: np.ndarray, err_rad: np.ndarray,
             window_s: float = REVERSAL_WINDOW_S) -> Reversal | None:
    """:class:`Reversal` of a tracking run; None if its reference never reverses inside it
    (with a whole window on each side)."""
    rate = np.diff(ref_rad)
    sign = np.sign(rate)
    nz = np.nonzero(sign)[0]
    flips = nz[1:][sign[nz[1:]] != sign[nz[:-1]]]      # first sample of the new direction
    times = [float(t[i]) for i in flips
             if t[i] - window_s >= t[0] and t[i] + window_s <= t[-1]]
    if not times:
        return None
    near = np.zeros(len(t), dtype=bool)
    for tr in times:
        near |= np.abs(t - tr) <= window_s
    peak = float(np.max(np.abs(err_rad[near])))
    away = ~near & (t >= t[0] + 2.0)
    rms = float(np.sqrt(np.mean(err_rad[away] ** 2))) if np.any(away) else None
    return Reversal(tuple(times), peak, rms)


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def channel_metrics(tr: Trace) -> dict:
    """Settling time (2 % band), overshoot, steady-state error, tracking error, effort."""
    t, ref, ang = tr.t, tr.ref_angle_rad, tr.nozzle_angle_rad
    if len(t) < 2:
        raise ValueError('a trace needs at least two samples')
    err = ref - ang
    duration = float(t[-1] - t[0])
    kind, size, start, final = _reference_kind(t, ref, ang)
    tail = t >= t[0] + 0.9 * duration
    out: dict = {'reference_kind': kind}
    if kind == 'step':
        rel = (ang - final) * math.copysign(1.0, size)
        after = t >= start
        out['settling_time_s'] = _settling_time(t[after], ang[after] - final, 0.02 * abs(size),
                                                start)
        out['overshoot_pct'] = max(0.0, float(np.max(rel[after]))) / abs(size) * 100.0
        out['steady_state_error_pct'] = abs(float(np.mean(ang[tail])) - final) / abs(size) * 100.0
        out['response_time_5pct_s'], out['rise_time_90pct_s'] = response_times(
            t, ang, start, final - size, final)
        hold = t >= t[-1] - HOLD_S
        if t[-1] - HOLD_S >= start + HOLD_AFTER_STEP_S and np.count_nonzero(hold) >= 4:
            h = hunting(t[hold], ang[hold], tr.torque_nm[hold], tr.noise_floor_rad)
            out['hold_nozzle_p2p_deg'] = math.degrees(h.nozzle_p2p_rad)
            out['hold_torque_p2p_nm'] = h.torque_p2p_nm
            out['hunting_amplitude_deg'] = math.degrees(h.amplitude_rad)
            out['hunting_period_s'] = h.period_s
    else:
        amp = abs(size) if size != 0.0 else 1.0
        out['settling_time_s'] = _settling_time(t, err, 0.02 * amp, start)
        out['overshoot_pct'] = None
        out['steady_state_error_pct'] = float(np.max(np.abs(err[tail]))) / amp * 100.0
        rev = reversal(t, ref, err)
        if rev is not None:
            out['reversal_peak_error_deg'] = math.degrees(rev.peak_error_rad)
            out['rms_error_away_from_reversals_deg'] = (
                None if rev.rms_elsewhere_rad is None else math.degrees(rev.rms_elsewhere_rad))
    out['max_abs_error_deg'] = math.degrees(float(np.max(np.abs(err))))
    out['rms_error_deg'] = math.degrees(float(np.sqrt(np.mean(err * err))))
    late = t >= t[0] + 2.0
    out['rms_error_after_2s_deg'] = (math.degrees(float(np.sqrt(np.mean(err[late] ** 2))))
                                     if np.any(late) else None)
    u = tr.torque_nm
    peak = float(np.max(np.abs(u)))
    out['peak_torque_nm'] = peak
    out['peak_current_a'] = peak / tr.torque_constant_nm_per_a
    # chattering: total variation of the control effort per second [N m/s]
    out['chattering'] = float(np.sum(np.abs(np.diff(u)))) / duration if duration > 0 else 0.0
    if tr.friction_true_nm is not None and tr.friction_est_nm is not None:
        fe = tr.friction_est_nm - tr.friction_true_nm
        fe = fe[np.isfinite(fe)]
        out['friction_error_rms_nm'] = _finite(float(np.sqrt(np.mean(fe * fe)))) if len(fe) \
            else None
    else:
        out['friction_error_rms_nm'] = None
    out['max_abs_nozzle_deg'] = math.degrees(float(np.max(np.abs(ang))))
    if tr.torque_unsaturated_nm is not None:
        sat = np.abs(tr.torque_unsaturated_nm) > tr.torque_limit_nm * (1 + 1e-12)
        out['saturated_pct'] = float(np.mean(sat)) * 100.0
    else:
        out['saturated_pct'] = None
    # every key in every report, in one order, None where undefined
    out = {'reference_kind': kind, **{key: out.get(key) for key in METRIC_KEYS},
           'ground_truth': tr.ground_truth}
    return {k: (_finite(v) if isinstance(v, float) else v) for k, v in out.items()}
