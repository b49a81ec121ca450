"""The slot view (agent/core/slots.py): reconciliation rules, vacancy, and eq. (12)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.slots import SlotGraph, SlotView, join_claim
from tests.conftest import examples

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


@settings(max_examples=examples(200), deadline=None)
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


# ---------------------------------------------------------------- presence, faults


def _chain(n: int, leader: int = 0) -> SlotGraph:
    adj = np.zeros((n, n), dtype=int)
    for k in range(n - 1):
        adj[k, k + 1] = adj[k + 1, k] = 1
    lead = np.zeros(n, dtype=bool)
    lead[leader] = True
    return SlotGraph(adj, lead)


def test_an_absent_agent_holds_nothing_and_is_nobodys_neighbour() -> None:
    sv = SlotView.initial(_chain(4), me=1)
    assert sv.neighbours() == {0, 2}
    assert sv.set_present(2, False)
    assert not sv.set_present(2, False)  # no change
    assert sv.holder(2) is None and 2 in sv.vacant()
    assert sv.neighbours() == {0}
    assert sv.claim(2) == (2, 0)  # the claim is kept: a refill must beat its epoch
    assert sv.set_present(2, True) and sv.neighbours() == {0, 2}


def test_leader_path_needs_present_holders_up_to_a_leader_linked_slot() -> None:
    sv = SlotView.initial(_chain(4), me=3)
    assert sv.leader_path() and sv.leader_path(2)
    sv.set_present(0, False)  # the leader-linked slot's holder is gone: nobody has a path
    assert not any(sv.leader_path(a) for a in (1, 2, 3))
    sv.set_present(0, True)
    sv.set_present(1, False)  # a gap in the chain: those beyond it lose the path
    assert sv.leader_path(0) and not sv.leader_path(2) and not sv.leader_path(3)


def test_beaten_by_names_the_agent_whose_claim_wins_my_slot() -> None:
    sv = SlotView.initial(_chain(3), me=2)
    assert sv.beaten_by() is None
    sv.learn(0, 2, 5)  # agent 1 claims my slot 3 at a higher epoch
    assert sv.beaten_by() == 0 and sv.holder(2) == 0
    sv.set_present(0, False)
    assert sv.beaten_by() is None  # an absent claimant beats nobody
    sv.set_present(0, True)
    sv.move(2, 5)  # same epoch: the lower index wins
    assert sv.beaten_by() == 0


def test_join_claim_never_takes_a_held_slot() -> None:
    g = _chain(4)
    sv = SlotView(g, {0: (2, 3), 1: (1, 4), 2: (2, 0), 3: (3, 1)}, me=2)
    sv.set_present(2, False)  # the joiner listens, holding nothing
    # slot 3 (index 2) is held by agent 1 at epoch 3: the joiner's old slot is taken
    assert join_claim(sv, preferred=2) == (0, 5)  # the only vacant slot, above every epoch
    sv.set_present(0, False)  # agent 1 gone too: two vacancies
    assert join_claim(sv, preferred=2) == (2, 5)
    assert join_claim(sv, cost=lambda k: -k) == (2, 5)
    assert join_claim(sv, cost=lambda k: k) == (0, 5)
    full = SlotView.initial(g, me=2)
    full.learn(0, 2, 1)
    full.set_present(2, False)
    full.learn(0, 0, 2)
    assert join_claim(full) == (2, 3)  # its own slot came free again
    busy = SlotView(g, {0: (0, 0), 1: (1, 0), 2: (3, 0), 3: (2, 0)}, me=2)
    busy.learn(3, 3, 1)  # agent 4 holds slot 4 above the joiner's stale claim
    busy.set_present(2, False)
    assert join_claim(busy) == (2, 2)


def test_a_forgotten_claim_lets_a_restarted_agent_claim_lower_but_refills_stay_above() -> None:
    """Agent 3 held slot 4 at epoch 7 (the highest) and died: the others forget the claim;
    its new incarnation's claim (slot 2, epoch 3) is learnt although 3 < 7, and a refill of
    slot 4 still beats the old epoch."""
    sv = SlotView.initial(_chain(4), me=0)
    sv.learn(2, 3, 7)
    sv.learn(3, 2, 7)
    assert sv.forget(2) and not sv.forget(2) and not sv.forget(0)
    assert sv.claim(2) is None and sv.max_epoch(3) == 7 and sv.max_epoch() == 7
    assert 3 in sv.vacant()
    assert sv.learn(2, 1, 3) and sv.claim(2) == (1, 3)
    assert sv.copy().max_epoch(3) == 7


def test_knows_present_claims_ignores_the_absent() -> None:
    sv = SlotView.initial(_chain(3), me=0)
    assert sv.knows_present_claims()
    sv.forget(2)
    assert not sv.knows_present_claims()  # present (its token may be late) and unknown
    sv.set_present(2, False)
    assert sv.knows_present_claims()


# --------------------------------------------------------------------------- epoch bound

def test_a_claim_far_above_every_other_epoch_is_refused_and_counted():
    """Issue 11: "agent 5 holds slot 2, epoch 10000" — agent 5 heard at epoch 0 with every
    other claim at epoch <= 1 — is not learnt; a step the protocol can make is."""
    from agent.core.slots import epoch_allowance
    sv = SlotView.initial(_ring(), 0)
    k = epoch_allowance(5)
    assert sv.epoch_bound == k == 30
    sv.learn(1, 2, 1)
    sv.learn(2, 1, 1)  # a swap of 2 and 3 committed at epoch 1
    assert not sv.admits(4, 10_000)
    assert not sv.learn(4, 1, 10_000) and sv.epoch_jumps == 1
    assert sv.claim(4) == (4, 0) and sv.holder(1) == 2
    assert sv.learn(4, 1, 1 + k) and sv.holder(1) == 4  # within K of the others: learnt
    assert sv.epoch_jumps == 1


def test_an_insider_cannot_ratchet_on_its_own_claims():
    """M_j excludes j's own claim: each claim of j is bounded by what the others claim."""
    sv = SlotView.initial(_ring(), 0)
    k = sv.epoch_bound
    assert k is not None
    assert sv.learn(4, 1, k)
    assert not sv.learn(4, 1, k + 1)  # above the others' max (0) + K, whatever j had
    assert sv.learn(4, 1, k)  is False and sv.claim(4) == (1, k)  # a repeat: nothing new
    assert sv.admits(4, k)  # ... and still admitted (its samples are not dropped)
    sv.learn(2, 3, 5)
    assert sv.learn(4, 1, 5 + k)


