"""The ``auction`` assignment policy's mission-start step: a distributed auction on the
separable per-(agent, goal) cost of the swap criterion, applied under the paper's invariants.

Theory of operation. Both criteria of Algorithm 1 are sums over agents of a term that
depends only on the agent's own state and the goal it holds: the paper's
|e1|^2 + |e2|^2 (eq. (8), twice V_i) and the remaining cost 1/2 e'Pe (lyapunov.py), with
e1 = p - p_hat0 - G_k and e2 = v + k1 e1 - v_hat0 (eqs. (5), (6)). So the instantaneous
assignment problem is a linear assignment problem on the cost matrix C[i, k]
(:func:`assignment_costs`), which agent i can fill in from its own state and the mission's
goals alone.

:func:`distributed_auction` solves it the way Zavlanos, Spesivtsev & Pappas ("A distributed
auction algorithm for the assignment problem", CDC 2008) distribute Bertsekas' auction:
every agent keeps its own copy of the price of every goal and of the highest bidder; in a
round each agent broadcasts the entries that changed to its communication neighbours and
takes the element-wise maximum of what it heard (ties to the higher agent index); an agent
whose goal was taken bids, with its own prices, for its best goal j, raising its price by
(best - second best) + eps. With a connected communication graph this ends in an
assignment within n eps of the optimum. Eps-scaling (eps divided by ``scale_factor`` per
phase, prices kept, claims cleared) keeps the number of rounds small.

:func:`apply_cycles` turns the auction's permutation into exchanges the paper allows: the
permutation relative to the current assignment splits into cycles; each cycle of an optimal
permutation has a non-negative gain (otherwise undoing it would beat the optimum), so any
subset of them lowers the total cost. Cycles are applied best first and only when every
control edge they create is a communication edge (Assumption 6: |p_i - p_j| <= R); the
slot graph itself never changes, so every slot keeps its leader path (Assumption 4). Where
the optimum would need an edge out of range, the result is the best subset of its cycles
that needs none -- the constrained best this policy reaches, not the unconstrained optimum.

Shapes: p, v (n, d) [m], [m/s]; est (n, 3, d) every agent's own leader estimate; goals
(n, d) [m] indexed by slot. Indices are 0-based.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.core.lyapunov import cost_to_go
from agent.core.slots import SlotView
from gscommon.scenario import CRITERIA

__all__ = ["AuctionResult", "CycleResult", "apply_cycles", "assignment_costs",
           "distributed_auction", "permutation_cycles"]


def assignment_costs(p: np.ndarray, v: np.ndarray, est: np.ndarray, goals: np.ndarray,
                     k1: float, k2: float, criterion: str) -> np.ndarray:
    """(n, n) C[i, k]: agent i's term of ``criterion`` if it held slot k (module doc).

    The sum of C[i, slot_of[i]] is what :func:`agent.core.assignment.pair_scores` sums over
    a pair, so an exchange's gain is the same number in both."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; expected one of {', '.join(CRITERIA)}")
    n = p.shape[0]
    if v.shape != p.shape or est.shape != (n, 3, p.shape[1]) or goals.shape != p.shape:
        raise ValueError(f"assignment_costs: expected p, v, goals (n, d) and est (n, 3, d), "
                         f"found {p.shape}, {v.shape}, {goals.shape}, {est.shape}")
    e1 = (p - est[:, 0])[:, None, :] - goals[None, :, :]
    e2 = (v - est[:, 1])[:, None, :] + k1 * e1
    if criterion == "paper":
        out: np.ndarray = np.sum(e1 * e1, axis=-1) + np.sum(e2 * e2, axis=-1)
        return out
    return cost_to_go(e1, e2, k1, k2)


@dataclass(frozen=True)
class AuctionResult:
    """The auction's assignment and what it cost in communication."""

    slot_of: np.ndarray  # (n,) agent -> slot; a permutation when ``converged``
    converged: bool
    rounds: int  # communication rounds (one broadcast slot per agent per round)
    broadcasts: int  # (agent, round) pairs in which the agent had something new to send
    entries_sent: int  # (goal, price, bidder) entries in those broadcasts
    bids: int
    eps: float  # the last phase's eps: the result is within n eps of the optimum
    phases: int

    def as_dict(self) -> dict[str, object]:
        return {"converged": self.converged, "rounds": self.rounds,
                "broadcasts": self.broadcasts, "entries_sent": self.entries_sent,
                "bids": self.bids, "eps": self.eps, "phases": self.phases}


