"""The auction policy's core (agent/core/auction.py): the distributed auction's optimality
against scipy's Hungarian solver, its cycles under Assumption 6, its cost matrix against
Algorithm 1's pair scores."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from agent.core.assignment import pair_scores
from agent.core.auction import (
    apply_cycles,
    assignment_costs,
    distributed_auction,
    permutation_cycles,
)
from agent.core.slots import SlotGraph, SlotView


def _connected_graph(rng: np.random.Generator, n: int, extra: float) -> np.ndarray:
    """A random spanning tree plus each other edge with probability ``extra``."""
    comm = rng.random((n, n)) < extra
    comm = comm | comm.T
    order = rng.permutation(n)
    for m in range(1, n):
        a, b = order[m], order[rng.integers(0, m)]
        comm[a, b] = comm[b, a] = True
    np.fill_diagonal(comm, False)
    return comm


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 9), seed=st.integers(0, 2**32 - 1),
       extra=st.floats(0.0, 1.0), integer=st.booleans())
def test_auction_is_within_n_eps_of_the_hungarian_optimum(n, seed, extra, integer):
    rng = np.random.default_rng(seed)
    cost = rng.integers(0, 20, (n, n)).astype(float) if integer else rng.exponential(3, (n, n))
    comm = _connected_graph(rng, n, extra)
    res = distributed_auction(cost, comm)
    assert res.converged
    assert sorted(res.slot_of.tolist()) == list(range(n))
    rows, cols = linear_sum_assignment(cost)
    optimum = cost[rows, cols].sum()
    got = cost[np.arange(n), res.slot_of].sum()
    assert got <= optimum + n * res.eps + 1e-9 * max(1.0, optimum)


def test_auction_messages_stay_between_neighbours_and_are_counted():
    # a path 0-1-2-3: prices reach the far end only through the middle agents, so the
    # auction needs several rounds, each agent broadcasting at most once per round
    rng = np.random.default_rng(3)
    cost = rng.uniform(0, 10, (4, 4))
    comm = np.zeros((4, 4), dtype=bool)
    for a in range(3):
        comm[a, a + 1] = comm[a + 1, a] = True
    res = distributed_auction(cost, comm)
    assert res.converged and res.rounds >= 3
    assert 0 < res.broadcasts <= 4 * res.rounds
    rows, cols = linear_sum_assignment(cost)
    assert cost[np.arange(4), res.slot_of].sum() <= cost[rows, cols].sum() + 4 * res.eps


def test_disconnected_graph_gives_no_assignment():
    cost = np.arange(16.0).reshape(4, 4)
    comm = np.zeros((4, 4), dtype=bool)
    comm[0, 1] = comm[1, 0] = comm[2, 3] = comm[3, 2] = True
    res = distributed_auction(cost, comm)
    assert not res.converged and res.rounds == 0


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"expected cost and comm \(n, n\)"):
        distributed_auction(np.zeros((3, 3)), np.zeros((2, 2), dtype=bool))
    with pytest.raises(ValueError, match="non-finite"):
        distributed_auction(np.full((2, 2), np.nan), np.ones((2, 2), dtype=bool))


def test_permutation_cycles():
    start = np.array([0, 1, 2, 3, 4])
    target = np.array([1, 2, 0, 3, 4])  # 0 -> slot 1 (held by 1) -> slot 2 (held by 2) -> 0
    assert permutation_cycles(start, target) == [[0, 1, 2]]
    assert permutation_cycles(start, start) == []
    assert permutation_cycles(np.array([1, 0]), np.array([0, 1])) == [[0, 1]]


def _pentagon_like_table(n: int) -> SlotView:
    adj = np.zeros((n, n), dtype=np.int8)
    for k in range(n):
        adj[k, (k + 1) % n] = adj[(k + 1) % n, k] = 1
    leader = np.zeros(n, dtype=bool)
    leader[0] = True
    return SlotView.initial(SlotGraph(adj, leader))


def test_cycles_apply_best_first_and_never_raise_the_cost():
    rng = np.random.default_rng(7)
    n = 6
    table = _pentagon_like_table(n)
    cost = rng.uniform(0, 5, (n, n))
    p = rng.uniform(-1, 1, (n, 2))
    rows, cols = linear_sum_assignment(cost)
    target = np.empty(n, dtype=np.intp)
    target[rows] = cols
    out = apply_cycles(table, target, cost, p, comm_range_m=100.0)
    assert out.table.is_permutation()
    assert out.cost_after <= out.cost_before
    assert np.array_equal(out.table.slot_array(), target)  # everything in range: the optimum
    assert out.cost_after == pytest.approx(cost[rows, cols].sum())


def test_a_cycle_that_needs_an_edge_out_of_range_is_left_out():
    # ring of 5 slots; agents 0, 1 near each other, far from 2, 3, 4. The optimum swaps
    # 0 <-> 2: agent 0 would then hold slot 2 beside the holder of slot 3 (agent 3), a new
    # control edge 10 m long with R = 2: not allowed (Assumption 6)
    table = _pentagon_like_table(5)
    p = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0], [10.5, 0.0], [10.0, 0.5]])
    cost = np.ones((5, 5))
    cost[0, 2] = cost[2, 0] = 0.0
    target = np.array([2, 1, 0, 3, 4])
    out = apply_cycles(table, target, cost, p, comm_range_m=2.0)
    assert out.skipped_range == 1 and out.applied == ()
    assert np.array_equal(out.table.slot_array(), np.arange(5))
    # with a range that covers everyone the same cycle is applied
    assert apply_cycles(table, target, cost, p, comm_range_m=20.0).applied == ((0, 2),)


@pytest.mark.parametrize("criterion", ["paper", "cost_to_go"])
def test_cost_matrix_sums_to_algorithm_1_pair_scores(criterion):
    rng = np.random.default_rng(11)
    n, d = 5, 3
    p, v = rng.normal(size=(n, d)), rng.normal(size=(n, d))
    est = rng.normal(size=(n, 3, d))
    goals = rng.normal(size=(n, d))
    cost = assignment_costs(p, v, est, goals, 0.5, 1.0, criterion)
    slot_of = rng.permutation(n)
    pairs = np.array([[a, b] for a in range(n) for b in range(a + 1, n)])
    e_cur, e_new = pair_scores(p, v, est, goals[slot_of], pairs, 0.5, 1.0, criterion)
    a, b = pairs[:, 0], pairs[:, 1]
    np.testing.assert_allclose(e_cur, cost[a, slot_of[a]] + cost[b, slot_of[b]], rtol=1e-12)
    np.testing.assert_allclose(e_new, cost[a, slot_of[b]] + cost[b, slot_of[a]], rtol=1e-12)
    with pytest.raises(ValueError, match="unknown criterion"):
        assignment_costs(p, v, est, goals, 0.5, 1.0, "best")


def _dense_auction(cost: np.ndarray, comm: np.ndarray, rel_tol: float = 1e-4,
                   scale_factor: float = 5.0) -> tuple[np.ndarray, int, int, int, int]:
    """The auction as first written (every agent's whole copy against its whole
    neighbourhood each round, one agent's bid at a time): the reference the sparse form must
    reproduce round for round. Returns (slot_of, rounds, broadcasts, bids, phases)."""
    n = cost.shape[0]
    benefit = -cost
    spread = float(benefit.max() - benefit.min())
    eps_final = max(rel_tol * spread / n, 1e-300)
    nbrs = [np.flatnonzero(comm[i] | (np.arange(n) == i)) for i in range(n)]
    price, bidder = np.zeros((n, n)), np.full((n, n), -1, dtype=np.intp)
    mine = np.full(n, -1, dtype=np.intp)
    sent_p, sent_b = price.copy(), bidder.copy()
    rounds = broadcasts = bids = phases = 0

    def bid(eps: float) -> None:
        nonlocal bids
        for i in np.flatnonzero(mine < 0):
            val = benefit[i] - price[i]
            j = int(np.argmax(val))
            best = float(val[j])
            val[j] = -np.inf
            price[i, j] += best - float(val.max()) + eps
            bidder[i, j] = i
            mine[i] = j
            bids += 1

    eps = max(spread / 4.0, eps_final)
    while True:
        phases += 1
        bid(eps)
        while not (np.all(mine >= 0) and np.all(price == price[0])
                   and np.all(bidder == bidder[0])):
            rounds += 1
            sending = ((price != sent_p) | (bidder != sent_b)).any(axis=1)
            broadcasts += int(np.count_nonzero(sending))
            sent_p[sending], sent_b[sending] = price[sending], bidder[sending]
            for i in range(n):
                pp = sent_p[nbrs[i]]
                m = pp.max(axis=0)
                bidder[i] = np.where(pp == m, sent_b[nbrs[i]], -1).max(axis=0)
                price[i] = m
            idx = np.arange(n)
            lost = (mine >= 0) & (bidder[idx, np.maximum(mine, 0)] != idx)
            mine[lost] = -1
            bid(eps)
        if eps <= eps_final:
            return mine.copy(), rounds, broadcasts, bids, phases
        eps = max(eps / scale_factor, eps_final)
        bidder[:] = -1
        mine[:] = -1


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1), extra=st.floats(0.0, 1.0),
       integer=st.booleans())
def test_sparse_propagation_is_the_dense_max_consensus_round_for_round(n, seed, extra,
                                                                        integer):
    """Only changed entries travel (agent/core/auction.py ``_Auction``): the same
    assignment, rounds, broadcasts and bids as exchanging whole copies every round."""
    rng = np.random.default_rng(seed)
    cost = rng.integers(0, 6, (n, n)).astype(float) if integer else rng.exponential(3, (n, n))
    comm = _connected_graph(rng, n, extra)
    res = distributed_auction(cost, comm, suppress_relays=False)
    slot_of, rounds, broadcasts, bids, phases = _dense_auction(cost, comm)
    assert res.slot_of.tolist() == slot_of.tolist()
    assert (res.rounds, res.broadcasts, res.bids, res.phases) == (rounds, broadcasts, bids,
                                                                  phases)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 30), seed=st.integers(0, 2**32 - 1), extra=st.floats(0.0, 1.0),
       local=st.booleans())
def test_relaying_only_to_who_did_not_hear_the_bidder_changes_only_the_messages(
        n, seed, extra, local):
    """suppress_relays: the same assignment, bids and phases as relaying every
    change to every neighbour, with no more broadcasts or entries; on a complete graph an
    agent broadcasts only after its own bids (at most one broadcast per bid)."""
    rng = np.random.default_rng(seed)
    cost = rng.exponential(3, (n, n))
    comm = _connected_graph(rng, n, extra)
    m = 4 if local else None
    full = distributed_auction(cost, comm, candidates=m, suppress_relays=False)
    sup = distributed_auction(cost, comm, candidates=m)
    assert sup.slot_of.tolist() == full.slot_of.tolist()
    assert (sup.bids, sup.phases, sup.converged) == (full.bids, full.phases, full.converged)
    # the global auction ends when the copies agree (the same round); the local one on a
    # round in which nobody sent anything, which comes a round sooner once relays are quiet
    assert sup.rounds == full.rounds if m is None else sup.rounds <= full.rounds
    assert sup.broadcasts <= full.broadcasts and sup.entries_sent <= full.entries_sent
    complete = ~np.eye(n, dtype=bool)
    one = distributed_auction(cost, complete, candidates=m)
    assert one.slot_of.tolist() == distributed_auction(
        cost, complete, candidates=m, suppress_relays=False).slot_of.tolist()
    assert one.broadcasts <= one.bids and one.entries_sent <= one.bids


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 40), m=st.integers(2, 12), seed=st.integers(0, 2**32 - 1),
       radius=st.floats(0.3, 3.0))
def test_local_auction_certified_means_globally_optimal(n, m, seed, radius):
    """candidates = m: each agent bids over and relays only its m cheapest goals. When it
    converges it is a permutation; when certified, within n eps of the global optimum."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 3, (n, 2))
    goals = rng.uniform(0, 3, (n, 2))
    cost = np.sum((p[:, None] - goals[None]) ** 2, axis=-1)
    comm = np.sum((p[:, None] - p[None]) ** 2, axis=-1) <= radius ** 2
    np.fill_diagonal(comm, False)
    res = distributed_auction(cost, comm, candidates=m)
    if m >= n:
        assert res.candidates == 0 and res.certified == res.converged  # the global auction
    if not res.converged:
        assert not res.certified
        return
    assert sorted(res.slot_of.tolist()) == list(range(n))
    near = np.argsort(cost, axis=1, kind="stable")[:, :m]
    assert all(res.slot_of[i] in near[i] for i in range(n)) or m >= n
    if res.certified:
        rows, cols = linear_sum_assignment(cost)
        got = cost[np.arange(n), res.slot_of].sum()
        assert got <= cost[rows, cols].sum() + n * res.eps + 1e-9


def test_local_auction_refuses_too_few_candidates_and_certifies_a_clear_case():
    with pytest.raises(ValueError, match="candidates must be >= 2"):
        distributed_auction(np.zeros((3, 3)), np.ones((3, 3), dtype=bool), candidates=1)
    # agents on a line, each beside its own goal: the nearest 3 goals suffice, and the
    # far goals cost more than any price the auction reaches
    n = 30
    x = np.arange(n, dtype=float) * 2.0
    cost = (x[:, None] - x[None] - 0.1) ** 2
    comm = np.abs(x[:, None] - x[None]) <= 4.5
    np.fill_diagonal(comm, False)
    res = distributed_auction(cost, comm, candidates=3)
    assert res.converged and res.certified and res.slot_of.tolist() == list(range(n))
    glob = distributed_auction(cost, comm)
    assert res.entries_sent < glob.entries_sent / 5  # what travels is the 3 goals' entries


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1), extra=st.floats(0.0, 1.0))
def test_an_unbounded_budget_is_todays_auction_bit_for_bit(n, seed, extra):
    """``budget`` None (the default) and a budget that never binds give today's auction:
    the same assignment, rounds, bids and messages; only a binding budget changes it."""
    rng = np.random.default_rng(seed)
    cost = rng.exponential(3, (n, n))
    comm = _connected_graph(rng, n, extra)
    base = distributed_auction(cost, comm)
    for b in (None, 10**9):
        res = distributed_auction(cost, comm, budget=b)
        assert np.array_equal(res.slot_of, base.slot_of)
        assert (res.rounds, res.bids, res.broadcasts, res.entries_sent, res.eps) == (
            base.rounds, base.bids, base.broadcasts, base.entries_sent, base.eps)
        assert res.certified and res.stranded == 0
    assert set(base.as_dict()) == {"converged", "rounds", "broadcasts", "entries_sent",
                                   "bids", "eps", "phases", "candidates", "certified"}


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1), budget=st.integers(1, 4))
def test_a_binding_budget_still_ends_in_a_permutation_within_its_bids(n, seed, budget):
    rng = np.random.default_rng(seed)
    cost = rng.exponential(3, (n, n))
    comm = _connected_graph(rng, n, 0.3)
    res = distributed_auction(cost, comm, budget=budget)
    assert res.converged and sorted(res.slot_of.tolist()) == list(range(n))
    assert res.bids <= budget * n
    assert res.as_dict()["budget"] == budget
    if res.stranded:
        assert not res.certified


def test_agents_a_budget_strands_take_the_cheapest_free_goal_in_index_order():
    """Everyone wants goal 0 most, goal 1 next, ...; with one bid each, the highest index
    wins goal 0 (ties to the higher bidder) and the rest, in index order, take what is left
    cheapest: agent 0 goal 1, agent 1 goal 2, ..."""
    n = 5
    cost = np.tile(np.arange(n, dtype=float), (n, 1))
    comm = ~np.eye(n, dtype=bool)
    res = distributed_auction(cost, comm, budget=1)
    assert res.slot_of.tolist() == [1, 2, 3, 4, 0]
    assert res.stranded == n - 1 and res.bids == n
    assert res.sent_per_agent is not None and res.sent_per_agent.tolist() == [2] * (n - 1) + [1]


def test_a_budget_below_one_bid_is_refused():
    with pytest.raises(ValueError, match="budget"):
        distributed_auction(np.eye(3), np.ones((3, 3), dtype=bool), budget=0)
