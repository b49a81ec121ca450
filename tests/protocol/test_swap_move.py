"""The MOVE transaction (vacancy repair and conflict resolution, docs/swap-protocol.md
"Faults"): who initiates (agent/core/swap_select.py ``select_move``), the member's vote
(swap_vote.py ``move_member_check``), the commit and the idempotence of the state machine.

Five slots on a ring 0-1-2-3-4-0 (a pentagon of goals), slot 0 the only leader-linked one;
agent i claims slot i at epoch 0 and stands on its goal; every agent's slot view knows every
claim (as a field follower's does from the initial assignment) and everyone hears everyone
unless a test says otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent.core.slots import SlotView
from agent.core.swap_messages import Broadcast, Decision, Member, Prepare, TxnId, Vote
from agent.core.swap_protocol import (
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
from agent.core.swap_select import agent_costs, leader_reach, select_move
from agent.core.swap_vote import fresh_broadcasts, move_member_check

N = 5
ANG = np.pi / 2 + 2 * np.pi * np.arange(N) / N
GOALS = 1.7 * np.stack([np.cos(ANG), np.sin(ANG)], axis=1)
RING = np.zeros((N, N), dtype=np.int8)
for _k in range(N):
    RING[_k, (_k + 1) % N] = RING[(_k + 1) % N, _k] = 1
LEAD = np.array([True, False, False, False, False])
TM = SwapTimers()
T = 1.0


class World:
    def __init__(self, margin: float = 0.2) -> None:
        self.cfg = SwapConfig(GOALS, RING, k1=0.5, k2=1.0, leader_slots=LEAD,
                              move_margin=margin)
        self.p = GOALS.copy()
        self.ag = [SwapAgent(i, i, self.cfg, slots=SlotView.initial(self.cfg.graph, i))
                   for i in range(N)]
        self.hears = ~np.eye(N, dtype=bool)

    def kill(self, j: int) -> None:
        """j is gone: nobody hears it, everybody's view marks it absent (its liveliness)."""
        self.hears[:, j] = self.hears[j, :] = False
        for i, a in enumerate(self.ag):
            if i != j:
                a.slots.set_present(j, False)

    def bcast(self, j: int, t: float) -> Broadcast:
        a = self.ag[j]
        heard = frozenset(int(k) for k in np.flatnonzero(self.hears[j]))
        return Broadcast(j, t, a.slot, a.epoch, a.lock, self.p[j], np.zeros(2),
                         np.zeros((3, 2)), heard)

    def view(self, i: int, t: float = T) -> LocalView:
        nb = tuple(self.bcast(j, t) for j in range(N) if self.hears[i, j])
        return LocalView(i, self.p[i], np.zeros(2), np.zeros((3, 2)), nb)

    def spread(self, t: float = T) -> None:
        """Every agent's broadcast reaches those that hear it (claims learnt)."""
        for i in range(N):
            for j in range(N):
                if self.hears[i, j]:
                    self.ag[i].on_broadcast(t, self.bcast(j, t))


def sends(actions, kind=None):
    return [a for a in actions if isinstance(a, Send) and (kind is None or
                                                           isinstance(a.msg, kind))]


def events(actions):
    return [(a.kind, a.detail) for a in actions if isinstance(a, Event)]


def deliver(w: World, t: float, actions):
    out = []
    for s in sends(actions):
        out += w.ag[s.dest].on_message(t, s.msg, w.view(s.dest, t))
    return out


def test_nothing_moves_when_every_slot_is_held():
    w = World()
    for i in range(N):
        assert not w.ag[i].may_move()
        assert w.ag[i].on_instant(T, w.view(i)) == []
        assert w.ag[i].phase is Phase.IDLE


def test_leader_reach_counts_holders_connected_to_a_leader_linked_slot():
    g = World().cfg.graph
    assert leader_reach(g, range(N)) == N
    assert leader_reach(g, {1, 2, 3, 4}) == 0  # slot 0 vacant: no path for anybody
    assert leader_reach(g, {0, 1, 3, 4}) == 4 and leader_reach(g, {0, 1, 3}) == 2


