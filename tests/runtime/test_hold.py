"""agent/hold.py: ground commands and failsafe holds as a pure decision, on a fake clock."""

from __future__ import annotations

from agent.hold import Answer, CommandOutcome, Hold, HoldControl
from agent.offboard import OffboardState, VehicleStatus
from gscommon.kinds import HoldCommand, HoldReason, VehicleState

S = OffboardState
FLYING = VehicleStatus(True, 6, 0)  # armed, OFFBOARD
LOITER = VehicleStatus(True, 4, 3)  # armed, AUTO.LOITER
DISARMED = VehicleStatus(False, 4, 3)  # what a restarted plant's vehicle reports


def _never() -> str:
    return ""


def _on(h: HoldControl, cmd: str, seq: int, t: float, refuse=_never, state=S.OFFBOARD,
        status=FLYING, arm: bool = False, flew: bool = True) -> CommandOutcome:
    return h.on_command(cmd, seq, t, refuse, state, status, arm, flew)


def test_a_repeated_command_is_acked_again_but_not_acted_on_twice():
    h = HoldControl(assignment_enabled=True)
    assert _on(h, "pause", 7, 0.0) == CommandOutcome()
    assert not h.assignment_on
    h.assignment_on = True  # a repeat must not pause again
    assert _on(h, "pause", 7, 0.1) == CommandOutcome(repeat=True)  # the same answer again
    assert h.assignment_on
    _on(h, "pause", 8, 0.2)
    assert not h.assignment_on


def test_hold_then_resume():
    h = HoldControl(assignment_enabled=False)
    out = _on(h, "land", 1, 5.0)
    assert out.send is HoldCommand.LAND and out.wait  # answered once the vehicle lands
    assert h.hold == Hold(HoldCommand.LAND, HoldReason.COMMANDED)
    assert not h.flies_formation(True)
    assert h.vehicle_state(S.OFFBOARD) is VehicleState.OFFBOARD_LAND_PENDING
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.LAND_COMMANDED
    out = _on(h, "resume", 2, 6.0, state=S.LOST_OFFBOARD, status=VehicleStatus(True, 4, 6))
    assert out == CommandOutcome(resume=True, wait=True) and h.hold is None
    assert h.flies_formation(True)
    assert not h.assignment_on  # back to what the scenario and --no-ga say
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.LOST_OFFBOARD


def test_a_refused_resume_keeps_the_hold_and_says_why():
    h = HoldControl(assignment_enabled=True)
    h.on_leader_decision(HoldReason.LEADER_LOST, 1.0)
    asked: list[int] = []

    def refuse() -> str:
        asked.append(1)
        return "the leader is gone"

    assert _on(h, "resume", 3, 2.0, refuse) == CommandOutcome(False, "the leader is gone")
    assert h.holding and asked == [1]
    _on(h, "resume", 3, 2.1, refuse)  # a repeat does not ask (nor clear a latch) again
    assert asked == [1]


def test_start_is_the_leaders():
    assert _on(HoldControl(True), "start", 1, 0.0).detail == "start is the leader's"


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
    _on(h, "land", 1, 0.0)
    assert h.on_leader_decision(HoldReason.LEADER_LOST, 1.0) is None  # the ground's stays
    assert h.hold is not None and h.hold.reason is HoldReason.COMMANDED


def test_a_hold_the_vehicle_does_not_follow_is_resent_bounded():
    h = HoldControl(True)
    assert h.retry(5.0, S.OFFBOARD) is None  # nothing held
    _on(h, "hold", 1, 10.0)
    assert h.retry(10.9, S.OFFBOARD) is None  # within retry_s
    assert h.retry(11.0, S.LOST_OFFBOARD) is None  # it switched: nothing to repeat
    sent = [t for t in (11.0 + 0.5 * k for k in range(20))
            if h.retry(t, S.OFFBOARD) is HoldCommand.HOLD]
    assert sent == [11.0, 12.0, 13.0, 14.0, 15.0] and h.retries == 5


def test_resume_on_a_disarmed_vehicle_fails_and_changes_nothing():
    """The plant (or PX4) restarted: the vehicle came back disarmed and the agent reports
    lost_offboard. A plain resume must not answer 'accepted' while nothing flies."""
    h = HoldControl(True)
    out = _on(h, "resume", 1, 0.0, state=S.LOST_OFFBOARD, status=DISARMED)
    assert not out.ok and out.detail.startswith("failed: disarmed") and not out.resume
    assert not out.wait
    out = _on(h, "resume", 2, 0.0, state=S.LINK_LOST, status=None)
    assert out == CommandOutcome(False, "failed: no vehicle link (link_lost)")


