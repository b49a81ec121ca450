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
import scipy.sparse as sp

from agent.core.lyapunov import cost_to_go
from agent.core.slots import SlotView
from gscommon.scenario import CRITERIA

__all__ = ["LOCAL_AUCTION_CANDIDATES", "LOCAL_AUCTION_MIN_N", "AuctionResult", "CycleResult",
           "apply_cycles", "assignment_costs", "distributed_auction", "mission_candidates",
           "permutation_cycles"]

# The mission-start auction is local (each agent bids over and relays its 16 cheapest goals)
# from 200 agents on: measured (bench/bench_assignment.py --auction-scaling,
# docs/paper-notes.md) it stays within 0.6 % of the optimum on the generated grids and
# spheres of 250 and 1,000 while the entries an agent sends grow ~N^0.2 instead of ~N^1.3
# (and its wall time in the simulator is 2.5 s at 1,000 instead of 61-67 s at 250); below
# 200 the global auction is exact and cheap
LOCAL_AUCTION_MIN_N = 200
LOCAL_AUCTION_CANDIDATES = 16


def mission_candidates(n: int) -> int | None:
    """``candidates`` of the mission-start auction of ``n`` agents (None: every goal)."""
    return LOCAL_AUCTION_CANDIDATES if n >= LOCAL_AUCTION_MIN_N else None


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
    candidates: int = 0  # goals each agent bid over and relayed (0: every goal)
    # the local auction's optimality certificate (distributed_auction): True when every
    # agent's check passed, so the result is within n eps of the global optimum too
    certified: bool = True
    # the bid budget (distributed_auction ``budget``; None: no limit): the agents the
    # auction left without a goal, which the completion placed, and each agent's
    # broadcasts (auction + completion), so a bench can report the busiest agent's
    budget: int | None = None
    stranded: int = 0
    sent_per_agent: np.ndarray | None = None

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "converged": self.converged, "rounds": self.rounds,
            "broadcasts": self.broadcasts, "entries_sent": self.entries_sent,
            "bids": self.bids, "eps": self.eps, "phases": self.phases,
            "candidates": self.candidates, "certified": self.certified}
        if self.budget is not None:  # summary.json keeps today's keys without a budget
            sent = self.sent_per_agent
            out |= {"budget": self.budget, "stranded": self.stranded,
                    "max_broadcasts_per_agent": int(sent.max()) if sent is not None
                    and sent.size else 0}
        return out


