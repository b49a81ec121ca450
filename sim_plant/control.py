"""The plant's own position controller (pure, vectorised over vehicles).

Hold, take-off, land, RTL and offboard position/velocity setpoints all need the same thing
an acceleration setpoint gives directly: the virtual translational input u = (u_x, u_y, u_z)
of Example 2 (the input of eq. (1) for the double integrator). A cascaded P-P loop like
PX4's ``mc_pos_control`` produces it:

    v_cmd = sat(k_p (p_sp - p)) + v_ff        (per axis, only where p_sp is commanded)
    u     = k_v (v_cmd - v) + a_ff            (where a position or velocity is commanded)

then |u| is clamped to the vehicle's ``max_accel_m_s2``. Without saturation the closed loop
per axis is s^2 + k_v s + k_v k_p: the defaults k_p = 1 /s, k_v = 3 /s give natural
frequency 1.73 rad/s, damping 0.87 (PX4's MPC_XY_P 0.95 and MPC_Z_VEL_P_ACC 4 are similar).
Speed limits (MPC_XY_VEL_MAX-like) saturate v_cmd: 5 m/s horizontal, 3 m/s up, 1.5 m/s down.

NaN in a setpoint array means "axis not commanded" (see :mod:`sim_plant.setpoints`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PositionGains", "position_control"]


@dataclass(frozen=True)
class PositionGains:
    kp_pos_1_s: float = 1.0
    kv_1_s: float = 3.0
    max_speed_xy_m_s: float = 5.0
    max_speed_up_m_s: float = 3.0
    max_speed_down_m_s: float = 1.5


def position_control(pos: np.ndarray, vel: np.ndarray, pos_sp: np.ndarray,
                     vel_sp: np.ndarray, acc_sp: np.ndarray, gains: PositionGains,
                     max_accel_m_s2: float) -> np.ndarray:
    """Virtual input u (n, 3) [m/s^2] from pos (n, 3) [m], vel (n, 3) [m/s] and setpoints
    pos_sp (n, 3) [m], vel_sp (n, 3) [m/s], acc_sp (n, 3) [m/s^2] (NaN = not commanded)."""
    has_pos = np.isfinite(pos_sp)
    has_vel = np.isfinite(vel_sp)
    v_cmd = gains.kp_pos_1_s * np.where(has_pos, pos_sp - pos, 0.0)
    v_cmd[:, 2] = np.clip(v_cmd[:, 2], -gains.max_speed_down_m_s, gains.max_speed_up_m_s)
    vxy = np.hypot(v_cmd[:, 0], v_cmd[:, 1])
    scale = np.minimum(1.0, gains.max_speed_xy_m_s / np.maximum(vxy, 1e-12))
    v_cmd[:, :2] *= scale[:, None]
    v_cmd += np.where(has_vel, vel_sp, 0.0)
    u = np.where(has_pos | has_vel, gains.kv_1_s * (v_cmd - vel), 0.0)
    u += np.where(np.isfinite(acc_sp), acc_sp, 0.0)
    norm = np.linalg.norm(u, axis=1)
    over = norm > max_accel_m_s2
    if np.any(over):
        u[over] *= (max_accel_m_s2 / norm[over])[:, None]
    return u
