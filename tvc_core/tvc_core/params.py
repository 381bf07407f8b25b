"""Typed, validated parameters of one TVC channel, in SI units.

Every parameter is a dataclass field that carries its unit, its allowed range and a one-line
description in the field metadata. The same metadata validates a YAML file offline
(:func:`load_yaml`), builds the ROS 2 parameter descriptors of the nodes, and documents the
parameters, so the three can never disagree.

The defaults are Table II of Wang, Lin and Yu (2016) with the typos fixed as ``docs/model.md``
explains: Jm = 1.78e-5 kg m^2 (printed 1.78e5), Vm in N m s/rad (printed N m/A).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

from . import plugins

__all__ = [
    'LawSections',
    'ActuatorParams', 'ChannelConfig', 'DisturbanceParams', 'DriveParams', 'InputParams',
    'ParameterError', 'PidGains', 'parameter', 'range_text', 'check_value',
    'ReferenceParams', 'SensorParams', 'SmcGains', 'SupervisorParams', 'apply_overrides_file',
    'describe', 'from_mapping',
    'load_yaml', 'read_yaml', 'to_mapping', 'CHANNEL_NAMES', 'PLANT_SECTIONS', 'EffectsParams',
    'apply_plant_overrides_file', 'apply_overrides', 'differences', 'plant_only_fields',
]

CHANNEL_NAMES = ('pitch', 'yaw')
# The sections of a ChannelConfig that describe the plant (what --plant-params may change, what
# the plant node declares); the others belong to the controller and the autopilot.
PLANT_SECTIONS = ('actuator', 'disturbance', 'sensors', 'effects')


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of its allowed range."""


def parameter(default: Any, unit: str, description: str, low: float | None = None,
              high: float | None = None, *, low_open: bool = False,
              choices: tuple | None = None, read_only: bool = False,
              plant_only: bool = False) -> Any:
    """Declare a parameter field with its unit, range and description (``plant_only``: a
    property of the rig that only the plant reads, never the controller's model)."""
    return field(default=default, metadata={
        'unit': unit, 'description': description, 'low': low, 'high': high,
        'low_open': low_open, 'choices': choices, 'read_only': read_only,
        'plant_only': plant_only})


@dataclass(frozen=True)
class ActuatorParams:
    """Electromechanical actuator and nozzle of one channel (paper Table II, eqs. 4-15)."""

    motor_inertia_kg_m2: float = parameter(1.78e-5, 'kg m^2', 'Jm, motor rotor and screw inertia',
                                           0.0, 1.0, low_open=True)
    motor_damping_nm_s_per_rad: float = parameter(1.0e-3, 'N m s/rad', 'Vm, motor viscous '
                                                  'friction', 0.0, 10.0)
    gear_ratio: float = parameter(3.0, '1', 'Ng, gear reduction between motor and ball screw', 0.0,
                                  1000.0, low_open=True)
    transmission_efficiency: float = parameter(0.85, '1', 'eta_m, transmission efficiency', 0.0,
                                               1.0, low_open=True)
    screw_lead_m: float = parameter(6.0e-3, 'm', 'Lb, ball-screw lead (travel per screw turn)',
                                    0.0, 0.1, low_open=True)
    moment_arm_m: float = parameter(0.3447, 'm', 'H, actuator moment arm about the nozzle pivot',
                                    0.0, 10.0, low_open=True)
    shaft_stiffness_n_per_m: float = parameter(2.0e8, 'N/m', 'Kr, actuator shaft stiffness', 0.0,
                                               1e12, low_open=True)
    nozzle_inertia_kg_m2: float = parameter(9.2, 'kg m^2', 'Jn, nozzle inertia about its pivot',
                                            0.0, 1e4, low_open=True)
    nozzle_damping_nm_s_per_rad: float = parameter(55.0, 'N m s/rad', 'Vn, velocity friction of '
                                                   'the sealing ring (eq. 12)', 0.0, 1e5)
    nozzle_stiffness_nm_per_rad: float = parameter(5.0, 'N m/rad', 'Bn, position friction of the '
                                                   'sealing ring (eq. 12)', 0.0, 1e6)
    deadzone_upper_nm: float = parameter(0.0, 'N m', 'U+, upper dead-zone edge of the shaft '
                                         'torque (eq. 4); 0 disables', 0.0, 1e4)
    deadzone_lower_nm: float = parameter(0.0, 'N m', 'U-, lower dead-zone edge of the shaft '
                                         'torque (eq. 4, given as a value <= 0); 0 disables', -1e4,
                                         0.0)
    torque_constant_nm_per_a: float = parameter(0.075, 'N m/A', 'Kt, motor torque constant', 0.0,
                                                10.0, low_open=True)
    max_current_a: float = parameter(20.0, 'A', 'drive current limit', 0.0, 1e3, low_open=True)
    nozzle_limit_rad: float = parameter(math.radians(10.0), 'rad', 'mechanical hard stop of the '
                                        'nozzle, +- this angle', 0.0, math.radians(30.0),
                                        low_open=True)

    @property
    def torque_limit_nm(self) -> float:
        """Motor torque limit: current limit times torque constant (1.5 N m by default)."""
        return self.max_current_a * self.torque_constant_nm_per_a


