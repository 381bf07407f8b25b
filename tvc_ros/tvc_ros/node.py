"""What every tvc-hil node has: a session token, a way to finish, a cycle timer, its log of
core events, diagnostics, the count of what it published and a statistics file.

Every publisher on a loop topic counts the messages it publishes; the node says the counts on
``/diagnostics`` every :data:`~tvc_core.accounting.ACCOUNT_PERIOD_S` and once more as it stops,
after its reliable readers have acknowledged what it sent (tvc_core.senders: a bag's
shortfall per topic and writer).

Subclasses clean up in ``destroy_node()``, as rclpy nodes do; :func:`tvc_ros.runner.run` spins
a node until ``finished`` is done (a lockstep plant that ran its duration), SIGINT or SIGTERM.
"""

from __future__ import annotations

import gc
import json
import os
import time
from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future
from rclpy.timer import Timer

from tvc_core.authority import session_token
from tvc_core.interface import (DiagnosticRecord, DIAGNOSTICS_TOPIC, DRIVE_COMMANDER_TOPIC,
                                loop_topic_of)
from tvc_core.accounting import account_record, ACCOUNT_PERIOD_S
from tvc_core.timing import next_cycle_ns, sleep_until_ns

from .messages import diagnostic_array

__all__ = ['TvcNode', 'SHUTDOWN_ACK_TIMEOUT_S']

# how long a stopping node waits, in all, for its reliable readers to acknowledge what it sent
SHUTDOWN_ACK_TIMEOUT_S = 2.0


