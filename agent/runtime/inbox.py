"""What the follower's zenoh rings hold, decoded: bytes in, typed messages out, each ring
drained by one generator the tick iterates — the swap inbox and the ground commands
(callback subscribers, agent/runtime/endpoints.py ``Arrivals``) also by the handler their
arrival wakes, through the same checks. Nothing from the network raises: a payload
that does not decode is counted (``decode_error``; the first five and every 1000th
logged) and dropped, a message of the wrong kind for its key counted (``wrong_kind``).
A message whose claimed sender is not the one its key names (gscommon/binding.py) is
dropped and counted in the follower's faults (``sender_mismatch``), logged at most once per
sender per second and reported to ``report`` (an Event FAULT, same rate); a command whose
sequence number (the ground's wall clock, us) lies in our future is dropped (``future``).
With an :class:`~agent.runtime.impair.ImpairSpec` (``--impair``, the fault campaign) the
estimate samples go through seeded loss, delay and jitter before they are decoded
(``impair_lost`` counts the dropped ones)."""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from agent.follower import NeighbourSample
from agent.leader_watch import LeaderWatch
from agent.runtime.endpoints import AgentEndpoints
from agent.runtime.hops import HopStats, read_stamp
from agent.runtime.impair import EstimateImpairment, ImpairSpec
from agent.runtime.tickprof import TickProfile
from agent.streams import beacon_is_duplicate
from gscommon.binding import COMMAND_AHEAD_US, FaultGate, is_future, sender_mismatch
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


Report = Callable[[str, str], None]  # (key, reason) of a dropped forgery


class Inbox:
    """``faults``: the follower's fault counters (``sender_mismatch``, ``future``; default:
    ``counters``); ``report(key, reason)`` is called at most once per key per second for a
    sender mismatch; ``ahead_us``: how far in our future a command's stamp may lie;
    ``clock_s``: the time the report gate runs on; ``hops``: the swap messages' per-hop
    latencies (agent/runtime/hops.py), on the wall clock ``wall_us``."""

    def __init__(self, io: AgentEndpoints, agent_id: int, counters: Counter[str],
                 prof: TickProfile | None = None, impair: ImpairSpec | None = None, *,
                 faults: Counter[str] | None = None, report: Report | None = None,
                 ahead_us: int = COMMAND_AHEAD_US,
                 clock_s: Callable[[], float] | None = None,
                 wall_us: Callable[[], int] = lambda: time.time_ns() // 1000) -> None:
        self.io, self.id, self.counters, self.prof = io, agent_id, counters, prof
        self.hops = HopStats()
        self._wall_us = wall_us
        self.faults = counters if faults is None else faults
        self.root = io.keys.root
        self.report = report
        self.ahead_us = ahead_us
        self._gate = FaultGate(1.0)
        self._clock_s = clock_s
        self.impair: EstimateImpairment[tuple[str, bytes]] | None = (
            EstimateImpairment(impair) if impair is not None else None)
        if impair is not None:
            log.warning("received estimates impaired (--impair %s)", impair)

    def bound(self, key: str, msg: Any) -> bool:
        """Whether ``msg`` comes from the sender ``key`` names (else counted, and reported
        once per key per second)."""
        why = sender_mismatch(self.root, key, msg)
        if why is None:
            return True
        n = self.faults["sender_mismatch"] = self.faults["sender_mismatch"] + 1
        t = self._clock_s() if self._clock_s is not None else float(n)  # no clock: the count
        if self._gate.allow(key, t):
            log.warning("dropped a forged message: %s (%d so far)", why, n)
            if self.report is not None:
                self.report(key, why)
        return False

    def decode(self, payload: bytes) -> Any:
        try:
            return decode(payload)
        except WireError as exc:
            n = self.counters["decode_error"] = self.counters["decode_error"] + 1
            if n <= 5 or n % 1000 == 0:
                log.warning("dropped a bad payload (%s); %d so far", exc, n)
            return None

    def _decoded(self, sub: Any) -> Iterator[Any]:
        """Decoded messages of ``sub`` whose claimed sender matches their key."""
        while (smp := sub.try_recv()) is not None:
            if (msg := self.decode(smp.payload.to_bytes())) is not None and self.bound(
                    str(smp.key_expr), msg):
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
                yield from self._arrived(str(smp.key_expr), smp.payload.to_bytes(), now_us)
        for sub in ctl.values():
            while (smp := sub.try_recv()) is not None:
                yield from self._arrived(str(smp.key_expr), smp.payload.to_bytes(), now_us)
        if (imp := self.impair) is not None:
            for key, payload in imp.due(now_us):
                yield from self._estimate(key, payload)
            self.counters["impair_lost"] = imp.lost

    def _arrived(self, key: str, payload: bytes, now_us: int) -> Iterator[Estimate]:
        if self.impair is None:
            yield from self._estimate(key, payload)
        else:
            self.impair.admit((key, payload), now_us)

    def _estimate(self, key: str, payload: bytes) -> Iterator[Estimate]:
        if self.prof:
            self.prof.count("estimates")
        msg = self.decode(payload)
        if isinstance(msg, Estimate):
            # the key's sender, not the payload's: est/<cell>/<a> and ctl/<a> end in a
            if msg.agent == agent_of_key(key) or self.bound(key, msg):
                yield msg
        elif msg is not None:
            self.counters["wrong_kind"] += 1

    def swaps(self) -> Iterator[Swap]:
        """Swap messages addressed to us (anything else on our key: ``wrong_kind``)."""
        sub = self.io.swap_sub
        while (smp := sub.try_recv()) is not None:
            msg = self.decode(smp.payload.to_bytes())
            if msg is None or not self.bound(str(smp.key_expr), msg):
                continue
            if isinstance(msg, Swap) and msg.dst == self.id:
                # handled now: the hop's latency from the sender's stamp (agent/runtime/hops.py)
                stamp = read_stamp(getattr(smp, "attachment", None))
                self.hops.record(msg.body.get("kind"), stamp, self._wall_us(),
                                 getattr(sub, "last_arrival_us", None))
                yield msg
            else:
                self.counters["wrong_kind"] += 1

    def commands(self, now_us: int | None = None) -> Iterator[Command]:
        """Ground commands for every agent or for us; with ``now_us`` (our wall clock), one
        whose sequence number — the ground's wall clock when it was sent — lies more than
        ``ahead_us`` in our future is dropped (``future``): the repeat rule (agent/hold.py)
        must not be fed a stamp no real ground station can have sent yet."""
        for msg in self._decoded(self.io.cmd_sub):
            if isinstance(msg, Command) and msg.target in (0, self.id):
                if now_us is not None and is_future(msg.seq, now_us, self.ahead_us):
                    self.faults["future"] += 1
                    continue
                yield msg