@dataclass(frozen=True)
class EffectsParams:
    """Effects of a real EMA that the paper's plant leaves out, each off at its default.

    Plant side only: the controllers never read this section, so a parameter file that sets it
    changes the true plant and not the controller's model. With every effect off the plant is
    the paper's (``model.ChannelPlant``); ``tvc_core.plant_effects`` names each effect's
    published model. The viscous part of the motor friction is the paper's Vm
    (``actuator.motor_damping_nm_s_per_rad``).
    """

    torque_constant_scale: float = parameter(1.0, '1', 'true torque constant over the nominal '
                                             'one the drive converts torque to current with '
                                             '(magnet temperature drift); the current limit '
                                             'holds, so the torque limit scales with it', 0.5,
                                             1.5)
    current_loop_bandwidth_hz: float = parameter(0.0, 'Hz', "bandwidth of the drive's closed "
                                                 'current loop (first order); 0 = the torque '
                                                 'follows the command at once', 0.0, 1e5)
    voltage_limit_v: float = parameter(0.0, 'V', 'largest winding voltage the drive can apply '
                                       '(DC-motor equivalent); 0 = unlimited; needs '
                                       'current_loop_bandwidth_hz > 0', 0.0, 1e4)
    winding_resistance_ohm: float = parameter(0.3, 'Ohm', 'winding resistance (DC-motor '
                                              'equivalent), with voltage_limit_v', 0.0, 100.0,
                                              low_open=True)
    winding_inductance_h: float = parameter(3.0e-4, 'H', 'winding inductance (DC-motor '
                                            'equivalent), with voltage_limit_v', 0.0, 1.0,
                                            low_open=True)
    coulomb_friction_nm: float = parameter(0.0, 'N m', 'Coulomb friction of the motor bearings, '
                                           'gear and ball screw, at the motor shaft; 0 = none',
                                           0.0, 10.0)
    static_friction_ratio: float = parameter(1.5, '1', 'breakaway (static) over Coulomb '
                                             'friction; 1 = no Stribeck effect', 1.0, 10.0)
    stribeck_rate_rad_s: float = parameter(5.0, 'rad/s', 'Stribeck velocity: the friction falls '
                                           'from static to Coulomb over about this motor rate',
                                           0.0, 1e4, low_open=True)
    backlash_rad: float = parameter(0.0, 'rad', 'total play of the gear at its output (ball-'
                                    'screw) shaft; 0 = none', 0.0, 0.5)
    gear_stiffness_nm_per_rad: float = parameter(0.0, 'N m/rad', 'contact stiffness of the '
                                                 'engaged gear at its output shaft, in series '
                                                 'with the shaft; 0 = rigid', 0.0, 1e9)
    flexseal_hysteresis_nm: float = parameter(0.0, 'N m', 'saturation torque of the flexseal '
                                              'hysteresis (Dahl model); 0 = none', 0.0, 1e4)
    flexseal_hysteresis_stiffness_nm_per_rad: float = parameter(
        2000.0, 'N m/rad', 'slope of the flexseal hysteresis torque against the nozzle angle '
        'just after a reversal (Dahl model)', 0.0, 1e8, low_open=True)

    @property
    def transmission_only(self) -> bool:
        """Only the backlash and gear stiffness are on (or nothing): a piecewise-linear plant."""
        return (self.torque_constant_scale == 1.0 and self.current_loop_bandwidth_hz == 0.0
                and self.coulomb_friction_nm == 0.0 and self.flexseal_hysteresis_nm == 0.0)

    @property
    def all_off(self) -> bool:
        """Every effect off: the paper's plant."""
        return (self.transmission_only and self.backlash_rad == 0.0
                and self.gear_stiffness_nm_per_rad == 0.0)