class _Auction:
    """Every agent's local copies (row i = agent i's): price[i, k], bidder[i, k] of goal k,
    and mine[i], the goal agent i believes it holds (-1: none).

    Sparse change propagation: only the entries an agent changed since its last broadcast
    travel (``pending``), and a neighbour's copy is updated from those alone, over the edge
    list (CSR) of the communication graph. That is the same synchronous max-consensus as
    taking, in every round, the element-wise maximum over each agent's whole neighbourhood:
    within an eps phase every copy's (price, bidder) only grows (lexicographically), so an
    entry a neighbour did not change since it last sent it is already no larger than ours.
    A round costs O(sum over changed entries of the sender's degree) instead of
    O(n^2 degree); tests/core/test_auction.py checks it round for round against the dense
    form.

    Relays. A pending entry's value (price, bidder b) is b's own bid of the current phase
    (a phase starts with every claim cleared, and merges only copy values), and b sent it
    to all its neighbours the round after it bid. So an agent that merged it relays it only
    to those of its neighbours that are not b's (``suppress_relays``); everyone else holds
    it already, so every copy is the same, round for round, as with every change relayed
    to every neighbour -- only the messages differ. On a complete graph nothing is
    relayed: an agent broadcasts only in the rounds after it bid."""

    def __init__(self, benefit: np.ndarray, comm: np.ndarray,
                 interest: np.ndarray | None = None, suppress_relays: bool = True,
                 budget: int | None = None) -> None:
        n = benefit.shape[0]
        self.benefit, self.n, self.comm = benefit, n, comm
        self.suppress_relays = suppress_relays
        self.interest = interest  # (n, n) bool: goals agent i bids over and relays; None: all
        if interest is None:
            # a changed entry goes to every neighbour of its sender
            adj = sp.csr_matrix(comm)
        else:
            # a changed entry of goal k goes only to the agents interested in k (then the
            # receivers in range are filtered): the work per entry is the number of agents
            # interested in a goal, not the sender's degree
            adj = sp.csc_matrix(interest)
            self.benefit = np.where(interest, benefit, -np.inf)
        self.indptr, self.indices = adj.indptr, adj.indices
        self.degree = np.diff(adj.indptr)
        self.price = np.zeros((n, n))
        self.bidder = np.full((n, n), -1, dtype=np.intp)
        self.mine = np.full(n, -1, dtype=np.intp)
        # flat indices i * n + k of the entries changed since their agent's last broadcast
        self.pending: list[np.ndarray] = []
        self.rounds = self.broadcasts = self.entries = self.bids = 0
        self.sent = np.zeros(n, dtype=np.int64)  # broadcasts per agent
        # bids each agent has left (distributed_auction ``budget``); None: no limit
        self.left: np.ndarray | None = None if budget is None else np.full(n, budget, np.int64)

    def communicate(self) -> None:
        """One round: each agent broadcasts the entries that changed since its last
        broadcast; each receiver keeps the larger (price, bidder) of its own and what it
        heard, ties to the higher bidder; an agent whose goal went to another loses it."""
        n = self.n
        self.rounds += 1
        flat = np.unique(np.concatenate(self.pending)) if self.pending else np.empty(0, int)
        self.pending = []
        if flat.size == 0:
            return
        src, goal = np.divmod(flat, n)
        if not self.suppress_relays:
            who = np.unique(src)
            self.broadcasts += int(who.size)
            self.sent[who] += 1
            self.entries += int(flat.size)
        pr, bd = self.price.ravel()[flat], self.bidder.ravel()[flat]
        # every (sender entry, receiver) pair: the receivers of entry m are
        # indices[indptr[r] : indptr[r + 1]], r = src[m] (its neighbours) or, in the local
        # auction, r = goal[m] (the agents interested in the goal, then those in range)
        row = src if self.interest is None else goal
        deg = self.degree[row]
        total = int(deg.sum())
        if total == 0:
            return
        first = np.repeat(self.indptr[row] - np.cumsum(deg) + deg, deg)
        dst = self.indices[first + np.arange(total)]
        pr, bd = np.repeat(pr, deg), np.repeat(bd, deg)
        goal_r = np.repeat(goal, deg)
        src_r = np.repeat(src, deg)
        if self.interest is not None:
            heard = self.comm[src_r, dst]
            dst, goal_r, pr, bd, src_r = (dst[heard], goal_r[heard], pr[heard], bd[heard],
                                          src_r[heard])
        if self.suppress_relays:
            # an entry's value (p, b) is b's own bid of this phase, which b sent to all its
            # neighbours the round after it bid: a relay is needed only by receivers that
            # are not b's neighbours (class doc, "relays")
            keep = (src_r == bd) | ((dst != bd) & ~self.comm[bd, dst])
            dst, goal_r, pr, bd, src_r = (dst[keep], goal_r[keep], pr[keep], bd[keep],
                                          src_r[keep])
            who = np.unique(src_r)
            self.broadcasts += int(who.size)
            self.sent[who] += 1
            self.entries += int(np.unique(src_r * n + goal_r).size)
            if dst.size == 0:
                return
        key = dst * n + goal_r
        order = np.lexsort((bd, pr, key))  # per receiver entry, the largest heard last
        key, pr, bd = key[order], pr[order], bd[order]
        last = np.append(key[1:] != key[:-1], True)
        key, pr, bd = key[last], pr[last], bd[last]
        cur_p, cur_b = self.price.ravel()[key], self.bidder.ravel()[key]
        up = (pr > cur_p) | ((pr == cur_p) & (bd > cur_b))
        key = key[up]
        self.price.ravel()[key] = pr[up]
        self.bidder.ravel()[key] = bd[up]
        self.pending.append(key)
        idx = np.arange(n)
        lost = (self.mine >= 0) & (self.bidder[idx, np.maximum(self.mine, 0)] != idx)
        self.mine[lost] = -1

    def bid(self, eps: float) -> int:
        """Every agent without a goal bids with its own prices (Bertsekas' bid: the best
        goal's price rises by best - second best + eps); returns how many bid. An agent's
        bid touches only its own row, so the bids of one round are computed together. With
        a budget, an agent that has spent it no longer bids."""
        free = np.flatnonzero(self.mine < 0 if self.left is None
                              else (self.mine < 0) & (self.left > 0))
        if free.size == 0:
            return 0
        if self.left is not None:
            self.left[free] -= 1
        val = self.benefit[free] - self.price[free]
        rows = np.arange(free.size)
        j = np.argmax(val, axis=1)
        best = val[rows, j]
        val[rows, j] = -np.inf
        second = val.max(axis=1)
        self.price[free, j] += best - second + eps
        self.bidder[free, j] = free
        self.pending.append(free * self.n + j)
        self.mine[free] = j
        self.bids += int(free.size)
        return int(free.size)

    def agreed(self) -> bool:
        """Every agent holds a goal and every copy is the same (then a permutation); in
        the local auction, every copy of the agents interested in the goal. With a budget,
        also: every agent without a goal has no bid left and nothing is left to send (a
        round in which nobody had anything new: every agent sees the phase end)."""
        if not np.all(self.mine >= 0):
            if self.left is None or np.any((self.mine < 0) & (self.left > 0)):
                return False
            return not self.pending
        if self.interest is None:
            return bool(np.all(self.price == self.price[0])
                        and np.all(self.bidder == self.bidder[0]))
        # nothing left to send: max-consensus is at its fixed point, and on each goal's
        # connected interested agents that is agreement (what the agents themselves can
        # see: a round in which nobody had anything new)
        return not self.pending

    def new_phase(self) -> None:
        """Eps-scaling: prices kept, every claim cleared. Every agent clears its own copy
        when the phase ends (the copies agree then), so nothing needs to be sent for it.

        With a budget, an agent that has spent it keeps its claim into the next phase (it
        could not win a goal back): its (price, bidder) entry stays in every copy -- every
        copy held it at the phase end -- and it announces the keep with one broadcast,
        counted. It can still be outbid, and then it is stranded."""
        keep = (np.zeros(self.n, dtype=bool) if self.left is None
                else (self.left == 0) & (self.mine >= 0))
        kept_goal = self.mine[keep]
        kept_bidder = self.bidder[:, kept_goal].copy()
        self.bidder[:] = -1
        self.bidder[:, kept_goal] = kept_bidder
        self.mine[~keep] = -1
        self.pending = []
        nk = int(np.count_nonzero(keep))
        self.broadcasts += nk
        self.entries += nk
        self.sent[keep] += 1

    def complete(self, cost: np.ndarray) -> int:
        """The budget's completion: the agents the auction left without a goal, in index
        order, each take the goal no claim holds that costs it least. Every agent can
        compute who they are from the common final copy (a goal without a bidder means an
        agent without a goal; the agents are the indices missing from the bidders), and
        each announces its pick with one broadcast after the lower-indexed ones (which it
        needs to know which goals are left). Returns how many there were."""
        left = np.flatnonzero(self.mine < 0)
        held = np.zeros(self.n, dtype=bool)
        held[self.mine[self.mine >= 0]] = True
        for i in left:
            k = int(np.argmin(np.where(held, np.inf, cost[i])))
            self.mine[i] = k
            held[k] = True
        self.broadcasts += int(left.size)
        self.entries += int(left.size)
        self.sent[left] += 1
        self.rounds += int(left.size)
        return int(left.size)


