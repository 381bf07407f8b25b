"""A user's control law in the loop: found by an entry point or as ``module:Class``, run by
``tvc sim``, a campaign and a lockstep ``tvc hil`` to the same trajectory, refused in one line
when it cannot run, and held at zero torque (a FAULT naming it) when it fails mid-run.

The law comes from a package made for the test in a temporary directory (the module and a
``dist-info`` with its ``entry_points.txt``), put on ``sys.path`` here and on ``PYTHONPATH``
for the processes: nothing is installed into the environment.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tvc_core.controllers import (available_laws, ControlLaw, LawError, make_controller,
                                  resolve)
from tvc_core.params import apply_overrides, apply_overrides_file, ParameterError
from tvc_core.scenarios import scenario
from tvc_core.sim import simulate

ROOT = Path(__file__).resolve().parents[1]

LAW = textwrap.dedent('''
    """A PD law on the nozzle transducer: a user's law for the tests."""
    import math
    from dataclasses import dataclass

    from tvc_core.controllers import ControlLaw, ControlOutput
    from tvc_core.params import parameter


    @dataclass(frozen=True)
    class PdGains:
        kp_nm_per_rad: float = parameter(60.0, 'N m/rad', 'P gain on the nozzle angle', 0.0,
                                         1e4, low_open=True)
        kd_nm_s_per_rad: float = parameter(1.8, 'N m s/rad', 'D gain on its difference', 0.0,
                                           1e3)
        fail_at_s: float = parameter(-1.0, 's', 'fail from this time on (< 0: never)', -1.0,
                                     100.0)
        failure: str = parameter('raise', '', 'how it fails', choices=('raise', 'non-finite'))


    class PdLaw(ControlLaw):
        params_section = 'pdtest'
        Params = PdGains

        def __init__(self, context, params):
            super().__init__(context, params)
            self.reset()

        def reset(self):
            self.previous = None

        def update(self, y, ref):
            g = self.params
            if 0.0 <= g.fail_at_s <= y.stamp_s:
                if g.failure == 'raise':
                    raise RuntimeError('the law broke')
                return ControlOutput(math.nan, (math.nan,) * 11)
            e = ref[0] - y.nozzle_angle_rad
            rate = 0.0 if self.previous is None else \\
                (y.nozzle_angle_rad - self.previous) / self.period_s
            self.previous = y.nozzle_angle_rad
            u = g.kp_nm_per_rad * e + g.kd_nm_s_per_rad * (ref[1] - rate)
            nan = math.nan
            return ControlOutput(u, (e, nan, nan, nan, nan, nan, nan, nan, nan, nan, u))


    class NotALaw:
        def update(self, y, ref):
            return 0.0


    class BadDefaults(PdLaw):
        params_section = 'baddefaults'

        @dataclass(frozen=True)
        class Params:
            gain: float = parameter(-1.0, '1', 'a default outside its own range', 0.0, 1.0)
