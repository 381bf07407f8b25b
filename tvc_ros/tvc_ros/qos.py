"""QoS between the contract's description (tvc_core.interface.QosSpec) and rclpy, both ways.

The one place a QoS profile is converted: the nodes build their publishers and subscriptions
from the contract (:func:`topic_qos`), the recorder describes what publishers offer
(:func:`spec_of`) and subscribes with what all of them serve, and ``tvc replay`` republishes
with the strongest profile a bag recorded (:func:`serving_all`).
"""

from __future__ import annotations

from typing import Iterable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from tvc_core.interface import LOCKSTEP_DEPTH, QosSpec, RELIABLE, topic

__all__ = ['qos_profile', 'topic_qos', 'loop_topic_qos', 'spec_of', 'accepting_all',
           'serving_all']


def qos_profile(spec: QosSpec, depth: int | None = None) -> QoSProfile:
    """The rclpy QoSProfile of ``spec`` (optionally with another history depth)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if spec.history == 'keep_last' else HistoryPolicy.KEEP_ALL,
        depth=spec.depth if depth is None else depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def topic_qos(name: str, depth: int | None = None) -> QoSProfile:
    """The QoSProfile the contract gives topic ``name``."""
    return qos_profile(topic(name).qos, depth)


def loop_topic_qos(name: str, lockstep: bool) -> QoSProfile:
    """A loop topic's QoS: the contract's in realtime; in lockstep every step is a message
    that must not be lost, so every loop topic is reliable with the lockstep history."""
    return qos_profile(RELIABLE, LOCKSTEP_DEPTH) if lockstep else topic_qos(name)


def spec_of(profile: QoSProfile) -> QosSpec:
    """The QosSpec of an rclpy profile (what a publisher offers, as the bags record it)."""
    return QosSpec(
        reliability='reliable' if profile.reliability == ReliabilityPolicy.RELIABLE
        else 'best_effort',
        durability='transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else 'volatile',
        depth=max(1, int(profile.depth)),
        history='keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last')


def accepting_all(offered: Iterable[QosSpec], depth: int) -> QoSProfile:
    """A subscription every one of these publishers serves: reliable only if all are,
    transient-local likewise, with a ``depth``-deep history (a recorder's)."""
    offered = list(offered)
    reliable = bool(offered) and all(q.reliability == 'reliable' for q in offered)
    latched = bool(offered) and all(q.durability == 'transient_local' for q in offered)
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def serving_all(offered: Iterable[QosSpec]) -> QoSProfile:
    """A publisher that serves every subscriber any of these recorded publishers did: the
    strongest reliability and durability among them (a reliable publisher serves best-effort
    subscribers too, a transient-local one volatile ones), the deepest history (at least 10).
    A reliable topic keeps everything until acknowledged: a sample the transport drops is
    repaired from the history, which a keep-last history shorter than the heartbeat period
    would already have let go."""
    offered = list(offered)
    reliable = not offered or any(q.reliability == 'reliable' for q in offered)
    latched = any(q.durability == 'transient_local' for q in offered)
    depth = max([10] + [q.depth for q in offered])
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