def test_agent_costs_are_the_criterion_of_one_agent():
    p, v, est = np.array([0.3, 0.0]), np.zeros(2), np.zeros((3, 2))
    c = agent_costs(p, v, est, np.array([[0.0, 0.0], [0.3, 0.0]]), 0.5, 1.0)
    # at rest, e1 = p - goal and e2 = k1 e1: (1 + k1^2) |p - goal|^2
    np.testing.assert_allclose(c, [1.25 * 0.09, 0.0])
    j = agent_costs(p, v, est, np.array([[0.0, 0.0]]), 0.5, 1.0, "cost_to_go")
    assert j.shape == (1,) and j[0] > 0


def test_the_leader_linked_slot_is_refilled_first_by_the_best_candidate():
    w = World()
    w.kill(0)
    w.p[4] += 0.1 * (GOALS[0] - GOALS[4])  # agent 4 a little nearer slot 0 than agent 1
    assert w.ag[1].may_move() and w.ag[4].may_move()
    assert w.ag[1].on_instant(T, w.view(1)) == []  # it hears 4, the better candidate
    acts = w.ag[4].on_instant(T, w.view(4))
    assert w.ag[4].phase is Phase.INITIATING
    assert events(acts) == [("initiate", "move to slot 1 (leader)")]
    pr = sends(acts, Prepare)[0].msg
    # a move, although it costs agent 4 more than staying: a leader path first
    assert pr.is_move and (pr.slot_a, pr.slot_b) == (4, 0) and pr.e_new > pr.e_cur
    # members: the holders next to slot 0 (agent 1) and next to slot 4 (agent 3)
    assert [m.agent for m in pr.members] == [1, 3] and pr.new_epoch == 1
    assert sorted(s.dest for s in sends(acts)) == [1, 3]
    # the others see the vacancy too, but 4 is better placed for it
    assert w.ag[2].on_instant(T, w.view(2)) == [] and w.ag[3].on_instant(T, w.view(3)) == []


def test_commit_point_of_a_move_and_what_the_members_learn():
    w = World()
    w.kill(0)
    acts = w.ag[1].on_instant(T, w.view(1))  # 1 and 4 tie: the lower index
    pr = sends(acts, Prepare)[0].msg
    assert (pr.slot_a, pr.slot_b) == (1, 0) and [m.agent for m in pr.members] == [2, 4]
    votes = deliver(w, T, acts)
    assert all(isinstance(s.msg, Vote) and s.msg.yes for s in sends(votes))
    assert w.ag[2].phase is Phase.PREPARED and w.ag[4].lock == pr.txn
    out = w.ag[1].on_message(T, sends(votes)[0].msg)
    assert w.ag[1].phase is Phase.INITIATING  # not before the last YES
    out += w.ag[1].on_message(T, sends(votes)[1].msg)
    # committed: (0, max(0, 0) + 1), and IDLE at once (no partner to wait for)
    assert (w.ag[1].slot, w.ag[1].epoch) == (0, 1) and w.ag[1].phase is Phase.IDLE
    mv = [a for a in out if isinstance(a, Moved)]
    assert len(mv) == 1 and (mv[0].old_slot, mv[0].new_slot, mv[0].reason) == (1, 0, "leader")
    assert mv[0].as_dict()["new_slot"] == 1 and mv[0].as_dict()["old_slot"] == 2
    assert [a.new_slot for a in out if isinstance(a, SlotChange)] == [0]
    assert w.ag[1].slots.leader_path()
    decs = sends(out, Decision)
    assert sorted(s.dest for s in decs) == [2, 4] and decs[0].msg.partner is None
    res = deliver(w, T + 0.005, out)
    for m in (2, 4):
        sv = w.ag[m].slots
        assert w.ag[m].phase is Phase.IDLE and sv.holder(0) == 1 and sv.holder(1) is None
    assert w.ag[4].slots.neighbours() == {1, 3} and w.ag[4].slots.leader_path()
    # acks stop the retransmission; without them it would stop at lock_ttl_s
    for s in sends(res):
        w.ag[1].on_message(T + 0.01, s.msg)
    assert sends(w.ag[1].on_tick(T + 0.05)) == []
    # slot 1 is vacant now, but filling it gives no leader path and costs more: no move
    w.spread(T + 0.1)
    for i in range(1, N):
        assert w.ag[i].on_instant(T + 0.1, w.view(i, T + 0.1)) == []