@dataclass(frozen=True)
class DisturbanceParams:
    """Unstructured disturbance torque w(t) = A sin(2 pi f t + phase) on t_start <= t <= t_end."""

    amplitude_nm: float = parameter(0.0, 'N m', 'A, disturbance amplitude at the nozzle', -1e4,
                                    1e4)
    frequency_hz: float = parameter(1.0 / (2.0 * math.pi), 'Hz', 'f, disturbance frequency', 0.0,
                                    1e3)
    phase_rad: float = parameter(0.0, 'rad', 'disturbance phase', -2 * math.pi, 2 * math.pi)
    start_s: float = parameter(0.0, 's', 'disturbance acts from this time', 0.0, 1e6)
    end_s: float = parameter(0.0, 's', 'disturbance acts until this time', 0.0, 1e6)


@dataclass(frozen=True)
class SensorParams:
    """Incremental motor encoder and nozzle angle transducer of one channel."""

    model: str = parameter('realistic', '', "'realistic' (quantised, noisy) or 'ideal' (true "
                           'angles and rates)', choices=('realistic', 'ideal'))
    encoder_lines: int = parameter(4096, 'lines/rev', 'incremental encoder lines per motor turn',
                                   1, 1 << 20)
    encoder_decoding: int = parameter(4, 'counts/line', 'quadrature decoding factor',
                                      choices=(1, 2, 4))
    transducer_bits: int = parameter(16, 'bit', 'nozzle angle transducer ADC resolution', 4, 32)
    transducer_range_rad: float = parameter(math.radians(10.0), 'rad', 'transducer full scale, '
                                            '+- this angle', 0.0, 1.0, low_open=True)
    transducer_noise_rad: float = parameter(math.radians(1e-3), 'rad', 'transducer white noise, '
                                            'RMS', 0.0, 0.1)
    rate_hz: float = parameter(1000.0, 'Hz', 'sampling rate of both sensors', 1.0, 100000.0)
    # The rig's errors: only the plant's sensors have them, the controller takes the readings
    # as they come (the controller node does not declare them). All off by default.
    transducer_offset_rad: float = parameter(0.0, 'rad', 'zero error of the nozzle transducer: '
                                             'added to the angle it reads', -0.1, 0.1,
                                             plant_only=True)
    transducer_scale_error: float = parameter(0.0, '1', 'gain error of the nozzle transducer: '
                                              'it reads (1 + this) times the angle', -0.5, 0.5,
                                              plant_only=True)
    encoder_offset_rad: float = parameter(0.0, 'rad', 'encoder-to-nozzle zero offset, in nozzle '
                                          'angle: the motor encoder reads as if the nozzle '
                                          'were this much further', -0.2, 0.2, plant_only=True)
    extra_delay_samples: int = parameter(0, 'samples', 'loop delay the rig adds beyond the one '
                                         'sample of computation (the command is applied this '
                                         'many samples later)', 0, 100, plant_only=True)


