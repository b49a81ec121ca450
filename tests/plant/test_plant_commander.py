"""Pure commander state-machine tests: no sockets, the clock is a number we advance."""

from __future__ import annotations

import math

import pytest

from sim_plant.commander import (
    ARM_TRANSITIONS,
    DISARM,
    MODE_TRANSITIONS,
    ArmTrigger,
    Command,
    Commander,
    CommanderConfig,
    ModeTrigger,
    Observation,
    offboard_loss_action,
)
from sim_plant.errors import IllegalTransition
from sim_plant.px4 import (
    AutoSub,
    LandedState,
    MainMode,
    Mode,
    Result,
    decode_custom_mode,
    encode_custom_mode,
)
from sim_plant.setpoints import Setpoint

NAN = math.nan
GROUND = Observation((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True)
AIR = Observation((1.0, 2.0, 5.0), (0.0, 0.0, 0.0), False)
ACC = Setpoint(acc=(1.0, 0.0, 0.0))


def cmd(command: int, *params: float) -> Command:
    p = list(params) + [0.0] * (7 - len(params))
    return Command(command, tuple(p))  # type: ignore[arg-type]


def arm(c: Commander, t: float, obs: Observation = GROUND, force: bool = False) -> Result:
    return c.command(cmd(400, 1.0, 21196.0 if force else 0.0), t, obs)


def disarm(c: Commander, t: float, obs: Observation = GROUND, force: bool = False) -> Result:
    return c.command(cmd(400, 0.0, 21196.0 if force else 0.0), t, obs)


def offboard(c: Commander, t: float, obs: Observation = GROUND) -> Result:
    return c.command(cmd(176, 1.0, 6.0, 0.0), t, obs)


def stream(c: Commander, t0: float, t1: float, rate_hz: float = 10.0) -> float:
    t = t0
    while t <= t1 + 1e-9:
        c.setpoint(ACC, t)
        t += 1.0 / rate_hz
    return t - 1.0 / rate_hz


@pytest.fixture
def c() -> Commander:
    return Commander.create(CommanderConfig(), (0.0, 0.0, 0.0))


def test_px4_custom_mode_encoding() -> None:
    assert Mode.OFFBOARD.custom_mode == 393216
    assert Mode.POSCTL.custom_mode == 196608
    assert Mode.AUTO_LOITER.custom_mode == 50593792
    assert decode_custom_mode(encode_custom_mode(4, 6)) == (4, 6)


def test_px4_modes_agree_with_pymavlink() -> None:
    """The plant's PX4 mode numbers and packing (px4_custom_mode.h, typed in once in
    sim_plant/px4.py) against pymavlink's, an independent copy of the same header."""
    from pymavlink import mavutil

    for m in MainMode:
        assert m == getattr(mavutil, f"PX4_CUSTOM_MAIN_MODE_{m.name}")
    for s in AutoSub:
        assert s == getattr(mavutil, f"PX4_CUSTOM_SUB_MODE_AUTO_{s.name}")
    names = {Mode.POSCTL: "POSCTL", Mode.AUTO_TAKEOFF: "TAKEOFF", Mode.AUTO_LOITER: "LOITER",
             Mode.AUTO_RTL: "RTL", Mode.AUTO_LAND: "LAND", Mode.OFFBOARD: "OFFBOARD"}
    for mode, name in names.items():
        assert mavutil.interpret_px4_mode(0, mode.custom_mode) == name
        assert mavutil.px4_map[name][1:] == mode.value


def test_boots_disarmed_in_hold_on_ground(c: Commander) -> None:
    assert not c.armed and c.mode is Mode.AUTO_LOITER
    assert c.landed_state is LandedState.ON_GROUND


def test_arm_disarm_on_ground(c: Commander) -> None:
    assert arm(c, 0.0) is Result.ACCEPTED and c.armed
    assert arm(c, 0.1) is Result.ACCEPTED  # already armed: no-op, still ACCEPTED
    assert disarm(c, 0.2) is Result.ACCEPTED and not c.armed
    assert disarm(c, 0.3) is Result.ACCEPTED


def test_arm_param_nan_or_garbage_is_denied(c: Commander) -> None:
    assert c.command(cmd(400, NAN, NAN, NAN, NAN, NAN, NAN, NAN), 0.0, GROUND) is Result.DENIED
    assert c.command(cmd(400, 0.5), 0.0, GROUND) is Result.DENIED
    assert not c.armed


def test_disarm_in_air_rejected_unless_forced(c: Commander) -> None:
    arm(c, 0.0)
    c.tick(0.1, AIR)
    assert disarm(c, 0.2, AIR) is Result.TEMPORARILY_REJECTED and c.armed
    assert disarm(c, 0.3, AIR, force=True) is Result.ACCEPTED and not c.armed


def test_one_setpoint_then_offboard_is_accepted(c: Commander) -> None:
    # PX4's offboardCheck.cpp: available while the latest setpoint is younger than
    # COM_OF_LOSS_T -- MAVSDK's "set one setpoint, then offboard.start()"
    assert offboard(c, 0.0) is Result.TEMPORARILY_REJECTED  # no setpoint ever
    c.setpoint(ACC, 5.0)
    assert offboard(c, 5.0) is Result.ACCEPTED
    assert c.mode is Mode.OFFBOARD
    assert c.target.acc == (1.0, 0.0, 0.0)


def test_offboard_refused_once_the_latest_setpoint_is_com_of_loss_t_old(c: Commander) -> None:
    c.setpoint(ACC, 0.0)
    assert offboard(c, 0.999) is Result.ACCEPTED
    c.command(cmd(176, 1.0, 4.0, 3.0), 0.999, GROUND)  # back to AUTO.LOITER
    assert offboard(c, 1.0) is Result.TEMPORARILY_REJECTED  # 1.0 s old: not recent
    assert c.mode is Mode.AUTO_LOITER
    last = stream(c, 10.0, 13.0, rate_hz=1.5)  # slow but recent: PX4 checks only the age
    assert offboard(c, last + 0.5) is Result.ACCEPTED


def test_offboard_entry_follows_com_of_loss_t() -> None:
    c = Commander.create(CommanderConfig(offboard_loss_timeout_s=3.0), (0.0, 0.0, 0.0))
    c.setpoint(ACC, 0.0)
    assert offboard(c, 2.5) is Result.ACCEPTED


def test_offboard_loss_falls_back_to_hold_after_timeout(c: Commander) -> None:
    arm(c, 0.0)
    last = stream(c, 0.0, 1.5)
    assert offboard(c, last) is Result.ACCEPTED
    c.tick(last + 0.99, AIR)
    assert c.mode is Mode.OFFBOARD
    c.tick(last + 1.01, AIR)
    assert c.mode is Mode.AUTO_LOITER
    assert c.target.pos == AIR.pos  # holds where the loss was detected
    assert any("lost" in e.detail for e in c.drain_events())


def test_setpoint_keeps_offboard_alive(c: Commander) -> None:
    arm(c, 0.0)
    last = stream(c, 0.0, 1.5)
    offboard(c, last)
    last = stream(c, last + 0.1, last + 5.0)
    c.tick(last + 0.5, AIR)
    assert c.mode is Mode.OFFBOARD


def test_arming_in_offboard_requires_the_stream(c: Commander) -> None:
    c.setpoint(ACC, 0.0)
    assert offboard(c, 0.0) is Result.ACCEPTED  # disarmed: PX4 allows the switch
    c.tick(5.0, GROUND)  # no failsafe while disarmed (PX4's framework): stays in OFFBOARD
    assert c.mode is Mode.OFFBOARD
    assert arm(c, 5.0) is Result.TEMPORARILY_REJECTED and not c.armed
    c.setpoint(ACC, 6.0)
    assert arm(c, 6.05) is Result.ACCEPTED
    c.tick(7.1, GROUND)  # armed now: the loss failsafe acts
    assert c.mode is Mode.AUTO_LOITER


def test_preflight_auto_disarm_after_ten_seconds(c: Commander) -> None:
    arm(c, 0.0)
    c.tick(9.9, GROUND)
    assert c.armed
    c.tick(10.0, GROUND)
    assert not c.armed


def test_auto_disarm_two_seconds_after_landing(c: Commander) -> None:
    arm(c, 0.0)
    c.tick(1.0, AIR)
    assert c.command(cmd(21), 2.0, AIR) is Result.ACCEPTED
    assert c.mode is Mode.AUTO_LAND and c.landed_state is LandedState.LANDING
    assert c.target.vel[2] == pytest.approx(-0.7)
    c.tick(5.0, GROUND)
    c.tick(6.9, GROUND)
    assert c.armed
    c.tick(7.0, GROUND)
    assert not c.armed and c.mode is Mode.AUTO_LOITER


def test_takeoff_goes_to_default_altitude_then_hold(c: Commander) -> None:
    arm(c, 0.0)
    assert c.command(cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN), 0.1, GROUND) is Result.ACCEPTED
    assert c.mode is Mode.AUTO_TAKEOFF and c.target.pos[2] == pytest.approx(2.5)
    c.tick(1.0, Observation((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), False))
    assert c.mode is Mode.AUTO_TAKEOFF and c.landed_state is LandedState.TAKEOFF
    c.tick(2.0, Observation((0.0, 0.0, 2.45), (0.0, 0.0, 0.1), False))
    assert c.mode is Mode.AUTO_LOITER


