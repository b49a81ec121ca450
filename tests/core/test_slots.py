"""The slot view (agent/core/slots.py): reconciliation rules, vacancy, and eq. (12)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.slots import SlotGraph, SlotView

RING5 = np.array([[0, 1, 0, 0, 1], [1, 0, 1, 0, 0], [0, 1, 0, 1, 0], [0, 0, 1, 0, 1],
                  [1, 0, 0, 1, 0]])


def _ring() -> SlotGraph:
    return SlotGraph(RING5, np.array([True, False, False, False, False]))


@st.composite
def _graphs(draw: st.DrawFn) -> SlotGraph:
    n = draw(st.integers(2, 9))
    adj = np.zeros((n, n), dtype=np.int8)
    for i in range(1, n):  # a spanning tree, plus random extra edges
        j = draw(st.integers(0, i - 1))
        adj[i, j] = adj[j, i] = 1
    for i in range(n):
        for j in range(i + 1, n):
            if draw(st.booleans()) and draw(st.booleans()):
                adj[i, j] = adj[j, i] = 1
    lead = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    return SlotGraph(adj, lead)


def test_initial_view_neighbours_and_leader_link():
    sv = SlotView.initial(_ring(), me=0)
    assert sv.neighbours() == {1, 4} and sv.neighbours(2) == {1, 3}
    assert sv.leader_linked() and not sv.leader_linked(3)
    assert sv.vacant() == frozenset() and sv.is_permutation()
    np.testing.assert_array_equal(sv.control_adjacency(), RING5)


def test_learn_keeps_the_newest_claim_and_never_my_own():
    sv = SlotView.initial(_ring(), me=0)
    assert sv.learn(3, 1, 2) and sv.claim(3) == (1, 2)
    assert not sv.learn(3, 4, 2) and not sv.learn(3, 4, 1)  # not newer: kept
    assert not sv.learn(0, 3, 9) and sv.claim(0) == (0, 0)  # mine changes only by move
    assert not sv.learn(7, 1, 5) and not sv.learn(2, 5, 5)  # outside the graph
    # 3 left slot 3 for slot 1 (epoch 2): it holds slot 1 over agent 1 (epoch 0), slot 3
    # is vacant until its new holder is heard of
    assert sv.holder(1) == 3 and sv.vacant() == {3} and not sv.is_permutation()
    assert sv.neighbours() == {3, 4} and sv.neighbours(2) == {3}
    v0 = sv.version
    sv.move(2, 1)
    assert (sv.slot, sv.epoch) == (2, 1) and sv.version > v0 and sv.leader_linked() is False


def test_equal_epochs_go_to_the_lower_index_and_fresh_filters():
    sv = SlotView(_ring(), {0: (0, 0), 2: (1, 3), 1: (1, 3), 4: (4, 0)}, me=0)
    assert sv.holder(1) == 1  # an unresolved conflict: the lower index
    assert sv.neighbours() == {1, 4} and sv.neighbours(fresh={4}) == {4}


def test_invalid_views_are_refused():
    with pytest.raises(ValueError):
        SlotView(_ring(), {0: (0, 0)}, me=1)
    with pytest.raises(ValueError):
        SlotView(_ring(), {0: (5, 0)})
    with pytest.raises(ValueError):
        SlotView.of_slots(_ring(), [0, 1, 1, 3, 4])
    with pytest.raises(ValueError):
        SlotView.initial(_ring()).neighbours()  # nobody's view: name the agent
    with pytest.raises(ValueError):
        SlotView(_ring(), {0: (0, 0)}).slot_array()
    with pytest.raises(ValueError):
        SlotGraph(RING5, np.ones(4, dtype=bool))


def _eq12(old: SlotView, a: int, b: int, x: int) -> frozenset[int]:
    """The paper's new neighbour set of agent x after alpha = a and beta = b exchange goals
    and neighbours (eq. (12)), written out case by case from the old sets."""
    na, nb = old.neighbours(a), old.neighbours(b)
    swap = {a: b, b: a}
    if x == a:
        return (nb - {a}) | {b} if a in nb else nb
    if x == b:
        return (na - {b}) | {a} if b in na else na
    if x in na | nb:  # m in N_bar_a u N_bar_b - {a, b}: alpha and beta trade places
        return frozenset(swap.get(j, j) for j in old.neighbours(x))
    return old.neighbours(x)


@settings(max_examples=200, deadline=None)
@given(_graphs(), st.data())
def test_any_exchanges_keep_a_permutation_and_follow_eq12(graph, data):
    n = graph.n
    sv = SlotView.of_slots(graph, data.draw(st.permutations(range(n))))
    epochs = {a: 0 for a in range(n)}
    for _ in range(data.draw(st.integers(1, 12))):
        a = data.draw(st.integers(0, n - 1))
        b = data.draw(st.sampled_from([k for k in range(n) if k != a]))
        new = sv.swapped(a, b)
        assert sv.is_permutation()  # the old view is unchanged
        assert new.is_permutation() and new.vacant() == frozenset()
        assert sorted(new.holders().items()) == sorted((s, x) for x, s in
                                                       enumerate(new.slot_array()))
        assert (new.slot_of(a), new.slot_of(b)) == (sv.slot_of(b), sv.slot_of(a))
        assert new.epoch_of(a) == new.epoch_of(b) == max(epochs[a], epochs[b]) + 1
        epochs[a] = epochs[b] = new.epoch_of(a)
        for x in range(n):
            assert new.neighbours(x) == _eq12(sv, a, b, x), (a, b, x)
            assert new.leader_linked(x) == graph.leader_linked(new.slot_of(x))
        adj = new.control_adjacency()
        assert all(adj[x, j] for x in range(n) for j in new.neighbours(x))
        assert int(adj.sum()) == sum(len(new.neighbours(x)) for x in range(n))
        sv = new
