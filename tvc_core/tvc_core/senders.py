"""Who wrote a bag's loop topics, and whether all they sent is in it.

Senders: every sender that is not the rig's own, named and counted.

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

Accounting: every node of the suite counts, per loop topic it writes, the messages it published,
and says so on ``/diagnostics`` every second and once more as it stops
(:func:`tvc_core.accounting.account_record`,
a status named ``<node>: published`` whose hardware id is the node's session token), so a
recorded run carries what each writer sent beside what the recorder received.
:func:`shortfalls` compares them: between the first count given after the recorder's first
message of that writer (what a writer published before the recorder had subscribed is not the
recorder's to miss) and the writer's last count, the bag must hold every message the writer
counted. A shortfall makes the bag *incomplete*, named per topic and writer. A reliable sample a
writer never delivered (to a reader stopped for a while, or not yet acknowledged when the
writer went) shows as one, though no gap of sequence numbers does.

A bag of ``tvc sim`` is written by the simulation alone and carries no identities: it is not
checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .authority import token_node
from .bag import BagError, BagReader
from .cdr import CdrError, peek_header
from .accounting import ACCOUNT_STATUS, COUNTED_AT, SCENARIO_EPOCH
from .interface import DIAGNOSTICS_TOPIC, loop_topic_of

__all__ = ['TopicSenders', 'topic_senders', 'sender_warnings', 'bag_sender_warnings',
           'UNREADABLE', 'Shortfall', 'shortfalls', 'shortfall_warnings']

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
    return _read_senders(reader, namespace)[0]


def _read_senders(reader: BagReader, namespace: str | None
                  ) -> tuple[list[TopicSenders], dict[tuple[str, str], list[int]]]:
    """:func:`topic_senders`, and the publish times of the messages of each (topic, token)."""
    times: dict[tuple[str, str], list[int]] = {}
    found: dict[str, tuple[tuple[str, ...], dict[str, int]]] = {}
    for t in reader.topics:
        of = loop_topic_of(t.name)
        if of is not None and t.name not in found and (
                namespace is None or of[0] == namespace.rstrip('/')):
            ns, spec = of
            found[t.name] = (tuple(f'{ns}/{w}' for w in spec.writers), {})
    if not found:
        return [], times
    for m in reader.messages(list(found)):
        try:
            token = peek_header(m.data)[1]
        except CdrError:
            token = UNREADABLE
        counts = found[m.topic][1]
        counts[token] = counts.get(token, 0) + 1
        times.setdefault((m.topic, token), []).append(m.publish_time_ns)
    out = []
    for name, (own_nodes, counts) in found.items():
        own = {k: n for k, n in counts.items() if k != UNREADABLE and token_node(k) in own_nodes}
        out.append(TopicSenders(name, own_nodes, own,
                                {k: n for k, n in counts.items() if k not in own}))
    return out, times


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


def bag_sender_warnings(reader: BagReader, source: str, namespace: str | None = None,
                        epoch_ns: int = 0) -> list[str]:
    """:func:`sender_warnings` and :func:`shortfall_warnings` of a bag recorded by ``source``
    (custom data 'source'), and with the record's scenario time 0 (``epoch_ns``, 0: none) a
    line for each node of the rig whose counts say it kept another; none for a bag of
    ``tvc sim``, which carries no identities."""
    if source == 'tvc sim':
        return []
    senders, times = _read_senders(reader, namespace)
    epochs: dict[str, tuple[int, str, int]] = {}
    try:
        accounts = _accounts(reader, epochs)     # one pass over /diagnostics serves both
        missing = shortfall_warnings(_shortfalls(accounts, times))
    except BagError as exc:
        return sender_warnings(senders) + [
            f'what the writers published cannot be read from {DIAGNOSTICS_TOPIC}: {exc}']
    moved = _epoch_warnings(epochs, epoch_ns, namespace or '') if epoch_ns else []
    return sender_warnings(senders) + missing + moved


@dataclass(frozen=True)
class Shortfall:
    """Messages a writer published on a topic that the bag does not hold."""

    topic: str
    token: str               # the writer's session token
    published: int           # what it counted between its first usable count and its last
    recorded: int            # of those, in the bag
    from_ns: int             # the first usable count's time (wall clock)
    to_ns: int               # the last count's time

    @property
    def missing(self) -> int:
        return self.published - self.recorded


def _accounts(reader: BagReader, epochs: dict[str, tuple[int, str, int]] | None = None
              ) -> dict[str, list[tuple[int, dict[str, int]]]]:
    """token -> its (counted_at_ns, {topic: published}) in time order, from /diagnostics;
    into ``epochs`` token -> (counted_at_ns, status name, scenario time 0) of its last count."""
    if not any(t.name == DIAGNOSTICS_TOPIC for t in reader.topics):
        return {}
    out: dict[str, list[tuple[int, dict[str, int]]]] = {}
    for m in reader.decoded(DIAGNOSTICS_TOPIC):
        for status in m.message.status:
            if not status.name.endswith(ACCOUNT_STATUS):
                continue
            values = {kv.key: kv.value for kv in status.values}
            try:
                at = int(values.pop(COUNTED_AT))
                epoch = values.pop(SCENARIO_EPOCH, None)
                counts = {k: int(v) for k, v in values.items()}
                epoch = None if epoch is None else int(epoch)
            except (KeyError, ValueError):
                continue
            out.setdefault(status.hardware_id, []).append((at, counts))
            if epochs is not None and epoch is not None and \
                    at >= epochs.get(status.hardware_id, (at,))[0]:
                epochs[status.hardware_id] = (at, status.name[:-len(ACCOUNT_STATUS)], epoch)
    for counts in out.values():
        counts.sort(key=lambda c: c[0])
    return out


def _epoch_warnings(epochs: dict[str, tuple[int, str, int]], epoch_ns: int,
                    namespace: str) -> list[str]:
    """One line for each node of the rig in ``namespace`` whose last count (``epochs``, from
    :func:`_accounts`) says it kept another scenario time 0 than the bag's record
    (``epoch_ns``): its time 0 was moved by someone other than the run."""
    rig = namespace.strip('/')
    return [f"{node}'s scenario time 0 is {(kept - epoch_ns) * 1e-9:+.3f} s from the bag's: "
            f'its epoch_ns was changed other than by the run (the figures on scenario time do '
            f'not hold for it)'
            for _, node, kept in sorted(epochs.values(), key=lambda e: e[1])
            if kept != epoch_ns and (node.rpartition('/')[0] == rig)]


def _shortfalls(accounts: dict[str, list[tuple[int, dict[str, int]]]],
                times: dict[tuple[str, str], list[int]]) -> list[Shortfall]:
    out = []
    for token, counts in accounts.items():
        for topic in sorted({t for _, c in counts for t in c}):
            sent = np.sort(np.array(times.get((topic, token), []), dtype=np.int64))
            if not len(sent):
                continue            # not recorded at all (not selected, or not a loop topic)
            usable = [(at, c[topic]) for at, c in counts if topic in c and at > sent[0]]
            if len(usable) < 2:
                continue
            (t0, n0), (t1, n1) = usable[0], usable[-1]
            recorded = int(np.searchsorted(sent, t1, side='right')
                           - np.searchsorted(sent, t0, side='right'))
            if n1 - n0 > recorded:
                out.append(Shortfall(topic, token, n1 - n0, recorded, t0, t1))
    return out


def shortfalls(reader: BagReader, namespace: str | None = None) -> list[Shortfall]:
    """What each writer of a loop topic counted as published and the bag does not hold (see
    the module's docstring); [] when the bag holds every message, or no counts."""
    return _shortfalls(_accounts(reader), _read_senders(reader, namespace)[1])


def shortfall_warnings(found: list[Shortfall]) -> list[str]:
    """One line per topic and writer with a shortfall: the bag is incomplete."""
    return [f'the bag is incomplete: {s.topic} misses {s.missing} of the {s.published} '
            f'messages {s.token} published over {(s.to_ns - s.from_ns) * 1e-9:.1f} s'
            for s in found]
