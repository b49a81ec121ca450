"""Backstepping formation controller, eqs. (5)-(7), and the Lyapunov function eq. (8).

    e1 = p - p_hat0 - p*            (5)
    zeta = -k1 e1 + v_hat0          (6)
    e2 = v - zeta                   (5)
    u = -k2 e2 - e1 + d(zeta)/dt    (7)

with d(zeta)/dt = -k1 (v - v_hat0) + u_hat0: the goal p* is constant between swaps and
d(v_hat0)/dt = u_hat0 by eq. (2). The closed loop is eq. (9): de1 = -k1 e1 + e2, de2 = -k2 e2 - e1.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["ControlOutput", "backstepping", "error_surfaces", "lyapunov_v", "lyapunov_v_i"]


class ControlOutput(NamedTuple):
    u: np.ndarray  # (n, d) [m/s^2]
    e1: np.ndarray  # (n, d) [m]
    e2: np.ndarray  # (n, d) [m/s]


def error_surfaces(p: np.ndarray, v: np.ndarray, est: np.ndarray, goal: np.ndarray,
                   k1: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """e1, e2 of eq. (5) with zeta of eq. (6).

    p, v, goal (n, d); est (n, 3, d); k1 scalar or (n,)."""
    k1a = np.asarray(k1, dtype=float)
    k1a = k1a[..., None] if k1a.ndim else k1a
    e1 = p - est[:, 0] - goal
    zeta = -k1a * e1 + est[:, 1]
    return e1, v - zeta


def backstepping(p: np.ndarray, v: np.ndarray, est: np.ndarray, goal: np.ndarray,
                 k1: float | np.ndarray, k2: float | np.ndarray) -> ControlOutput:
    """Control input of eq. (7) for n agents. Shapes as in :func:`error_surfaces`."""
    k1a = np.asarray(k1, dtype=float)
    k1a = k1a[..., None] if k1a.ndim else k1a
    k2a = np.asarray(k2, dtype=float)
    k2a = k2a[..., None] if k2a.ndim else k2a
    e1, e2 = error_surfaces(p, v, est, goal, k1)
    zeta_dot = -k1a * (v - est[:, 1]) + est[:, 2]
    return ControlOutput(-k2a * e2 - e1 + zeta_dot, e1, e2)


def lyapunov_v(e1: np.ndarray | float, e2: np.ndarray | float) -> float:
    """V = 1/2 e1'e1 + 1/2 e2'e2, eq. (8), over all agents: e1, e2 of any shape (n, d), or
    the norms |e1_i|, |e2_i| of one agent (then V_i)."""
    return 0.5 * float(np.sum(e1 * e1) + np.sum(e2 * e2))


def lyapunov_v_i(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """V_i = 1/2 |e1_i|^2 + 1/2 |e2_i|^2 of eq. (8) per row: e1, e2 (..., d) -> (...)."""
    return 0.5 * (np.sum(e1 * e1, axis=-1) + np.sum(e2 * e2, axis=-1))