def test_resume_with_arm_answers_what_the_vehicle_did():
    h = HoldControl(True)
    out = _on(h, "resume", 1, 0.0, state=S.LOST_OFFBOARD, status=DISARMED, arm=True)
    assert out == CommandOutcome(resume=True, arm=True, wait=True)
    assert h.settle(0.5, S.ARMING, DISARMED) is None  # arming: not known yet
    # the ground station repeats (same seq) while the answer is pending: no ack yet
    assert _on(h, "resume", 1, 1.0, state=S.ARMING, status=DISARMED, arm=True) == \
        CommandOutcome(repeat=True, wait=True)
    assert h.settle(1.0, S.REQUEST_OFFBOARD, LOITER) is None  # armed, not yet in OFFBOARD
    assert h.settle(1.2, S.OFFBOARD, FLYING) == Answer("resume", 1, True, "offboard (re-armed)")
    assert h.settle(1.3, S.OFFBOARD, FLYING) is None  # answered once
    # a repeat after the answer gets the same answer, and does not act again
    assert _on(h, "resume", 1, 2.0, arm=True) == CommandOutcome(True, "offboard (re-armed)",
                                                                 repeat=True)


def test_a_resume_the_vehicle_does_not_follow_fails_after_settle_s():
    h = HoldControl(True, settle_s=3.0)
    assert _on(h, "resume", 1, 0.0, state=S.LOST_OFFBOARD, status=LOITER).wait
    assert h.settle(2.9, S.REQUEST_OFFBOARD, LOITER) is None
    assert h.settle(3.0, S.REQUEST_OFFBOARD, LOITER) == Answer(
        "resume", 1, False, "failed: not in offboard after 3 s (request_offboard, mode 4.3, "
                            "armed=True)")
    # the vehicle disarmed while we waited (no --arm): it says so at once
    assert _on(h, "resume", 2, 5.0, state=S.LOST_OFFBOARD, status=LOITER).wait
    assert h.settle(5.1, S.REQUEST_OFFBOARD, DISARMED) == Answer("resume", 2, False,
                                                                 "failed: disarmed")
    # already flying: answered at once
    assert _on(h, "resume", 3, 6.0) == CommandOutcome(detail="offboard", resume=True)


def test_hold_and_land_answer_once_the_vehicle_holds():
    h = HoldControl(True)
    assert _on(h, "hold", 1, 0.0).wait
    assert h.settle(0.5, S.OFFBOARD, FLYING) is None
    assert h.settle(0.8, S.LOST_OFFBOARD, LOITER) == Answer("hold", 1, True,
                                                            "holding (AUTO.LOITER)")
    assert _on(h, "land", 2, 1.0).wait
    assert h.settle(4.0, S.OFFBOARD, FLYING) == Answer(
        "land", 2, False, "failed: not landing after 3 s (offboard, mode 6.0, armed=True)")
    # a vehicle already in AUTO.LOITER (out of OFFBOARD) holds at once
    out = _on(h, "hold", 3, 5.0, state=S.LOST_OFFBOARD, status=LOITER)
    assert out.ok and not out.wait and out.detail == "holding (AUTO.LOITER)"


LANDING = VehicleStatus(True, 4, 6)  # armed, AUTO.LAND
RETURNING = VehicleStatus(True, 4, 5)  # armed, AUTO.RTL
ON_GROUND = VehicleStatus(False, 4, 3)  # landed and auto-disarmed (AUTO.LOITER)


