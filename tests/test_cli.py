"""The tvc command as a user runs it: help, JSON output, bad input, bags and figures."""

import json
import subprocess
import sys

import pytest

KEYS = ('settling_time_s', 'overshoot_pct', 'steady_state_error_pct', 'max_abs_error_deg',
        'rms_error_deg', 'peak_torque_nm', 'peak_current_a', 'chattering')


def tvc(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'tvc_core.cli', *args], capture_output=True,
                          text=True, timeout=timeout)


def test_help():
    top = tvc('--help')
    assert top.returncode == 0 and 'sim' in top.stdout and 'report' in top.stdout
    sim = tvc('sim', '--help')
    assert sim.returncode == 0
    for flag in ('--scenario', '--controller', '--rate', '--sensors', '--duration', '--seed',
                 '--out', '--json'):
        assert flag in sim.stdout


def test_the_installed_verbs_are_listed_and_a_verb_asked_for_loads_alone():
    """tvc --help lists every verb of the tvc.verbs entry points; the parser of ``tvc campaign
    ...`` imports tvc_campaign's verb and none of the other packages."""
    top = tvc('--help')
    for verb in ('campaign', 'hil', 'replay', 'record', 'params', 'view', 'conformance'):
        assert verb in top.stdout
    loaded = subprocess.run([sys.executable, '-c', 'import sys\nfrom tvc_core.cli import '
                             'build_parser\nbuild_parser(verb="campaign")\n'
                             'print(sorted({m.split(".")[0] for m in sys.modules '
                             'if m.startswith("tvc_")}))'],
                            capture_output=True, text=True, timeout=120)
    assert loaded.stdout.strip() == "['tvc_campaign', 'tvc_core']", loaded.stderr


@pytest.mark.parametrize('scenario', ['step', 'sine'])
def test_json_is_exactly_one_object_with_the_metrics(scenario):
    proc = tvc('sim', '--scenario', scenario, '--json', '--duration', '1.0')
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)                  # the whole of stdout is one object
    for ch in ('pitch', 'yaw'):
        assert all(k in obj['channels'][ch] for k in KEYS)
    assert obj['scenario'] == scenario and obj['rate_hz'] == 1000.0
    assert obj['sensors'] == 'realistic' and obj['controller'] == 'smc'


def test_step_meets_its_spec_on_the_command_line():
    obj = json.loads(tvc('sim', '--scenario', 'step', '--json').stdout)
    assert obj['spec_met'] is True
    assert obj['channels']['pitch']['settling_time_s'] < 0.2


def test_literal_law_is_runnable_and_fails():
    proc = tvc('sim', '--scenario', 'step', '--controller', 'smc-literal', '--sensors', 'ideal',
               '--duration', '0.1', '--json')
    assert proc.returncode == 0
    obj = json.loads(proc.stdout)
    assert obj['spec_met'] is False
    assert obj['channels']['pitch']['saturated_pct'] > 50.0


@pytest.mark.parametrize('text, key', [
    ('pitch:\n  smc:\n    eta: -5\n', 'pitch.smc.eta'),
    ('common:\n  actuator:\n    motor_inertia_kg_m2: .nan\n',
     'common.actuator.motor_inertia_kg_m2'),
    ('pitch:\n  smc:\n    etaa: 5\n', 'pitch.smc.etaa'),
    ('roll:\n  smc:\n    eta: 5\n', 'roll'),
])
def test_bad_parameter_file_is_one_line_and_exit_2(tmp_path, text, key):
    f = tmp_path / 'p.yaml'
    f.write_text(text)
    proc = tvc('sim', '--scenario', 'step', '--params', str(f))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and 'Traceback' not in proc.stderr


