"""Dispersion campaigns: the spec and its refusals, draws that depend on the seed and the run
alone, the same table in one process, in local processes and on a Dask cluster, rows that the
tvc sim command they carry reproduces exactly, and a campaign that resumes where it stopped."""

import dataclasses
import json
import math
import os
import shlex

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from tvc_campaign import campaign
from tvc_campaign.campaign import run_campaign
from tvc_campaign.spec import draw, load_spec, parse_spec
from tvc_core.cli import main
from tvc_core.params import ParameterError

SMALL = {
    'scenario': 'robust', 'controllers': ['smc', 'pid'], 'runs': 4, 'seed': 7,
    'duration_s': 1.5,
    'plant': {
        'common': {'actuator': {'nozzle_inertia_kg_m2': {'scale': [0.7, 1.3]},
                                'nozzle_damping_nm_s_per_rad': {'scale': [0.5, 1.5]}},
                   'sensors': {'extra_delay_samples': {'choice': [0, 1]}}},
        'pitch': {'actuator': {'deadzone_upper_nm': {'uniform': [10.0, 30.0]}},
                  'sensors': {'transducer_offset_rad': {'normal': [0.0, 2.6e-4],
                                                        'truncate': [-7.9e-4, 7.9e-4]}}},
        'yaw': {'actuator': {'shaft_stiffness_n_per_m': {'normal': [2.0e8, 2.0e7]}}}}}


@pytest.fixture(scope='module', autouse=True)
def no_dask_thread_left():
    """Dask's client keeps an offload thread for the life of the process; the tests after
    these fork (simulate(jobs=2) runs in one process when another thread is alive)."""
    yield
    import sys
    utils = sys.modules.get('distributed.utils')
    if utils is not None:
        utils._offload_executor.shutdown(wait=True)


def spec_of(**changes):
    return parse_spec({**SMALL, **changes}, source='small.yaml')


@pytest.mark.parametrize('change, message', [
    ({'scenarios': 'robust'}, r'^scenarios: unknown key; known: scenario'),
    ({'scenario': 'hover'}, r"^scenario = 'hover': not one of step, sine, robust"),
    ({'controllers': ['smc', 'lqr']}, r'^controllers = .*expected a list of distinct'),
    ({'runs': 0}, r'^runs = 0: expected an integer'),
    ({'plant': {'roll': {}}}, r'^plant.roll: unknown section; known: common, pitch, yaw'),
    ({'plant': {'common': {'smc': {'k': {'value': 3.0}}}}},
     r'^plant.common.smc: not a section of the plant; allowed actuator, disturbance, sensors'),
    ({'plant': {'common': {'actuator': {'nozzle_mass': {'value': 3.0}}}}},
     r'^plant.common.actuator.nozzle_mass: unknown parameter; known: '),
    ({'plant': {'common': {'actuator': {'nozzle_inertia_kg_m2': {'uniforn': [1, 2]}}}}},
     r'^plant.common.actuator.nozzle_inertia_kg_m2: uniforn: expected exactly one '
     r'distribution'),
    ({'plant': {'common': {'actuator': {'nozzle_inertia_kg_m2': {'uniform': [-1.0, 2.0]}}}}},
     r'^plant.common.actuator.nozzle_inertia_kg_m2: uniform \[-1.0, 2.0\] reaches '
     r'common.actuator.nozzle_inertia_kg_m2 = -1.0: out of range'),
    ({'plant': {'pitch': {'actuator': {'shaft_stiffness_n_per_m': {'normal': [2e8, 1e8]}}}}},
     r'^plant.pitch.actuator.shaft_stiffness_n_per_m: normal .* can draw values out of range '
     r'.*add truncate'),
    ({'plant': {'common': {'sensors': {'extra_delay_samples': {'uniform': [0, 2]}}}}},
     r'^plant.common.sensors.extra_delay_samples: uniform does not suit a parameter of type '
     r'int; use integers, choice, value'),
    ({'plant': {'common': {'sensors': {'extra_delay_samples': {'choice': [0, 1],
                                                               'weights': [1]}}}}},
     r'^plant.common.sensors.extra_delay_samples.weights = \[1\]: expected 2 weights'),
    ({'plant': {'common': {'actuator': {'deadzone_lower_nm': {'value': 5.0}}}}},
     r'^plant.common.actuator.deadzone_lower_nm: value 5.0 reaches .*out of range'),
    ({'params': {'common': {'smc': {'eta': -1.0}}}}, r'^params.common.smc.eta = -1.0: out of'),
])
def test_a_bad_spec_is_refused_with_one_line_naming_the_key(change, message):
    with pytest.raises(ParameterError, match=message) as info:
        spec_of(**change)
    assert '\n' not in str(info.value)


