"""One agent's side of the ``auction`` policy's mission-start auction in the field: a pure
state machine (messages in, messages out, no clock, no I/O; agent/runtime/auctioneer.py
moves the bytes).

It is the asynchronous form of agent/core/auction.py's :func:`distributed_auction`
(Zavlanos, Spesivtsev & Pappas' distributed auction of Bertsekas' auction): the agent keeps
its own copy of every goal's (price, bidder), merges a neighbour's copy by the element-wise
maximum of (price, bidder) (ties to the higher agent index), and when its goal went to
another it bids with its own prices for its best goal j, raising j's price by
(best - second best) + eps. Its benefit row is minus its own row C[i, :] of
:func:`agent.core.auction.assignment_costs`, filled in once from its own state when the
auction starts (the freeze: vehicles hold at rest before the mission clock runs).

**Eps-scaling** runs ``PHASES`` phases (the same count on every agent: it depends only on n,
``rel_tol`` and ``scale_factor``); agent i's eps in phase k is its own row's spread / 4 /
scale^k, never below rel_tol x spread_i / n. An agent moves to the next phase when its copy
shows every goal held by a different agent; a message of a later phase moves the receiver
there (claims cleared, prices kept); one of an earlier phase is ignored. The result's bound
only needs the last phase: each final holder's own bid was eps_i-complementary-slack with
prices that can only have risen since, so the total is within sum_i eps_i <= rel_tol x the
largest row spread of the optimum, whatever happened in earlier phases.

**Local termination.** In the last phase, when an agent's copy H shows every goal held by a
different agent, it makes its *record* for H: its slot and epoch now, its position and its
costs C[i, cur] and C[i, target] (target: its goal in H), everything
:func:`agent.core.auction.apply_cycles` needs of it. Messages carry the sender's copy, the
digest of its H and the records it knows for that H; a receiver keeps the records for its
own H only. Once an agent holds all n records for its H it is *done*, and no honest message
can change H any more: copies only grow (element-wise, in (price, bidder) order); every
agent reached exactly H, so everything any of them sent before was <= H and everything after
is H (an agent at H has its goal and does not bid, and a merge of messages <= H leaves H).
So every done agent holds the same H and the same n records, and computes the same
:func:`apply_cycles` result and the same claims: each applied cycle's members take their
targets at epoch max(their epochs) + 1, as a committed exchange's epochs (agent/core/slots.py).
The digest of those claims is what the leader's mission clock waits for (agent/mission_clock.py).

**Deltas.** A message carries only what changed since this agent's last send, not its
whole copy: its own bids, and the entries it merged that some neighbour may not have heard.
Every entry's value (price, bidder b) is b's own bid, which b sent to everyone within R of
it, so a merged entry is relayed only when a neighbour this agent knows of is farther than
R from b (or b's position is unknown); on a complete communication graph nothing is
relayed and an agent sends once per bid (agent/core/auction.py ``_Auction`` does the same
in the simulator). A sender that shows less than this agent holds for a goal it names is
told (that entry is sent) unless the value's origin is within R of the sender; a new
neighbour is sent what it may not have heard from the origins themselves. An
earlier phase's entries still raise prices (as a floor, claim void): every agent's prices
only ever rise, so nothing the earlier phases learnt is lost when a message of theirs
arrives late. Records go the same way (relayed only towards agents their owner does not
reach), and records for a digest this agent has not reached yet are kept for it (the
newest ``RECORD_COPIES``). None of this changes the termination argument below: any part
of a copy is <= that copy. :meth:`AuctionAgent.message` is the whole copy with every
record (the runtime sends it as slow loss repair and to a sender seen behind once done);
max-merge makes it idempotent.

**Catching up.** An agent that is not done and receives a done agent's whole message (its
H, all n records, its digest) computes the result from it; when that gives the sender's
digest it is done with the same claims. That is how a follower restarted while the
auction runs, or one that lost messages, rejoins a finished auction (the digest binds the
claims; the state digest h binds the copy the records belong to).

Indices are 0-based (agent id = index + 1). The messages and their wire form are
agent/core/auction_wire.py's.
"""

from __future__ import annotations

import hashlib
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agent.core.auction import apply_cycles
from agent.core.auction_wire import AuctionMsg, Record
from agent.core.slots import SlotGraph, SlotView

__all__ = ["AuctionAgent", "AuctionOutcome", "claims_digest", "phase_count"]

REL_TOL = 1e-4  # as distributed_auction's default
SCALE_FACTOR = 5.0
PENDING_MAX = 4096  # messages kept from before the freeze (the oldest dropped)
RECORD_COPIES = 4  # digests whose records are kept (module doc, "Deltas")