def _neighbour_lists(comm: np.ndarray) -> list[np.ndarray]:
    n = comm.shape[0]
    return [np.flatnonzero(comm[i] | (np.arange(n) == i)) for i in range(n)]


class _Auction:
    """Every agent's local copies (row i = agent i's): price[i, k], bidder[i, k] of goal k,
    and mine[i], the goal agent i believes it holds (-1: none); what each last broadcast."""

    def __init__(self, benefit: np.ndarray, nbrs: list[np.ndarray]) -> None:
        n = benefit.shape[0]
        self.benefit, self.nbrs, self.n = benefit, nbrs, n
        self.price = np.zeros((n, n))
        self.bidder = np.full((n, n), -1, dtype=np.intp)
        self.mine = np.full(n, -1, dtype=np.intp)
        self.sent_price = self.price.copy()
        self.sent_bidder = self.bidder.copy()
        self.rounds = self.broadcasts = self.entries = self.bids = 0

    def communicate(self) -> None:
        """One round: each agent broadcasts the entries that changed since its last
        broadcast, then takes the max over itself and its neighbours of (price, bidder),
        ties to the higher bidder; an agent whose goal went to another loses it."""
        self.rounds += 1
        diff = (self.price != self.sent_price) | (self.bidder != self.sent_bidder)
        sending = diff.any(axis=1)
        self.broadcasts += int(np.count_nonzero(sending))
        self.entries += int(np.count_nonzero(diff))
        self.sent_price[sending] = self.price[sending]
        self.sent_bidder[sending] = self.bidder[sending]
        for i in range(self.n):
            nb = self.nbrs[i]
            pp = self.sent_price[nb]
            m = pp.max(axis=0)
            self.bidder[i] = np.where(pp == m, self.sent_bidder[nb], -1).max(axis=0)
            self.price[i] = m
        idx = np.arange(self.n)
        lost = (self.mine >= 0) & (self.bidder[idx, np.maximum(self.mine, 0)] != idx)
        self.mine[lost] = -1

    def bid(self, eps: float) -> int:
        """Every agent without a goal bids with its own prices (Bertsekas' bid: the best
        goal's price rises by best - second best + eps); returns how many bid."""
        free = np.flatnonzero(self.mine < 0)
        for i in free:
            val = self.benefit[i] - self.price[i]
            j = int(np.argmax(val))
            best = float(val[j])
            val[j] = -np.inf
            self.price[i, j] += best - float(val.max()) + eps
            self.bidder[i, j] = i
            self.mine[i] = j
        self.bids += int(free.size)
        return int(free.size)

    def agreed(self) -> bool:
        """Every agent holds a goal and every copy is the same (then a permutation)."""
        return bool(np.all(self.mine >= 0) and np.all(self.price == self.price[0])
                    and np.all(self.bidder == self.bidder[0]))

    def new_phase(self) -> None:
        """Eps-scaling: prices kept, every claim cleared."""
        self.bidder[:] = -1
        self.mine[:] = -1


def distributed_auction(cost: np.ndarray, comm: np.ndarray, rel_tol: float = 1e-4,
                        scale_factor: float = 5.0, max_rounds: int = 200_000,
                        ) -> AuctionResult:
    """Minimise sum_i cost[i, slot_of[i]] over permutations by the distributed auction of
    the module doc, messages only between ``comm`` neighbours ((n, n) bool, symmetric).

    The last phase's eps is ``rel_tol`` times the spread of ``cost`` divided by n, so the
    result is within rel_tol x spread of the optimum. Not converged (``converged`` False,
    ``slot_of`` then the partial claims, -1 unassigned) when the graph is disconnected or
    ``max_rounds`` is reached."""
    from scipy.sparse.csgraph import connected_components

    n = cost.shape[0]
    if cost.shape != (n, n) or comm.shape != (n, n):
        raise ValueError(f"distributed_auction: expected cost and comm (n, n), found "
                         f"{cost.shape} and {comm.shape}")
    if not np.all(np.isfinite(cost)):
        raise ValueError("distributed_auction: cost has non-finite entries")
    benefit = -np.asarray(cost, dtype=float)
    spread = float(benefit.max() - benefit.min()) if n else 0.0
    eps_final = max(rel_tol * spread / max(n, 1), 1e-300)
    if n <= 1 or spread == 0.0:
        return AuctionResult(np.arange(n), True, 0, 0, 0, 0, eps_final, 0)
    if connected_components(comm.astype(bool), directed=False)[0] > 1:
        # goals would be claimed independently in each component: no assignment results
        return AuctionResult(np.full(n, -1, dtype=np.intp), False, 0, 0, 0, 0, eps_final, 0)
    auc = _Auction(benefit, _neighbour_lists(comm.astype(bool)))
    eps = max(spread / 4.0, eps_final)
    phases = 0
    while True:
        phases += 1
        auc.bid(eps)
        while not auc.agreed():
            if auc.rounds >= max_rounds:
                return AuctionResult(auc.mine.copy(), False, auc.rounds, auc.broadcasts,
                                     auc.entries, auc.bids, eps, phases)
            auc.communicate()
            auc.bid(eps)
        if eps <= eps_final:
            break
        eps = max(eps / scale_factor, eps_final)
        auc.new_phase()
    return AuctionResult(auc.mine.copy(), True, auc.rounds, auc.broadcasts, auc.entries,
                         auc.bids, eps, phases)