def test_parameter_file_changes_the_run(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('common:\n  smc:\n    k: 10.0\n    eta: 40.0\n')
    slow = json.loads(tvc('sim', '--scenario', 'step', '--params', str(f), '--json').stdout)
    fast = json.loads(tvc('sim', '--scenario', 'step', '--json').stdout)
    assert slow['channels']['pitch']['settling_time_s'] > fast['channels']['pitch'][
        'settling_time_s']


def test_out_writes_a_bag_figures_and_the_same_report(tmp_path):
    out = tmp_path / 'run'
    sim = tvc('sim', '--scenario', 'robust', '--duration', '3', '--out', str(out), '--json')
    assert sim.returncode == 0, sim.stderr
    assert (out / 'metadata.yaml').is_file() and (out / 'run_0.mcap').is_file()
    figures = sorted(p.name for p in (out / 'figures').glob('*.png'))
    assert figures == ['adaptive.png', 'control.png', 'error.png', 'friction.png',
                       'tracking.png']
    report = tvc('report', str(out), '--json')
    assert report.returncode == 0, report.stderr
    a, b = json.loads(sim.stdout), json.loads(report.stdout)
    assert a['channels'] == b['channels']
    assert b['scenario'] == 'robust'
    # the report also checks that the bag covers the whole scenario
    assert all(checks.pop('bag_covers_the_scenario') for checks in b['spec'].values())
    assert b['spec'] == a['spec'] and b['complete'] is True
    (tmp_path / 'fig').mkdir()
    drawn = tvc('report', str(out), '--out', str(tmp_path / 'fig'))
    assert drawn.returncode == 0
    assert len(list((tmp_path / 'fig').glob('*.png'))) == 5


def test_interface_table_lists_every_topic():
    from tvc_core.interface import TOPICS
    proc = tvc('interface')
    assert proc.returncode == 0
    for t in TOPICS:
        assert f'`{t.name}`' in proc.stdout and t.type in proc.stdout


def test_text_report_of_a_run_stopped_before_anything_was_recorded_gives_its_warnings():
    """tvc hil interrupted while it starts: no channels, and the text says why (it raised
    StopIteration)."""
    import io
    from tvc_core.report import print_report
    out = io.StringIO()
    print_report({'source': 'tvc hil', 'channels': {}, 'spec': {}, 'spec_met': None,
                  'warnings': ['interrupted by signal 2; reporting what was recorded']}, out)
    assert 'interrupted by signal 2' in out.getvalue() and 'metric' not in out.getvalue()


def test_text_report_puts_the_timing_in_lines_of_its_own():
    """A HIL report's timing (nested figures) reads as lines of its own, not one dict dump."""
    import io
    from tvc_core.report import print_report
    obj = {'source': 'tvc report', 'scenario': 'robust',
           'channels': {'pitch': {'max_abs_error_deg': 0.04}},
           'timing': {'scenario': {'rate_hz': 995.4, 'rate_error_pct': -0.46,
                                   'longest_gap_ms': 6.46},
                      'controller': {'mean_rate_hz': 995.6, 'period_p50_us': 1000.7,
                                     'period_p99_us': 1322.5, 'period_max_us': 6457.9,
                                     'deadline_misses': 114},
                      'plant': {'command_delay_samples': {'1': 870, '2': 120, '3': 10}},
                      'recorder': {'messages': 136369, 'drops': 0}}}
    out = io.StringIO()
    print_report(obj, out)
    lines = out.getvalue().splitlines()
    assert lines[0] == 'source tvc report, scenario robust'
    assert 'controller over the scenario: 995.4 Hz (-0.46 %), longest gap between commands ' \
           '6.46 ms' in lines
    assert 'controller node, start to end: 995.6 Hz, period p50/p99/max 1000.7/1322.5/6457.9 ' \
           'us, deadline misses 114' in lines
    assert 'recorder 136369 messages, 0 dropped' in lines
    assert 'age of the command the drive applied: 1 sample 87.0 %, 2 samples 12.0 %, 3 samples ' \
           '1.0 % (tvc sim: always 1)' in lines
    assert not any('{' in line for line in lines)


@pytest.mark.parametrize('args, fragment', [
    (('sim', '--seed', '-1'), '--seed: -1 is out of range; allowed [0, 2147483647]'),
    (('sim', '--rate', '1e9'), '--rate: 1e9 is out of range; allowed [1, 100000] Hz'),
    (('sim', '--duration', '1e12'), '--duration: 1e12 is out of range'),
    (('sim', '--duration', 'nan'), "--duration: 'nan' is not finite"),
    (('sim', '--jobs', '0'), '--jobs: 0 is out of range'),
    (('sim', '--substeps', 'many'), "--substeps: 'many' is not an integer"),
    (('sim', '--duration', '1000'), 'add --long if you mean it'),
    (('sim', '--rate', '100000', '--duration', '20'), 'add --long if you mean it'),
    (('hil', '--duration', '600'), 'add --long if you mean it'),
    (('hil', '--rt-priority', '120'), '--rt-priority: 120 is out of range'),
    (('replay', 'nowhere', '--rate', '0'), '--rate: 0 is out of range'),
])
def test_every_numeric_option_has_a_range_and_a_one_line_refusal(args, fragment):
    proc = tvc(*args, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.count('\n') == 1 and fragment in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr


def test_record_refuses_a_directory_that_is_not_empty(tmp_path):
    (tmp_path / 'old.txt').write_text('x')
    proc = tvc('record', '-a', '-o', str(tmp_path), timeout=60)
    assert proc.returncode == 2 and 'not empty' in proc.stderr and proc.stderr.count('\n') == 1


def test_a_bag_that_covers_less_than_its_scenario_does_not_meet_the_specification(tmp_path):
    """As a lockstep plant killed half-way leaves it: 2 s of a 4 s run."""
    from tvc_core.recorded_run import write_run
    from tvc_core.report import run_report
    from tvc_core.scenarios import scenario
    from tvc_core.sim import simulate
    sc = scenario('sine')
    result = simulate(sc.channels, duration_s=2.0, scenario='sine')
    result.duration_s = 4.0
    write_run(result, str(tmp_path / 'half'), sc.channels)
    report = run_report(str(tmp_path / 'half'))
    assert report['complete'] is False and report['spec_met'] is False
    assert all(checks['bag_covers_the_scenario'] is False for checks in report['spec'].values())
    assert 'the bag is incomplete: it covers 2.000 s of the 4 s scenario' in report['warnings'][0]
    # the tracking itself was fine: only the coverage fails
    assert all(all(v for k, v in checks.items() if k != 'bag_covers_the_scenario')
               for checks in report['spec'].values())
