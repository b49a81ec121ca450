"""The follower's slot state (agent/placement.py) and presence from tokens
(agent/presence.py): pure, on hand-made slot views."""

from __future__ import annotations

import numpy as np

from agent.core.slots import SlotGraph, SlotView
from agent.placement import Placement, brake_accel
from agent.presence import Presence
from gscommon.kinds import EventKind, SlotState


def _chain(n: int) -> SlotGraph:
    adj = np.zeros((n, n), dtype=int)
    for k in range(n - 1):
        adj[k, k + 1] = adj[k + 1, k] = 1
    lead = np.zeros(n, dtype=bool)
    lead[0] = True
    return SlotGraph(adj, lead)


def _kinds(p: Placement) -> list[str]:
    return [k for k, _ in p.take_events()]


def test_a_follower_started_before_the_mission_keeps_its_initial_claim_after_listening():
    sv = SlotView.initial(_chain(3), me=1)
    p = Placement(join_s=0.5)
    p.update(0.0, sv, vehicle_ready=False, running=False, in_transaction=False)
    p.update(5.0, sv, vehicle_ready=True, running=False, in_transaction=False)
    assert p.state is SlotState.JOINING and not p.flies and not p.counts_as_present
    p.update(5.4, sv, vehicle_ready=True, running=False, in_transaction=False)
    assert p.state is SlotState.JOINING  # listens join_s from OFFBOARD on
    p.update(5.5, sv, vehicle_ready=True, running=False, in_transaction=False)
    assert p.state is SlotState.HELD and (sv.slot, sv.epoch) == (1, 0) and p.flies
    assert _kinds(p) == [EventKind.SLOT_STATE]


def test_a_restarted_follower_never_reclaims_its_start_slot_over_a_live_claim():
    """Agent 3 restarts after agent 2 took its slot 3 at epoch 3 (swap 2<->3): the slot it
    starts with is held, so it takes the vacant one (agent 2's old slot) above every epoch."""
    sv = SlotView.initial(_chain(4), me=2)
    sv.learn(1, 2, 3)  # heard while listening: agent 2 holds slot 3 at epoch 3
    p = Placement(join_s=0.5)
    p.update(0.0, sv, vehicle_ready=True, running=True, in_transaction=False)
    p.update(0.6, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.state is SlotState.HELD and (sv.slot, sv.epoch) == (1, 4)
    assert sv.holder(2) == 1 and sv.holder(1) == 2


def test_a_joiner_takes_the_vacant_slot_nearest_its_vehicle():
    """Agents 1 and 2 are gone (their slots 1, 2 vacant); agent 4 moved from slot 4 into
    agent 3's start slot: the joiner takes whichever vacant slot costs least, above every
    epoch heard."""
    sv = SlotView.initial(_chain(4), me=2)
    sv.learn(3, 2, 2)
    sv.set_present(0, False)
    sv.set_present(1, False)
    p = Placement(join_s=0.2)
    p.update(0.0, sv, vehicle_ready=True, running=True, in_transaction=False,
             cost=lambda k: abs(k - 1.2))
    p.update(0.2, sv, vehicle_ready=True, running=True, in_transaction=False,
             cost=lambda k: abs(k - 1.2))
    assert p.state is SlotState.HELD and (sv.slot, sv.epoch) == (1, 3)
    p.update(0.6, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert not p.leader_path  # slot 1, the leader-linked one, is still vacant
    assert [k for k, _ in p.take_events()] == [EventKind.SLOT_STATE, EventKind.LEADER_PATH]


def test_beaten_outside_a_transaction_stops_flying_and_recovers_when_moved():
    sv = SlotView.initial(_chain(3), me=2)
    p = Placement(join_s=0.0, state=SlotState.HELD)
    sv.learn(0, 2, 5)  # agent 1 claims our slot 3 above us
    p.update(1.0, sv, vehicle_ready=True, running=True, in_transaction=True)
    assert p.state is SlotState.HELD  # inside a swap the partner's slot is briefly claimed
    p.update(1.1, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.state is SlotState.BEATEN and not p.flies and p.counts_as_present
    sv.move(0, 6)  # the protocol moved us into agent 1's vacated slot 1
    p.update(1.2, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.state is SlotState.HELD and p.flies
    ev = p.take_events()
    assert [d.get("how") for k, d in ev if k == EventKind.SLOT_STATE] == [None, "moved"]


def test_no_leader_path_holds_and_is_reported_once_each_way():
    sv = SlotView.initial(_chain(3), me=2)
    p = Placement(join_s=0.0, state=SlotState.HELD)
    sv.set_present(1, False)  # the middle slot's holder is gone
    p.update(0.0, sv, vehicle_ready=True, running=True, in_transaction=False)
    p.update(0.1, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.leader_path and p.flies  # within the grace: a swap's commit transient looks so
    p.update(0.3, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert not p.leader_path and not p.flies
    sv.set_present(1, True)
    p.update(0.4, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.flies
    assert [d["ok"] for k, d in p.take_events() if k == EventKind.LEADER_PATH] == [False, True]


def test_a_commit_transient_does_not_cost_the_leader_path():
    """Agent 2 sees agent 1 (slot 1, leader-linked) commit a swap into slot 3 before agent
    3's claim on slot 1 arrives: slot 1 looks vacant for a few ms; nothing happens."""
    sv = SlotView.initial(_chain(3), me=1)
    p = Placement(join_s=0.0, state=SlotState.HELD)
    sv.learn(0, 2, 1)  # agent 1's commit: slot 3 at epoch 1 (beats agent 3's epoch 0)
    p.update(1.00, sv, vehicle_ready=True, running=True, in_transaction=False)
    sv.learn(2, 0, 1)  # 5 ms later: agent 3 applied, it holds slot 1
    p.update(1.005, sv, vehicle_ready=True, running=True, in_transaction=False)
    p.update(2.0, sv, vehicle_ready=True, running=True, in_transaction=False)
    assert p.flies and not [k for k, _ in p.take_events() if k == EventKind.LEADER_PATH]


def test_brake_opposes_the_velocity():
    assert brake_accel((2.0, -1.0, 0.0)) == (-3.0, 1.5, -0.0)


def test_presence_needs_both_tokens_and_reports_changes_only():
    pr = Presence(n=4, me=1)
    assert pr.token("alive", 2, True) is None  # alive, not ready: still absent
    assert pr.token("ready", 2, True) == (2, True)
    assert pr.token("ready", 2, True) is None
    assert pr.token("ready", 2, False) == (2, False)  # vehicle left OFFBOARD
    assert pr.token("alive", 1, True) is None and pr.token("alive", 9, True) is None
    assert pr.token("weird", 3, True) is None
    pr.token("ready", 3, True)
    assert pr.token("alive", 3, True) == (3, True)
    assert pr.token("alive", 3, False) == (3, False)  # the process went
    assert pr.everyone() == [(2, False), (3, False), (4, False)]