def test_a_move_for_cost_needs_more_than_the_margin():
    w = World()
    w.kill(2)
    w.p[3] = GOALS[2] + [0.05, 0.0]  # agent 3 flies next to the goal of slot 2
    acts = w.ag[3].on_instant(T, w.view(3))
    assert events(acts) == [("initiate", "move to slot 3 (cost)")]
    tight = World(margin=100.0)
    tight.kill(2)
    tight.p[3] = w.p[3]
    assert tight.ag[3].on_instant(T, tight.view(3)) == []
    # everyone on its own goal: a vacant goal elsewhere is never cheaper
    w2 = World()
    w2.kill(2)
    assert all(w2.ag[i].on_instant(T, w2.view(i)) == [] for i in (0, 1, 3, 4))


def test_no_move_that_costs_leader_paths():
    w = World()
    w.kill(2)
    w.p[0] = GOALS[2]  # the agent in the leader-linked slot would be cheaper in slot 2
    assert w.ag[0].on_instant(T, w.view(0)) == []


def test_the_loser_of_a_conflict_moves_to_a_vacant_slot_and_never_swaps():
    w = World()
    w.ag[3].slots.move(2, 5)  # agent 3 took slot 2 (a partition, a forgery, a restart...)
    w.p[3] = GOALS[2]
    w.p[2] = GOALS[1]  # and 2 stands on slot 1's goal: a swap with 1 would pay
    w.p[1] = GOALS[2]
    w.spread()
    sv = w.ag[2].slots
    assert sv.beaten_by() == 3 and sv.vacant() == {3}
    # a beaten claim is in no pair: agent 1 does not pick agent 2 as a swap partner
    assert w.ag[1].on_instant(T, w.view(1)) == []
    acts = w.ag[2].on_instant(T, w.view(2))
    assert events(acts) == [("initiate", "move to slot 4 (conflict)")]
    pr = sends(acts, Prepare)[0].msg
    # it left nothing (slot 2 is 3's): members are slot 3's neighbours only, 3 itself and 4
    assert (pr.slot_a, pr.slot_b) == (2, 3) and [m.agent for m in pr.members] == [3, 4]
    assert pr.new_epoch == 1  # above its own epoch and every claim it knows on slot 3
    out = []
    for s in sends(deliver(w, T, acts)):
        out += w.ag[2].on_message(T, s.msg)
    assert (w.ag[2].slot, w.ag[2].epoch) == (3, 1)
    assert [a.reason for a in out if isinstance(a, Moved)] == ["conflict"]
    deliver(w, T, out)
    assert w.ag[4].slots.holders() == {0: 0, 1: 1, 2: 3, 3: 2, 4: 4}


def test_a_beaten_partner_refuses_a_swap():
    w = World()
    w.ag[3].slots.move(2, 5)
    w.spread()
    pr = Prepare(TxnId(1, 1), T, 2, 1, 0, 2, 0, (Member(0, 0, 0),), tuple(GOALS[2]),
                 (0.0, 0.0), (0.0,) * 6, (0, 2, 3, 4), 2.0, 0.0)
    v = sends(w.ag[2].on_message(T, pr, w.view(2)))[0].msg
    assert (v.yes, v.reason) == (False, "stale") and w.ag[2].phase is Phase.IDLE


def _named_slot_3(seq: int, t: float) -> Prepare:
    """Agent 1 asks agent 2 to swap; the members are agent 3 in slot 3 and agent 5."""
    return Prepare(TxnId(0, seq), t, 1, 0, 0, 1, 0, (Member(2, 2, 0), Member(4, 4, 0)),
                   tuple(GOALS[0]), (0.0, 0.0), (0.0,) * 6, (1, 2, 4), 2.0, 0.0)


