"""Who is present, from the liveliness tokens every follower holds (issue 10): ``alive/<id>``
(its process runs: the router drops the token when the session closes, at once for a killed
process, after the session's lease for a hung one) and ``ready/<id>`` (its vehicle is in
OFFBOARD and it holds a slot: agent/placement.py). An agent is present while it holds both;
an absent agent holds no slot in the slot view (agent/core/slots.py ``set_present``): its
neighbours drop it from their control sets at once and its slot may be refilled. Pure: the
tokens arrive as (agent, up) pairs, the changes go out as (agent, present) pairs."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Presence"]


@dataclass
class Presence:
    """Token state of the other followers 1..``n`` (``me`` is not tracked)."""

    n: int
    me: int
    alive: set[int] = field(default_factory=set)
    ready: set[int] = field(default_factory=set)

    def present(self, agent: int) -> bool:
        return agent in self.alive and agent in self.ready

    def token(self, kind: str, agent: int, up: bool) -> tuple[int, bool] | None:
        """An ``alive`` or ``ready`` token of ``agent`` came (``up``) or went: the agent's new
        presence when it changed, else None (our own, unknown ids and kinds: None)."""
        if agent == self.me or not 1 <= agent <= self.n or kind not in ("alive", "ready"):
            return None
        before = self.present(agent)
        tokens = self.alive if kind == "alive" else self.ready
        if up:
            tokens.add(agent)
        else:
            tokens.discard(agent)
        now = self.present(agent)
        return (agent, now) if now != before else None

    def everyone(self) -> list[tuple[int, bool]]:
        """(agent, present) of every other agent 1..n (to initialise a slot view)."""
        return [(a, self.present(a)) for a in range(1, self.n + 1) if a != self.me]
