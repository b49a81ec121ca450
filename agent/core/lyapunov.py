"""Closed-loop error dynamics eq. (9) and the remaining cost used by the ``cost_to_go`` criterion.

Per agent and axis, e = (e1, e2) obeys de/dt = A e with A = [[-k1, 1], [-1, -k2]] (eq. (9)).
The remaining cost of the Lyapunov function eq. (8) from the current error is

    J(e) = int_0^inf 1/2 |e(t)|^2 dt = 1/2 e' P e,    A'P + PA = -I.

Why this criterion exists: the proof of Theorem 1 takes V_cur(tau) > V_new(tau) to imply
V_cur(t) > V_new(t) for all later t. V(t) = 1/2 |expm(A t) e0|^2 depends on the direction
of e0 unless A is normal up to scaling, i.e. unless k1 = k2; with the paper's own gains
(k1 = 0.5, k2 = 1 in Example 1) two error vectors can swap their order in time, so a swap that
lowers V now can raise V later (shown in tests/core/test_assignment.py). Comparing J instead
compares the whole future of the error dynamics, so an accepted swap never increases the
remaining integral of V (for the closed loop (9), estimator transients aside).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

__all__ = ["closed_loop_matrix", "cost_to_go", "error_trajectory", "lyapunov_p"]


def closed_loop_matrix(k1: float, k2: float) -> np.ndarray:
    """A of eq. (9) for one axis of one agent."""
    return np.array([[-k1, 1.0], [-1.0, -k2]])


@lru_cache(maxsize=64)
def _p(k1: float, k2: float) -> np.ndarray:
    a = closed_loop_matrix(k1, k2)
    p = solve_continuous_lyapunov(a.T, -np.eye(2))
    p = 0.5 * (p + p.T)
    p.setflags(write=False)
    return p


def lyapunov_p(k1: float, k2: float) -> np.ndarray:
    """P (2, 2) with A'P + PA = -I for A = [[-k1, 1], [-1, -k2]]."""
    return _p(float(k1), float(k2))


def cost_to_go(e1: np.ndarray, e2: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """J = 1/2 sum over axes of [e1 e2] P [e1 e2]' for errors e1, e2 (..., d) -> (...)."""
    p = lyapunov_p(k1, k2)
    return 0.5 * (p[0, 0] * np.sum(e1 * e1, axis=-1) + 2.0 * p[0, 1] * np.sum(e1 * e2, axis=-1)
                  + p[1, 1] * np.sum(e2 * e2, axis=-1))


def error_trajectory(e1: np.ndarray, e2: np.ndarray, k1: float, k2: float,
                     t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form solution of eq. (9): e1, e2 (d,) at times t_s (m,) -> two (m, d) arrays."""
    a = closed_loop_matrix(k1, k2)
    e0 = np.stack([e1, e2])  # (2, d)
    t = np.asarray(t_s, dtype=float)
    lam, vec = np.linalg.eig(a)
    if abs(lam[0] - lam[1]) < 1e-9:  # defective (k1 - k2)^2 = 4: no eigenbasis
        out = np.stack([expm(a * float(tt)) @ e0 for tt in t])
    else:  # A = V diag(lam) V^-1, so expm(A t) = V diag(exp(lam t)) V^-1
        coef = np.linalg.solve(vec, e0.astype(complex))  # (2, d)
        out = np.real(np.einsum("ij,mj,jd->mid", vec, np.exp(np.outer(t, lam)), coef))
    return out[:, 0], out[:, 1]
