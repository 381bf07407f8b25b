"""Messages of the interface contract: builders for publishers, validating parsers for callbacks.

Builders reuse one message object per topic (names set once) so a 1 kHz loop only writes the
stamp and the values. Parsers check what a real drive or autopilot might get wrong -- missing
joint names, arrays of the wrong length, non-finite values -- and raise :class:`MessageError`
with the reason; the nodes turn that into a WARN on /diagnostics and keep the last valid data.
"""

from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

__all__ = ['MessageError', 'stamp_ns', 'time_msg', 'JointValues', 'NamedValues',
           'reference_message', 'parse_reference', 'parse_joint_positions', 'clock_message',
           'diagnostic_array', 'status', 'LEVELS']

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


class MessageError(ValueError):
    """A message that does not meet the interface contract."""


def stamp_ns(t: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return t.sec * 1_000_000_000 + t.nanosec


def time_msg(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class JointValues:
    """A reusable sensor_msgs/JointState for fixed joint names (sensors, commands, truth)."""

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        self.msg = JointState()
        self.msg.name = list(names)
        self.msg.header.frame_id = frame_id

    def fill(self, ns: int, position: Sequence[float] = (), velocity: Sequence[float] = (),
             effort: Sequence[float] = ()) -> JointState:
        m = self.msg
        m.header.stamp = time_msg(ns)
        m.position = position
        m.velocity = velocity
        m.effort = effort
        return m


class NamedValues(JointValues):
    """Named scalars (``<channel>/<quantity>``) carried in JointState.position (contract)."""

    def fill_values(self, ns: int, values: Sequence[float]) -> JointState:
        return self.fill(ns, position=values)


def _index(names: Sequence[str], wanted: Sequence[str], what: str) -> list[int]:
    try:
        return [list(names).index(n) for n in wanted]
    except ValueError:
        missing = [n for n in wanted if n not in names]
        raise MessageError(f'{what}: joint {missing[0]!r} missing (got {list(names)})') from None


def parse_joint_positions(msg: JointState, wanted: Sequence[str], what: str,
                          with_velocity: bool = False, allow_nonfinite: bool = False
                          ) -> tuple[int, list, list]:
    """(stamp ns, positions, velocities or NaNs) of ``wanted`` joints, validated.

    Non-finite positions raise MessageError unless ``allow_nonfinite`` (the controller passes
    them on, so its sensor supervision faults the channel at once).
    """
    names = list(msg.name)
    if len(msg.position) != len(names):
        raise MessageError(f'{what}: {len(names)} names but {len(msg.position)} positions')
    idx = _index(names, wanted, what)
    pos = [float(msg.position[i]) for i in idx]
    if not allow_nonfinite and not all(math.isfinite(v) for v in pos):
        raise MessageError(f'{what}: non-finite position {pos}')
    vel = [math.nan] * len(idx)
    if with_velocity and len(msg.velocity):
        if len(msg.velocity) != len(names):
            raise MessageError(f'{what}: {len(names)} names but {len(msg.velocity)} velocities')
        vel = [float(msg.velocity[i]) for i in idx]
        if not allow_nonfinite and not all(math.isfinite(v) for v in vel):
            raise MessageError(f'{what}: non-finite velocity {vel}')
    return stamp_ns(msg.header.stamp), pos, vel


def reference_message(ns: int, joints: Sequence[str], positions: Sequence[float],
                      velocities: Sequence[float], accelerations: Sequence[float]
                      ) -> JointTrajectory:
    """The autopilot's reference: one JointTrajectory point valid at ``ns``."""
    msg = JointTrajectory()
    msg.header.stamp = time_msg(ns)
    msg.joint_names = list(joints)
    msg.points = [JointTrajectoryPoint(positions=list(positions), velocities=list(velocities),
                                       accelerations=list(accelerations),
                                       time_from_start=Duration(sec=0, nanosec=0))]
    return msg


def parse_reference(msg: JointTrajectory, wanted: Sequence[str]
                    ) -> tuple[int, list[tuple[float, float, float]]]:
    """(stamp ns, [(angle, rate, accel)] per wanted joint); MessageError names what is wrong.

    Missing rates or accelerations (empty arrays) are taken as zero; non-finite values are
    passed through for the reference guard to reject with its own reason.
    """
    if len(msg.points) != 1:
        raise MessageError(f'reference: expected 1 trajectory point, got {len(msg.points)}')
    p = msg.points[0]
    names = list(msg.joint_names)
    n = len(names)
    if len(p.positions) != n:
        raise MessageError(f'reference: {n} joint names but {len(p.positions)} positions')
    for field in ('velocities', 'accelerations'):
        if len(getattr(p, field)) not in (0, n):
            raise MessageError(f'reference: {n} joint names but {len(getattr(p, field))} '
                               f'{field}')
    idx = _index(names, wanted, 'reference')
    vel = p.velocities if len(p.velocities) else [0.0] * n
    acc = p.accelerations if len(p.accelerations) else [0.0] * n
    return stamp_ns(msg.header.stamp), [(float(p.positions[i]), float(vel[i]), float(acc[i]))
                                        for i in idx]


def clock_message(ns: int) -> Clock:
    return Clock(clock=time_msg(ns))


def status(name: str, level: str, message: str, hardware_id: str = 'tvc-hil',
           values: dict | None = None) -> DiagnosticStatus:
    """A DiagnosticStatus with a REP-107 level name ('OK', 'WARN', 'ERROR', 'STALE')."""
    return DiagnosticStatus(level=LEVELS[level], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v))
                                    for k, v in (values or {}).items()])


def diagnostic_array(ns: int, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = time_msg(ns)
    msg.status = statuses
    return msg
