"""Who holds which slot: the one slot view of the follower, the swap protocol and the lockstep
simulator's assigners (Algorithm 1's exchange rule, eq. (12); the leader links b_i of eq. (2)).

Slots are the scenario's goals G_k with a fixed slot graph (:class:`SlotGraph`: its edges and
leader-linked slots). Every agent holds one claim (slot, epoch); in the initial assignment
agent i holds (i, 0). A committed exchange of alpha (slot a, epoch e_a) and beta (b, e_b)
gives alpha (b, E) and beta (a, E) with E = max(e_a, e_b) + 1: a Lamport step, so an agent's
successive claims and a slot's successive holders carry strictly increasing epochs
(docs/swap-protocol.md).

A :class:`SlotView` is one picture of the claims: an agent's (``me``: its own claim is the
authoritative one, the others' are the newest it has learnt) or the true assignment of the
idealised assigner (``me`` None). Its rules:

* per agent the claim with the highest epoch is kept (:meth:`SlotView.learn`);
* a slot is held by its claimant with the highest epoch (ties, which only an unresolved
  conflict can produce, go to the lower index); a slot nobody claims is vacant;
* the control neighbours N_bar_i are the holders of the slots adjacent to i's slot, and i's
  leader link b_i is its slot's;
* an agent marked *absent* (:meth:`SlotView.set_present`: in the field its liveliness token
  ``alive/<id>`` or ``ready/<id>`` is gone — the process died, or its vehicle is disarmed, in
  failsafe or link-lost) holds nothing: its claim is kept (a later claim on its slot must
  carry a higher epoch) but its slot is vacant, nobody counts it as a neighbour, and its slot
  can be refilled (docs/swap-protocol.md, "Faults");
* an agent *has a leader path* when the control graph over the present holders connects it
  to a present holder of a leader-linked slot (:meth:`SlotView.leader_path`): without one its
  estimator has no reference (eq. (2) needs a spanning tree rooted at the leader,
  Assumption 4).

So exchanging the slots of alpha and beta (:meth:`SlotView.swapped`) *is* eq. (12) (the
exchange rule, eq. 20 in the published numbering) for N_bar_alpha, N_bar_beta and every
N_bar_m, m in N_bar_alpha u N_bar_beta - {alpha, beta}, and for the goals
p*_alpha <-> p*_beta; as the slot graph never changes, every swap keeps the spanning tree of
Assumption 4.

**Epoch bound** (issue 11: defence in depth inside an authenticated swarm). An agent's view
(``me`` given) does not learn a claim whose epoch jumps further above the evidence than the
protocol can explain: a claim of agent j with epoch e is refused (counted in
:attr:`SlotView.epoch_jumps`) when e > M_j + K, where M_j is the highest epoch the view knows
of anyone but j (its own claim and forgotten claims included) and K = :func:`epoch_allowance`
(2 x EPOCH_STEP x n). Why no legitimate claim is refused: every epoch is made by a
transaction (swap E_T = max(e_a, e_b) + 1, fence E_T + 1, late commit E_T + 2, MOVE
max(e_a, max on v) + 1, a step or two more while that is an aborted swap's evidence) or a
join (max seen + 1): at most EPOCH_STEP above an epoch some agent knew. Each agent is in at
most one transaction per assignment instant, so in one instant a chain of transactions
through all n agents raises the swarm's highest epoch by at most EPOCH_STEP x n; K allows
the view to lag two such instants behind the agents it hears. Where it may lag further it
has no evidence, and learns the next claim it hears of the agent unbounded (whatever that
claim is, it uses up the credit): an agent never heard (or forgotten: its process went) and
an agent that was absent (its liveliness tokens were gone: a partition, a restart).
Excluding j's own claim from M_j means an insider cannot ratchet:
each of its claims is bounded by what the *others* claim, which rises only through
transactions. So "agent 5 holds slot 2, epoch 10000" is refused while agent 5 is heard;
what a compromised follower can still do is claim a slot at an epoch within K of the
others' (docs/swap-protocol.md, "Faults": epoch bound).

Freshness is the caller's: the agents it currently hears, as a set (``fresh``), because the
follower judges a sample by its age on its own clock and the protocol by its broadcast's.
Indices are 0-based (agent id = index + 1). Pure: no clock, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gscommon.scenario import Scenario

__all__ = ["EPOCH_STEP", "SlotGraph", "SlotView", "epoch_allowance", "join_claim"]

# the most one transaction (or a join) puts an epoch above the highest its maker knew: the
# late commit's E_T + 2 = max(e_a, e_b) + 3
EPOCH_STEP = 3


def epoch_allowance(n_agents: int) -> int:
    """K of the epoch bound (module doc): two instants' worth of the longest chain of
    transactions through ``n_agents`` agents."""
    return 2 * EPOCH_STEP * max(1, n_agents)


@dataclass(frozen=True, eq=False)
class SlotGraph:
    """The fixed slot graph: ``adjacency`` (n, n) 0/1 symmetric, ``leader_slots`` (n,) bool
    (b of each slot)."""

    adjacency: np.ndarray
    leader_slots: np.ndarray

    def __post_init__(self) -> None:
        adj = np.asarray(self.adjacency, dtype=np.int8)
        lead = np.asarray(self.leader_slots, dtype=bool)
        n = adj.shape[0] if adj.ndim == 2 else -1
        if adj.shape != (n, n) or lead.shape != (n,):
            raise ValueError(f"SlotGraph: expected adjacency (n, n) and leader_slots (n,), "
                             f"found {adj.shape} and {lead.shape}")
        object.__setattr__(self, "adjacency", adj)
        object.__setattr__(self, "leader_slots", lead)
        object.__setattr__(self, "_nbrs", tuple(tuple(int(k) for k in np.flatnonzero(row))
                                                for row in adj))
        object.__setattr__(self, "_lead", tuple(bool(b) for b in lead))

    @classmethod
    def of(cls, scenario: Scenario) -> SlotGraph:
        """The scenario's slot graph."""
        return cls(scenario.slot_adjacency(), scenario.leader_mask())

    @property
    def n(self) -> int:
        return int(self.adjacency.shape[0])

    def neighbours(self, slot: int) -> tuple[int, ...]:
        """The slots adjacent to ``slot``, ascending."""
        nbrs: tuple[tuple[int, ...], ...] = self.__dict__["_nbrs"]
        return nbrs[slot]

    def leader_linked(self, slot: int) -> bool:
        """b of ``slot``."""
        lead: tuple[bool, ...] = self.__dict__["_lead"]
        return lead[slot]


