"""Unit tests of the swap state machine's transitions, one input at a time on a fake clock.

Four agents on a ring of slots 0-1-2-3-0 (square goals). Agents 0 and 1 stand on each
other's goals, so Algorithm 1 wants to swap them; 2 and 3 are members (neighbours of both).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agent.core.swap_messages import Ack, Broadcast, Decision, Prepare, Query, TxnId, Vote
from agent.core.swap_protocol import (
    DISPATCH,
    TRANSITIONS,
    Committed,
    Event,
    IllegalTransition,
    LocalView,
    Phase,
    Send,
    SlotChange,
    SwapAgent,
    SwapConfig,
    SwapTimers,
)

GOALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
RING = np.array([[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]], dtype=np.int8)
TM = SwapTimers()


class World:
    def __init__(self, hears_all: bool = True) -> None:
        self.cfg = SwapConfig(GOALS, RING, k1=0.5, k2=1.0)
        self.p = GOALS[[1, 0, 2, 3]].copy()  # 0 and 1 on each other's goals
        self.v = np.zeros((4, 2))
        self.est = np.zeros((4, 3, 2))
        self.ag = [SwapAgent(i, i, self.cfg) for i in range(4)]
        self.hears = np.ones((4, 4), bool) & ~np.eye(4, dtype=bool)
        if not hears_all:
            self.hears[:] = False

    def bcast(self, j: int, t: float) -> Broadcast:
        a = self.ag[j]
        heard = frozenset(int(k) for k in np.flatnonzero(self.hears[j]))
        return Broadcast(j, t, a.slot, a.epoch, a.lock, self.p[j], self.v[j], self.est[j], heard)

    def view(self, i: int, t: float) -> LocalView:
        nb = tuple(self.bcast(j, t) for j in range(4) if self.hears[i, j])
        return LocalView(i, self.p[i], self.v[i], self.est[i], nb)


def sends(actions, kind=None):
    return [a for a in actions if isinstance(a, Send) and (kind is None or
                                                           isinstance(a.msg, kind))]


def deliver(w: World, t: float, actions, only=None):
    """Deliver the Sends of ``actions`` (to ``only`` if given); return everything produced."""
    out = []
    for s in sends(actions):
        if only is None or s.dest in only:
            out += [(s.dest, a) for a in w.ag[s.dest].on_message(t, s.msg, w.view(s.dest, t))]
    return out


def initiate(w: World, t: float = 1.0):
    acts = w.ag[0].on_instant(t, w.view(0, t))
    assert w.ag[0].phase is Phase.INITIATING
    return acts


def test_tables_are_complete_and_closed():
    assert {p for p, _ in DISPATCH} == set(Phase)
    # every handler is a method of the machine (the table holds the functions, not names)
    assert all(getattr(SwapAgent, h.__name__) is h for h in DISPATCH.values())
    assert all(a != b for a, b in TRANSITIONS)
    with pytest.raises(ValueError):
        SwapTimers(lock_ttl_s=0.05, vote_timeout_s=0.1)
    with pytest.raises(ValueError):
        SwapTimers(ack_timeout_s=0.5)
    with pytest.raises(ValueError):
        SwapTimers(retransmit_s=float("nan"))


def test_illegal_transition_raises():
    w = World()
    with pytest.raises(IllegalTransition):
        w.ag[0]._goto(Phase.AWAIT_ACK)
    with pytest.raises(IllegalTransition):
        w.ag[0]._finish(0.0, True, "message")


def test_happy_path_commit_point_and_record():
    w = World()
    t = 1.0
    acts = initiate(w, t)
    preps = sends(acts, Prepare)
    assert sorted(s.dest for s in preps) == [1, 2, 3]
    pr = preps[0].msg
    assert (pr.slot_a, pr.slot_b, pr.partner) == (0, 1, 1)
    assert sorted(m.agent for m in pr.members) == [2, 3]
    # only the lower index of the pair initiates
    assert w.ag[1].on_instant(t, w.view(1, t)) == []
    votes = deliver(w, t, acts)
    assert all(isinstance(a, Send) and isinstance(a.msg, Vote) and a.msg.yes for _, a in votes)
    assert all(w.ag[i].phase is Phase.PREPARED for i in (1, 2, 3))
    out = []
    for _, v in votes[:-1]:
        out += w.ag[0].on_message(t, v.msg)
        assert w.ag[0].phase is Phase.INITIATING  # not before the last YES
    out += w.ag[0].on_message(t, votes[-1][1].msg)
    assert w.ag[0].phase is Phase.AWAIT_ACK and w.ag[0].slot == 1 and w.ag[0].epoch == 1
    rec = next(a for a in out if isinstance(a, Committed)).record
    assert rec.agents == (0, 1) and rec.slots_before == (0, 1) and rec.e_cur > rec.e_new
    assert any(isinstance(a, SlotChange) and a.new_slot == 1 for a in out)
    res = deliver(w, t + 0.01, out)
    assert w.ag[1].slot == 0 and w.ag[1].epoch == 1
    assert all(w.ag[i].phase is Phase.IDLE for i in (1, 2, 3))
    acks = [a for _, a in res if isinstance(a, Send) and isinstance(a.msg, Ack)]
    assert len(acks) == 3
    for a in acks:
        w.ag[0].on_message(t + 0.02, a.msg)
    assert w.ag[0].phase is Phase.IDLE
    # members learnt the new occupancy from the COMMIT
    assert w.ag[2].claim_of(0) == (1, 1) and w.ag[2].claim_of(1) == (0, 1)
    # its slot view (the one its follower reads) holds 0 in slot 1 now: a neighbour (slot 3's
    # holder, agent 3, it has not heard of: no broadcast reached it in this world)
    assert w.ag[2].slots.holders() == {0: 1, 1: 0, 2: 2} and w.ag[2].slots.neighbours() == {0}
    assert w.ag[2].occupancy(t + 0.02, w.view(2, t + 0.02)) == {0: 1, 1: 0, 2: 2, 3: 3}
    # duplicates are harmless: no second slot change, just another ack
    dup = w.ag[1].on_message(t + 0.03, sends(out, Decision)[0].msg)
    assert not any(isinstance(a, SlotChange) for a in dup) and w.ag[1].slot == 0
    again = w.ag[1].on_message(t + 0.03, pr)
    assert w.ag[1].phase is Phase.IDLE and not sends(again)[0].msg.yes


def test_refusals_busy_stale_criterion():
    w = World()
    t = 1.0
    acts = initiate(w, t)
    pr = sends(acts, Prepare)[0].msg
    v2 = w.ag[2].on_message(t, pr, w.view(2, t))
    assert sends(v2)[0].msg.yes and w.ag[2].phase is Phase.PREPARED
    # member 2 is locked: another initiator's PREPARE is refused, the lock stays
    other = Prepare(TxnId(3, 1), t, 2, 3, 0, 2, 0, (), pr.p, pr.v, pr.est, (0, 1, 2), 1.0, 0.5)
    busy = w.ag[2].on_message(t, other, w.view(2, t))
    assert sends(busy)[0].msg.reason == "busy" and w.ag[2].lock == pr.txn
    # a duplicate of its own PREPARE gets the same YES again
    assert sends(w.ag[2].on_message(t, pr, w.view(2, t)))[0].msg.yes
    # stale: partner's epoch differs from what alpha believed
    w2 = World()
    w2.ag[1].epoch = 5
    acts2 = w2.ag[0].on_instant(t, w2.view(0, t))
    pr2 = sends(acts2, Prepare)[0].msg
    bad = Prepare(pr2.txn, t, 1, 0, 0, 1, 4, pr2.members, pr2.p, pr2.v, pr2.est, pr2.heard,
                  1.0, 0.5)
    assert sends(w2.ag[1].on_message(t, bad, w2.view(1, t)))[0].msg.reason == "stale"
    # criterion: beta moved to its own goal meanwhile
    w3 = World()
    acts3 = initiate(w3, t)
    w3.p[1] = GOALS[1]
    v = sends(w3.ag[1].on_message(t, sends(acts3, Prepare)[0].msg, w3.view(1, t)))[0].msg
    assert not v.yes and v.reason == "criterion" and v.e_cur <= v.e_new
    assert w3.ag[1].phase is Phase.IDLE


def test_busy_refusal_and_abort_on_no():
    w = World()
    t = 1.0
    acts = initiate(w, t)
    pr = sends(acts, Prepare)[0].msg
    foreign = Prepare(TxnId(3, 7), t, 2, 3, 0, 2, 0, (), pr.p, pr.v, pr.est, (0, 1, 2), 1, 0)
    # agent 0 is initiating: it refuses others
    r = w.ag[0].on_message(t, foreign, w.view(0, t))
    assert r == []  # not a participant of that txn
    foreign2 = Prepare(TxnId(3, 8), t, 0, 3, 0, 0, 0, (), pr.p, pr.v, pr.est, (0, 1, 2), 1, 0)
    r = w.ag[0].on_message(t, foreign2, w.view(0, t))
    assert sends(r)[0].msg.reason == "busy" and w.ag[0].phase is Phase.INITIATING
    out = w.ag[0].on_message(t, Vote(pr.txn, 2, False, "busy"))
    assert w.ag[0].phase is Phase.IDLE and w.ag[0].slot == 0
    assert any(isinstance(a, Event) and a.kind == "abort" for a in out)
    aborts = sends(out, Decision)
    # ABORT goes to whoever may be locked: not to agent 2, which refused
    assert aborts and not aborts[0].msg.commit and {s.dest for s in aborts} == {1, 3}


def test_vote_timeout_and_retransmission():
    w = World()
    acts = initiate(w, 1.0)
    pr = sends(acts, Prepare)[0].msg
    assert w.ag[0].on_tick(1.0 + TM.retransmit_s / 2) == []
    re = w.ag[0].on_tick(1.0 + TM.retransmit_s)
    assert sorted(s.dest for s in sends(re, Prepare)) == [1, 2, 3]
    w.ag[0].on_message(1.03, Vote(pr.txn, 2, True, "ok"))
    re = w.ag[0].on_tick(1.0 + 2 * TM.retransmit_s + 1e-9)
    assert sorted(s.dest for s in sends(re, Prepare)) == [1, 3]  # only the silent ones
    out = w.ag[0].on_tick(1.0 + TM.vote_timeout_s)
    assert w.ag[0].phase is Phase.IDLE
    assert [e.detail for e in out if isinstance(e, Event)] == ["vote timeout"]


def test_member_lock_expires_and_late_prepare_never_relocks():
    w = World()
    acts = initiate(w, 1.0)
    pr = sends(acts, Prepare)[0].msg
    w.ag[2].on_message(1.0, pr, w.view(2, 1.0))
    assert w.ag[2].phase is Phase.PREPARED and w.ag[2].lock == pr.txn
    assert w.ag[2].on_tick(1.0 + TM.lock_ttl_s / 2) == []
    out = w.ag[2].on_tick(1.0 + TM.lock_ttl_s)
    assert w.ag[2].phase is Phase.IDLE
    assert any(isinstance(e, Event) and e.kind == "lock_expired" for e in out)
    late = w.ag[2].on_message(1.5, pr, w.view(2, 1.5))
    assert w.ag[2].phase is Phase.IDLE and not sends(late)[0].msg.yes
    # an ABORT that overtakes its PREPARE: the PREPARE is refused when it finally arrives
    w2 = World()
    acts2 = initiate(w2, 1.0)
    pr2 = sends(acts2, Prepare)[0].msg
    w2.ag[3].on_message(1.0, Decision(pr2.txn, False, 1, 0, 1, 0))
    v = w2.ag[3].on_message(1.01, pr2, w2.view(3, 1.01))
    assert w2.ag[3].phase is Phase.IDLE and not sends(v)[0].msg.yes


def _prepared_partner(w: World, t: float = 1.0):
    acts = initiate(w, t)
    pr = sends(acts, Prepare)[0].msg
    votes = deliver(w, t, acts)
    return pr, votes


def test_in_doubt_partner_resolves_from_alpha_broadcast():
    w = World()
    pr, votes = _prepared_partner(w)
    out = []
    for _, v in votes:
        out += w.ag[0].on_message(1.0, v.msg)
    assert w.ag[0].phase is Phase.AWAIT_ACK
    # every COMMIT is lost; beta sees alpha's broadcast claiming (b, E_T)
    b0 = w.bcast(0, 1.01)
    res = w.ag[1].on_broadcast(1.01, b0)
    assert w.ag[1].phase is Phase.IDLE and w.ag[1].slot == 0 and w.ag[1].epoch == 1
    assert any(isinstance(a, SlotChange) for a in res)
    # alpha learns beta applied from beta's broadcast
    w.ag[0].on_broadcast(1.02, w.bcast(1, 1.02))
    assert w.ag[0].phase is Phase.IDLE


def test_in_doubt_partner_resolves_abort_from_broadcast_and_query():
    w = World()
    pr, votes = _prepared_partner(w)
    old = w.bcast(0, 0.99)  # sent before the PREPARE: no evidence
    assert w.ag[1].on_broadcast(1.01, old) == [] and w.ag[1].phase is Phase.PREPARED
    # nor is one stamped within stamp_lead_s after it: a field estimate carries its
    # validity time, up to 1.5 periods ahead, so this can be alpha's tick before the PREPARE
    # (seen in a field run: the partner aborted on it while alpha committed)
    lead = dataclasses.replace(w.bcast(0, 1.0 + 0.9 * TM.stamp_lead_s), lock=None)
    assert w.ag[1].on_broadcast(1.01, lead) == [] and w.ag[1].phase is Phase.PREPARED
    w.ag[0].on_message(1.0, Vote(pr.txn, 2, False, "busy"))  # alpha aborts; ABORT lost
    t = 1.0 + 1.5 * TM.stamp_lead_s
    w.ag[1].on_broadcast(t, w.bcast(0, t))
    assert w.ag[1].phase is Phase.IDLE and w.ag[1].slot == 1
    # query path: presumed abort for anything not in the commit log
    ans = w.ag[0].on_message(1.03, Query(pr.txn, 1))
    assert not sends(ans)[0].msg.commit


def test_query_answers_commit_from_log_until_partner_applied():
    w = World()
    pr, votes = _prepared_partner(w)
    for _, v in votes:
        w.ag[0].on_message(1.0, v.msg)
    q = w.ag[1].on_tick(1.0 + TM.vote_timeout_s)
    assert sends(q, Query)
    ans = w.ag[0].on_message(1.11, sends(q, Query)[0].msg)
    dec = sends(ans, Decision)[0].msg
    assert dec.commit and dec.epoch == 1
    w.ag[1].on_message(1.12, dec)
    assert w.ag[1].slot == 0
    w.ag[0].on_message(1.13, Ack(pr.txn, 1))
    assert w.ag[0].phase is Phase.IDLE


def test_in_doubt_timeout_then_late_commit_repairs():
    w = World()
    pr, votes = _prepared_partner(w)
    for _, v in votes:
        w.ag[0].on_message(1.0, v.msg)
    out = w.ag[1].on_tick(1.0 + TM.in_doubt_timeout_s)
    assert w.ag[1].phase is Phase.IDLE and w.ag[1].slot == 1
    assert w.ag[1].epoch == 2  # fenced above E_T = 1: its claim beats what members learnt
    assert any(isinstance(e, Event) and e.kind == "in_doubt_timeout" for e in out)
    # alpha was alive after all: its retransmitted COMMIT arrives; beta still holds (b, eb)
    dec = Decision(pr.txn, True, 1, 0, 1, 1)
    res = w.ag[1].on_message(1.2 + TM.in_doubt_timeout_s, dec)
    assert w.ag[1].slot == 0 and w.ag[1].epoch == 3
    assert any(isinstance(e, Event) and e.kind == "late_commit" for e in res)


def test_agents_ignore_out_of_range_and_self_messages():
    w = World()
    assert w.ag[0].on_message(0.0, Ack(TxnId(0, 1), 0)) == []
    assert w.ag[0].on_message(0.0, Ack(TxnId(0, 1), 99)) == []
    assert w.ag[0].counters["ignored_src"] == 2
    with pytest.raises(ValueError):
        w.ag[0].on_instant(0.0, w.view(1, 0.0))


def test_late_commit_from_broadcast_after_a_long_outage():
    w = World()
    pr, votes = _prepared_partner(w)
    for _, v in votes:
        w.ag[0].on_message(1.0, v.msg)
    w.ag[1].on_tick(1.0 + TM.in_doubt_timeout_s)  # presumes alpha crashed; fenced in b
    w.ag[0].on_tick(1.0 + TM.ack_timeout_s)  # alpha stops waiting, still holds (b, E_T)
    assert w.ag[0].phase is Phase.IDLE and (w.ag[0].slot, w.ag[0].epoch) == (1, 1)
    t = 2.0 + TM.ack_timeout_s  # the outage ends: beta hears alpha again
    res = w.ag[1].on_broadcast(t, w.bcast(0, t))
    assert (w.ag[1].slot, w.ag[1].epoch) == (0, 3)
    assert [e.kind for e in res if isinstance(e, Event)] == ["late_commit"]
    assert w.ag[1].on_broadcast(t, w.bcast(0, t)) == []  # once


def test_conflict_is_reported_once_when_two_idle_agents_claim_a_slot():
    w = World()
    w.ag[2].slot, w.ag[2].epoch = 1, 4  # corrupted on purpose: 1 and 2 both claim slot 1
    res = w.ag[1].on_broadcast(1.0, w.bcast(2, 1.0))
    assert [e.kind for e in res if isinstance(e, Event)] == ["conflict"]
    assert w.ag[1].on_broadcast(1.01, w.bcast(2, 1.01)) == []
    # an older claim on my slot (a delayed broadcast from before a swap) is no conflict
    w.ag[3].slot, w.ag[3].epoch = 1, 0
    w.ag[1].epoch = 2
    assert w.ag[1].on_broadcast(1.02, w.bcast(3, 1.02)) == []
