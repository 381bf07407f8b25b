"""The launch file's decisions (tvc_bringup.launch_plan), without ROS 2's launch.

tests/test_launch.py runs the launch file under Jazzy's real launch where it is available; these
tests check, on any clone and in a fraction of a second, what each launch-argument setting
starts and with what, the one-line errors before anything starts, what the rosbag2 command
is (no ros2cli here to run it), and how the supervisor ends a run for every order of exits.
"""

import json
from pathlib import Path

import pytest

from tvc_bringup.launch_plan import ARGUMENTS, plan_rig, RigSupervisor
from tvc_bringup.recorder import selection_text
from tvc_core.errors import UserError
from tvc_core.recorded_run import channel_constants, CUSTOM_KEY
from tvc_core.scenarios import scenario

ROOT = Path(__file__).resolve().parents[1]
NOW_NS = 1_800_000_000_123_456_789
LAUNCH_FILE = ROOT / 'tvc_bringup' / 'launch' / 'tvc_hil.launch.py'


def config_dir(package):
    return str(ROOT / package / 'config')


def plan(tmp_path, monkeypatch, ros2=None, **arguments):
    monkeypatch.chdir(tmp_path)
    return plan_rig({k: str(v) for k, v in arguments.items()}, config_dir,
                    which=lambda exe: ros2, now_ns=NOW_NS)


def params(p):
    return {n.name: n.parameters for n in p.nodes}


def test_the_defaults_start_the_suite_and_its_recorder_into_a_new_run(tmp_path, monkeypatch):
    p = plan(tmp_path, monkeypatch)
    assert p.processes == ['tvc_recorder', 'tvc_controller', 'tvc_autopilot', 'tvc_plant']
    got = params(p)
    # no namespace: every topic (less /rosout and /parameter_events), logged at receive time
    assert 'regex' not in got['tvc_recorder'] and got['tvc_recorder']['log_time'] == 'receive'
    assert not any('use_sim_time' in v for v in got.values())
    # scenario time 0: the same instant for the plant, the autopilot and the report, a period
    # boundary after the start-up time
    epoch = got['tvc_plant']['epoch_ns']
    assert epoch == got['tvc_autopilot']['epoch_ns'] == p.custom['epoch_ns']
    assert epoch % 1_000_000 == 0 and 3e9 <= epoch - NOW_NS < 3e9 + 1e6
    # the bag: a new directory named as tvc hil names its runs, made now (no other run takes it)
    bag = Path(p.bag)
    assert bag.parent == tmp_path / 'bags' and bag.is_dir() and not any(bag.iterdir())
    assert bag.name.startswith('robust-realtime-smc-') and len(bag.name) == len(
        'robust-realtime-smc-YYYYmmdd-HHMMSS')
    assert got['tvc_recorder']['output'] == p.bag
    assert p.ends_with is None and p.recorder == 'tvc_recorder'


def test_the_recorder_gets_the_custom_data_tvc_report_judges_by(tmp_path, monkeypatch):
    p = plan(tmp_path, monkeypatch, controller='pid')
    custom = json.loads(json.loads(params(p)['tvc_recorder']['custom_data'])[CUSTOM_KEY])
    assert custom == p.custom
    sc = scenario('robust')
    assert {k: custom[k] for k in ('source', 'scenario', 'controller', 'clock', 'rate_hz',
                                   'seed', 'sensors', 'duration_s', 'namespace', 'drive')} == {
        'source': 'ros2 launch', 'scenario': 'robust', 'controller': 'pid', 'clock': 'realtime',
        'rate_hz': 1000.0, 'seed': 0, 'sensors': 'realistic', 'duration_s': sc.duration_s,
        'namespace': '', 'drive': 'plant'}
    # read from the parameter files the nodes are given
    assert custom['channels'] == {c: channel_constants(cfg) for c, cfg in sc.channels.items()}


def test_two_runs_in_the_same_second_get_two_bags(tmp_path, monkeypatch):
    first = plan(tmp_path, monkeypatch, clock_mode='lockstep')
    second = plan(tmp_path, monkeypatch, clock_mode='lockstep')
    assert second.bag == first.bag + '-2'
    left = plan(tmp_path, monkeypatch, namespace='left')
    right = plan(tmp_path, monkeypatch, namespace='/right')
    assert left.bag.endswith('-left') and right.bag.endswith('-right')


