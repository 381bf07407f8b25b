"""A run as a bag and back: ``tvc sim --out`` writes the suite's topics, ``tvc report`` reads them.

The sim writes exactly the topics, types and stamps the ROS suite records (interface contract),
so one reader serves both. Reading aligns every topic on the header stamps of the ground truth
(or, from a real rig, of the nozzle transducer) and rebuilds one
:class:`~tvc_core.sim.ChannelRun` per channel; the reference at each stamp is the autopilot's,
passed through the same guard and extrapolation the controller applies.

The bag's ``custom_data['tvc']`` (JSON) carries what the topics do not: scenario, controller,
the scenario's time origin and duration, and per-channel constants (torque constant, limits).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .bag import (BagError, BagReader, BagWriter, joint_state_arrays_many, LOG_TIME_OFFSET_KEY,
                  open_bag)
from .cdr import JointStateEncoder
from .interface import (CONTROLLER_STATE_TOPIC, controller_state_names, motor_joint,
                        MOTOR_STATES_TOPIC, nozzle_joint, NOZZLE_STATES_TOPIC, REFERENCE_NAMES,
                        REFERENCE_TOPIC, rho_names, rig_namespace, SIM_LOAD_NAMES,
                        SIM_LOADS_TOPIC, SIM_STATES_TOPIC, topic, TORQUE_COMMAND_TOPIC)
from .controllers import INTERNAL_NAMES
from .params import (ActuatorParams, ChannelConfig, CHANNEL_NAMES, differences,
                     PLANT_SECTIONS, ReferenceParams, SupervisorParams, to_mapping)
from .reference import ReferenceSample, ReferenceTracker
from .senders import bag_sender_warnings
from .sim import ChannelRun, SimResult

__all__ = ['write_run', 'read_run', 'RunData', 'channel_constants', 'plant_record',
           'CUSTOM_KEY', 'hil_custom_data', 'run_name']

CUSTOM_KEY = 'tvc'
SUITE_TOPICS = (MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, TORQUE_COMMAND_TOPIC, REFERENCE_TOPIC,
                CONTROLLER_STATE_TOPIC, SIM_STATES_TOPIC, SIM_LOADS_TOPIC)


def channel_constants(cfg: ChannelConfig, plant: ChannelConfig | None = None) -> dict:
    """Per-channel constants a report needs and the topics do not carry: the physical ones of
    the ``plant`` (default: ``cfg``), the controller's and the autopilot's of ``cfg``."""
    plant = cfg if plant is None else plant
    return {'torque_constant_nm_per_a': plant.actuator.torque_constant_nm_per_a,
            'torque_limit_nm': plant.actuator.torque_limit_nm,
            'nozzle_limit_rad': plant.actuator.nozzle_limit_rad,
            'moment_arm_m': plant.actuator.moment_arm_m,
            'reference_margin_rad': cfg.reference.limit_margin_rad,
            'fuzzy_sets': cfg.smc.fuzzy_sets,
            'max_reference_rate_rad_s': cfg.supervisor.max_reference_rate_rad_s,
            'max_reference_accel_rad_s2': cfg.supervisor.max_reference_accel_rad_s2,
            'reference_timeout_s': cfg.supervisor.reference_timeout_s}


def hil_custom_data(*, source: str, scenario: str, controller: str, clock: str, seed: int,
                    rate_hz: float, drive: str, sensors: str, duration_s: float, epoch_ns: int,
                    namespace: str, channels: dict[str, ChannelConfig],
                    plants: dict[str, ChannelConfig] | None = None,
                    started_ns: int | None = None) -> dict:
    """What the bag of a run of the ROS suite keeps in ``custom_data['tvc']`` (``tvc hil``, the
    launch file): the scenario and controller the report judges, the time origin
    (``epoch_ns``) and ``duration_s`` of the scenario, and the per-channel constants
    (:func:`channel_constants`; ``plants``: the true plant where it differs)."""
    plants = channels if plants is None else plants
    return {'source': source, 'scenario': scenario, 'controller': controller, 'clock': clock,
            'seed': seed, 'rate_hz': rate_hz, 'drive': drive, 'sensors': sensors,
            'duration_s': duration_s, 'epoch_ns': epoch_ns,
            'started_ns': time.time_ns() if started_ns is None else started_ns,
            'namespace': namespace,
            'channels': {c: channel_constants(channels[c], plants[c]) for c in channels}}


def run_name(scenario: str, clock: str, controller: str, namespace: str = '',
             when_s: float | None = None) -> str:
    """The name of a HIL run (its directory under ``bags/``):
    ``<scenario>-<clock>-<controller>-<YYYYmmdd-HHMMSS>`` in local time (``when_s``: seconds
    since the epoch; default now), then the namespace's tokens (``/lab/left``: ``-lab-left``)."""
    stamp = time.strftime('%Y%m%d-%H%M%S', time.localtime(when_s))
    # a law named module:Class: its class name (a path keeps no ':')
    controller = controller.rpartition(':')[2].rpartition('.')[2] or controller
    return f'{scenario}-{clock}-{controller}-{stamp}' + namespace.replace('/', '-')


