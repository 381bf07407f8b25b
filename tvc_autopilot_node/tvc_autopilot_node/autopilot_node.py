"""tvc_autopilot_node: publishes the pitch and yaw nozzle references.

Each channel has its own profile (step / point-to-point with rate and acceleration limits,
sine, chirp, hold; tvc_core.reference), sampled at ``rate_hz`` with its rate and acceleration
for the controller's feed-forward, as one trajectory_msgs/JointTrajectory point. A profile
that would pass the hard stop is clamped with a warning. The profile parameters can be changed
while the node runs (``ros2 param set``); a change is validated first and refused with the
reason if it is out of range.

``realtime`` samples on a wall-clock timer, scenario time counted from ``epoch_ns``;
``lockstep`` samples on the /clock the plant publishes, at every multiple of its period. It reads
/clock itself (raw, decoded by tvc_core.cdr) and stamps its diagnostics with it, so it needs no
``use_sim_time`` (which would add rclpy's own /clock subscription: a second Python callback per
plant step).
"""

from __future__ import annotations

import time
import warnings

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as ClockMsg
from trajectory_msgs.msg import JointTrajectory

from tvc_core.cdr import CdrError, decode_clock, JointTrajectoryEncoder
from tvc_core.interface import (CLOCK_TOPIC, DiagnosticRecord, DIAGNOSTICS_TOPIC, nozzle_joint,
                                REFERENCE_TOPIC, relative)
from tvc_core.params import CHANNEL_NAMES
from tvc_core.reference import Profile, ReferenceClampWarning
from tvc_core.scenarios import scenario
from tvc_ros.node import TvcNode
from tvc_ros.params import (channel_parameter_sets, declare, install_epoch_hook,
                            install_parameter_hooks)
from tvc_ros.qos import loop_topic_qos, topic_qos
from tvc_ros.runner import main_for

__all__ = ['AutopilotNode', 'main']


class AutopilotNode(TvcNode):
    """References of both channels at a fixed rate."""

    def __init__(self, defaults=None, **node_kwargs) -> None:
        super().__init__('tvc_autopilot', **node_kwargs)
        base = defaults or scenario('robust').channels
        self.rate_hz = declare(self, 'rate_hz', 100.0, 'reference rate [Hz]', low=0.1,
                               high=10000.0)
        self.clock_mode = declare(self, 'clock_mode', 'realtime', "'realtime' or 'lockstep' "
                                  '(follow /clock)', choices=('realtime', 'lockstep'))
        self.epoch_ns = declare(self, 'epoch_ns', 0, 'realtime: wall time [ns] of scenario time '
                                '0; 0 = start of the node; postponed by whole periods while the '
                                'scenario has not begun', low=0, high=2**63 - 1,
                                read_only=self.clock_mode == 'lockstep')
        self.params = channel_parameter_sets(self, 'tvc_autopilot', base)
        self.profiles = []
        self.clamp_warnings = []
        self._build_profiles()
        install_parameter_hooks(self, self.params, self._build_profiles)
        self.encode = JointTrajectoryEncoder([nozzle_joint(ch) for ch in CHANNEL_NAMES],
                                             self.token).encode
        self.period_ns = int(round(1e9 / self.rate_hz))
        lockstep = self.clock_mode == 'lockstep'
        self.pub = self.create_publisher(JointTrajectory, relative(REFERENCE_TOPIC),
                                         loop_topic_qos(REFERENCE_TOPIC, lockstep))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              topic_qos(DIAGNOSTICS_TOPIC))
        self.published = 0
        self.last_ns = None
        self.clock_ns = 0             # lockstep: the plant's time
        self.lockstep = lockstep
        if lockstep:
            self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock,
                                     loop_topic_qos(CLOCK_TOPIC, True), raw=True)
        else:
            self.epoch_ns = self.epoch_ns or time.time_ns()
            # ticks on the scenario's grid (epoch + k periods), just after each point, as
            # tvc sim samples the references: a timer of any other phase would let the
            # controller learn of the start of a move up to a period late
            self.create_cycle_timer(1.0 / self.rate_hz, self.epoch_ns % self.period_ns,
                                    self._tick)
            install_epoch_hook(self, lambda: self.epoch_ns,
                               lambda ns: setattr(self, 'epoch_ns', ns), self.period_ns)
        self.create_timer(0.5, self._publish_diagnostics, clock=self.steady)
        profiles = ', '.join(f'{ch} {ps.value.reference.profile}'
                             for ch, ps in zip(CHANNEL_NAMES, self.params))
        self.get_logger().info(f'{self.clock_mode} references at {self.rate_hz:g} Hz: {profiles}')

    def _build_profiles(self) -> None:
        profiles, notes = [], []
        for ch, ps in zip(CHANNEL_NAMES, self.params):
            cfg = ps.value
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter('always', ReferenceClampWarning)
                profiles.append(Profile(cfg.reference, cfg.actuator.nozzle_limit_rad))
            for w in caught:
                notes.append(f'{ch}: {w.message}')
                self.get_logger().warning(f'{ch}: {w.message}')
        self.profiles, self.clamp_warnings = profiles, notes

    def _publish(self, ns: int, scenario_s: float) -> None:
        samples = [p(scenario_s) for p in self.profiles]
        self.pub.publish(self.encode(ns, [s.angle_rad for s in samples],
                                     [s.rate_rad_s for s in samples],
                                     [s.accel_rad_s2 for s in samples]))
        self.published += 1

    def _tick(self) -> None:
        # the newest grid point: stamped and evaluated at its scheduled time, whatever the
        # timer's wake-up latency (the controller extrapolates from the stamp)
        now = time.time_ns()
        ns = self.epoch_ns + (now - self.epoch_ns) // self.period_ns * self.period_ns
        if ns == self.last_ns:
            return
        self.last_ns = ns
        self._publish(ns, (ns - self.epoch_ns) * 1e-9)

    def _on_clock(self, data: bytes) -> None:
        try:
            ns = decode_clock(data)
        except CdrError as exc:
            self.get_logger().warning(f'/clock: {exc}', throttle_duration_sec=1.0)
            return
        self.clock_ns = ns
        if ns % self.period_ns == 0 and ns != self.last_ns:
            self.last_ns = ns
            self._publish(ns, ns * 1e-9)

    def _publish_diagnostics(self) -> None:
        clamped = [p.clamped for p in self.profiles]
        level = 'WARN' if self.clamp_warnings or any(clamped) else 'OK'
        text = '; '.join(self.clamp_warnings) or 'references within limits'
        now_ns = self.clock_ns if self.lockstep else self.get_clock().now().nanoseconds
        self.publish_diagnostics(self.pub_diag, now_ns, [
            DiagnosticRecord(self.diagnostic_name, level, text, self.get_fully_qualified_name(),
                             {'published': self.published})])


def main(args=None) -> None:
    main_for(AutopilotNode, 'tvc_autopilot', args)


if __name__ == '__main__':
    main()