def test_a_participant_refuses_while_an_agent_back_from_a_partition_claims_a_named_slot():
    """A partition heals: agent 4, cut off, had moved into slot 3 (epoch 5); its broadcasts
    are back before its liveliness mark. Agent 5 hears it and refuses a PREPARE that names
    agent 3 in slot 3 (the claim that wins there once agent 4 is marked present), naming
    the claim; the fence lasts the in-doubt timeout."""
    w = World()
    w.ag[4].slots.set_present(3, False)  # cut off: its liveliness went
    w.ag[3].slots.move(2, 5)
    w.ag[4].on_broadcast(T - 0.001, w.bcast(3, T - 0.001))  # heard again, still absent
    assert w.ag[4].slots.holder(2) == 2  # an absent agent holds nothing in the view
    v = sends(w.ag[4].on_message(T, _named_slot_3(1, T), w.view(4)))[0].msg
    assert (v.yes, v.reason, v.holder) == (False, "stale", (3, 2, 5))
    assert w.ag[4].phase is Phase.IDLE
    t2 = T + TM.in_doubt_timeout_s  # not marked present by then: no longer held back
    v2 = sends(w.ag[4].on_message(t2, _named_slot_3(2, t2), w.view(4, t2)))[0].msg
    assert (v2.yes, v2.reason) == (True, "ok")


def test_a_claim_at_the_same_epoch_and_a_lower_index_also_supersedes_a_member():
    """A restarted agent 2 that could not hear agent 3 joined into slot 3 at agent 3's
    epoch: by the total order of claims (the lower index wins a tie) agent 2 holds slot 3,
    so agent 1, which knows both claims, refuses a PREPARE that names agent 3 there."""
    w = World()
    w.ag[0].slots.learn(2, 2, 1)
    w.ag[0].slots.learn(1, 2, 1)
    assert w.ag[0].slots.holder(2) == 1
    pr = Prepare(TxnId(3, 1), T, 4, 3, 0, 4, 0, (Member(0, 0, 0), Member(2, 2, 1)),
                 tuple(GOALS[3]), (0.0, 0.0), (0.0,) * 6, (0, 2, 4), 2.0, 0.0)
    v = sends(w.ag[0].on_message(T, pr, w.view(0)))[0].msg
    assert (v.yes, v.reason, v.holder) == (False, "stale", (1, 2, 1))


def test_a_swap_whose_initiator_lost_its_slot_unaware_is_refused():
    """Agent 1 cannot hear agent 4, which took slot 1 at epoch 2 across a partition: agent 1
    still believes it holds slot 1 and offers it to agent 2. Agent 5, which knows agent 4's
    claim, refuses: agent 2 would take a slot that agent 4 holds."""
    w = World()
    w.ag[4].slots.learn(3, 0, 2)
    v = sends(w.ag[4].on_message(T, _named_slot_3(1, T), w.view(4)))[0].msg
    assert (v.yes, v.reason, v.holder) == (False, "stale", (3, 0, 2))


def test_a_vehicle_that_cannot_fly_and_keeps_broadcasting_holds_nothing_back():
    """Agent 4 is marked absent while still heard (its vehicle cannot fly: it broadcasts
    on), with a claim on slot 3 above agent 3's: it never went silent, so it is not back
    from anywhere, and agent 5 votes YES."""
    w = World()
    w.ag[3].slots.move(2, 5)
    w.ag[4].on_broadcast(T - 0.02, w.bcast(3, T - 0.02))
    w.ag[4].slots.set_present(3, False)
    w.ag[4].on_broadcast(T - 0.01, w.bcast(3, T - 0.01))
    v = sends(w.ag[4].on_message(T, _named_slot_3(1, T), w.view(4)))[0].msg
    assert (v.yes, v.reason) == (True, "ok")


def test_a_loser_that_knows_no_vacant_slot_stays_out_and_says_so_once():
    cfg = World().cfg
    ag = SwapAgent(2, 2, cfg)  # knows only its own claim
    ag.slots.learn(3, 2, 5)
    p = GOALS
    view = LocalView(2, p[2], np.zeros(2), np.zeros((3, 2)), ())
    out = ag.on_instant(T, view)
    assert [k for k, _ in events(out)] == ["no_vacant_slot"] and ag.phase is Phase.IDLE
    assert "agent 4" in events(out)[0][1]
    assert ag.on_instant(T + 0.05, view) == []  # once
    for j in (0, 1, 4):  # it learns everybody's claim: slot 3 is vacant, it moves there
        ag.slots.learn(j, j, 0)
    out = ag.on_instant(T + 0.1, view)
    pr = sends(out, Prepare)[0].msg
    # its new neighbours are asked even unheard (each checks it hears the mover)
    assert pr.slot_b == 3 and [m.agent for m in pr.members] == [3, 4]


