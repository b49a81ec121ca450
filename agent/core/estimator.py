"""Distributed leader estimator, eq. (2), with an exact zero-order-hold discretisation.

State of agent i: x_i = [p_hat_i0; v_hat_i0; u_hat_i0], an array (3, d). Eq. (2) reads, per axis,

    d/dt x_i = M(deg_i) x_i + e3 * (g1 s_p + g2 s_v + g3 s_u)

    M(deg) = [[0, 1, 0], [0, 0, 1], [-g1 deg, -g2 deg, -g3 deg]],
    deg_i = sum_j a_ij + b_i,   s_* = sum_j a_ij x_j,* + b_i x_0,*

where x_0 = [p0; v0; u0] is the leader. The "drive" D_i = sum_j a_ij x_j + b_i x_0 is what an
agent receives from its control neighbours (and the leader when its slot is leader-linked).

Why an exact discretisation: with the paper's gains (g = 100, 100, 20) the local block is
stiff — its fastest eigenvalue is about -20 deg s^-1, so forward Euler at 100 Hz diverges
once deg > 10 (h lambda < -2; at 50 Hz once deg > 5), which a hub of a large formation
reaches. Holding D constant over
the step and integrating the linear local block exactly, x+ = Phi x + Gamma * c with
Phi = expm(M h) and Gamma = (int_0^h expm(M s) ds) e3, is unconditionally stable for the local
part; the coupled network (neighbour values one tick old) is checked for stability by
``tests/core/test_estimator.py``, which builds the lifted linear map with the delay and
checks its spectral radius for the example graphs at 100 Hz with 0-2 ticks of delay.

Stability needs more than positive gains (the paper's remark after eq. (4)): along each
eigenvalue mu of H = L + B the error obeys s^3 + g3 mu s^2 + g2 mu s + g1 mu, Hurwitz iff
mu > g1 / (g2 g3) = 0.05 for the paper's gains; gscommon.scenario rejects graphs that fail.

Neighbour samples that are ``age_s`` old are first propagated with their own model
(p + v age + u age^2/2, v + u age), see :func:`propagate`, which removes the O(delay) bias —
but with their own model only up to a horizon (:func:`propagation_horizon_s`, 15 ms at
100 Hz, the age a sample has on a good link); the rest of an older sample's age is
propagated with the mission plan's leader motion (``plan_delta``: the planned leader's
change over that time), which is exogenous to the consensus loop.

Why (issue 12, Example 2 diverging in the field). Propagation with the neighbour's own
v_hat, u_hat is a predictor inside the loop: its gain |1 + s a + (s a)^2 / 2| grows with the
age a, and it eats eq. (2)'s delay margin. The lifted map of one tick
(tests/core/test_estimator.py) at Example 2's gains and graph has spectral radius > 1 from
4-5 ticks (40-50 ms) of neighbour delay — the field's estimate latency under load at N = 14
(p50 54 ms) — through the slow mode of the smallest eigenvalue of L + B (0.171, three times
the Routh-Hurwitz bound g1 / (g2 g3) = 0.05; it oscillates at ~2 rad/s). Capping the own-model
propagation at 15 ms keeps it < 1 up to 19 ticks (190 ms), but alone it leaves a bias: the
unpropagated age times the leader's velocity on every edge, amplified by 1 / lambda_min
(measured in the lockstep sim with 40 +- 30 ms: 2.4 m of estimation error, against 0.26 m
with full propagation). The rest of the age propagated with the plan removes the bias
(0.10 m; 0.06 m without delay) and, being the same for every agent and independent of
their states, leaves the loop what the cap made of it. Both are no-ops on a good link
(age <= horizon), so the lockstep simulator (age dt / 2) never reaches them. The scheme is
the usual one for consensus with delayed neighbour states: keep the agent's own state
undelayed and the delayed neighbours' unamplified, which keeps the delay-free loop's
stability for large delays (Münz, Papachristodoulou & Allgöwer, "Delay robustness in
consensus problems", Automatica 46 (2010)), plus a feedforward of the known reference
(the exosystem every agent knows in cooperative output regulation, Su & Huang, IEEE TAC
57 (2012)). Without a plan (``plan_delta`` None) only the cap applies.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

__all__ = ["PROPAGATION_HORIZON_S", "EstimatorGains", "LeaderEstimator", "drive_from_samples",
           "estimator_rhs", "propagate", "propagation_horizon_s"]

EstimatorGains = tuple[float, float, float]

# the longest a neighbour's sample is propagated with its own model (module doc): at 100 Hz
# half a step plus one period of transport, what a sample's age is on a good link
PROPAGATION_HORIZON_S = 0.015


def propagation_horizon_s(dt_s: float) -> float:
    """The propagation horizon [s] for a control period ``dt_s``: 15 ms, or 1.5 periods at
    rates below 100 Hz (the mid-step propagation, dt / 2, is never cut)."""
    return max(PROPAGATION_HORIZON_S, 1.5 * dt_s)


def estimator_rhs(x: np.ndarray, deg: np.ndarray, drive: np.ndarray,
                  gamma: EstimatorGains) -> np.ndarray:
    """Continuous-time eq. (2): x (n, 3, d), deg (n,), drive (n, 3, d) -> dx/dt (n, 3, d)."""
    g = np.asarray(gamma, dtype=float)[None, :, None]
    err = deg[:, None, None] * x - drive  # sum_j a_ij (x_i - x_j) + b_i (x_i - x_0)
    out = np.empty_like(x)
    out[:, 0] = x[:, 1]
    out[:, 1] = x[:, 2]
    out[:, 2] = -(g * err).sum(axis=1)
    return out


@lru_cache(maxsize=256)
def _zoh_matrices(gamma: EstimatorGains, deg: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    g1, g2, g3 = gamma
    aug = np.zeros((4, 4))
    aug[0, 1] = aug[1, 2] = 1.0
    aug[2, :3] = [-g1 * deg, -g2 * deg, -g3 * deg]
    aug[2, 3] = 1.0
    e = expm(aug * h)
    phi = e[:3, :3].copy()
    gam = e[:3, 3].copy()
    phi.setflags(write=False)
    gam.setflags(write=False)
    return phi, gam


def propagate(x: np.ndarray, age_s: np.ndarray | float) -> np.ndarray:
    """Propagate estimate(s) (..., 3, d) by ``age_s`` with their own triple-integrator model."""
    a = np.asarray(age_s, dtype=float)[..., None]
    p, v, u = x[..., 0, :], x[..., 1, :], x[..., 2, :]
    return np.stack([p + v * a + 0.5 * u * a * a, v + u * a, u], axis=-2)


class LeaderEstimator:
    """Exact-ZOH stepper of eq. (2) for n agents (one in the field, all in the simulator)."""

    def __init__(self, gamma: EstimatorGains, dt_s: float) -> None:
        if dt_s <= 0:
            raise ValueError(f"dt_s must be positive, found {dt_s}")
        if any(g <= 0 for g in gamma):
            raise ValueError(f"estimator gains must be positive, found {gamma}")
        self.gamma: EstimatorGains = (float(gamma[0]), float(gamma[1]), float(gamma[2]))
        self.dt_s = float(dt_s)
        self._gvec = np.asarray(self.gamma)
        self._deg_key: np.ndarray | None = None
        self._phi = np.zeros((0, 3, 3))
        self._gam = np.zeros((0, 3))

    def matrices(self, deg: int) -> tuple[np.ndarray, np.ndarray]:
        """(Phi (3, 3), Gamma (3,)) for a node of degree ``deg`` (neighbours + leader link)."""
        return _zoh_matrices(self.gamma, int(deg), self.dt_s)

    def step(self, x: np.ndarray, deg: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """One step of eq. (2) with ``drive`` held: x (n, 3, d), deg (n,) int, drive (n, 3, d).

        Returns the new state (n, 3, d); ``x`` is not modified.
        """
        n = x.shape[0]
        if drive.shape != x.shape or deg.shape != (n,):
            raise ValueError(f"expected x and drive of one shape and deg (n,), found "
                             f"x {x.shape}, drive {drive.shape}, deg {deg.shape}")
        c = np.einsum("k,nkd->nd", self._gvec, drive)  # g1 s_p + g2 s_v + g3 s_u, (n, d)
        phi, gam = self._stacked(deg)
        return np.einsum("nij,njd->nid", phi, x) + gam[:, :, None] * c[:, None, :]

    def step_one(self, x: np.ndarray, deg: int, drive: np.ndarray) -> np.ndarray:
        """:meth:`step` for a single agent: x, drive (3, d) -> (3, d) (the field's shape)."""
        phi, gam = _zoh_matrices(self.gamma, deg, self.dt_s)
        return phi @ x + np.outer(gam, self._gvec @ drive)

    def _stacked(self, deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-agent (Phi (n, 3, 3), Gamma (n, 3)), rebuilt only when the degrees change."""
        if self._deg_key is None or not np.array_equal(self._deg_key, deg):
            mats = {int(k): self.matrices(int(k)) for k in np.unique(deg)}
            self._phi = np.stack([mats[int(k)][0] for k in deg])
            self._gam = np.stack([mats[int(k)][1] for k in deg])
            self._deg_key = deg.copy()
        return self._phi, self._gam


def drive_from_samples(dt_s: float, neighbours: Sequence[tuple[np.ndarray, float]],
                       leader: tuple[np.ndarray, float] | None,
                       dim: int, horizon_s: float | None = None,
                       plan_delta: Callable[[float], np.ndarray] | None = None,
                       ) -> tuple[int, np.ndarray]:
    """(deg, drive (3, d)) of one agent for one step of ``dt_s``, with the numpy core (the
    field computes the same with :func:`agent.core.scalar.propagate_add`; tests compare them).

    ``neighbours``: (estimate (3, d), age_s) of each control neighbour whose sample is fresh;
    ``leader``: (x0 (3, d), age_s) when the agent's slot is leader-linked and the leader's
    sample is fresh, else None. Each sample is propagated to mid-step (age + dt/2), a
    neighbour's with its own model by at most ``horizon_s`` (None:
    :func:`propagation_horizon_s`; ``math.inf``: no limit, as before issue 12's fix) and by
    the rest of its age with ``plan_delta(e)`` (3, d), the planned leader's change over the e
    seconds before mid-step (None: not at all); the leader's by its whole age (its state is
    exact and outside the consensus loop). A neighbour whose sample is missing simply does
    not count (a_ij = 0 for this step).
    """
    items = list(neighbours) if leader is None else [*neighbours, leader]
    if not items:
        return 0, np.zeros((3, dim))
    cap = propagation_horizon_s(dt_s) if horizon_s is None else horizon_s
    xs = np.array([x for x, _ in items])  # (m, 3, d)
    ages = np.array([age for _, age in items]) + 0.5 * dt_s
    m = len(neighbours)
    excess = ages[:m] - cap
    ages[:m] = np.minimum(ages[:m], cap)
    out = propagate(xs, ages).sum(axis=0)
    if plan_delta is not None:
        for e in excess[excess > 0]:
            out = out + plan_delta(float(e))
    return len(items), out