@dataclass(frozen=True)
class SmcGains:
    """Sliding-mode controller of Theorem 1, reduced (rigid-shaft) form (docs/controller.md)."""

    k: float = parameter(30.0, '1/s', 'k, slope of the sliding surface s = de/dt + k e (eq. 19)',
                         0.0, 1e4, low_open=True)
    k_prime: float = parameter(1.0, '1', "k', weight of the nozzle transducer in the error (eqs. "
                               '2-3)', 0.0, 1.0)
    eta: float = parameter(80.0, '1/s', 'eta, reaching gain of the continuous robust term (eq. '
                           '23)', 0.0, 1e5, low_open=True)
    lambda1: float = parameter(1.0e8, 'see README', 'lambda1, fuzzy friction adaptation gain '
                               '(eq. 24)', 0.0, 1e12)
    lambda3: float = parameter(5.0e5, 'see README', 'lambda3, gamma1 adaptation gain (eq. 26)',
                               0.0, 1e12)
    adaptation_band_m_per_s: float = parameter(5.0e-3, 'm/s', '|s| used by the adaptive laws is '
                                               'clipped to this band', 0.0, 10.0, low_open=True)
    adaptation_deadzone_m_per_s: float = parameter(
        9.0e-4, 'm/s', 'while the reference is held: the adaptive laws integrate s less this, and '
        'while |s| is within it they leak instead (dead-zone modification); 0 = off', 0.0, 10.0)
    adaptation_leak_per_s: float = parameter(
        5.0, '1/s', 'rate at which the fuzzy estimate and gamma1 leak to zero within the '
        'dead zone', 0.0, 1e4)
    fuzzy_sets: int = parameter(5, '1', 'M, Gaussian membership functions per input (M x M rules)',
                                2, 15)
    fuzzy_angle_range_rad: float = parameter(math.radians(6.0), 'rad', 'fuzzy input range of the '
                                             'nozzle angle, +- this', 0.0, 1.0, low_open=True)
    fuzzy_rate_range_rad_s: float = parameter(math.radians(6.0), 'rad/s', 'fuzzy input range of '
                                              'the nozzle rate, +- this', 0.0, 10.0, low_open=True)
    friction_bound_nm: float = parameter(200.0, 'N m', 'projection bound on the estimated '
                                         'friction', 0.0, 1e5, low_open=True)
    gamma1_bound_nm: float = parameter(200.0, 'N m', 'projection bound on gamma1', 0.0, 1e5,
                                       low_open=True)
    observer_bandwidth_rad_s: float = parameter(600.0, 'rad/s', 'bandwidth of the motor '
                                                'angle/rate observer', 1.0, 1e5)
    deflection_filter_hz: float = parameter(0.5, 'Hz', 'cut-off of the low-pass filter on the '
                                            'nozzle transducer minus motor encoder', 0.0, 1e3,
                                            low_open=True)
    switching: str = parameter('continuous', '', "'continuous' (Remark 3) or 'sign' "
                               '(conventional switching, for comparison)',
                               choices=('continuous', 'sign'))
    switching_gain_nm: float = parameter(30.0, 'N m', 'gain of the sign() term when '
                                         "switching='sign'", 0.0, 1e5)


@dataclass(frozen=True)
class PidGains:
    """PID baseline on the nozzle angle (the paper's comparison)."""

    kp_nm_per_rad: float = parameter(73.2, 'N m/rad', 'proportional gain', 0.0, 1e7)
    ki_nm_per_rad_s: float = parameter(1830.0, 'N m/(rad s)', 'integral gain', 0.0, 1e9)
    kd_nm_s_per_rad: float = parameter(2.34, 'N m s/rad', 'derivative gain', 0.0, 1e5)
    setpoint_weight: float = parameter(1.0, '1', 'b, share of the reference in the proportional '
                                       'term (2-DOF PID: u = Kp (b r - y) + ...)', 0.0, 1.0)
    integral_limit_nm: float = parameter(0.3, 'N m', 'anti-windup clamp on the integral term', 0.0,
                                         1e3)
    integral_band_rad: float = parameter(math.radians(0.01), 'rad', 'integral separation: '
                                         'integrate only while |error| < this; 0 = always', 0.0,
                                         1.0)


@dataclass(frozen=True)
class ReferenceParams:
    """Nozzle angle reference of one channel (what the autopilot commands)."""

    profile: str = parameter('step', '', 'reference shape',
                             choices=('step', 'sine', 'chirp', 'hold'))
    amplitude_rad: float = parameter(math.radians(1.0), 'rad', 'step size or sine amplitude', -1.0,
                                     1.0)
    offset_rad: float = parameter(0.0, 'rad', 'constant added to the profile', -1.0, 1.0)
    start_s: float = parameter(0.0, 's', 'time the profile starts', 0.0, 1e6)
    period_s: float = parameter(8.0, 's', 'sine period', 0.0, 1e6, low_open=True)
    chirp_f0_hz: float = parameter(0.1, 'Hz', 'chirp start frequency', 0.0, 1e3)
    chirp_f1_hz: float = parameter(5.0, 'Hz', 'chirp end frequency', 0.0, 1e3)
    chirp_duration_s: float = parameter(20.0, 's', 'chirp sweep duration', 0.0, 1e6, low_open=True)
    rate_limit_rad_s: float = parameter(0.0, 'rad/s', 'step slew-rate limit (point-to-point); 0 '
                                        '= none', 0.0, 100.0)
    accel_limit_rad_s2: float = parameter(0.0, 'rad/s^2', 'step acceleration limit; 0 = none', 0.0,
                                          1e5)
    limit_margin_rad: float = parameter(math.radians(0.5), 'rad', 'references are clamped this '
                                        'far inside the hard stop', 0.0, 0.5)


