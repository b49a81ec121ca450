"""agent.offboard.OffboardSupervisor: PX4 companion start-up/shutdown with a fake clock."""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from agent import offboard
from agent.offboard import IllegalTransition, OffboardState, OffboardSupervisor, VehicleStatus

DISARMED_HOLD = VehicleStatus(False, 4, 3)
ARMED_HOLD = VehicleStatus(True, 4, 3)
ARMED_OFFBOARD = VehicleStatus(True, 6, 0)


def test_px4_modes_agree_with_pymavlink():
    """The agent's PX4 mode numbers (px4_custom_mode.h, typed in once in agent/offboard.py)
    and its HEARTBEAT decoding against pymavlink's independent copy and decoder."""
    assert offboard.PX4_MAIN_OFFBOARD == mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
    assert offboard.PX4_MAIN_AUTO == mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
    assert offboard.PX4_SUB_LOITER == mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
    assert offboard.PX4_SUB_LAND == mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND
    assert offboard.PX4_SUB_RTL == mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
    armed = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1
    # HEARTBEAT.custom_mode words as PX4 sends them: OFFBOARD, AUTO.LOITER, AUTO.LAND, POSCTL,
    # AUTO.RTL
    for word in (393216, 50593792, 100925440, 196608, 84148224):
        st = VehicleStatus.from_custom_mode(armed, word)
        name = mavutil.interpret_px4_mode(armed, word)
        assert st.armed and st.offboard == (name == "OFFBOARD")
        assert st.holding == (name in ("LOITER", "LAND", "RTL"))
    assert not VehicleStatus.from_custom_mode(1, 393216).armed


def test_startup_sequence_streams_arms_then_requests_offboard():
    s = OffboardSupervisor()
    assert s.tick(0.0) == []  # nothing before a heartbeat
    s.heartbeat(0.1, DISARMED_HOLD)
    assert s.state is OffboardState.STREAMING
    assert s.tick(1.0) == []  # PX4 wants > 1 s of setpoints first
    assert s.tick(1.4) == ["arm"]
    assert s.tick(1.5) == []  # retry period
    assert s.tick(1.95) == ["arm"]
    s.heartbeat(2.0, ARMED_HOLD)
    assert s.tick(2.0) == ["offboard"]
    s.heartbeat(2.3, ARMED_OFFBOARD)
    assert s.flying


def test_a_ground_hold_before_take_off_stops_the_start_up_until_resume():
    """newuser pass 2, section 3: after a hold before the mission the agent armed and
    entered OFFBOARD anyway. Held, it neither arms nor requests OFFBOARD, and disarms a
    vehicle armed meanwhile; resume lets the start-up go on."""
    s = OffboardSupervisor()
    s.heartbeat(0.1, DISARMED_HOLD)
    assert s.tick(1.4) == ["arm"]
    s.hold_on_ground(1.5)
    assert s.state is OffboardState.STREAMING and s.grounded
    for k in range(20):  # disarmed: nothing to send, whatever the time
        s.heartbeat(1.5 + 0.5 * k, DISARMED_HOLD)
        assert s.tick(1.5 + 0.5 * k) == []
    s.heartbeat(12.0, ARMED_HOLD)  # the arm sent before the hold was carried out
    assert s.tick(12.0) == ["disarm"]
    s.heartbeat(12.3, DISARMED_HOLD)
    assert s.tick(13.0) == [] and s.state is OffboardState.STREAMING
    s.heartbeat(20.0, DISARMED_HOLD)
    s.resume(20.0)
    assert not s.grounded and s.tick(20.5) == []  # streams stream_before_s again
    assert s.tick(21.3) == ["arm"]
    s.heartbeat(21.4, ARMED_HOLD)
    assert s.tick(21.4) == ["offboard"]
    s.heartbeat(21.5, ARMED_OFFBOARD)
    assert s.flying and s.flew
    s.hold_on_ground(22.0)  # it has taken off: an ordinary hold's business, not this
    assert not s.grounded and s.flying


def test_a_mode_change_while_setpoints_flow_is_a_takeover_not_an_offboard_loss():
    """A ground station's RTL mid-mission (newuser pass 2, section 9): the vehicle left
    OFFBOARD while our setpoints had flowed without a gap for 3.5 s; PX4's offboard-loss
    failsafe needs them to stop for COM_OF_LOSS_T (1 s)."""
    s = OffboardSupervisor()
    s.heartbeat(0.0, DISARMED_HOLD)
    s.tick(1.3)
    s.heartbeat(1.4, ARMED_HOLD)
    s.tick(1.4)
    s.heartbeat(1.5, ARMED_OFFBOARD)
    s.heartbeat(5.0, VehicleStatus(True, 4, 5), streamed_s=3.5)
    assert s.state is OffboardState.LOST_OFFBOARD and s.taken_over
    assert s.events[-1].endswith("(vehicle mode 4.5, armed=True, setpoints flowing: taken over)")
    s.resume(6.0)
    assert not s.taken_over  # back to REQUEST_OFFBOARD
    s.heartbeat(6.1, ARMED_OFFBOARD)
    s.heartbeat(9.0, ARMED_HOLD, streamed_s=0.0)  # our stream had stopped: a failsafe
    assert s.state is OffboardState.LOST_OFFBOARD and not s.taken_over
    s.resume(10.0)
    s.heartbeat(10.1, ARMED_OFFBOARD)
    # the stream came back 0.3 s ago (a stalled agent resuming) and the heartbeat from
    # before it arrives now: still the failsafe, not a takeover
    s.heartbeat(12.0, ARMED_HOLD, streamed_s=0.3)
    assert s.state is OffboardState.LOST_OFFBOARD and not s.taken_over
    s.resume(13.0)
    s.heartbeat(13.1, ARMED_OFFBOARD)
    # a plant restarted within the link timeout: its vehicle is back disarmed while we
    # streamed; a restart, not a takeover
    s.heartbeat(15.0, DISARMED_HOLD, streamed_s=5.0)
    assert s.state is OffboardState.LOST_OFFBOARD and not s.taken_over


