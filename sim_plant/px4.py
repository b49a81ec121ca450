"""PX4's flight-mode vocabulary and its MAVLink encodings (pure; no I/O).

PX4 reports its navigation state in HEARTBEAT.custom_mode as
``main_mode << 16 | sub_mode << 24``; DO_SET_MODE carries the same main/sub pair in
param2/param3 and SET_MODE carries the packed word. The main and sub mode numbers and that
packing are PX4's own (``src/modules/commander/px4_custom_mode.h``), not MAVLink's: they are
defined here, once for the plant (tests/plant/test_plant_commander.py checks them against
pymavlink's ``mavutil.PX4_CUSTOM_*``). Everything MAVLink defines (base-mode flags, MAV_RESULT,
MAV_LANDED_STATE) comes from pymavlink's generated ``common`` dialect.
"""

from __future__ import annotations

import enum
import math

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "BASE_MODE_ARMED",
    "BASE_MODE_CUSTOM",
    "LandedState",
    "MainMode",
    "Mode",
    "Result",
    "decode_custom_mode",
    "encode_custom_mode",
    "mode_from_main_sub",
]

BASE_MODE_CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
BASE_MODE_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
# PX4 also sets these in HEARTBEAT.base_mode for the position-controlled modes.
BASE_MODE_STABILIZE = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
BASE_MODE_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
BASE_MODE_AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED


class MainMode(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSub(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO (px4_custom_mode.h)."""
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class Mode(enum.Enum):
    """The navigation states this plant implements; value = (main, sub)."""

    POSCTL = (MainMode.POSCTL, 0)
    AUTO_TAKEOFF = (MainMode.AUTO, AutoSub.TAKEOFF)
    AUTO_LOITER = (MainMode.AUTO, AutoSub.LOITER)
    AUTO_RTL = (MainMode.AUTO, AutoSub.RTL)
    AUTO_LAND = (MainMode.AUTO, AutoSub.LAND)
    OFFBOARD = (MainMode.OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return encode_custom_mode(int(main), int(sub))

    @property
    def label(self) -> str:
        return {"POSCTL": "POSCTL", "AUTO_TAKEOFF": "AUTO.TAKEOFF",
                "AUTO_LOITER": "AUTO.LOITER", "AUTO_RTL": "AUTO.RTL",
                "AUTO_LAND": "AUTO.LAND", "OFFBOARD": "OFFBOARD"}[self.name]


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


class Result(enum.IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""

    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED


# Modes PX4 knows but that need an RC (or a mission) this plant does not have: PX4 refuses
# the switch (TEMPORARILY_REJECTED), it does not call them unsupported.
_KNOWN_NOT_AVAILABLE = {
    (MainMode.MANUAL, 0), (MainMode.ALTCTL, 0), (MainMode.ACRO, 0),
    (MainMode.STABILIZED, 0), (MainMode.AUTO, AutoSub.MISSION), (MainMode.AUTO, AutoSub.READY),
}


def encode_custom_mode(main: int, sub: int) -> int:
    """PX4 custom_mode word: ``main << 16 | sub << 24``."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """Inverse of :func:`encode_custom_mode`: (main, sub)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_from_main_sub(main: float, sub: float) -> Mode | Result:
    """The :class:`Mode` a DO_SET_MODE (param2 main, param3 sub) asks for, or the ACK result
    to refuse it with. NaN or non-integral params are DENIED (never ``int(nan)``)."""
    if not (math.isfinite(main) and math.isfinite(sub)):
        if math.isfinite(main) and not math.isfinite(sub):
            sub = 0.0  # an unused sub mode may arrive as NaN
        else:
            return Result.DENIED
    if main != int(main) or sub != int(sub) or not (0 <= main <= 255 and 0 <= sub <= 255):
        return Result.DENIED
    key = (int(main), int(sub))
    if key[0] != MainMode.AUTO:
        key = (key[0], 0)  # PX4 ignores the sub mode outside AUTO
    for mode in Mode:
        if (int(mode.value[0]), int(mode.value[1])) == key:
            return mode
    if key in {(int(m), int(s)) for m, s in _KNOWN_NOT_AVAILABLE}:
        return Result.TEMPORARILY_REJECTED
    return Result.UNSUPPORTED
