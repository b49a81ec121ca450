"""One follower's per-tick logic, pure: inputs are decoded messages and the vehicle's state
with their receive times; outputs are the acceleration to command and the estimate to
publish. The asyncio process (agent/runtime/main.py) only moves bytes around this.

Each tick (eqs. (2), (5)-(7)):
1. the newest estimate of each control neighbour that is fresh (age <= ``stale_s``), within
   the communication range R of this agent, and the leader's state when this agent's slot is
   leader-linked (b_i = 1) and fresh;
2. the estimator steps with those samples propagated to mid-step, by at most the propagation
   horizon (agent/core/estimator.py);
3. the backstepping control of eq. (7) from the vehicle's own position and velocity;
4. the collision-avoidance filter (agent/core/safety.py) when the scenario's ``[safety]`` is
   enabled: the command changes as little as possible so that no agent heard within R comes
   closer than the separation. Neighbours' positions and velocities are those of their
   newest broadcast (control-rate ``ctl`` or 20 Hz beacon), propagated by the sample's age
   at constant velocity (the margin covers the rest, docs/safety.md), and the vehicles of
   followers whose process went are obstacles on their predicted paths (:meth:`park`);
   agent/collision_picture.py gathers both.

Before the mission clock runs (leader ``running`` false) the follower commands zero
acceleration (hover / hold velocity) and does not estimate; at the first running leader
sample it initialises its estimate per the scenario (``estimator_init``).

Control neighbours and the leader link come from the slot view (agent/core/slots.py), which
starts from the initial assignment and learns every accepted broadcast's claim (a higher
epoch wins); the swap protocol's state machine shares it (agent/runtime/swapper.py), so a
committed swap and the claims learnt from its decision messages show here at once. What
arrives from the network is validated here too: unknown agent ids, our own id from another
process (duplicate id), senders beyond R, non-finite values — each counted in ``faults``
and dropped.

The estimate failsafe (agent/estimate_watch.py, issue 12): ``watch`` gets, every tick,
whether eq. (2) had a fresh sample and how far its samples' mean lies from our estimate;
while it holds (``watch.flies`` false: the process brakes the vehicle to rest), eq. (2) also
uses control neighbours' samples from beyond R, which are otherwise dropped. That is the
re-join path: a follower whose estimate drifted and whose vehicle followed it out of range
would, with range filtering alone, never hear its neighbours again. Range still decides
everything else (the swap protocol's view, ``hears``, the collision filter).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent import collision_picture as cp
from agent.core import scalar
from agent.core.estimator import propagation_horizon_s
from agent.core.leader import LeaderTrajectory
from agent.core.lost_vehicle import LostVehicle
from agent.core.safety import Obstacle, SafetyParams, filter_accel
from agent.core.slots import SlotGraph, SlotView
from agent.estimate_watch import EstimateWatch
from agent.leader_path import HOPS_FRESH_US, LEADER_HEARD_US, leader_hops
from gscommon.binding import max_ahead_us
from gscommon.scenario import Scenario
from gscommon.wire import Estimate, LeaderState

# the leader path's constants are re-exported (agent/leader_path.py)
__all__ = ["CLAIM_RESTORE_S", "HOPS_FRESH_US", "LEADER_HEARD_US", "FollowerCore",
           "NeighbourSample", "TickResult"]

# how long an agent's own broadcasts may contradict the claim a view holds for it before the
# view takes the broadcast one back (FollowerCore._learn_claim): above the field protocol's
# settle time (ack_timeout_s 1.5 + FIELD_LOCK_TTL_S 0.6 = 2.1 s), within which a partner that
# missed its COMMIT learns it (late commit), so no transaction that can still resolve is undone
CLAIM_RESTORE_S = 3.0
CLAIM_RESTORE_US = int(CLAIM_RESTORE_S * 1e6)


@dataclass
class NeighbourSample:
    """A neighbour's newest broadcast and when it arrived (our wall clock, us)."""

    msg: Estimate
    rx_us: int

    def est(self, dim: int) -> np.ndarray:
        """Its estimate as a (3, d) array."""
        return np.asarray(self.msg.est).reshape(3, dim)