def test_the_ack_waits_for_the_mode_asked_for_not_the_mode_before():
    """newuser pass 2, section 4: a hold to a landing vehicle was answered 'landing' from the
    heartbeat that predated the switch; a land to a holding one 'holding'."""
    h = HoldControl(True)
    out = _on(h, "hold", 1, 0.0, state=S.LOST_OFFBOARD, status=LANDING)
    assert out.send is HoldCommand.HOLD and out.wait  # not "landing (AUTO.LAND)"
    assert h.settle(0.1, S.LOST_OFFBOARD, LANDING) is None  # the old heartbeat answers nothing
    assert h.settle(0.3, S.LOST_OFFBOARD, LOITER) == Answer("hold", 1, True,
                                                            "holding (AUTO.LOITER)")
    out = _on(h, "land", 2, 1.0, state=S.LOST_OFFBOARD, status=LOITER)
    assert out.send is HoldCommand.LAND and out.wait  # not "holding (AUTO.LOITER)"
    assert h.settle(1.1, S.LOST_OFFBOARD, LOITER) is None
    assert h.settle(1.3, S.LOST_OFFBOARD, LANDING) == Answer("land", 2, True,
                                                             "landing (AUTO.LAND)")
    # it touched down and auto-disarmed before we saw AUTO.LAND: landed is what land asked
    _on(h, "land", 3, 2.0, state=S.LOST_OFFBOARD, status=LOITER)
    assert h.settle(2.2, S.LOST_OFFBOARD, ON_GROUND) == Answer(
        "land", 3, True, "landed, disarmed (AUTO.LOITER)")


def test_hold_or_land_to_a_landed_disarmed_vehicle_sends_nothing_and_says_so():
    h = HoldControl(True)
    out = _on(h, "land", 1, 0.0, state=S.LOST_OFFBOARD, status=ON_GROUND)
    assert out == CommandOutcome(detail="on the ground, disarmed (AUTO.LOITER)")
    out = _on(h, "rtl", 2, 0.0, state=S.LOST_OFFBOARD, status=ON_GROUND)
    assert not out.ok and out.send is None and out.detail.startswith("denied: disarmed")


def test_rtl_is_answered_when_the_vehicle_returns():
    h = HoldControl(True)
    out = _on(h, "rtl", 1, 0.0)
    assert out.send is HoldCommand.RTL and out.wait
    assert h.vehicle_state(S.OFFBOARD) is VehicleState.OFFBOARD_RTL_PENDING
    assert h.settle(0.2, S.LOST_OFFBOARD, LOITER) is None
    assert h.settle(0.4, S.LOST_OFFBOARD, RETURNING) == Answer("rtl", 1, True,
                                                               "returning (AUTO.RTL)")
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.RTL_COMMANDED
    _on(h, "rtl", 2, 1.0)  # near home: RTL is over at once and lands
    assert h.settle(1.2, S.LOST_OFFBOARD, LANDING) == Answer(
        "rtl", 2, True, "back above home, landing (AUTO.LAND)")


def test_before_take_off_hold_and_land_keep_the_vehicle_on_the_ground():
    """newuser pass 2, section 3: a land 3 s after up (vehicles disarmed, streaming) was
    answered 'holding', and the agent then armed and entered OFFBOARD anyway."""
    h = HoldControl(True)
    disarmed = VehicleStatus(False, 4, 3)
    out = _on(h, "land", 1, 0.0, state=S.STREAMING, status=disarmed, flew=False)
    assert out.ok and out.ground and out.send is None and not out.wait
    assert out.detail == ("held on the ground: not taken off (streaming, disarmed); start-up "
                          "stopped, `resume` continues it")
    assert h.vehicle_state(S.STREAMING) is VehicleState.GROUND_HOLD
    assert _on(h, "hold", 2, 1.0, state=S.ARMING, status=LOITER, flew=False).detail == (
        "held on the ground: not taken off (arming, armed: disarming); start-up stopped, "
        "`resume` continues it")
    out = _on(h, "resume", 3, 2.0, state=S.STREAMING, status=disarmed, flew=False)
    assert out == CommandOutcome(resume=True, detail="ground hold released: start-up under way "
                                                     "(streaming, not taken off yet)")
    assert h.vehicle_state(S.STREAMING) is VehicleState.STREAMING and not h.holding
    # nothing held: a resume before take-off says the start-up is under way, asks no --arm
    out = _on(h, "resume", 4, 3.0, state=S.ARMING, status=disarmed, flew=False)
    assert out.ok and not out.resume and out.detail.startswith("nothing held")


def test_a_takeover_is_reported_unless_we_asked_for_the_mode_change():
    h = HoldControl(True)
    assert h.vehicle_state(S.LOST_OFFBOARD, taken_over=True) is VehicleState.TAKEN_OVER
    assert h.vehicle_state(S.LOST_OFFBOARD) is VehicleState.LOST_OFFBOARD
    _on(h, "hold", 1, 0.0)  # our own hold leaves OFFBOARD while the setpoints flow too
    assert h.vehicle_state(S.LOST_OFFBOARD, taken_over=True) is VehicleState.HOLD_COMMANDED
