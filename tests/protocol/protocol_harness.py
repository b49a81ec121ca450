"""A swarm of SwapAgents on a virtual clock over seeded lossy MemLinks, with an invariant
checker that runs after every delivery and every timer pass.

Protocol messages travel over one link (delay, jitter, loss, duplication) and always through
the dict codec; estimate broadcasts over another whose consecutive losses per pair are
capped -- the failure-detection assumption (a live agent is heard at least every
in_doubt_timeout_s). Positions are fixed (the comm graph does not change); the leader
estimates random-walk so the swap criterion keeps changing. Slot 0 is leader-linked (and
maybe one more); every agent's slot view starts from the initial assignment, as a field
follower's does.

Faults:

* crashes are crash-stop, either at a time or right after an agent's k-th protocol send
  (mid-batch: the rest of that batch is lost with it); ``detect_s`` later every survivor's
  view marks the crashed agent absent (its liveliness token is gone);
* a crashed agent may **restart** (a new SwapAgent under the same index): it is absent and
  unavailable while it listens for ``join_periods`` broadcast periods, learning claims; then
  it claims by ``join_claim`` (its previous slot if vacant, else the cheapest vacant one; at
  an epoch above every claim it saw and above its previous incarnation's, which the field
  follower must persist for this -- docs/swap-protocol.md "Faults"), and the others mark it
  present;
* **partitions**: the links between a side and the rest are down for a while (both links),
  each side marking the other absent after ``detect_s``, then healed (present again after
  ``detect_s``); swaps and moves go on inside both sides.

After the active period a faulty run gets ``repair_s`` of further instants (the estimates
frozen) for the vacancy repair and the conflict resolution, then settles.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from agent.core.assignment import comm_adjacency
from agent.core.slots import SlotView, join_claim
from agent.core.swap_messages import Broadcast, Message, Prepare, TxnId, Vote, message_from_dict
from agent.core.swap_protocol import (
    Action,
    Committed,
    Event,
    LocalView,
    Moved,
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
    restarts: tuple[tuple[float, int], ...] = ()  # (t, agent): restarts if it is dead then
    partitions: tuple[tuple[float, float, tuple[int, ...]], ...] = ()  # (t0, t1, one side)
    unavailable: tuple[tuple[float, int], ...] = ()  # (t, agent): its vehicle cannot fly
    detect_s: float = 0.05  # liveliness: a crash or a cut link seen by the others
    join_periods: int = 3  # broadcast periods a restarted agent listens before it claims
    repair_s: float = 0.6  # instants after the active period when anything failed
    active_s: float = 1.0
    dt_s: float = 0.005
    bcast_period_s: float = 0.01
    period_s: float = 0.05
    walk: float = 0.05  # std of the estimate random walk per instant [m]
    comm_range_m: float | None = None  # None: drawn from the seed (1.6-3.0 m)
    second_leader_slot: bool = True  # a random slot leader-linked besides slot 0
    crash_holder_at: tuple[tuple[float, int], ...] = ()  # (t, slot): crash its holder then
    max_cycle_len: int = 2  # SwapConfig.max_cycle_len: k-party cycles where no pair improves


FAST_TIMERS = SwapTimers(retransmit_s=0.01, vote_timeout_s=0.06, lock_ttl_s=0.15,
                         query_period_s=0.03, in_doubt_timeout_s=0.3, ack_timeout_s=0.45,
                         stale_after_s=0.03)


# The repair's instants go on at most this long after the last fault's repair_s, while
# slots keep changing.
REPAIR_MAX_S = 2.0


class InvariantError(AssertionError):
    pass


@dataclass
class TxnLog:
    prepare: Prepare | None = None
    yes: set[int] = field(default_factory=set)
    committed_at: float | None = None  # alpha's commit point
    applied: dict[int, str] = field(default_factory=dict)  # agent -> outcome text
    moved: Moved | None = None  # a MOVE's commit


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
        r = float(rng.uniform(1.6, 3.0))
        self.comm = comm_adjacency(self.p, r if prm.comm_range_m is None else prm.comm_range_m)
        self.timers = timers or SwapTimers()
        lead = np.zeros(n, dtype=bool)
        lead[0] = True  # (and a second random one, below)
        extra = int(rng.integers(0, n))
        lead[extra] = prm.second_leader_slot
        self.cfg = cfg = SwapConfig(self.goals, adj, k1=0.5, k2=1.0, timers=self.timers,
                                    leader_slots=lead, max_cycle_len=prm.max_cycle_len)
        self.agents = [SwapAgent(i, i, cfg, slots=SlotView.initial(cfg.graph, i))
                       for i in range(n)]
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
        self.moves: list[Moved] = []
        self.events: list[Event] = []
        self.history: list[list[tuple[int, int]]] = [[(i, 0)] for i in range(n)]
        self.persisted: dict[int, tuple[int, int]] = {}
        self.comm_lists = [[int(j) for j in np.flatnonzero(self.comm[i])] for i in range(n)]
        self.n_steps = 0
        self.cycles = 0  # committed k-party cycles (k >= 3)
        self.last_change_t = 0.0  # the last slot change (a commit applied, a move)
        self.bcast_every = max(1, round(prm.bcast_period_s / prm.dt_s))
        self._init_faults(prm)

    def _init_faults(self, prm: Params) -> None:
        self.crash_at = sorted(prm.crash_at)
        self.crash_holder = sorted(prm.crash_holder_at)
        self.crash_sends = dict(prm.crash_after_sends)
        self.faulty = bool(prm.crash_at or prm.crash_after_sends or prm.partitions
                           or prm.unavailable or prm.crash_holder_at)
        # FD (a live agent heard at least every in_doubt_timeout_s) and complete knowledge at
        # every claim: without partitions and restarts, two live agents share a slot only as
        # an in-doubt pair, and neither a conflict nor a late commit can happen
        self.fd = not (prm.partitions or prm.restarts)
        self.joining: dict[int, float] = {}  # restarted agent -> when it claims
        self.grounded: set[int] = set()  # live agents whose vehicle cannot fly
        self.absent_truth: set[int] = set()  # dead, joining, unavailable or cut off (for all)
        self.cut_side: frozenset[int] | None = None  # one side of the current partition
        # (t, what, arg): presence changes, restarts, partitions, in time order
        sched: list[tuple[float, str, object]] = []
        sched += [(t, "restart", a) for t, a in prm.restarts]
        sched += [(t, "unavailable", a) for t, a in prm.unavailable]
        for t0, t1, side in prm.partitions:
            sched += [(t0, "cut", side), (t1, "heal", side)]
        self.sched = sorted(sched, key=lambda x: x[0])
        self.later: list[tuple[float, int, str, object]] = []  # delayed view updates
        self._k = 0

    # ------------------------------------------------------------------ driving

    def view(self, i: int) -> LocalView:
        return LocalView(i, self.p[i], self.v[i], self.est[i], tuple(self.inbox[i].values()))

    def live(self) -> list[int]:
        return [i for i in range(self.n) if i not in self.dead]

    def crash(self, i: int) -> None:
        if i in self.dead:
            return
        self.dead.add(i)
        self.grounded.discard(i)
        self.links.crash(i)
        self.bcast_link.crash(i)
        self.joining.pop(i, None)
        self._later(self.t + self.prm.detect_s, "absent", i)

    # ------------------------------------------------------------------ presence, faults

    def _later(self, t: float, what: str, arg: object) -> None:
        self._k += 1
        self.later.append((t, self._k, what, arg))
        self.later.sort()

    def _set_present(self, j: int, present: bool, among: list[int] | None = None) -> None:
        """Every live agent (of ``among``) marks j present/absent in its view (liveliness)."""
        for i in self.live() if among is None else among:
            if i != j:
                self.agents[i].slots.set_present(j, present)

    def _restart(self, i: int) -> None:
        """A new process for agent i: it listens (absent, unavailable), then claims."""
        if i not in self.dead:
            return
        old = self.agents[i]
        self.dead.discard(i)
        self.links.restart(i)
        self.bcast_link.restart(i)
        sv = SlotView.initial(self.cfg.graph, i)
        for j in range(self.n):  # liveliness: who is there (on its side of a partition)
            if j in self.absent_truth or j in self.dead or j == i or not self.reachable(i, j):
                sv.set_present(j, False)
        # numbered above the old incarnation's transactions (the field: wall-clock ms)
        ag = SwapAgent(i, i, self.cfg, slots=sv, seq0=int(self.t * 1e6))
        ag.available = False
        self.agents[i] = ag
        self.inbox[i] = {}
        self.sends[i] = 0
        self.crash_sends.pop(i, None)
        self.persisted[i] = (old.slot, old.epoch)  # what the field follower must persist
        self.joining[i] = self.t + self.prm.join_periods * self.prm.bcast_period_s
        self.absent_truth.add(i)

    def _join(self, i: int) -> None:
        ag = self.agents[i]
        del self.joining[i]
        if i in self.grounded:
            return  # its vehicle cannot fly: it stays absent
        prev_slot, prev_epoch = self.persisted[i]
        claim = join_claim(ag.slots, prev_slot, None)
        if claim is None:  # no slot vacant: it stays out, holding its start claim
            slot, epoch = ag.slot, max(ag.slots.max_epoch(), prev_epoch) + 1
            ag.slots.learn(i, slot, epoch)
        else:
            slot, epoch = claim[0], max(claim[1], prev_epoch + 1)
        ag.slots.move(slot, epoch)
        ag.slots.set_present(i, True)
        ag.available = True
        self.history[i] = [(slot, epoch)]
        self.absent_truth.discard(i)
        self._set_present(i, True, [j for j in self.live() if self.reachable(i, j)])

    def _faults(self, t: float) -> None:
        while self.sched and self.sched[0][0] <= t:
            _, what, arg = self.sched.pop(0)
            self._scheduled(t, what, arg)
        for i, t_join in list(self.joining.items()):
            if t >= t_join:
                self._join(i)
        while self.later and self.later[0][0] <= t:
            _, _, what, arg = self.later.pop(0)
            self._delayed(what, arg)

    def reachable(self, i: int, j: int) -> bool:
        """Whether no partition separates i and j."""
        side = self.cut_side
        return side is None or (i in side) == (j in side)

    def _scheduled(self, t: float, what: str, arg: object) -> None:
        """A restart, a vehicle that cannot fly, a partition or its healing, now."""
        if what == "restart":
            assert isinstance(arg, int)
            self._restart(arg)
        elif what == "unavailable":
            assert isinstance(arg, int)
            if arg not in self.dead:  # (grounded for good; a joiner then never claims)
                self.grounded.add(arg)
                self.agents[arg].available = False
                self.absent_truth.add(arg)
                self._later(t + self.prm.detect_s, "absent", arg)
        elif what == "cut":
            assert isinstance(arg, tuple)
            side = set(arg)
            pairs = {(a, b) for a in range(self.n) for b in range(self.n)
                     if (a in side) != (b in side)}
            self.links.cut(pairs)
            self.bcast_link.cut(pairs)
            self.cut_side = frozenset(side)
            self._later(t + self.prm.detect_s, "split", arg)
        else:
            self.cut_side = None
            self.links.cut(())
            self.bcast_link.cut(())
            self._later(t + self.prm.detect_s, "merge", arg)

    def _delayed(self, what: str, arg: object) -> None:
        """Liveliness seen by the others, ``detect_s`` after the fault."""
        if what == "absent":
            assert isinstance(arg, int)
            self._set_present(arg, False)
        elif what in ("split", "merge"):
            assert isinstance(arg, tuple)
            side = set(arg)
            for i in self.live():
                for j in range(self.n):
                    if j != i and (i in side) != (j in side) and j not in self.dead \
                            and j not in self.absent_truth and (what == "split") != \
                            self.reachable(i, j):
                        self.agents[i].slots.set_present(j, what == "merge")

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
            elif isinstance(act, Moved):
                self._on_moved(i, act)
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
            ag = self.agents[i]
            # a vote repeated for a duplicate PREPARE is the one cast when it was locked (2PC:
            # a YES cannot be taken back); a new YES from an agent that cannot fly is a bug
            if not ag.available and ag.lock != msg.txn:
                raise InvariantError(f"agent {i} cannot fly and voted YES on {msg.txn}")
            self.txns[msg.txn].yes.add(i)
        wire = msg.to_dict()
        self.links.send(self.t, i, act.dest, message_from_dict(wire))
        self.sends[i] += 1
        if self.crash_sends.get(i) == self.sends[i]:
            self.crash(i)

    def step(self, instant: bool, walk: bool = True) -> None:
        """One time step: crashes due, broadcasts, Algorithm 1 at an instant, the protocol's
        messages (zero-delay chains settle within the step), timers, then the invariants."""
        self.t = round(self.t + self.prm.dt_s, 9)
        t = self.t
        while self.crash_at and self.crash_at[0][0] <= t:
            self.crash(self.crash_at.pop(0)[1])
        while self.crash_holder and self.crash_holder[0][0] <= t:
            slot = self.crash_holder.pop(0)[1]
            for i in self.live():
                if self.agents[i].slot == slot:
                    self.crash(i)
        self._faults(t)
        self.n_steps += 1
        self._broadcasts(t)
        if instant:
            if walk:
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
        self.repair()
        self.settle()

    def repair(self) -> None:
        """Instants with frozen estimates, until every scheduled fault has played out and
        ``repair_s`` more has passed, also since the last slot change (vacancy repair and
        conflict resolution need instants, and a move made late -- an agent no longer held
        back by a stale beaten claim, docs/swap-protocol.md "Faults" -- may free the slot
        a loser can take), at most ``REPAIR_MAX_S`` after the last fault."""
        if not (self.faulty or self.prm.restarts):
            return
        every = max(1, round(self.prm.period_s / self.prm.dt_s))
        end = max([self.t, *(t for t, *_ in self.sched), *(t for t, *_ in self.later),
                   *self.joining.values()]) + self.prm.repair_s
        cap = end + REPAIR_MAX_S
        s = 0
        while (self.t < min(cap, max(end, self.last_change_t + self.prm.repair_s))
               or self.sched or self.later or self.joining):
            s += 1
            self.step(instant=s % every == 0, walk=False)

    def settle(self) -> None:
        tm = self.timers
        horizon = self.t + tm.ack_timeout_s + tm.lock_ttl_s + tm.vote_timeout_s + 0.2
        while self.t < horizon or self.links.in_flight():
            self.step(instant=False)
            if self.t > horizon + 5.0:
                raise InvariantError("messages still in flight long after the horizon")
        self.check_settled()

    # ------------------------------------------------------------------ invariants

    def _on_moved(self, i: int, act: Moved) -> None:
        log = self.txns[act.txn]
        pr = log.prepare
        if act.txn.initiator != i or (pr is not None and (pr.partner is not None or (
                act.old_slot, act.new_slot, act.epoch) != (pr.slot_a, pr.slot_b,
                                                           pr.new_epoch))):
            raise InvariantError(f"agent {i}: move {act} does not match its PREPARE {pr}")
        if pr is not None and not {m.agent for m in pr.members} <= log.yes:
            raise InvariantError(f"{act.txn}: agent {i} moved without every member's YES")
        log.moved = act
        self.moves.append(act)
        log.committed_at = self.t
        for m in (pr.members if pr is not None else ()):  # every member still locked on it
            ag = self.agents[m.agent]
            if m.agent not in self.dead and (ag.phase is not Phase.PREPARED
                                             or ag.lock != act.txn):
                raise InvariantError(f"{act.txn}: moved while member {m.agent} is "
                                     f"{ag.phase.value} on {ag.lock}")

    def _on_slot_change(self, i: int, act: SlotChange) -> None:
        log = self.txns[act.txn]
        pr = log.prepare
        if log.moved is not None:
            mv = log.moved
            if i != mv.txn.initiator or (act.old_slot, act.new_slot, act.epoch) != (
                    mv.old_slot, mv.new_slot, mv.epoch):
                raise InvariantError(f"{act.txn}: agent {i} changed slot {act} in a move")
            self._history(i, act)
            return
        if pr is None:
            raise InvariantError(f"agent {i} changed slot in unknown txn {act.txn}")
        if i != pr.src and i not in pr.partners():
            raise InvariantError(f"member {i} changed slot in {act.txn}")
        if not pr.participants() <= log.yes:
            raise InvariantError(f"{act.txn}: agent {i} applied a commit without every YES")
        want = next((fr, to) for a, fr, to in pr.moves() if a == i)
        # a partner applies at E_T, or a pair's at E_T + 2 when it applies late (its in-doubt
        # timer had given up on a live initiator: docs/swap-protocol.md, "late_commit")
        epochs = (pr.new_epoch,) if i == pr.src or pr.cycle else (pr.new_epoch,
                                                                  pr.new_epoch + 2)
        if (act.old_slot, act.new_slot) != want or act.epoch not in epochs:
            raise InvariantError(f"{act.txn}: agent {i} moved {act} instead of {want}")
        if i in pr.partners() and log.committed_at is None:
            raise InvariantError(f"{act.txn}: partner applied before the commit point")
        self._history(i, act)
        log.applied[i] = "commit"

    def _history(self, i: int, act: SlotChange) -> None:
        self.last_change_t = self.t
        last = self.history[i][-1]
        if last[0] != act.old_slot or act.epoch <= last[1]:
            raise InvariantError(f"agent {i}: slot history {last} then {act}")
        self.history[i].append((act.new_slot, act.epoch))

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
        if rec.agents != tuple(a for a, _, _ in pr.moves()) or not rec.e_cur > rec.e_new:
            raise InvariantError(f"{act.txn}: bad record {rec}")
        self._check_assumption6(pr)

    def _check_assumption6(self, pr: Prepare) -> None:
        """Every control edge the exchange creates joins agents within comm range (by the
        true claims: the movers at their new slots, everyone else where it is; two agents
        on one slot after a partition: the claim that wins, the highest epoch, then the
        lower index, as SlotView.holders -- the beaten one is nobody's control neighbour
        and moves away). While a partition lasts, the agents cut off from the initiator
        are left out: they are absent in every view of its side (nobody's control
        neighbour there), and what they claim meanwhile reaches nobody on it, so no
        participant could take it into account (docs/swap-protocol.md, "Faults",
        "Partitions and Assumption 6"). Once the partition has healed they count again."""
        target = {a: to for a, _, to in pr.moves()}
        before = {a: fr for a, fr, _ in pr.moves()}
        best: dict[int, tuple[int, int]] = {}
        for j in self.live():
            if j in target or j in self.absent_truth or not self.reachable(pr.src, j):
                continue
            ag = self.agents[j]
            if ag.slot not in best or (ag.epoch, -j) > (best[ag.slot][0], -best[ag.slot][1]):
                best[ag.slot] = (ag.epoch, j)
        holder = {s: j for s, (_, j) in best.items()} | {to: a for a, to in target.items()}
        adj = self.cfg.adjacent
        for a, to in target.items():
            for k in map(int, np.flatnonzero(adj[to])):
                j = holder.get(k)
                if j is None or j == a:
                    continue
                was = adj[before[a], before.get(j, self.agents[j].slot)]
                if not was and not self.comm[a, j]:
                    raise InvariantError(f"{pr.txn}: new control edge {a}-{j} out of range "
                                         "(Assumption 6)")
        self.cycles += len(pr.cycle) > 0

    def _on_event(self, i: int, ev: Event) -> None:
        if ev.kind == "initiate" and not self.agents[i].available:
            raise InvariantError(f"agent {i} cannot fly and initiated {ev}")
        if not self.fd:
            return  # a partition violates FD: conflicts and late commits are expected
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
        if not self.fd:
            return  # two live claims on a slot can happen; check_settled resolves them
        by_slot: dict[int, list[int]] = defaultdict(list)
        for i in live:
            if i not in self.absent_truth:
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
        """alpha committed T (or, in a cycle, applied T's commit: it took beta's slot) and
        beta, its partner, has not yet learnt it."""
        b = self.agents[beta]
        txn = b.lock
        if txn is None or b.phase is not Phase.PREPARED:
            return False
        log = self.txns[txn]
        pr = log.prepare
        return log.committed_at is not None and pr is not None and beta in pr.partners() \
            and alpha in {a for a, _, _ in pr.moves()}

    def check_settled(self) -> None:
        live = self.live()
        if self.links.in_flight():
            raise InvariantError("messages in flight after settling")
        for i in live:
            ag = self.agents[i]
            if ag.phase is not Phase.IDLE or ag.lock is not None:
                raise InvariantError(f"agent {i} still {ag.phase.value} after settling")
        present = [i for i in live if i not in self.absent_truth]  # those that fly
        if not self._check_slot_safety(present):
            return
        for i in present:  # every flying agent's picture of the others it hears is right
            occ = self.agents[i].occupancy(self.t, self.view(i))
            for slot, a in occ.items():
                if self.agents[a].slot != slot:
                    raise InvariantError(f"agent {i} believes {a} holds {slot}")

    def _check_slot_safety(self, present: list[int]) -> bool:
        """The slot safety invariant after settling (docs/swap-protocol.md, "Faults"); False
        when a loser that cannot hear its winner remains (no further check applies)."""
        by_slot: dict[int, list[int]] = defaultdict(list)
        for i in present:
            by_slot[self.agents[i].slot].append(i)
        vacant = [k for k in range(self.n) if k not in by_slot]
        # who holds each slot: the winning claim (a loser is nobody's control neighbour)
        won = {k: max(c, key=lambda a: (self.agents[a].epoch, -a)) for k, c in by_slot.items()}
        out = []
        for slot, claimants in by_slot.items():
            winner = won[slot]
            if self.agents[winner].slots.beaten_by() is not None:
                raise InvariantError(f"agent {winner} holds slot {slot} but believes it lost it")
            for loser in claimants:
                if loser == winner or not self.comm[loser, winner]:
                    continue  # (one that cannot hear the winner learns it once in range)
                out.append(loser)
                if self.agents[loser].slots.beaten_by() is None:
                    raise InvariantError(f"slot {slot} held by live {winner} and {loser} after "
                                         f"settling, and {loser} does not know it lost it")
                for v in vacant:  # it stays out only when it cannot reach a vacant slot
                    nbrs = [won[k] for k in self.cfg.graph.neighbours(v) if k in by_slot]
                    if all(self.comm[loser, j] or j == loser for j in nbrs):
                        raise InvariantError(f"agent {loser} lost slot {slot} and stays out "
                                             f"while slot {v} is vacant")
        if out or any(len(c) > 1 for c in by_slot.values()):
            return False
        if len(vacant) != self.n - len(present):
            raise InvariantError(f"{len(vacant)} vacant slots, {self.n - len(present)} absent "
                                 "or crashed agents")
        return True