def test_a_stale_refusal_teaches_the_mover_the_members_claim():
    w = World()
    w.kill(0)
    w.hears[1, 2] = w.hears[2, 1] = False  # 1 does not hear 2, and has missed its swap
    w.ag[2].slots.move(3, 4)
    w.ag[3].slots.move(2, 4)
    acts = w.ag[1].on_instant(T, w.view(1))
    pr = sends(acts, Prepare)[0].msg
    assert Member(2, 2, 0) in pr.members  # its stale picture: 2 still in slot 2
    v = sends(w.ag[2].on_message(T, pr, w.view(2)))[0].msg
    assert (v.yes, v.reason, v.claim) == (False, "stale", (3, 4))
    w.ag[1].on_message(T, v)
    assert w.ag[1].phase is Phase.IDLE and w.ag[1].slots.claim(2) == (3, 4)


def test_select_move_waits_while_another_claim_is_beaten():
    w = World()
    sv = w.ag[0].slots
    sv.learn(1, 2, 3)  # a commit propagating: 1 has the higher claim on 2, 2 not learnt yet
    assert sv.vacant() == {1} and sv.beaten_by(2) == 1
    fresh = fresh_broadcasts(T, w.view(0), 0, w.cfg)
    assert select_move(0, w.view(0), fresh, sv, w.cfg) is None
    # an unknown claim could hold any slot: nothing moves either
    part = SlotView(w.cfg.graph, {0: (0, 0), 1: (1, 0)}, 0)
    assert select_move(0, w.view(0), fresh, part, w.cfg) is None


def test_the_member_vote_on_a_move():
    w = World()
    w.kill(0)
    pr = Prepare(TxnId(1, 1), T, None, 1, 0, 0, 0, (Member(2, 2, 0), Member(4, 4, 0)),
                 tuple(GOALS[1]), (0.0, 0.0), (0.0,) * 6, (2, 3, 4), 1.0, 2.0)
    cfg = w.cfg
    s4 = w.ag[4].slots
    assert move_member_check(pr, s4, {1, 2, 3}, cfg) == (True, "ok")
    assert move_member_check(pr, s4, {2, 3}, cfg) == (False, "assumption6")  # must hear 1
    assert move_member_check(pr, w.ag[2].slots, set(), cfg) == (True, "ok")  # loses 1 only
    s4.learn(3, 0, 4)  # in 4's view slot 0 is held again
    assert move_member_check(pr, s4, {1, 2, 3}, cfg) == (False, "occupied")
    s2 = w.ag[2].slots
    s2.set_present(1, False)  # the mover cannot fly, in 2's view
    assert move_member_check(pr, s2, {1}, cfg) == (False, "stale")
    stale = Prepare(pr.txn, T, None, 1, 0, 0, 0, (Member(2, 2, 3), Member(4, 4, 0)), pr.p,
                    pr.v, pr.est, pr.heard, 1.0, 2.0)
    assert move_member_check(stale, w.ag[2].slots, {1}, cfg) == (False, "stale")


def test_an_unavailable_agent_never_initiates_and_refuses_every_prepare():
    w = World()
    w.kill(0)
    w.ag[1].available = False
    assert not w.ag[1].may_move() and w.ag[1].on_instant(T, w.view(1)) == []
    pr = Prepare(TxnId(4, 1), T, None, 4, 0, 0, 0, (Member(1, 1, 0), Member(3, 3, 0)),
                 tuple(GOALS[4]), (0.0, 0.0), (0.0,) * 6, (1, 2, 3), 1.0, 2.0)
    res = w.ag[1].on_message(T, pr, w.view(1))
    assert sends(res)[0].msg.reason == "unavailable" and w.ag[1].phase is Phase.IDLE
    w.ag[1].available = True  # a duplicate after it recovered never locks it
    assert sends(w.ag[1].on_message(T, pr, w.view(1)))[0].msg.reason == "old"
    assert w.ag[1].phase is Phase.IDLE


