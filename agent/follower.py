"""One follower's per-tick logic, pure: inputs are decoded messages and the vehicle's state
with their receive times; outputs are the acceleration to command and the estimate to
publish. The asyncio process (agent/runtime/main.py) only moves bytes around this.

Each tick (eqs. (2), (5)-(7)):
1. the newest estimate of each control neighbour that is fresh (age <= ``stale_s``), within
   the communication range R of this agent, and the leader's state when this agent's slot is
   leader-linked (b_i = 1) and fresh;
2. the estimator steps with those samples propagated to mid-step (agent/core/estimator.py);
3. the backstepping control of eq. (7) from the vehicle's own position and velocity.

Before the mission clock runs (leader ``running`` false) the follower commands zero
acceleration (hover / hold velocity) and does not estimate; at the first running leader
sample it initialises its estimate per the scenario (``estimator_init``).

Control neighbours come from the slot view: an occupancy map slot -> (agent, epoch) learnt
from estimate broadcasts (a higher epoch wins). What arrives from the network is validated
here too: unknown agent ids, our own id from another process (duplicate id), senders
beyond R, non-finite values — each counted in ``faults`` and dropped.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from agent.core.control import backstepping
from agent.core.estimator import LeaderEstimator, drive_from_samples
from agent.core.leader import LeaderTrajectory
from gscommon.scenario import Scenario
from gscommon.wire import Estimate, LeaderState

__all__ = ["FollowerCore", "NeighbourSample", "TickResult"]


@dataclass
class NeighbourSample:
    """A neighbour's newest broadcast; the (3, d) array is built only when a tick uses it."""

    msg: Estimate
    rx_us: int
    _est: np.ndarray | None = None

    def est(self, dim: int) -> np.ndarray:
        if self._est is None:
            self._est = np.asarray(self.msg.est).reshape(3, dim)
        return self._est


@dataclass(frozen=True)
class TickResult:
    u: np.ndarray  # (d,) [m/s^2] paper frame; zeros before the mission runs
    running: bool
    e1: np.ndarray
    e2: np.ndarray
    neighbours_used: tuple[int, ...]
    leader_used: bool


