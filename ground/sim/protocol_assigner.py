"""The distributed assignment in the lockstep simulator: one swap-protocol state machine per
agent (agent/core/swap_protocol.py), protocol messages over a seeded in-memory link with
delay and loss, estimate broadcasts modelled at the scenario's control rate.

Implements the engine's ``Assigner`` interface (ground/sim/engine.py). Every control step:

1. on a broadcast step (every 1/rate_hz, and at every assignment instant) each agent
   publishes the fields of its estimate broadcast (slot, epoch, lock, p, v, estimate, heard
   set); every agent within comm range hears it at once (broadcasts are not lossy here: the
   engine's estimator uses the true neighbour estimates anyway);
2. at an assignment instant every agent gets ``on_instant`` with its view;
3. protocol messages due by now are delivered (through the dict codec), earliest first,
   each handled at its due time (on arrival, as a field follower does; what it changes
   reaches the control at this step, as at the follower's next tick) -- a zero-delay link
   completes a whole transaction within the step, like the idealised assigner; with a
   ``hops`` model (ground/sim/latency.py: the field's measured per-hop distribution) every
   message is delayed by a draw for its kind, each (sender, receiver) link kept in send
   order (ground/sim/memlink.py ``fifo``);
4. every agent's timers run (``on_tick``).

Every agent's slot view (agent/core/slots.py) starts from the initial assignment, as a field
follower's does, and is the one its state machine updates. The returned view is each agent's
own belief: its slot, and row i of the adjacency = the control neighbours agent i uses, by
the field follower's rule: the holders, in its slot view, of the slots adjacent to its slot
that it hears fresh (a stale one gets a_ij = 0). Rows may disagree while a commit
propagates. Determinism: the same scenario, seed and link model give the same run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agent.core.assignment import SwapRecord, comm_adjacency
from agent.core.slots import SlotView
from agent.core.swap_messages import (
    Ack,
    Broadcast,
    Decision,
    Message,
    Prepare,
    Query,
    TxnId,
    Vote,
    message_from_dict,
)
from agent.core.swap_protocol import (
    Action,
    Committed,
    Event,
    LocalView,
    Moved,
    Send,
    SlotChange,
    SwapAgent,
    SwapConfig,
    SwapTimers,
)
from ground.sim.engine import AssignmentView
from ground.sim.latency import HopLatency
from ground.sim.memlink import LinkModel, MemLink
from gscommon.scenario import Scenario

__all__ = ["ProtocolAssigner", "hop_kind"]

_KINDS: dict[type, str] = {Prepare: "prepare", Vote: "vote", Decision: "decision", Ack: "ack",
                           Query: "query"}


def hop_kind(msg: Message) -> str:
    """The wire ``kind`` of a protocol message (the latency model's key)."""
    return _KINDS[type(msg)]


class ProtocolAssigner:
    """Algorithm 1 run by N swap-protocol agents over an in-memory link."""

    def __init__(self, scenario: Scenario, criterion: str, control_dt_s: float,
                 delay_s: float = 0.005, loss: float = 0.0, seed: int = 0,
                 timers: SwapTimers | None = None, jitter_s: float = 0.0,
                 hops: HopLatency | None = None, max_swaps: int | None = None,
                 max_cycle_len: int | None = None) -> None:
        cfg = SwapConfig.of(scenario, criterion, timers)
        if max_swaps is not None and max_swaps != cfg.max_swaps:
            cfg = dataclasses.replace(cfg, max_swaps=max_swaps)
        if max_cycle_len is not None and max_cycle_len != cfg.max_cycle_len:
            # (the policy's: gscommon.scenario.cycle_len_of; None: the scenario's own)
            cfg = dataclasses.replace(cfg, max_cycle_len=max_cycle_len)
        self.cfg = cfg
        self.comm_range_m = scenario.assignment.comm_range_m
        self.dt = control_dt_s
        self.bcast_every = max(1, int(round(1.0 / (scenario.control.rate_hz * control_dt_s))))
        self.hops = hops
        draw = None if hops is None else (
            lambda msg, t, rng: hops.sample_s(hop_kind(msg), rng, t))
        self.link: MemLink[Message] = MemLink(LinkModel(delay_s, jitter_s, loss), seed, draw,
                                              fifo=hops is not None)
        self.leader_slots = scenario.leader_mask()
        self.agents: list[SwapAgent] = []
        self._heard: list[tuple[Broadcast, ...]] = []
        self._step = 0
        self._adj: np.ndarray | None = None
        self._slots: np.ndarray | None = None
        self.events: list[Event] = []
        self.initiated: dict[TxnId, float] = {}
        self.applied: dict[TxnId, dict[int, float]] = {}
        self.committed: dict[TxnId, float] = {}
        self.moves: list[Moved] = []  # committed MOVEs (vacancy repair, conflicts)
        self.records: list[SwapRecord] = []  # committed exchanges (pairs and cycles)

    # ------------------------------------------------------------------ Assigner

    def start(self, table: SlotView) -> AssignmentView:
        n = table.n
        slot_of = table.slot_array()
        self.agents = [SwapAgent(i, int(slot_of[i]), self.cfg,
                                 slots=SlotView.of_slots(self.cfg.graph, slot_of, i))
                       for i in range(n)]
        self._heard = [() for _ in range(n)]
        self._slots = slot_of
        self._adj = table.control_adjacency().astype(np.int8)
        return AssignmentView(self._slots.copy(), self._adj.copy(),
                              self.leader_slots[self._slots])

    def step(self, t_s: float, instant: bool, p: np.ndarray, v: np.ndarray,
             est: np.ndarray) -> tuple[AssignmentView | None, list[SwapRecord]]:
        records: list[SwapRecord] = []
        bcast = instant or self._step % self.bcast_every == 0
        self._step += 1

        def view(i: int) -> LocalView:
            return LocalView(i, p[i], v[i], est[i], self._heard[i])

        touched = bcast  # a broadcast step may change any belief
        if bcast:
            self._broadcasts(t_s, p, view, records)
        if instant:
            for i, ag in enumerate(self.agents):
                self._handle(i, t_s, ag.on_instant(t_s, view(i)), records)
        touched |= self._deliver(t_s, view, records)
        for i, ag in enumerate(self.agents):
            touched |= self._handle(i, t_s, ag.on_tick(t_s), records)
        if not touched:
            return None, records
        return self._beliefs(t_s, records), records

    def _broadcasts(self, t_s: float, p: np.ndarray, view: Callable[[int], LocalView],
                    records: list[SwapRecord]) -> None:
        """Every agent's estimate broadcast, heard at once by everyone within comm range."""
        n = len(self.agents)
        comm = comm_adjacency(p, self.comm_range_m)
        out = [ag.broadcast(t_s, view(i)) for i, ag in enumerate(self.agents)]
        heard_by = [np.flatnonzero(comm[i]) for i in range(n)]
        self._heard = [tuple(out[j] for j in heard_by[i]) for i in range(n)]
        for i in range(n):
            for b in self._heard[i]:
                self._handle(i, t_s, self.agents[i].on_broadcast(t_s, b), records)

    def _deliver(self, t_s: float, view: Callable[[int], LocalView],
                 records: list[SwapRecord]) -> bool:
        """The protocol messages due by ``t_s``, earliest first, each handled at its due
        time, and those their handling makes due by ``t_s`` (zero-delay chains complete
        within the step); True if any was delivered. Handling at the due time, not at the
        step, is the field's: a follower handles a swap message when it arrives (issue 12),
        and what it changes reaches the control at the next step, as at the next tick."""
        delivered = False
        for _ in range(100_000):  # a bound, not a limit any run reaches
            due_s = self.link.next_due()
            if due_s is None or due_s > t_s + 1e-12:
                break
            for d in self.link.pop_due(due_s):
                delivered = True
                at = min(d.t_s, t_s)
                ag = self.agents[d.dst]
                self._handle(d.dst, at, ag.on_message(at, d.payload, view(d.dst)), records)
        return delivered

    def _beliefs(self, t_s: float, records: list[SwapRecord]) -> AssignmentView | None:
        """Every agent's slot and control neighbours (module doc), None when nothing changed
        and nothing committed."""
        n = len(self.agents)
        slots = np.array([ag.slot for ag in self.agents])
        adj = np.zeros((n, n), dtype=np.int8)
        stale = self.cfg.timers.stale_after_s
        for i, ag in enumerate(self.agents):
            fresh = {b.agent for b in self._heard[i] if t_s - b.t_s <= stale}
            for j in ag.slots.neighbours(fresh=fresh):
                adj[i, j] = 1
        assert self._slots is not None and self._adj is not None
        if np.array_equal(slots, self._slots) and np.array_equal(adj, self._adj) \
                and not records:
            return None
        self._slots, self._adj = slots, adj
        return AssignmentView(slots.copy(), adj.copy(), self.leader_slots[slots])

    # ------------------------------------------------------------------ plumbing

    def _handle(self, i: int, t: float, actions: Sequence[Action],
                records: list[SwapRecord]) -> bool:
        """Carry out one agent's actions; True when its beliefs may have changed."""
        changed = False
        for act in actions:
            if isinstance(act, Send):
                # through the wire form, as in the field (the codec is part of the path)
                self.link.send(t, i, act.dest, message_from_dict(act.msg.to_dict()))
            elif isinstance(act, SlotChange):
                changed = True
                self.applied.setdefault(act.txn, {})[i] = t
            elif isinstance(act, Committed):
                changed = True
                records.append(act.record)
                self.records.append(act.record)
                self.committed[act.txn] = t
            elif isinstance(act, Moved):
                changed = True
                self.moves.append(act)
            else:
                self.events.append(act)
                if act.kind == "initiate" and act.txn is not None:
                    self.initiated[act.txn] = t
                elif act.kind == "applied" and act.txn is not None:
                    changed = True
                    self.applied.setdefault(act.txn, {})[i] = t
        return changed

    def stats(self) -> dict[str, Any]:
        """Counts and latencies [s] of the run (for summary.json)."""
        lat_commit, lat_all = [], []
        for txn, tc in self.committed.items():
            t0 = self.initiated[txn]
            lat_commit.append(tc - t0)
            done = self.applied.get(txn, {})
            lat_all.append(max([tc, *done.values()]) - t0)
        kinds: dict[str, int] = {}
        for e in self.events:
            kinds[e.kind] = kinds.get(e.kind, 0) + 1

        def pct(xs: list[float], q: float) -> float | None:
            return float(np.percentile(xs, q)) if xs else None

        cycles = [len(r.agents) for r in self.records if len(r.agents) > 2]
        return {"initiated": len(self.initiated), "committed": len(self.committed),
                "cycles": len(cycles), "cycle_lengths": sorted(cycles),
                "moves": [m.as_dict() for m in self.moves], "events": kinds,
                "link": dict(self.link.stats),
                "latency_commit_s": {"p50": pct(lat_commit, 50), "p99": pct(lat_commit, 99),
                                     "max": max(lat_commit, default=None)},
                "latency_all_applied_s": {"p50": pct(lat_all, 50), "p99": pct(lat_all, 99),
                                          "max": max(lat_all, default=None)}}