def _stamp(ns: int) -> dict:
    return {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}


def plant_record(configs: dict[str, ChannelConfig], plants: dict[str, ChannelConfig],
                 plant_file: str) -> dict:
    """What a bag's custom data keeps of a run whose plant differs from its controller's
    parameters: the file, both sets of the plant's sections per channel, and the
    differences (``plant_differs``, as :func:`tvc_core.params.differences` gives them)."""
    def sections(cfg: ChannelConfig) -> dict:
        tree = to_mapping(cfg)
        return {sec: tree[sec] for sec in PLANT_SECTIONS}
    return {'plant_params': plant_file,
            'parameters': {'controller': {c: sections(configs[c]) for c in configs},
                           'plant': {c: sections(plants[c]) for c in plants}},
            'plant_differs': differences(configs, plants)}


def write_run(result: SimResult, bag_dir: str, configs: dict[str, ChannelConfig],
              plants: dict[str, ChannelConfig] | None = None, plant_file: str = '', *,
              started_ns: int | None = None) -> None:
    """Write ``result`` as a bag of the suite's topics, stamped with simulation time
    (``plants``: the true plant of each channel where it differs from ``configs``).

    The log (and publish) times are the wall-clock times the samples stand for: simulation
    time plus ``started_ns`` (by default when the simulation started), so Foxglove and
    ``tvc bag info`` date the bag; the offset is in custom_data ``log_time_offset_ns``.
    """
    if started_ns is None:
        started_ns = time.time_ns() - int(result.wall_time_s * 1e9)
    names = list(result.channels)
    runs = [result.channels[n] for n in names]
    n = len(runs[0].t)
    period = int(round(1e9 / result.rate_hz))
    ap_every = max(1, int(round(result.rate_hz / result.meta.get('autopilot_rate_hz', 100.0))))
    sets = configs[names[0]].smc.fuzzy_sets
    custom = {'source': 'tvc sim', 'scenario': result.scenario, 'controller': result.controller,
              'seed': result.seed, 'rate_hz': result.rate_hz, 'sensors': result.sensors,
              'duration_s': result.duration_s, 'epoch_ns': 0, 'started_ns': started_ns,
              'channels': {c: channel_constants(configs[c], (plants or configs)[c])
                           for c in names}}
    if plants is not None:
        custom.update(plant_record(configs, plants, plant_file))
    state_names = controller_state_names(sets, names)
    load_names = [x for x in SIM_LOAD_NAMES if x.split('/')[0] in names]
    ideal = all(configs[c].sensors.model == 'ideal' for c in names)
    motor_names = [motor_joint(c) for c in names]
    nozzle_names = [nozzle_joint(c) for c in names]
    enc = {MOTOR_STATES_TOPIC: JointStateEncoder(motor_names),
           NOZZLE_STATES_TOPIC: JointStateEncoder(nozzle_names),
           SIM_STATES_TOPIC: JointStateEncoder(
               [j for c in names for j in (motor_joint(c), nozzle_joint(c))]),
           TORQUE_COMMAND_TOPIC: JointStateEncoder(motor_names),
           CONTROLLER_STATE_TOPIC: JointStateEncoder(state_names),
           SIM_LOADS_TOPIC: JointStateEncoder(load_names)}
    # per-sample rows, built with numpy, then packed message by message
    measured_m = np.column_stack([r.measured[:, 0] for r in runs])
    measured_n = np.column_stack([r.measured[:, 1] for r in runs])
    rates_m = np.column_stack([r.state[:, 1] for r in runs])
    rates_n = np.column_stack([r.state[:, 3] for r in runs])
    truth_pos = np.column_stack([r.state[:, i] for r in runs for i in (0, 2)])
    truth_vel = np.column_stack([r.state[:, i] for r in runs for i in (1, 3)])
    truth_eff = np.column_stack([col for r in runs for col in (
        np.concatenate([[0.0], r.applied_nm[:-1]]), r.shaft_torque_nm)])
    commands = np.column_stack([r.command_nm for r in runs])
    state_vals = np.column_stack([col for r in runs for col in (
        [r.internals[q] for q in INTERNAL_NAMES] + [r.ref[:, i] for i in range(3)]
        + (list(r.adaptive.T) if r.adaptive.size else [np.full(n, math.nan)] * sets * sets))])
    load_vals = np.column_stack([col for r in runs for col in (
        r.applied_nm, r.shaft_torque_nm, r.friction_nm, r.disturbance_nm, r.at_stop)])
    with BagWriter(bag_dir, custom_data={CUSTOM_KEY: json.dumps(custom),
                                         LOG_TIME_OFFSET_KEY: str(started_ns)}) as bag:
        for name in SUITE_TOPICS:
            spec = topic(name)
            bag.add_topic(name, spec.type, spec.qos)
        for k in range(n):
            ns = k * period
            if k % ap_every == 0:
                bag.write_message(REFERENCE_TOPIC, {
                    'header': {'stamp': _stamp(ns), 'frame_id': ''},
                    'joint_names': nozzle_names,
                    'points': [{'positions': [r.ref[k, 0] for r in runs],
                                'velocities': [r.ref[k, 1] for r in runs],
                                'accelerations': [r.ref[k, 2] for r in runs],
                                'effort': [], 'time_from_start': {'sec': 0, 'nanosec': 0}}]},
                    log_time_ns=started_ns + ns, publish_time_ns=started_ns + ns)
            rows = ((MOTOR_STATES_TOPIC, (measured_m[k], rates_m[k] if ideal else ())),
                    (NOZZLE_STATES_TOPIC, (measured_n[k], rates_n[k] if ideal else ())),
                    (SIM_STATES_TOPIC, (truth_pos[k], truth_vel[k], truth_eff[k])),
                    (TORQUE_COMMAND_TOPIC, ((), (), commands[k])),
                    (CONTROLLER_STATE_TOPIC, (state_vals[k],)),
                    (SIM_LOADS_TOPIC, (load_vals[k],)))
            for name, arrays in rows:
                bag.write(name, enc[name].encode(ns, *arrays), log_time_ns=started_ns + ns,
                          publish_time_ns=started_ns + ns)


