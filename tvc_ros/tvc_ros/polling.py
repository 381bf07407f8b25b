"""Subscriptions read by polling, for loops that run on their own timer.

rclpy's executors cost tens of microseconds to dispatch one message (a coroutine per message,
a wait set rebuilt per wake-up). A 1 kHz loop that only needs the newest sample, or a recorder
that takes thousands of messages a second, does better to take them itself: these subscriptions
live on a hidden helper node (its name starts with ``_``, so ``ros2 node list`` omits it) that no
executor spins, and the owner calls :meth:`PolledSubscription.take` from its timer.
"""

from __future__ import annotations

from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

__all__ = ['Poller', 'PolledSubscription']


class PolledSubscription:
    """A subscription whose messages are taken on demand."""

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile,
                 raw: bool = False) -> None:
        self.topic = topic
        self.msg_type = msg_type
        self.raw = raw
        self.sub = node.create_subscription(msg_type, topic, lambda *_: None, qos, raw=raw)

    def take(self) -> list[tuple[Any, dict]]:
        """Every queued message, oldest first, as (message or bytes, message info)."""
        out = []
        with self.sub.handle:
            while True:
                taken = self.sub.handle.take_message(self.msg_type, self.raw)
                if taken is None:
                    return out
                out.append(taken)

    def take_latest(self) -> tuple[Any, dict] | None:
        taken = self.take()
        return taken[-1] if taken else None


class Poller:
    """The hidden node that owns the polled subscriptions of ``owner``."""

    def __init__(self, owner: Node) -> None:
        self.node = rclpy.create_node(f'_{owner.get_name()}_poll', context=owner.context,
                                      namespace=owner.get_namespace(),
                                      start_parameter_services=False,
                                      enable_rosout=False)

    def subscribe(self, msg_type: Any, topic: str, qos: QoSProfile,
                  raw: bool = False) -> PolledSubscription:
        return PolledSubscription(self.node, msg_type, topic, qos, raw)

    def destroy(self) -> None:
        self.node.destroy_node()
