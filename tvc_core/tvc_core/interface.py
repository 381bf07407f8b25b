"""The interface contract of the suite: every topic, its standard type, units, rate and QoS.

This module is the single place the nodes, the recorder, ``tvc sim --out`` and ``tvc report``
take topic names (the ``*_TOPIC`` constants), types, joint names and QoS from; the README's
table is generated from it (``tvc interface``). It is ROS-free: QoS is described as data here
and turned into rclpy profiles by the nodes (``tvc_ros.qos``).

A real drive replaces the plant node by publishing the two sensor topics and subscribing to the
torque command; nothing else changes. The ``/tvc/sim/...`` topics exist only in simulation.

Every message on the loop's topics carries its sender's session token in ``header.frame_id``
(tvc_core.authority): a drive obeys only the controller it is bound to, a controller only its
drive and its autopilot.

Named values: the controller's internals and the simulation's loads are published as
sensor_msgs/JointState whose ``name`` holds ``{channel}/{quantity}`` and ``position`` the value,
so PlotJuggler lists each quantity by name and Foxglove plots ``position[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .controllers import INTERNAL_NAMES
from .params import CHANNEL_NAMES

__all__ = ['QosSpec', 'TopicSpec', 'TOPICS', 'SENSOR_DATA', 'RELIABLE', 'LATCHED',
           'motor_joint', 'nozzle_joint', 'topic', 'controller_state_names', 'rho_names',
           'SIM_LOAD_NAMES', 'REFERENCE_NAMES', 'LOCKSTEP_DEPTH', 'DRIVE_COMMANDER_TOPIC',
           'qos_dict', 'NAMESPACE', 'DiagnosticRecord', 'DIAGNOSTIC_LEVELS', 'rig_namespace',
           'rig_topic_regex', 'MOTOR_STATES_TOPIC', 'NOZZLE_STATES_TOPIC', 'TORQUE_COMMAND_TOPIC',
           'REFERENCE_TOPIC', 'CONTROLLER_STATE_TOPIC', 'SIM_STATES_TOPIC', 'SIM_LOADS_TOPIC',
           'DIAGNOSTICS_TOPIC', 'CLOCK_TOPIC', 'relative', 'DRIVE_WRITERS', 'loop_topic_of']

NAMESPACE = '/tvc'
# The topics, by their names in the contract and in the bags (a rig in a namespace prefixes
# them). A node creates its endpoint on relative(name), so that its namespace applies; the
# shared /diagnostics and rclpy's absolute /clock are given as they are.
MOTOR_STATES_TOPIC = f'{NAMESPACE}/motor/joint_states'
NOZZLE_STATES_TOPIC = f'{NAMESPACE}/nozzle/joint_states'
TORQUE_COMMAND_TOPIC = f'{NAMESPACE}/motor/torque_command'
REFERENCE_TOPIC = f'{NAMESPACE}/reference'
CONTROLLER_STATE_TOPIC = f'{NAMESPACE}/controller/state'
SIM_STATES_TOPIC = f'{NAMESPACE}/sim/joint_states'
SIM_LOADS_TOPIC = f'{NAMESPACE}/sim/loads'
DRIVE_COMMANDER_TOPIC = f'{NAMESPACE}/drive/commander'
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
# History of every loop topic in lockstep, where each step is a message that must not be lost:
# the recorder may lag this many steps behind before a writer lets go of a sample it has not
# acknowledged (README, "Lockstep speed"). Keep-last, not keep-all: a keep-all writer waits for
# its slowest reliable reader, and so lets any reader on the machine (a viewer, a suspended
# `ros2 topic echo`) hold the loop back, or hang it.
LOCKSTEP_DEPTH = 10000


def relative(name: str) -> str:
    """The name a node gives its endpoint of topic ``name`` for the node's namespace to apply
    ('tvc/reference' for /tvc/reference: /left/tvc/reference in namespace /left)."""
    return name.lstrip('/')


def motor_joint(channel: str) -> str:
    """Joint name of a channel's motor (encoder, torque command)."""
    return f'{channel}_motor_joint'