class TvcNode(Node):
    """A node of the suite.

    Attributes
    ----------
    finished : Future
        Set (to the exit status) when the node's work is done.
    token : str
        This run's identity of the node, in ``header.frame_id`` of what it sends on the loop.
    steady : Clock
        Monotonic clock of the node's timers (immune to wall-clock steps).
    """

    def __init__(self, name: str, **node_kwargs) -> None:
        self.published_by_topic: dict[str, int] = {}      # loop topic -> messages published
        # the scenario time 0 the node keeps, said with its counts (install_epoch_hook)
        self.scenario_epoch: Callable[[], int] | None = None
        self._pub_accounts = None
        super().__init__(name, **node_kwargs)
        self.finished = Future()
        self.token = session_token(self.get_fully_qualified_name())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.gc_pauses = _GcPauses()
        gc.callbacks.append(self.gc_pauses)
        self.create_timer(ACCOUNT_PERIOD_S, self.publish_accounts, clock=self.steady)

    def create_publisher(self, *args, **kwargs) -> Publisher:
        """rclpy's, and on a loop topic one whose ``publish`` counts what it publishes."""
        publisher = super().create_publisher(*args, **kwargs)
        topic = publisher.topic_name
        if loop_topic_of(topic) is not None:
            counts = self.published_by_topic
            counts.setdefault(topic, 0)
            publish = publisher.publish

            def counted(msg) -> None:
                publish(msg)
                counts[topic] += 1
            publisher.publish = counted
        return publisher

    def publish_accounts(self) -> None:
        """Say on /diagnostics how many messages the node has published per loop topic."""
        if not self.published_by_topic:
            return
        if self._pub_accounts is None:
            from diagnostic_msgs.msg import DiagnosticArray
            from .qos import topic_qos
            self._pub_accounts = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                       topic_qos(DIAGNOSTICS_TOPIC))
        now_ns = time.time_ns()
        epoch = self.scenario_epoch() if self.scenario_epoch is not None else None
        self._pub_accounts.publish(diagnostic_array(now_ns, [account_record(
            self.diagnostic_name, self.token, dict(self.published_by_topic), now_ns, epoch)]))

    def qualified_node_name(self, name: str) -> str:
        """``name`` as a fully qualified node name, resolved in this node's namespace
        ('' stays '')."""
        if not name or name.startswith('/'):
            return name
        return f'{self.get_namespace().rstrip("/")}/{name}'

    @property
    def diagnostic_name(self) -> str:
        """The node as the names of its diagnostic statuses give it: its name, qualified by its
        namespace when it has one ('tvc_plant', 'left/tvc_plant'), so that the statuses of two
        rigs on the one /diagnostics stay apart (the aggregator keys them by name)."""
        return self.get_fully_qualified_name().lstrip('/')

    def create_cycle_timer(self, period_s: float, phase_ns: int,
                           callback: Callable[[], None]) -> Timer:
        """A timer of ``period_s`` whose ticks fall ``phase_ns`` into each period of the wall
        clock counted from 1970, as the devices on a field bus with a distributed clock keep a
        common cycle; returns once the first cycle instant is reached."""
        period_ns = int(round(period_s * 1e9))
        sleep_until_ns(next_cycle_ns(time.time_ns(), period_ns, phase_ns))
        return self.create_timer(period_s, callback, clock=self.steady)

    def log_events(self, events: list[tuple[str, str]]) -> None:
        """Log what the core decided (state changes, refusals), then forget it."""
        logger = self.get_logger()
        for level, text in events:      # one call site per severity: rclpy insists
            if level == 'ERROR':
                logger.error(text)
            elif level == 'WARN':
                logger.warning(text)
            else:
                logger.info(text)
        events.clear()

    def publish_diagnostics(self, publisher: Publisher, stamp_ns: int,
                            records: list[DiagnosticRecord]) -> None:
        publisher.publish(diagnostic_array(stamp_ns, records))

    def publish_commander(self, bound: str) -> None:
        """A drive's latched ``/tvc/drive/commander``: the controller it obeys, on change."""
        if not hasattr(self, '_pub_commander'):
            from std_msgs.msg import String
            from .qos import topic_qos
            self._commander_msg = String
            self._pub_commander = self.create_publisher(String, DRIVE_COMMANDER_TOPIC[1:],
                                                        topic_qos(DRIVE_COMMANDER_TOPIC))
            self._commander_published = None
        if bound != self._commander_published:
            self._pub_commander.publish(self._commander_msg(data=bound))
            self._commander_published = bound

    def write_stats(self, path: str, report: dict) -> None:
        """Write ``report`` as JSON to ``path`` (atomically, so a reader never sees half of
        it); a write that fails is logged, never raised: statistics must not crash a node."""
        if not path:
            return
        tmp = f'{path}.tmp'
        try:
            with open(tmp, 'w', encoding='utf-8') as f:
                json.dump({'node': self.get_name(), 'cpu_s': time.process_time(),
                           'gc': self.gc_pauses.report(), **report}, f, indent=2)
            os.replace(tmp, path)
        except OSError as exc:
            self.get_logger().error(f'statistics not written to {path}: {exc.strerror or exc}')
            try:
                os.unlink(tmp)
            except OSError:
                pass

    def destroy_node(self) -> None:
        """Wait for the reliable readers to acknowledge what the node published (within
        :data:`SHUTDOWN_ACK_TIMEOUT_S` in all), then destroy it. A sample not yet acknowledged
        (a recorder busy at the end of a run) is still in its writer's history, to be repaired
        from there; destroying the writer loses it, and its reader sees no gap to count."""
        unacknowledged = self.wait_for_acknowledgements(SHUTDOWN_ACK_TIMEOUT_S)
        self.publish_accounts()             # the last count, once the samples are delivered
        if self._pub_accounts is not None:
            self._pub_accounts.wait_for_all_acked(Duration(seconds=0.5))
        if unacknowledged:
            self.get_logger().warning(
                f'stopping with samples not acknowledged after {SHUTDOWN_ACK_TIMEOUT_S:g} s on '
                f'{", ".join(unacknowledged)}: a reader (the recorder?) may miss the last of them')
        super().destroy_node()

    def wait_for_acknowledgements(self, timeout_s: float) -> list[str]:
        """Wait until every reliable reader has acknowledged every sample of this node's
        publishers, for at most ``timeout_s`` in all; the topics still waiting."""
        deadline = time.monotonic() + timeout_s
        waiting = []
        for publisher in list(self.publishers):
            left_s = max(0.0, deadline - time.monotonic())
            if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left_s * 1e9))):
                waiting.append(publisher.topic_name)
        return waiting


class _GcPauses:
    """The garbage collector's pauses of the node's process, by generation (a gc callback): a
    collection stops every Python thread, the loop's included."""

    def __init__(self) -> None:
        self.count = [0, 0, 0]
        self.max_us = [0.0, 0.0, 0.0]
        self.total_us = [0.0, 0.0, 0.0]
        self._start = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == 'start':
            self._start = time.perf_counter()
            return
        us = (time.perf_counter() - self._start) * 1e6
        g = info['generation']
        self.count[g] += 1
        self.total_us[g] += us
        self.max_us[g] = max(self.max_us[g], us)

    def report(self) -> dict:
        return {'collections': self.count, 'max_pause_us': [round(v, 1) for v in self.max_us],
                'total_pause_us': [round(v, 1) for v in self.total_us]}
