"""Parameters: Table II defaults, YAML loading and the refusal of bad values."""

import math

from hypothesis import given, settings, strategies as st
import pytest

from tvc_core.model import ActuatorConstants
from tvc_core.params import (ActuatorParams, apply_overrides_file, apply_plant_overrides_file,
                             ChannelConfig, ParameterError, describe,
                             from_mapping, load_yaml, SmcGains)


def test_table_ii_defaults_and_derived_constants():
    p = ActuatorParams()
    d = ActuatorConstants.of(p)
    assert p.motor_inertia_kg_m2 == pytest.approx(1.78e-5)
    assert d.N == pytest.approx(1.0864e-3, rel=1e-4)            # docs/model.md
    assert d.Hm == pytest.approx(3.1831e-4, rel=1e-4)
    assert p.torque_limit_nm == pytest.approx(1.5)               # 20 A x 0.075 N m/A
    assert p.nozzle_limit_rad == pytest.approx(math.radians(10.0))


def write(tmp_path, text):
    f = tmp_path / 'params.yaml'
    f.write_text(text)
    return str(f)


def test_yaml_overrides_nested_values(tmp_path):
    cfg = load_yaml(write(tmp_path, 'actuator:\n  nozzle_stiffness_nm_per_rad: 0.0\n'
                                    'smc:\n  k: 25\n'))
    assert cfg.actuator.nozzle_stiffness_nm_per_rad == 0.0
    assert cfg.smc.k == 25.0 and isinstance(cfg.smc.k, float)
    assert cfg.actuator.motor_inertia_kg_m2 == ActuatorParams().motor_inertia_kg_m2


@pytest.mark.parametrize('text, key, why', [
    ('actuator:\n  motor_inertia_kg_m2:\n', 'actuator.motor_inertia_kg_m2', 'missing value'),
    ('actuator:\n  motor_inertia_kg_m2: .nan\n', 'actuator.motor_inertia_kg_m2', 'not finite'),
    ('actuator:\n  shaft_stiffness_n_per_m: .inf\n', 'actuator.shaft_stiffness_n_per_m',
     'not finite'),
    ('actuator:\n  nozzle_inertia_kg_m2: -9.2\n', 'actuator.nozzle_inertia_kg_m2',
     'out of range'),
    ('smc:\n  eta: fast\n', 'smc.eta', 'expected a number'),
    ('smc:\n  eta: true\n', 'smc.eta', 'expected a number'),
    ('smc:\n  fuzzy_sets: 5.5\n', 'smc.fuzzy_sets', 'expected an integer'),
    ('sensors:\n  model: perfect\n', 'sensors.model', 'not allowed'),
    ('smc:\n  kk: 3\n', 'smc.kk', 'unknown parameter'),
    ('smc: 3\n', 'smc', 'expected a mapping'),
])
def test_bad_values_are_refused_with_key_value_and_range(tmp_path, text, key, why):
    with pytest.raises(ParameterError) as info:
        load_yaml(write(tmp_path, text))
    msg = str(info.value)
    assert '\n' not in msg
    assert key in msg and why in msg
    if why not in ('unknown parameter', 'expected a mapping'):
        assert 'allowed' in msg


def test_range_message_names_the_interval(tmp_path):
    with pytest.raises(ParameterError, match=r'actuator\.motor_inertia_kg_m2 = -1\.0: out of '
                       r'range; allowed \(0, 1\] kg m\^2'):
        load_yaml(write(tmp_path, 'actuator:\n  motor_inertia_kg_m2: -1.0\n'))


def test_cross_parameter_rules(tmp_path):
    with pytest.raises(ParameterError, match='end_s'):
        load_yaml(write(tmp_path, 'disturbance:\n  start_s: 5\n  end_s: 1\n'))
    with pytest.raises(ParameterError, match='transducer_range_rad'):
        load_yaml(write(tmp_path, 'sensors:\n  transducer_range_rad: 0.1\n'))


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ParameterError, match='cannot read'):
        load_yaml(str(tmp_path / 'nope.yaml'))
    with pytest.raises(ParameterError, match='not valid YAML'):
        load_yaml(write(tmp_path, 'smc: [1, 2\n'))