def nozzle_joint(channel: str) -> str:
    """Joint name of a channel's nozzle axis (transducer, reference)."""
    return f'{channel}_nozzle_joint'


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data (the subset rosbag2 records in offered_qos_profiles)."""

    reliability: str      # 'reliable' | 'best_effort'
    durability: str       # 'volatile' | 'transient_local'
    depth: int
    history: str = 'keep_last'


SENSOR_DATA = QosSpec('best_effort', 'volatile', 5)        # rclpy qos_profile_sensor_data
# reliable topics keep 1 s of history at 1 kHz: a sample a stalled receiver missed is still
# there to be repaired when the next heartbeat (50 ms, fastdds.xml) asks for it
RELIABLE = QosSpec('reliable', 'volatile', 1000)
LATCHED = QosSpec('reliable', 'transient_local', 1)


@dataclass(frozen=True)
class DiagnosticRecord:
    """One diagnostic_msgs/DiagnosticStatus as data (a REP-107 level name of
    :data:`DIAGNOSTIC_LEVELS`); the nodes turn it into the message."""

    name: str
    level: str             # 'OK', 'WARN', 'ERROR', 'STALE'
    message: str
    hardware_id: str
    values: dict = field(default_factory=dict)


DIAGNOSTIC_LEVELS = ('OK', 'WARN', 'ERROR', 'STALE')


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type: str             # ROS 2 type name, 'pkg/msg/Type'
    publisher: str
    qos: QosSpec
    rate: str
    units: str
    description: str
    sim_only: bool = False
    # the nodes (names in the rig's namespace) whose session tokens are the rig's own on the
    # topic; empty: the topic carries no identity
    writers: tuple[str, ...] = ()


# The controller state carries, per channel, the internals, the reference it followed at that
# sample (after its guard, hold and extrapolation) and the adaptive parameters rho.
REFERENCE_NAMES = ('reference_rad', 'reference_rate_rad_s', 'reference_accel_rad_s2')


def rho_names(sets: int) -> list[str]:
    """Names of the fuzzy consequents rho of an M x M system, l1 major."""
    return [f'rho_{i}_{j}' for i in range(sets) for j in range(sets)]


def controller_state_names(fuzzy_sets: int = 5, channels=CHANNEL_NAMES) -> list[str]:
    """Names in /tvc/controller/state for a controller with M = ``fuzzy_sets``."""
    return [f'{ch}/{q}' for ch in channels
            for q in list(INTERNAL_NAMES) + list(REFERENCE_NAMES) + rho_names(fuzzy_sets)]


SIM_LOAD_QUANTITIES = ('applied_torque_nm', 'transmitted_torque_nm', 'friction_nm',
                       'disturbance_nm', 'at_stop')
SIM_LOAD_NAMES = [f'{ch}/{q}' for ch in CHANNEL_NAMES for q in SIM_LOAD_QUANTITIES]

# what answers as the drive: the simulated plant or the CANopen driver
DRIVE_WRITERS = ('tvc_plant', 'tvc_canopen_driver')

TOPICS = (
    TopicSpec(MOTOR_STATES_TOPIC, 'sensor_msgs/msg/JointState', 'plant or drive',
              SENSOR_DATA, 'sensor rate (1 kHz)',
              'position rad (encoder count x 2 pi / counts per turn), velocity rad/s, effort '
              'N m', 'motor encoder angle per channel; joints {ch}_motor_joint; velocity where '
              'the drive measures it (ideal sensors, a drive\'s velocity actual), else empty; '
              'effort = torque actual (produced over the interval before the sample)',
              writers=DRIVE_WRITERS),
    TopicSpec(NOZZLE_STATES_TOPIC, 'sensor_msgs/msg/JointState', 'plant or drive',
              SENSOR_DATA, 'sensor rate (1 kHz)', 'position rad',
              'nozzle angle transducer per channel; joints {ch}_nozzle_joint',
              writers=DRIVE_WRITERS),
    TopicSpec(TORQUE_COMMAND_TOPIC, 'sensor_msgs/msg/JointState', 'controller',
              RELIABLE, 'controller rate (1 kHz)', 'effort N m (motor torque)',
              'torque set-point per motor joint; header.stamp = stamp of the sensor sample it '
              'was computed from', writers=('tvc_controller',)),
    TopicSpec(REFERENCE_TOPIC, 'trajectory_msgs/msg/JointTrajectory', 'autopilot', RELIABLE,
              'autopilot rate (100 Hz)', 'positions rad, velocities rad/s, accelerations rad/s^2',
              'nozzle angle reference, one point per message, joints {ch}_nozzle_joint; '
              'header.stamp = time the point is valid at', writers=('tvc_autopilot',)),
    TopicSpec(CONTROLLER_STATE_TOPIC, 'sensor_msgs/msg/JointState', 'controller', RELIABLE,
              'controller rate (1 kHz)', 'SI, unit in each name',
              'named values: {ch}/error_rad, sliding_variable_m_s, friction_estimate_nm, '
              'gamma1_nm, estimates, reference_rad (the reference followed), rho_i_j (fuzzy '
              'consequents)', writers=('tvc_controller',)),
    TopicSpec(SIM_STATES_TOPIC, 'sensor_msgs/msg/JointState', 'plant (sim only)',
              RELIABLE, 'plant rate (1 kHz)', 'rad, rad/s, N m',
              'true motor and nozzle angles and rates; effort = applied motor torque / '
              'transmitted shaft torque D(Tl)', sim_only=True, writers=('tvc_plant',)),
    TopicSpec(SIM_LOADS_TOPIC, 'sensor_msgs/msg/JointState', 'plant (sim only)', RELIABLE,
              'plant rate (1 kHz)', 'N m',
              'named values: {ch}/applied_torque_nm, transmitted_torque_nm, friction_nm, '
              'disturbance_nm, at_stop', sim_only=True, writers=('tvc_plant',)),
    TopicSpec(DIAGNOSTICS_TOPIC, 'diagnostic_msgs/msg/DiagnosticArray', 'every node', RELIABLE,
              '2 Hz', 'REP-107 levels',
              'health of each node and channel'),
    TopicSpec(DRIVE_COMMANDER_TOPIC, 'std_msgs/msg/String', 'plant or drive', LATCHED,
              'on change', 'session token',
              'the controller the drive obeys (its session token), empty while none is bound; '
              'a controller refuses to arm while the drive obeys another'),
    TopicSpec(CLOCK_TOPIC, 'rosgraph_msgs/msg/Clock', 'plant (lockstep only)', RELIABLE,
              'every plant step', 's', 'simulation time in lockstep mode', sim_only=True),
)

_BY_NAME = {t.name: t for t in TOPICS}


def topic(name: str) -> TopicSpec:
    """The contract entry of topic ``name``."""
    return _BY_NAME[name]


def loop_topic_of(name: str) -> tuple[str, TopicSpec] | None:
    """(the rig's namespace, the contract entry) of a bag's topic ``name`` that carries its
    senders' identities ('/left/tvc/motor/torque_command': '/left' and the torque command's);
    None for any other topic."""
    for spec in TOPICS:
        if spec.writers and name.endswith(spec.name):
            ns = name[:-len(spec.name)]
            if not ns or ns.startswith('/'):
                return ns, spec
    return None


def rig_namespace(topic_names) -> str:
    """The namespace of the rig whose topics these are: '' when the reference topic is
    ``/tvc/reference``, '/left' for ``/left/tvc/reference`` (``tvc hil --namespace left``).

    Raises ValueError when several rigs' references are among them (say which to read).
    """
    suffix = REFERENCE_TOPIC
    found = sorted(n[:-len(suffix)] for n in topic_names if n.endswith(suffix))
    if len(found) > 1:
        raise ValueError(f'it holds the topics of {len(found)} rigs ('
                         + ', '.join(f'{n}{suffix}' for n in found) + '); give the namespace')
    return found[0] if found else ''


def rig_topic_regex(namespace: str) -> str:
    """The regular expression of the topics a recorder of the rig in ``namespace`` ('/left')
    keeps: the rig's own and the shared /diagnostics; '' (no filter: every topic) in none."""
    name = namespace.strip('/')
    return f'^/{name}/|^{DIAGNOSTICS_TOPIC}$' if name else ''


def qos_dict(q: QosSpec) -> dict:
    """The QoS profile with the rmw enum integers (bag/metadata.py writes the v9 names from it)."""
    never = {'sec': 9223372036, 'nsec': 854775807}     # rmw's "infinite" duration
    return {
        'history': {'keep_last': 1, 'keep_all': 2}[q.history],
        'depth': q.depth,
        'reliability': {'reliable': 1, 'best_effort': 2}[q.reliability],
        'durability': {'transient_local': 1, 'volatile': 2}[q.durability],
        'deadline': dict(never),
        'lifespan': dict(never),
        'liveliness': 1,
        'liveliness_lease_duration': dict(never),
        'avoid_ros_namespace_conventions': False,
    }
