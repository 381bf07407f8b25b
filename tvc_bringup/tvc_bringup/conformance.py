"""``tvc conformance``: check whatever answers on the drive side of the contract.

The checker is a node that commands as a controller does -- each command answers a sensor sample
(its stamp) and carries the checker's session token -- through the plan of
:mod:`tvc_core.conformance`, while a second, foreign session (and an unsigned sender) tries to
command the drive too. It prints the pass/fail table with the measured values; the exit status
is 0 only if every measurable check passed.

``--drive plant`` or ``--drive canopen`` starts that drive first (in a run directory of its own,
``--out``), so the same table can be read for the simulated plant node and for the CANopen
driver on its simulated drives; with the default ``--drive none`` the checker talks to what
already runs (a user's driver on a bench).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time

from tvc_core.errors import UserError
from tvc_core.options import number

__all__ = ['verb_conformance', 'run_checker']


def _qos_names(profile) -> tuple[str, str]:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    rel = 'reliable' if profile.reliability == ReliabilityPolicy.RELIABLE else 'best_effort'
    dur = 'transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL \
        else 'volatile'
    return rel, dur


def run_checker(plan_kwargs: dict, rate_hz: float | None = None, timeout_s: float = 20.0):
    """Run the plan against the drive on the contract topics; the Record and the Plan used
    (``rate_hz`` None: the rate the stamps show)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tvc_core.authority import session_token
    from tvc_core.cdr import CdrError, decode_joint_state, JointStateEncoder
    from tvc_core.conformance import CONTRACT_TOPICS, Plan, Record
    from tvc_core.interface import (DRIVE_COMMANDER_TOPIC, motor_joint, MOTOR_STATES_TOPIC,
                                    nozzle_joint, NOZZLE_STATES_TOPIC, relative,
                                    TORQUE_COMMAND_TOPIC)
    from tvc_core.params import CHANNEL_NAMES
    from tvc_ros.qos import topic_qos
    from tvc_ros.runner import ros_environment

    from tvc_core.timing import realtime_priority
    ros_environment()
    realtime_priority()               # before rclpy's threads: they inherit it
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('tvc_conformance', context=ctx, enable_rosout=False)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    rec = Record(token=session_token(node.get_fully_qualified_name()))
    motors = [motor_joint(c) for c in CHANNEL_NAMES]
    nozzles = [nozzle_joint(c) for c in CHANNEL_NAMES]
    encode = JointStateEncoder(motors, rec.token).encode
    foreign = [JointStateEncoder(motors, session_token('/tvc_conformance_intruder')).encode,
               JointStateEncoder(motors, '').encode]
    pub = node.create_publisher(JointState, relative(TORQUE_COMMAND_TOPIC),
                                topic_qos(TORQUE_COMMAND_TOPIC))
    state = {'plan': None, 'phases': None, 'ends': None, 'k': 0, 'done': False, 'steps': []}

    def values(names, array, wanted):
        lookup = {n: i for i, n in enumerate(names)}
        return [array[lookup[w]] if w in lookup and lookup[w] < len(array) else math.nan
                for w in wanted]

    def start_plan(rate_hz: float) -> None:
        plan = Plan(rate_hz=rate_hz, **plan_kwargs)
        phases = plan.phases()
        ends, total = [], 0
        for ph in phases:
            total += ph.samples
            ends.append(total)
        state.update(plan=plan, phases=phases, ends=ends)

    def on_motor(data: bytes) -> None:
        now = time.time_ns()
        try:
            msg = decode_joint_state(data, 'motor sample')
        except CdrError:
            return
        if state['done']:
            return
        if state['plan'] is None:                 # learn the rate from 20 stamp steps
            state['steps'].append(msg.stamp_ns)
            if len(state['steps']) < 21:
                return
            steps = sorted(b - a for a, b in zip(state['steps'], state['steps'][1:]))
            period_ns = steps[len(steps) // 2]
            start_plan(rate_hz or 1e9 / max(1, period_ns))
        k = state['k']
        ends, phases = state['ends'], state['phases']
        index = next((i for i, e in enumerate(ends) if k < e), None)
        if index is None:
            state['done'] = True
            return
        state['k'] = k + 1
        phase = phases[index]
        rec.motor_stamps.append(msg.stamp_ns)
        rec.motor_arrivals_ns.append(now)
        rec.motor_names.append(msg.names)
        rec.motor_frames.append(msg.frame_id)
        rec.motor_positions.append(values(msg.names, msg.position, motors))
        rec.motor_efforts.append(values(msg.names, msg.effort, motors) if msg.effort else [])
        rec.phase_index.append(index)
        if phase.torques_nm is not None:
            pub.publish(encode(msg.stamp_ns, effort=phase.torques_nm))
            rec.last_command_ns = time.time_ns()
        if phase.intruder_nm is not None:
            for enc in foreign:
                pub.publish(enc(msg.stamp_ns, effort=phase.intruder_nm))

    def on_nozzle(data: bytes) -> None:
        try:
            msg = decode_joint_state(data, 'nozzle sample')
        except CdrError:
            return
        if state['plan'] is None or state['done']:
            return
        rec.nozzle_stamps.append(msg.stamp_ns)
        rec.nozzle_names.append(msg.names)
        rec.nozzle_frames.append(msg.frame_id)
        rec.nozzle_positions[msg.stamp_ns] = values(msg.names, msg.position, nozzles)

    node.create_subscription(JointState, relative(MOTOR_STATES_TOPIC), on_motor,
                             topic_qos(MOTOR_STATES_TOPIC), raw=True)
    node.create_subscription(JointState, relative(NOZZLE_STATES_TOPIC), on_nozzle,
                             topic_qos(NOZZLE_STATES_TOPIC), raw=True)
    node.create_subscription(String, relative(DRIVE_COMMANDER_TOPIC),
                             lambda m: rec.commander.append((time.time_ns(), m.data)),
                             topic_qos(DRIVE_COMMANDER_TOPIC))
    try:
        end = time.monotonic() + timeout_s
        while not state['done']:
            if time.monotonic() > end:
                raise UserError(
                    f'no drive answered within {timeout_s:g} s ({state["k"]} samples taken): '
                    f'is something publishing {MOTOR_STATES_TOPIC} in this ROS_DOMAIN_ID?')
            executor.spin_once(timeout_sec=0.01)
        for name in CONTRACT_TOPICS:
            rec.publishers[name] = [(i.topic_type, *_qos_names(i.qos_profile))
                                    for i in node.get_publishers_info_by_topic(name)
                                    if i.node_name != node.get_name()]
        rec.subscribers[TORQUE_COMMAND_TOPIC] = [
            (i.topic_type, *_qos_names(i.qos_profile))
            for i in node.get_subscriptions_info_by_topic(TORQUE_COMMAND_TOPIC)
            if i.node_name != node.get_name()]
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return rec, state['plan']


def verb_conformance(subparsers) -> None:
    p = subparsers.add_parser(
        'conformance', help='check the drive that answers on the contract topics (pass/fail '
        'table)', description='Command whatever answers on the drive side of the contract '
        '(the plant node, the CANopen driver, your own driver) as a controller would, and '
        'check topics, types, QoS, joint names, rate, jitter, stamps, units and signs, '
        'saturation, refusal of non-finite and foreign commands, and the watchdog. The '
        'drive moves: a torque doublet of --pulse N m for 50 ms each way, a 10 ms doublet '
        'at twice the torque limit, and smaller steps; keep the nozzle free to move a few '
        'degrees.')
    p.add_argument('--drive', choices=('none', 'plant', 'canopen'), default='none',
                   help='start this drive first (plant node, or the CANopen driver with the '
                   'simulated CiA 402 drives); none (default): check what already runs')
    p.add_argument('--rate', type=number(float, 1.0, 100000.0, unit='Hz'), default=None,
                   metavar='HZ', help='the drive\'s sample rate (default: what its stamps '
                   'show; with --drive: 1000 for plant, 500 for canopen)')
    p.add_argument('--params', metavar='FILE', help='actuator parameters of the drive (the '
                   'tvc sim --params format; pitch is used) for the expected motion')
    p.add_argument('--torque-limit', type=number(float, 0.001, 1000.0, unit='N m'),
                   default=None, metavar='NM', help='the drive\'s torque limit (default: the '
                   'actuator\'s current limit x torque constant, 1.5)')
    p.add_argument('--watchdog', type=number(float, 0.001, 10.0, unit='s'), default=None,
                   metavar='S', help='the drive\'s command timeout (default 0.05)')
    p.add_argument('--pulse', type=number(float, 0.001, 10.0, unit='N m'), default=0.1,
                   metavar='NM', help='torque of the units-and-signs doublet (default 0.1)')
    p.add_argument('--timeout', type=number(float, 1.0, 600.0, unit='s'), default=30.0,
                   metavar='S', help='give up if no drive answers for this long')
    p.add_argument('--rt-priority', type=number(int, 0, 99), default=50, metavar='P',
                   help='SCHED_FIFO priority of the checker (and of a drive it starts); 0 = '
                   'the time-sharing scheduler. A checker that misses samples judges the '
                   'drive by fewer of them')
    p.add_argument('--out', metavar='DIR', help='--drive: run directory (logs, params, CAN log)')
    p.add_argument('--json', action='store_true', help='one JSON object instead of the table')
    p.set_defaults(func=_run)


def _run(args) -> int:
    from tvc_core.conformance import evaluate, format_table
    from tvc_core.params import apply_overrides_file, DriveParams
    from tvc_core.scenarios import scenario
    from .processes import Bringup
    from .rig import default_rate_hz, start_drive
    channels = scenario('sine').channels           # Bn = 5 N m/rad, no disturbance
    if args.params:
        channels = apply_overrides_file(args.params, channels)
    actuator = channels['pitch'].actuator
    limit = args.torque_limit or actuator.torque_limit_nm
    watchdog = args.watchdog or DriveParams().command_timeout_s
    plan_kwargs = {'torque_limit_nm': limit, 'command_timeout_s': watchdog,
                   'pulse_nm': args.pulse}
    rate = args.rate
    b = None
    if args.drive != 'none':
        rate = rate or default_rate_hz(args.drive)
        run_dir = os.path.abspath(args.out or tempfile.mkdtemp(prefix='tvc-conformance-'))
        b = Bringup(run_dir)
        stats = {n: b.path('stats', f'{n}.json') for n in
                 ('tvc_plant', 'tvc_canopen_driver', 'tvc_sim_drive')}
        rt = {'TVC_RT_PRIORITY': str(args.rt_priority)} if args.rt_priority else {}
        start_drive(b, args.drive, channels, rate_hz=rate, seed=0, sensors='realistic',
                    scenario_name='sine', epoch_ns=0, stats=stats, env=rt, can_log=True)
    if args.rt_priority:
        os.environ['TVC_RT_PRIORITY'] = str(args.rt_priority)
    try:
        rec, plan = run_checker(plan_kwargs, rate, args.timeout)
    finally:
        if b is not None:
            b.stop_all()
    checks = evaluate(rec, plan, actuator)
    measurable = [c for c in checks if c.passed is not None]
    ok = bool(measurable) and all(c.passed for c in measurable)
    if args.json:
        print(json.dumps({'source': 'tvc conformance', 'drive': args.drive,
                          'rate_hz': plan.rate_hz, 'passed': ok,
                          'checks': [{'name': c.name, 'passed': c.passed,
                                      'measured': c.measured, 'expected': c.expected}
                                     for c in checks]}))
    else:
        print(f'conformance of the drive on the contract topics at {plan.rate_hz:g} Hz '
              f'(checker {rec.token})')
        print(format_table(checks))
        print(f'{sum(bool(c.passed) for c in checks)} passed, '
              f'{sum(c.passed is False for c in checks)} failed, '
              f'{sum(c.passed is None for c in checks)} not measurable')
        if b is not None:
            print(f'run directory {b.run_dir}')
    if not ok:
        print('tvc conformance: the drive does not keep the contract (see FAIL above)',
              file=sys.stderr)
    return 0 if ok else 1