@dataclass(frozen=True)
class SupervisorParams:
    """Fault detection of the controller: when to stop trusting its inputs (docs/safety.md)."""

    sensor_timeout_periods: int = parameter(50, 'periods', 'controller periods without a fresh '
                                            'sensor sample before the safe state', 1, 10000)
    reference_timeout_s: float = parameter(0.5, 's', 'age of the last valid reference after '
                                           'which the controller holds the nozzle where it is',
                                           0.0, 60.0, low_open=True)
    max_reference_rate_rad_s: float = parameter(1.0, 'rad/s', 'reference rates beyond this are '
                                                'clamped (what the actuator can follow)', 0.0,
                                                100.0, low_open=True)
    max_reference_accel_rad_s2: float = parameter(100.0, 'rad/s^2', 'reference accelerations '
                                                  'beyond this are clamped', 0.0, 1e5,
                                                  low_open=True)
    max_motor_rate_rad_s: float = parameter(5000.0, 'rad/s', 'an encoder step implying a faster '
                                            'motor than this is a fault', 0.0, 1e5, low_open=True)
    max_disagreement_rad: float = parameter(0.0035, 'rad', 'nozzle transducer and motor encoder '
                                            'disagreeing by more (nozzle angle) is a fault', 0.0,
                                            1.0, low_open=True)
    frozen_samples: int = parameter(50, 'samples', 'identical transducer readings in a row that '
                                    'mean a frozen sensor (its noise moves a live one)', 2, 100000)


@dataclass(frozen=True)
class InputParams:
    """How a loop node takes messages from outside: the trust boundary (docs/safety.md)."""

    max_message_bytes: int = parameter(4096, 'B', 'a message larger than this is refused before '
                                       'it is decoded', 256, 1 << 24)
    max_stamp_lead_s: float = parameter(0.005, 's', 'a sample or reference stamped further ahead '
                                        "of this node's clock is refused", 0.0, 3600.0)
    max_sample_age_s: float = parameter(0.02, 's', 'a sensor sample stamped further behind this '
                                        "node's clock is refused", 0.0, 3600.0, low_open=True)
    source_release_s: float = parameter(0.5, 's', 'a bound sender silent for this long is '
                                        'released: the next one may bind', 0.001, 3600.0)
    max_messages_per_tick: int = parameter(20, 'messages', 'at most this many messages of one '
                                           'topic are taken per loop period; the rest wait in '
                                           'the bounded DDS queue', 1, 100000)


@dataclass(frozen=True)
class DriveParams:
    """When a drive refuses to apply a torque (docs/safety.md, Fail-safe)."""

    command_timeout_s: float = parameter(0.05, 's', 'watchdog: with no torque command for this '
                                         'long the torque is disabled', 0.001, 10.0)
    max_command_age_periods: int = parameter(10, 'periods', 'a command answering a sample older '
                                             'than this is refused (torque off)', 1, 100000)
    stall_periods: int = parameter(20, 'periods', 'realtime: a drive that could not sample for '
                                   'this long stalled: torque off for the stall, then it '
                                   'resynchronises instead of catching up', 2, 100000)


@dataclass(frozen=True)
class LawSections:
    """The parameter sections of plug-in control laws (``tvc_core.controllers.ControlLaw``),
    by section name: a parameter file gives them beside ``smc`` and ``pid`` (``cascade:``, say),
    and each is its law's own ``Params`` dataclass, validated as every other section."""

    values: tuple = ()           # ((section, Params instance), ...), sorted by section

    def get(self, section: str, default: Any = None) -> Any:
        for name, value in self.values:
            if name == section:
                return value
        return default

    def with_section(self, section: str, value: Any) -> 'LawSections':
        kept = [(n, v) for n, v in self.values if n != section]
        return LawSections(tuple(sorted(kept + [(section, value)], key=lambda nv: nv[0])))


