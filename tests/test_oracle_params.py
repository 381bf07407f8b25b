"""Every parameter's allowed range, typed in here as numbers (not read from the metadata the
code validates with), and held at its edges: the edge itself, and just beyond it.

A range that moves -- a limit widened, a bound opened -- fails here until this table is changed
with it, on purpose. The fuzz tests (test_fuzz.py) draw from the metadata; this is what that
metadata must say.
"""

import math

import pytest

from tvc_core.params import (ChannelConfig, check_value, describe, DriveParams, from_mapping,
                             InputParams, ParameterError, PLANT_SECTIONS)

# key: (low, high, low end open, unit) or the tuple of allowed choices
RANGES = {
    'actuator.motor_inertia_kg_m2': (0.0, 1.0, True, 'kg m^2'),
    'actuator.motor_damping_nm_s_per_rad': (0.0, 10.0, False, 'N m s/rad'),
    'actuator.gear_ratio': (0.0, 1000.0, True, '1'),
    'actuator.transmission_efficiency': (0.0, 1.0, True, '1'),
    'actuator.screw_lead_m': (0.0, 0.1, True, 'm'),
    'actuator.moment_arm_m': (0.0, 10.0, True, 'm'),
    'actuator.shaft_stiffness_n_per_m': (0.0, 1e12, True, 'N/m'),
    'actuator.nozzle_inertia_kg_m2': (0.0, 10000.0, True, 'kg m^2'),
    'actuator.nozzle_damping_nm_s_per_rad': (0.0, 1e5, False, 'N m s/rad'),
    'actuator.nozzle_stiffness_nm_per_rad': (0.0, 1e6, False, 'N m/rad'),
    'actuator.deadzone_upper_nm': (0.0, 10000.0, False, 'N m'),
    'actuator.deadzone_lower_nm': (-10000.0, 0.0, False, 'N m'),
    'actuator.torque_constant_nm_per_a': (0.0, 10.0, True, 'N m/A'),
    'actuator.max_current_a': (0.0, 1000.0, True, 'A'),
    'actuator.nozzle_limit_rad': (0.0, math.radians(30.0), True, 'rad'),
    'disturbance.amplitude_nm': (-10000.0, 10000.0, False, 'N m'),
    'disturbance.frequency_hz': (0.0, 1000.0, False, 'Hz'),
    'disturbance.phase_rad': (-2 * math.pi, 2 * math.pi, False, 'rad'),
    'disturbance.start_s': (0.0, 1e6, False, 's'),
    'disturbance.end_s': (0.0, 1e6, False, 's'),
    'sensors.model': ('realistic', 'ideal'),
    'sensors.encoder_lines': (1, 1048576, False, 'lines/rev'),
    'sensors.encoder_decoding': (1, 2, 4),
    'sensors.transducer_bits': (4, 32, False, 'bit'),
    'sensors.transducer_range_rad': (0.0, 1.0, True, 'rad'),
    'sensors.transducer_noise_rad': (0.0, 0.1, False, 'rad'),
    'sensors.rate_hz': (1.0, 1e5, False, 'Hz'),
    'sensors.transducer_offset_rad': (-0.1, 0.1, False, 'rad'),
    'sensors.transducer_scale_error': (-0.5, 0.5, False, '1'),
    'sensors.encoder_offset_rad': (-0.2, 0.2, False, 'rad'),
    'sensors.extra_delay_samples': (0, 100, False, 'samples'),
    'smc.k': (0.0, 10000.0, True, '1/s'),
    'smc.k_prime': (0.0, 1.0, False, '1'),
    'smc.eta': (0.0, 1e5, True, '1/s'),
    'smc.lambda1': (0.0, 1e12, False, 'see README'),
    'smc.lambda3': (0.0, 1e12, False, 'see README'),
    'smc.adaptation_band_m_per_s': (0.0, 10.0, True, 'm/s'),
    'smc.adaptation_deadzone_m_per_s': (0.0, 10.0, False, 'm/s'),
    'smc.adaptation_leak_per_s': (0.0, 1e4, False, '1/s'),
    'smc.fuzzy_sets': (2, 15, False, '1'),
    'smc.fuzzy_angle_range_rad': (0.0, 1.0, True, 'rad'),
    'smc.fuzzy_rate_range_rad_s': (0.0, 10.0, True, 'rad/s'),
    'smc.friction_bound_nm': (0.0, 1e5, True, 'N m'),
    'smc.gamma1_bound_nm': (0.0, 1e5, True, 'N m'),
    'smc.observer_bandwidth_rad_s': (1.0, 1e5, False, 'rad/s'),
    'smc.deflection_filter_hz': (0.0, 1000.0, True, 'Hz'),
    'smc.switching': ('continuous', 'sign'),
    'smc.switching_gain_nm': (0.0, 1e5, False, 'N m'),
    'pid.kp_nm_per_rad': (0.0, 1e7, False, 'N m/rad'),
    'pid.ki_nm_per_rad_s': (0.0, 1e9, False, 'N m/(rad s)'),
    'pid.kd_nm_s_per_rad': (0.0, 1e5, False, 'N m s/rad'),
    'pid.setpoint_weight': (0.0, 1.0, False, '1'),
    'pid.integral_limit_nm': (0.0, 1000.0, False, 'N m'),
    'pid.integral_band_rad': (0.0, 1.0, False, 'rad'),
    'reference.profile': ('step', 'sine', 'chirp', 'hold'),
    'reference.amplitude_rad': (-1.0, 1.0, False, 'rad'),
    'reference.offset_rad': (-1.0, 1.0, False, 'rad'),
    'reference.start_s': (0.0, 1e6, False, 's'),
    'reference.period_s': (0.0, 1e6, True, 's'),
    'reference.chirp_f0_hz': (0.0, 1000.0, False, 'Hz'),
    'reference.chirp_f1_hz': (0.0, 1000.0, False, 'Hz'),
    'reference.chirp_duration_s': (0.0, 1e6, True, 's'),
    'reference.rate_limit_rad_s': (0.0, 100.0, False, 'rad/s'),
    'reference.accel_limit_rad_s2': (0.0, 1e5, False, 'rad/s^2'),
    'reference.limit_margin_rad': (0.0, 0.5, False, 'rad'),
    'supervisor.sensor_timeout_periods': (1, 10000, False, 'periods'),
    'supervisor.reference_timeout_s': (0.0, 60.0, True, 's'),
    'supervisor.max_reference_rate_rad_s': (0.0, 100.0, True, 'rad/s'),
    'supervisor.max_reference_accel_rad_s2': (0.0, 1e5, True, 'rad/s^2'),
    'supervisor.max_motor_rate_rad_s': (0.0, 1e5, True, 'rad/s'),
    'supervisor.max_disagreement_rad': (0.0, 1.0, True, 'rad'),
    'supervisor.frozen_samples': (2, 100000, False, 'samples'),
    'effects.torque_constant_scale': (0.5, 1.5, False, '1'),
    'effects.current_loop_bandwidth_hz': (0.0, 1e5, False, 'Hz'),
    'effects.voltage_limit_v': (0.0, 1e4, False, 'V'),
    'effects.winding_resistance_ohm': (0.0, 100.0, True, 'Ohm'),
    'effects.winding_inductance_h': (0.0, 1.0, True, 'H'),
    'effects.coulomb_friction_nm': (0.0, 10.0, False, 'N m'),
    'effects.static_friction_ratio': (1.0, 10.0, False, '1'),
    'effects.stribeck_rate_rad_s': (0.0, 1e4, True, 'rad/s'),
    'effects.backlash_rad': (0.0, 0.5, False, 'rad'),
    'effects.gear_stiffness_nm_per_rad': (0.0, 1e9, False, 'N m/rad'),
    'effects.flexseal_hysteresis_nm': (0.0, 1e4, False, 'N m'),
    'effects.flexseal_hysteresis_stiffness_nm_per_rad': (0.0, 1e8, True, 'N m/rad'),
    'input.max_message_bytes': (256, 16777216, False, 'B'),
    'input.max_stamp_lead_s': (0.0, 3600.0, False, 's'),
    'input.max_sample_age_s': (0.0, 3600.0, True, 's'),
    'input.source_release_s': (0.001, 3600.0, False, 's'),
    'input.max_messages_per_tick': (1, 100000, False, 'messages'),
    'drive.command_timeout_s': (0.001, 10.0, False, 's'),
    'drive.max_command_age_periods': (1, 100000, False, 'periods'),
    'drive.stall_periods': (2, 100000, False, 'periods'),
}
FIELDS = dict(describe(ChannelConfig) + describe(InputParams, 'input.')
              + describe(DriveParams, 'drive.'))