''')

ENTRY = 'pdtest'
SPELLED = 'tvc_test_law:PdLaw'


@pytest.fixture(scope='module')
def law_site(tmp_path_factory):
    """A directory holding the test package and its dist-info with the entry point."""
    site = tmp_path_factory.mktemp('site')
    (site / 'tvc_test_law').mkdir()
    (site / 'tvc_test_law' / '__init__.py').write_text(LAW)
    info = site / 'tvc_test_law-0.1.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text('Metadata-Version: 2.1\nName: tvc-test-law\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text(f'[tvc.controllers]\n{ENTRY} = {SPELLED}\n')
    sys.path.insert(0, str(site))
    yield site
    sys.path.remove(str(site))


def env_with(site) -> dict:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(site), *filter(None, [env.get('PYTHONPATH')])])
    return env


def tvc(site, *args, timeout=600):
    return subprocess.run([sys.executable, '-m', 'tvc_core.cli', *args], capture_output=True,
                          text=True, timeout=timeout, env=env_with(site))


def params_file(tmp_path, text: str) -> str:
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(text))
    return str(path)


def channels_with(overrides: dict) -> dict:
    return apply_overrides(overrides, scenario('step').channels)


def test_an_entry_point_and_its_module_class_spelling_run_the_same_law(law_site):
    assert resolve(ENTRY) is resolve(SPELLED)
    assert available_laws()[ENTRY].startswith(f'{SPELLED} (entry point of tvc-test-law 0.1')
    overrides = {'common': {'pdtest': {'kp_nm_per_rad': 50.0}}}
    channels = channels_with(overrides)
    assert channels['pitch'].laws.get('pdtest').kp_nm_per_rad == 50.0
    a = simulate(channels, controller=ENTRY, duration_s=0.3)
    b = simulate(channels, controller=SPELLED, duration_s=0.3)
    for ch in ('pitch', 'yaw'):
        assert np.array_equal(a.channels[ch].state, b.channels[ch].state)
        assert np.array_equal(a.channels[ch].command_nm, b.channels[ch].command_nm)
    # the law's own section changes the run: it reads its parameters from the file
    c = simulate(channels_with({}), controller=ENTRY, duration_s=0.3)
    assert not np.array_equal(a.channels['pitch'].command_nm, c.channels['pitch'].command_nm)
    assert a.meta['faults'] == {}


def test_tvc_sim_and_tvc_controllers_find_the_law(law_site, tmp_path):
    listed = tvc(law_site, 'controllers', '--json')
    assert listed.returncode == 0, listed.stderr
    laws = json.loads(listed.stdout)['controllers']
    assert laws[ENTRY]['params_section'] == 'pdtest' and laws['smc-literal']['hil'] is False
    assert 'cascade' in laws or 'cascade' not in available_laws()
    path = params_file(tmp_path, 'common:\n  pdtest: {kp_nm_per_rad: 50.0}\n')
    runs = [tvc(law_site, 'sim', '--scenario', 'step', '--duration', '0.3', '--controller',
                name, '--params', path, '--json') for name in (ENTRY, SPELLED)]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr
    first, second = (json.loads(p.stdout) for p in runs)
    assert first['channels'] == second['channels'] and first['controller'] == ENTRY
    sim = simulate(apply_overrides_file(path, scenario('step').channels), controller=ENTRY,
                   duration_s=0.3)
    error = np.max(np.abs(np.degrees(sim.channels['pitch'].error_rad)))
    assert first['channels']['pitch']['max_abs_error_deg'] == pytest.approx(error, rel=1e-5)


def test_a_campaign_runs_the_law_on_the_scalar_engine_and_says_so(law_site, tmp_path):
    spec = tmp_path / 'spec.yaml'
    spec.write_text(textwrap.dedent(f'''\
        scenario: step
        controllers: [{ENTRY}, '{SPELLED}', pid]
        runs: 2
        seed: 4
        duration_s: 0.3
        params:
          common:
            pdtest: {{kp_nm_per_rad: 50.0}}
        plant:
          common:
            actuator:
              nozzle_inertia_kg_m2: {{scale: [0.8, 1.2]}}
        '''))
    proc = tvc(law_site, 'campaign', str(spec), '--out', str(tmp_path / 'c'), '--jobs', '1')
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f'{ENTRY}: ' in proc.stdout
    assert 'ran on the scalar engine (2 runs): the compiled kernel knows only smc, smc-sign, ' \
        'pid' in proc.stdout
    summary = json.loads((tmp_path / 'c' / 'summary.json').read_text())['controllers']
    assert summary[ENTRY]['engines'] == {'scalar': 2} and summary['pid']['engines'] == \
        {'compiled': 2}
    assert summary[ENTRY]['metrics'] == summary[SPELLED]['metrics']
    # run 0 of the campaign is tvc sim on that run's plant
    from tvc_campaign.spec import draw, load_spec, nominal_channels
    from tvc_core.params import PLANT_SECTIONS
    loaded = load_spec(str(spec))
    overrides, noise_seed = draw(loaded, 0)
    nominal = nominal_channels(loaded)
    sim = simulate(nominal, plant_configs=apply_overrides(overrides, nominal, PLANT_SECTIONS),
                   controller=ENTRY, duration_s=0.3, seed=noise_seed)
    import pyarrow.parquet as pq
    rows = pq.read_table(tmp_path / 'c' / 'runs.parquet').to_pylist()
    row = next(r for r in rows if r['run'] == 0 and r['controller'] == ENTRY)
    error = np.max(np.abs(np.degrees(sim.channels['yaw'].error_rad)))
    assert row['yaw.max_abs_error_deg'] == pytest.approx(error, rel=1e-5)


@pytest.mark.parametrize('name, expected', [
    ('no_such_module:Law', "controller 'no_such_module:Law': module 'no_such_module' does not "
     "import: No module named 'no_such_module'"),
    ('tvc_test_law:Missing', "controller 'tvc_test_law:Missing': module 'tvc_test_law' has no "
     "'Missing'"),
    ('tvc_test_law:NotALaw', "controller 'tvc_test_law:NotALaw': class tvc_test_law.NotALaw "
     'does not keep the control-law interface: not a subclass of '
     'tvc_core.controllers.ControlLaw'),
    ('tvc_test_law:BadDefaults', "does not keep the control-law interface: its default "
     'baddefaults.gain = -1.0: out of range; allowed [0, 1]'),
    ('lqr', "controller 'lqr': not one of smc, smc-sign, pid, smc-literal"),
])
def test_a_name_that_gives_no_law_is_refused_in_one_line(law_site, name, expected):
    with pytest.raises(LawError) as exc:
        make_controller(name, scenario('step').channels['pitch'], 1e-3)
    assert expected in str(exc.value) and '\n' not in str(exc.value)
    proc = tvc(law_site, 'sim', '--controller', name, '--duration', '0.01')
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert expected in proc.stderr and proc.stdout == ''


def test_the_laws_parameters_are_refused_as_every_sections(law_site, tmp_path):
    for text, expected in [
            ('common:\n  pdtest: {kp_nm_per_rad: -1.0}\n',
             'common.pdtest.kp_nm_per_rad = -1.0: out of range; allowed (0, 10000] N m/rad'),
            ('pitch:\n  pdtest: {kp: 1.0}\n', 'pitch.pdtest.kp: unknown parameter; known: '),
            ('common:\n  pdtset: {kp_nm_per_rad: 1.0}\n', 'common.pdtset: unknown parameter; '
             'known: actuator, ')]:
        path = params_file(tmp_path, text)
        with pytest.raises(ParameterError, match='^' + path):
            apply_overrides_file(path, scenario('step').channels)
        proc = tvc(law_site, 'sim', '--controller', ENTRY, '--params', path)
        assert proc.returncode == 2 and expected in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and 'pdtest' in proc.stderr


def test_a_campaign_and_hil_refuse_a_bad_name_before_running(law_site, tmp_path):
    spec = tmp_path / 'spec.yaml'
    spec.write_text('scenario: step\ncontrollers: [smc, tvc_test_law:NotALaw]\nruns: 1\n')
    proc = tvc(law_site, 'campaign', str(spec), '--out', str(tmp_path / 'c'))
    assert proc.returncode == 2 and 'does not keep the control-law interface' in proc.stderr
    assert not (tmp_path / 'c').exists()
    proc = tvc(law_site, 'hil', '--controller', 'smc-literal', '--clock', 'lockstep')
    assert proc.returncode == 2 and "'smc-literal': runs offline only" in proc.stderr


@pytest.mark.parametrize('failure, what', [
    ('raise', "raised RuntimeError: the law broke"),
    ('non-finite', 'computed a non-finite torque (nan)')])
def test_a_law_that_fails_mid_run_faults_its_channel_at_zero_torque(law_site, tmp_path,
                                                                    failure, what):
    channels = channels_with({'common': {'pdtest': {'fail_at_s': 0.1, 'failure': failure}}})
    run = simulate(channels, controller=ENTRY, duration_s=0.3)
    for ch in ('pitch', 'yaw'):
        r = run.channels[ch]
        k = int(np.searchsorted(r.t, 0.1))
        assert np.all(r.command_nm[k:] == 0.0) and np.any(r.command_nm[:k] != 0.0)
        reason = run.meta['faults'][ch]
        assert reason.startswith(f"controller 'pdtest' {what} at the sample stamped 0.100000 s "
                                 '(motor ')
    path = params_file(tmp_path, f'common:\n  pdtest: {{fail_at_s: 0.1, failure: {failure}}}\n')
    proc = tvc(law_site, 'sim', '--scenario', 'step', '--duration', '0.3', '--controller',
               ENTRY, '--params', path)
    assert proc.returncode == 0, proc.stderr
    assert f"fault pitch: controller 'pdtest' {what} at the sample stamped 0.100000 s" in \
        proc.stdout


def test_the_guard_clamps_a_law_past_the_torque_limit(law_site):
    channels = channels_with({'common': {'pdtest': {'kp_nm_per_rad': 5000.0}}})
    run = simulate(channels, controller=ENTRY, duration_s=0.05)
    u = run.channels['pitch'].command_nm
    assert np.max(np.abs(u)) == 1.5 and run.channels['pitch'].internals[
        'torque_unsaturated_nm'].max() > 1.5


def test_the_builtin_laws_keep_the_interface():
    for name in ('smc', 'smc-sign', 'pid', 'smc-literal'):
        assert issubclass(resolve(name), ControlLaw)
    law = make_controller('smc-sign', scenario('step').channels['pitch'], 1e-3)
    assert law.sign_switching


def test_cascade_is_installed_and_meets_the_step_spec_with_its_tuning():
    if 'cascade' not in available_laws():
        pytest.skip('tvc_core installed before its tvc.controllers entry point: re-run '
                    'scripts/setup')
    from tvc_core.cascade import CascadeController
    assert resolve('cascade') is CascadeController
    channels = apply_overrides_file(str(ROOT / 'config' / 'cascade.yaml'),
                                    scenario('step').channels)
    from tvc_core.report import report_object
    run = simulate(channels, controller='cascade', duration_s=1.0)
    report = report_object({}, run.channels, 'step')
    assert report['spec_met'], report['spec']


def test_lockstep_hil_runs_the_law_to_the_trajectory_of_tvc_sim(law_site, tmp_path):
    """The controller node builds the law from its name (the node parameter), with its section
    from --params as read-only node parameters: the same trajectory as tvc sim; the law fails
    at 0.4 s (NaN torque): zero torque from then on, and the report names it."""
    path = params_file(tmp_path, 'common:\n  pdtest: {kp_nm_per_rad: 50.0, fail_at_s: 0.4, '
                       'failure: non-finite}\n')
    out = tmp_path / 'run'
    proc = tvc(law_site, 'hil', '--scenario', 'step', '--clock', 'lockstep', '--duration', '0.5',
               '--controller', ENTRY, '--params', path, '--out', str(out), '--json')
    assert proc.returncode == 0, proc.stderr[-3000:]
    controller = (out / 'params' / 'tvc_controller.yaml').read_text()
    assert 'controller: pdtest' in controller and 'kp_nm_per_rad: 50.0' in controller
    from tvc_core.recorded_run import read_run
    run = read_run(str(out))
    sim = simulate(apply_overrides_file(path, scenario('step').channels), controller=ENTRY,
                   duration_s=0.5, seed=0)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    for ch in ('pitch', 'yaw'):
        a, b = run.channels[ch], sim.channels[ch]
        assert len(a.t) == len(b.t) == 501
        k = int(np.searchsorted(b.t, 0.4))
        assert np.max(np.abs(a.state[:, 2] - b.state[:, 2])) < 1e-9
        assert np.max(np.abs(a.command_nm[:k] - b.command_nm[:k])) < 1e-9
        assert np.all(b.command_nm[k:] == 0.0) and np.all(np.nan_to_num(a.command_nm[k:]) == 0.0)
        assert report['controller_faults'][ch].startswith(
            "controller 'pdtest' computed a non-finite torque (nan) at the sample stamped ")


def _cascade(**gains):
    if 'cascade' not in available_laws():
        pytest.skip('tvc_core installed before its tvc.controllers entry point: re-run '
                    'scripts/setup')
    cfg = apply_overrides({'common': {'cascade': gains}}, scenario('step').channels)['pitch']
    return make_controller('cascade', cfg, 1e-3)


def test_cascade_back_calculation_keeps_its_integral_from_winding_up():
    """A motor held still by a stuck load, 1 deg short of the reference: the torque saturates;
    back-calculation holds the integral where its growth balances the saturated part of the
    command, a clamp alone lets it run to its limit."""
    from tvc_core.sensors import SensorSample
    nan = float('nan')
    ends = {}
    for rate in (200.0, 0.0):
        law = _cascade(antiwindup_rad_s=rate, integral_limit_nm=10.0)
        for k in range(3000):
            out = law.update(SensorSample(k * 1e-3, 0.0, 0.0, nan, nan), (0.01745, 0.0, 0.0))
        assert out.torque_nm == 1.5 and out.internals[-1] > 1.5
        ends[rate] = law.integral
    assert ends[0.0] == 10.0 and abs(ends[200.0]) < 5.0


def test_cascade_feeds_friction_forward_with_the_sign_of_the_commanded_rate():
    from tvc_core.controllers import INTERNAL_NAMES
    from tvc_core.sensors import SensorSample
    nan = float('nan')
    at = INTERNAL_NAMES.index('friction_estimate_nm')
    for sign in (1.0, -1.0):
        law = _cascade(coulomb_feedforward_nm=0.05, breakaway_boost_nm=0.03)
        out = law.update(SensorSample(0.0, 0.0, 0.0, nan, nan), (0.0, sign * 0.5, 0.0))
        # the motor is still: Coulomb plus the whole breakaway boost, with the rate's sign
        assert out.internals[at] == pytest.approx(sign * 0.08, rel=1e-3)
    law = _cascade()
    out = law.update(SensorSample(0.0, 0.0, 0.0, nan, nan), (0.0, 0.5, 0.0))
    assert out.internals[at] == 0.0