def _cheapest(cost: np.ndarray, m: int) -> np.ndarray:
    """(n, n) bool: each agent's ``m`` cheapest goals (ties to the lower index)."""
    n = cost.shape[0]
    interest = np.zeros((n, n), dtype=bool)
    interest[np.arange(n)[:, None], np.argsort(cost, axis=1, kind="stable")[:, :m]] = True
    return interest


def _local_feasible(interest: np.ndarray, comm: np.ndarray) -> bool:
    """The local auction can end: a permutation of candidate pairs exists (else prices rise
    forever) and every goal's interested agents are connected among themselves (its
    entries are relayed only by them)."""
    from scipy.sparse.csgraph import connected_components, maximum_bipartite_matching

    if np.any(maximum_bipartite_matching(sp.csr_matrix(interest)) < 0):
        return False
    for k in range(interest.shape[1]):
        who = np.flatnonzero(interest[:, k])
        if who.size > 1 and connected_components(comm[np.ix_(who, who)],
                                                 directed=False)[0] > 1:
            return False
    return True


def _certificate(cost: np.ndarray, interest: np.ndarray, auc: _Auction, eps: float) -> bool:
    """Every agent's local check (distributed_auction): its goal's cost and price against
    its cheapest goal outside K_i plus the lowest price of any goal (p_lo: one more
    min-consensus of a single number)."""
    idx = np.arange(cost.shape[0])
    held = cost[idx, auc.mine] + auc.price[idx, auc.mine]
    outside = np.where(interest, np.inf, cost).min(axis=1)
    floor = float(auc.price[idx, auc.mine].min())
    return bool(np.all(held <= outside + floor + eps))