def test_the_table_names_every_parameter():
    assert sorted(RANGES) == sorted(FIELDS)


def test_only_the_plant_takes_the_effects_and_the_rigs_own_sensor_errors():
    assert PLANT_SECTIONS == ('actuator', 'disturbance', 'sensors', 'effects')
    assert sorted(k for k, f in FIELDS.items() if f.metadata['plant_only']) == [
        'sensors.encoder_offset_rad', 'sensors.extra_delay_samples',
        'sensors.transducer_offset_rad', 'sensors.transducer_scale_error']


def beyond(value, direction):
    """A value just past ``value`` in ``direction`` (+1 / -1)."""
    return value + direction * max(1e-9, abs(value) * 1e-9)


@pytest.mark.parametrize('key', sorted(RANGES))
def test_each_range_holds_at_its_edges(key):
    f, spec = FIELDS[key], RANGES[key]
    if isinstance(spec[0], str) or len(spec) != 4:         # a choice of values
        for choice in spec:
            assert check_value(key, choice, f) == choice
        with pytest.raises(ParameterError, match=f'^{key} = .*: not allowed; allowed one of '):
            check_value(key, 'nonsense' if isinstance(spec[0], str) else 3, f)
        return
    low, high, low_open, unit = spec
    assert f.metadata['unit'] == unit
    integer = isinstance(low, int) and isinstance(high, int)
    step = (lambda v, d: v + d) if integer else beyond
    assert check_value(key, high, f) == high
    with pytest.raises(ParameterError, match=f'^{key} = .*: out of range; allowed '):
        check_value(key, step(high, +1), f)
    if low_open:
        with pytest.raises(ParameterError, match=r'out of range; allowed \('):
            check_value(key, low, f)
        assert check_value(key, step(low, +1), f) == step(low, +1)
    else:
        assert check_value(key, low, f) == low
        with pytest.raises(ParameterError, match=r'out of range; allowed \['):
            check_value(key, step(low, -1), f)


def test_the_refusal_reads_as_the_readme_shows_it():
    with pytest.raises(ParameterError) as e:
        from_mapping(ChannelConfig, {'smc': {'eta': -5}}, prefix='pitch.')
    assert str(e.value) == 'pitch.smc.eta = -5.0: out of range; allowed (0, 100000] 1/s'


def test_the_safety_limits_are_the_documented_defaults():
    cfg = ChannelConfig()
    assert cfg.actuator.torque_limit_nm == pytest.approx(1.5)
    assert cfg.actuator.nozzle_limit_rad == pytest.approx(math.radians(10.0))
    assert cfg.reference.limit_margin_rad == pytest.approx(math.radians(0.5))
    assert (DriveParams().command_timeout_s, DriveParams().max_command_age_periods) == (0.05, 10)
