"""Algorithm 1: slot exchange, Assumption 6, the paper criterion's gap and cost_to_go."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core import (
    SlotGraph,
    SlotView,
    assumption6,
    comm_adjacency,
    evaluate_pair,
    select_swaps,
)
from agent.core.assignment import pair_scores
from agent.core.lyapunov import error_trajectory
from ground.sim.engine import LockstepSim, SimConfig


def _pentagon_table(pentagon) -> SlotView:
    return SlotView.initial(SlotGraph.of(pentagon))


def test_swap_exchanges_goals_and_neighbour_sets_as_eq12(pentagon):
    # ring 1-2-3-4-5-1; swapping agents 4 and 5 (indices 3, 4), which are adjacent
    t = _pentagon_table(pentagon)
    a, b = 3, 4
    na, nb = t.neighbours(a), t.neighbours(b)
    assert na == {2, 4} and nb == {3, 0}
    s = t.swapped(a, b)
    # eq. (12): alpha in N_bar_beta -> N_new_alpha = N_bar_beta - {alpha} + {beta}
    assert s.neighbours(a) == (nb - {a}) | {b}
    assert s.neighbours(b) == (na - {b}) | {a}
    # m = agent 3 (index 2) was a neighbour of 4, now of 5; agent 1 (index 0) the reverse
    assert s.neighbours(2) == {1, b}
    assert s.neighbours(0) == {1, a}
    assert s.slot_of(a) == 4 and s.slot_of(b) == 3
    # the leader link follows the slot
    s2 = t.swapped(0, 2)
    assert s2.leader_links().tolist() == [False, False, True, False, False]


def test_assumption6_matches_the_papers_remark_example():
    """The seven-agent example of the remark after Assumption 6 (alpha = 4, beta = 5)."""
    n = 7
    ctrl = {1: {4}, 2: {5}, 4: {1, 5}, 5: {2, 4}, 3: {6}, 6: {3, 7}, 7: {6}}
    comm_sets = {4: {1, 2, 3, 5}, 5: {1, 2, 4, 6}, 1: {4, 5}, 2: {4, 5}, 3: {4, 6},
                 6: {5, 3, 7}, 7: {6}}
    adj = np.zeros((n, n), dtype=np.int8)
    for i, js in ctrl.items():
        for j in js:
            adj[i - 1, j - 1] = adj[j - 1, i - 1] = 1
    comm = np.zeros((n, n), dtype=bool)
    for i, js in comm_sets.items():
        for j in js:
            comm[i - 1, j - 1] = comm[j - 1, i - 1] = True
    t = SlotView.initial(SlotGraph(adj, np.eye(n, dtype=bool)[0]))
    assert assumption6(t, comm, 3, 4)
    comm2 = comm.copy()
    comm2[4, 0] = comm2[0, 4] = False  # 1 in N_bar_4 - {5} but no longer in N_5
    assert not assumption6(t, comm2, 3, 4)


def test_every_paper_swap_lowers_v(pentagon):
    jumps = []
    for seed in range(1, 9):
        res = LockstepSim(pentagon, SimConfig(seed=seed, duration_s=1.0)).run()
        for sw in res.swaps:
            assert sw["e_cur"] > sw["e_new"]
            assert sw["V_after"] < sw["V_before"]
            # V(tau) = V(tau^-) - (e_cur - e_new) / 2 for one exchange at an instant
            np.testing.assert_allclose(sw["V_before"] - sw["V_after"],
                                       0.5 * (sw["e_cur"] - sw["e_new"]), rtol=1e-9)
            jumps.append(sw)
    assert jumps, "no seed produced a swap"


def _random_pairs(rng: np.random.Generator, m: int, k1: float):
    p = rng.normal(size=(m, 2, 2))
    v = rng.normal(size=(m, 2, 2))
    est = rng.normal(scale=0.3, size=(m, 2, 3, 2))
    ga = rng.normal(size=(m, 2))
    gb = rng.normal(size=(m, 2))
    return p, v, est, ga, gb


def _integral_v(e1, e2, k1, k2, t):
    tr1, tr2 = error_trajectory(e1, e2, k1, k2, t)
    return 0.5 * (np.sum(tr1**2, -1) + np.sum(tr2**2, -1))


def _pair_v_curves(p, v, est, ga, gb, k1, k2, t):
    from agent.core import error_surfaces

    cur = np.stack([ga, gb])
    new = np.stack([gb, ga])
    out = []
    for goals in (cur, new):
        e1, e2 = error_surfaces(p, v, est, goals, k1)
        out.append(_integral_v(e1[0], e2[0], k1, k2, t) + _integral_v(e1[1], e2[1], k1, k2, t))
    return out


def test_paper_criterion_can_accept_a_swap_that_later_raises_v():
    """Theorem 1 needs V_cur(t) > V_new(t) for t > tau; with k1 != k2 it can fail."""
    k1, k2 = 0.5, 1.0  # Example 1's gains
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 6.0, 61)
    found = None
    for _ in range(400):
        p, v, est, ga, gb = (x[0] for x in _random_pairs(rng, 1, k1))
        e_cur, e_new = evaluate_pair(p, v, est, ga, gb, k1, k2, "paper")
        if not e_cur > e_new:
            continue
        v_cur, v_new = _pair_v_curves(p, v, est, ga, gb, k1, k2, t)
        assert v_new[0] < v_cur[0]
        if np.any(v_new[1:] > v_cur[1:] * (1 + 1e-9)):
            found = (t[np.argmax(v_new > v_cur)], v_cur, v_new)
            break
    assert found is not None, "expected a counterexample to V_cur(t) > V_new(t)"
    # with k1 == k2 the ordering is preserved (V decays as exp(-2k t) for every direction)
    rng = np.random.default_rng(0)
    for _ in range(200):
        p, v, est, ga, gb = (x[0] for x in _random_pairs(rng, 1, 1.0))
        e_cur, e_new = evaluate_pair(p, v, est, ga, gb, 1.0, 1.0, "paper")
        if e_cur > e_new:
            v_cur, v_new = _pair_v_curves(p, v, est, ga, gb, 1.0, 1.0, t)
            assert np.all(v_new <= v_cur * (1 + 1e-9))


@pytest.mark.parametrize(("k1", "k2", "horizon_s", "points"),
                         [(0.5, 1.0, 40.0, 4001), (0.01, 5.0, 120.0, 12001),
                          (2.0, 0.3, 40.0, 4001)])
def test_cost_to_go_never_increases_the_remaining_integral_of_v(k1, k2, horizon_s, points):
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, horizon_s, points)
    accepted = paper_worse = 0
    for _ in range(300):
        p, v, est, ga, gb = (x[0] for x in _random_pairs(rng, 1, k1))
        v_cur, v_new = _pair_v_curves(p, v, est, ga, gb, k1, k2, t)
        j_cur, j_new = np.trapezoid(v_cur, t), np.trapezoid(v_new, t)
        c_cur, c_new = evaluate_pair(p, v, est, ga, gb, k1, k2, "cost_to_go")
        np.testing.assert_allclose([c_cur, c_new], [j_cur, j_new], rtol=2e-3)
        if c_cur > c_new:
            accepted += 1
            assert j_new < j_cur
        e_cur, e_new = evaluate_pair(p, v, est, ga, gb, k1, k2, "paper")
        if e_cur > e_new and j_new > j_cur:
            paper_worse += 1
    assert accepted > 50
    if abs(2 * k1 * k1 + k1 * k2 - 1.0) > 1e-12:
        # the paper's criterion accepts swaps that cost more in the future
        assert paper_worse > 0
    else:
        # Example 1's gains satisfy 2 k1^2 + k1 k2 = 1, which makes (1, k1) an eigenvector
        # of P; a goal exchange moves each agent's (e1, e2) along (1, k1) (zeta shifts by
        # k1 times the goal change), so both criteria rank every exchange the same way
        assert paper_worse == 0


def test_vectorised_scores_match_pairwise(pentagon):
    rng = np.random.default_rng(2)
    p = rng.normal(size=(5, 2))
    v = rng.normal(size=(5, 2))
    est = rng.normal(size=(5, 3, 2))
    goals = pentagon.goals
    pairs = np.array([[a, b] for a in range(5) for b in range(a + 1, 5)])
    for crit in ("paper", "cost_to_go"):
        cur, new = pair_scores(p, v, est, goals, pairs, 0.5, 1.0, crit)
        for m, (a, b) in enumerate(pairs):
            ref = evaluate_pair(p[[a, b]], v[[a, b]], est[[a, b]], goals[a], goals[b], 0.5, 1.0,
                                crit)
            np.testing.assert_allclose([cur[m], new[m]], ref)


def _spanning_from_leader(adj: np.ndarray, b: np.ndarray) -> bool:
    seen = set(np.flatnonzero(b).tolist())
    stack = list(seen)
    while stack:
        k = stack.pop()
        for m in np.flatnonzero(adj[k]):
            if int(m) not in seen:
                seen.add(int(m))
                stack.append(int(m))
    return len(seen) == adj.shape[0]


@st.composite
def _worlds(draw):
    n = draw(st.integers(2, 9))
    # random spanning tree over slots + extra edges
    adj = np.zeros((n, n), dtype=np.int8)
    for k in range(1, n):
        j = draw(st.integers(0, k - 1))
        adj[k, j] = adj[j, k] = 1
    for _ in range(draw(st.integers(0, n))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if i != j:
            adj[i, j] = adj[j, i] = 1
    leaders = np.zeros(n, dtype=bool)
    leaders[draw(st.integers(0, n - 1))] = True
    seed = draw(st.integers(0, 2**31 - 1))
    return adj, leaders, seed


@settings(max_examples=150, deadline=None)
@given(_worlds(), st.sampled_from(["paper", "cost_to_go"]), st.integers(1, 3))
def test_swaps_keep_a_permutation_and_a_spanning_tree(world, criterion, max_swaps):
    adj, leaders, seed = world
    n = adj.shape[0]
    rng = np.random.default_rng(seed)
    goals = rng.uniform(-2, 2, size=(n, 2))
    table = SlotView.initial(SlotGraph(adj, leaders))
    radius = 2.5
    for k in range(12):
        p = rng.uniform(-1.5, 1.5, size=(n, 2))
        v = rng.normal(size=(n, 2))
        est = rng.normal(scale=0.2, size=(n, 3, 2))
        comm = comm_adjacency(p, radius)
        before = table
        table, recs = select_swaps(0.1 * k, p, v, est, table, goals, 0.5, 1.0, radius,
                                   criterion, max_swaps)
        assert table.is_permutation()
        assert _spanning_from_leader(table.control_adjacency(), table.leader_links())
        assert len(recs) <= max_swaps
        touched: set[int] = set()
        for r in recs:
            a, b = r.agents
            assert assumption6(before, comm, a, b)
            assert r.e_cur > r.e_new
            parts = {a, b} | before.neighbours(a) | before.neighbours(b)
            assert not parts & touched  # one swap per agent and per neighbourhood
            touched |= parts
            # the new control edges of alpha and beta are communication edges
            for x in (a, b):
                for m in table.neighbours(x):
                    assert comm[x, m]
