"""The field adapter of the ``auction`` policy's mission-start auction
(agent/core/auction_agent.py): bytes on ``auction/<id>`` in and out, the freeze, the result
applied to the follower's slot view, events (docs/swap-protocol.md, "The mission-start
auction in the field").

Lifecycle. ``waiting``: the auction starts (the freeze) once the vehicle is in OFFBOARD with
a fresh position and this follower holds its slot after the join phase (agent/placement.py;
the caller's ``vehicle_ready``), the leader's state has been heard and its mission clock does
not run yet:
the agent's cost row C[i, :] (agent/core/auction.py ``assignment_costs``) is filled in from
its own position and velocity and the estimate it will start the mission from
(``estimator_init``). ``running``: what changed is published at once (a delta: its bids,
the entries and records a neighbour may not have heard, agent/core/auction_agent.py
"Deltas"); the whole copy goes out again only every ``resend_s`` (``RESEND_S``, loss
repair: the receivers' max-merge makes it idempotent) and, at most every ``HELP_GAP_S``,
when a sender was seen behind this agent's finished result (a restarted follower, one that
lost messages: it catches up from that whole message). ``done``: the result's claims are
applied to the slot view (my
claim moved, the others' learnt: every done agent applies the same claims, with the epochs a
commit would give them) and ``auction_done`` is raised; the message keeps going out until the
mission clock runs, so that laggards finish and the leader sees the digest. If the clock runs
before this agent is done (the leader's timeout, a ground ``start``), the auction is
abandoned: this agent keeps its claim and the online exchanges take over (``auction_done``
with outcome ``abandoned``). A restarted follower that finds the mission running never
starts one.

What arrives is checked here: a payload that does not decode (WireError) or whose sender is
not its key's id is counted and dropped, never raised (docs/swap-protocol.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agent.core.auction import assignment_costs
from agent.core.auction_agent import AuctionAgent
from agent.core.auction_wire import decode_auction, encode_auction
from agent.core.leader import LeaderTrajectory
from agent.core.slots import SlotGraph
from agent.follower import FollowerCore
from gscommon.binding import FaultGate
from gscommon.keys import agent_of_key
from gscommon.kinds import EventKind
from gscommon.wire import WireError

__all__ = ["HELP_GAP_S", "RESEND_S", "Auctioneer", "auction_wanted"]

# the whole copy again this often while the mission clock waits: loss repair only (deltas
# carry every change; the publisher drops under congestion rather than block the loop).
# Measured (docs/swap-protocol.md, "Measured with deltas"): without loss none is needed (in
# memory, and tests/runtime/test_auctioneer.py); in the field 2-4 per follower go out on
# this timer in a sphere14 run while the last vehicles get ready, ~10-20 % of its messages;
# 1 s keeps a lost delta's repair well inside the leader's 3 s gate bound
RESEND_S = 1.0
HELP_GAP_S = 0.1  # at most this often a whole copy for a sender seen behind once done


def auction_wanted(core: FollowerCore, no_ga: bool) -> bool:
    """Whether this follower runs the mission-start auction: the scenario's assignment is on
    with policy ``auction`` and the process was not started with ``--no-ga``."""
    a = core.scenario.assignment
    return a.enabled and a.policy == "auction" and not no_ga


class Auctioneer:
    """One follower's mission-start auction (module doc). ``publish``: puts bytes on
    ``auction/<me>``; ``emit``: event(kind, **data); ``clock``: monotonic seconds."""

    def __init__(self, core: FollowerCore, publish: Callable[[bytes], None],
                 emit: Callable[..., None], resend_s: float = RESEND_S,
                 clock: Callable[[], float] = time.monotonic,
                 help_gap_s: float = HELP_GAP_S) -> None:
        sc = core.scenario
        self.core, self.publish, self.emit, self.resend_s, self.clock = (
            core, publish, emit, resend_s, clock)
        self.agent = AuctionAgent(core.agent_id - 1, SlotGraph.of(sc),
                                  sc.assignment.comm_range_m)
        x0 = (LeaderTrajectory.from_config(sc.leader).stacked(0.0)
              if sc.control.estimator_init == "leader" else np.zeros((3, sc.dim)))
        self._x0 = np.asarray(x0, dtype=float)
        self.state = "waiting"
        self.sent = self.bad = self.forged = 0
        self.full_sent = self.help_sent = self.bytes_sent = self.entries_sent = 0
        self.help_gap_s = help_gap_s
        self._t_start = self._t_last = self._t_help = 0.0
        self._gate = FaultGate(1.0)

    @property
    def finished(self) -> bool:
        """The mission runs (applied before, abandoned) or never ran one: nothing to do."""
        return self.state in ("over", "abandoned", "skipped")

    # ------------------------------------------------------------------ inputs
    def on_sample(self, key: str, payload: bytes) -> None:
        """One ``auction/<id>`` sample (dropped, counted, when it is not a well-formed
        message of the agent its key names)."""
        if self.finished:
            return
        sc = self.core.scenario
        try:
            msg = decode_auction(payload, sc.n_agents, sc.dim)
        except WireError as exc:
            self.bad += 1
            self.core.faults["bad_auction_message"] += 1
            if self._gate.allow(("bad", key), self.clock()):
                self.emit(EventKind.FAULT, what="bad auction message", key=key[-80:],
                          detail=str(exc)[:120])
            return
        sender = agent_of_key(key)
        if sender != msg.src + 1:
            self.forged += 1
            self.core.faults["sender_mismatch"] += 1
            if self._gate.allow(("forged", key), self.clock()):
                self.emit(EventKind.FAULT, what="sender mismatch", key=key[-80:],
                          detail=f"auction message names {msg.src + 1} as sender")
            return
        self.agent.on_message(msg)

    def drain(self, arrivals: Any) -> None:
        """Every sample queued in ``arrivals`` (agent/runtime/endpoints.py ``Arrivals``),
        then the sends and the result that follow."""
        while (smp := arrivals.try_recv()) is not None:
            try:
                payload = smp.payload.to_bytes()
            except Exception:  # a sample without a payload: nothing of ours
                self.bad += 1
                continue
            self.on_sample(str(smp.key_expr), payload)
        self._after()

    def tick(self, p: Sequence[float], v: Sequence[float], vehicle_ready: bool) -> None:
        """Every control tick until :attr:`finished`: start, resend, apply (module doc)."""
        if self.finished:
            return
        ld = self.core.leader
        if ld is not None and ld.running:
            if self.state == "waiting":
                self.state = "skipped"  # the mission runs already (a restart): no auction
            elif self.state == "applied":
                self.state = "over"
            else:
                self._abandon()
            return
        if self.state == "waiting":
            if vehicle_ready and ld is not None:
                self._start(p, v)
            return
        t = self.clock()
        if t - self._t_last >= self.resend_s:
            self._send(self.agent.message(), t)
            self.full_sent += 1
        self._after()

    # ------------------------------------------------------------------ machinery
    def _start(self, p: Sequence[float], v: Sequence[float]) -> None:
        core, sc = self.core, self.core.scenario
        n = sc.n_agents
        # assignment_costs fills the whole (n, n) matrix: n copies of this agent's state
        pa = np.repeat(np.asarray(p, dtype=float)[None], n, axis=0)
        va = np.repeat(np.asarray(v, dtype=float)[None], n, axis=0)
        est = np.repeat(self._x0[None], n, axis=0)
        row = assignment_costs(pa, va, est, np.asarray(sc.goals, dtype=float),
                               sc.control.k1, sc.control.k2, sc.assignment.criterion)[0]
        self._t_start = self._t_last = self.clock()
        self.agent.start(row, pa[0], core.slot, core.epoch)
        self.state = "running"
        self._after()

    def _after(self) -> None:
        if self.state not in ("running", "applied"):
            return
        a = self.agent
        t = self.clock()
        if a.behind and t - self._t_help >= self.help_gap_s:
            self._send(a.message(), t)  # the whole copy: the laggard catches up from it
            self._t_help = t
            self.help_sent += 1
        msg = a.outgoing()
        if msg is not None:
            self._send(msg, t)
        if self.state == "running" and a.done:
            self._apply()

    def _send(self, msg: Any, t: float) -> None:
        payload = encode_auction(msg)
        self.publish(payload)
        self.sent += 1
        self.bytes_sent += len(payload)
        self.entries_sent += len(msg.price)
        if msg.full:
            self._t_last = t  # a whole copy restarts the resend period

    def _stats(self) -> dict[str, Any]:
        a = self.agent
        return {"phases": a.phases, "bids": a.bids, "merges": a.merges, "sent": self.sent,
                "full_sent": self.full_sent, "help_sent": self.help_sent,
                "bytes_sent": self.bytes_sent, "entries_sent": self.entries_sent,
                "received": a.received, "ignored": a.ignored, "bad": self.bad,
                "forged": self.forged, "caught_up": a.caught_up}

    def _apply(self) -> None:
        """The result's claims into the slot view (once: from ``running``)."""
        out = self.agent.outcome
        assert out is not None
        sv = self.core.slots
        me = self.core.agent_id - 1
        for a, (s, e) in sorted(out.claims.items()):
            if a == me:
                if (s, e) != (sv.slot, sv.epoch):
                    sv.move(s, e)
            else:
                sv.learn(a, s, e)
        self.state = "applied"
        self.emit(EventKind.AUCTION_DONE, outcome="applied", digest=out.digest, h=out.h,
                  slot=sv.slot + 1, epoch=sv.epoch,
                  cycles_applied=len(out.applied),
                  cycle_lengths=sorted(len(c) for c in out.applied),
                  cycles_out_of_range=out.skipped_range, cycles_no_gain=out.skipped_gain,
                  cost_before=out.cost_before, cost_after=out.cost_after,
                  duration_s=round(self.clock() - self._t_start, 3), **self._stats())

    def fail(self, detail: str) -> None:
        """An error inside the auction (the caller caught it): abandoned, said so."""
        if not self.finished:
            self.state = "abandoned"
            self.emit(EventKind.AUCTION_DONE, outcome="failed", detail=detail[:200],
                      slot=self.core.slot + 1, epoch=self.core.epoch, **self._stats())

    def _abandon(self) -> None:
        self.state = "abandoned"
        self.emit(EventKind.AUCTION_DONE, outcome="abandoned",
                  detail="the mission clock started before this agent's auction finished: "
                         "it keeps its claim; the online exchanges run",
                  slot=self.core.slot + 1, epoch=self.core.epoch,
                  duration_s=round(self.clock() - self._t_start, 3), **self._stats())
