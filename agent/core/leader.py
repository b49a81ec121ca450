"""Leader trajectories with exact derivatives (Assumption 1).

Per axis k: p0_k(t) = offset_k + rate_k t + amplitude_k sin(omega_k t + phase_k), which covers
Example 1 (p0 = [0.2 t, 0.2 sin(t/2)]) and Example 2 (p0 = [10 sin(t/2), 10 cos(t/2), t + 30],
cos written as sin(. + pi/2)). v0, u0 and du0/dt are the closed-form derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gscommon.scenario import LeaderConfig

__all__ = ["LeaderTrajectory"]


@dataclass(frozen=True)
class LeaderTrajectory:
    """The virtual leader (node 0). Arrays (d,)."""

    offset: np.ndarray
    rate: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    @classmethod
    def from_config(cls, cfg: LeaderConfig) -> LeaderTrajectory:
        return cls(cfg.offset, cfg.rate, cfg.amplitude, cfg.omega, cfg.phase)

    @property
    def dim(self) -> int:
        return int(self.offset.shape[0])

    def state(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p0, v0, u0) at ``t_s``: shape (d,) for a scalar time, (m, d) for (m,) times."""
        t = np.asarray(t_s, dtype=float)[..., None]
        arg = self.omega * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        p = self.offset + self.rate * t + self.amplitude * s
        v = self.rate + self.amplitude * self.omega * c
        u = -self.amplitude * self.omega**2 * s
        return p, v, u

    def jerk(self, t_s: float | np.ndarray) -> np.ndarray:
        """du0/dt at ``t_s`` (bounded by C_u1 of Assumption 1)."""
        t = np.asarray(t_s, dtype=float)[..., None]
        return -self.amplitude * self.omega**3 * np.cos(self.omega * t + self.phase)

    def stacked(self, t_s: float) -> np.ndarray:
        """(3, d) array [p0; v0; u0] — the layout of an estimator state."""
        p, v, u = self.state(t_s)
        return np.stack([p, v, u])