def phase_count(n: int, rel_tol: float = REL_TOL, scale_factor: float = SCALE_FACTOR) -> int:
    """How many eps-scaling phases run: eps starts at spread / 4 and is divided by
    ``scale_factor`` until it reaches rel_tol x spread / n (as distributed_auction)."""
    ratio = max(n, 1) / (4.0 * rel_tol)
    return 1 + max(0, math.ceil(math.log(ratio) / math.log(scale_factor) - 1e-9))


@dataclass(frozen=True)
class AuctionOutcome:
    """A done agent's result: the claims every agent takes (agent -> (slot, epoch)), their
    digest, the cycles applied / left out (apply_cycles) and what the auction cost."""

    claims: dict[int, tuple[int, int]]
    digest: str
    h: str
    applied: tuple[tuple[int, ...], ...]
    skipped_range: int
    skipped_gain: int
    cost_before: float
    cost_after: float


def _state_digest(phase: int, price: np.ndarray, bidder: np.ndarray) -> str:
    hsh = hashlib.sha256()
    hsh.update(phase.to_bytes(4, "little"))
    hsh.update(np.ascontiguousarray(price, dtype="<f8").tobytes())
    hsh.update(np.ascontiguousarray(bidder, dtype="<i8").tobytes())
    return hsh.hexdigest()[:16]


def claims_digest(claims: dict[int, tuple[int, int]]) -> str:
    """The digest of a whole assignment (agent -> (slot, epoch)), 16 hex digits."""
    hsh = hashlib.sha256()
    for a in sorted(claims):
        s, e = claims[a]
        hsh.update(f"{a}:{s}:{e};".encode())
    return hsh.hexdigest()[:16]


