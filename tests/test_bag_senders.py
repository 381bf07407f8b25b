"""A bag never silently holds someone else's messages: every sender on a loop topic that is not
the rig's own is named with its count, in ``tvc bag info`` and in the report.

The bag here is built as the recorder writes one of a rig's runs (the rig's session tokens in
``header.frame_id``), with what a shared bench adds: a script publishing commands with no
identity, another node's commands, a second session of the controller, a message whose header
does not decode; a bag of a clean run and one of ``tvc sim`` warn of nothing.
"""

import json
import subprocess
import sys

import pytest

from tvc_core import cdr
from tvc_core.authority import session_token
from tvc_core.bag import BagReader, BagWriter
from tvc_core.interface import (motor_joint, nozzle_joint, NOZZLE_STATES_TOPIC, RELIABLE,
                                REFERENCE_TOPIC, SENSOR_DATA, TORQUE_COMMAND_TOPIC)
from tvc_core.params import CHANNEL_NAMES
from tvc_core.report import bag_info, run_report
from tvc_core.senders import topic_senders

MOTORS = [motor_joint(c) for c in CHANNEL_NAMES]
NOZZLES = [nozzle_joint(c) for c in CHANNEL_NAMES]
JS = 'sensor_msgs/msg/JointState'
T0 = 1_700_000_000 * 10**9


def rig_bag(path, *, intruders=True, unreadable=0, namespace='', source='tvc hil'):
    """One second of a rig's loop at 1 kHz (commands at 1 kHz, references at 100 Hz), and,
    with ``intruders``, 30 commands with no identity, 5 of /rogue_script, 3 of a second
    /tvc_controller session, and ``unreadable`` commands whose header does not decode."""
    ns = namespace
    plant = cdr.JointStateEncoder(NOZZLES, session_token(f'{ns}/tvc_plant'))
    controller = cdr.JointStateEncoder(MOTORS, session_token(f'{ns}/tvc_controller'))
    autopilot = cdr.JointTrajectoryEncoder(NOZZLES, session_token(f'{ns}/tvc_autopilot'))
    custom = {'tvc': json.dumps({'source': source, 'scenario': 'robust', 'epoch_ns': T0,
                                 'duration_s': 1.0, 'rate_hz': 1000.0, 'namespace': ns})}
    tokens = {}
    with BagWriter(path, custom_data=custom) as w:
        w.add_topic(ns + NOZZLE_STATES_TOPIC, JS, SENSOR_DATA)
        w.add_topic(ns + TORQUE_COMMAND_TOPIC, JS, RELIABLE)
        w.add_topic(ns + REFERENCE_TOPIC, 'trajectory_msgs/msg/JointTrajectory', RELIABLE)

        def put(topic, data, t):
            w.write(ns + topic, data, log_time_ns=t, publish_time_ns=t)
        for i in range(1001):
            t = T0 + i * 1_000_000
            put(NOZZLE_STATES_TOPIC, plant.encode(t, [0.0, 0.0]), t)
            put(TORQUE_COMMAND_TOPIC, controller.encode(t, effort=[0.0, 0.0]), t + 1)
            if i % 10 == 0:
                put(REFERENCE_TOPIC, autopilot.encode(t, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), t)
        if intruders:
            rogue = session_token('/rogue_script')
            second = session_token(f'{ns}/tvc_controller')
            tokens = {'rogue': rogue, 'second': second}
            for i in range(30):
                put(TORQUE_COMMAND_TOPIC, cdr.JointStateEncoder(MOTORS).encode(
                    T0 + i * 1_000_000, effort=[1.0, 1.0]), T0 + i * 1_000_000 + 2)
            for i in range(5):
                put(TORQUE_COMMAND_TOPIC, cdr.JointStateEncoder(MOTORS, rogue).encode(
                    T0, effort=[1.0, 1.0]), T0 + 3)
            for i in range(3):
                put(TORQUE_COMMAND_TOPIC, cdr.JointStateEncoder(MOTORS, second).encode(
                    T0, effort=[1.0, 1.0]), T0 + 4)
            for i in range(unreadable):
                put(TORQUE_COMMAND_TOPIC, b'\x00\x01\x00\x00\x01', T0 + 5)
    return tokens


def test_every_foreign_sender_is_named_with_its_count(tmp_path):
    tokens = rig_bag(tmp_path / 'run', unreadable=2)
    found = {s.topic: s for s in topic_senders(BagReader(tmp_path / 'run'))}
    assert set(found) == {NOZZLE_STATES_TOPIC, TORQUE_COMMAND_TOPIC, REFERENCE_TOPIC}
    assert not found[NOZZLE_STATES_TOPIC].foreign and not found[REFERENCE_TOPIC].foreign
    cmd = found[TORQUE_COMMAND_TOPIC]
    assert sorted(cmd.own.values()) == [3, 1001]
    assert cmd.foreign == {'': 30, tokens['rogue']: 5, '<header unreadable>': 2}
    warnings = bag_info(str(tmp_path / 'run'))['warnings']
    assert len(warnings) == 2, warnings
    assert warnings[0].startswith(f'{TORQUE_COMMAND_TOPIC}: the bag holds 37 messages that are '
                                  "not the rig's (/tvc_controller): 30 from a sender with no "
                                  f'identity, 5 from {tokens["rogue"]}, 2 from senders whose '
                                  'header does not decode'), warnings
    assert warnings[1].startswith(f'{TORQUE_COMMAND_TOPIC}: written by 2 sessions of '
                                  '/tvc_controller'), warnings
    assert f'3 from {tokens["second"]}' in warnings[1]
    tokens = rig_bag(tmp_path / 'decodes')      # the report reads only bags that decode
    report = run_report(str(tmp_path / 'decodes'))
    foreign = [w for w in report['warnings'] if "not the rig's" in w]
    assert foreign == [f'{TORQUE_COMMAND_TOPIC}: the bag holds 35 messages that are not the '
                       "rig's (/tvc_controller): 30 from a sender with no identity, 5 from "
                       f'{tokens["rogue"]}'], report['warnings']
    assert any('written by 2 sessions of /tvc_controller' in w for w in report['warnings'])


