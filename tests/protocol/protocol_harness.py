"""A swarm of SwapAgents on a virtual clock over seeded lossy MemLinks, with an invariant
checker that runs after every delivery and every timer pass.

Protocol messages travel over one link (delay, jitter, loss, duplication) and always through
the dict codec; estimate broadcasts over another whose consecutive losses per pair are
capped -- the failure-detection assumption (a live agent is heard at least every
in_doubt_timeout_s). Positions are fixed (the comm graph does not change); the leader
estimates random-walk so the swap criterion keeps changing. Crashes are crash-stop, either at
a time or right after an agent's k-th protocol send (mid-batch: the rest of that batch is
lost with it).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from agent.core.assignment import comm_adjacency
from agent.core.swap_messages import Broadcast, Message, Prepare, TxnId, Vote, message_from_dict
from agent.core.swap_protocol import (
    Action,
    Committed,
    Event,
    LocalView,
    Phase,
    Send,
    SlotChange,
    SwapAgent,
    SwapConfig,
    SwapTimers,
)
from ground.sim.memlink import LinkModel, MemLink


@dataclass
class Params:
    n: int = 5
    seed: int = 0
    loss: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.002
    jitter_s: float = 0.0
    bcast_loss: float = 0.0
    crash_at: tuple[tuple[float, int], ...] = ()  # (t, agent)
    crash_after_sends: tuple[tuple[int, int], ...] = ()  # (agent, k-th send)
    active_s: float = 1.0
    dt_s: float = 0.005
    bcast_period_s: float = 0.01
    period_s: float = 0.05
    walk: float = 0.05  # std of the estimate random walk per instant [m]


FAST_TIMERS = SwapTimers(retransmit_s=0.01, vote_timeout_s=0.06, lock_ttl_s=0.15,
                         query_period_s=0.03, in_doubt_timeout_s=0.3, ack_timeout_s=0.45,
                         stale_after_s=0.03)


class InvariantError(AssertionError):
    pass


@dataclass
class TxnLog:
    prepare: Prepare | None = None
    yes: set[int] = field(default_factory=set)
    committed_at: float | None = None  # alpha's commit point
    applied: dict[int, str] = field(default_factory=dict)  # agent -> outcome text


class Swarm:
    def __init__(self, prm: Params, timers: SwapTimers | None = None) -> None:
        self.prm = prm
        rng = np.random.default_rng(prm.seed)
        n = self.n = prm.n
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self.goals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        adj = np.zeros((n, n), dtype=np.int8)
        for k in range(n):  # ring + random chords
            adj[k, (k + 1) % n] = adj[(k + 1) % n, k] = 1
        for _ in range(rng.integers(0, n)):
            a, b = rng.choice(n, 2, replace=False)
            adj[a, b] = adj[b, a] = 1
        self.p = rng.uniform(-1.2, 1.2, (n, 2))
        self.v = rng.uniform(-0.3, 0.3, (n, 2))
        self.est = np.zeros((n, 3, 2))
        self.est[:, 0] = rng.normal(0, 0.1, (n, 2))
        self.rng = rng
        self.comm = comm_adjacency(self.p, float(rng.uniform(1.6, 3.0)))
        self.timers = timers or SwapTimers()
        cfg = SwapConfig(self.goals, adj, k1=0.5, k2=1.0, timers=self.timers)
        self.agents = [SwapAgent(i, i, cfg) for i in range(n)]
        self.links: MemLink[Message] = MemLink(
            LinkModel(prm.delay_s, prm.jitter_s, prm.loss, prm.duplicate), prm.seed + 1)
        cap = max(1, int(0.2 * self.timers.in_doubt_timeout_s / prm.bcast_period_s))
        self.bcast_link: MemLink[Broadcast] = MemLink(
            LinkModel(0.0, 0.0, prm.bcast_loss, 0.0, max_consecutive_drops=cap), prm.seed + 2)
        self.inbox: list[dict[int, Broadcast]] = [{} for _ in range(n)]
        self.t = 0.0
        self.dead: set[int] = set()
        self.sends = [0] * n
        self.txns: dict[TxnId, TxnLog] = defaultdict(TxnLog)
        self.records: list[Committed] = []
        self.events: list[Event] = []
        self.history: list[list[tuple[int, int]]] = [[(i, 0)] for i in range(n)]
        self.comm_lists = [[int(j) for j in np.flatnonzero(self.comm[i])] for i in range(n)]
        self.n_steps = 0
        self.bcast_every = max(1, round(prm.bcast_period_s / prm.dt_s))
        self.crash_at = sorted(prm.crash_at)
        self.crash_sends = dict(prm.crash_after_sends)

    # ------------------------------------------------------------------ driving

    def view(self, i: int) -> LocalView:
        return LocalView(i, self.p[i], self.v[i], self.est[i], tuple(self.inbox[i].values()))

    def live(self) -> list[int]:
        return [i for i in range(self.n) if i not in self.dead]

    def crash(self, i: int) -> None:
        self.dead.add(i)
        self.links.crash(i)
        self.bcast_link.crash(i)

    def handle(self, i: int, actions: list[Action]) -> None:
        for act in actions:
            if i in self.dead:
                return  # crashed mid-batch: the rest is lost
            if isinstance(act, Send):
                self._on_send(i, act)
            elif isinstance(act, SlotChange):
                self._on_slot_change(i, act)
            elif isinstance(act, Committed):
                self._on_committed(i, act)
            else:
                self.events.append(act)
                self._on_event(i, act)
        if i not in self.dead:
            self.agents[i].check_invariants()
        if actions:
            self.check()

    def _on_send(self, i: int, act: Send) -> None:
        msg = act.msg
        if isinstance(msg, Prepare):
            self.txns[msg.txn].prepare = msg
        if isinstance(msg, Vote) and msg.yes:
            self.txns[msg.txn].yes.add(i)
        wire = msg.to_dict()
        self.links.send(self.t, i, act.dest, message_from_dict(wire))
        self.sends[i] += 1
        if self.crash_sends.get(i) == self.sends[i]:
            self.crash(i)

    def step(self, instant: bool) -> None:
        """One time step: crashes due, broadcasts, Algorithm 1 at an instant, the protocol's
        messages (zero-delay chains settle within the step), timers, then the invariants."""
        self.t = round(self.t + self.prm.dt_s, 9)
        t = self.t
        while self.crash_at and self.crash_at[0][0] <= t:
            self.crash(self.crash_at.pop(0)[1])
        self.n_steps += 1
        self._broadcasts(t)
        if instant:
            self.est[:, 0] += self.rng.normal(0, self.prm.walk, (self.n, 2))
            for i in self.live():
                self.handle(i, self.agents[i].on_instant(t, self.view(i)))
        self._deliver(t)
        for i in self.live():
            self.handle(i, self.agents[i].on_tick(t))
        self.check()

    def _broadcasts(self, t: float) -> None:
        if self.n_steps % self.bcast_every == 0:
            for i in self.live():  # estimate broadcasts
                b = self.agents[i].broadcast(t, self.view(i))
                for j in self.comm_lists[i]:
                    self.bcast_link.send(t, i, j, b)
        for d in self.bcast_link.pop_due(t):
            self.inbox[d.dst][d.src] = d.payload
            self.handle(d.dst, self.agents[d.dst].on_broadcast(t, d.payload))

    def _deliver(self, t: float) -> None:
        for _ in range(50):  # zero-delay chains settle within the step
            due = self.links.pop_due(t)
            if not due:
                break
            for d in due:
                if d.dst not in self.dead:
                    self.handle(d.dst, self.agents[d.dst].on_message(t, d.payload,
                                                                     self.view(d.dst)))

    def run(self) -> None:
        every = max(1, round(self.prm.period_s / self.prm.dt_s))
        steps = round(self.prm.active_s / self.prm.dt_s)
        for s in range(1, steps + 1):
            self.step(instant=s % every == 0)
        self.settle()

    def settle(self) -> None:
        tm = self.timers
        horizon = self.t + tm.ack_timeout_s + tm.lock_ttl_s + tm.vote_timeout_s + 0.2
        while self.t < horizon or self.links.in_flight():
            self.step(instant=False)
            if self.t > horizon + 5.0:
                raise InvariantError("messages still in flight long after the horizon")
        self.check_settled()

    # ------------------------------------------------------------------ invariants

    def _on_slot_change(self, i: int, act: SlotChange) -> None:
        log = self.txns[act.txn]
        pr = log.prepare
        if pr is None:
            raise InvariantError(f"agent {i} changed slot in unknown txn {act.txn}")
        if i not in (pr.src, pr.partner):
            raise InvariantError(f"member {i} changed slot in {act.txn}")
        if pr.partner not in log.yes or not {m.agent for m in pr.members} <= log.yes:
            raise InvariantError(f"{act.txn}: agent {i} applied a commit without every YES")
        want = (pr.slot_a, pr.slot_b) if i == pr.src else (pr.slot_b, pr.slot_a)
        if (act.old_slot, act.new_slot) != want or act.epoch != pr.new_epoch:
            raise InvariantError(f"{act.txn}: agent {i} moved {act} instead of {want}")
        if i == pr.partner and log.committed_at is None:
            raise InvariantError(f"{act.txn}: partner applied before the commit point")
        last = self.history[i][-1]
        if last[0] != act.old_slot or act.epoch <= last[1]:
            raise InvariantError(f"agent {i}: slot history {last} then {act}")
        self.history[i].append((act.new_slot, act.epoch))
        log.applied[i] = "commit"

    def _on_committed(self, i: int, act: Committed) -> None:
        log = self.txns[act.txn]
        pr = log.prepare
        assert pr is not None and pr.src == i
        log.committed_at = self.t
        self.records.append(act)
        for a in pr.participants():  # the commit point: every participant still locked on T
            ag = self.agents[a]
            if a not in self.dead and (ag.phase is not Phase.PREPARED or ag.lock != act.txn):
                raise InvariantError(f"{act.txn}: committed while participant {a} is "
                                     f"{ag.phase.value} on {ag.lock}")
        rec = act.record
        if rec.agents != (pr.src, pr.partner) or not rec.e_cur > rec.e_new:
            raise InvariantError(f"{act.txn}: bad record {rec}")

    def _on_event(self, i: int, ev: Event) -> None:
        if ev.kind in ("conflict", "late_commit"):
            raise InvariantError(f"agent {i}: {ev} (the failure-detection assumption holds "
                                 "in this harness, so this must not happen)")
        if ev.kind == "in_doubt_timeout" and ev.txn is not None \
                and ev.txn.initiator not in self.dead:
            raise InvariantError(f"agent {i}: in-doubt timeout with a live initiator: {ev}")
        if ev.kind == "applied" and ev.txn is not None and (
                "abort via message" in ev.detail or "abort via broadcast" in ev.detail):
            log = self.txns[ev.txn]
            if log.committed_at is not None:
                raise InvariantError(f"{ev.txn}: agent {i} aborted a committed txn ({ev})")

    def check(self) -> None:
        live = self.live()
        for i in live:
            self.agents[i].check_invariants()
        by_slot: dict[int, list[int]] = defaultdict(list)
        for i in live:
            by_slot[self.agents[i].slot].append(i)
        for slot, holders in by_slot.items():
            if len(holders) == 1:
                continue
            if len(holders) > 2:
                raise InvariantError(f"slot {slot} held by {holders} at t={self.t}")
            x, y = holders
            if not (self._in_doubt_pair(x, y) or self._in_doubt_pair(y, x)):
                raise InvariantError(f"slot {slot} held by live {x} and {y} at t={self.t}, "
                                     "not an in-doubt pair")

    def _in_doubt_pair(self, alpha: int, beta: int) -> bool:
        """alpha committed T and beta, its partner, has not yet learnt it."""
        b = self.agents[beta]
        txn = b.lock
        if txn is None or b.phase is not Phase.PREPARED or txn.initiator != alpha:
            return False
        log = self.txns[txn]
        return log.committed_at is not None and log.prepare is not None \
            and log.prepare.partner == beta

    def check_settled(self) -> None:
        live = self.live()
        if self.links.in_flight():
            raise InvariantError("messages in flight after settling")
        for i in live:
            ag = self.agents[i]
            if ag.phase is not Phase.IDLE or ag.lock is not None:
                raise InvariantError(f"agent {i} still {ag.phase.value} after settling")
        slots = [self.agents[i].slot for i in live]
        if len(set(slots)) != len(slots):
            raise InvariantError(f"live agents share slots after settling: {slots}")
        vacant = self.n - len(set(slots))
        if vacant != len(self.dead):
            raise InvariantError(f"{vacant} vacant slots, {len(self.dead)} crashed agents")
        for i in live:  # every live agent's picture of its live neighbours is right
            occ = self.agents[i].occupancy(self.t, self.view(i))
            for slot, a in occ.items():
                if self.agents[a].slot != slot:
                    raise InvariantError(f"agent {i} believes {a} holds {slot}")