@dataclass
class AuctionAgent:
    """Agent ``me``'s auction among ``n`` agents over ``graph`` (the scenario's slot graph);
    messages from senders farther than ``comm_range_m`` from this agent's frozen position
    are not used (Assumption 6's communication edges). Call :meth:`start` once with this
    agent's own cost row, then :meth:`on_message` per message received and send
    :meth:`outgoing` whenever it is not None (what changed), :meth:`message` (the whole
    copy) now and then as loss repair, and whenever :attr:`behind` is not empty."""

    me: int
    graph: SlotGraph
    comm_range_m: float
    rel_tol: float = REL_TOL
    scale_factor: float = SCALE_FACTOR
    phases: int = field(init=False)
    phase: int = 0
    started: bool = False
    bids: int = 0
    merges: int = 0  # received messages that changed this agent's copy
    received: int = 0
    ignored: int = 0  # out of range, a phase beyond the last, or after done
    caught_up: bool = False  # done by adopting a done neighbour's result (module doc)
    outcome: AuctionOutcome | None = None

    def __post_init__(self) -> None:
        n = self.graph.n
        if not 0 <= self.me < n:
            raise ValueError(f"AuctionAgent: agent {self.me + 1} not in 1..{n}")
        self.n = n
        self.phases = phase_count(n, self.rel_tol, self.scale_factor)
        self.price = np.zeros(n)
        self.bidder = np.full(n, -1, dtype=np.intp)
        # the agent whose bid set each goal's price (kept when a phase clears the claims):
        # whom a relay of the entry is for (module doc, "Deltas")
        self._origin = np.full(n, -1, dtype=np.intp)
        self.mine = -1
        self._cost = np.zeros(n)
        self._p: tuple[float, ...] = ()
        self._slot = self._epoch = 0
        self._eps0 = self._eps_final = 0.0
        self._pending: deque[AuctionMsg] = deque(maxlen=PENDING_MAX)  # before start
        self._h = ""
        self._recs_by_h: dict[str, dict[int, Record]] = {}  # the newest RECORD_COPIES
        self._records: dict[int, Record] = {}  # those for _h
        self._pos: dict[int, tuple[float, ...]] = {}  # frozen positions heard
        self._nbrs: set[int] = set()  # senders within range heard
        self._covers: dict[int, bool] = {}  # origin -> every known neighbour hears it
        self._dirty: set[int] = set()  # goals to send
        self._rec_dirty: set[int] = set()  # records (agents) to send
        self._sent_digest = ""
        self.behind: set[int] = set()  # senders seen behind once done (module doc)
        self.version = 0  # incremented by every change of the copy or the records

    # ------------------------------------------------------------------ inputs
    def start(self, cost_row: Sequence[float] | np.ndarray, p: Sequence[float], slot: int,
              epoch: int) -> None:
        """Freeze: this agent's own row C[me, :], its position, its claim (slot, epoch)."""
        row = np.asarray(cost_row, dtype=float)
        if self.started:
            raise ValueError("AuctionAgent.start: already started")
        if row.shape != (self.n,) or not np.all(np.isfinite(row)):
            raise ValueError(f"AuctionAgent.start: expected {self.n} finite costs, found "
                             f"shape {row.shape}")
        if not all(math.isfinite(x) for x in p) or not 0 <= slot < self.n or epoch < 0:
            raise ValueError(f"AuctionAgent.start: position {tuple(p)}, slot {slot + 1}, "
                             f"epoch {epoch}: expected finite, a slot in 1..{self.n}, >= 0")
        self._cost = row
        self._p = tuple(float(x) for x in p)
        self._pos[self.me] = self._p
        self._slot, self._epoch = int(slot), int(epoch)
        spread = float(row.max() - row.min())
        self._eps_final = max(self.rel_tol * spread / self.n, 1e-12)
        self._eps0 = max(spread / 4.0, self._eps_final)
        self.started = True
        self.version += 1
        pending = list(self._pending)
        self._pending.clear()
        for msg in pending:  # every message heard before the freeze, in arrival order
            if self.outcome is not None:
                break
            if self._in_range(msg.p):
                self._use(msg)
            else:
                self.ignored += 1
        self._settle()

    def on_message(self, msg: AuctionMsg) -> bool:
        """Use a neighbour's broadcast; True if this agent's copy or records changed."""
        if msg.src == self.me or not 0 <= msg.src < self.n:
            return False
        self.received += 1
        if not self.started:
            self._pending.append(msg)
            return False
        if not self._in_range(msg.p):
            self.ignored += 1
            return False
        before = self.version
        if self.outcome is not None:
            self.ignored += 1
            self._heard(msg.src, msg.p)
            if msg.h != self.outcome.h:
                self.behind.add(msg.src)  # a restart, a loss: it needs the whole copy
            return False
        self._use(msg)
        if self.outcome is None:
            self._settle()
        return self.version != before

    def outgoing(self) -> AuctionMsg | None:
        """What changed since the last send (module doc, "Deltas"), or None."""
        if not self.started:
            return None
        digest = "" if self.outcome is None else self.outcome.digest
        if not self._dirty and not self._rec_dirty and digest == self._sent_digest:
            return None
        goals = tuple(sorted(self._dirty))
        recs = tuple(self._records[a] for a in sorted(self._rec_dirty) if a in self._records)
        self._dirty.clear()
        self._rec_dirty.clear()
        self._sent_digest = digest
        return AuctionMsg(self.me, self.phase, tuple(float(self.price[j]) for j in goals),
                          tuple(int(self.bidder[j]) for j in goals), self._p, self._h, recs,
                          digest, goals)

    def message(self) -> AuctionMsg:
        """This agent's whole copy and every record it holds for its H (a full message:
        loss repair, or for a neighbour that is behind); what was due to go goes with it."""
        out = self.outcome
        self._dirty.clear()
        self._rec_dirty.clear()
        self.behind.clear()
        self._sent_digest = "" if out is None else out.digest
        return AuctionMsg(self.me, self.phase, tuple(float(x) for x in self.price),
                          tuple(int(b) for b in self.bidder), self._p, self._h,
                          tuple(self._records[a] for a in sorted(self._records)),
                          self._sent_digest)

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def eps(self) -> float:
        """This agent's eps in its current phase."""
        if self.phase >= self.phases - 1:
            return self._eps_final
        return max(self._eps0 / self.scale_factor ** self.phase, self._eps_final)

    @property
    def eps_final(self) -> float:
        return self._eps_final

    # ------------------------------------------------------------------ machinery
    def _in_range(self, p: tuple[float, ...]) -> bool:
        return self._near(p, self._p)

    def _near(self, a: tuple[float, ...], b: tuple[float, ...]) -> bool:
        if len(a) != len(b):
            return False
        r2 = sum((x - y) ** 2 for x, y in zip(a, b, strict=True))
        return r2 <= self.comm_range_m * self.comm_range_m

    def _heard(self, src: int, p: tuple[float, ...]) -> None:
        """A sender within range: a new neighbour gets what it may not have heard."""
        if src in self._nbrs:
            return
        self._nbrs.add(src)
        self._pos[src] = p
        self._covers.clear()
        if self.outcome is not None:
            return
        for j in range(self.n):
            o = int(self._origin[j])
            if o != src and (o < 0 or o not in self._pos or not self._near(self._pos[o], p)):
                if self.price[j] > 0.0 or self.bidder[j] >= 0:
                    self._dirty.add(j)
        for a, r in self._records.items():
            if a != src and not self._near(r.p, p):
                self._rec_dirty.add(a)

    def _relay(self, origin: int) -> bool:
        """Whether a value set by ``origin``'s bid (or record) needs relaying: some known
        neighbour may not hear ``origin`` (unknown position, or farther than R from it)."""
        if origin == self.me:
            return True
        if origin < 0 or origin not in self._pos:
            return True
        got = self._covers.get(origin)
        if got is None:
            po = self._pos[origin]
            got = all(k == origin or self._near(self._pos[k], po) for k in self._nbrs)
            self._covers[origin] = got
        return not got

    def _use(self, msg: AuctionMsg) -> None:
        self._heard(msg.src, msg.p)
        if msg.goals is None and self._catch_up(msg):
            return
        self._merge(msg)

    def _catch_up(self, msg: AuctionMsg) -> bool:
        """A done neighbour's whole message (its H, all n records, its digest): computing
        the same result from it makes this agent done with the same claims (module doc,
        "Catching up")."""
        if not msg.digest or not msg.h or len(msg.records) != self.n \
                or msg.phase != self.phases - 1:
            return False
        bidder = np.asarray(msg.bidder, dtype=np.intp)
        price = np.asarray(msg.price, dtype=float)
        if not (np.all(bidder >= 0) and np.unique(bidder).size == self.n):
            return False
        if _state_digest(msg.phase, price, bidder) != msg.h:
            return False
        records = {r.agent: r for r in msg.records}
        out = _outcome(self.graph, bidder, records, self.comm_range_m, msg.h)
        if out.digest != msg.digest:
            return False
        self.phase = msg.phase
        self.price[:] = price
        self.bidder[:] = bidder
        self._origin[:] = bidder
        self.mine = int(np.flatnonzero(bidder == self.me)[0])
        self._h = msg.h
        self._records = records
        self._recs_by_h = {msg.h: records}
        self.outcome = out
        self.caught_up = True
        self._dirty.clear()
        self._rec_dirty.clear()
        self.version += 1
        return True

    def _merge(self, msg: AuctionMsg) -> None:
        if msg.phase >= self.phases:
            self.ignored += 1
            return
        goals = range(self.n) if msg.goals is None else msg.goals
        if msg.phase < self.phase:
            self._merge_floor(msg, goals)
            return
        if msg.phase > self.phase:
            self._enter_phase(msg.phase)
        changed = False
        for j, pr, b in zip(goals, msg.price, msg.bidder, strict=True):
            cur_p, cur_b = self.price[j], self.bidder[j]
            if pr > cur_p or (pr == cur_p and b > cur_b):
                # who sent this value to all its neighbours: its bidder, or for a price
                # with no claim (a floor) the sender
                o = b if b >= 0 else msg.src
                self.price[j] = pr
                self.bidder[j] = b
                self._origin[j] = o
                changed = True
                if self._relay(o):
                    self._dirty.add(j)
            elif pr < cur_p or b < cur_b:
                # the sender holds less than this agent for j: tell it, unless the value's
                # origin reaches the sender itself
                o = int(self._origin[j])
                if o < 0 or o not in self._pos or not self._near(self._pos[o], msg.p):
                    self._dirty.add(j)
        if changed:
            self.merges += 1
            self.version += 1
        self._lost()
        if msg.h:
            self._take_records(msg)

    def _merge_floor(self, msg: AuctionMsg, goals: Sequence[int]) -> None:
        """An earlier phase's bids: their prices still bound the prices from below (module
        doc, "Deltas"); their claims are void now."""
        changed = False
        for j, pr, b in zip(goals, msg.price, msg.bidder, strict=True):
            if pr > self.price[j]:
                o = b if b >= 0 else msg.src
                self.price[j] = pr
                self.bidder[j] = -1
                self._origin[j] = o
                changed = True
                if self._relay(o):
                    self._dirty.add(j)
        if changed:
            self.merges += 1
            self.version += 1
        self._lost()

    def _lost(self) -> None:
        if self.mine >= 0 and self.bidder[self.mine] != self.me:
            self.mine = -1

    def _take_records(self, msg: AuctionMsg) -> None:
        """Records for ``msg.h``, kept for the newest RECORD_COPIES digests (this agent
        may reach that H later)."""
        store = self._recs_by_h.get(msg.h)
        if store is None:
            if len(self._recs_by_h) >= RECORD_COPIES:
                oldest = next(k for k in self._recs_by_h if k != self._h)
                del self._recs_by_h[oldest]
            store = self._recs_by_h[msg.h] = {}
        current = msg.h == self._sync_h()
        for r in msg.records:
            self._pos.setdefault(r.agent, r.p)
            if r.agent not in store:
                store[r.agent] = r
                if current:
                    self.version += 1
                    if self._relay(r.agent):
                        self._rec_dirty.add(r.agent)

    def _enter_phase(self, phase: int) -> None:
        """Eps-scaling: prices kept, every claim cleared."""
        self.phase = phase
        self.bidder[:] = -1
        self.mine = -1
        # what is still to send keeps going: its prices are news to the others (a bid
        # that completed this agent's copy has not been sent yet)
        self.version += 1

    def _complete(self) -> bool:
        b = self.bidder
        return bool(np.all(b >= 0)) and np.unique(b).size == self.n

    def _state_h(self) -> str:
        if self.phase != self.phases - 1 or not self._complete():
            return ""
        return _state_digest(self.phase, self.price, self.bidder)

    def _bid(self) -> None:
        val = -self._cost - self.price
        j = int(np.argmax(val))
        best = float(val[j])
        val[j] = -np.inf
        second = float(val.max()) if self.n > 1 else best
        self.price[j] += best - second + self.eps
        self.bidder[j] = self.me
        self._origin[j] = self.me
        self._dirty.add(j)
        self.mine = j
        self.bids += 1
        self.version += 1

    def _settle(self) -> None:
        """Bid if this agent holds nothing; move on a phase when its copy is complete;
        keep its record and check termination in the last phase."""
        while True:
            if self.mine < 0:
                self._bid()
            if self.phase < self.phases - 1 and self._complete():
                self._enter_phase(self.phase + 1)
                continue
            break
        h = self._sync_h()
        if not h:
            return
        if self.me not in self._records:
            target = int(np.flatnonzero(self.bidder == self.me)[0])
            self._records[self.me] = Record(self.me, self._slot, self._epoch, self._p,
                                            float(self._cost[self._slot]),
                                            float(self._cost[target]))
            self._rec_dirty.add(self.me)
            self.version += 1
        if len(self._records) == self.n:
            self.outcome = _outcome(self.graph, self.bidder, self._records, self.comm_range_m,
                                    h)
            self.version += 1

    def _sync_h(self) -> str:
        """The digest of the copy (module doc: "" unless a complete last-phase copy); a new
        one takes the records already heard for it (the old ones are kept apart)."""
        h = self._state_h()
        if h != self._h:
            self._h = h
            self._rec_dirty.clear()
            if h:
                if h not in self._recs_by_h and len(self._recs_by_h) >= RECORD_COPIES:
                    del self._recs_by_h[next(iter(self._recs_by_h))]
                self._records = self._recs_by_h.setdefault(h, {})
                self._rec_dirty.update(a for a in self._records if self._relay(a))
            else:
                self._records = {}
            self.version += 1
        return h


