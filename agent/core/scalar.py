"""Scalar fast path of eqs. (2) and (5)-(7) for ONE agent, in plain Python floats.

The field agent steps a single (3, d) estimator state with d = 2 or 3 every tick. The
vectorised numpy core (agent/core/estimator.py, agent/core/control.py) is exact for that too,
but its cost there is call overhead: a dozen ufunc calls on 2- or 3-vectors take ~80 us per
tick, the floats themselves ~10 us. This module does the same arithmetic on flat tuples:

    x = (p_hat0, v_hat0, u_hat0) flattened row-major, length 3 d   (the wire's ``est``)

and is tested against the numpy core to ~1e-12 (tests/core/test_scalar.py). The lockstep
simulator keeps using the numpy core; nothing here is shared state.

- :func:`propagate_add`: the neighbour-sample propagation of ``estimator.propagate``
  (p + v a + u a^2 / 2, v + u a, u), accumulated into the drive D_i of eq. (2);
- :class:`ZohStep`: one exact zero-order-hold step of eq. (2),
  x+ = Phi(deg) x + Gamma(deg) (g1 D_p + g2 D_v + g3 D_u), with Phi, Gamma from
  ``estimator._zoh_matrices`` (the same matrices the numpy core uses);
- :func:`backstepping`: e1, e2 of eq. (5) with zeta of eq. (6) and u of eq. (7);
- :func:`lyapunov_v`: V_i of eq. (8) (``control.lyapunov_v`` of one agent);
- :class:`PlanState`: the mission plan's leader [p0; v0; u0] at a time (``LeaderTrajectory.
  stacked``), for the propagation of samples older than the horizon (estimator.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from agent.core.estimator import EstimatorGains, _zoh_matrices
from agent.core.leader import LeaderTrajectory

__all__ = ["PlanState", "ZohStep", "backstepping", "lyapunov_v", "propagate_add"]

Flat = Sequence[float]


def propagate_add(acc: list[float], x: Flat, age_s: float, dim: int) -> None:
    """acc (3 d) += x (3 d) propagated by ``age_s`` with its own triple-integrator model."""
    ha2 = 0.5 * age_s * age_s
    for k in range(dim):
        p, v, u = x[k], x[dim + k], x[2 * dim + k]
        acc[k] += p + v * age_s + u * ha2
        acc[dim + k] += v + u * age_s
        acc[2 * dim + k] += u


class ZohStep:
    """Exact-ZOH stepper of eq. (2) for one agent: :meth:`step` x (3 d) -> x+ (3 d)."""

    def __init__(self, gamma: EstimatorGains, dt_s: float) -> None:
        self.gamma = (float(gamma[0]), float(gamma[1]), float(gamma[2]))
        self.dt_s = float(dt_s)
        self._coeffs: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {}

    def coeffs(self, deg: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(Phi row-major (9,), Gamma (3,)) as floats for a node of degree ``deg``."""
        c = self._coeffs.get(deg)
        if c is None:
            phi, gam = _zoh_matrices(self.gamma, int(deg), self.dt_s)
            c = (tuple(float(a) for a in phi.ravel()), tuple(float(a) for a in gam))
            self._coeffs[deg] = c
        return c

    def step(self, x: Flat, deg: int, drive: Flat, dim: int) -> list[float]:
        """One step of eq. (2) with ``drive`` (3 d) held; ``deg`` = sum_j a_ij + b_i."""
        (f00, f01, f02, f10, f11, f12, f20, f21, f22), (h0, h1, h2) = self.coeffs(deg)
        g1, g2, g3 = self.gamma
        out = [0.0] * (3 * dim)
        d2 = 2 * dim
        for k in range(dim):
            p, v, u = x[k], x[dim + k], x[d2 + k]
            c = g1 * drive[k] + g2 * drive[dim + k] + g3 * drive[d2 + k] if deg else 0.0
            out[k] = f00 * p + f01 * v + f02 * u + h0 * c
            out[dim + k] = f10 * p + f11 * v + f12 * u + h1 * c
            out[d2 + k] = f20 * p + f21 * v + f22 * u + h2 * c
        return out


def backstepping(p: Flat, v: Flat, x: Flat, goal: Flat, k1: float, k2: float,
                 dim: int) -> tuple[list[float], list[float], list[float]]:
    """(u, e1, e2) (d,) of eqs. (5)-(7) from the own state p, v (d,), the estimate x (3 d)
    and the goal p* (d,):  e1 = p - p_hat0 - p*,  zeta = -k1 e1 + v_hat0,  e2 = v - zeta,
    u = -k2 e2 - e1 + zeta_dot with zeta_dot = -k1 (v - v_hat0) + u_hat0."""
    u_out, e1_out, e2_out = [0.0] * dim, [0.0] * dim, [0.0] * dim
    for k in range(dim):
        vh = x[dim + k]
        e1 = p[k] - x[k] - goal[k]
        e2 = v[k] - (-k1 * e1 + vh)
        u_out[k] = -k2 * e2 - e1 + (-k1 * (v[k] - vh) + x[2 * dim + k])
        e1_out[k] = e1
        e2_out[k] = e2
    return u_out, e1_out, e2_out


def lyapunov_v(e1: Flat, e2: Flat) -> float:
    """V_i = 1/2 |e1|^2 + 1/2 |e2|^2 of eq. (8) for one agent's e1, e2 (d)."""
    return 0.5 * (sum(x * x for x in e1) + sum(x * x for x in e2))


class PlanState:
    """``LeaderTrajectory.stacked(t)`` flattened (3 d), in floats: p = offset + rate t +
    A sin(w t + phi), v = rate + A w cos(w t + phi), u = -A w^2 sin(w t + phi)."""

    def __init__(self, traj: LeaderTrajectory) -> None:
        self._axes = tuple(zip(*(tuple(float(a) for a in arr) for arr in (
            traj.offset, traj.rate, traj.amplitude, traj.omega, traj.phase)), strict=True))

    def __call__(self, t_s: float) -> list[float]:
        ps, vs, us = [], [], []
        for off, rate, amp, w, ph in self._axes:
            arg = w * t_s + ph
            s, c = math.sin(arg), math.cos(arg)
            ps.append(off + rate * t_s + amp * s)
            vs.append(rate + amp * w * c)
            us.append(-amp * w * w * s)
        return ps + vs + us