def test_takeoff_altitude_is_amsl(c: Commander) -> None:
    c.command(cmd(22, 0, 0, 0, 0, 0, 0, 488.0 + 7.0), 0.0, GROUND)
    assert c.target.pos[2] == pytest.approx(7.0)


def test_set_mode_nan_and_unknown_modes(c: Commander) -> None:
    assert c.command(cmd(176, NAN, NAN, NAN), 0.0, GROUND) is Result.DENIED
    assert c.command(cmd(176, 1.0, 1.0, 0.0), 0.0, GROUND) is Result.TEMPORARILY_REJECTED
    assert c.command(cmd(176, 1.0, 42.0, 0.0), 0.0, GROUND) is Result.UNSUPPORTED
    assert c.command(cmd(176, 1.0, 3.0, NAN), 0.0, GROUND) is Result.ACCEPTED
    assert c.mode is Mode.POSCTL
    assert c.set_mode(1, Mode.AUTO_LOITER.custom_mode, 0.1, GROUND) is Result.ACCEPTED
    assert c.mode is Mode.AUTO_LOITER


def test_arming_denied_in_land(c: Commander) -> None:
    c.command(cmd(21), 0.0, GROUND)
    assert arm(c, 0.1) is Result.TEMPORARILY_REJECTED
    assert arm(c, 0.2, force=True) is Result.ACCEPTED