@dataclass(frozen=True)
class ChannelConfig:
    """Everything one channel needs: plant, sensors, controllers and reference."""

    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    smc: SmcGains = field(default_factory=SmcGains)
    pid: PidGains = field(default_factory=PidGains)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    effects: EffectsParams = field(default_factory=EffectsParams)
    # the sections of plug-in laws, given in a file under their own names (not as ``laws:``)
    laws: LawSections = field(default_factory=LawSections, metadata={'law_sections': True})


# --- validation -------------------------------------------------------------------------------

def range_text(meta: Mapping[str, Any]) -> str:
    """The allowed values of a parameter field, as its refusals and descriptors say them."""
    if meta.get('choices'):
        return 'one of ' + ', '.join(repr(c) for c in meta['choices'])
    low, high = meta.get('low'), meta.get('high')
    lo = '-inf' if low is None else f'{low:g}'
    hi = 'inf' if high is None else f'{high:g}'
    bracket = '(' if meta.get('low_open') or low is None else '['
    unit = f" {meta['unit']}" if meta.get('unit') and meta['unit'] != '1' else ''
    return f'{bracket}{lo}, {hi}]{unit}'


def check_value(key: str, value: Any, f: dataclasses.Field) -> Any:
    """Return ``value`` converted to the field's type, or raise ParameterError naming the key."""
    meta = f.metadata
    allowed = range_text(meta)
    if value is None:
        raise ParameterError(f'{key}: missing value; allowed {allowed}')
    types = {'float': float, 'int': int, 'str': str, 'bool': bool}
    typ = f.type if isinstance(f.type, type) else types[f.type]
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{key} = {value!r}: expected a number; allowed {allowed}')
        try:
            value = float(value)
        except OverflowError:
            raise ParameterError(f'{key} = {_short(value)}: too large for a float; allowed '
                                 f'{allowed}') from None
        if not math.isfinite(value):
            raise ParameterError(f'{key} = {value!r}: not finite; allowed {allowed}')
    elif typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f'{key} = {value!r}: expected an integer; allowed {allowed}')
    elif typ is str:
        if not isinstance(value, str):
            raise ParameterError(f'{key} = {value!r}: expected a string; allowed {allowed}')
    if meta.get('choices') is not None:
        if value not in meta['choices']:
            raise ParameterError(f'{key} = {value!r}: not allowed; allowed {allowed}')
        return value
    low, high = meta.get('low'), meta.get('high')
    too_low = low is not None and (value <= low if meta.get('low_open') else value < low)
    if too_low or (high is not None and value > high):
        raise ParameterError(f'{key} = {value!r}: out of range; allowed {allowed}')
    return value


def from_mapping(cls: type, mapping: Mapping[str, Any] | None, prefix: str = '',
                 base: Any = None) -> Any:
    """Build dataclass ``cls`` from a nested mapping, on top of ``base`` (or the defaults).

    Unknown keys are refused (a misspelt gain must not silently fall back to its default);
    keys that are absent keep the value of ``base``.
    """
    base = cls() if base is None else base
    if mapping is None:
        return base
    if not isinstance(mapping, Mapping):
        raise ParameterError(f'{prefix.rstrip(".") or "<top>"}: expected a mapping, '
                             f'got {mapping!r}')
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get('law_sections')}
    unknown = sorted((k for k in mapping if k not in fields), key=repr)
    law_sections: dict[str, type] = {}
    if unknown and cls is ChannelConfig:
        law_sections = plugins.sections()
        unknown = [k for k in unknown if k not in law_sections]
    if unknown:
        name = unknown[0] if isinstance(unknown[0], str) and unknown[0].isprintable() \
            else repr(unknown[0])
        raise ParameterError(f'{prefix}{name}: unknown parameter; known: '
                             + ', '.join(sorted([*fields, *law_sections])))
    changes = {}
    laws = base.laws if cls is ChannelConfig else None
    for name, value in mapping.items():
        if name not in fields:          # the section of a plug-in law
            params = law_sections[name]
            laws = laws.with_section(name, from_mapping(
                params, value, f'{prefix}{name}.', laws.get(name) or params()))
            changes['laws'] = laws
            continue
        f = fields[name]
        key = prefix + name
        sub = getattr(base, name)
        if dataclasses.is_dataclass(sub):
            changes[name] = from_mapping(type(sub), value, key + '.', sub)
        else:
            changes[name] = check_value(key, value, f)
    result = dataclasses.replace(base, **changes)
    _check_consistency(result, prefix)
    return result


