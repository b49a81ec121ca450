"""The vehicle's commander: arming, flight modes, offboard rules, failsafes (pure, synchronous).

Theory of operation
-------------------
One :class:`Commander` per vehicle, modelled on PX4's ``commander`` + navigator for the
part of MAVLink a companion computer uses. It holds two orthogonal pieces of state, each
changed only through its transition table below (an illegal trigger raises
:class:`~sim_plant.errors.IllegalTransition`):

* the arming state (``ARM_TRANSITIONS``), and
* the navigation mode (``MODE_TRANSITIONS``): POSCTL, AUTO.TAKEOFF, AUTO.LOITER (Hold),
  AUTO.RTL, AUTO.LAND, OFFBOARD.

Inputs are events with the time passed in (``t_s``, seconds on the vehicle's monotonic
clock): :meth:`command` (COMMAND_LONG/INT), :meth:`set_mode` (SET_MODE), :meth:`setpoint`
(an already validated SET_POSITION_TARGET_LOCAL_NED) and :meth:`tick` (called periodically
with the latest :class:`Observation`). Outputs are the ACK result of each command, the
:attr:`target` the position controller must track, and :class:`Event` records for the log.

PX4 rules implemented (PX4's commander and navigator; parameter names as in PX4's
parameter reference):

* OFFBOARD is available while the latest setpoint is younger than
  ``offboard_loss_timeout_s`` (COM_OF_LOSS_T, 1.0 s) -- PX4's code
  (``HealthAndArmingChecks/checks/offboardCheck.cpp``), not its user guide's "stream for a
  second at > 2 Hz first", which is advice to the sender: one setpoint, then a mode switch,
  is accepted (MAVSDK's documented pattern). The estimate each setpoint kind needs (position,
  velocity, attitude) is always valid here. Otherwise TEMPORARILY_REJECTED (what commander
  answers a mode switch whose requirements are not met). Arming while in OFFBOARD needs it too.
* Offboard loss: armed in OFFBOARD, no setpoint for ``offboard_loss_timeout_s``
  (COM_OF_LOSS_T, 1.0 s) -> the failsafe action :func:`offboard_loss_action` picks from
  COM_OBL_RC_ACT / NAV_RCL_ACT as PX4's ``failsafe.cpp`` ``checkModeFallback`` does for a
  vehicle without manual control (the plant has no RC): Hold (AUTO.LOITER, holding the
  position where the loss was detected), Return, Land or Disarm. Disarmed, nothing happens
  (PX4's failsafe framework acts only while armed).
* The offboard-loss failsafe is PX4's *mode fallback*, whose clear condition is
  ``WhenConditionClears`` (``failsafe/framework.h``) and which leaves the user's intended
  mode at OFFBOARD: when a setpoint arrives again the vehicle goes back to OFFBOARD by
  itself, unless a mode was requested (or the vehicle disarmed) in between.
  ``offboard_loss_latch`` keeps the vehicle in the failsafe mode until a mode request
  instead (not PX4; the plant's behaviour before it followed the code).
* Auto-disarm while landed: ``disarm_preflight_s`` (COM_DISARM_PRFLT, 10 s) after arming
  without taking off, ``disarm_land_s`` (COM_DISARM_LAND, 2 s) after a landing; a negative
  delay disables it (PX4's parameter reference).
* ARM_DISARM: param1 1/0 (anything else DENIED), param2 21196 forces (arm without checks,
  disarm in the air = kill). Disarming in the air is TEMPORARILY_REJECTED. Arming in
  AUTO.LAND / AUTO.RTL is TEMPORARILY_REJECTED.
* NAV_TAKEOFF: param7 is an AMSL altitude; NaN, or below 1 m above home, selects
  ``takeoff_alt_default_m`` above home (MIS_TAKEOFF_ALT 2.5 m). Reaching the altitude
  switches to AUTO.LOITER. NAV_LAND descends at ``land_speed_m_s`` and auto-disarms.
* A planar (2-D) vehicle has a fixed altitude: it is "landed" exactly when disarmed or in
  AUTO.LAND, and a take-off completes at once.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from sim_plant.errors import IllegalTransition
from sim_plant.px4 import (
    BASE_MODE_CUSTOM,
    LandedState,
    Mode,
    Result,
    decode_custom_mode,
    mode_from_main_sub,
)
from sim_plant.setpoints import Setpoint

__all__ = [
    "ARM_TRANSITIONS",
    "COM_OBL_RC_ACT_VALUES",
    "DISARM",
    "MODE_TRANSITIONS",
    "NAV_RCL_ACT_VALUES",
    "ArmTrigger",
    "Command",
    "Commander",
    "CommanderConfig",
    "ControlTarget",
    "Event",
    "ModeTrigger",
    "Observation",
    "offboard_loss_action",
]

MAV_CMD_NAV_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
FORCE_MAGIC = 21196.0  # ARM_DISARM param2 that forces (MAVLink's description of the command)
COMMANDER_COMMANDS = frozenset({MAV_CMD_NAV_RTL, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF,
                                MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM})

_NAN = math.nan
Vec3 = tuple[float, float, float]


class ArmTrigger(enum.Enum):
    ARM = "arm"
    FORCE_ARM = "force_arm"
    DISARM = "disarm"
    FORCE_DISARM = "force_disarm"
    AUTO_DISARM = "auto_disarm"


class ModeTrigger(enum.Enum):
    REQ_POSCTL = "req_posctl"
    REQ_LOITER = "req_loiter"
    REQ_OFFBOARD = "req_offboard"
    REQ_TAKEOFF = "req_takeoff"
    REQ_LAND = "req_land"
    REQ_RTL = "req_rtl"
    TAKEOFF_DONE = "takeoff_done"
    OFFBOARD_LOST = "offboard_lost"  # failsafe action Hold
    OFFBOARD_LOST_RTL = "offboard_lost_rtl"  # failsafe action Return
    OFFBOARD_LOST_LAND = "offboard_lost_land"  # failsafe action Land
    OFFBOARD_REGAINED = "offboard_regained"  # setpoints back: the failsafe clears
    RTL_ARRIVED = "rtl_arrived"
    LANDED_DISARMED = "landed_disarmed"


# (armed, trigger) -> armed
ARM_TRANSITIONS: dict[tuple[bool, ArmTrigger], bool] = {
    (False, ArmTrigger.ARM): True,
    (False, ArmTrigger.FORCE_ARM): True,
    (True, ArmTrigger.DISARM): False,
    (True, ArmTrigger.FORCE_DISARM): False,
    (True, ArmTrigger.AUTO_DISARM): False,
}

_REQUESTS: dict[ModeTrigger, Mode] = {
    ModeTrigger.REQ_POSCTL: Mode.POSCTL,
    ModeTrigger.REQ_LOITER: Mode.AUTO_LOITER,
    ModeTrigger.REQ_OFFBOARD: Mode.OFFBOARD,
    ModeTrigger.REQ_TAKEOFF: Mode.AUTO_TAKEOFF,
    ModeTrigger.REQ_LAND: Mode.AUTO_LAND,
    ModeTrigger.REQ_RTL: Mode.AUTO_RTL,
}
_REQUEST_FOR: dict[Mode, ModeTrigger] = {m: t for t, m in _REQUESTS.items()}

# (mode, trigger) -> mode. Requests (guards already checked) are legal from every mode;
# internal triggers only from the one mode that produces them.
MODE_TRANSITIONS: dict[tuple[Mode, ModeTrigger], Mode] = {
    **{(src, trig): dst for src in Mode for trig, dst in _REQUESTS.items()},
    (Mode.AUTO_TAKEOFF, ModeTrigger.TAKEOFF_DONE): Mode.AUTO_LOITER,
    (Mode.OFFBOARD, ModeTrigger.OFFBOARD_LOST): Mode.AUTO_LOITER,
    (Mode.OFFBOARD, ModeTrigger.OFFBOARD_LOST_RTL): Mode.AUTO_RTL,
    (Mode.OFFBOARD, ModeTrigger.OFFBOARD_LOST_LAND): Mode.AUTO_LAND,
    # the failsafe modes an offboard loss can leave the vehicle in (RTL goes on to LAND)
    **{(m, ModeTrigger.OFFBOARD_REGAINED): Mode.OFFBOARD
       for m in (Mode.AUTO_LOITER, Mode.AUTO_RTL, Mode.AUTO_LAND)},
    (Mode.AUTO_RTL, ModeTrigger.RTL_ARRIVED): Mode.AUTO_LAND,
    (Mode.AUTO_LAND, ModeTrigger.LANDED_DISARMED): Mode.AUTO_LOITER,
}

# PX4 parameter values (src/modules/commander/failsafe/failsafe.h and the parameter
# reference): COM_OBL_RC_ACT and NAV_RCL_ACT.
COM_OBL_RC_ACT_VALUES = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return",
                         4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm"}
NAV_RCL_ACT_VALUES = {0: "Disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate",
                      6: "Disarm", 7: "Hold (no failsafe)"}
DISARM = "disarm"


def offboard_loss_action(com_obl_rc_act: int, nav_rcl_act: int) -> Mode | str:
    """The offboard-loss failsafe of a vehicle without manual control, as PX4's
    ``Failsafe::checkModeFallback`` (failsafe.cpp) selects it: COM_OBL_RC_ACT through
    ``fromOffboardLossActParam``; its manual-mode fallbacks (0 Position, 1 Altitude,
    2 Stabilized) need manual control, so with none they become NAV_RCL_ACT's action
    (``manualControlLossFallbackAction``). Returns the failsafe mode, or :data:`DISARM`.
    Values the plant cannot fly (Terminate; a NAV_RCL_ACT without an action) raise
    ValueError naming the parameter."""
    direct: dict[int, Mode | str] = {3: Mode.AUTO_RTL, 4: Mode.AUTO_LAND, 5: Mode.AUTO_LOITER,
                                     7: DISARM}
    rcl: dict[int, Mode | str] = {1: Mode.AUTO_LOITER, 2: Mode.AUTO_RTL, 3: Mode.AUTO_LAND,
                                  6: DISARM}
    if com_obl_rc_act not in COM_OBL_RC_ACT_VALUES:
        raise ValueError(f"COM_OBL_RC_ACT {com_obl_rc_act}: PX4 knows 0..7")
    if nav_rcl_act not in NAV_RCL_ACT_VALUES:
        raise ValueError(f"NAV_RCL_ACT {nav_rcl_act}: PX4 knows 0, 1, 2, 3, 5, 6, 7")
    if com_obl_rc_act in direct:
        return direct[com_obl_rc_act]
    if com_obl_rc_act == 6:
        raise ValueError("COM_OBL_RC_ACT 6 (Terminate): the plant has no flight termination")
    if nav_rcl_act not in rcl:
        raise ValueError(
            f"NAV_RCL_ACT {nav_rcl_act} ({NAV_RCL_ACT_VALUES[nav_rcl_act]}) with COM_OBL_RC_ACT "
            f"{com_obl_rc_act} ({COM_OBL_RC_ACT_VALUES[com_obl_rc_act]}): without RC PX4 "
            "would carry out NAV_RCL_ACT, which has no failsafe action the plant can fly")
    return rcl[nav_rcl_act]


_LOST_TRIGGER = {Mode.AUTO_LOITER: ModeTrigger.OFFBOARD_LOST,
                 Mode.AUTO_RTL: ModeTrigger.OFFBOARD_LOST_RTL,
                 Mode.AUTO_LAND: ModeTrigger.OFFBOARD_LOST_LAND}


@dataclass(frozen=True)
class CommanderConfig:
    """PX4 parameters (names in comments) and plant choices; times [s], speeds [m/s]."""

    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    # COM_OBL_RC_ACT: the plant's default is 5 (Hold), not PX4's 0 (Position, which without
    # RC becomes NAV_RCL_ACT = 2, Return): docs/plant.md, "Where PX4's guide and code differ"
    com_obl_rc_act: int = 5
    nav_rcl_act: int = 2  # NAV_RCL_ACT (PX4's default, Return)
    offboard_loss_latch: bool = False  # not PX4: no return to OFFBOARD when setpoints resume
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT
    disarm_land_s: float = 2.0  # COM_DISARM_LAND
    takeoff_alt_default_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_done_tol_m: float = 0.15
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    rtl_arrive_radius_m: float = 1.0
    home_alt_amsl_m: float = 488.0  # PX4 SITL default home altitude
    max_altitude_m: float = 500.0
    planar: bool = False
    initial_mode: Mode = Mode.AUTO_LOITER

    def __post_init__(self) -> None:
        offboard_loss_action(self.com_obl_rc_act, self.nav_rcl_act)  # raises if unflyable


@dataclass(frozen=True)
class Observation:
    """What the vehicle knows about itself (paper frame): pos [m], vel [m/s], and whether
    the land detector says it is on the ground."""

    pos: Vec3
    vel: Vec3
    on_ground: bool


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG/COMMAND_INT: id and params 1..7 (floats, may be NaN)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class ControlTarget:
    """What the position controller tracks (paper frame). NaN = axis not commanded:
    a finite pos[k] is a position loop on axis k, a finite vel[k] a velocity setpoint (or
    feed-forward with a position), a finite acc[k] an acceleration (feed-forward)."""

    pos: Vec3 = (_NAN, _NAN, _NAN)
    vel: Vec3 = (_NAN, _NAN, _NAN)
    acc: Vec3 = (_NAN, _NAN, _NAN)


@dataclass(frozen=True)
class Event:
    """Something the log should show: kind in {'mode', 'arm', 'disarm'}, with a reason."""

    t_s: float
    kind: str
    detail: str


@dataclass
class Commander:
    """PX4-like commander of one vehicle. See the module docstring for the rules."""

    config: CommanderConfig
    home: Vec3
    armed: bool = False
    mode: Mode = Mode.AUTO_LOITER
    target: ControlTarget = field(default_factory=ControlTarget)
    last_setpoint: Setpoint | None = None
    on_ground: bool = True
    _last_setpoint_s: float | None = None
    _landed_since_s: float | None = None
    _took_off: bool = False
    _takeoff_z: float = 0.0
    _offboard_failsafe: bool = False  # in the offboard-loss failsafe, OFFBOARD still intended
    _events: list[Event] = field(default_factory=list)

    @classmethod
    def create(cls, config: CommanderConfig, home: Vec3) -> Commander:
        """A disarmed vehicle on the ground at ``home`` (paper frame) in the boot mode."""
        c = cls(config=config, home=home, mode=config.initial_mode)
        c._enter(c.mode, Observation(home, (0.0, 0.0, 0.0), True))
        return c

    # ------------------------------------------------------------------ queries

    @property
    def landed_state(self) -> LandedState:
        if self.on_ground:
            return LandedState.ON_GROUND
        if self.mode is Mode.AUTO_TAKEOFF and self.armed:
            return LandedState.TAKEOFF
        if self.mode is Mode.AUTO_LAND and self.armed:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def last_setpoint_s(self) -> float | None:
        """When the latest valid setpoint arrived (vehicle clock, s), None before any."""
        return self._last_setpoint_s

    def offboard_available(self, t_s: float) -> bool:
        """The latest setpoint is younger than COM_OF_LOSS_T (PX4's offboardCheck.cpp:
        ``now < timestamp + COM_OF_LOSS_T``); the estimate it needs is always valid here."""
        last = self._last_setpoint_s
        return last is not None and t_s - last < self.config.offboard_loss_timeout_s

    def drain_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    # ------------------------------------------------------------------ inputs

    def command(self, cmd: Command, t_s: float, obs: Observation) -> Result:
        """Handle one commander command; the returned result goes into COMMAND_ACK."""
        self._observe(obs)
        p = cmd.params
        if cmd.command == MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1], t_s, obs)
        if cmd.command == MAV_CMD_DO_SET_MODE:
            # param1 (base mode) must have the custom-mode flag; its armed bit is ignored.
            if not math.isfinite(p[0]) or not int(p[0]) & 1:
                return Result.DENIED
            want = mode_from_main_sub(p[1], p[2])
            if isinstance(want, Result):
                return want
            return self._request_mode(want, t_s, obs)
        if cmd.command == MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], t_s, obs)
        if cmd.command == MAV_CMD_NAV_LAND:
            return self._request_mode(Mode.AUTO_LAND, t_s, obs)
        if cmd.command == MAV_CMD_NAV_RTL:
            return self._request_mode(Mode.AUTO_RTL, t_s, obs)
        return Result.UNSUPPORTED

    def set_mode(self, base_mode: int, custom_mode: int, t_s: float, obs: Observation) -> Result:
        """The SET_MODE message (no ACK on the wire in PX4; the result is for counters)."""
        main, sub = decode_custom_mode(custom_mode)
        return self.command(Command(MAV_CMD_DO_SET_MODE,
                                    (float(base_mode | BASE_MODE_CUSTOM), float(main), float(sub),
                                     _NAN, _NAN, _NAN, _NAN)), t_s, obs)

    def setpoint(self, sp: Setpoint, t_s: float) -> None:
        """A validated offboard setpoint: proof of life for the offboard timers."""
        self._last_setpoint_s = t_s
        self.last_setpoint = sp
        if self.mode is Mode.OFFBOARD:
            self.target = ControlTarget(sp.pos, sp.vel, sp.acc)

    def tick(self, t_s: float, obs: Observation) -> None:
        """Periodic checks: offboard loss, take-off/RTL progress, landing, auto-disarm."""
        cfg = self.config
        self._observe(obs)
        # PX4's failsafe framework selects no action while disarmed (failsafe/framework.cpp
        # getSelectedAction): a disarmed vehicle stays in OFFBOARD without setpoints, and
        # arming it is refused until they are recent again.
        self._offboard_check(t_s, obs)
        if self.mode is Mode.AUTO_TAKEOFF and self.armed:
            if cfg.planar or obs.pos[2] >= self._takeoff_z - cfg.takeoff_done_tol_m:
                self._fire_mode(ModeTrigger.TAKEOFF_DONE, t_s, obs, "take-off altitude reached")
        if self.mode is Mode.AUTO_RTL and self.armed:
            dx, dy = obs.pos[0] - self.home[0], obs.pos[1] - self.home[1]
            if math.hypot(dx, dy) <= cfg.rtl_arrive_radius_m:
                self._fire_mode(ModeTrigger.RTL_ARRIVED, t_s, obs, "above home")
        if not self.armed:
            self._landed_since_s = None
            return
        if not self.on_ground:
            self._took_off = True
            self._landed_since_s = None
            return
        if self._landed_since_s is None:
            self._landed_since_s = t_s
        delay = cfg.disarm_land_s if self._took_off else cfg.disarm_preflight_s
        if delay >= 0 and t_s - self._landed_since_s >= delay:  # < 0: disabled, as in PX4
            why = "landed" if self._took_off else "no take-off after arming"
            self._fire_arm(ArmTrigger.AUTO_DISARM, t_s, f"auto-disarm: {why}")
            if self.mode is Mode.AUTO_LAND:
                self._fire_mode(ModeTrigger.LANDED_DISARMED, t_s, obs, "landed and disarmed")

    # ------------------------------------------------------------------ internals

    def _offboard_check(self, t_s: float, obs: Observation) -> None:
        if self.mode is Mode.OFFBOARD and self.armed:
            if not self.offboard_available(t_s):
                self._offboard_lost(t_s, obs)
        elif self._offboard_failsafe and self.armed and self.offboard_available(t_s):
            # PX4's mode fallback clears when its condition clears (framework.cpp
            # removeAction, WhenConditionClears): back to the intended mode, OFFBOARD
            self._offboard_failsafe = False
            self._fire_mode(ModeTrigger.OFFBOARD_REGAINED, t_s, obs,
                            "offboard setpoints back: failsafe cleared")

    def _offboard_lost(self, t_s: float, obs: Observation) -> None:
        cfg = self.config
        why = f"offboard setpoints lost for >= {cfg.offboard_loss_timeout_s} s"
        action = offboard_loss_action(cfg.com_obl_rc_act, cfg.nav_rcl_act)
        if isinstance(action, Mode):
            self._fire_mode(_LOST_TRIGGER[action], t_s, obs, why)
            self._offboard_failsafe = not cfg.offboard_loss_latch
        else:  # Disarm: PX4 disarms at once, in the air too; the mode stays OFFBOARD
            self._fire_arm(ArmTrigger.FORCE_DISARM, t_s, f"failsafe disarm: {why}")
            self._observe(obs)

    def _observe(self, obs: Observation) -> None:
        if self.config.planar:
            self.on_ground = (not self.armed) or self.mode is Mode.AUTO_LAND
        else:
            self.on_ground = obs.on_ground

    def _arm_disarm(self, p1: float, p2: float, t_s: float, obs: Observation) -> Result:
        forced = p2 == FORCE_MAGIC
        if p1 == 1.0:
            if self.armed:
                return Result.ACCEPTED
            if not forced:
                if self.mode in (Mode.AUTO_LAND, Mode.AUTO_RTL):
                    return Result.TEMPORARILY_REJECTED
                if self.mode is Mode.OFFBOARD and not self.offboard_available(t_s):
                    return Result.TEMPORARILY_REJECTED
            self._fire_arm(ArmTrigger.FORCE_ARM if forced else ArmTrigger.ARM, t_s,
                           "forced" if forced else "command")
            self.home = obs.pos
            self._took_off = False
            self._landed_since_s = t_s if self.on_ground else None
            self._enter(self.mode, obs)  # re-capture hold positions at arming
            self._observe(obs)
            return Result.ACCEPTED
        if p1 == 0.0:
            if not self.armed:
                return Result.ACCEPTED
            if not forced and not self.on_ground:
                return Result.TEMPORARILY_REJECTED
            self._fire_arm(ArmTrigger.FORCE_DISARM if forced else ArmTrigger.DISARM, t_s,
                           "forced (kill)" if forced else "command")
            self._observe(obs)
            return Result.ACCEPTED
        return Result.DENIED  # includes NaN

    def _takeoff(self, alt_amsl_m: float, t_s: float, obs: Observation) -> Result:
        cfg = self.config
        rel = alt_amsl_m - cfg.home_alt_amsl_m if math.isfinite(alt_amsl_m) else _NAN
        if not math.isfinite(rel) or rel < 1.0:
            rel = cfg.takeoff_alt_default_m
        self._takeoff_z = min(self.home[2] + rel, cfg.max_altitude_m)
        return self._request_mode(Mode.AUTO_TAKEOFF, t_s, obs)

    def _request_mode(self, want: Mode, t_s: float, obs: Observation) -> Result:
        if want is Mode.OFFBOARD and not self.offboard_available(t_s):
            return Result.TEMPORARILY_REJECTED
        self._offboard_failsafe = False  # a new intended mode ends the fallback (user takeover)
        self._fire_mode(_REQUEST_FOR[want], t_s, obs, "requested")
        return Result.ACCEPTED

    def _fire_arm(self, trig: ArmTrigger, t_s: float, why: str) -> None:
        key = (self.armed, trig)
        if key not in ARM_TRANSITIONS:
            raise IllegalTransition("arming", "armed" if self.armed else "disarmed", trig.value)
        self.armed = ARM_TRANSITIONS[key]
        self._offboard_failsafe = False  # plant choice: after a disarm no OFFBOARD re-entry
        self._events.append(Event(t_s, "arm" if self.armed else "disarm", why))

    def _fire_mode(self, trig: ModeTrigger, t_s: float, obs: Observation, why: str) -> None:
        key = (self.mode, trig)
        if key not in MODE_TRANSITIONS:
            raise IllegalTransition("mode", self.mode.label, trig.value)
        old, self.mode = self.mode, MODE_TRANSITIONS[key]
        self._enter(self.mode, obs)
        if old is not self.mode:
            self._events.append(Event(t_s, "mode", f"{old.label} -> {self.mode.label}: {why}"))

    def _enter(self, mode: Mode, obs: Observation) -> None:
        """Set the control target a mode starts with."""
        x, y, z = obs.pos
        if mode in (Mode.POSCTL, Mode.AUTO_LOITER):
            self.target = ControlTarget(pos=(x, y, z))
        elif mode is Mode.AUTO_TAKEOFF:
            self.target = ControlTarget(pos=(x, y, self._takeoff_z))
        elif mode is Mode.AUTO_LAND:
            self.target = ControlTarget(pos=(x, y, _NAN),
                                        vel=(_NAN, _NAN, -self.config.land_speed_m_s))
        elif mode is Mode.AUTO_RTL:
            self.target = ControlTarget(pos=(self.home[0], self.home[1], max(z, self.home[2])))
        elif mode is Mode.OFFBOARD:
            sp = self.last_setpoint or Setpoint()
            self.target = ControlTarget(sp.pos, sp.vel, sp.acc)
