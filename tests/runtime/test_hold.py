"""agent/hold.py: ground commands and failsafe holds as a pure decision, on a fake clock."""

from __future__ import annotations

from agent.hold import CommandOutcome, Hold, HoldControl
from agent.offboard import OffboardState
from gscommon.kinds import HoldCommand, HoldReason, VehicleState

S = OffboardState


def _never() -> str:
    return ""


def test_a_repeated_command_is_acked_again_but_not_acted_on_twice():
    h = HoldControl(assignment_enabled=True)
    assert h.on_command("pause", 7, 0.0, _never) == CommandOutcome()
    assert not h.assignment_on
    h.assignment_on = True  # a repeat must not pause again
    assert h.on_command("pause", 7, 0.1, _never) == CommandOutcome(repeat=True, detail="repeat")
    assert h.assignment_on
    h.on_command("pause", 8, 0.2, _never)
    assert not h.assignment_on


def test_hold_then_resume():
    h = HoldControl(assignment_enabled=False)
    out = h.on_command("land", 1, 5.0, _never)
    assert out.send is HoldCommand.LAND and h.hold == Hold(HoldCommand.LAND, HoldReason.COMMANDED)
    assert not h.flies_formation(True)
    assert h.vehicle_state(S.OFFBOARD) is VehicleState.OFFBOARD_LAND_PENDING
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.LAND_COMMANDED
    out = h.on_command("resume", 2, 6.0, _never)
    assert out == CommandOutcome(resume=True) and h.hold is None and h.flies_formation(True)
    assert not h.assignment_on  # back to what the scenario and --no-ga say
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.LOST_OFFBOARD


def test_a_refused_resume_keeps_the_hold_and_says_why():
    h = HoldControl(assignment_enabled=True)
    h.on_leader_decision(HoldReason.LEADER_LOST, 1.0)
    asked: list[int] = []

    def refuse() -> str:
        asked.append(1)
        return "the leader is gone"

    assert h.on_command("resume", 3, 2.0, refuse) == CommandOutcome(False, "the leader is gone")
    assert h.holding and asked == [1]
    h.on_command("resume", 3, 2.1, refuse)  # a repeat does not ask (nor clear a latch) again
    assert asked == [1]


def test_start_is_the_leaders():
    assert HoldControl(True).on_command("start", 1, 0.0, _never).detail == "start is the leader's"


def test_leader_decisions():
    h = HoldControl(True, leader_loss_action="land")
    assert h.on_leader_decision(HoldReason.LEADER_LOST, 1.0) is HoldCommand.LAND
    assert h.on_leader_decision(HoldReason.MISSION_END, 2.0) is None  # a hold is in place
    assert h.hold == Hold(HoldCommand.LAND, HoldReason.LEADER_LOST)
    h = HoldControl(True, leader_loss_action="none")
    assert h.on_leader_decision(HoldReason.LEADER_RESTARTED, 1.0) is None and not h.holding
    assert h.on_leader_decision(HoldReason.MISSION_END, 2.0) is HoldCommand.HOLD  # always
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.HOLD_MISSION_END
    h = HoldControl(True)
    h.on_command("land", 1, 0.0, _never)
    assert h.on_leader_decision(HoldReason.LEADER_LOST, 1.0) is None  # the ground's stays
    assert h.hold is not None and h.hold.reason is HoldReason.COMMANDED


def test_a_hold_the_vehicle_does_not_follow_is_resent_bounded():
    h = HoldControl(True)
    assert h.retry(5.0, S.OFFBOARD) is None  # nothing held
    h.on_command("hold", 1, 10.0, _never)
    assert h.retry(10.9, S.OFFBOARD) is None  # within retry_s
    assert h.retry(11.0, S.LOST_OFFBOARD) is None  # it switched: nothing to repeat
    sent = [t for t in (11.0 + 0.5 * k for k in range(20))
            if h.retry(t, S.OFFBOARD) is HoldCommand.HOLD]
    assert sent == [11.0, 12.0, 13.0, 14.0, 15.0] and h.retries == 5