def test_duplicates_late_prepares_and_a_decision_before_its_prepare():
    w = World()
    w.kill(0)
    acts = w.ag[1].on_instant(T, w.view(1))
    pr = sends(acts, Prepare)[0].msg
    v1 = sends(w.ag[2].on_message(T, pr, w.view(2)))[0].msg
    assert sends(w.ag[2].on_message(T, pr, w.view(2)))[0].msg == v1  # duplicate: same vote
    # a decision (commit) that overtakes the PREPARE at 4: learnt, the PREPARE refused later
    dec = Decision(pr.txn, True, None, 1, 0, 1)
    ack = w.ag[4].on_message(T, dec)
    assert w.ag[4].slots.holder(0) == 1 and sends(ack)
    v4 = sends(w.ag[4].on_message(T, pr, w.view(4)))[0].msg
    assert not v4.yes and w.ag[4].phase is Phase.IDLE
    # a duplicate decision changes nothing
    assert not [a for a in w.ag[4].on_message(T, dec) if isinstance(a, SlotChange)]
    # a late PREPARE is refused
    w2 = World()
    w2.kill(0)
    pr2 = sends(w2.ag[1].on_instant(T, w2.view(1)), Prepare)[0].msg
    t = T + TM.vote_timeout_s + 0.01
    v = sends(w2.ag[2].on_message(t, pr2, w2.view(2, t)))[0].msg
    assert (v.yes, v.reason) == (False, "late")
    # the mover gives up without every vote: nothing changed
    out = w2.ag[1].on_tick(T + TM.vote_timeout_s)
    assert w2.ag[1].phase is Phase.IDLE and w2.ag[1].slot == 1
    assert [k for k, _ in events(out)] == ["abort"]


def test_a_member_in_doubt_about_a_move_refuses_a_racing_one():
    w = World()
    w.kill(0)
    pr1 = sends(w.ag[1].on_instant(T, w.view(1)), Prepare)[0].msg
    assert sends(w.ag[4].on_message(T, pr1, w.view(4)))[0].msg.yes
    t = T + TM.lock_ttl_s
    w.ag[4].on_tick(t)  # its lock expires, the outcome unknown (every decision lost)
    assert w.ag[4].phase is Phase.IDLE
    race = Prepare(TxnId(3, 1), t, None, 3, 0, 0, 0, (Member(4, 4, 0),), tuple(GOALS[3]),
                   (0.0, 0.0), (0.0,) * 6, (4,), 1.0, 2.0)
    v = sends(w.ag[4].on_message(t, race, w.view(4, t)))[0].msg
    assert (v.yes, v.reason) == (False, "busy")
    # mover 1's broadcast after its PREPARE settles it: it committed, slot 0 is held
    w.ag[1].slots.move(0, 1)
    w.ag[4].on_broadcast(t + 0.01, w.bcast(1, t + 0.01))
    race2 = Prepare(TxnId(3, 2), t + 0.01, None, 3, 0, 0, 0, (Member(4, 4, 0),),
                    tuple(GOALS[3]), (0.0, 0.0), (0.0,) * 6, (4,), 1.0, 2.0)
    v = sends(w.ag[4].on_message(t + 0.01, race2, w.view(4, t + 0.01)))[0].msg
    assert (v.yes, v.reason) == (False, "occupied")


@pytest.mark.parametrize("margin", [-0.1, float("nan")])
def test_the_margin_is_validated(margin):
    with pytest.raises(ValueError, match="move_margin"):
        SwapConfig(GOALS, RING, k1=0.5, k2=1.0, move_margin=margin)


def test_forget_drops_a_dead_agents_claim_and_numbering_and_the_repair_still_runs():
    """Agent 1's process went (its alive token: ``forget``), after its transaction 5: a
    restarted agent 1 numbers from 1 again and is judged afresh, not refused as ``old``;
    with its claim forgotten the others still refill its leader-linked slot (a move needs
    the claims of the *present* agents only), above its old epoch."""
    w = World()
    w.ag[0].slots.move(0, 4)
    for a in w.ag[1:]:
        a.slots.learn(0, 0, 4)
        a._seen[0] = (5, "commit")
    w.kill(0)
    for a in w.ag[1:]:
        a.forget(0)
        assert 0 not in a._seen and a.slots.claim(0) is None
    w.ag[1].forget(1)  # never itself
    assert w.ag[1].slots.claim(1) == (1, 0)
    acts = w.ag[1].on_instant(T, w.view(1))
    pr = sends(acts, Prepare)[0].msg
    assert pr.is_move and pr.slot_b == 0 and pr.new_epoch == 5