@dataclass
class FollowerCore:
    scenario: Scenario
    agent_id: int  # 1-based
    control_dt_s: float
    stale_s: float = 0.05
    slot: int = -1  # 0-based; defaults to agent_id - 1
    epoch: int = 0
    occupancy: dict[int, tuple[int, int]] = field(default_factory=dict)  # slot -> (agent, epoch)
    latest: dict[int, NeighbourSample] = field(default_factory=dict)
    faults: Counter[str] = field(default_factory=Counter)
    est: np.ndarray | None = None  # (3, d)
    leader: LeaderState | None = None
    mission_t_s: float = 0.0

    def __post_init__(self) -> None:
        sc = self.scenario
        if not 1 <= self.agent_id <= sc.n_agents:
            raise ValueError(f"agent id {self.agent_id} not in 1..{sc.n_agents} of {sc.name}")
        if self.slot < 0:
            self.slot = self.agent_id - 1
        if not self.occupancy:
            self.occupancy = {k: (k + 1, 0) for k in range(sc.n_agents)}
        self._adj = sc.slot_adjacency()
        self._slot_nbrs = [tuple(int(k) for k in np.flatnonzero(row)) for row in self._adj]
        self._leader_slots = sc.leader_mask()
        self._dim = sc.dim
        self._estimator = LeaderEstimator(sc.control.gamma, self.control_dt_s)
        self._trajectory = LeaderTrajectory.from_config(sc.leader)
        self._r2 = sc.assignment.comm_range_m ** 2
        self._own_p: tuple[float, ...] = (0.0,) * sc.dim

    # ------------------------------------------------------------------ slot view
    @property
    def leader_linked(self) -> bool:
        return bool(self._leader_slots[self.slot])

    def neighbours(self) -> tuple[int, ...]:
        """Agent ids occupying the slots adjacent to ours (our control neighbours N_bar_i)."""
        occ = self.occupancy
        return tuple(sorted(a for k in self._slot_nbrs[self.slot]
                            if (a := occ[k][0]) != self.agent_id))

    def set_slot(self, slot: int, epoch: int) -> None:
        """Adopt ``slot`` (a committed swap or a reconciled one)."""
        self.slot = slot
        self.epoch = epoch
        self.occupancy[slot] = (self.agent_id, epoch)

    # ------------------------------------------------------------------ inputs
    def on_estimate(self, msg: Estimate, rx_us: int) -> bool:
        """Validate and keep a neighbour's broadcast; False (and a fault count) if dropped."""
        sc = self.scenario
        if not 1 <= msg.agent <= sc.n_agents or not 0 <= msg.slot < sc.n_agents:
            self.faults["unknown_agent"] += 1
            return False
        if len(msg.p) != self._dim:
            self.faults["wrong_dimension"] += 1
            return False
        if msg.agent == self.agent_id:  # transports do not echo our own: another process
            self.faults["duplicate_id"] += 1
            return False
        own = self._own_p
        if sum((a - b) * (a - b) for a, b in zip(msg.p, own, strict=True)) > self._r2:
            self.faults["out_of_range"] += 1
            return False
        prev = self.latest.get(msg.agent)
        if prev is not None and msg.t_us <= prev.msg.t_us:
            if msg.t_us < prev.msg.t_us:  # equal: the same broadcast on its second key
                self.faults["reordered"] += 1
            return False
        cur = self.occupancy.get(msg.slot)
        if cur is None or msg.epoch > cur[1]:
            self.occupancy[msg.slot] = (msg.agent, msg.epoch)
        self.latest[msg.agent] = NeighbourSample(msg, rx_us)
        return True

    def on_leader(self, msg: LeaderState, rx_us: int) -> bool:
        if len(msg.p) != self._dim:
            self.faults["wrong_dimension"] += 1
            return False
        if self.leader is not None and msg.t_us < self.leader.t_us and msg.running:
            self.faults["reordered"] += 1
            return False
        self.leader = msg
        return True

    # ------------------------------------------------------------------ tick
    def tick(self, now_us: int, p: np.ndarray, v: np.ndarray) -> TickResult:
        """One control period. ``p``, ``v`` (d,) the vehicle's state in the paper frame."""
        d = self._dim
        self._own_p = tuple(p.tolist())
        ld = self.leader
        running = ld is not None and ld.running
        if not running or ld is None:
            zero = np.zeros(d)
            return TickResult(zero, False, zero, zero, (), False)
        self.mission_t_s = ld.t_us * 1e-6 + max(0.0, (now_us - ld.stamp_us) * 1e-6)
        if self.est is None:
            if self.scenario.control.estimator_init == "leader":
                self.est = self._trajectory.stacked(0.0)
            else:
                self.est = np.zeros((3, d))
        h = self.control_dt_s
        samples: list[tuple[np.ndarray, float]] = []
        used: list[int] = []
        for agent in self.neighbours():
            smp = self.latest.get(agent)
            if smp is None:
                continue
            age = (now_us - smp.msg.t_us) * 1e-6  # < 0 if it arrived within its own step
            if age > self.stale_s or age < -2.0 * h:  # stale, or from a clock far ahead
                continue
            samples.append((smp.est(d), age))
            used.append(agent)
        leader_sample = None
        if self.leader_linked:
            age = max(0.0, (now_us - ld.stamp_us) * 1e-6)
            if age <= self.stale_s:
                leader_sample = (np.array((ld.p, ld.v, ld.u)), age)
        deg, drive = drive_from_samples(h, samples, leader_sample, d)
        out = backstepping(p[None], v[None], self.est[None], self.scenario.goals[self.slot][None],
                           self.scenario.control.k1, self.scenario.control.k2)
        new_est = self._estimator.step_one(self.est, deg, drive)
        if not (np.isfinite(new_est).all() and np.isfinite(out.u).all()):
            self.faults["non_finite_state"] += 1
            zero = np.zeros(d)
            return TickResult(zero, True, zero, zero, tuple(used), leader_sample is not None)
        self.est = new_est
        return TickResult(out.u[0], True, out.e1[0], out.e2[0], tuple(used),
                          leader_sample is not None)

    def estimate_message(self, now_us: int, p: np.ndarray, v: np.ndarray,
                         hears: tuple[int, ...] = (),
                         lock: tuple[int, int] | None = None) -> Estimate:
        """The broadcast of this tick, after :meth:`tick`: the estimate then holds x(t + h), so
        it is stamped ``now_us + h`` (receivers propagate it by their own clock from there)."""
        est = self.est if self.est is not None else np.zeros((3, self._dim))
        stamp = now_us + (int(round(self.control_dt_s * 1e6)) if self.est is not None else 0)
        return Estimate(self.agent_id, self.slot, self.epoch, stamp,
                        tuple(float(x) for x in p), tuple(float(x) for x in v),
                        tuple(float(x) for x in est.ravel()), hears, lock)

    def hears(self, now_us: int) -> tuple[int, ...]:
        """Agents heard within R and fresh: this agent's communication neighbours N_i."""
        return tuple(sorted(a for a, s in self.latest.items()
                            if (now_us - s.msg.t_us) * 1e-6 <= max(self.stale_s, 0.2)))

    def estimation_error(self) -> float:
        """|p_hat0 - p0| when the leader's state is known here (leader-linked), else -1."""
        if self.est is None or self.leader is None or not self.leader_linked:
            return -1.0
        err = float(np.linalg.norm(self.est[0] - np.asarray(self.leader.p)))
        return err if math.isfinite(err) else -1.0
