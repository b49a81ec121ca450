"""The lockstep simulator's collision-avoidance step (step 2 of ground/sim/engine.py's module
doc): every agent's eq. (7) command through the safety filter of agent/core/safety.py
against the true states of the agents within R, the field follower's filter on the
simulator's clock, and the run's closest pair.

A vectorised pair check finds the agents whose command violates a barrier; only those run
the (scalar) QP. Above ``dense_max_n`` agents only pairs within the binding reach are
looked at (a k-d tree) instead of all N^2 pairs; both give the same commands
(tests/sim/test_safety_sim.py).

Shapes: p, v, u (n, d) [m], [m/s], [m/s^2]. Agent ids in ``closest_pair`` are 1-based.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from agent.core.safety import (
    InterventionTracker,
    SafetyParams,
    binding_reach_m,
    constraints_of,
    filter_accel,
    pair_constraints,
)

__all__ = ["PairFilter"]


class PairFilter:
    """One run's filter state: the intervention trackers and the closest pair so far.
    ``params`` None: no filtering, only the closest pair is kept."""

    def __init__(self, params: SafetyParams | None, separation_m: float,
                 dense_max_n: int) -> None:
        self.params = params
        self.separation_m = separation_m  # the scenario's min_separation_m (for the stats)
        self.dense_max_n = dense_max_n
        self.trackers: list[InterventionTracker] = []
        self.closest_m = math.inf
        self.closest_t_s = 0.0
        self.closest_pair = (0, 0)

    def active(self) -> int:
        """How many agents' filters are active now."""
        return sum(1 for tr in self.trackers if tr.active)

    def filter(self, t: float, p: np.ndarray, v: np.ndarray,
               u: np.ndarray) -> tuple[np.ndarray, float]:
        """(u filtered (n, d), closest pairwise distance at t); keeps the run's closest
        pair. Every agent within R is a neighbour of an agent's QP."""
        prm = self.params
        n = p.shape[0]
        if n < 2:
            return u, math.inf
        if n > self.dense_max_n:
            return self._sparse(t, p, v, u)
        if prm is None:
            diff = p[:, None, :] - p[None, :, :]
            r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            np.fill_diagonal(r, np.inf)
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                nrm, c, r = pair_constraints(p, v, prm)
        k = int(np.argmin(r))
        i, j = divmod(k, n)
        closest = self._closest(float(r[i, j]), i, j, t)
        if prm is None:
            return u, closest
        in_range = r <= prm.range_m
        viol = in_range & (-np.einsum("ijk,ik->ij", nrm, u) > c)
        need = np.flatnonzero(viol.any(axis=1)).tolist()
        return self._solve(t, p, v, u, need, lambda a: np.flatnonzero(in_range[a])), closest

    def stats(self) -> dict[str, Any]:
        """summary.json's ``safety``."""
        if self.params is None:
            return {"enabled": False}
        return {"enabled": True, "separation_m": self.separation_m,
                "barrier_separation_m": self.params.separation_m,
                "interventions": sum(tr.count for tr in self.trackers),
                "active_agent_s": sum(tr.active_time_s for tr in self.trackers),
                "agents_intervening": sum(1 for tr in self.trackers if tr.count)}

    def _closest(self, d: float, i: int, j: int, t: float) -> float:
        if d < self.closest_m:
            self.closest_m, self.closest_t_s = d, t
            self.closest_pair = (min(i, j) + 1, max(i, j) + 1)
        return d

    def _sparse(self, t: float, p: np.ndarray, v: np.ndarray,
                u: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`filter` for large swarms: pairs within the binding reach only."""
        from scipy.spatial import cKDTree

        tree = cKDTree(p)
        dist, idx = tree.query(p, k=2)
        a = int(np.argmin(dist[:, 1]))
        other = int(idx[a, 1]) if int(idx[a, 1]) != a else int(idx[a, 0])  # coincident points
        closest = self._closest(float(dist[a, 1]), a, other, t)
        prm = self.params
        if prm is None:
            return u, closest
        reach = binding_reach_m(float(np.max(np.linalg.norm(v, axis=1))),
                                float(np.max(np.linalg.norm(u, axis=1))), prm)
        pairs = tree.query_pairs(min(reach, prm.range_m), output_type="ndarray")
        if pairs.size == 0:
            return self._solve(t, p, v, u, [], lambda a: np.empty(0, dtype=int)), closest
        ii = np.concatenate([pairs[:, 0], pairs[:, 1]])
        jj = np.concatenate([pairs[:, 1], pairs[:, 0]])
        with np.errstate(invalid="ignore", divide="ignore"):
            nrm, c, _ = constraints_of(p[ii] - p[jj], v[ii] - v[jj], prm)
        viol = -np.einsum("mk,mk->m", nrm, u[ii]) > c
        need = np.unique(ii[viol]).tolist()
        return self._solve(t, p, v, u, need,
                           lambda a: np.asarray(tree.query_ball_point(p[a], prm.range_m))
                           ), closest

    def _solve(self, t: float, p: np.ndarray, v: np.ndarray, u: np.ndarray, need: list[int],
               neighbours: Callable[[int], np.ndarray]) -> np.ndarray:
        """The QP for the agents in ``need``; the intervention trackers for all."""
        prm = self.params
        assert prm is not None
        n = p.shape[0]
        if not self.trackers:
            self.trackers = [InterventionTracker() for _ in range(n)]
        out = u
        if need:
            out = u.copy()
            for a in need:
                nb = [int(k) for k in neighbours(a) if k != a]
                fr = filter_accel(u[a].tolist(), p[a].tolist(), v[a].tolist(),
                                  p[nb].tolist(), v[nb].tolist(), prm)
                out[a] = fr.u
                self.trackers[a].update(t, fr.active, fr.closest_m, fr.correction_m_s2)
        done = set(need)
        for a, tr in enumerate(self.trackers):
            if a not in done:
                tr.update(t, False)
        return out