def test_the_cli_refuses_a_bad_spec_file_naming_it(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('scenario: robust\nplant:\n  common:\n    actuator:\n'
                   '      nozzle_inertia_kg_m2: {scale: [1.3, 0.7]}\n')
    assert main(['campaign', str(bad), '--out', str(tmp_path / 'c')]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f'tvc campaign: error: {bad}: plant.common.actuator.nozzle_inertia_kg_m2 = '
                   '[1.3, 0.7]: expected 0 <= lo <= hi')


def test_draws_depend_on_the_seed_the_run_and_the_parameter_alone():
    spec = spec_of()
    first = [draw(spec, r) for r in range(50)]
    assert first == [draw(spec, r) for r in range(50)]            # reproducible
    assert draw(spec, 3) == draw(dataclasses.replace(spec, runs=10_000), 3)
    assert len({json.dumps(d) for d in first}) == 50              # runs differ
    assert draw(spec_of(seed=8), 3) != draw(spec, 3)
    # one more dispersed parameter leaves the others' draws as they were
    more = {**SMALL['plant'], 'yaw': {**SMALL['plant']['yaw'],
                                      'sensors': {'encoder_offset_rad': {'value': 1e-3}}}}
    wider = spec_of(plant=more)
    for r in range(5):
        a, b = draw(spec, r), draw(wider, r)
        assert b[0]['yaw']['sensors'] == {'encoder_offset_rad': 1e-3}
        del b[0]['yaw']['sensors']
        assert a == b
    # each distribution stays in its support; the truncated normal has its spread
    offsets = np.array([d[0]['pitch']['sensors']['transducer_offset_rad'] for d in first])
    scales = np.array([d[0]['common']['actuator']['nozzle_inertia_kg_m2'] for d in first]) / 9.2
    assert np.all(np.abs(offsets) <= 7.9e-4) and 1.5e-4 < np.std(offsets) < 3.2e-4
    assert np.all((scales >= 0.7) & (scales <= 1.3))
    assert {d[0]['common']['sensors']['extra_delay_samples'] for d in first} == {0, 1}


@pytest.fixture(scope='module')
def reference_campaign(tmp_path_factory):
    """The small campaign in this process: the table every other engine must give."""
    out = tmp_path_factory.mktemp('campaign') / 'one'
    summary = run_campaign(spec_of(), str(out), jobs=1, progress=False)
    return out, summary, pq.read_table(out / 'runs.parquet')


def test_a_campaign_writes_its_table_summary_and_figures(reference_campaign):
    out, summary, table = reference_campaign
    assert table.num_rows == 8                               # 4 runs x 2 controllers
    assert table.column('controller').to_pylist() == ['smc', 'pid'] * 4
    assert set(table.column('engine').to_pylist()) == {'compiled'}
    for column in ('common.actuator.nozzle_inertia_kg_m2', 'pitch.max_abs_error_deg',
                   'max_abs_error_deg', 'spec.max_abs_error_deg < 0.1', 'pass', 'command'):
        assert column in table.column_names
    for name in ('smc', 'pid'):
        s = summary['controllers'][name]
        assert s['runs'] == 4 and 0.0 <= s['pass_rate'] <= 1.0
        assert s['metrics']['max_abs_error_deg']['max'] == max(
            r['max_abs_error_deg'] for r in table.to_pylist() if r['controller'] == name)
        assert len(s['worst']) == 4 and s['worst'][0]['command'].startswith('tvc sim ')
    assert json.loads((out / 'summary.json').read_text())['controllers'].keys() == \
        {'smc', 'pid'}
    for name in ('envelope.png', 'histograms.png', 'sensitivity_max_abs_error_deg.png',
                 'sensitivity_rms_error_after_2s_deg.png', 'sensitivity_peak_torque_nm.png',
                 'pass_rate.png'):
        assert (out / 'figures' / name).stat().st_size > 10_000
    env = np.load(out / 'error_envelope.npz')
    assert env['smc'].shape == (4, 2, 151)                   # runs, channels, 10 ms windows


def test_every_row_is_reproduced_exactly_by_its_tvc_sim_command(reference_campaign, capsys):
    _, _, table = reference_campaign
    for row in table.to_pylist()[:4]:                        # runs 0 and 1, both controllers
        argv = shlex.split(row['command'])
        assert argv[:2] == ['tvc', 'sim'] and '--plant-params' in argv
        capsys.readouterr()
        assert main(argv[1:]) == 0
        printed = json.loads(capsys.readouterr().out)
        for channel, metrics in printed['channels'].items():
            for key, value in metrics.items():
                if f'{channel}.{key}' in row:
                    assert row[f'{channel}.{key}'] == value, (row['command'], key)
        assert printed['spec_met'] == row['pass']


def test_local_processes_and_the_scalar_engine_give_the_same_table(
        reference_campaign, tmp_path, monkeypatch):
    _, _, table = reference_campaign
    monkeypatch.setattr(campaign, 'BATCH_RUNS', 1)           # four tasks over two processes
    run_campaign(spec_of(), str(tmp_path / 'two'), jobs=2, progress=False, figures=False)
    two = pq.read_table(tmp_path / 'two' / 'runs.parquet')
    assert two.drop_columns(['command']).equals(table.drop_columns(['command']))
    run_campaign(spec_of(runs=2), str(tmp_path / 'scalar'), engine='scalar', progress=False,
                 figures=False)
    scalar = pq.read_table(tmp_path / 'scalar' / 'runs.parquet')
    assert set(scalar.column('engine').to_pylist()) == {'scalar'}
    assert scalar.drop_columns(['command', 'engine']).equals(
        table.slice(0, 4).drop_columns(['command', 'engine']))


def test_a_dask_cluster_gives_the_same_table(reference_campaign, tmp_path, capsys):
    """A real LocalCluster (scheduler and two worker processes on 127.0.0.1), reached as
    --scheduler tcp://...; every socket it listens on is on the loopback."""
    psutil = pytest.importorskip('psutil')
    from distributed import LocalCluster
    _, _, table = reference_campaign
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address='127.0.0.1:0', silence_logs=40) as cluster:
        me = psutil.Process()
        listening = {c.laddr.ip for p in [me, *me.children(recursive=True)]
                     for c in p.net_connections(kind='inet') if c.status == 'LISTEN'}
        assert listening == {'127.0.0.1'}
        spec_file = tmp_path / 'small.yaml'
        spec_file.write_text(yaml.safe_dump(SMALL, sort_keys=False))
        capsys.readouterr()
        assert main(['campaign', str(spec_file), '--out', str(tmp_path / 'dask'), '--json',
                     '--scheduler', cluster.scheduler_address]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['campaign']['workers'] == 2
    assert 0.0 <= summary['controllers']['smc']['pass_rate'] <= 1.0
    dask = pq.read_table(tmp_path / 'dask' / 'runs.parquet')
    assert dask.drop_columns(['command']).equals(table.drop_columns(['command']))


def test_an_interrupted_campaign_resumes_where_it_stopped(
        reference_campaign, tmp_path, monkeypatch):
    _, _, table = reference_campaign
    monkeypatch.setattr(campaign, 'BATCH_RUNS', 1)
    out = str(tmp_path / 'cut')

    def stop_after_two(finished):
        if finished == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec_of(), out, jobs=1, progress=False, figures=False,
                     on_batch=stop_after_two)
    assert len(os.listdir(os.path.join(out, 'parts'))) == 2
    summary = run_campaign(spec_of(), out, jobs=1, progress=False, figures=False)
    assert summary['campaign']['runs_this_time'] == 2
    resumed = pq.read_table(os.path.join(out, 'runs.parquet'))
    assert resumed.drop_columns(['command']).equals(table.drop_columns(['command']))
    with pytest.raises(Exception, match='holds a campaign of another spec'):
        run_campaign(spec_of(seed=8), out, jobs=1, progress=False)