def test_unknown_command_unsupported(c: Commander) -> None:
    assert c.command(cmd(31337), 0.0, GROUND) is Result.UNSUPPORTED


def test_rtl_flies_home_then_lands(c: Commander) -> None:
    arm(c, 0.0)
    c.tick(0.5, AIR)
    assert c.command(cmd(20), 1.0, AIR) is Result.ACCEPTED
    assert c.target.pos[:2] == (0.0, 0.0)
    c.tick(5.0, Observation((0.2, 0.1, 5.0), (0.0, 0.0, 0.0), False))
    assert c.mode is Mode.AUTO_LAND


def test_illegal_transitions_raise(c: Commander) -> None:
    with pytest.raises(IllegalTransition):
        c._fire_arm(ArmTrigger.AUTO_DISARM, 0.0, "test")  # disarmed already
    with pytest.raises(IllegalTransition):
        c._fire_mode(ModeTrigger.OFFBOARD_LOST, 0.0, GROUND, "test")  # not in offboard
    assert (Mode.AUTO_LOITER, ModeTrigger.TAKEOFF_DONE) not in MODE_TRANSITIONS
    assert (False, ArmTrigger.DISARM) not in ARM_TRANSITIONS


def test_planar_vehicle_is_airborne_when_armed() -> None:
    c = Commander.create(CommanderConfig(planar=True), (0.0, 0.0, 0.0))
    arm(c, 0.0)
    c.tick(0.1, GROUND)  # the world's land detector is ignored for planar vehicles
    assert c.landed_state is LandedState.IN_AIR
    c.tick(20.0, GROUND)
    assert c.armed  # no pre-flight disarm: it is flying in its plane
    c.command(cmd(22), 21.0, GROUND)
    c.tick(21.1, GROUND)
    assert c.mode is Mode.AUTO_LOITER
    c.command(cmd(21), 22.0, GROUND)
    c.tick(22.1, GROUND)
    c.tick(24.2, GROUND)
    assert not c.armed


# ---------------------------------------------------------------- offboard loss, PX4's code
# failsafe.cpp checkModeFallback / fromOffboardLossActParam / manualControlLossFallbackAction,
# framework.cpp removeAction (docs/plant.md, "Where PX4's guide and code differ")


def _lose_offboard(c: Commander) -> float:
    """Arm, fly OFFBOARD, stop the setpoints; returns the time the failsafe acted."""
    arm(c, 0.0)
    last = stream(c, 0.0, 1.5)
    assert offboard(c, last) is Result.ACCEPTED
    c.tick(last + 1.01, AIR)
    return last + 1.01