def _check_consistency(obj: Any, prefix: str) -> None:
    """Rules that span several parameters."""
    if isinstance(obj, DisturbanceParams) and obj.end_s < obj.start_s:
        raise ParameterError(f'{prefix}end_s = {obj.end_s!r}: must be >= {prefix}start_s '
                             f'= {obj.start_s!r}')
    if isinstance(obj, EffectsParams) and obj.voltage_limit_v > 0.0 and \
            obj.current_loop_bandwidth_hz == 0.0:
        raise ParameterError(f'{prefix}voltage_limit_v = {obj.voltage_limit_v!r}: needs a current '
                             f'loop, {prefix}current_loop_bandwidth_hz > 0')
    if isinstance(obj, ChannelConfig):
        if obj.sensors.transducer_range_rad < obj.actuator.nozzle_limit_rad:
            raise ParameterError(
                f'{prefix}sensors.transducer_range_rad = {obj.sensors.transducer_range_rad!r}: '
                f'must cover the hard stop, >= {prefix}actuator.nozzle_limit_rad '
                f'= {obj.actuator.nozzle_limit_rad!r}')
        if obj.reference.limit_margin_rad >= obj.actuator.nozzle_limit_rad:
            raise ParameterError(
                f'{prefix}reference.limit_margin_rad = {obj.reference.limit_margin_rad!r}: '
                f'must be < {prefix}actuator.nozzle_limit_rad = {obj.actuator.nozzle_limit_rad!r}')


def to_mapping(obj: Any) -> dict[str, Any]:
    """The nested mapping of a parameter dataclass (inverse of :func:`from_mapping`); a
    ChannelConfig's plug-in law sections appear under their own names, as a file gives them."""
    if isinstance(obj, ChannelConfig):
        out = dataclasses.asdict(dataclasses.replace(obj, laws=LawSections()))
        del out['laws']
        out.update((name, dataclasses.asdict(value)) for name, value in obj.laws.values)
        return out
    return dataclasses.asdict(obj)


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + '...'