@pytest.mark.parametrize('record, recorder, expected', [
    ('true', 'tvc', {'tvc_recorder'}), ('true', 'rosbag2', {'rosbag2'}),
    ('false', 'tvc', set()), ('false', 'rosbag2', set()), ('0', 'tvc', set())])
def test_record_false_starts_no_recorder_of_either_kind(tmp_path, monkeypatch, record, recorder,
                                                        expected):
    p = plan(tmp_path, monkeypatch, ros2='/usr/bin/ros2', record=record, recorder=recorder)
    assert set(p.processes) & {'tvc_recorder', 'rosbag2'} == expected
    assert (p.bag != '') == bool(expected) and (p.recorder is not None) == bool(expected)
    if not expected:
        assert not (tmp_path / 'bags').exists()


@pytest.mark.parametrize('record, subscribers', [('true', 2), ('false', 1)])
def test_lockstep_waits_for_the_subscribers_that_were_started(tmp_path, monkeypatch, record,
                                                              subscribers):
    p = plan(tmp_path, monkeypatch, clock_mode='lockstep', duration_s='20', record=record)
    got = params(p)
    assert got['tvc_plant']['lockstep_min_subscribers'] == subscribers
    duration = got['tvc_plant']['duration_s']
    assert duration == 20.0 and isinstance(duration, float)       # `duration_s:=20` is an int
    assert p.ends_with == 'tvc_plant' and p.custom['epoch_ns'] == 0
    assert 'epoch_ns' not in got['tvc_plant'] and p.custom['duration_s'] == 20.0
    if record == 'true':
        assert got['tvc_recorder']['log_time'] == 'clock'


def test_a_namespace_moves_every_node_its_clock_and_what_is_recorded(tmp_path, monkeypatch):
    p = plan(tmp_path, monkeypatch, ros2='/usr/bin/ros2', namespace='left', recorder='rosbag2')
    assert p.namespace == '/left' and p.custom['namespace'] == '/left'
    cmd = list(p.rosbag2_cmd)
    assert cmd[:5] == ['ros2', 'bag', 'record', '-s', 'mcap'] and '-a' not in cmd
    assert cmd[cmd.index('-e') + 1] == '^/left/|^/diagnostics$'
    assert cmd[cmd.index('-o') + 1] == p.bag and not Path(p.bag).exists()  # rosbag2 makes it
    key, _, value = cmd[cmd.index('--custom-data') + 1].partition('=')
    assert key == CUSTOM_KEY and json.loads(value) == p.custom and '=' not in value
    assert '-a' in plan(tmp_path, monkeypatch, ros2='/usr/bin/ros2',
                        recorder='rosbag2').rosbag2_cmd
    p = plan(tmp_path, monkeypatch, namespace='/lab/left')
    assert params(p)['tvc_recorder']['regex'] == '^/lab/left/|^/diagnostics$'


def test_plant_false_starts_the_rest(tmp_path, monkeypatch):
    p = plan(tmp_path, monkeypatch, plant='false')
    assert p.processes == ['tvc_recorder', 'tvc_controller', 'tvc_autopilot']
    assert p.custom['drive'] == 'external'


@pytest.mark.parametrize('arguments, message', [
    ({'clock_mode': 'lockstep', 'plant': 'false'}, 'clock_mode:=lockstep needs plant:=true'),
    ({'recorder': 'rosbag2'}, 'there is no ros2 on PATH'),
    ({'duration_s': '-1'}, "duration_s:='-1'"),
    ({'duration_s': 'soon'}, "duration_s:='soon'"),
    ({'namespace': '1abc'}, "namespace:='1abc'"),
    ({'record': 'yes'}, "record:='yes': expected true or false"),
    ({'controller': 'lqr'}, "controller:='lqr': expected one of smc"),
])
def test_what_cannot_work_is_one_line_before_anything_starts(tmp_path, monkeypatch, arguments,
                                                             message):
    with pytest.raises(UserError, match=message.replace('(', r'\(').replace('$', r'\$')) as exc:
        plan(tmp_path, monkeypatch, **arguments)
    assert '\n' not in str(exc.value) and not (tmp_path / 'bags').exists()