class SlotView:
    """Claims agent -> (slot, epoch) over a :class:`SlotGraph` and what follows from them:
    holders, vacancy, control neighbours, leader links (module doc). ``me``: the agent whose
    picture this is (its claim must be given; only :meth:`move` changes it)."""

    def __init__(self, graph: SlotGraph, claims: Mapping[int, tuple[int, int]],
                 me: int | None = None, epoch_bound: int | None = -1) -> None:
        n = graph.n
        for a, (s, e) in claims.items():
            if not (0 <= a < n and 0 <= s < n and e >= 0):
                raise ValueError(f"SlotView: claim of agent {a + 1} to slot {s + 1} epoch {e}: "
                                 f"expected agents and slots in 1..{n}, epoch >= 0")
        if me is not None and me not in claims:
            raise ValueError(f"SlotView: expected the claim of agent {me + 1} (me)")
        self.graph = graph
        self.me = me
        self._n = n
        self._claims = dict(claims)
        self._absent: set[int] = set()
        self._floor: dict[int, int] = {}  # slot -> highest epoch of a forgotten claim on it
        self._holders: dict[int, int] | None = None
        self.version = 0  # incremented by every change (callers cache on it)
        # K of the epoch bound (module doc); None: unbounded (the idealised assigner's
        # truth, me None, by default)
        self.epoch_bound: int | None = (
            (epoch_allowance(n) if me is not None else None) if epoch_bound == -1
            else epoch_bound)
        self._unbounded: set[int] = set()  # agents whose next new claim is learnt unbounded
        self.epoch_jumps = 0  # claims refused by the epoch bound

    @classmethod
    def initial(cls, graph: SlotGraph, me: int | None = None) -> SlotView:
        """The initial assignment: agent i in slot i at epoch 0, every claim known."""
        return cls(graph, {i: (i, 0) for i in range(graph.n)}, me)

    @classmethod
    def of_slots(cls, graph: SlotGraph, slot_of: Sequence[int] | np.ndarray,
                 me: int | None = None) -> SlotView:
        """Agent i in ``slot_of[i]`` at epoch 0; ValueError unless a permutation of the slots."""
        slots = [int(s) for s in slot_of]
        if sorted(slots) != list(range(graph.n)):
            raise ValueError(f"expected a permutation of the slots 1..{graph.n}, found "
                             f"{[s + 1 for s in slots]}")
        return cls(graph, {i: (s, 0) for i, s in enumerate(slots)}, me)

    def copy(self) -> SlotView:
        out = SlotView(self.graph, self._claims, self.me, self.epoch_bound)
        out._absent = set(self._absent)
        out._floor = dict(self._floor)
        out._unbounded = set(self._unbounded)
        return out

    # ------------------------------------------------------------------ claims
    @property
    def n(self) -> int:
        return self._n

    @property
    def slot(self) -> int:
        """My slot."""
        return self._claims[self._me()][0]

    @property
    def epoch(self) -> int:
        """My epoch."""
        return self._claims[self._me()][1]

    def claim(self, agent: int) -> tuple[int, int] | None:
        """The newest (slot, epoch) known of ``agent`` (None: never heard of)."""
        return self._claims.get(agent)

    def claims(self) -> dict[int, tuple[int, int]]:
        """A copy of every known claim, agent -> (slot, epoch)."""
        return dict(self._claims)

    def slot_of(self, agent: int) -> int:
        """``agent``'s slot (KeyError if its claim is not known)."""
        return self._claims[agent][0]

    def epoch_of(self, agent: int) -> int:
        """``agent``'s epoch (KeyError if its claim is not known)."""
        return self._claims[agent][1]

    def move(self, slot: int, epoch: int) -> None:
        """Set my own claim (a committed swap, a fence, a late commit)."""
        me = self._me()
        if not (0 <= slot < self.n and epoch >= 0):
            raise ValueError(f"SlotView.move: slot {slot + 1} epoch {epoch}: expected a slot in "
                             f"1..{self.n}, epoch >= 0")
        if self._claims[me] != (slot, epoch):
            self._claims[me] = (slot, epoch)
            self._changed()

    def learn(self, agent: int, slot: int, epoch: int) -> bool:
        """Keep ``agent``'s claim (slot, epoch) if it is newer (higher epoch) than the one
        known and the epoch bound admits it (module doc; refused: ``epoch_jumps``). My own
        claim, agents and slots outside the graph are not learnt. True if anything
        changed. Any claim heard of an agent uses up its unbounded credit."""
        n = self._n
        if agent == self.me or not (0 <= agent < n and 0 <= slot < n):
            return False
        cur = self._claims.get(agent)
        if cur is not None and epoch <= cur[1]:
            self._unbounded.discard(agent)  # heard again: the credit is for its next claim
            return False
        if not self.admits(agent, epoch):
            self.epoch_jumps += 1
            return False
        self._unbounded.discard(agent)
        self._claims[agent] = (slot, epoch)
        self._changed()
        return True

    def restore(self, agent: int, slot: int, epoch: int) -> None:
        """Set ``agent``'s claim to what it says of itself, also to a lower epoch than the one
        known: the caller has seen the agent broadcast it for longer than any transaction
        takes to resolve (agent/follower.py ``_learn_claim``), so the newer claim was never
        the agent's own. Not for my own claim (that is :meth:`move`)."""
        if agent == self.me or not (0 <= agent < self._n and 0 <= slot < self._n
                                    and epoch >= 0):
            raise ValueError(f"SlotView.restore: agent {agent + 1} slot {slot + 1} epoch "
                             f"{epoch}: expected another agent, a slot in 1..{self._n}, "
                             "epoch >= 0")
        if self._claims.get(agent) != (slot, epoch):
            self._claims[agent] = (slot, epoch)
            self._changed()

    def admits(self, agent: int, epoch: int) -> bool:
        """Whether the epoch bound (module doc) lets this view learn a claim of ``agent``
        at ``epoch``: unbounded views, agents never heard, forgotten or back from an
        absence, epochs not above the one known, and epochs at most K above the highest any
        other agent is known at."""
        k = self.epoch_bound
        if k is None or agent not in self._claims or agent in self._unbounded:
            return True
        if epoch <= self._claims[agent][1]:
            return True  # nothing new (a repeat, or older than what is known)
        fl = self._floor  # scanned only for a new epoch of agent (a transaction's result)
        top = max(fl.values(), default=0)
        for a, (_, e) in self._claims.items():
            if a != agent and e > top:
                top = e
        return epoch <= top + k

    def set_present(self, agent: int, present: bool) -> bool:
        """Mark ``agent`` present (default) or absent (module doc); True if it changed."""
        if not 0 <= agent < self._n or (agent not in self._absent) == present:
            return False
        if present:
            self._absent.discard(agent)
        else:
            self._absent.add(agent)
            self._unbounded.add(agent)  # what it did while absent is not in our evidence
        self._changed()
        return True

    def present(self, agent: int) -> bool:
        """Whether ``agent`` is not marked absent."""
        return agent not in self._absent

    @property
    def absent(self) -> frozenset[int]:
        """The agents marked absent."""
        return frozenset(self._absent)

    def max_epoch(self, slot: int | None = None) -> int:
        """The highest epoch known of any claim (on ``slot`` only, when given; 0: none),
        forgotten claims included."""
        fl = self._floor
        floor = max(fl.values(), default=0) if slot is None else fl.get(slot, 0)
        return max(floor, max((e for s, e in self._claims.values() if slot is None or s == slot),
                              default=0))

    def knows_present_claims(self) -> bool:
        """Whether the claim of every present agent is known (an absent one holds nothing
        whatever it claims; an unknown present claim could hold any slot)."""
        claims, absent = self._claims, self._absent
        return all(a in claims or a in absent for a in range(self._n))

    def forget(self, agent: int) -> bool:
        """Drop ``agent``'s claim (its process is gone: a restart starts a new incarnation
        whose first claim may carry a lower epoch than the old one's, and must be learnt);
        its epoch stays as a floor of :meth:`max_epoch` on its slot, so a refill still
        beats it. My own claim is never forgotten. True if a claim was dropped."""
        if agent == self.me or agent not in self._claims:
            return False
        s, e = self._claims.pop(agent)
        self._floor[s] = max(self._floor.get(s, 0), e)
        self._changed()
        return True

    # ------------------------------------------------------------------ derived
    def holders(self) -> dict[int, int]:
        """slot -> agent: per slot the present claimant with the highest epoch (ties: lower
        index); vacant slots are absent."""
        h = self._holders
        if h is None:
            best: dict[int, tuple[int, int]] = {}
            absent = self._absent
            for a, (s, e) in self._claims.items():
                if a in absent:
                    continue
                cur = best.get(s)
                if cur is None or (e, -a) > (cur[0], -cur[1]):
                    best[s] = (e, a)
            h = self._holders = {s: a for s, (_, a) in best.items()}
        return h

    def holder(self, slot: int) -> int | None:
        """The agent holding ``slot``, None when it is vacant."""
        return self.holders().get(slot)

    def vacant(self) -> frozenset[int]:
        """The slots nobody (known) holds."""
        h = self.holders()
        return frozenset(k for k in range(self.n) if k not in h)

    def neighbours(self, agent: int | None = None,
                   fresh: Collection[int] | None = None) -> frozenset[int]:
        """N_bar of ``agent`` (default me): the holders of the slots adjacent to its slot,
        without itself; with ``fresh``, only the agents in it (a neighbour that is not heard
        is not used: a_ij = 0)."""
        a = self._me() if agent is None else agent
        h = self.holders()
        out = (h[k] for k in self.graph.neighbours(self._claims[a][0]) if k in h)
        if fresh is None:
            return frozenset(j for j in out if j != a)
        return frozenset(j for j in out if j != a and j in fresh)

    def leader_linked(self, agent: int | None = None) -> bool:
        """b of ``agent`` (default me): whether its slot is leader-linked."""
        a = self._me() if agent is None else agent
        return self.graph.leader_linked(self._claims[a][0])

    def beaten_by(self, agent: int | None = None) -> int | None:
        """The present agent that holds ``agent``'s (default my) claimed slot instead of it
        (a higher epoch, or the same epoch and a lower index), None when it holds its slot or
        the slot is vacant (the agent itself is absent)."""
        a = self._me() if agent is None else agent
        h = self.holder(self._claims[a][0])
        return None if h is None or h == a else h

    def leader_path(self, agent: int | None = None) -> bool:
        """Whether ``agent`` (default me), taken as holding its claimed slot, is connected
        through slots held by present agents to a leader-linked slot (module doc)."""
        a = self._me() if agent is None else agent
        start = self._claims[a][0]
        h = self.holders()
        g = self.graph
        seen, todo = {start}, [start]
        while todo:
            k = todo.pop()
            if g.leader_linked(k):
                return True
            for j in g.neighbours(k):
                if j not in seen and j in h:
                    seen.add(j)
                    todo.append(j)
        return False

    # ------------------------------------------------------------------ the whole swarm
    def slot_array(self) -> np.ndarray:
        """(n,) agent index -> slot index; ValueError unless every agent's claim is known."""
        if len(self._claims) != self.n:
            missing = sorted(set(range(self.n)) - set(self._claims))
            raise ValueError(f"slot_array: claims of agents {[a + 1 for a in missing]} unknown")
        return np.array([self._claims[a][0] for a in range(self.n)], dtype=np.intp)

    def is_permutation(self) -> bool:
        """Every agent known and every slot held by exactly one."""
        return (len(self._claims) == self.n
                and sorted(s for s, _ in self._claims.values()) == list(range(self.n)))

    def control_adjacency(self) -> np.ndarray:
        """(n, n) int8 a_ij of the control graph G_bar_F (every agent's claim known)."""
        s = self.slot_array()
        return self.graph.adjacency[np.ix_(s, s)]

    def leader_links(self) -> np.ndarray:
        """(n,) bool b_i of the agents (every agent's claim known)."""
        return self.graph.leader_slots[self.slot_array()]

    def swapped(self, a: int, b: int) -> SlotView:
        """A new view in which alpha = a and beta = b have exchanged slots, both at epoch
        max(e_a, e_b) + 1 (eq. (12)); this one is unchanged."""
        if a == b:
            raise ValueError(f"cannot swap agent {a + 1} with itself")
        (sa, ea), (sb, eb) = self._claims[a], self._claims[b]
        e = max(ea, eb) + 1
        out = self.copy()
        out._claims[a], out._claims[b] = (sb, e), (sa, e)
        return out

    # ------------------------------------------------------------------ machinery
    def _me(self) -> int:
        if self.me is None:
            raise ValueError("this SlotView is nobody's: name the agent")
        return self.me

    def _changed(self) -> None:
        self._holders = None
        self.version += 1

    def __repr__(self) -> str:
        me = "" if self.me is None else f" me={self.me + 1}"
        cl = ", ".join(f"{a + 1}:{s + 1}@{e}" for a, (s, e) in sorted(self._claims.items()))
        return f"SlotView({cl}{me})"


def join_claim(view: SlotView, preferred: int | None = None,
               cost: Callable[[int], float] | None = None) -> tuple[int, int] | None:
    """The claim (slot, epoch) a joining agent (``view.me``, absent while it listens) takes
    after its join phase: ``preferred`` (its previous slot) when it is vacant, else the vacant
    slot of lowest ``cost`` (ties: lower slot), at an epoch above every claim it has seen;
    None when no slot is vacant (it must hold and report ``no_vacant_slot``). Never a slot
    a present agent holds (docs/swap-protocol.md, "Faults")."""
    me = view._me()
    h = view.holders()
    vacant = [k for k in range(view.n) if k not in h or h[k] == me]
    if not vacant:
        return None
    if preferred is not None and preferred in vacant:
        slot = preferred
    else:
        slot = min(vacant, key=lambda k: ((cost(k) if cost is not None else 0.0), k))
    return slot, view.max_epoch() + 1
