"""A follower refuses to start while another process holds its id (``alive/<id>``).

Two followers with one id would fly two vehicles on one slot and publish on one set of keys
(their samples interleave; every neighbour then sees a sender that jumps between two
vehicles). QGroundControl warns of duplicate MAVLink system ids; a follower does better:
before it declares anything or publishes anything it asks the router which sessions hold
``alive/<id>`` (a liveliness query) and, while one does, refuses with exit status 2.

A restarted follower must not be refused by its dead predecessor's token. The router drops a
token with the session that declared it: at once when that process died and its TCP
connection closed (``kill -9`` on the same host: measured in docs/deployment.md, "Duplicate
ids"), and after the session's lease when it hung or its host went away (the agent announces
``LEASE_MS``). So a token that is seen is asked for again every ``POLL_S`` for up to the lease
plus a margin (:data:`WAIT_S`); only a token still held after that is a live duplicate.

The decision is :class:`DuplicateCheck` (time passed in); :func:`refuse_duplicate` runs it
over a zenoh session."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from gscommon.errors import GoalswapError

__all__ = ["POLL_S", "DuplicateAgent", "DuplicateCheck", "alive_holders", "refuse_duplicate",
           "wait_s_for"]

POLL_S = 0.25  # between two queries while a token is seen
MARGIN_S = 1.0  # beyond the lease: the router's lease check runs every lease / 4 or so
QUERY_TIMEOUT_S = 1.0  # one liveliness query (the router answers at once from its table)

log = logging.getLogger("goalswap.agent")


class DuplicateAgent(GoalswapError):
    """Another process holds this follower's ``alive/<id>`` token."""

    def __init__(self, agent: int, keys: Sequence[str], waited_s: float) -> None:
        self.agent, self.keys, self.waited_s = agent, tuple(keys), waited_s
        super().__init__(
            f"agent {agent} is already alive ({', '.join(self.keys)}); refusing (another "
            f"`goalswap agent --id {agent}` runs on this swarm: its token was still held "
            f"after {waited_s:.1f} s; stop it first, or pick the id it should have)")


def wait_s_for(lease_ms: int) -> float:
    """How long a seen token may take to go if its holder is dead: the lease plus a margin."""
    return lease_ms / 1000.0 + MARGIN_S


@dataclass
class DuplicateCheck:
    """Query results in, a verdict out. ``step(t, holders)`` with the key expressions a
    query returned at time ``t`` [s]: ``"go"`` (nobody holds the id), ``"wait"`` (held, but
    a dead holder's token may still be on its way out) or ``"refuse"`` (held for longer than
    ``wait_s`` since the first query)."""

    agent: int
    wait_s: float
    t0: float | None = None
    holders: list[str] = field(default_factory=list)

    def step(self, t: float, holders: Sequence[str]) -> str:
        if self.t0 is None:
            self.t0 = t
        self.holders = sorted(set(holders))
        if not self.holders:
            return "go"
        return "refuse" if t - self.t0 >= self.wait_s else "wait"

    def error(self, t: float) -> DuplicateAgent:
        return DuplicateAgent(self.agent, self.holders, t - (self.t0 or t))


def alive_holders(session: Any, key: str, timeout_s: float = QUERY_TIMEOUT_S) -> list[str]:
    """The key expressions of the liveliness tokens matching ``key`` (one query; zenoh's
    error replies, e.g. an access-control denial, count as none)."""
    out = []
    for reply in session.liveliness().get(key, timeout=timeout_s):
        ok = getattr(reply, "ok", None)
        if ok is not None:
            out.append(str(ok.key_expr))
    return out


def refuse_duplicate(query: Callable[[], list[str]], agent: int, wait_s: float,
                     clock: Callable[[], float] = time.monotonic,
                     sleep: Callable[[float], None] = time.sleep) -> float:
    """Raise :class:`DuplicateAgent` if ``query()`` (the holders of ``alive/<agent>``) still
    finds one after ``wait_s``; return the seconds waited (0 when nobody held it)."""
    check = DuplicateCheck(agent, wait_s)
    said = False
    while True:
        t = clock()
        verdict = check.step(t, query())
        if verdict == "go":
            return t - (check.t0 or t)
        if verdict == "refuse":
            raise check.error(t)
        if not said:
            log.warning("agent %d: %s is held; waiting up to %.1f s for it to go (a "
                        "predecessor whose session is ending), else refusing", agent,
                        ", ".join(check.holders), wait_s)
            said = True
        sleep(POLL_S)