def _outcome(graph: SlotGraph, bidder: np.ndarray, records: dict[int, Record],
             comm_range_m: float, h: str) -> AuctionOutcome:
    """apply_cycles on the records (module doc): the same on every done agent."""
    n = graph.n
    target = np.empty(n, dtype=np.intp)
    target[bidder] = np.arange(n)  # bidder: goal -> agent
    cur = np.array([records[a].slot for a in range(n)], dtype=np.intp)
    if sorted(cur.tolist()) != list(range(n)):
        # the agents' claims were no permutation (a restart mid-auction): change nothing
        claims = {a: (records[a].slot, records[a].epoch) for a in range(n)}
        return AuctionOutcome(claims, claims_digest(claims), h, (), 0, 0, math.nan, math.nan)
    cost = np.full((n, n), np.nan)
    for a in range(n):
        cost[a, cur[a]] = records[a].c_cur
        cost[a, target[a]] = records[a].c_target
    p = np.array([records[a].p for a in range(n)], dtype=float)
    res = apply_cycles(SlotView.of_slots(graph, cur), target, cost, p, comm_range_m)
    claims = {a: (records[a].slot, records[a].epoch) for a in range(n)}
    for cyc in res.applied:
        e = max(records[a].epoch for a in cyc) + 1
        for a in cyc:
            claims[a] = (int(target[a]), e)
    return AuctionOutcome(claims, claims_digest(claims), h, res.applied, res.skipped_range,
                          res.skipped_gain, res.cost_before, res.cost_after)