def test_tvc_bag_info_prints_the_warnings(tmp_path):
    rig_bag(tmp_path / 'run')
    out = subprocess.run([sys.executable, '-m', 'tvc_core.cli', 'bag', 'info',
                          str(tmp_path / 'run')], capture_output=True, text=True, check=True)
    line = next(x for x in out.stdout.splitlines() if x.startswith('Warnings:'))
    assert "35 messages that are not the rig's" in line, out.stdout


@pytest.mark.parametrize('namespace', ['', '/left'])
def test_a_clean_run_warns_of_nothing(tmp_path, namespace):
    rig_bag(tmp_path / 'run', intruders=False, namespace=namespace)
    assert bag_info(str(tmp_path / 'run'))['warnings'] == []
    assert not [w for w in run_report(str(tmp_path / 'run'))['warnings'] if 'sender' in w]


def test_the_rig_own_nodes_are_those_of_its_namespace(tmp_path):
    """A /right controller's commands on /left's topic are not /left's."""
    rig_bag(tmp_path / 'run', intruders=False, namespace='/left')
    with BagWriter(tmp_path / 'other', custom_data={'tvc': json.dumps({'source': 'tvc hil'})}
                   ) as w:
        w.add_topic('/left' + TORQUE_COMMAND_TOPIC, JS, RELIABLE)
        enc = cdr.JointStateEncoder(MOTORS, session_token('/right/tvc_controller'))
        w.write('/left' + TORQUE_COMMAND_TOPIC, enc.encode(T0, effort=[0.0, 0.0]),
                log_time_ns=T0, publish_time_ns=T0)
    warnings = bag_info(str(tmp_path / 'other'))['warnings']
    assert len(warnings) == 1 and '(/left/tvc_controller): 1 from /right/tvc_controller#' \
        in warnings[0], warnings


def test_a_bag_of_tvc_sim_is_not_checked(tmp_path):
    rig_bag(tmp_path / 'run', source='tvc sim')
    assert bag_info(str(tmp_path / 'run'))['warnings'] == []


# ---- accounting --------------------------------------------------------------------------------

def accounted_bag(path, *, lost=(), first_at=0):
    """Two seconds of commands of one controller session (1 kHz) and its counts on
    /diagnostics every 0.5 s from ``first_at`` ms on; the commands of ``lost`` (indices) are not
    recorded."""
    token = session_token('/tvc_controller')
    enc = cdr.JointStateEncoder(MOTORS, token)
    from tvc_core.accounting import account_record
    with BagWriter(path, custom_data={'tvc': json.dumps({'source': 'tvc hil'})}) as w:
        w.add_topic(TORQUE_COMMAND_TOPIC, JS, RELIABLE)
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE)
        for i in range(2000):
            t = T0 + i * 1_000_000
            if i not in lost:
                w.write(TORQUE_COMMAND_TOPIC, enc.encode(t, effort=[0.0, 0.0]), log_time_ns=t,
                        publish_time_ns=t)
            if i >= first_at and i % 500 == 499 or i == 1999:
                r = account_record('tvc_controller', token, {TORQUE_COMMAND_TOPIC: i + 1}, t)
                status = {'level': 0, 'name': r.name, 'message': r.message,
                          'hardware_id': r.hardware_id,
                          'values': [{'key': k, 'value': str(v)} for k, v in r.values.items()]}
                w.write_message('/diagnostics', {
                    'header': {'stamp': {'sec': t // 10**9, 'nanosec': t % 10**9}},
                    'status': [status]}, log_time_ns=t + 1, publish_time_ns=t + 1)
    return token


def test_a_bag_that_misses_what_a_writer_published_is_incomplete(tmp_path):
    token = accounted_bag(tmp_path / 'lossy', lost=set(range(700, 712)) | {1990})
    warnings = bag_info(str(tmp_path / 'lossy'))['warnings']
    assert warnings == [f'the bag is incomplete: {TORQUE_COMMAND_TOPIC} misses 13 of the 1500 '
                        f'messages {token} published over 1.5 s'], warnings


def test_a_bag_with_every_message_a_writer_counted_warns_of_nothing(tmp_path):
    accounted_bag(tmp_path / 'full')
    assert bag_info(str(tmp_path / 'full'))['warnings'] == []


def test_what_was_published_before_the_recorder_heard_the_writer_is_not_missing(tmp_path):
    """The first 600 commands went out before the recorder subscribed: only the counts after
    its first message of the writer are compared."""
    accounted_bag(tmp_path / 'late', lost=set(range(600)))
    assert bag_info(str(tmp_path / 'late'))['warnings'] == []


def test_a_loop_that_stood_still_is_named_in_the_warnings():
    from tvc_bringup.hil_report import long_period_warnings
    assert long_period_warnings({'plant': {'period_max_us': 2013321.7, 'work_max_us': 300.0},
                                 'controller': {'period_max_us': 8700.0}}) == [
        'the plant (the drive) stood still for 2013 ms once (its longest period): its process '
        'or the host was held, not its work']
    assert long_period_warnings({'controller': {'period_max_us': 334202.7,
                                                'work_max_us': 330000.0}}) == [
        'the controller stood still for 334 ms once (its longest period): its own work took '
        '330 ms']