def permutation_cycles(slot_from: np.ndarray, slot_to: np.ndarray) -> list[list[int]]:
    """The cycles (lists of agents) in which agents move from ``slot_from`` to ``slot_to``
    ((n,) permutations agent -> slot); agents that stay are left out. In a cycle
    [a0, a1, ...] agent a_m takes the slot a_(m+1) leaves."""
    n = slot_from.shape[0]
    holder = np.empty(n, dtype=np.intp)
    holder[slot_from] = np.arange(n)
    seen = np.zeros(n, dtype=bool)
    out: list[list[int]] = []
    for a in range(n):
        if seen[a] or slot_from[a] == slot_to[a]:
            continue
        cyc = []
        i = a
        while not seen[i]:
            seen[i] = True
            cyc.append(int(i))
            i = int(holder[slot_to[i]])
        out.append(cyc)
    return out


@dataclass(frozen=True)
class CycleResult:
    """What :func:`apply_cycles` did."""

    table: SlotView
    applied: tuple[tuple[int, ...], ...]  # cycles of agents, in the order applied
    skipped_range: int  # cycles left out: a control edge they create is longer than R
    skipped_gain: int  # cycles left out: no gain (within the auction's tolerance)
    cost_before: float
    cost_after: float

    def as_dict(self) -> dict[str, object]:
        return {"cycles_applied": len(self.applied),
                "cycle_lengths": sorted(len(c) for c in self.applied),
                "cycles_out_of_range": self.skipped_range, "cycles_no_gain": self.skipped_gain,
                "cost_before": self.cost_before, "cost_after": self.cost_after}


def apply_cycles(table: SlotView, target: np.ndarray, cost: np.ndarray, p: np.ndarray,
                 comm_range_m: float) -> CycleResult:
    """Move from ``table`` (a permutation) towards ``target`` ((n,) agent -> slot) one cycle
    at a time, best gain first, each only if every control edge it creates is within
    ``comm_range_m`` (module doc). ``table`` is not changed."""
    cur = table.slot_array()
    cost_before = float(cost[np.arange(cur.size), cur].sum())
    cycles = permutation_cycles(cur, np.asarray(target, dtype=np.intp))
    gains = [float(sum(cost[a, cur[a]] - cost[a, target[a]] for a in c)) for c in cycles]
    order = sorted(range(len(cycles)), key=lambda m: (-gains[m], cycles[m][0]))
    adj = table.graph.adjacency
    r2 = comm_range_m * comm_range_m
    slot_of = cur.copy()
    applied: list[tuple[int, ...]] = []
    skip_range = skip_gain = 0
    for m in order:
        cyc = cycles[m]
        if gains[m] <= 0.0:
            skip_gain += 1
            continue
        trial = slot_of.copy()
        for a in cyc:
            trial[a] = target[a]
        holder = np.empty_like(trial)
        holder[trial] = np.arange(trial.size)
        ok = True
        for a in cyc:
            for k in np.flatnonzero(adj[trial[a]]):
                b = int(holder[k])
                old_nb = adj[slot_of[a], slot_of[b]]
                if not old_nb and float(np.sum((p[a] - p[b]) ** 2)) > r2:
                    ok = False
                    break
            if not ok:
                break
        if not ok:
            skip_range += 1
            continue
        slot_of = trial
        applied.append(tuple(cyc))
    out = SlotView.of_slots(table.graph, slot_of)
    return CycleResult(out, tuple(applied), skip_range, skip_gain, cost_before,
                       float(cost[np.arange(slot_of.size), slot_of].sum()))
