"""Metrics of a run, computed from the true nozzle angle (or, from a real rig, the transducer).

One function, :func:`channel_metrics`, serves ``tvc sim`` and ``tvc report`` alike: both turn
their data into a :class:`Trace` first, so a run and the bag it wrote give the same figures.
The kind of reference is read from the reference itself: a move that ends on a held value is a
step (settling time, overshoot and steady-state error against the step size); anything else is
tracking (those figures against the reference amplitude, overshoot not defined).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['Trace', 'channel_metrics', 'METRIC_KEYS', 'trace_of_run']

METRIC_KEYS = ('settling_time_s', 'overshoot_pct', 'steady_state_error_pct', 'max_abs_error_deg',
               'rms_error_deg', 'rms_error_after_2s_deg', 'peak_torque_nm', 'peak_current_a',
               'chattering', 'friction_error_rms_nm', 'max_abs_nozzle_deg', 'saturated_pct')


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
    else:
        amp = abs(size) if size != 0.0 else 1.0
        out['settling_time_s'] = _settling_time(t, err, 0.02 * amp, start)
        out['overshoot_pct'] = None
        out['steady_state_error_pct'] = float(np.max(np.abs(err[tail]))) / amp * 100.0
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
    out['ground_truth'] = tr.ground_truth
    return {k: (_finite(v) if isinstance(v, float) else v) for k, v in out.items()}