def test_claims_without_evidence_are_learnt_unbounded():
    """Never heard, forgotten (its process went) or back from an absence (a partition, a
    restart): the view has no evidence of what it did, and learns its next claim."""
    sv = SlotView(_ring(), {0: (0, 0), 1: (1, 0), 2: (2, 0)}, 0)
    assert sv.learn(3, 3, 500)  # never heard
    assert not sv.learn(1, 1, 900)
    sv.set_present(1, False)
    sv.set_present(1, True)
    assert sv.learn(1, 1, 900) and not sv.learn(1, 1, 2_000)  # once, then bounded again
    sv.forget(2)
    assert sv.learn(2, 4, 5_000)
    assert sv.epoch_jumps == 2


def test_the_idealised_truth_and_an_explicit_none_are_unbounded():
    truth = SlotView.initial(_ring())
    assert truth.epoch_bound is None and truth.learn(3, 3, 10_000)
    sv = SlotView.initial(_ring(), 0).copy()
    assert sv.epoch_bound == 30
    assert SlotView(_ring(), {0: (0, 0)}, 0, epoch_bound=None).learn(1, 1, 10**6)


@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=1, max_size=60),
       st.integers(0, 2))
@settings(max_examples=examples(200), deadline=None)
def test_every_protocol_step_is_admitted(pairs, extra):
    """Every epoch the protocol makes — a swap's max(e_a, e_b) + 1, plus up to 2 more (fence,
    late commit) — learnt by a view that heard every step, is admitted."""
    truth = SlotView.initial(_ring())
    sv = SlotView.initial(_ring(), 0)
    for a, b in pairs:
        if a == b:
            continue
        truth = truth.swapped(a, b)
        for j in (a, b):
            s, e = truth.claim(j)  # type: ignore[misc]
            if j == 0:
                sv.move(s, e + extra)
            else:
                assert sv.admits(j, e + extra)
                sv.learn(j, s, e + extra)
    assert sv.epoch_jumps == 0


def test_the_unbounded_credit_is_used_up_by_the_next_claim_heard():
    """Back from an absence an agent's next claim is learnt unbounded — but hearing it at
    its known claim uses the credit up (the field marks everyone absent until its tokens
    come: a forgery arriving after the agent's first real broadcast must be bounded)."""
    sv = SlotView.initial(_ring(), 0)
    sv.set_present(4, False)
    sv.set_present(4, True)
    assert not sv.learn(4, 4, 0)  # its real claim, known: nothing new, credit used up
    assert not sv.learn(4, 1, 10_000) and sv.epoch_jumps == 1
