"""What the follower's zenoh rings hold, decoded: bytes in, typed messages out, each ring
drained by one generator the tick iterates. Nothing from the network raises: a payload
that does not decode is counted (``decode_error``; the first five and every 1000th
logged) and dropped, a message of the wrong kind for its key counted (``wrong_kind``).
With an :class:`~agent.runtime.impair.ImpairSpec` (``--impair``, the fault campaign) the
estimate samples go through seeded loss, delay and jitter before they are decoded
(``impair_lost`` counts the dropped ones)."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator, Mapping
from typing import Any

from agent.follower import NeighbourSample
from agent.leader_watch import LeaderWatch
from agent.runtime.endpoints import AgentEndpoints
from agent.runtime.impair import EstimateImpairment, ImpairSpec
from agent.runtime.tickprof import TickProfile
from agent.streams import beacon_is_duplicate
from gscommon.keys import agent_of_key
from gscommon.kinds import EventKind
from gscommon.wire import (
    Command,
    Estimate,
    Event,
    LeaderState,
    Swap,
    Telemetry,
    WireError,
    decode,
)

__all__ = ["Inbox"]

log = logging.getLogger("goalswap.agent")


class Inbox:
    def __init__(self, io: AgentEndpoints, agent_id: int, counters: Counter[str],
                 prof: TickProfile | None = None, impair: ImpairSpec | None = None) -> None:
        self.io, self.id, self.counters, self.prof = io, agent_id, counters, prof
        self.impair: EstimateImpairment[bytes] | None = (
            EstimateImpairment(impair) if impair is not None else None)
        if impair is not None:
            log.warning("received estimates impaired (--impair %s)", impair)

    def decode(self, payload: bytes) -> Any:
        try:
            return decode(payload)
        except WireError as exc:
            n = self.counters["decode_error"] = self.counters["decode_error"] + 1
            if n <= 5 or n % 1000 == 0:
                log.warning("dropped a bad payload (%s); %d so far", exc, n)
            return None

    def _decoded(self, sub: Any) -> Iterator[Any]:
        while (smp := sub.try_recv()) is not None:
            if (msg := self.decode(smp.payload.to_bytes())) is not None:
                yield msg

    def tokens(self) -> Iterator[tuple[str, int, bool]]:
        """(``"alive"`` | ``"ready"``, agent, up) of other agents' tokens, in arrival order
        per kind."""
        for kind, q in (("alive", self.io.membership), ("ready", self.io.readiness)):
            while q:
                agent, up = q.popleft()
                if agent != self.id:
                    yield kind, agent, up

    def telemetry(self) -> Iterator[Telemetry]:
        """Other agents' telemetry while subscribed (joining)."""
        sub = self.io.tel_sub
        if sub is None:
            return
        for msg in self._decoded(sub):
            if isinstance(msg, Telemetry) and msg.agent != self.id:
                yield msg
            elif not isinstance(msg, Telemetry):
                self.counters["wrong_kind"] += 1

    def leader_states(self) -> Iterator[LeaderState]:
        sub = self.io.leader_sub
        if sub is None:
            return
        for msg in self._decoded(sub):
            if isinstance(msg, LeaderState):
                yield msg
            else:
                self.counters["wrong_kind"] += 1

    def feed_leader_watch(self, watch: LeaderWatch, newest: LeaderState | None,
                          t: float) -> None:
        """Give ``watch`` the newest leader sample, the leader's token changes and its
        ``mission_start`` / ``mission_end`` events (nothing else on ``events/leader``)."""
        if newest is not None:
            watch.observe(newest.running, newest.stamp_us - newest.t_us)
        q = self.io.leader_liv
        while q:
            watch.token(q.popleft(), t)
        for msg in self._decoded(self.io.leader_ev_sub):
            if isinstance(msg, Event) and msg.kind == EventKind.MISSION_START:
                watch.mission_start(msg.t_us)
            elif isinstance(msg, Event) and msg.kind == EventKind.MISSION_END:
                watch.mission_end()

    def estimates(self, now_us: int, latest: Mapping[int, NeighbourSample],
                  period_us: int) -> Iterator[Estimate]:
        """The beacons of our cells, minus a control neighbour's while its ``ctl/<id>``
        delivers (agent/streams.py), then the control neighbours' ``ctl/<id>``."""
        ctl = self.io.ctl_subs
        for sub in self.io.cells.subs.values():
            while (smp := sub.try_recv()) is not None:
                sender = agent_of_key(str(smp.key_expr))
                got = latest.get(sender) if sender is not None and sender in ctl else None
                if beacon_is_duplicate(sender, ctl, got.rx_us if got is not None else None,
                                       now_us, period_us):
                    self.counters["beacon_of_ctl_neighbour"] += 1
                    continue
                yield from self._arrived(smp.payload.to_bytes(), now_us)
        for sub in ctl.values():
            while (smp := sub.try_recv()) is not None:
                yield from self._arrived(smp.payload.to_bytes(), now_us)
        if (imp := self.impair) is not None:
            for payload in imp.due(now_us):
                yield from self._estimate(payload)
            self.counters["impair_lost"] = imp.lost

    def _arrived(self, payload: bytes, now_us: int) -> Iterator[Estimate]:
        if self.impair is None:
            yield from self._estimate(payload)
        else:
            self.impair.admit(payload, now_us)

    def _estimate(self, payload: bytes) -> Iterator[Estimate]:
        if self.prof:
            self.prof.count("estimates")
        msg = self.decode(payload)
        if isinstance(msg, Estimate):
            yield msg
        elif msg is not None:
            self.counters["wrong_kind"] += 1

    def swaps(self) -> Iterator[Swap]:
        """Swap messages addressed to us (anything else on our key: ``wrong_kind``)."""
        for msg in self._decoded(self.io.swap_sub):
            if isinstance(msg, Swap) and msg.dst == self.id:
                yield msg
            else:
                self.counters["wrong_kind"] += 1

    def commands(self) -> Iterator[Command]:
        """Ground commands for every agent or for us."""
        for msg in self._decoded(self.io.cmd_sub):
            if isinstance(msg, Command) and msg.target in (0, self.id):
                yield msg