@functools.cache
def _loader() -> type:
    """PyYAML's safe loader, reading ``2.0e8`` and ``1e-3`` as numbers, as YAML 1.2 does (YAML
    1.1, which PyYAML follows, makes them strings unless written ``2.0e+8``). Built on first
    use: importing PyYAML costs start-up time."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass
    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        # a mantissa with a digit: 'e3' and '.e3' stay strings, as in YAML 1.2
        re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$'),
        list('-+0123456789.'))
    return Loader


# More values than any parameter file or campaign spec holds; YAML's aliases let a 1 kB file
# stand for 9^24 of them (a "billion laughs"), which every walk and message would expand.
MAX_YAML_VALUES = 100_000


def _values_held(root: Any) -> int | None:
    """The values of a loaded YAML document with every alias expanded (mappings and lists
    count their entries), counted without expanding; None if it contains itself."""
    done: dict[int, int] = {}
    open_ids: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if not isinstance(node, (dict, list)):
            continue
        key = id(node)
        items = list(node.keys()) + list(node.values()) if isinstance(node, dict) else node
        if children_done:
            open_ids.discard(key)
            done[key] = len(items) + sum(done.get(id(c), 0) for c in items
                                         if isinstance(c, (dict, list)))
            continue
        if key in done:
            continue
        if key in open_ids:
            return None
        open_ids.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in items if isinstance(c, (dict, list)))
    return done.get(id(root), 0)


def read_yaml(path: str) -> Any:
    """The content of a YAML file, or ParameterError with a one-line reason."""
    import yaml                   # here, where a file is read: it costs start-up time
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.load(stream, Loader=_loader())     # a SafeLoader
    except OSError as exc:
        raise ParameterError(f'{path}: cannot read: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f'{path}: not UTF-8 text (byte {exc.start})') from None
    except RecursionError:
        raise ParameterError(f'{path}: not valid YAML: nested too deeply') from None
    except Exception as exc:  # noqa: BLE001 - PyYAML raises ValueError, AttributeError ...
        # for a tagged scalar it cannot build; its own messages span lines
        text = ' '.join(str(exc).split()) or type(exc).__name__
        raise ParameterError(f'{path}: not valid YAML: {text}') from None
    held = _values_held(data)
    if held is None:
        raise ParameterError(f'{path}: not a parameter file: a value that contains itself '
                             '(an alias to its own anchor)')
    if held > MAX_YAML_VALUES:
        raise ParameterError(f'{path}: not a parameter file: its aliases stand for {held:.3g} '
                             f'values (more than {MAX_YAML_VALUES:,})')
    return data


def load_yaml(path: str, cls: type = ChannelConfig, base: Any = None) -> Any:
    """Load and validate a YAML parameter file into ``cls``."""
    data = read_yaml(path)
    try:
        return from_mapping(cls, data if data is not None else {}, '', base)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def describe(cls: type, prefix: str = '') -> list[tuple[str, dataclasses.Field]]:
    """Flatten a parameter dataclass into (dotted name, field) pairs, for ROS descriptors."""
    out = []
    for f in dataclasses.fields(cls):
        if f.metadata.get('law_sections'):      # a law's own section: describe(its Params)
            continue
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            out.extend(describe(type(default), prefix + f.name + '.'))
        else:
            out.append((prefix + f.name, f))
    return out


def apply_overrides_file(path: str, channels: dict, sections: tuple | None = None) -> dict:
    """The channel configs with a YAML file ``{common: {...}, pitch: {...}, yaw: {...}}`` of
    overrides applied (``common`` first), optionally only of the ChannelConfig ``sections``
    given; ParameterError names the file and the key."""
    data = read_yaml(path)            # (its errors name the file already)
    try:
        return apply_overrides(data, channels, sections)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def plant_only_fields() -> tuple[str, ...]:
    """The dotted names (``section.name``) of the ChannelConfig parameters only a plant reads."""
    return tuple(name for name, f in describe(ChannelConfig) if f.metadata.get('plant_only'))


def apply_plant_overrides_file(path: str, channels: dict) -> dict:
    """:func:`apply_overrides_file` for ``--plant-params``: only the sections of
    :data:`PLANT_SECTIONS` may be given (the controller keeps its own parameters)."""
    return apply_overrides_file(path, channels, PLANT_SECTIONS)


def apply_overrides(data: Any, channels: dict, sections: tuple | None = None) -> dict:
    """The channel configs with overrides ``{common: {...}, <channel>: {...}}`` applied
    (``common`` first), optionally only of the ChannelConfig ``sections`` given."""
    data = data or {}
    if not isinstance(data, dict):
        raise ParameterError('expected a mapping with keys common, ' + ', '.join(channels))
    unknown = sorted(set(data) - set(channels) - {'common'}, key=str)
    if unknown:
        raise ParameterError(f'{unknown[0]}: unknown section; known: common, '
                             + ', '.join(channels))
    if sections is not None:
        for part in ['common', *channels]:
            tree = data.get(part)
            other = sorted(set(tree) - set(sections), key=str) if isinstance(tree, dict) \
                else []
            if other:
                raise ParameterError(f'{part}.{other[0]}: not a section of the plant; allowed '
                                     + ', '.join(sections))
    out = {}
    for name, cfg in channels.items():
        cfg = from_mapping(ChannelConfig, data.get('common'), 'common.', cfg)
        out[name] = from_mapping(ChannelConfig, data.get(name), f'{name}.', cfg)
    return out


def differences(nominal: dict, actual: dict) -> dict[str, list]:
    """``{'<channel>.<section>.<name>': [nominal, actual]}`` for every parameter in which two
    sets of channel configs differ (what a run's plant has that its controller does not know)."""
    out = {}
    for name in nominal:
        for key, _ in describe(ChannelConfig):
            section, field_name = key.split('.')
            a = getattr(getattr(nominal[name], section), field_name)
            b = getattr(getattr(actual[name], section), field_name)
            if a != b:
                out[f'{name}.{key}'] = [a, b]
    return out
