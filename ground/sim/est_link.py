"""A seeded delay / jitter / loss model of the estimate link for the lockstep simulator
(``goalswap sim --est-delay-ms MEAN --est-jitter-ms J --est-loss P``), so that what delayed
neighbour samples do to eq. (2) can be reproduced in seconds instead of field runs.

Theory of operation. Without it the simulator's agents read their neighbours' estimates of
the same step (age 0, propagated by dt / 2). With it, every step each agent's estimate x_j(t)
is published, stamped t, to each other agent i; per (i, j) it is lost with probability
``loss`` or delivered at t + max(0, delay + U(-jitter, +jitter)) — the draws of
``agent/runtime/impair.py`` (``goalswap agent --impair``), which the field campaign uses.
Agent i keeps, per neighbour, the newest delivered sample (an older one arriving after it is
dropped, as the field follower counts ``reordered``), and at a step t uses it while its age
t - stamp is at most ``stale_s`` (the field's ``--stale-ms``, 50 ms), propagated to mid-step
by its age + dt / 2: with its own model for at most ``horizon_s``, for the rest with the
mission plan's leader motion (agent/core/estimator.py, ``drive_from_samples``). A stale or
missing neighbour does not count (a_ij = 0, its degree drops), as in the field. The
leader's link (b_i) is not delayed: ``--impair`` delays estimates only. With
``delay = jitter = loss = 0`` every sample arrives at its own step and the drive is the
simulator's ordinary one (tested).

Pure and deterministic: the random stream is ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.core.estimator import propagate, propagation_horizon_s

__all__ = ["EstLink", "EstLinkSpec"]


@dataclass(frozen=True)
class EstLinkSpec:
    """``delay_s``, ``jitter_s``: added latency and its half-width [s]; ``loss``: probability
    a sample is lost, 0 <= loss < 1; ``stale_s``: the age beyond which a sample is unused;
    ``horizon_s``: the longest propagation (None: ``propagation_horizon_s(dt)``, ``math.inf``:
    unlimited, eq. (2) before issue 12's fix); ``seed``: the random stream's."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    stale_s: float = 0.05
    horizon_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.delay_s >= 0 and self.jitter_s >= 0 and self.stale_s > 0):
            raise ValueError(f"estimate link: expected delay_s, jitter_s >= 0 and stale_s > 0, "
                             f"found {self.delay_s}, {self.jitter_s}, {self.stale_s}")
        if not 0 <= self.loss < 1:
            raise ValueError(f"estimate link: expected 0 <= loss < 1, found {self.loss}")
        if self.horizon_s is not None and not self.horizon_s >= 0:
            raise ValueError(f"estimate link: expected horizon_s >= 0, found {self.horizon_s}")


class EstLink:
    """The estimate link of n agents at control period ``dt_s``: :meth:`publish` the
    estimates of step t, then :meth:`drive` gives each agent's (deg, drive) for the step."""

    def __init__(self, spec: EstLinkSpec, n: int, dt_s: float) -> None:
        self.spec = spec
        self.n = n
        self.dt_s = dt_s
        self.horizon_s = propagation_horizon_s(dt_s) if spec.horizon_s is None else spec.horizon_s
        self._rng = np.random.default_rng(spec.seed)
        self._hist: dict[int, np.ndarray] = {}  # step -> estimates (n, 3, d) published then
        self._pending: list[tuple[int, np.ndarray]] = []  # (step, arrival step (n, n))
        self._newest = np.full((n, n), -1, dtype=np.int64)  # [i, j]: step of j's newest at i
        # a sample older than this many steps is never used (stale): nothing older is kept
        self._keep = int(math.floor(spec.stale_s / dt_s + 1e-9)) + 1
        self.lost = 0
        self.stale_uses = 0  # (i, j) control pairs skipped for a stale or missing sample

    def publish(self, step: int, est: np.ndarray) -> None:
        """Every agent's estimate at step ``step`` (n, 3, d) goes out, one draw per (i, j)."""
        n, sp = self.n, self.spec
        self._hist[step] = est.copy()
        delay = np.full((n, n), sp.delay_s)
        if sp.jitter_s:
            delay += self._rng.uniform(-sp.jitter_s, sp.jitter_s, size=(n, n))
        # due at the first step at or after its arrival time (the field's next tick)
        due = step + np.ceil(np.maximum(delay, 0.0) / self.dt_s - 1e-9).astype(np.int64)
        if sp.loss:
            lost = self._rng.random((n, n)) < sp.loss
            self.lost += int(lost.sum())
            due[lost] = np.iinfo(np.int64).max
        self._pending.append((step, due))

    def _deliver(self, step: int) -> None:
        keep: list[tuple[int, np.ndarray]] = []
        for k, due in self._pending:
            arrived = due <= step
            self._newest = np.where(arrived & (k > self._newest), k, self._newest)
            if k > step - self._keep and not arrived.all():
                keep.append((k, due))
        self._pending = keep
        for k in [k for k in self._hist if k <= step - self._keep]:
            del self._hist[k]

    def drive(self, step: int, adjacency: np.ndarray, b: np.ndarray,
              leader_mid: np.ndarray, plan: Callable[[float], np.ndarray] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(deg (n,) int, drive (n, 3, d)) of eq. (2) for the step from ``step``:
        ``adjacency`` (n, n) a_ij of the agents (range filter applied), ``b`` (n,) b_i,
        ``leader_mid`` (3, d) the leader's state at mid-step, ``plan(t)`` (3, d) the mission
        plan's leader at time t (None: no propagation beyond the horizon)."""
        self._deliver(step)
        dt = self.dt_s
        age_steps = step - self._newest
        use = adjacency.astype(bool) & (self._newest >= 0) & (age_steps * dt <= self.spec.stale_s
                                                              + 1e-9)
        self.stale_uses += int((adjacency.astype(bool) & ~use).sum())
        d = leader_mid.shape[-1]
        drive = np.zeros((self.n, 3, d))
        for k in np.unique(self._newest[use]):
            sel = use & (self._newest == k)
            full = (step - int(k)) * dt + 0.5 * dt
            age = min(full, self.horizon_s)
            prop = propagate(self._hist[int(k)], age)  # (n, 3, d): every sender at stamp k
            if plan is not None and full > age:
                t_mid = (step + 0.5) * dt
                prop = prop + (plan(t_mid) - plan(t_mid - (full - age)))[None]
            drive += np.einsum("ij,jkd->ikd", sel.astype(float), prop)
        deg = use.sum(axis=1).astype(int) + b.astype(int)
        drive += b.astype(float)[:, None, None] * leader_mid[None]
        return deg, drive
