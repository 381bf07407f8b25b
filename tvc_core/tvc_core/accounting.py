"""What a node says it published: the status of its counts per loop topic on /diagnostics.

Every node of the suite counts, per loop topic it writes, the messages it published and says so
every :data:`ACCOUNT_PERIOD_S` and once more as it stops; :mod:`tvc_core.senders` compares the
counts with what a bag holds. (Apart from tvc_core.senders, which reads bags: a node imports
this at start-up.)
"""

from __future__ import annotations

from .interface import DiagnosticRecord

__all__ = ['account_record', 'ACCOUNT_STATUS', 'ACCOUNT_PERIOD_S', 'COUNTED_AT',
           'SCENARIO_EPOCH']

# the name of a node's accounting status is '<node>: published'
ACCOUNT_STATUS = ': published'
ACCOUNT_PERIOD_S = 1.0          # how often a node says what it published [s]
COUNTED_AT = 'counted_at_ns'    # the key of the time of the counts
# the key of the scenario time 0 a realtime node keeps (plant, autopilot), beside its counts
SCENARIO_EPOCH = 'scenario_epoch_ns'


def account_record(node: str, token: str, published: dict[str, int],
                   counted_at_ns: int, epoch_ns: int | None = None) -> DiagnosticRecord:
    """The status in which node ``node`` (its diagnostic name) of session ``token`` says how
    many messages it had published on each loop topic at ``counted_at_ns`` (the wall clock, as
    the DDS source timestamps a recorder keeps as publish times), and the scenario time 0 it
    keeps (``epoch_ns``), if it keeps one."""
    total = sum(published.values())
    epoch = {} if epoch_ns is None else {SCENARIO_EPOCH: epoch_ns}
    return DiagnosticRecord(f'{node}{ACCOUNT_STATUS}', 'OK',
                            f'{total} messages published on {len(published)} loop topics',
                            token, {COUNTED_AT: counted_at_ns, **epoch, **published})