def test_a_bag_directory_that_holds_a_bag_is_refused_before_anything_starts(tmp_path,
                                                                            monkeypatch):
    old = tmp_path / 'old'
    old.mkdir()
    (old / 'metadata.yaml').write_text('{}')
    with pytest.raises(UserError, match='already holds a bag'):
        plan(tmp_path, monkeypatch, bag=str(old))
    assert plan(tmp_path, monkeypatch, bag='old', record='false').bag == ''
    (tmp_path / 'empty').mkdir()
    assert plan(tmp_path, monkeypatch, bag='empty').bag == str(tmp_path / 'empty')


def test_the_arguments_are_declared_once():
    text = LAUNCH_FILE.read_text()
    assert 'DeclareLaunchArgument(a.name' in text
    assert len({a.name for a in ARGUMENTS}) == len(ARGUMENTS) == 8


NODES = ['tvc_recorder', 'tvc_controller', 'tvc_autopilot', 'tvc_plant']


def test_a_lockstep_run_stops_the_nodes_then_the_recorder_when_the_plant_is_done():
    s = RigSupervisor(NODES, ends_with='tvc_plant', last='tvc_recorder')
    step = s.exited('tvc_plant', 0)
    assert set(step.stop) == {'tvc_controller', 'tvc_autopilot'} and not step.error
    assert s.exited('tvc_autopilot', 0).stop == ()
    assert s.exited('tvc_controller', 0).stop == ('tvc_recorder',)
    assert s.exited('tvc_recorder', 0) .error == ''


@pytest.mark.parametrize('name, code', [('tvc_recorder', 2), ('tvc_controller', -9),
                                        ('tvc_plant', 1), ('tvc_recorder', 0)])
def test_a_process_that_exits_first_ends_the_run_and_fails_it_unless_it_was_stopped(name, code):
    """A recorder that refused its directory, a controller killed, a plant that failed end the
    run early and fail it; a node stopped by a signal from outside launch (status 0: a
    terminal's Ctrl-C reaches the nodes before launch shuts down) ends it cleanly."""
    s = RigSupervisor(NODES, ends_with=None, last='tvc_recorder')
    step = s.exited(name, code)
    assert set(step.stop) == set(NODES) - {name, 'tvc_recorder'}
    rest = [n for n in NODES if n != name and n != 'tvc_recorder']
    for n in rest[:-1]:
        assert s.exited(n, 0) == type(step)()
    if name != 'tvc_recorder':
        assert s.exited(rest[-1], 0).stop == ('tvc_recorder',)
        last = s.exited('tvc_recorder', 0)
    else:
        last = s.exited(rest[-1], 0)
    assert last.error == (f'{name} exited early (exit status {code}), so the rig was stopped'
                          if code else '')


def test_after_ctrl_c_launch_stops_everyone_and_fails_only_on_a_bad_exit():
    s = RigSupervisor(NODES, ends_with='tvc_plant', last='tvc_recorder')
    for n in NODES[1:]:
        assert s.exited(n, 0, shutting_down=True).stop == ()
    assert s.exited('tvc_recorder', 0, shutting_down=True).error == ''
    s = RigSupervisor(NODES, last='tvc_recorder')
    for n in NODES[:-1]:
        s.exited(n, 0, shutting_down=True)
    assert s.exited('tvc_plant', -9, shutting_down=True).error == 'exit status: tvc_plant -9'


def test_a_node_that_fails_while_the_run_ends_fails_the_run():
    s = RigSupervisor(NODES, ends_with='tvc_plant', last='tvc_recorder')
    s.exited('tvc_plant', 0)
    s.exited('tvc_controller', 0)
    s.exited('tvc_autopilot', 0)
    assert s.exited('tvc_recorder', 1).error == 'exit status: tvc_recorder 1'


@pytest.mark.parametrize('topics, regex, exclude, text', [
    ([], '', '', 'all topics'),
    ([], '^/left/|^/diagnostics$', '', "the topics '^/left/|^/diagnostics$' finds"),
    (['/a', '/b'], '', '^/rosout$', "/a, /b except those '^/rosout$' finds"),
    (['/a'], 'x', '', "/a and the topics 'x' finds")])
def test_the_recorder_says_what_it_records(topics, regex, exclude, text):
    assert selection_text(topics, regex, exclude) == text
