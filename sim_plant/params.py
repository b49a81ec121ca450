"""The vehicle's parameters: PX4 names mapped onto :class:`CommanderConfig` (pure).

Theory of operation
-------------------
The MAVLink parameter microservice (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET ->
PARAM_VALUE) reads and writes these, one table per vehicle (its commander's config). Only
parameters the plant honours are listed, each bound to the :class:`CommanderConfig` field
the commander reads, so a set changes behaviour at the next commander tick or command. The
table is in name order with a fixed index, as PX4 lists its parameters.

Wire encoding (PX4's ``mavlink_parameters.cpp``, what MAVSDK and QGroundControl expect):
PARAM_VALUE.param_value is a float32; an INT32 parameter travels *bytewise*, its four bytes
in the float field (``MAV_PARAM_TYPE_INT32``), a REAL32 one as its value
(``MAV_PARAM_TYPE_REAL32``). A PARAM_SET must carry the parameter's type; its value must be
finite and in range, and the resulting config must be one the plant can fly
(:meth:`CommanderConfig.__post_init__`: the same refusals, with the same reasons, as the
``--com-obl-rc-act`` / ``--nav-rcl-act`` options). Otherwise :class:`ParamRejected`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sim_plant.commander import CommanderConfig
from sim_plant.errors import ParamRejected

__all__ = ["PARAMS", "TYPE_INT32", "TYPE_REAL32", "ParamSpec", "decode_value", "encode_value",
           "find", "get_value", "set_value"]

TYPE_INT32 = mavlink.MAV_PARAM_TYPE_INT32  # 6
TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32  # 9
_TYPE_NAMES = {TYPE_INT32: "INT32", TYPE_REAL32: "REAL32"}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name, MAV_PARAM_TYPE, the CommanderConfig field, range (PX4's
    parameter reference, narrowed where the plant can do less)."""

    name: str
    param_type: int
    field: str
    min_value: float
    max_value: float


PARAMS: tuple[ParamSpec, ...] = tuple(sorted((
    # offboard loss timeout [s] (PX4: 0..60)
    ParamSpec("COM_OF_LOSS_T", TYPE_REAL32, "offboard_loss_timeout_s", 0.0, 60.0),
    # offboard loss action, 0..7; 6 and some NAV_RCL_ACT pairs refused by the config
    ParamSpec("COM_OBL_RC_ACT", TYPE_INT32, "com_obl_rc_act", 0, 7),
    # RC loss action, used by COM_OBL_RC_ACT 0..2 (the plant has no RC)
    ParamSpec("NAV_RCL_ACT", TYPE_INT32, "nav_rcl_act", 0, 7),
    # auto-disarm delays [s] (PX4: -1..20, negative = disabled)
    ParamSpec("COM_DISARM_PRFLT", TYPE_REAL32, "disarm_preflight_s", -1.0, 20.0),
    ParamSpec("COM_DISARM_LAND", TYPE_REAL32, "disarm_land_s", -1.0, 20.0),
    # NAV_TAKEOFF altitude above home [m] when param7 is NaN or < 1 m above home (PX4: min
    # 0; the plant's altitude ceiling as max)
    ParamSpec("MIS_TAKEOFF_ALT", TYPE_REAL32, "takeoff_alt_default_m", 0.0, 500.0),
    # AUTO.LAND descent speed [m/s] (PX4: min 0.6, bounded by MPC_Z_VEL_MAX_DN, 1.5 m/s
    # here: the position controller's descent limit, sim_plant/control.py)
    ParamSpec("MPC_LAND_SPEED", TYPE_REAL32, "land_speed_m_s", 0.6, 1.5),
), key=lambda p: p.name))

_BY_NAME = {p.name: p for p in PARAMS}


def find(name: str) -> tuple[int, ParamSpec] | None:
    """(index, spec) of parameter ``name``, or None."""
    spec = _BY_NAME.get(name)
    return None if spec is None else (PARAMS.index(spec), spec)


def get_value(config: CommanderConfig, spec: ParamSpec) -> float | int:
    """The value the plant uses now."""
    value: float | int = getattr(config, spec.field)
    return value


def encode_value(spec: ParamSpec, value: float | int) -> float:
    """PARAM_VALUE.param_value: an INT32's bytes reinterpreted as a float32 (bytewise, as
    PX4 sends it), a REAL32 as itself."""
    if spec.param_type == TYPE_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_value(spec: ParamSpec, param_value: float, param_type: int) -> float | int:
    """The value a PARAM_SET carries for ``spec``; ParamRejected if its type is not the
    parameter's, or the value is not finite or out of range."""
    if param_type != spec.param_type:
        raise ParamRejected(spec.name, f"type {_TYPE_NAMES.get(param_type, param_type)} sent, "
                                       f"the parameter is {_TYPE_NAMES[spec.param_type]}")
    value: float | int
    if spec.param_type == TYPE_INT32:
        try:
            value = int(struct.unpack("<i", struct.pack("<f", param_value))[0])
        except (OverflowError, struct.error):
            raise ParamRejected(spec.name, f"{param_value!r} is not a bytewise INT32") from None
    else:
        if not math.isfinite(param_value):
            raise ParamRejected(spec.name, f"{param_value} is not a finite number")
        value = param_value
    if not spec.min_value <= value <= spec.max_value:
        raise ParamRejected(spec.name, f"{value} is outside {spec.min_value:g}.."
                                       f"{spec.max_value:g}")
    return value


def set_value(config: CommanderConfig, spec: ParamSpec, param_value: float,
              param_type: int) -> CommanderConfig:
    """``config`` with the parameter set from a PARAM_SET's value and type; ParamRejected
    (naming the parameter and why) if the value or the resulting config is refused."""
    value = decode_value(spec, param_value, param_type)
    try:
        changes: dict[str, Any] = {spec.field: value}
        return replace(config, **changes)
    except ValueError as exc:
        raise ParamRejected(spec.name, str(exc)) from None