@dataclass
class RunData:
    """What :func:`read_run` found: header fields for the report, channels, warnings."""

    header: dict
    channels: dict
    warnings: list = field(default_factory=list)


def _align(grid: np.ndarray, stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows of ``values`` whose stamp equals each grid stamp (NaN where none does)."""
    stamps, first = np.unique(stamps, return_index=True)       # retransmitted steps: keep one
    values = values[first]
    out = np.full((len(grid),) + values.shape[1:], np.nan)
    if len(stamps) == 0:
        return out
    idx = np.clip(np.searchsorted(stamps, grid), 0, len(stamps) - 1)
    hit = stamps[idx] == grid
    out[hit] = values[idx[hit]]
    return out


def _columns(names: np.ndarray, wanted: list[str]) -> list[int | None]:
    lookup = {str(n): i for i, n in enumerate(names)}
    return [lookup.get(w) for w in wanted]


def _pick(array: np.ndarray, cols: list[int | None]) -> np.ndarray:
    out = np.full((array.shape[0], len(cols)), np.nan)
    for j, c in enumerate(cols):
        if c is not None:
            out[:, j] = array[:, c]
    return out


def _joint_column(grid: np.ndarray, arrays: tuple, joint: str, field: int) -> np.ndarray:
    """One joint's positions (field 2) or efforts (4) of joint_state_arrays, on ``grid``."""
    return _align(grid, arrays[0], _pick(arrays[field], _columns(arrays[1], [joint])))[:, 0]


def _reference_series(reader: BagReader, grid_ns: np.ndarray, channels: list[str],
                      constants: dict, notes: list[str], reference_topic: str
                      ) -> dict[str, np.ndarray]:
    """The guarded, extrapolated reference of each channel at each grid stamp, from the
    references of the first sender on /tvc/reference (the one a controller binds to)."""
    trackers = {}
    for c in channels:
        k = constants.get(c, {})
        defaults = SupervisorParams()
        limits = dataclasses.replace(
            defaults,
            max_reference_rate_rad_s=k.get('max_reference_rate_rad_s',
                                           defaults.max_reference_rate_rad_s),
            max_reference_accel_rad_s2=k.get('max_reference_accel_rad_s2',
                                             defaults.max_reference_accel_rad_s2),
            reference_timeout_s=k.get('reference_timeout_s', defaults.reference_timeout_s))
        limit_rad = (k.get('nozzle_limit_rad', ActuatorParams().nozzle_limit_rad)
                     - k.get('reference_margin_rad', ReferenceParams().limit_margin_rad))
        trackers[c] = ReferenceTracker(limit_rad, limits)
    refs = []
    senders: dict[str, int] = {}
    followed = None
    for m in reader.decoded(reference_topic):
        msg = m.message
        sender = msg.header.frame_id
        senders[sender] = senders.get(sender, 0) + 1
        if followed is None:
            followed = sender
        if sender != followed:
            continue             # the controller binds to one autopilot: so does the report
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if len(msg.points) != 1:
            continue
        p = msg.points[0]
        names = list(msg.joint_names)
        row = {}
        for c in channels:
            j = nozzle_joint(c)
            if j in names and len(p.positions) == len(names):
                i = names.index(j)
                vel = p.velocities[i] if len(p.velocities) == len(names) else 0.0
                acc = p.accelerations[i] if len(p.accelerations) == len(names) else 0.0
                row[c] = (p.positions[i], vel, acc)
        refs.append((ns, row))
    refs.sort(key=lambda r: r[0])
    out = {c: np.full((len(grid_ns), 3), np.nan) for c in channels}
    j = 0
    for i, g in enumerate(grid_ns):
        while j < len(refs) and refs[j][0] <= g:
            ns, row = refs[j]
            for c, v in row.items():
                trackers[c].set(ReferenceSample(ns * 1e-9, *v))
            j += 1
        for c in channels:
            if trackers[c].reference is not None:
                out[c][i] = trackers[c].at(g * 1e-9)
    if len(senders) > 1:
        others = ', '.join(f'{n} from {s or "a sender with no identity"}'
                           for s, n in senders.items() if s != followed)
        notes.append(f'{reference_topic} had {len(senders)} senders: tracking is measured against '
                     f'{followed or "the one with no identity"}, the first; ignored {others}')
    return out


def read_run(bag: str, namespace: str | None = None) -> RunData:
    """Rebuild the channels of a run from a bag (suite recording, tvc sim, or a real rig).

    ``namespace`` is the rig's ('/left' for a bag of ``tvc hil --namespace left``); by default
    the one the bag's topics show (:func:`tvc_core.interface.rig_namespace`).
    """
    reader, notes = open_bag(bag, nothing_to='report')
    repair = f'`tvc bag reindex {reader.path.parent}`'
    if reader.truncated:
        notes.insert(0, 'the bag was cut short (no MCAP summary): reporting the data up to the '
                     f'last complete chunk; {repair} repairs it')
    cut = ' (the bag was cut short: only its complete chunks are read)' if reader.truncated \
        else ''
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for t in reader.topics:
        counts[t.name] = counts.get(t.name, 0) + t.message_count
        types.setdefault(t.name, t.type)
    topics = {name for name, n in counts.items() if n}
    if namespace is None:
        try:
            namespace = rig_namespace(topics)
        except ValueError as exc:
            raise BagError(f'{bag}: {exc}') from None
    ns = namespace.rstrip('/')
    custom = {}
    raw = reader.custom_data.get(CUSTOM_KEY)
    if raw:
        try:
            custom = json.loads(raw)
        except ValueError:
            notes.append('custom_data tvc is not JSON; using defaults')
        if not isinstance(custom, dict):
            notes.append('custom_data tvc is not a JSON object; using defaults')
            custom = {}
    reference = ns + REFERENCE_TOPIC
    truth = ns + SIM_STATES_TOPIC in topics
    base_topic = ns + (SIM_STATES_TOPIC if truth else NOZZLE_STATES_TOPIC)
    if base_topic not in topics:
        raise BagError(f'{bag}: no message on {ns}{SIM_STATES_TOPIC} or '
                       f'{ns}{NOZZLE_STATES_TOPIC}'
                       f'{cut}; nothing to report')
    if reference not in topics:
        raise BagError(f'{bag}: no message on {reference}{cut}; nothing to compare against')
    if types[reference] not in ('trajectory_msgs/msg/JointTrajectory',
                                'trajectory_msgs/JointTrajectory'):
        raise BagError(f'{bag}: {reference} is {types[reference] or "of no type"}, '
                       'not trajectory_msgs/msg/JointTrajectory')
    state_topics = [base_topic] + [
        ns + t for t in (MOTOR_STATES_TOPIC, NOZZLE_STATES_TOPIC, TORQUE_COMMAND_TOPIC,
                         CONTROLLER_STATE_TOPIC, SIM_LOADS_TOPIC) if ns + t != base_topic]
    arrays = joint_state_arrays_many(reader, state_topics)
    undecodable = [(t, reader.schema_problem(t)) for t in state_topics if t in topics]
    undecodable = [(t, why) for t, why in undecodable if why]
    if undecodable:
        notes.append(f'the schema of {", ".join(t for t, _ in undecodable)} is unusable '
                     f'({undecodable[0][1]}); read as standard sensor_msgs/msg/JointState CDR')
    g_ns, g_names, g_pos, g_vel, g_eff = arrays[base_topic]
    order = np.argsort(g_ns, kind='stable')
    g_ns, g_pos, g_vel, g_eff = g_ns[order], g_pos[order], g_vel[order], g_eff[order]
    g_ns, first = np.unique(g_ns, return_index=True)
    g_pos, g_vel, g_eff = g_pos[first], g_vel[first], g_eff[first]
    suffix = '_nozzle_joint'
    channels = [c for c in CHANNEL_NAMES if nozzle_joint(c) in set(map(str, g_names))]
    if not channels:
        channels = sorted({str(n)[:-len(suffix)] for n in g_names if str(n).endswith(suffix)})
    if not channels:
        raise BagError(f'{bag}: {base_topic} names no <channel>_nozzle_joint')
    constants = custom.get('channels', {})
    if not isinstance(constants, dict) or not all(isinstance(v, dict)
                                                  for v in constants.values()):
        notes.append('custom_data tvc channels is not a mapping of channels; using defaults')
        constants = {}
    try:
        epoch = int(custom.get('epoch_ns', 0) or 0)
        duration = float(custom['duration_s']) if custom.get('duration_s') else None
        end_ns = None if duration is None else epoch + int(round(duration * 1e9))
    except (TypeError, ValueError, OverflowError):
        raise BagError(f'{bag}: custom_data tvc has an epoch_ns or duration_s that is not a '
                       'finite number') from None
    refs = _reference_series(reader, g_ns, channels, constants, notes, reference)
    state = arrays.get(ns + CONTROLLER_STATE_TOPIC)
    if state is not None:
        # the reference the controller followed at each sample, where it says so
        for c in channels:
            wanted = [f'{c}/{q}' for q in REFERENCE_NAMES]
            cols = _columns(state[1], wanted)
            if all(col is not None for col in cols):
                followed = _align(g_ns, state[0], _pick(state[2], cols))
                have = np.all(np.isfinite(followed), axis=1)
                refs[c][have] = followed[have]
    have_ref = np.all([np.isfinite(refs[c][:, 0]) for c in channels], axis=0)
    keep = have_ref & (g_ns >= epoch)
    if end_ns is not None:
        keep &= g_ns <= end_ns
    if not np.any(keep):
        raise BagError(f'{bag}: no sample of {base_topic} lies where a reference is known')
    grid = g_ns[keep]
    if epoch and grid[0] - epoch > 0.1e9:
        notes.append(f'the reference was recorded only from t = {(grid[0] - epoch) * 1e-9:.2f} '
                     's on: the report starts there')
    coverage = _coverage(grid, epoch, duration, custom.get('rate_hz'), reader.truncated)
    if coverage is not None and not coverage['complete']:
        notes.insert(1 if reader.truncated else 0,     # after the cut-short note
                     f'the bag is incomplete: it covers {coverage["covered_s"]:.3f} s of the '
                     f'{duration:g} s scenario ({coverage["samples_pct"]:.1f} % of its samples)'
                     '; its specification is not met')
    t = (grid - epoch) * 1e-9 if epoch else (grid - grid[0]) * 1e-9

    motor = arrays.get(ns + MOTOR_STATES_TOPIC)
    nozzle = arrays.get(ns + NOZZLE_STATES_TOPIC)
    command = arrays.get(ns + TORQUE_COMMAND_TOPIC)
    loads = arrays.get(ns + SIM_LOADS_TOPIC)
    runs = {}
    for c in channels:
        k = constants.get(c, {})
        n = len(grid)
        if truth:
            cols = _columns(g_names, [motor_joint(c), nozzle_joint(c)])
            st = np.column_stack([_pick(g_pos[keep], cols)[:, 0], _pick(g_vel[keep], cols)[:, 0],
                                  _pick(g_pos[keep], cols)[:, 1], _pick(g_vel[keep], cols)[:, 1]])
        else:
            st = np.full((n, 4), np.nan)
        meas = np.full((n, 2), np.nan)
        if motor is not None:
            meas[:, 0] = _joint_column(grid, motor, motor_joint(c), 2)
        if nozzle is not None:
            meas[:, 1] = _joint_column(grid, nozzle, nozzle_joint(c), 2)
        if not truth:
            st[:, 0], st[:, 2] = meas[:, 0], meas[:, 1]
        cmd = np.full(n, np.nan)
        if command is not None:
            cmd = _joint_column(grid, command, motor_joint(c), 4)
        internals = {q: np.full(n, np.nan) for q in INTERNAL_NAMES}
        sets = int(k.get('fuzzy_sets', 5))
        adaptive = np.zeros((0, 0))
        if state is not None:
            wanted = [f'{c}/{q}' for q in INTERNAL_NAMES]
            vals = _align(grid, state[0], _pick(state[2], _columns(state[1], wanted)))
            internals = {q: vals[:, i] for i, q in enumerate(INTERNAL_NAMES)}
            rho = [f'{c}/{r}' for r in rho_names(sets)]
            cols = _columns(state[1], rho)
            if any(col is not None for col in cols):
                adaptive = _align(grid, state[0], _pick(state[2], cols))
        lv = np.full((n, 5), np.nan)
        if loads is not None:
            wanted = [x for x in SIM_LOAD_NAMES if x.startswith(c + '/')]
            lv = _align(grid, loads[0], _pick(loads[2], _columns(loads[1], wanted)))
        applied = lv[:, 0] if loads is not None else cmd
        if loads is not None and np.any(np.isnan(applied)):
            notes.append(f'{c}: {int(np.sum(np.isnan(applied)))} samples without '
                         f'{ns}{SIM_LOADS_TOPIC}')
        act = ActuatorParams()
        kt = k.get('torque_constant_nm_per_a', act.torque_constant_nm_per_a)
        runs[c] = ChannelRun(
            name=c, t=t, ref=refs[c][keep], state=st, measured=meas, command_nm=cmd,
            applied_nm=np.nan_to_num(applied, nan=0.0), friction_nm=lv[:, 2],
            shaft_torque_nm=lv[:, 1], disturbance_nm=np.nan_to_num(lv[:, 3], nan=0.0),
            at_stop=np.nan_to_num(lv[:, 4], nan=0.0), internals=internals, adaptive=adaptive,
            torque_constant_nm_per_a=kt,
            torque_limit_nm=k.get('torque_limit_nm', act.torque_limit_nm),
            nozzle_limit_rad=k.get('nozzle_limit_rad', act.nozzle_limit_rad),
            moment_arm_m=k.get('moment_arm_m', act.moment_arm_m),
            stop_hits=int(np.sum(np.diff(np.abs(np.nan_to_num(lv[:, 4]))) > 0)))
    notes.extend(bag_sender_warnings(reader, str(custom.get('source', '')), ns, epoch))
    header = {k: custom[k] for k in ('source', 'scenario', 'controller', 'clock', 'seed',
                                     'rate_hz', 'sensors', 'duration_s', 'plant_params')
              if k in custom}
    if isinstance(custom.get('plant_differs'), dict):
        header['plant_differs'] = custom['plant_differs']
    if 'source' in header:
        header['recorded_by'] = header.pop('source')
    header['ground_truth'] = truth
    header['samples'] = int(len(grid))
    header['truncated'] = bool(reader.truncated)
    if coverage is not None:
        header['complete'] = coverage['complete']
        header['covered_s'] = coverage['covered_s']
    return RunData(header=header, channels=runs, warnings=notes)


def _coverage(grid: np.ndarray, epoch_ns: int, duration_s: float | None, rate_hz,
              truncated: bool) -> dict | None:
    """How much of the scenario the samples cover; None when the bag does not say what the
    scenario was. Complete: from within 0.1 s of its start to within two periods of its end,
    with at least 98 % of its samples, in a bag that was closed properly."""
    if duration_s is None:
        return None
    try:
        period_ns = 1e9 / float(rate_hz)
    except (TypeError, ValueError, ZeroDivisionError):
        period_ns = float(np.median(np.diff(grid))) if len(grid) > 1 else 1e6
    expected = duration_s * 1e9 / period_ns + 1
    start_ns, end_ns = epoch_ns, epoch_ns + duration_s * 1e9
    covered_s = max(0.0, (min(grid[-1], end_ns) - max(grid[0], start_ns)) * 1e-9)
    complete = (not truncated and grid[0] - start_ns <= 0.1e9
                and end_ns - grid[-1] <= 2 * period_ns + 1e6 and len(grid) >= 0.98 * expected)
    return {'complete': bool(complete), 'covered_s': round(covered_s, 6),
            'samples_pct': 100.0 * len(grid) / expected}
