"""The one place where the paper's frame meets MAVLink's NED frame.

Paper / scenario frame ("world"): x north, y west, z up (NWU, right-handed), gravity -g
along z. The paper's quadrotor model (eq. 18) is written in this frame with body axes
forward-left-up, so its yaw_d = 0 points the nose north, which is also PX4's yaw 0.

MAVLink LOCAL_NED: x north, y east, z down. Body frame FRD.

    ned = (x, -y, -z)               (self-inverse)
    roll_frd = roll_flu, pitch_frd = -pitch_flu, yaw_ned = -yaw_nwu
"""

from __future__ import annotations

import numpy as np

_FLIP = np.array([1.0, -1.0, -1.0])


def world_to_ned(vec_world: np.ndarray) -> np.ndarray:
    """(..., 3) vector in the paper frame (NWU) -> LOCAL_NED. Positions, velocities, accels."""
    return np.asarray(vec_world, dtype=float) * _FLIP


def ned_to_world(vec_ned: np.ndarray) -> np.ndarray:
    """(..., 3) LOCAL_NED vector -> paper frame (NWU)."""
    return np.asarray(vec_ned, dtype=float) * _FLIP


def attitude_world_to_frd(euler_flu_rad: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw of the FLU body in NWU -> MAVLink ATTITUDE (FRD in NED)."""
    return np.asarray(euler_flu_rad, dtype=float) * _FLIP


def attitude_frd_to_world(euler_frd_rad: np.ndarray) -> np.ndarray:
    """(..., 3) MAVLink ATTITUDE roll, pitch, yaw -> FLU body in NWU."""
    return np.asarray(euler_frd_rad, dtype=float) * _FLIP