def test_every_parameter_has_unit_description_and_range():
    for name, f in describe(ChannelConfig):
        meta = f.metadata
        assert meta['description'], name
        assert 'unit' in meta, name
        if f.type in ('float', 'int') and not meta.get('choices'):
            assert meta['low'] is not None and meta['high'] is not None, name


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(),
                 st.text(max_size=5), st.booleans(), st.none(), st.lists(st.integers())))
def test_fuzz_smc_gain(value):
    """Any value for a gain is either accepted as a float in range or refused by name."""
    try:
        g = from_mapping(SmcGains, {'eta': value})
    except ParameterError as exc:
        assert str(exc).startswith('eta')
    else:
        assert isinstance(g.eta, float) and 0.0 < g.eta <= 1e5 and math.isfinite(g.eta)


@pytest.mark.parametrize('text, value', [('1e3', 1000.0), ('2.0e2', 200.0), ('+1.5E-3', 1.5e-3),
                                         ('.5e1', 5.0), ('1_0e2', 1000.0), ('3.e1', 30.0)])
def test_yaml_reads_exponent_numbers_as_yaml_1_2_does(tmp_path, text, value):
    """PyYAML (YAML 1.1) makes ``1e3`` a string; the parameter files read it as a number."""
    path = tmp_path / 'p.yaml'
    path.write_text(f'smc:\n  k: {text}\n')
    assert load_yaml(str(path)).smc.k == value


@pytest.mark.parametrize('text', ['e3', '.e3', '-e5', "'1e3'"])
def test_yaml_exponent_without_a_mantissa_is_a_string_named_by_its_key(tmp_path, text):
    """``e3`` is no number in YAML 1.2 either: the file is valid YAML whose smc.k is not a
    number (the loader used to take it for one, fail to build it, and call the file invalid)."""
    path = tmp_path / 'p.yaml'
    path.write_text(f'smc:\n  k: {text}\n')
    with pytest.raises(ParameterError) as exc:
        load_yaml(str(path))
    assert 'smc.k' in str(exc.value) and 'not valid YAML' not in str(exc.value), exc.value


def test_a_value_built_of_aliases_is_refused_in_one_short_line(tmp_path):
    """A 1 kB file whose aliases stand for 9^24 leaves (a "billion laughs") is refused at once,
    in one line, before anything walks or prints the value; so is a value that contains itself;
    aliases in moderation still work."""
    import re
    import subprocess
    import sys
    layers = ['pitch:', '  a0: &a0 [1.0]']      # (pitch is read after common: never reached)
    for i in range(1, 25):
        layers.append(f'  a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']')
    bomb = tmp_path / 'laughs.yaml'
    bomb.write_text('\n'.join(layers) + '\ncommon:\n  smc:\n    k: *a24\n')
    proc = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'sim', '--scenario', 'step',
                           '--params', str(bomb)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr[-500:]
    err = proc.stderr.strip()
    assert re.fullmatch(rf'tvc sim: error: {re.escape(str(bomb))}: not a parameter file: its '
                        r'aliases stand for [0-9.]+e\+23 values \(more than 100,000\)', err), \
        err[:500]
    loop = tmp_path / 'loop.yaml'
    loop.write_text('common:\n  smc:\n    k: &a [*a]\n')
    with pytest.raises(ParameterError, match=r'loop\.yaml: not a parameter file: a value that '
                       r'contains itself'):
        apply_overrides_file(str(loop), {'pitch': ChannelConfig()})
    fine = tmp_path / 'fine.yaml'          # aliases in moderation are still YAML
    fine.write_text('common:\n  smc: &g {k: 12.0, eta: 30.0}\npitch:\n  smc: *g\n')
    assert apply_overrides_file(str(fine), {'pitch': ChannelConfig()})['pitch'].smc.k == 12.0


def test_a_parameter_file_that_cannot_be_read_is_named_once(tmp_path):
    missing = str(tmp_path / 'missing.yaml')
    for apply in (apply_overrides_file, apply_plant_overrides_file):
        with pytest.raises(ParameterError) as info:
            apply(missing, {'pitch': ChannelConfig()})
        assert str(info.value) == f'{missing}: cannot read: No such file or directory'
