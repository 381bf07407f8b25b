"""rclpy QoS profiles of the interface contract (tvc_core.interface describes them as data)."""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from tvc_core.interface import QosSpec, topic

__all__ = ['profile', 'topic_profile']


def profile(spec: QosSpec, depth: int | None = None) -> QoSProfile:
    """The rclpy QoSProfile of ``spec`` (optionally with another history depth)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if spec.history == 'keep_last' else HistoryPolicy.KEEP_ALL,
        depth=spec.depth if depth is None else depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def topic_profile(name: str, depth: int | None = None) -> QoSProfile:
    """The QoSProfile the contract gives topic ``name``."""
    return profile(topic(name).qos, depth)
