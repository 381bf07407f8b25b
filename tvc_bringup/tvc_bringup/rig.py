"""The rig a run starts: each node's parameter file, the ROS arguments that put it in the rig's
namespace, and what answers on the drive side of the contract (the plant node, or a simulated
CiA 402 drive per channel behind the CANopen driver on a loopback CAN bus)."""

from __future__ import annotations

import yaml

from tvc_core.errors import UserError
from tvc_core.interface import CLOCK_TOPIC
from tvc_core.params import ChannelConfig, CHANNEL_NAMES, PLANT_SECTIONS, to_mapping

from .processes import Bringup, PROCESSES, wait_for_port

__all__ = ['node_parameters', 'rig_ros_args', 'start_drive', 'canopen_parameters',
           'default_rate_hz', 'PARAMETER_FILE_KEY', 'DRIVE_NODES', 'CANOPEN_RATE_HZ',
           'CANOPEN_CONTROLLER_PHASE']

# what stands for the drive behind the contract, per --drive
DRIVE_NODES = {'plant': 'tvc_plant', 'canopen': 'tvc_canopen_driver'}
# A parameter file's node key: ``/**`` applies it to the node it is given to whatever its name
# and namespace (a file keyed ``tvc_plant`` is silently ignored under ``__ns:=/left``).
PARAMETER_FILE_KEY = '/**'
# the loop rate of --drive canopen unless --rate says otherwise: what a SYNC round trip through
# Python CAN holds here (README, "Swap in a real drive")
CANOPEN_RATE_HZ = 500.0
CANOPEN_CONTROLLER_PHASE = 0.65    # of the period: after the TPDOs, before the next SYNC


def default_rate_hz(drive: str) -> float:
    """The loop rate of a rig with this drive unless the user gives one."""
    return CANOPEN_RATE_HZ if drive == 'canopen' else 1000.0


def node_parameters(node: str, channels: dict[str, ChannelConfig], extra: dict) -> dict:
    """The ROS parameter file content of ``node`` for these channel configurations."""
    from tvc_ros.params import excluded_fields, NODE_SECTIONS
    params = dict(extra)
    sections = NODE_SECTIONS.get(node, ((), ()))[0]
    excluded = excluded_fields(node)
    for ch in CHANNEL_NAMES:
        tree = to_mapping(channels[ch])
        if sections:
            params[ch] = {sec: {k: v for k, v in tree[sec].items()
                                if f'{sec}.{k}' not in excluded} for sec in sections}
            if node == 'tvc_controller':      # and the sections of plug-in laws it was given
                params[ch].update((sec, tree[sec]) for sec, _ in channels[ch].laws.values)
    return {PARAMETER_FILE_KEY: {'ros__parameters': params}}


def rig_ros_args(namespace: str, lockstep: bool) -> list[str]:
    """The remapping arguments that put a node in the rig of ``namespace`` ('' = none): the
    node's namespace, and in lockstep the rig's own clock (rclpy's time source subscribes to the
    absolute /clock, so two lockstep rigs would otherwise share one)."""
    if not namespace:
        return []
    args = ['-r', f'__ns:={namespace}']
    if lockstep:
        args += ['-r', f'{CLOCK_TOPIC}:={namespace}{CLOCK_TOPIC}']
    return args


def start_drive(b: Bringup, drive: str, plants: dict[str, ChannelConfig], *, rate_hz: float,
                seed: int, sensors: str, scenario_name: str, epoch_ns: int, stats: dict,
                env: dict | None = None, can_log: bool = True,
                plant_extra: dict | None = None) -> None:
    """Start what answers on the drive side of the contract: the plant node (``drive``
    'plant'), or the loopback CAN bus, a simulated CiA 402 drive per channel and the driver
    node ('canopen'); ``plants`` are the true plant's parameters."""
    if drive == 'plant':
        b.start('tvc_plant', node_parameters('tvc_plant', plants, {
            'rate_hz': rate_hz, 'seed': seed, 'stats_file': stats['tvc_plant'],
            'epoch_ns': epoch_ns, **(plant_extra or {})}), env)
        return
    from tvc_canopen_driver.bus import bus_channel, free_port, LOOPBACK
    port = free_port()
    log = ['--log', b.path('can.log')] if can_log else []
    bus = b.start_process('tvc_can_bus', ['-m', PROCESSES['tvc_can_bus'], '--port', str(port),
                                          *log], env)
    if not wait_for_port(LOOPBACK, port, 15.0, [bus]):
        raise UserError(f'the CAN bus server did not start: {b.last_words("tvc_can_bus")}')
    channel = bus_channel(port)
    pfile = b.path('params', 'tvc_sim_drive.yaml')
    with open(pfile, 'w', encoding='utf-8') as f:
        yaml.safe_dump({ch: {sec: to_mapping(plants[ch])[sec] for sec in PLANT_SECTIONS}
                        for ch in CHANNEL_NAMES}, f, sort_keys=False)
    b.start_process('tvc_sim_drive', [
        '-m', PROCESSES['tvc_sim_drive'], '--interface', 'socketcand', '--channel', channel,
        '--node-ids', '1', '2', '--rate', str(rate_hz), '--scenario', scenario_name,
        '--sensors', sensors, '--params', pfile, '--seed', str(seed), '--epoch-ns',
        str(epoch_ns), '--stats', stats['tvc_sim_drive']], env)
    b.start('tvc_canopen_driver', {PARAMETER_FILE_KEY: {'ros__parameters': {
        'rate_hz': rate_hz, 'can_interface': 'socketcand', 'can_channel': channel,
        'node_ids': [1, 2], 'stats_file': stats['tvc_canopen_driver'],
        'canopen': canopen_parameters(plants)}}}, env)


def canopen_parameters(channels: dict[str, ChannelConfig]) -> dict:
    """The driver's ``canopen.*`` parameters that match the simulated drives of these channels
    (one set for both axes: UserError if the channels' drives differ)."""
    def of(cfg: ChannelConfig) -> dict:
        s, a = cfg.sensors, cfg.actuator
        return {'rated_torque_nm': a.torque_limit_nm,
                'encoder_increments_per_rev': s.encoder_lines * s.encoder_decoding,
                'transducer_full_scale_rad': s.transducer_range_rad}
    values = [of(channels[ch]) for ch in CHANNEL_NAMES]
    if any(v != values[0] for v in values[1:]):
        raise UserError('--drive canopen: the channels\' torque limits, encoders and '
                        'transducers must be alike (one canopen.* parameter set for both)')
    return values[0]
