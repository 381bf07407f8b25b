"""The compiled loop (tvc_campaign.kernel) against the scalar one the nodes run: the same
trajectories on the three scenarios and on dispersed plants, and the scalar loop wherever the
kernel does not follow (an unknown plant parameter, a sensor fault, the literal law)."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tvc_campaign import kernel
from tvc_campaign.spec import draw, load_spec
from tvc_campaign.kernel import simulate_compiled
from tvc_core.params import (apply_overrides, apply_overrides_file, ChannelConfig,
                             PLANT_SECTIONS)
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
SPEC = load_spec(str(ROOT / 'campaigns' / 'robust-dispersion.yaml'))
RAD = 1e-9       # the bound of the issue; the kernel is meant to agree to the bit


def both(name, controller, duration, plants=None, sensors='realistic', seed=0):
    sc = scenario(name, sensors)
    runs = [run(sc.channels, plant_configs=plants and plants(sc.channels),
                controller=controller, duration_s=duration, seed=seed,
                literal_gains=sc.literal_gains) for run in (simulate, simulate_compiled)]
    return runs


def assert_same(scalar, compiled):
    for name, a in scalar.channels.items():
        b = compiled.channels[name]
        assert np.max(np.abs(a.state[:, [0, 2]] - b.state[:, [0, 2]])) <= RAD
        for field in ('t', 'ref', 'state', 'measured', 'command_nm', 'applied_nm',
                      'friction_nm', 'shaft_torque_nm', 'disturbance_nm', 'at_stop', 'adaptive'):
            assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), \
                (name, field)
        for key, values in a.internals.items():
            assert np.array_equal(values, b.internals[key], equal_nan=True), (name, key)
        assert a.stop_hits == b.stop_hits


@pytest.mark.parametrize('controller', ['smc', 'pid', 'smc-sign'])
@pytest.mark.parametrize('name, duration', [('step', 1.0), ('sine', 2.5), ('robust', 6.0)])
def test_compiled_loop_gives_the_scalar_trajectories(name, duration, controller):
    scalar, compiled = both(name, controller, duration)
    assert set(compiled.meta['engine'].values()) == {'compiled'}
    assert_same(scalar, compiled)


def test_compiled_loop_with_ideal_sensors():
    scalar, compiled = both('robust', 'smc', 2.0, sensors='ideal')
    assert set(compiled.meta['engine'].values()) == {'compiled'}
    assert_same(scalar, compiled)


@pytest.mark.parametrize('run', [0, 1, 2])
@pytest.mark.parametrize('controller', ['smc', 'pid'])
def test_compiled_loop_on_dispersed_plants(run, controller):
    """Plants of the shipped campaign: inertia, damping, stiffness, dead-zone, offsets, gain
    error, one more sample of delay (the run's noise seed too)."""
    overrides, seed = draw(SPEC, run)
    scalar, compiled = both('robust', controller, 4.0, seed=seed, plants=lambda channels:
                            apply_overrides(overrides, channels, PLANT_SECTIONS))
    assert set(compiled.meta['engine'].values()) == {'compiled'}
    assert_same(scalar, compiled)


def test_compiled_loop_on_the_hard_stop_and_slow_sensors():
    """A plant whose stop the controller does not know (the 1 deg step rests on 0.9 deg),
    and sensors at half the loop rate."""
    def plants(channels):
        return apply_overrides({'common': {'actuator': {'nozzle_limit_rad': math.radians(0.9)},
                                           'sensors': {'rate_hz': 500.0}}}, channels)
    scalar, compiled = both('step', 'smc', 0.6, plants=plants)
    assert all(r.stop_hits > 0 for r in scalar.channels.values())
    assert set(compiled.meta['engine'].values()) == {'compiled'}
    assert_same(scalar, compiled)


def test_a_parameter_the_kernel_does_not_know_runs_the_scalar_loop(monkeypatch):
    """A plant effect added after the kernel (here: one it is told it lacks) at a value other
    than its default hands the channel to the scalar loop; at its default it does not."""
    known = dict(kernel.KERNEL_FIELDS)
    known['actuator'] = tuple(f for f in known['actuator'] if f != 'nozzle_stiffness_nm_per_rad')
    monkeypatch.setattr(kernel, 'KERNEL_FIELDS', known)
    sc = scenario('robust')
    assert sc.channels['pitch'].actuator.nozzle_stiffness_nm_per_rad == 5.0      # the default
    stiff = {n: dataclasses.replace(c, actuator=dataclasses.replace(
        c.actuator, nozzle_stiffness_nm_per_rad=3.0)) for n, c in sc.channels.items()}
    assert kernel.unsupported(sc.channels['pitch']) == []
    assert kernel.unsupported(stiff['pitch']) == ['actuator.nozzle_stiffness_nm_per_rad']
    run = simulate_compiled(sc.channels, plant_configs=stiff, duration_s=0.3)
    assert run.meta['engine'] == {'pitch': 'scalar', 'yaw': 'scalar'}
    assert_same(simulate(sc.channels, plant_configs=stiff, duration_s=0.3), run)
    assert set(simulate_compiled(sc.channels, duration_s=0.3).meta['engine'].values()) == \
        {'compiled'}


def _another_value(f: dataclasses.Field, value):
    """A value of field ``f`` other than ``value`` (in range or not: unsupported() compares)."""
    choices = f.metadata.get('choices')
    if choices:
        return next(c for c in choices if c != value)
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value + 1 if math.isfinite(value) else 0.0
    return f'{value}-other'


def test_every_section_and_parameter_is_compiled_or_refused():
    """The kernel judges every section of ChannelConfig (KERNEL_FIELDS names each: a section
    added later fails here until it is handled), and every parameter of each is either one it
    compiles (listed) or, at a value other than its default, one unsupported() refuses by name."""
    sections = {f.name: f for f in dataclasses.fields(ChannelConfig)}
    assert sorted(kernel.KERNEL_FIELDS) == sorted(sections)
    base = ChannelConfig()
    for section, known in kernel.KERNEL_FIELDS.items():
        value = getattr(base, section)
        fields = {f.name: f for f in dataclasses.fields(value)}
        assert set(known) <= set(fields), (section, set(known) - set(fields))
        for name, f in fields.items():
            changed = dataclasses.replace(base, **{section: dataclasses.replace(
                value, **{name: _another_value(f, getattr(value, name))})})
            assert kernel.unsupported(changed) == ([] if name in known
                                                   else [f'{section}.{name}']), (section, name)


def test_a_section_the_kernel_does_not_know_is_refused(monkeypatch):
    """A section of ChannelConfig that KERNEL_FIELDS does not name: each of its parameters away
    from its default hands the channel to the scalar loop."""
    known = dict(kernel.KERNEL_FIELDS)
    del known['disturbance']
    monkeypatch.setattr(kernel, 'KERNEL_FIELDS', known)
    sc = scenario('robust')
    assert kernel.unsupported(ChannelConfig()) == []
    assert kernel.unsupported(sc.channels['pitch']) == [
        'disturbance.amplitude_nm', 'disturbance.start_s', 'disturbance.end_s']
    run = simulate_compiled(sc.channels, duration_s=0.3)
    assert run.meta['engine'] == {'pitch': 'scalar', 'yaw': 'scalar'}


def test_the_real_emas_effects_run_the_scalar_loop():
    """The plant of config/plant-realistic.yaml is not the kernel's: its channels run scalar,
    with the results of simulate()."""
    sc = scenario('robust')
    plants = apply_overrides_file(str(ROOT / 'config' / 'plant-realistic.yaml'), sc.channels)
    assert 'effects.coulomb_friction_nm' in kernel.unsupported(plants['pitch'])
    run = simulate_compiled(sc.channels, plant_configs=plants, duration_s=0.3)
    assert run.meta['engine'] == {'pitch': 'scalar', 'yaw': 'scalar'}
    assert_same(simulate(sc.channels, plant_configs=plants, duration_s=0.3), run)


def test_a_sensor_fault_and_the_literal_law_run_the_scalar_loop():
    """A transducer 5 % off on one channel trips the supervisor (the kernel stops, the scalar
    loop takes the channel from the start); the literal law is not compiled at all."""
    sc = scenario('robust')
    plants = apply_overrides({'pitch': {'sensors': {'transducer_scale_error': 0.05}}},
                             sc.channels)
    a = simulate(sc.channels, plant_configs=plants, duration_s=2.0)
    b = simulate_compiled(sc.channels, plant_configs=plants, duration_s=2.0)
    assert b.meta['engine'] == {'pitch': 'scalar', 'yaw': 'compiled'}
    assert np.any(np.isnan(a.channels['pitch'].internals['error_m']))     # the fault happened
    assert_same(a, b)
    lit = simulate_compiled(sc.channels, controller='smc-literal', duration_s=0.01,
                            literal_gains=sc.literal_gains)
    assert lit.meta['engine'] == {'pitch': 'scalar', 'yaw': 'scalar'}