def test_a_failsafe_is_reported_and_not_overridden():
    s = OffboardSupervisor()
    s.heartbeat(0.0, DISARMED_HOLD)
    s.tick(1.3)
    s.heartbeat(1.4, ARMED_HOLD)
    s.tick(1.4)
    s.heartbeat(1.5, ARMED_OFFBOARD)
    s.heartbeat(5.0, ARMED_HOLD)  # vehicle fell back to hold (offboard loss)
    assert s.state is OffboardState.LOST_OFFBOARD
    assert s.tick(5.5) == []  # no automatic re-entry
    s.resume(6.0)
    assert s.tick(6.0) == ["offboard"]


def test_a_vehicle_that_came_back_disarmed_is_armed_only_when_resume_asks():
    """A restarted plant (or PX4): OFFBOARD -> disarmed. Never re-armed by the companion on
    its own; ``resume(arm=True)`` arms, then requests OFFBOARD."""
    s = OffboardSupervisor()
    s.heartbeat(0.0, DISARMED_HOLD)
    s.tick(1.3)
    s.heartbeat(1.4, ARMED_HOLD)
    s.tick(1.4)
    s.heartbeat(1.5, ARMED_OFFBOARD)
    s.heartbeat(5.0, DISARMED_HOLD)
    assert s.state is OffboardState.LOST_OFFBOARD
    sent = []
    for t in (5.5, 6.5, 7.5, 8.5, 9.5):
        s.heartbeat(t, DISARMED_HOLD)
        sent += s.tick(t)
    assert sent == [] and s.state is OffboardState.LOST_OFFBOARD  # no re-arm by itself
    s.resume(10.0, arm=True)
    assert s.state is OffboardState.ARMING and s.tick(10.0) == ["arm"]
    s.heartbeat(10.2, ARMED_HOLD)
    assert s.tick(10.6) == ["offboard"]
    s.heartbeat(10.8, ARMED_OFFBOARD)
    assert s.flying
    s.heartbeat(20.0, ARMED_HOLD)
    s.resume(21.0, arm=True)  # armed already: straight to the OFFBOARD request
    assert s.state is OffboardState.REQUEST_OFFBOARD
    # the link lost for longer than link_timeout_s (a plant restart), then back disarmed:
    # it flew, so it is not armed again by the start-up sequence
    s.heartbeat(21.2, ARMED_OFFBOARD)
    assert s.flying and s.tick(25.0) == [] and s.state is OffboardState.LINK_LOST
    s.heartbeat(26.0, DISARMED_HOLD)
    assert s.state is OffboardState.LOST_OFFBOARD
    assert [c for t in (27.0, 28.0) for c in (s.heartbeat(t, DISARMED_HOLD), s.tick(t))[1]] == []


def test_link_loss_after_three_seconds_and_recovery():
    s = OffboardSupervisor()
    s.heartbeat(0.0, DISARMED_HOLD)
    s.tick(1.3)
    s.heartbeat(1.4, ARMED_OFFBOARD)
    s.tick(1.4)
    s.heartbeat(2.0, ARMED_OFFBOARD)
    assert s.state is OffboardState.OFFBOARD
    s.tick(5.1)
    assert s.state is OffboardState.LINK_LOST
    s.heartbeat(6.0, ARMED_OFFBOARD)
    assert s.state is OffboardState.OFFBOARD


def test_arming_gives_up_after_max_tries_and_stop_commands_hold():
    s = OffboardSupervisor(max_tries=3)
    s.heartbeat(0.0, DISARMED_HOLD)
    sent = [c for k in range(40) for c in s.tick(1.3 + 0.1 * k)]
    assert sent == ["arm"] * 3
    assert s.state is OffboardState.FAILED
    s2 = OffboardSupervisor(on_exit="land")
    s2.heartbeat(0.0, ARMED_OFFBOARD)
    s2.tick(1.3)
    s2.request_stop(2.0)
    assert s2.tick(2.0) == ["land"]
    s2.heartbeat(2.2, VehicleStatus(True, 4, 6))
    s2.tick(2.3)
    assert s2.state is OffboardState.STOPPED


def test_illegal_transition_raises():
    s = OffboardSupervisor()
    with pytest.raises(IllegalTransition):
        s._go(OffboardState.OFFBOARD, 0.0)


def test_custom_mode_decoding_matches_px4():
    assert VehicleStatus.from_custom_mode(129, 393216) == ARMED_OFFBOARD
    assert VehicleStatus.from_custom_mode(1, 50593792) == DISARMED_HOLD
