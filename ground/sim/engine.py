"""Lockstep simulator: every follower's estimator (eq. 2), controller (eqs. 5-7) and the
assignment of Algorithm 1 on one virtual clock, vectorised over agents, deterministic.

Step order at t = s * dt (s = 0, 1, ...):

0. (policy ``auction``) at t = 0, before the first step, while the vehicles hold: the
   distributed auction of agent/core/auction.py on the states at t = 0 (its rounds of
   messages between communication neighbours are counted, not timed; local, over each
   agent's 16 cheapest goals, from 200 agents: ``mission_candidates``) and its cycles applied
   as the initial assignment (no vehicle has moved, so there is no transient);
1. at an assignment instant t_k = start_s + k period_s > 0 (the first step at or after it:
   ``InstantSchedule``, the field agent's schedule too) the assigner sees the states at
   t_k^- and may exchange slots (the idealised assigner swaps atomically);
2. each agent computes u from its own p, v, estimate and goal (eq. 7), then runs it
   through the collision-avoidance filter (agent/core/safety.py, ground/sim/collision.py)
   against the true states of the agents within R, when the scenario's ``[safety]`` is
   enabled;
3. the plant advances by dt with u held (double integrator exactly, quadrotor in physics
   sub-steps);
4. each estimator advances by dt (exact ZOH, see agent/core/estimator.py) with its drive
   evaluated at mid-step: neighbour estimates propagated by dt/2 with their own model and
   the leader at t + dt/2. A control edge longer than R at the step is absent (a_ij = 0),
   as in the field, where the follower cannot hear that neighbour.

The arithmetic is the numpy core of agent/core (the field agent runs its float fast path,
agent/core/scalar.py, tested equal); the safety filter's QP is the same function in both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

from agent.core.assignment import (
    CRITERIA,
    InstantSchedule,
    SwapRecord,
    comm_adjacency,
    select_swaps,
)
from agent.core.auction import (
    AuctionResult,
    apply_cycles,
    assignment_costs,
    distributed_auction,
    mission_candidates,
)
from agent.core.control import backstepping, lyapunov_v
from agent.core.estimator import LeaderEstimator, propagate
from agent.core.leader import LeaderTrajectory
from agent.core.safety import SafetyParams
from agent.core.slots import SlotGraph, SlotView
from agent.core.swap_cycles import ideal_cycles
from agent.core.swap_types import SwapConfig
from ground.sim.collision import PairFilter
from ground.sim.est_link import EstLink, EstLinkSpec
from gscommon.errors import GoalswapError
from gscommon.scenario import POLICIES, Scenario, cycle_len_of, policy_settings
from sim_plant.dynamics import Quadrotor, QuadrotorParams, QuadrotorState, double_integrator_step

__all__ = ["NO_PAIR", "Assigner", "AssignmentView", "IdealAssigner", "LockstepSim", "RunResult",
           "SimConfig", "SimError", "Snapshot", "hungarian_slots", "one_follower_note"]


class SimError(GoalswapError):
    """A simulation that cannot be set up as asked."""


@dataclass(frozen=True)
class SimConfig:
    assignment: bool = True
    criterion: str | None = None  # None: the policy's (policy_settings)
    policy: str | None = None  # None: the scenario's [assignment] policy
    seed: int | None = None
    duration_s: float | None = None
    control_dt_s: float = 0.001  # idealised "continuous" controller; the field runs 100 Hz
    sample_dt_s: float = 0.01
    initial_slots: tuple[int, ...] | None = None  # agent index -> slot index (Hungarian)
    snapshot_times_s: tuple[float, ...] = ()
    at_rest: bool = False  # initial velocities zero, as the plant starts its vehicles
    # the auction policy's t = 0 auction (False: its online part only, as a field run whose
    # auction gate timed out or ran with --no-auction)
    mission_start: bool = True
    # the mission-start auction's bid budget per agent (distributed_auction ``budget``;
    # None: no limit, today's auction), a bench knob (bench_assignment.py --budget)
    auction_budget: int | None = None
    safety: bool | None = None  # the collision-avoidance filter; None: the scenario's
    # the estimates' delay / jitter / loss (ground/sim/est_link.py); None: same-step samples
    est_link: EstLinkSpec | None = None


@dataclass(frozen=True)
class Snapshot:
    """Everything a formation figure needs at one instant (arrays (n, d) unless noted)."""

    t_s: float
    label: str
    positions: np.ndarray
    leader: np.ndarray  # (d,)
    slot_of: np.ndarray  # (n,) agent index -> slot index
    edges: tuple[tuple[int, int], ...]  # agent-index pairs of the control graph
    highlight: tuple[int, ...] = ()


NO_PAIR = "no pair of followers"


def one_follower_note(n: int) -> str:
    """Why a run of ``n`` < 2 followers has no closest pair (summary.json, the tables)."""
    return f"no pair: the scenario has {n} follower{'s' if n != 1 else ''}"


@dataclass
class RunResult:
    name: str
    seed: int
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    sum_delta_sq: list[float] = field(default_factory=list)
    est_err: list[float] = field(default_factory=list)
    min_distance: list[float] = field(default_factory=list)  # closest pair at each sample
    filter_active: list[int] = field(default_factory=list)  # followers giving way, per sample
    swaps: list[dict[str, Any]] = field(default_factory=list)
    snapshots: list[Snapshot] = field(default_factory=list)
    final_delta: list[float] = field(default_factory=list)
    final_slot_of: list[int] = field(default_factory=list)
    integral_sum_delta_sq: float = 0.0
    integral_v: float = 0.0
    wall_s: float = 0.0
    assigner_stats: dict[str, Any] | None = None  # e.g. the swap protocol's counts/latencies
    min_separation_m: float = math.inf  # the smallest pairwise distance of the run
    min_separation_t_s: float = 0.0
    min_separation_pair: tuple[int, int] = (0, 0)  # agent ids (1-based)
    # why there is no closest pair (min_separation_m stays inf), for whoever prints it
    min_separation_note: str = NO_PAIR
    safety: dict[str, Any] = field(default_factory=dict)  # the filter's statistics
    policy: str = "paper"
    mission_start: dict[str, Any] | None = None  # the auction policy's t = 0 step
    est_link: dict[str, Any] | None = None  # the estimate link's model and counts

    def value_at(self, series: list[float], t_s: float) -> float:
        """The recorded value of ``series`` at the sample nearest to ``t_s``."""
        idx = int(np.argmin(np.abs(np.asarray(self.t) - t_s)))
        return float(series[idx])

    def summary(self) -> dict[str, Any]:
        out = self._summary()
        out["policy"] = self.policy
        if self.mission_start is not None:
            out["mission_start"] = self.mission_start
        if self.assigner_stats is not None:
            out["protocol"] = self.assigner_stats
        if self.est_link is not None:
            out["est_link"] = self.est_link
        return out

    def _summary(self) -> dict[str, Any]:
        paired = math.isfinite(self.min_separation_m)
        return {
            "seed": self.seed,
            "swaps": self.swaps,
            "n_swaps": len(self.swaps),
            "series": {"t": self.t, "V": self.v, "sum_delta_sq": self.sum_delta_sq,
                       "max_estimation_error": self.est_err,
                       "min_distance": self.min_distance,
                       "filter_active": self.filter_active},
            # no pair (one follower, no positions): null, and the note says why
            "min_separation_m": self.min_separation_m if paired else None,
            "min_separation_t_s": self.min_separation_t_s if paired else None,
            "min_separation_pair": list(self.min_separation_pair) if paired else None,
            **({} if paired else {"min_separation_note": self.min_separation_note}),
            "safety": self.safety,
            "integral_sum_delta_sq": self.integral_sum_delta_sq,
            "integral_V": self.integral_v,
            "final": {"t": self.t[-1] if self.t else 0.0,
                      "delta_norm_per_agent": self.final_delta,
                      "max_delta_norm": max(self.final_delta) if self.final_delta else 0.0,
                      "V": self.v[-1] if self.v else 0.0,
                      "slot_of_agent": [s + 1 for s in self.final_slot_of]},
        }


@dataclass(frozen=True)
class AssignmentView:
    """What the followers currently believe: each agent's own slot, its control neighbours
    (row i of ``adjacency``; rows may disagree transiently under a distributed protocol) and
    its leader link."""

    slot_of: np.ndarray  # (n,) int
    adjacency: np.ndarray  # (n, n) 0/1
    leader_links: np.ndarray  # (n,) bool

    @classmethod
    def from_table(cls, table: SlotView) -> AssignmentView:
        """Of the true assignment ``table`` (every claim known)."""
        return cls(table.slot_array(), table.control_adjacency(), table.leader_links())


class Assigner(Protocol):
    """Decides slot exchanges. The engine calls :meth:`start` once, then :meth:`step` at every
    control step (``instant`` is True at the assignment instants t_k) with the states at
    t^-. ``step`` returns the new view when anything changed (else None) and the swaps that
    committed during the step. The idealised assigner swaps atomically at t_k; a distributed
    protocol exchanges messages over an in-memory transport on every step."""

    def start(self, table: SlotView) -> AssignmentView: ...

    def step(self, t_s: float, instant: bool, p: np.ndarray, v: np.ndarray,
             est: np.ndarray) -> tuple[AssignmentView | None, list[SwapRecord]]: ...


class IdealAssigner:
    """Algorithm 1 executed atomically at t_k (the paper's idealised setting)."""

    # above this many agents the idealised assigner runs pairs only: its cycles are every
    # agent's selection in turn (one LAP each per instant), which the protocol spreads over
    # the agents but one simulator process would have to run N times an instant
    CYCLES_MAX_N = 150

    def __init__(self, goals: np.ndarray, k1: float, k2: float, comm_range_m: float,
                 criterion: str = "paper", max_swaps: int = 1, min_gain: float = 0.0,
                 max_cycle_len: int = 2) -> None:
        self.goals = goals
        self.max_cycle_len = max_cycle_len  # >= 3: k-party cycles (agent/core/swap_cycles.py)
        self._cfg: SwapConfig | None = None
        self.k1, self.k2 = k1, k2
        self.comm_range_m = comm_range_m
        self.criterion = criterion
        self.max_swaps = max_swaps
        self.min_gain = min_gain
        self.table: SlotView | None = None

    def start(self, table: SlotView) -> AssignmentView:
        self.table = table
        return AssignmentView.from_table(table)

    def step(self, t_s: float, instant: bool, p: np.ndarray, v: np.ndarray,
             est: np.ndarray) -> tuple[AssignmentView | None, list[SwapRecord]]:
        if not instant or self.table is None:
            return None, []
        old = self.table
        self.table, recs = select_swaps(t_s, p, v, est, self.table, self.goals, self.k1,
                                        self.k2, self.comm_range_m, self.criterion,
                                        self.max_swaps, self.min_gain)
        if self.max_cycle_len > 2 and old.n <= self.CYCLES_MAX_N:
            if self._cfg is None:
                self._cfg = SwapConfig(self.goals, self.table.graph.adjacency, self.k1,
                                       self.k2, self.criterion, min_gain=self.min_gain,
                                       max_cycle_len=self.max_cycle_len)
            busy = {a for r in recs for a in r.agents}
            busy |= {m for a in busy for t in (old, self.table) for m in t.neighbours(a)}
            self.table, more = ideal_cycles(t_s, p, v, est, self.table, self._cfg,
                                            self.comm_range_m, busy)
            recs = recs + more
        return (AssignmentView.from_table(self.table) if recs else None), recs


class LockstepSim:
    """One run of a scenario. Build, then :meth:`run`."""

    def __init__(self, scenario: Scenario, config: SimConfig, name: str = "run",
                 assigner: Assigner | None = None) -> None:
        self.sc = scenario
        self.cfg = config
        self.name = name
        self.mission_auction: AuctionResult | None = None  # the t = 0 auction, once run
        dt = config.control_dt_s
        phys = scenario.plant.physics_dt_s
        self.substeps = max(1, int(round(dt / phys)))
        if abs(self.substeps * phys - dt) > 1e-9 * max(dt, 1.0) and dt > phys:
            raise SimError(f"control_dt_s {dt} must be a multiple of the scenario's "
                           f"physics_dt_s {phys}")
        self.phys_dt = dt / self.substeps
        self.leader = LeaderTrajectory.from_config(scenario.leader)
        self.estimator = LeaderEstimator(scenario.control.gamma, dt)
        self.goals = scenario.goals
        a = scenario.assignment
        self.policy = a.policy if config.policy is None else config.policy
        if self.policy not in POLICIES:
            raise SimError(f"unknown assignment policy {self.policy!r}; expected one of "
                           f"{', '.join(POLICIES)}")
        crit, max_swaps = policy_settings(a, scenario.n_agents, self.policy)
        self.criterion = crit if config.criterion is None else config.criterion
        if self.criterion not in CRITERIA:
            raise SimError(f"unknown criterion {self.criterion!r}; expected one of "
                           f"{', '.join(CRITERIA)}")
        self.assigner: Assigner = assigner or IdealAssigner(
            scenario.goals, scenario.control.k1, scenario.control.k2, a.comm_range_m,
            self.criterion, max_swaps, a.min_gain, cycle_len_of(a, self.policy))
        on = scenario.safety.enabled if config.safety is None else config.safety
        self.safety = SafetyParams.from_scenario(scenario) if on else None
        self._pairs = PairFilter(self.safety, scenario.safety.min_separation_m,
                                 self.DENSE_PAIRS_MAX_N)

    # above this many agents the simulator looks only at pairs within the binding reach
    # (a k-d tree) instead of all N^2 pairs (ground/sim/collision.py)
    DENSE_PAIRS_MAX_N = 150

    def run(self, progress: Callable[[float], None] | None = None) -> RunResult:
        """Simulate the scenario; ``progress`` gets the fraction done at every percent."""
        st = self._setup()
        dt, n_steps = self.cfg.control_dt_s, st.n_steps
        last_progress = -1
        for s in range(n_steps + 1):
            t = s * dt
            x0 = self.leader.stacked(t)
            recs, v_before = self._assignment_instant(st, t, x0) if st.use_ga else ([], None)
            u, vv = self._control(st, s, t, x0)
            self._account(st, s, t, x0, vv, recs, v_before)
            if s == n_steps:
                break
            self._advance(st, t, u)
            if progress is not None:
                pct = (100 * s) // n_steps
                if pct != last_progress:
                    last_progress = pct
                    progress(s / n_steps)
        return self._finish(st)

    def _setup(self) -> _Run:
        """The initial state: positions and velocities of the seed, the initial slots (the
        identity or ``initial_slots``), the estimators per ``estimator_init``, the plant."""
        sc, cfg = self.sc, self.cfg
        n, d = sc.n_agents, sc.dim
        seed = sc.seed if cfg.seed is None else cfg.seed
        duration = sc.duration_s if cfg.duration_s is None else cfg.duration_s
        dt = cfg.control_dt_s
        p, v = sc.initial_state(seed)
        if cfg.at_rest:
            v = np.zeros_like(v)

        graph = SlotGraph.of(sc)
        table = SlotView.initial(graph)
        if cfg.initial_slots is not None:
            try:
                table = SlotView.of_slots(graph, cfg.initial_slots)
            except ValueError as exc:
                raise SimError("initial_slots is not a permutation of the slots") from exc

        est = np.zeros((n, 3, d))
        if sc.control.estimator_init == "leader":
            est[:] = self.leader.stacked(0.0)[None]

        quad: Quadrotor | None = None
        qstate: QuadrotorState | None = None
        if sc.plant.model == "quadrotor":
            quad = Quadrotor(QuadrotorParams.from_mapping(sc.plant.quadrotor))
            qstate = QuadrotorState.at_rest(p, v)

        a_cfg = sc.assignment
        self._pairs = PairFilter(self.safety, sc.safety.min_separation_m,
                                 self.DENSE_PAIRS_MAX_N)
        use_ga = cfg.assignment and a_cfg.enabled
        res = RunResult(name=self.name, seed=seed, policy=self.policy if use_ga else "none")
        if (use_ga and self.policy == "auction" and cfg.initial_slots is None
                and cfg.mission_start):
            table, res.mission_start = self._mission_start(table, p, v, est)
        st = _Run(res=res, p=p, v=v, est=est,
                  n_steps=int(round(duration / dt)),
                  use_ga=use_ga, comm_range_m=a_cfg.comm_range_m,
                  instants=InstantSchedule.of(a_cfg),
                  sample_every=max(1, int(round(cfg.sample_dt_s / dt))),
                  snap_steps={int(round(ts / dt)): ts for ts in cfg.snapshot_times_s},
                  quad=quad, qstate=qstate)
        if cfg.est_link is not None:
            st.link = EstLink(cfg.est_link, n, dt)
        st.use_view(self.assigner.start(table))
        return st

    def _mission_start(self, table: SlotView, p: np.ndarray, v: np.ndarray, est: np.ndarray,
                       ) -> tuple[SlotView, dict[str, Any]]:
        """Step 0 of the module doc: the auction on the t = 0 states over the t = 0
        communication graph, its cycles applied under Assumption 6 (agent/core/auction.py).
        Returns the initial assignment and what it cost (for summary.json)."""
        import time

        sc = self.sc
        t0 = time.perf_counter()
        cost = assignment_costs(p, v, est, self.goals, sc.control.k1, sc.control.k2,
                                self.criterion)
        comm = comm_adjacency(p, sc.assignment.comm_range_m)
        auction = distributed_auction(cost, comm, candidates=mission_candidates(cost.shape[0]),
                                      budget=self.cfg.auction_budget)
        self.mission_auction = auction
        out: dict[str, Any] = {"criterion": self.criterion, **auction.as_dict()}
        if auction.converged:
            cyc = apply_cycles(table, auction.slot_of, cost, p, sc.assignment.comm_range_m)
            table = cyc.table
            out.update(cyc.as_dict())
        out["wall_s"] = time.perf_counter() - t0
        return table, out

    def _assignment_instant(self, st: _Run, t: float, x0: np.ndarray,
                            ) -> tuple[list[SwapRecord], float | None]:
        """The assigner's step (an instant t_k or its protocol's timers); on a new view,
        V(t_k^-) with the old goals, the before/after snapshots of a swap, the new graph."""
        new_view, recs = self.assigner.step(t, st.instants.crossed(t), st.p, st.v, st.est)
        if new_view is None:
            return recs, None
        sc = self.sc
        old = backstepping(st.p, st.v, st.est, self.goals[st.view.slot_of], sc.control.k1,
                           sc.control.k2)
        v_before = lyapunov_v(old.e1, old.e2)
        if recs and len(st.res.snapshots) < 40:
            hl = tuple(sorted({i for r in recs for i in r.agents}))
            self._snapshot(st, t, "before", x0, st.view, hl)
            self._snapshot(st, t, "after", x0, new_view, hl)
        st.use_view(new_view)
        return recs, v_before

    def _control(self, st: _Run, s: int, t: float, x0: np.ndarray) -> tuple[np.ndarray, float]:
        """(u (n, d) of eq. (7) through the collision filter, V of eq. (8)) at step s; the
        snapshot asked for at this step."""
        sc = self.sc
        out = backstepping(st.p, st.v, st.est, self.goals[st.view.slot_of], sc.control.k1,
                           sc.control.k2)
        u, st.closest = self._pairs.filter(t, st.p, st.v, out.u)
        if s in st.snap_steps:
            self._snapshot(st, st.snap_steps[s], "snapshot", x0, st.view)
        return u, lyapunov_v(out.e1, out.e2)

    def _account(self, st: _Run, s: int, t: float, x0: np.ndarray, vv: float,
                 recs: list[SwapRecord], v_before: float | None) -> None:
        """The swaps of this step, the integrals of V and of sum |delta|^2, a sample."""
        res = st.res
        for r in recs:  # V(tau^-) with the old goals, V(tau) with the new ones
            rec = r.as_dict()
            rec["V_before"] = v_before
            rec["V_after"] = vv
            res.swaps.append(rec)
        delta = st.p - x0[0] - self.goals[st.view.slot_of]
        dsq = float(np.sum(delta * delta))
        dt = self.cfg.control_dt_s
        if s > 0:
            st.int_delta += dsq * dt
            st.int_v += vv * dt
        if s % st.sample_every == 0 or s == st.n_steps:
            res.t.append(round(t, 9))
            res.min_distance.append(st.closest if math.isfinite(st.closest) else -1.0)
            res.filter_active.append(self._pairs.active())
            res.v.append(vv)
            res.sum_delta_sq.append(dsq)
            res.est_err.append(float(np.max(np.linalg.norm(st.est[:, 0] - x0[0], axis=1))))

    def _advance(self, st: _Run, t: float, u: np.ndarray) -> None:
        """One step dt: u saturated at the plant's limit and held (the plant in physics
        sub-steps), then every estimator with its eq. (2) drive at mid-step."""
        sc, dt = self.sc, self.cfg.control_dt_s
        n, d = sc.n_agents, sc.dim
        st.range_filter()  # on the positions at t, where the control step heard them
        max_acc = sc.plant.max_accel_m_s2
        norm = np.linalg.norm(u, axis=1, keepdims=True)
        u = np.where(norm > max_acc, u * (max_acc / np.maximum(norm, 1e-12)), u)
        if st.quad is not None and st.qstate is not None:
            for _ in range(self.substeps):
                st.quad.step(st.qstate, u, self.phys_dt)
            st.p, st.v = st.qstate.pos.copy(), st.qstate.vel.copy()
        else:
            st.p, st.v = double_integrator_step(st.p, st.v, u, dt)
        if st.link is not None:  # delayed, jittered, lost samples (ground/sim/est_link.py)
            step = int(round(t / dt))
            st.link.publish(step, st.est)
            deg, drive = st.link.drive(step, st.drive_m.toarray(), st.b,
                                       self.leader.stacked(t + 0.5 * dt),
                                       self.leader.stacked)
            st.est = self.estimator.step(st.est, deg, drive)
        else:
            mid = propagate(st.est, 0.5 * dt)
            drive = (st.drive_m @ mid.reshape(n, 3 * d)).reshape(n, 3, d)
            drive += st.b[:, None, None] * self.leader.stacked(t + 0.5 * dt)[None]
            st.est = self.estimator.step(st.est, st.deg, drive)
        if not np.all(np.isfinite(st.est)) or not np.all(np.isfinite(st.p)):
            raise SimError(f"{self.name}: state became non-finite at t = {t:.3f} s")

    def _snapshot(self, st: _Run, t: float, label: str, x0: np.ndarray, vw: AssignmentView,
                  hl: tuple[int, ...] = ()) -> None:
        ii, jj = np.nonzero(np.triu(vw.adjacency | vw.adjacency.T))
        st.res.snapshots.append(Snapshot(t, label, st.p.copy(), x0[0].copy(), vw.slot_of.copy(),
                                         tuple(zip(ii.tolist(), jj.tolist(), strict=True)), hl))

    def _finish(self, st: _Run) -> RunResult:
        """The final deltas and slots, the integrals, the filter's statistics."""
        res = st.res
        x0 = self.leader.stacked(st.n_steps * self.cfg.control_dt_s)
        res.final_delta = np.linalg.norm(st.p - x0[0] - self.goals[st.view.slot_of],
                                         axis=1).tolist()
        res.final_slot_of = st.view.slot_of.tolist()
        res.integral_sum_delta_sq = st.int_delta
        res.integral_v = st.int_v
        res.safety = self._pairs.stats()
        pf = self._pairs
        res.min_separation_m, res.min_separation_t_s = pf.closest_m, pf.closest_t_s
        res.min_separation_pair = pf.closest_pair
        if self.sc.n_agents < 2:
            res.min_separation_note = one_follower_note(self.sc.n_agents)
        if st.link is not None:
            spec = st.link.spec
            res.est_link = {"delay_ms": spec.delay_s * 1e3, "jitter_ms": spec.jitter_s * 1e3,
                            "loss": spec.loss, "stale_ms": spec.stale_s * 1e3,
                            "horizon_ms": (None if math.isinf(st.link.horizon_s)
                                           else st.link.horizon_s * 1e3), "seed": spec.seed,
                            "lost": st.link.lost, "stale_uses": st.link.stale_uses}
        if not math.isfinite(st.int_v):
            raise SimError(f"{self.name}: V diverged")
        return res


@dataclass
class _Run:
    """The mutable state of one :meth:`LockstepSim.run`: the true p, v (n, d), the estimates
    est (n, 3, d), the followers' current view with its eq. (2) matrices, the step schedule
    and the running integrals."""

    res: RunResult
    p: np.ndarray
    v: np.ndarray
    est: np.ndarray
    n_steps: int
    use_ga: bool
    comm_range_m: float
    instants: InstantSchedule
    sample_every: int
    snap_steps: dict[int, float]
    quad: Quadrotor | None = None
    qstate: QuadrotorState | None = None
    view: AssignmentView = field(init=False)
    drive_m: sp.csr_matrix = field(init=False)  # a_ij of the followers' view
    deg: np.ndarray = field(init=False)  # (n,) sum_j a_ij + b_i
    b: np.ndarray = field(init=False)  # (n,) b_i
    edges: tuple[np.ndarray, np.ndarray] = field(init=False)  # the view's a_ij = 1 (i, j)
    out_of_range: np.ndarray | None = None  # (E,) bool: edges dropped at the last step
    link: EstLink | None = None  # SimConfig.est_link's model, when one is set
    closest: float = math.inf  # closest pairwise distance of the current step
    int_delta: float = 0.0
    int_v: float = 0.0

    def use_view(self, view: AssignmentView) -> None:
        self.view = view
        ii, jj = np.nonzero(view.adjacency)
        self.edges = (ii, jj)
        self.out_of_range = None
        self._matrices(view.adjacency)
        self.b = view.leader_links.astype(float)

    def _matrices(self, adjacency: np.ndarray) -> None:
        self.drive_m = sp.csr_matrix(adjacency.astype(float))
        self.deg = adjacency.sum(axis=1).astype(int) + self.view.leader_links

    def range_filter(self) -> None:
        """a_ij = 0 for the view's control edges longer than R now (the field follower does
        not hear that neighbour); the matrices are rebuilt only when that set changes."""
        ii, jj = self.edges
        dp = self.p[ii] - self.p[jj]
        out = np.einsum("ij,ij->i", dp, dp) > self.comm_range_m * self.comm_range_m
        if self.out_of_range is None and not out.any():
            return
        if self.out_of_range is not None and np.array_equal(out, self.out_of_range):
            return
        self.out_of_range = out if out.any() else None
        adj = self.view.adjacency.copy()
        adj[ii[out], jj[out]] = 0
        self._matrices(adj)


def hungarian_slots(scenario: Scenario, seed: int | None) -> tuple[int, ...]:
    """Centralised baseline: the assignment minimising sum |p_i(0) - p0(0) - G_k|^2 over
    permutations (Hungarian method, true positions at t = 0)."""
    from scipy.optimize import linear_sum_assignment

    p, _ = scenario.initial_state(scenario.seed if seed is None else seed)
    p0 = LeaderTrajectory.from_config(scenario.leader).state(0.0)[0]
    rel = p - p0
    cost = np.sum((rel[:, None, :] - scenario.goals[None, :, :]) ** 2, axis=-1)
    rows, cols = linear_sum_assignment(cost)
    slot_of = np.empty(scenario.n_agents, dtype=int)
    slot_of[rows] = cols
    return tuple(int(x) for x in slot_of)