@pytest.mark.parametrize(("obl", "rcl", "want"), [
    (5, 2, Mode.AUTO_LOITER), (3, 1, Mode.AUTO_RTL), (4, 2, Mode.AUTO_LAND),
    (7, 2, DISARM),
    # manual-mode fallbacks need RC: without it NAV_RCL_ACT is carried out
    (0, 2, Mode.AUTO_RTL), (1, 1, Mode.AUTO_LOITER), (2, 3, Mode.AUTO_LAND), (0, 6, DISARM),
])
def test_offboard_loss_action_as_px4_selects_it_without_rc(obl: int, rcl: int,
                                                           want: Mode | str) -> None:
    assert offboard_loss_action(obl, rcl) == want


@pytest.mark.parametrize(("obl", "rcl", "says"), [
    (6, 2, "Terminate"), (0, 0, "NAV_RCL_ACT 0"), (0, 7, "NAV_RCL_ACT 7"),
    (0, 5, "NAV_RCL_ACT 5"), (8, 2, "COM_OBL_RC_ACT 8"), (5, 4, "NAV_RCL_ACT 4"),
])
def test_unflyable_offboard_loss_parameters_are_refused(obl: int, rcl: int, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        CommanderConfig(com_obl_rc_act=obl, nav_rcl_act=rcl)


def test_setpoints_back_return_the_vehicle_to_offboard(c: Commander) -> None:
    t = _lose_offboard(c)
    assert c.mode is Mode.AUTO_LOITER
    c.tick(t + 3.0, AIR)
    assert c.mode is Mode.AUTO_LOITER  # holds while nothing arrives
    back = Setpoint(acc=(0.0, 2.0, 0.0))
    c.setpoint(back, t + 3.1)
    c.tick(t + 3.12, AIR)
    assert c.mode is Mode.OFFBOARD and c.armed
    assert c.target.acc == back.acc  # flies the new setpoint at once
    assert any("failsafe cleared" in e.detail for e in c.drain_events())
    c.tick(t + 4.2, AIR)  # and a second loss is a failsafe again
    assert c.mode is Mode.AUTO_LOITER


def test_a_mode_request_during_the_failsafe_ends_the_way_back(c: Commander) -> None:
    t = _lose_offboard(c)
    assert c.command(cmd(176, 1.0, 4.0, 3.0), t + 0.5, AIR) is Result.ACCEPTED  # Hold, asked
    c.setpoint(ACC, t + 1.0)
    c.tick(t + 1.02, AIR)
    assert c.mode is Mode.AUTO_LOITER  # the operator's Hold, not the failsafe's
    assert offboard(c, t + 1.05, AIR) is Result.ACCEPTED  # re-engaging is a request


def test_latch_option_keeps_the_failsafe_mode_until_a_request() -> None:
    c = Commander.create(CommanderConfig(offboard_loss_latch=True), (0.0, 0.0, 0.0))
    t = _lose_offboard(c)
    c.setpoint(ACC, t + 0.5)
    c.tick(t + 0.52, AIR)
    assert c.mode is Mode.AUTO_LOITER
    assert offboard(c, t + 0.6, AIR) is Result.ACCEPTED


def test_px4_defaults_without_rc_return_then_go_back_to_offboard() -> None:
    c = Commander.create(CommanderConfig(com_obl_rc_act=0, nav_rcl_act=2), (0.0, 0.0, 0.0))
    t = _lose_offboard(c)
    assert c.mode is Mode.AUTO_RTL
    assert c.target.pos[:2] == (0.0, 0.0)  # towards home
    c.tick(t + 1.0, Observation((0.2, 0.1, 5.0), (0.0, 0.0, 0.0), False))
    assert c.mode is Mode.AUTO_LAND  # RTL's landing: still the failsafe
    c.setpoint(ACC, t + 1.5)
    c.tick(t + 1.52, AIR)
    assert c.mode is Mode.OFFBOARD


def test_offboard_loss_land_and_disarm_actions() -> None:
    c = Commander.create(CommanderConfig(com_obl_rc_act=4), (0.0, 0.0, 0.0))
    _lose_offboard(c)
    assert c.mode is Mode.AUTO_LAND
    c = Commander.create(CommanderConfig(com_obl_rc_act=7), (0.0, 0.0, 0.0))
    t = _lose_offboard(c)
    assert not c.armed and c.mode is Mode.OFFBOARD  # disarmed in the air, as PX4 does
    c.setpoint(ACC, t + 0.5)
    c.tick(t + 0.52, AIR)
    assert not c.armed  # setpoints do not arm it
