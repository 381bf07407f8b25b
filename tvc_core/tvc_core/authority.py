"""Who may steer whom: each loop input is obeyed from one bound source only.

A drive obeys one master, a controller one autopilot and one drive. Every message on the loop's
topics carries its sender's identity in ``header.frame_id``: a *session token*
``<node's fully qualified name>#<16 hex digits>``, drawn anew at each start of the sender
(:func:`session_token`). A receiver binds to the first well-formed token it is given (of a
named node only, if one is configured) and from then on refuses every other sender, counting
each by its token, until the bound one has been silent for ``release_after_s``: then the input
is free again, and the next sender binds (a restarted controller takes over a drive whose
watchdog has long disabled the torque).

Why a token in the message and not the middleware's identity: rclpy 7.1 (Jazzy) gives a
subscriber no publisher GID in the message info (only timestamps and sequence numbers), a
service no client identity in the request header, and a publisher no GID of its own, so there
is no per-message identity to bind to. A token cannot stop a forger who copies it from the
topic (nothing without DDS Security can; docs/safety.md, "Security posture"), but it stops every
accident a shared bench has: a second controller someone forgot to stop, a script publishing on
the wrong topic, a replayed bag.
"""

from __future__ import annotations

import re
import secrets

__all__ = ['session_token', 'token_node', 'is_token', 'SourceBinding']

_TOKEN = re.compile(r'^/[^#\s]*#[0-9a-f]{16}$')


def session_token(node_fqn: str) -> str:
    """A fresh identity for a sender named ``node_fqn`` (``/ns/name``)."""
    return f'{node_fqn}#{secrets.token_hex(8)}'


def is_token(text: str) -> bool:
    return bool(_TOKEN.match(text))


def token_node(token: str) -> str:
    """The node name a token claims ('' for no token)."""
    return token.partition('#')[0] if is_token(token) else ''


class SourceBinding:
    """The one source a receiver obeys on an input.

    Parameters
    ----------
    what : str
        The input, for messages ('torque commands', 'references', 'sensor samples').
    release_after_s : float
        The bound source is dropped after this long without a message from it [s].
    expected_node : str, optional
        Bind only to tokens of this node (fully qualified name); '' binds to the first sender.
    """

    def __init__(self, what: str, release_after_s: float, expected_node: str = '') -> None:
        self.what = what
        self.release_after_s = release_after_s
        self.expected_node = expected_node
        self.bound = ''                  # the token obeyed, '' while free
        self.bound_since_s: float | None = None
        self.last_heard_s: float | None = None
        self.refused: dict[str, int] = {}    # token ('' = none) -> messages refused
        self.last_refused: tuple[str, float] | None = None
        self.bindings = 0
        self.obeyed: list[str] = []          # every token bound so far, in order

    def release(self) -> None:
        self.bound = ''
        self.bound_since_s = self.last_heard_s = None

    def expire(self, now_s: float) -> bool:
        """Drop a bound source silent for ``release_after_s``; True if one was dropped."""
        if self.bound and now_s - self.last_heard_s > self.release_after_s:
            self.release()
            return True
        return False

    def check(self, token: str, now_s: float) -> str:
        """'' if a message from ``token`` may be obeyed (its sender is bound, or the input is
        free and the token acceptable), else why not; a refusal is counted against the token.
        Call :meth:`accept` once the message has passed its other checks."""
        self.expire(now_s)
        if token and token == self.bound:
            return ''
        if not self.bound and is_token(token) and (
                not self.expected_node or token_node(token) == self.expected_node):
            return ''
        self.refused[token] = self.refused.get(token, 0) + 1
        self.last_refused = (token, now_s)
        if not token:
            return f'{self.what} without a sender identity (header.frame_id) refused'
        if not is_token(token):
            return f'{self.what} from {token[:80]!r} refused: not a session token'
        if not self.bound:
            return (f'{self.what} from {token} refused: only {self.expected_node} is '
                    'trusted here')
        return f'{self.what} from {token} refused: bound to {self.bound}'

    def accept(self, token: str, now_s: float) -> None:
        """A message from ``token`` (which :meth:`check` passed) is obeyed: bind if free."""
        if token != self.bound:
            self.bound, self.bound_since_s = token, now_s
            self.bindings += 1
            if token not in self.obeyed:
                self.obeyed.append(token)
        self.last_heard_s = now_s

    def intruders(self, since_s: float | None = None) -> list[tuple[str, int]]:
        """Refused senders and how many of their messages were refused, most first."""
        if since_s is not None and (self.last_refused is None or self.last_refused[1] < since_s):
            return []
        return sorted(self.refused.items(), key=lambda kv: -kv[1])
