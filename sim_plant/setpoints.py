"""SET_POSITION_TARGET_LOCAL_NED -> a validated, clamped setpoint in the paper frame (pure).

A :class:`Setpoint` holds three 3-vectors in the paper frame (x north, y west, z up):
position [m], velocity [m/s], acceleration [m/s^2]. An axis that the sender's type_mask
ignores is NaN *inside* the plant ("not commanded"); NaN never comes from the wire because
:func:`setpoint_from_local_ned` rejects non-finite values in the fields that are used.

type_mask (POSITION_TARGET_TYPEMASK): bits 0-2 ignore x/y/z position, 3-5 velocity, 6-8
acceleration, 9 FORCE_SET, 10 ignore yaw, 11 ignore yaw rate. As PX4 does, a group is used
only when all three of its bits are clear; a half-used group is rejected, and FORCE_SET with
acceleration is rejected. Acceleration-only = 0x0C3F (3135) or 0x0E3F/0x083F with yaw bits.
Yaw and yaw rate are accepted but not tracked (the model of Example 2 holds yaw_d = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gscommon.frames import ned_to_world
from sim_plant.errors import SetpointRejected

__all__ = ["ACCEL_ONLY_MASK", "Limits", "Setpoint", "setpoint_from_local_ned"]

_POS_BITS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_BITS = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_BITS = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
             | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_FORCE_BIT = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
ACCEL_ONLY_MASK = (_POS_BITS | _VEL_BITS | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # 0x0C3F
MAV_FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class Limits:
    """What a vehicle accepts; larger setpoints are clamped (and counted), never obeyed.

    max_accel_m_s2: norm of the acceleration setpoint (the scenario's ``max_accel_m_s2``).
    max_speed_m_s: norm of a velocity setpoint. max_distance_m: horizontal distance of a
    position setpoint from the origin (a geofence). max_altitude_m: position setpoint z;
    position setpoints below the ground (z < 0 in 3-D) are raised to 0.
    """

    max_accel_m_s2: float = 50.0
    max_speed_m_s: float = 20.0
    max_distance_m: float = 5000.0
    max_altitude_m: float = 500.0


@dataclass(frozen=True)
class Setpoint:
    """Paper-frame setpoint; NaN entries are axes the sender does not command."""

    pos: tuple[float, float, float] = _NAN3
    vel: tuple[float, float, float] = _NAN3
    acc: tuple[float, float, float] = _NAN3

    @property
    def kind(self) -> str:
        """'position', 'velocity', 'acceleration' or a '+'-joined combination."""
        parts = [name for name, vec in (("position", self.pos), ("velocity", self.vel),
                                        ("acceleration", self.acc))
                 if not math.isnan(vec[0])]
        return "+".join(parts)


def _group(mask: int, bits: int, name: str) -> bool:
    used = mask & bits
    if used == bits:
        return False
    if used != 0:
        raise SetpointRejected(f"type_mask 0x{mask:04X} ignores only part of the {name} axes")
    return True


def _finite(vals: tuple[float, float, float], name: str) -> np.ndarray:
    arr = np.array(vals, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise SetpointRejected(f"non-finite {name} in a used field")
    return arr


def _clamp_norm(vec: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    norm = float(np.linalg.norm(vec))
    if norm > limit:
        return vec * (limit / norm), True
    return vec, False


def _tuple3(arr: np.ndarray) -> tuple[float, float, float]:
    return float(arr[0]), float(arr[1]), float(arr[2])


def setpoint_from_local_ned(type_mask: int, coordinate_frame: int,
                            pos_ned_m: tuple[float, float, float],
                            vel_ned_m_s: tuple[float, float, float],
                            acc_ned_m_s2: tuple[float, float, float],
                            limits: Limits, planar: bool = False) -> tuple[Setpoint, bool]:
    """Validate and clamp one SET_POSITION_TARGET_LOCAL_NED; return (setpoint, clamped).

    ``planar``: a 2-D vehicle ignores the vertical axis (its altitude is fixed).
    Raises :class:`SetpointRejected` for an unsupported frame or mask, or NaN/inf in a field
    the mask says is used.
    """
    if coordinate_frame != MAV_FRAME_LOCAL_NED:
        raise SetpointRejected(f"coordinate_frame {coordinate_frame} unsupported "
                               f"(only MAV_FRAME_LOCAL_NED = 1)")
    use_pos = _group(type_mask, _POS_BITS, "position")
    use_vel = _group(type_mask, _VEL_BITS, "velocity")
    use_acc = _group(type_mask, _ACC_BITS, "acceleration")
    if use_acc and type_mask & _FORCE_BIT:
        raise SetpointRejected("FORCE_SET with an acceleration setpoint is not supported")
    if not (use_pos or use_vel or use_acc):
        raise SetpointRejected(f"type_mask 0x{type_mask:04X} commands nothing")
    clamped = False
    pos, vel, acc = _NAN3, _NAN3, _NAN3
    if use_pos:
        p = ned_to_world(_finite(pos_ned_m, "position"))
        if planar:
            p[2] = math.nan
        else:
            z = float(np.clip(p[2], 0.0, limits.max_altitude_m))
            clamped |= z != p[2]
            p[2] = z
        horiz, c = _clamp_norm(p[:2], limits.max_distance_m)
        clamped |= c
        p[:2] = horiz
        pos = _tuple3(p)
    if use_vel:
        v = ned_to_world(_finite(vel_ned_m_s, "velocity"))
        if planar:
            v[2] = 0.0
        v, c = _clamp_norm(v, limits.max_speed_m_s)
        clamped |= c
        vel = _tuple3(v)
    if use_acc:
        a = ned_to_world(_finite(acc_ned_m_s2, "acceleration"))
        if planar:
            a[2] = 0.0
        a, c = _clamp_norm(a, limits.max_accel_m_s2)
        clamped |= c
        acc = _tuple3(a)
    return Setpoint(pos=pos, vel=vel, acc=acc), clamped
