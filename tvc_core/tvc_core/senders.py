"""Who wrote a bag's loop topics: every sender that is not the rig's own, named and counted.

Every message on the loop's topics carries its sender's session token in ``header.frame_id``
(:mod:`tvc_core.authority`). The rig's own senders on a topic are the sessions of the nodes the
interface contract names as that topic's writers (:attr:`tvc_core.interface.TopicSpec.writers`),
in the rig's namespace: ``/left/tvc_controller#...`` on ``/left/tvc/motor/torque_command``. A
recorder records whatever is published on a topic, so a bag can hold another sender's messages
beside the rig's (a script on the wrong domain, another host, a controller someone forgot to
stop); the receivers refuse them, the bag keeps them. :func:`sender_warnings` says so, per topic
and sender, so that no analysis of the bag takes them for the rig's.

Two sessions of one of the rig's own nodes on a topic are named too: a node restarted during
the run, or a second instance under the same name (only the first is what the receivers bound
to). A forger who copies a token is not told apart (nothing without DDS Security can:
docs/safety.md).

A bag of ``tvc sim`` is written by the simulation alone and carries no identities: it is not
checked.
"""

from __future__ import annotations

from dataclasses import dataclass

from .authority import token_node
from .bag import BagReader
from .cdr import CdrError, peek_header
from .interface import loop_topic_of

__all__ = ['TopicSenders', 'topic_senders', 'sender_warnings', 'bag_sender_warnings', 'UNREADABLE']

# the sender of a message whose header does not decode
UNREADABLE = '<header unreadable>'


@dataclass(frozen=True)
class TopicSenders:
    """The senders of one loop topic of a bag, by session token, with their message counts."""

    topic: str
    own_nodes: tuple[str, ...]        # the fully qualified names of the rig's writers
    own: dict[str, int]               # token -> messages, sessions of the rig's writers
    foreign: dict[str, int]           # token ('' = none) -> messages, everyone else


def _describe(token: str) -> str:
    if token == UNREADABLE:
        return 'senders whose header does not decode'
    return token or 'a sender with no identity'


def topic_senders(reader: BagReader, namespace: str | None = None) -> list[TopicSenders]:
    """The senders of every loop topic in the bag of ``reader`` (of the rig in ``namespace``
    only, when given: '' or '/left'), in the bag's topic order."""
    found: dict[str, tuple[tuple[str, ...], dict[str, int]]] = {}
    for t in reader.topics:
        of = loop_topic_of(t.name)
        if of is not None and t.name not in found and (
                namespace is None or of[0] == namespace.rstrip('/')):
            ns, spec = of
            found[t.name] = (tuple(f'{ns}/{w}' for w in spec.writers), {})
    if not found:
        return []
    for m in reader.messages(list(found)):
        try:
            token = peek_header(m.data)[1]
        except CdrError:
            token = UNREADABLE
        counts = found[m.topic][1]
        counts[token] = counts.get(token, 0) + 1
    out = []
    for name, (own_nodes, counts) in found.items():
        own = {k: n for k, n in counts.items() if k != UNREADABLE and token_node(k) in own_nodes}
        out.append(TopicSenders(name, own_nodes, own,
                                {k: n for k, n in counts.items() if k not in own}))
    return out


def sender_warnings(senders: list[TopicSenders]) -> list[str]:
    """One line per topic that holds messages of someone other than the rig (each sender with
    its count, most first), and per topic written by more than one session of a rig's node."""
    out = []
    for s in senders:
        if s.foreign:
            who = ', '.join(f'{n} from {_describe(k)}' for k, n in
                            sorted(s.foreign.items(), key=lambda kv: -kv[1]))
            out.append(f'{s.topic}: the bag holds {sum(s.foreign.values())} messages that are '
                       f'not the rig\'s ({" or ".join(s.own_nodes)}): {who}')
        by_node: dict[str, list[tuple[str, int]]] = {}
        for token, n in s.own.items():
            by_node.setdefault(token_node(token), []).append((token, n))
        for node, sessions in by_node.items():
            if len(sessions) > 1:
                out.append(f'{s.topic}: written by {len(sessions)} sessions of {node} (a node '
                           'restarted during the run, or a second one under that name): '
                           + ', '.join(f'{n} from {k}' for k, n in sessions))
    return out


def bag_sender_warnings(reader: BagReader, source: str, namespace: str | None = None
                        ) -> list[str]:
    """:func:`sender_warnings` of a bag recorded by ``source`` (custom data 'source'); none for
    a bag of ``tvc sim``, which carries no identities."""
    return [] if source == 'tvc sim' else sender_warnings(topic_senders(reader, namespace))