def test_a_params_file_tunes_the_controllers_of_a_spec(tmp_path, capsys):
    """tvc campaign SPEC --params FILE: FILE's overrides on top of the spec's own ``params``
    (a key in both takes FILE's value), as if they had been written into the spec; the rows
    reproduce with them, and a campaign directory refuses to resume with other ones."""
    spec_file = tmp_path / 'small.yaml'
    spec_file.write_text(yaml.safe_dump({**SMALL, 'runs': 2, 'controllers': ['smc'],
                                         'params': {'common': {'smc': {'k': 12.0,
                                                                       'eta': 30.0}}}},
                                        sort_keys=False))
    tuned = tmp_path / 'tuned.yaml'
    tuned.write_text('common:\n  smc:\n    eta: 45.0\n    friction_bound_nm: 100.0\n'
                     'yaw:\n  smc:\n    k_prime: 0.9\n')
    merged = {'common': {'smc': {'k': 12.0, 'eta': 45.0, 'friction_bound_nm': 100.0}},
              'yaw': {'smc': {'k_prime': 0.9}}}
    spec = load_spec(str(spec_file), str(tuned))
    assert spec.params == merged
    assert spec == parse_spec({**SMALL, 'runs': 2, 'controllers': ['smc'], 'params': merged},
                              source=spec.source)
    assert load_spec(str(spec_file)).params == {'common': {'smc': {'k': 12.0, 'eta': 30.0}}}
    out = tmp_path / 'tuned-campaign'
    assert main(['campaign', str(spec_file), '--params', str(tuned), '--out', str(out),
                 '--json']) == 0
    assert yaml.safe_load((out / 'params.yaml').read_text()) == merged
    row = pq.read_table(out / 'runs.parquet').to_pylist()[0]
    capsys.readouterr()
    assert main(shlex.split(row['command'])[1:]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed['channels']['yaw']['max_abs_error_deg'] == row['yaw.max_abs_error_deg']
    assert main(['campaign', str(spec_file), '--out', str(out)]) == 2
    assert 'holds a campaign of another spec (its params differ)' in \
        capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text('common:\n  smc:\n    etta: 1.0\n')
    assert main(['campaign', str(spec_file), '--params', str(bad), '--out',
                 str(tmp_path / 'never')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f'tvc campaign: error: {bad}: common.smc.etta: unknown parameter')
    assert '\n' not in err and not (tmp_path / 'never').exists()
    # a spec whose own params are not a mapping: its error, not a traceback of the merge
    spec_file.write_text(yaml.safe_dump({**SMALL, 'params': [1, 2]}))
    assert main(['campaign', str(spec_file), '--params', str(tuned), '--out',
                 str(tmp_path / 'never')]) == 2
    assert capsys.readouterr().err.strip() == (f'tvc campaign: error: {spec_file}: params.'
                                               'expected a mapping with keys common, pitch, yaw')


def test_a_params_file_is_judged_with_the_spec_values_it_joins(tmp_path):
    """What FILE sets is checked over the spec's own params (a rule spanning two keys sees
    both), an error it makes names FILE, and an empty section (null) leaves the spec's."""
    spec_file = tmp_path / 'spec.yaml'
    own = {'common': {'smc': {'k': 12.0}, 'disturbance': {'start_s': 0.2, 'end_s': 0.4}}}
    spec_file.write_text(yaml.safe_dump({**SMALL, 'params': own}, sort_keys=False))

    def with_file(text):
        tuned = tmp_path / 'tuned.yaml'
        tuned.write_text(text)
        return load_spec(str(spec_file), str(tuned)).params
    # start_s 0.3 alone would be past the default end_s (0); with the spec's 0.4 it is fine
    assert with_file('common:\n  disturbance: {start_s: 0.3}\n') == {
        'common': {'smc': {'k': 12.0}, 'disturbance': {'start_s': 0.3, 'end_s': 0.4}}}
    with pytest.raises(ParameterError, match=r'tuned\.yaml: common\.disturbance\.end_s = 0\.4: '
                       r'must be >= common\.disturbance\.start_s'):
        with_file('common:\n  disturbance: {start_s: 0.5}\n')
    for empty in ('common: null\n', 'common:\n  smc: null\n', 'common: {}\n', ''):
        assert with_file(empty) == own, empty
    # a rule only a set-up checks is found before anything is written
    with pytest.raises(ParameterError, match=r'tuned\.yaml: run 0 \(smc\): sensors\.rate_hz = '
                       r'300 Hz: must be an integer multiple or divisor of the loop rate'):
        with_file('common:\n  sensors: {rate_hz: 300.0}\n')


def test_plant_params_reach_the_run_the_bag_and_the_report(tmp_path, capsys):
    """tvc sim --plant-params: the plant differs, the controller does not; the bag records both
    sets and tvc report shows the differences; without the flag nothing changes."""
    plant = tmp_path / 'plant.yaml'
    plant.write_text('common:\n  actuator: {nozzle_inertia_kg_m2: 12.0}\n'
                     '  sensors: {transducer_offset_rad: 3.0e-4, extra_delay_samples: 1}\n')
    args = ['sim', '--scenario', 'sine', '--duration', '1.0', '--json']
    assert main(args) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert 'plant_differs' not in nominal
    assert main(args + ['--plant-params', str(plant), '--out', str(tmp_path / 'bag')]) == 0
    dispersed = json.loads(capsys.readouterr().out)
    assert dispersed['plant_differs']['pitch.actuator.nozzle_inertia_kg_m2'] == [9.2, 12.0]
    assert dispersed['plant_differs']['yaw.sensors.extra_delay_samples'] == [0, 1]
    assert dispersed['channels']['pitch'] != nominal['channels']['pitch']
    assert main(['report', str(tmp_path / 'bag'), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['plant_differs'] == dispersed['plant_differs']
    assert report['channels']['pitch']['max_abs_error_deg'] == \
        dispersed['channels']['pitch']['max_abs_error_deg']
    from tvc_core.bag import BagReader
    from tvc_core.recorded_run import CUSTOM_KEY
    record = json.loads(BagReader(str(tmp_path / 'bag')).custom_data[CUSTOM_KEY])
    assert record['parameters']['controller']['pitch']['actuator']['nozzle_inertia_kg_m2'] == 9.2
    assert record['parameters']['plant']['pitch']['actuator']['nozzle_inertia_kg_m2'] == 12.0
    assert math.isclose(record['channels']['pitch']['moment_arm_m'], 0.3447)
