"""Unit tests of a participant's vote (agent/core/swap_vote.py), without a SwapAgent.

Four slots on a ring 0-1-2-3-0 (square goals), agent i claims slot i at epoch 0. Agent 0
(alpha, slot a = 0) asks agent 1 (beta, slot b = 1) to swap; agents 2 and 3 are the members
(slot 2 is adjacent to b, slot 3 to a).
"""

from __future__ import annotations

import numpy as np
import pytest

from agent.core.assignment import evaluate_pair
from agent.core.slots import SlotView
from agent.core.swap_messages import Broadcast, Member, Prepare, TxnId
from agent.core.swap_types import LocalView, SwapConfig, SwapTimers
from agent.core.swap_vote import (
    evaluate_prepare,
    fresh_broadcasts,
    local_picture,
    member_check,
    partner_check,
)

GOALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
RING = np.array([[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]], dtype=np.int8)
CFG = SwapConfig(GOALS, RING, k1=0.5, k2=1.0)
TM = SwapTimers()
T = 1.0
SWAPPED = GOALS[[1, 0, 2, 3]]  # agents 0 and 1 on each other's goals: the swap pays


def bcast(j: int, t: float, p: np.ndarray, slot: int | None = None, epoch: int = 0) -> Broadcast:
    return Broadcast(j, t, j if slot is None else slot, epoch, None, p[j], np.zeros(2),
                     np.zeros((3, 2)), frozenset(k for k in range(4) if k != j))


def view(i: int, p: np.ndarray, hears: tuple[int, ...] = (0, 1, 2, 3),
         t: float = T) -> LocalView:
    nb = tuple(bcast(j, t, p) for j in hears if j != i)
    return LocalView(i, p[i], np.zeros(2), np.zeros((3, 2)), nb)


def own(i: int, slot: int | None = None, epoch: int = 0) -> SlotView:
    return SlotView(CFG.graph, {i: (i if slot is None else slot, epoch)}, i)


def prepare(p: np.ndarray, t: float = T, epoch_b: int = 0,
            members: tuple[Member, ...] = (Member(2, 2, 0), Member(3, 3, 0))) -> Prepare:
    return Prepare(TxnId(0, 1), t, 1, 0, 0, 1, epoch_b, members, tuple(map(float, p[0])),
                   (0.0, 0.0), (0.0,) * 6, (1, 2, 3), 0.0, 0.0)


def test_the_partner_votes_yes_when_the_swap_lowers_the_criterion():
    vote = evaluate_prepare(T, prepare(SWAPPED), own(1), view(1, SWAPPED), CFG)
    assert (vote.txn, vote.src, vote.yes, vote.reason) == (TxnId(0, 1), 1, True, "ok")
    # alpha's state from the PREPARE, beta's own: both move onto their goals (e_new = 0)
    z = np.zeros((2, 3, 2))
    expected = evaluate_pair(SWAPPED[:2], np.zeros((2, 2)), z, GOALS[0], GOALS[1], 0.5, 1.0,
                             "paper")
    assert (vote.e_cur, vote.e_new) == expected and vote.e_cur > vote.e_new == 0.0


def test_the_partner_votes_no_with_its_reason():
    # everybody on their own goals: swapping 0 and 1 would raise the criterion
    vote = evaluate_prepare(T, prepare(GOALS), own(1), view(1, GOALS), CFG)
    assert (vote.yes, vote.reason) == (False, "criterion") and vote.e_cur <= vote.e_new
    # its claim is not the one the PREPARE names
    vote = evaluate_prepare(T, prepare(SWAPPED, epoch_b=3), own(1), view(1, SWAPPED), CFG)
    assert (vote.yes, vote.reason, vote.e_cur, vote.e_new) == (False, "stale", 0.0, 0.0)
    # it does not hear alpha (Assumption 6)
    vote = evaluate_prepare(T, prepare(SWAPPED), own(1), view(1, SWAPPED, hears=(2, 3)), CFG)
    assert (vote.yes, vote.reason) == (False, "assumption6")
    # the initiator's member list misses slot 2's holder, whom the partner hears
    pr = prepare(SWAPPED, members=(Member(3, 3, 0),))
    assert partner_check(T, pr, own(1), view(1, SWAPPED), {0, 2, 3}, CFG) == "stale"
    # too old a PREPARE, or no local view yet
    late = prepare(SWAPPED, t=T - TM.vote_timeout_s - 0.01)
    assert evaluate_prepare(T, late, own(1), view(1, SWAPPED), CFG).reason == "late"
    assert evaluate_prepare(T, prepare(SWAPPED), own(1), None, CFG).reason == "no_view"


def test_a_member_checks_its_claim_and_hears_its_new_neighbour():
    pr = prepare(SWAPPED)
    for m in (2, 3):
        vote = evaluate_prepare(T, pr, own(m), view(m, SWAPPED), CFG)
        assert (vote.src, vote.yes, vote.reason, vote.e_cur) == (m, True, "ok", 0.0)
    # slot 2 (next to b) gets alpha as a neighbour: it must hear 0, not 1
    assert member_check(pr, own(2), {1, 3}, CFG) == (False, "assumption6")
    assert member_check(pr, own(2), {0}, CFG) == (True, "ok")
    # slot 3 (next to a) gets beta
    assert member_check(pr, own(3), {0, 2}, CFG) == (False, "assumption6")
    # a member whose claim moved on since the initiator's picture
    assert member_check(pr, own(2, epoch=1), {0, 1, 3}, CFG) == (False, "stale")


def test_a_stale_broadcast_is_not_heard():
    old = view(2, SWAPPED, t=T - TM.stale_after_s - 0.01)
    assert fresh_broadcasts(T, old, 2, CFG) == []
    assert [b.agent for b in fresh_broadcasts(T, view(2, SWAPPED), 2, CFG)] == [0, 1, 3]
    vote = evaluate_prepare(T, prepare(SWAPPED), own(2), old, CFG)
    assert (vote.yes, vote.reason) == (False, "assumption6")


def test_the_picture_keeps_the_newest_claim_of_each_fresh_agent():
    slots = SlotView(CFG.graph, {2: (2, 0), 0: (1, 4), 3: (0, 1)}, 2)
    v = view(2, SWAPPED, hears=(0, 1))  # 0 broadcasts (0, 0), older than the (1, 4) known
    pic = local_picture(T, v, slots, CFG)
    assert pic.claims() == {2: (2, 0), 0: (1, 4), 1: (1, 0)}  # 3 is not heard: left out
    assert pic.holders() == {2: 2, 1: 0}
    with pytest.raises(ValueError, match="nobody's"):
        local_picture(T, v, SlotView(CFG.graph, {2: (2, 0)}), CFG)