@dataclass(frozen=True)
class TickResult:
    u: np.ndarray  # (d,) [m/s^2] paper frame; zeros before the mission runs
    running: bool
    e1: np.ndarray
    e2: np.ndarray
    neighbours_used: tuple[int, ...]
    leader_used: bool
    e1_norm: float = 0.0  # |e1| [m]
    e2_norm: float = 0.0  # |e2| [m/s]
    safety_active: bool = False  # the collision filter changed u this tick
    correction_m_s2: float = 0.0  # |u - u_nominal|
    closest_m: float = math.inf  # nearest neighbour heard (propagated) [m]
    closest_agent: int = 0  # its id (0: none)


@dataclass
class FollowerCore:
    """One follower's estimator state and slot view (``slots``: its own claim, starting in
    slot agent_id - 1 at epoch 0, and what it has learnt). The per-tick arithmetic runs on plain
    floats (agent/core/scalar.py, tested against the numpy core): one agent's 3-vectors are
    too small for numpy to pay off. ``est`` is the (3, d) array view of that state."""

    scenario: Scenario
    agent_id: int  # 1-based
    control_dt_s: float
    stale_s: float = 0.05
    latest: dict[int, NeighbourSample] = field(default_factory=dict)
    faults: Counter[str] = field(default_factory=Counter)
    leader: LeaderState | None = None
    mission_t_s: float = 0.0
    safety: bool | None = None  # the collision filter; None: the scenario's [safety] enabled
    # the estimate failsafe (agent/estimate_watch.py): hold when eq. (2) starves or disagrees
    estimate_failsafe: bool = True
    slots: SlotView = field(init=False)
    watch: EstimateWatch = field(init=False)

    def __post_init__(self) -> None:
        sc = self.scenario
        if not 1 <= self.agent_id <= sc.n_agents:
            raise ValueError(f"agent id {self.agent_id} not in 1..{sc.n_agents} of {sc.name}")
        self.slots = SlotView.initial(SlotGraph.of(sc), self.agent_id - 1)
        self._goals = tuple(tuple(float(a) for a in g) for g in sc.goals)
        self._k1, self._k2 = float(sc.control.k1), float(sc.control.k2)
        self._dim = sc.dim
        self._n = sc.n_agents
        self._zoh = scalar.ZohStep(sc.control.gamma, self.control_dt_s)
        self._horizon_s = propagation_horizon_s(self.control_dt_s)
        self._trajectory = LeaderTrajectory.from_config(sc.leader)
        self._plan = scalar.PlanState(self._trajectory)  # its [p0; v0; u0] (3 d) at a time
        self._r2 = sc.assignment.comm_range_m ** 2
        self._own_p: tuple[float, ...] = (0.0,) * sc.dim
        self._x: list[float] | None = None  # estimator state x_i (3 d), eq. (2)
        # the wall time [us] _x refers to: eq. (2) is integrated over the time that passed,
        # not one period per tick (see tick)
        self._x_us: int | None = None
        self._last_used: tuple[list[int], bool] = ([], False)
        # the initial estimate (estimator_init): what the estimator starts from when the
        # mission clock starts, and what this agent broadcasts before that, so that no
        # neighbour's eq. (2) is driven by a placeholder in the first ticks of the mission
        x0 = (self._trajectory.stacked(0.0) if sc.control.estimator_init == "leader"
              else np.zeros((3, sc.dim)))
        self._x0 = tuple(float(a) for a in np.asarray(x0, dtype=float).ravel())
        self._est_arr: np.ndarray | None = None
        self._nbrs: tuple[int, ...] = ()  # neighbours() of slot view version _nbrs_version
        self._nbrs_version = -1
        self._h_us = int(round(self.control_dt_s * 1e6))
        # more than two periods ahead of the receiver's clock is "from the future": the
        # estimator's sample-age rule (tick: age < -2 h), applied before the reordering check,
        # with 20 ms of slack: our tick reads the clock before it polls, and a loaded field
        # run saw 2 samples in ~5,000 arrive 2-3 periods "ahead" (the tick had lost the GIL
        # between the two); the tick itself still skips such a sample until it is due
        self._ahead_us = max_ahead_us(self.control_dt_s)  # gscommon/binding.py
        self._zero = np.zeros(sc.dim)
        self._zero.setflags(write=False)
        self._beyond: dict[int, int] = {}  # agent -> stamp of its newest sample beyond R
        # control neighbour -> its newest sample from beyond R: eq. (2) uses it only while
        # the estimate failsafe holds (the re-join path, see tick); nothing else sees it
        self._far: dict[int, NeighbourSample] = {}
        self.watch = EstimateWatch(0.5 * sc.assignment.comm_range_m)
        self._fed = False  # the last estimator step used a fresh sample
        self._disagree_m = 0.0  # and the disagreement of its samples with our estimate
        # agent -> the predicted motion of the vehicle of a follower whose process went
        # (park()): it flies on, then PX4's offboard-loss failsafe brakes it into a hold
        self.parked: dict[int, tuple[LostVehicle, ...]] = {}
        # agent -> receive time [us] of the first of its own broadcasts that contradicts the
        # claim our view holds for it (see _learn_claim)
        self._contra_us: dict[int, int] = {}
        self._leader_rx_us: int | None = None  # arrival of the newest leader sample
        self._hops = (-1, -1)  # (now_us, leader_hops) of the last call: the tick's two
        on = sc.safety.enabled if self.safety is None else self.safety
        self.safety = on
        self._safety = SafetyParams.from_scenario(sc) if on else None
        self._park = cp.ParkModel(self._goals, self._k1, self._k2, sc.dim, self._h_us,
                                  self._plan, sc.safety.response_lag_s, self.JOIN_LATE_S,
                                  self.PARK_DRIFT_S, self.PARK_MAX_ACCEL)

    # ------------------------------------------------------------------ state
    @property
    def est(self) -> np.ndarray | None:
        """The leader estimate (p_hat0, v_hat0, u_hat0) as a read-only (3, d) array."""
        if self._x is None:
            return None
        if self._est_arr is None:
            arr = np.array(self._x).reshape(3, self._dim)
            arr.setflags(write=False)
            self._est_arr = arr
        return self._est_arr

    @est.setter
    def est(self, value: np.ndarray | None) -> None:
        self._x_us = None  # a set estimate refers to the next tick's time
        if value is None:
            self._x = None
        else:
            arr = np.asarray(value, dtype=float)
            if arr.shape != (3, self._dim):
                raise ValueError(f"est: expected shape (3, {self._dim}), found {arr.shape}")
            self._x = [float(a) for a in arr.ravel()]
        self._est_arr = None

    @property
    def est_flat(self) -> list[float] | None:
        """The estimate flattened row-major (3 d), the wire's layout. Do not modify."""
        return self._x

    # ------------------------------------------------------------------ slot view
    @property
    def slot(self) -> int:
        """Our slot (0-based)."""
        return self.slots.slot

    @property
    def epoch(self) -> int:
        return self.slots.epoch

    @property
    def leader_linked(self) -> bool:
        """b_i: whether our slot is leader-linked."""
        return self.slots.leader_linked()

    def neighbours(self) -> tuple[int, ...]:
        """Agent ids holding the slots adjacent to ours in the slot view (our control
        neighbours N_bar_i), ascending; :meth:`tick` uses those whose sample is fresh."""
        sv = self.slots
        if sv.version != self._nbrs_version:
            self._nbrs = tuple(sorted(j + 1 for j in sv.neighbours()))
            self._nbrs_version = sv.version
        return self._nbrs

    # ------------------------------------------------------------------ inputs
    def on_estimate(self, msg: Estimate, rx_us: int) -> bool:
        """Validate and keep a neighbour's broadcast; False (and a fault count) if dropped."""
        agent = msg.agent
        if not 1 <= agent <= self._n or not 0 <= msg.slot < self._n:
            self.faults["unknown_agent"] += 1
            return False
        p = msg.p
        own = self._own_p
        if len(p) != self._dim:
            self.faults["wrong_dimension"] += 1
            return False
        if agent == self.agent_id:  # transports do not echo our own: another process
            self.faults["duplicate_id"] += 1
            return False
        if not math.isfinite(sum(p) + sum(msg.v)):  # the decoder refuses them; in-process too
            self.faults["non_finite"] += 1
            return False
        d0, d1 = p[0] - own[0], p[1] - own[1]
        r2 = d0 * d0 + d1 * d1
        if self._dim == 3:
            d2 = p[2] - own[2]
            r2 += d2 * d2
        if r2 > self._r2:
            self.faults["out_of_range"] += 1
            # beyond R now: its last sample from within R must not stand in for it (the
            # safety filter would hold a ghost there)
            if (prev := self.latest.get(agent)) is not None and msg.t_us > prev.msg.t_us:
                self._beyond[agent] = msg.t_us
            far = self._far.get(agent)
            if (agent in self.neighbours() and msg.t_us - rx_us <= self._ahead_us
                    and (far is None or msg.t_us > far.msg.t_us)):
                self._far[agent] = NeighbourSample(msg, rx_us)
            return False
        if not self._admissible(agent, msg, rx_us):
            return False
        self._learn_claim(agent, msg, rx_us)
        self.latest[agent] = NeighbourSample(msg, rx_us)
        if self.parked:
            self.parked.pop(agent, None)  # it flies again (a restart): its samples say where
        return True

    def _learn_claim(self, agent: int, msg: Estimate, rx_us: int) -> None:
        """Learn the claim an agent broadcasts of itself; an agent's own broadcast is the
        authority on its own claim. A view can hold a newer claim of ``agent`` than it
        broadcasts only because a decision (a COMMIT, a member's copy) taught it first, and
        the agent adopts it within a message delay, or within the protocol's settle time when
        it missed the COMMIT (ack timeout + lock TTL, 2.1 s in the field). A contradiction that
        outlasts :data:`CLAIM_RESTORE_S` is no transaction of that agent's: a forged COMMIT
        (an insider speaking for its partner), a lost one that was never resolved. The view
        takes the broadcast claim back (counted ``claim_restored``) instead of believing for
        good that the agent holds a slot it does not fly to, which left its real partner
        beaten and refused ("occupied") by everyone else, for the rest of the run."""
        a = agent - 1
        self.slots.learn(a, msg.slot, msg.epoch)
        cur = self.slots.claim(a)
        if cur is None or cur == (msg.slot, msg.epoch):
            self._contra_us.pop(agent, None)
            return
        since = self._contra_us.setdefault(agent, rx_us)
        if rx_us - since >= CLAIM_RESTORE_US:
            self.slots.restore(a, msg.slot, msg.epoch)
            self.faults["claim_restored"] += 1
            del self._contra_us[agent]

    def _admissible(self, agent: int, msg: Estimate, rx_us: int) -> bool:
        """Not from our future, not older than the newest kept, not an epoch jump (each
        dropped one counted)."""
        if msg.t_us - rx_us > self._ahead_us:
            # stamped more than two periods ahead of our clock (a skewed clock or a forgery):
            # the estimator would discard it anyway, and kept as the newest it would make
            # every later real sample of this agent look reordered
            self.faults["future"] += 1
            return False
        prev = self.latest.get(agent)
        if prev is not None and msg.t_us <= prev.msg.t_us:
            if msg.t_us < prev.msg.t_us:  # equal: the same broadcast on its second key
                self.faults["reordered"] += 1
            return False
        if not self.slots.admits(agent - 1, msg.epoch):
            # an epoch further above every other claim than the protocol can explain
            # (agent/core/slots.py, epoch bound): a forgery or a broken peer
            self.faults["epoch_jump"] += 1
            return False
        return True

    def park(self, agent: int, now_us: int | None = None) -> bool:
        """``agent``'s process went (its liveliness token, seen at ``now_us``; None: at its
        last sample's arrival): drop its samples, but keep its vehicle as an obstacle for the
        collision filter, for as long as nothing newer is heard of it (a restart's samples
        say where it is; docs/safety.md "Dead vehicles"): it flies on, then its flight
        controller's offboard-loss failsafe brakes it into a hold (the paths of
        ``collision_picture.ParkModel``), typically on the goal a vacancy repair sends
        someone else to (measured: without this a refill flew into the dead agent's hovering
        vehicle, 0.012 m). True if it had a sample."""
        smp = self.latest.pop(agent, None)
        if smp is None:
            return False
        if self._beyond.get(agent, -1) > smp.msg.t_us:  # known to have left our range
            return True
        lost_us = smp.rx_us if now_us is None else max(now_us, smp.rx_us)
        self.parked[agent] = self._park.paths(smp.msg, lost_us, self.slots.claim(agent - 1),
                                              self.leader)
        return True

    def on_leader(self, msg: LeaderState, rx_us: int) -> bool:
        if len(msg.p) != self._dim:
            self.faults["wrong_dimension"] += 1
            return False
        if msg.stamp_us - rx_us > self._ahead_us:  # sampled in our future: as for estimates
            self.faults["future"] += 1
            return False
        if self.leader is not None and msg.t_us < self.leader.t_us and msg.running:
            self.faults["reordered"] += 1
            return False
        self.leader = msg
        self._leader_rx_us = rx_us
        return True

    def leader_hops(self, now_us: int) -> int:
        """Hops from this agent to the leader through the control graph's estimates, -1 for
        no path (agent/leader_path.py; docs/swap-protocol.md, "Partitions and the leader
        path"). Counted once per ``now_us``: the placement and the broadcast of one tick."""
        if self._hops[0] == now_us:
            return self._hops[1]
        out = leader_hops(now_us, self.leader_linked, self._leader_rx_us, self.neighbours(),
                          self.latest, self._n)
        self._hops = (now_us, out)
        return out

    # ------------------------------------------------------------------ tick
    def tick(self, now_us: int, p: np.ndarray | tuple[float, ...],
             v: np.ndarray | tuple[float, ...]) -> TickResult:
        """One control period. ``p``, ``v`` (d,) the vehicle's state in the paper frame
        (arrays or float tuples)."""
        d = self._dim
        pt = tuple(p.tolist()) if isinstance(p, np.ndarray) else tuple(p)
        vt = tuple(v.tolist()) if isinstance(v, np.ndarray) else tuple(v)
        self._own_p = pt
        ld = self.leader
        if ld is None or not ld.running:
            zero = self._zero
            return TickResult(zero, False, zero, zero, (), False)
        self.mission_t_s = ld.t_us * 1e-6 + max(0.0, (now_us - ld.stamp_us) * 1e-6)
        x = self._x
        if x is None:
            x = self._x = self._first_estimate(ld, now_us)
            self._est_arr = None
        h_us = self._h_us
        t_x = now_us if self._x_us is None else self._x_us
        # eq. (2) is integrated over the wall time that passed, in steps of h: the tick after
        # a stall (a starved CPU, measured: 20-27 skipped bursts of ticks per agent in 8 s
        # on a loaded 2-core machine) catches up by several steps, a tick that came early
        # (the burst after a stall) takes none. One step per tick, as before, made such an
        # agent's estimate fall behind the leader by the time it lost (0.1-0.3 m at the
        # leader's 0.2 m/s, and a formation that did not converge); the simulator's ticks
        # are exact, so it takes one step per tick either way.
        n = (now_us + h_us - t_x + h_us // 2) // h_us
        if n > self.MAX_CATCHUP_STEPS:  # asleep for longer: the time beyond is not integrated
            self.faults["estimator_gap"] += 1
            t_x = now_us + h_us - self.MAX_CATCHUP_STEPS * h_us
            n = self.MAX_CATCHUP_STEPS
        used, leader_used = self._last_used  # a tick without a step reports the last one's
        stepped = n > 0
        for _ in range(n - 1):  # catch up to this instant before the controller reads x
            x, used, leader_used = self._estimator_step(x, t_x, now_us, ld)
            t_x += h_us
        # eqs. (5)-(7) from the estimate of this instant, then the estimator step
        u, e1, e2 = scalar.backstepping(pt, vt, x, self._goals[self.slot], self._k1, self._k2,
                                        d)
        new_x = x
        if n > 0:
            new_x, used, leader_used = self._estimator_step(x, t_x, now_us, ld)
            t_x += h_us
        # finite iff the sum is (NaN and inf propagate; no overflow at these magnitudes)
        if not math.isfinite(sum(new_x) + sum(u)):
            self.faults["non_finite_state"] += 1
            zero = self._zero
            return TickResult(zero, True, zero, zero, tuple(used), leader_used)
        self._x = new_x
        self._x_us = t_x
        self._last_used = (used, leader_used)
        if stepped and self.estimate_failsafe:
            self.watch.update(now_us * 1e-6, self._fed, self._disagree_m)
        self._est_arr = None
        active, corr, closest_m, closest = False, 0.0, math.inf, 0
        cmd: Sequence[float] = u
        if self._safety is not None:
            cmd, active, corr, closest_m, closest = self._filter(now_us, pt, vt, u)
        return TickResult(np.array(cmd), True, np.array(e1), np.array(e2), tuple(used),
                          leader_used, math.sqrt(sum(a * a for a in e1)),
                          math.sqrt(sum(a * a for a in e2)), active, corr, closest_m, closest)

    # the longest stall eq. (2) catches up on (0.5 s at 100 Hz): after a longer one every
    # sample is stale anyway, and the estimate only extrapolates
    MAX_CATCHUP_STEPS = 50

    def _estimator_step(self, x: list[float], t_x: int, now_us: int, ld: LeaderState
                        ) -> tuple[list[float], list[int], bool]:
        """One step of eq. (2) from ``x`` = x(t_x) to x(t_x + h): the drive
        D_i = sum_j a_ij x_j + b_i x_0, each sample propagated to mid-step (t_x + h / 2),
        a_ij = 0 for a missing sample or one stale at ``now_us``."""
        d = self._dim
        h = self.control_dt_s
        mid_us = t_x + self._h_us // 2
        drive = [0.0] * (3 * d)
        deg = 0
        used: list[int] = []
        latest = self.latest
        far = self._far if self.watch.holding else None  # the re-join path (module doc)
        stale, ahead, cap = self.stale_s, -2.0 * h, self._horizon_s
        plan_mid: list[float] | None = None  # the planned leader at mid-step, when needed
        for agent in self.neighbours():
            smp = latest.get(agent)
            if far and (f := far.get(agent)) is not None and (smp is None
                                                              or f.msg.t_us > smp.msg.t_us):
                smp = f
            if smp is None:
                continue
            age = (now_us - smp.msg.t_us) * 1e-6  # < 0 if it arrived within its own step
            if age > stale or age < ahead:  # stale, or from a clock far ahead
                continue
            # its own model for at most the horizon (estimator.propagation_horizon_s: beyond
            # it the prediction costs eq. (2) its delay margin), the rest of its age with the
            # mission plan's leader motion (exogenous: no loop gain, no bias)
            a_mid = (mid_us - smp.msg.t_us) * 1e-6
            if a_mid <= cap:
                scalar.propagate_add(drive, smp.msg.est, a_mid, d)
            else:
                scalar.propagate_add(drive, smp.msg.est, cap, d)
                tm = ld.t_us * 1e-6 + (mid_us - ld.stamp_us) * 1e-6  # mission time of mid
                if plan_mid is None:
                    plan_mid = self._plan(tm)
                before = self._plan(tm - (a_mid - cap))
                for k in range(3 * d):
                    drive[k] += plan_mid[k] - before[k]
            deg += 1
            used.append(agent)
        leader_used = False
        if self.slots.leader_linked():
            if (now_us - ld.stamp_us) * 1e-6 <= stale:
                scalar.propagate_add(drive, ld.p + ld.v + ld.u,
                                     max(0.0, (mid_us - ld.stamp_us) * 1e-6), d)
                deg += 1
                leader_used = True
        self._fed = deg > 0
        if deg and self.estimate_failsafe:
            x = self._consistency(x, deg, drive)
        return self._zoh.step(x, deg, drive, d), used, leader_used

    def _consistency(self, x: list[float], deg: int, drive: list[float]) -> list[float]:
        """The estimate failsafe's input: |p_hat_i - mean of the fresh samples' p_hat| at
        mid-step (drive / deg). Once after a failsafe hold began, x is re-initialised from
        that mean (agent/estimate_watch.py), propagated back to the step's start."""
        d, hh = self._dim, 0.5 * self.control_dt_s
        inv = 1.0 / deg
        if self.watch.holding and self.watch.take_reinit():
            x = [a * inv for a in drive]
            for k in range(d):  # mid-step -> start of the step: p - v h/2 + u h^2/8, v - u h/2
                p, v, u = x[k], x[d + k], x[2 * d + k]
                x[k], x[d + k] = p - v * hh + 0.5 * u * hh * hh, v - u * hh
            self.faults["estimate_reinit"] += 1
        dis2 = 0.0
        for k in range(d):
            own = x[k] + x[d + k] * hh + 0.5 * x[2 * d + k] * hh * hh
            e = own - drive[k] * inv
            dis2 += e * e
        self._disagree_m = math.sqrt(dis2)
        return x

    # the dead-vehicle model's (agent/collision_picture.py), read when the core is made
    PARK_DRIFT_S = cp.PARK_DRIFT_S  # PX4's COM_OF_LOSS_T default
    PARK_MAX_ACCEL = cp.PARK_MAX_ACCEL
    JOIN_LATE_S = 1.0  # a follower whose first running tick comes later joined mid-mission

    def _first_estimate(self, ld: LeaderState, now_us: int) -> list[float]:
        """x_i when the estimator starts: the scenario's ``estimator_init`` at the mission
        start; a follower started mid-mission (a restart) starts from the leader's newest
        state, propagated to now, rather than from the trajectory at t = 0 or from zero, so
        that its first broadcasts do not pull its neighbours' estimates away (a choice:
        the paper has every agent start at t = 0)."""
        if self.mission_t_s < self.JOIN_LATE_S:
            return list(self._x0)
        out = [0.0] * (3 * self._dim)
        age = max(0.0, (now_us - ld.stamp_us) * 1e-6)
        scalar.propagate_add(out, ld.p + ld.v + ld.u, age, self._dim)
        return out

    # what the collision filter sees of the heard vehicles (agent/collision_picture.py)
    SAFETY_MAX_AGE_S = cp.SAFETY_MAX_AGE_S
    SAFETY_PROPAGATE_S = cp.SAFETY_PROPAGATE_S

    def _filter(self, now_us: int, p: tuple[float, ...], v: tuple[float, ...],
                u: list[float]) -> tuple[Sequence[float], bool, float, float, int]:
        prm = self._safety
        assert prm is not None
        ps, vs, ids = cp.heard_vehicles(self.latest, self._beyond, now_us, self._h_us,
                                        self._dim, self.SAFETY_MAX_AGE_S,
                                        self.SAFETY_PROPAGATE_S)
        obs: list[Obstacle] = []
        if self.parked:
            obs, ob_ids = cp.parked_obstacles(self.parked, now_us * 1e-6)
            ids += ob_ids
        if not ps and not obs:
            return u, False, 0.0, math.inf, 0
        res = filter_accel(u, p, v, ps, vs, prm, obs)
        closest = ids[res.closest] if res.closest >= 0 else 0
        return res.u, res.active, res.correction_m_s2, res.closest_m, closest

    def estimate_fields(self, now_us: int, p: np.ndarray | tuple[float, ...],
                        v: np.ndarray | tuple[float, ...], hears: tuple[int, ...] = (),
                        lock: tuple[int, int] | None = None,
                        u: tuple[float, ...] = ()) -> tuple[Any, ...]:
        """The fields of :meth:`estimate_message`, in ``Estimate``'s order (for
        ``gscommon.wire.encode_estimate``, which skips building the message); ``hops`` is
        :meth:`leader_hops` now."""
        x = self._x
        # x refers to _x_us (about now + h after a tick); before the first tick, to now
        stamp = (self._x_us if self._x_us is not None else now_us) if x is not None else now_us
        pt = tuple(p.tolist()) if isinstance(p, np.ndarray) else tuple(map(float, p))
        vt = tuple(v.tolist()) if isinstance(v, np.ndarray) else tuple(map(float, v))
        return (self.agent_id, self.slot, self.epoch, stamp, pt, vt,
                tuple(x) if x is not None else self._x0, hears, lock, u,
                self.leader_hops(now_us))

    def estimate_message(self, now_us: int, p: np.ndarray | tuple[float, ...],
                         v: np.ndarray | tuple[float, ...], hears: tuple[int, ...] = (),
                         lock: tuple[int, int] | None = None) -> Estimate:
        """The broadcast of this tick, after :meth:`tick`: the estimate then holds x(t + h), so
        it is stamped ``now_us + h`` (receivers propagate it by their own clock from there)."""
        return Estimate(*self.estimate_fields(now_us, p, v, hears, lock))

    def hears(self, now_us: int) -> tuple[int, ...]:
        """Agents heard within R and fresh: this agent's communication neighbours N_i."""
        lim = now_us - max(self.stale_s, 0.2) * 1e6
        return tuple(sorted(a for a, s in self.latest.items() if s.msg.t_us >= lim))

    def estimation_error(self) -> float:
        """|p_hat0 - p0| when the leader's state is known here (leader-linked), else -1."""
        x = self._x
        if x is None or self.leader is None or not self.leader_linked:
            return -1.0
        p0 = self.leader.p
        err = math.sqrt(sum((a - b) ** 2 for a, b in zip(x[: len(p0)], p0, strict=True)))
        return err if math.isfinite(err) else -1.0