def distributed_auction(cost: np.ndarray, comm: np.ndarray, rel_tol: float = 1e-4,
                        scale_factor: float = 5.0, max_rounds: int = 200_000, *,
                        candidates: int | None = None,
                        suppress_relays: bool = True,
                        budget: int | None = None) -> AuctionResult:
    """Minimise sum_i cost[i, slot_of[i]] over permutations by the distributed auction of
    the module doc, messages only between ``comm`` neighbours ((n, n) bool, symmetric).

    The last phase's eps is ``rel_tol`` times the spread of ``cost`` divided by n, so the
    result is within rel_tol x spread of the optimum. Not converged (``converged`` False,
    ``slot_of`` then the partial claims, -1 unassigned) when the graph is disconnected or
    ``max_rounds`` is reached.

    ``candidates`` = m < n makes it the local auction: agent i keeps prices of, bids over
    and relays only its m cheapest goals K_i (for the position costs: the goals nearest to
    it), so what an agent stores and sends does not grow with n. It solves the assignment
    restricted to those pairs (spread and eps from their costs), which needs a perfect
    matching among them and, for every goal, its interested agents connected among
    themselves (else not converged). Then every agent checks the certificate
    cost[i, a_i] + price[a_i] <= min over k not in K_i of cost[i, k] + p_lo + eps, with
    p_lo the lowest price of any goal (a min-consensus of one number; every goal is held,
    so its price is its holder's): no goal's price is below p_lo, so this is
    eps-complementary slackness for every goal outside K_i too, and when all pass
    (``certified``) the result is within n eps of the global optimum.

    ``suppress_relays`` (the default): an agent relays a changed entry only to neighbours
    that did not hear its bidder (``_Auction``, "relays"); the copies, rounds, bids and the
    result are the same as without, only ``broadcasts`` and ``entries_sent`` are fewer.

    ``budget`` = B bounds the bids of each agent over the whole auction (None, the default:
    no limit, today's auction). An agent that has spent it stops bidding and keeps what it
    holds into the next phase (``_Auction.new_phase``); a phase ends when nobody who could
    bid is free and nothing is left to send. A phase that ends with a goal unclaimed ends
    the auction (every agent sees it in the common copy): the agents without a goal take,
    in index order, the cheapest goal no claim holds (``_Auction.complete``). The result
    is a permutation with no optimality bound; ``stranded`` says how many were placed so,
    and the online exchanges are left to repair it."""
    from scipy.sparse.csgraph import connected_components

    n = cost.shape[0]
    if cost.shape != (n, n) or comm.shape != (n, n):
        raise ValueError(f"distributed_auction: expected cost and comm (n, n), found "
                         f"{cost.shape} and {comm.shape}")
    if not np.all(np.isfinite(cost)):
        raise ValueError("distributed_auction: cost has non-finite entries")
    if budget is not None and budget < 1:
        raise ValueError(f"distributed_auction: budget must be >= 1 bid per agent, "
                         f"found {budget}")
    if candidates is not None and candidates < 2:
        raise ValueError(f"distributed_auction: candidates must be >= 2 (a bid needs a "
                         f"second-best goal), found {candidates}")
    local = candidates is not None and candidates < n
    cost = np.asarray(cost, dtype=float)
    comm = comm.astype(bool) & ~np.eye(n, dtype=bool)
    m = int(candidates) if local and candidates is not None else 0
    interest = _cheapest(cost, m) if local else None
    cand = cost if interest is None else cost[interest]
    spread = float(cand.max() - cand.min()) if n else 0.0
    eps_final = max(rel_tol * spread / max(n, 1), 1e-300)
    if n <= 1 or spread == 0.0:
        return AuctionResult(np.arange(n), True, 0, 0, 0, 0, eps_final, 0, m)
    if connected_components(comm, directed=False)[0] > 1 or (
            interest is not None and not _local_feasible(interest, comm)):
        # goals would be claimed independently in each component, or (local) a goal's
        # bids could not reach everyone who wants it / no permutation of candidate pairs
        return AuctionResult(np.full(n, -1, dtype=np.intp), False, 0, 0, 0, 0, eps_final, 0,
                             m, False)
    auc = _Auction(-cost, comm, interest, suppress_relays, budget)
    eps = max(spread / 4.0, eps_final)
    phases = 0
    while True:
        phases += 1
        auc.bid(eps)
        while not auc.agreed():
            if auc.rounds >= max_rounds:
                return AuctionResult(auc.mine.copy(), False, auc.rounds, auc.broadcasts,
                                     auc.entries, auc.bids, eps, phases, m, False, budget,
                                     0, auc.sent.copy())
            auc.communicate()
            auc.bid(eps)
        if eps <= eps_final or np.any(auc.mine < 0):
            break
        eps = max(eps / scale_factor, eps_final)
        auc.new_phase()
    if budget is not None:
        # within n eps only when the budget never bound: a claim kept across a phase is
        # eps-complementary slack for the earlier phase's eps only, a completion for none
        exact = interest is None and bool(np.all(auc.left > 0)) if auc.left is not None \
            else False
        stranded = auc.complete(cost)
        return AuctionResult(auc.mine.copy(), True, auc.rounds, auc.broadcasts, auc.entries,
                             auc.bids, eps, phases, m, exact and stranded == 0,
                             budget, stranded, auc.sent.copy())
    certified = True if interest is None else _certificate(cost, interest, auc, eps)
    return AuctionResult(auc.mine.copy(), True, auc.rounds, auc.broadcasts, auc.entries,
                         auc.bids, eps, phases, m, certified, sent_per_agent=auc.sent.copy())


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
