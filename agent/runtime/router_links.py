"""Whether this router's links to other routers pass data: the decisions of
``goalswap router``'s link check (the I/O is in agent/runtime/router.py).

Theory of operation. Every router holds a liveliness token ``gs-link/<swarm>/<its zid>``
(gscommon/secure.router_link_key) and watches the others'. A token travels as every sample
of the swarm does: through both routers' TLS, user/password and access rules. So a router
linked with another (zenoh shows the transport) that has not seen that router's token after
``grace_s`` has a link that is up but refused: the other router's access rules (or its own)
deny this link, or the other one is not a goalswap router of the same swarm. Without this a
link that is ESTABLISHED and passes nothing is silent: zenoh logs ACL denials at trace level
only. And a ``--connect`` endpoint with no link after ``grace_s`` is unreached (nothing
listens there, TLS failed, or the password was refused; the router keeps retrying).

Pure: the caller passes the time, the links zenoh reports and the tokens seen; :meth:`update`
returns what changed, each at most once until the state changes again (no repeated lines).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

__all__ = ["GRACE_S", "LinkReport", "LinkWatch", "PeerLink"]

# how long a link may be up without the other router's token, or a --connect endpoint
# without a link, before it is reported: the token came within the first 1 s check in the
# tests (tests/secure/test_router_link.py), and zenoh retries a failed connect by itself
GRACE_S = 5.0

ReportKind = Literal["unreached", "refused", "passes"]


@dataclass(frozen=True)
class PeerLink:
    """One link to another router as zenoh reports it: its zid and the far end's address
    (``link.dst``: the dialled endpoint, or the other router's source address when it
    dialled us)."""

    zid: str
    dst: str


@dataclass(frozen=True)
class LinkReport:
    """Something to tell the user. ``endpoint``: the ``--connect`` endpoint this is about
    (or the far end's address for a link the other router dialled); ``zid`` the other
    router's, when there is a link; ``outbound``: this router dialled it."""

    kind: ReportKind
    endpoint: str
    zid: str | None
    outbound: bool


class LinkWatch:
    """The link check's state: since when each ``--connect`` endpoint has been without a
    link, since when each linked router has been silent, and what was reported."""

    def __init__(self, connect: Sequence[tuple[str, Iterable[str]]], now_s: float,
                 grace_s: float = GRACE_S) -> None:
        """``connect``: each ``--connect`` endpoint with the ``proto/addr:port`` strings a
        link to it may show as its ``dst`` (the endpoint with its host resolved)."""
        self.grace_s = grace_s
        self._aliases = {ep: frozenset([ep, *al]) for ep, al in connect}
        self._unlinked_since: dict[str, float] = {ep: now_s for ep in self._aliases}
        self._linked_since: dict[str, float] = {}
        self._reported: dict[str, ReportKind] = {}  # endpoint or zid -> last report

    def _endpoint_of(self, link: PeerLink) -> str | None:
        for ep, al in self._aliases.items():
            if link.dst in al:
                return ep
        return None

    def update(self, now_s: float, links: Sequence[PeerLink], seen: Iterable[str]
               ) -> list[LinkReport]:
        """The reports due at ``now_s`` given the router links up now and the zids whose
        link tokens are held now."""
        seen = set(seen)
        out: list[LinkReport] = []
        linked_eps = set()
        for link in links:
            ep = self._endpoint_of(link)
            if ep is not None:
                linked_eps.add(ep)
            since = self._linked_since.setdefault(link.zid, now_s)
            name, outbound = (ep, True) if ep is not None else (link.dst, False)
            last = self._reported.get(link.zid)
            if link.zid in seen:
                if last != "passes":
                    self._reported[link.zid] = "passes"
                    out.append(LinkReport("passes", name, link.zid, outbound))
            elif last == "passes":  # its token went while the link stayed: judge afresh
                self._linked_since[link.zid] = now_s
                self._reported.pop(link.zid)
            elif now_s - since >= self.grace_s and last != "refused":
                self._reported[link.zid] = "refused"
                out.append(LinkReport("refused", name, link.zid, outbound))
        up = {link.zid for link in links}
        for zid in [z for z in self._linked_since if z not in up]:
            del self._linked_since[zid]  # gone: judged afresh if it comes back
            self._reported.pop(zid, None)
        for ep in self._aliases:
            if ep in linked_eps:
                self._unlinked_since.pop(ep, None)
                self._reported.pop(ep, None)
                continue
            since = self._unlinked_since.setdefault(ep, now_s)
            if now_s - since >= self.grace_s and self._reported.get(ep) != "unreached":
                self._reported[ep] = "unreached"
                out.append(LinkReport("unreached", ep, None, True))
        return out
