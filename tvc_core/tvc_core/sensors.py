"""Sensors of one channel as a rig has them: incremental motor encoder, nozzle angle transducer.

Both are deterministic for a given seed. ``realistic`` sensors quantise (the encoder counts
whole quadrature edges; the transducer is an ADC over its full scale after white noise);
``ideal`` sensors report the true angles and also the true rates, which no real rig has: they
are there to show what the controller does with perfect information.
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np

from .params import SensorParams

__all__ = ['SensorSample', 'ChannelSensors', 'SensorConstants', 'sensor_seeds']

_NOISE_BLOCK = 4096


class SensorSample(NamedTuple):
    """What the sensors of one channel report at one instant.

    Rates are NaN where the sensor does not measure them (every realistic sensor).
    """

    stamp_s: float
    motor_angle_rad: float
    nozzle_angle_rad: float
    motor_rate_rad_s: float = math.nan
    nozzle_rate_rad_s: float = math.nan


class SensorConstants(NamedTuple):
    """What :meth:`ChannelSensors.sample` reads besides the state and the noise stream, for
    the compiled mirror of it (tvc_campaign.kernel)."""

    ideal: bool
    count_rad: float                 # one encoder count
    full_scale_rad: float            # the transducer's range, +-
    lsb_rad: float                   # one transducer code
    codes: int
    noise_rad: float                 # standard deviation of the transducer's noise
    has_errors: bool                 # any offset or gain error at all
    encoder_offset_motor_rad: float
    transducer_gain: float
    transducer_offset_rad: float


def sensor_seeds(seed: int, n_channels: int) -> list[int]:
    """Independent, reproducible seeds for the transducer noise of each channel."""
    children = np.random.SeedSequence(seed).spawn(n_channels)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


class ChannelSensors:
    """Encoder and transducer of one channel.

    Parameters
    ----------
    params : SensorParams
        Resolution, range, noise.
    seed : int
        Seed of the transducer noise.
    nozzle_per_motor_rad : float, optional
        Nozzle angle per motor angle of the actuator (needed only for an
        ``encoder_offset_rad``, which is given in nozzle angle).
    """

    def __init__(self, params: SensorParams, seed: int, *,
                 nozzle_per_motor_rad: float | None = None) -> None:
        self.params = params
        self.ideal = params.model == 'ideal'
        self.counts_per_rev = params.encoder_lines * params.encoder_decoding
        self.count_rad = 2.0 * math.pi / self.counts_per_rev
        self.full_scale_rad = params.transducer_range_rad
        self.codes = 1 << params.transducer_bits
        self.lsb_rad = 2.0 * self.full_scale_rad / self.codes
        self.noise_rad = params.transducer_noise_rad
        # the rig's errors (params.py); skipped altogether when all are zero, so that a rig
        # without them reads exactly the true angles
        self.transducer_offset_rad = params.transducer_offset_rad
        self.transducer_gain = 1.0 + params.transducer_scale_error
        if params.encoder_offset_rad and not nozzle_per_motor_rad:
            raise ValueError('encoder_offset_rad is a nozzle angle: give nozzle_per_motor_rad')
        self.encoder_offset_motor_rad = (params.encoder_offset_rad / nozzle_per_motor_rad
                                         if params.encoder_offset_rad else 0.0)
        self.has_errors = bool(params.transducer_offset_rad or params.transducer_scale_error
                               or params.encoder_offset_rad)
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._noise = np.empty(0)
        self._i = 0

    def _next_noise(self) -> float:
        if self._i >= len(self._noise):
            self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
            self._i = 0
        v = self._noise[self._i]
        self._i += 1
        return v

    def kernel_constants(self) -> SensorConstants:
        """The constants :meth:`sample` reads."""
        return SensorConstants(
            ideal=self.ideal, count_rad=self.count_rad, full_scale_rad=self.full_scale_rad,
            lsb_rad=self.lsb_rad, codes=self.codes, noise_rad=self.noise_rad,
            has_errors=self.has_errors, encoder_offset_motor_rad=self.encoder_offset_motor_rad,
            transducer_gain=self.transducer_gain, transducer_offset_rad=self.transducer_offset_rad)

    def upcoming_noise(self, count: int) -> np.ndarray:
        """The next ``count`` noise values the transducer will use, without using them (the
        compiled loop takes them in one array)."""
        rest = np.asarray(self._noise[self._i:], dtype=float)
        need = count - len(rest)
        if need <= 0:
            return rest[:count]
        blocks = -(-need // _NOISE_BLOCK)
        rng = copy.deepcopy(self._rng)
        return np.concatenate([rest, rng.standard_normal(blocks * _NOISE_BLOCK)])[:count]

    def encoder_count(self, motor_angle_rad: float) -> int:
        """Signed count of an incremental encoder zeroed at power-up (th_m = 0)."""
        return math.floor(motor_angle_rad / self.count_rad)

    def transducer_code(self, nozzle_angle_rad: float) -> int:
        """ADC code of the angle transducer, after noise, clipped to the converter's codes."""
        v = nozzle_angle_rad + self.noise_rad * self._next_noise()
        code = math.floor((v + self.full_scale_rad) / self.lsb_rad + 0.5)
        return 0 if code < 0 else (self.codes - 1 if code >= self.codes else code)

    def sample(self, stamp_s: float, x: list[float]) -> SensorSample:
        """Sample the true state ``x`` = (th_m, th_m', th_n, th_n'), with the rig's errors
        (offsets, transducer gain) in both sensor models."""
        if self.has_errors:
            x = [x[0] + self.encoder_offset_motor_rad, x[1],
                 self.transducer_gain * x[2] + self.transducer_offset_rad,
                 self.transducer_gain * x[3]]
        if self.ideal:
            return SensorSample(stamp_s, x[0], x[2], x[1], x[3])
        motor = self.encoder_count(x[0]) * self.count_rad
        nozzle = self.transducer_code(x[2]) * self.lsb_rad - self.full_scale_rad
        return SensorSample(stamp_s, motor, nozzle)
