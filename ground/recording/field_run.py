"""A field recording as the simulator's :class:`~ground.sim.engine.RunResult` (name "field"),
so ``write_figures`` and ``summary_dict`` of ``goalswap sim`` work on it unchanged.

How the series are reconstructed (docs/recording.md says the same for users):

* **Mission clock.** The leader stamps each sample with the mission clock ``t_us`` and the
  wall clock ``stamp_us``; their difference is constant while the mission runs (both come
  from one host's clocks). ``offset = median(stamp - t)`` maps any wall time w to mission time
  ``w - offset``. Only the mission (t > 0) is reconstructed.
* **V(t), eq. (8), from the per-tick estimates** (``ctl/<id>``, every control tick). A
  broadcast stamped s carries the state p, v sampled at the tick s - h (h = the agent's
  control period, the median spacing of its stamps) and the estimate *after* the tick,
  valid at s (agent/follower.py). The tick at s - h controlled with the estimate of the
  previous broadcast; so V_i at tick k is eq. (5)/(8) (agent/core/control.py
  ``error_surfaces``, the function the simulator uses) of p_k, v_k, the goal of slot_k and
  the previous broadcast's estimate propagated by its own model from its stamp to the tick
  (a no-op up to tick jitter, the gap when broadcasts were lost); the first tick uses the
  scenario's initial estimate. Each agent's V_i lives on its own ticks; V on the uniform
  grid (``dt_s``, default 0.01 s, from t = 0) is the sum over agents of V_i linearly
  interpolated at the grid times (held constant outside an agent's first/last tick).
* **delta_i = p_i - p0 - G[slot_i]**, with p_i from ground truth (``truth/<id>``, plant
  clock mapped to wall time by the lowest observed receive latency, i.e. ``min(rx - t)``)
  linearly interpolated, or from the estimates' p where an agent has no truth; p0 is the
  recorded leader interpolated; slot_i is the slot of the agent's latest tick (step).
* **est_err**: max over agents of |p_hat0_i - p0| at the grid times (as the simulator).
* **Swaps** are the initiators' ``swap`` events (one per committed transaction, mission time
  ``t``); V(tau^-) and V(tau) are evaluated at tau with the pair's old and new goals, the
  other agents' V_j interpolated, as the simulator records ``V_before``/``V_after``.
  Snapshots at each swap (tau^- and tau) and at the scenario's ``snapshot_t_s``: positions
  as for delta, control-graph edges = the scenario's slot graph mapped through slot_of.
* The grid ends at the last leader sample or, if earlier, the end of flight: the earliest
  last tick among the agents that stopped together at the end (within 1 s of the last);
  an agent that died earlier is held at its last V_i and its vehicle's true position.
* Integrals use the simulator's rule: sum over grid samples k >= 1 of x_k * dt.
* **Separation** (``min_distance``, ``min_separation_*``): the closest pair of the positions
  used for delta (truth, else the estimates' p) at each grid time. **Contacts** are the
  plant's ``contact`` events (``events/plant``) with their mission time ``t_s`` from the
  event's wall stamp; **safety** counts the agents' ``safety_start`` events and sums their
  ``safety_end`` durations (an intervention still open at the end is counted, its time not).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.core.control import error_surfaces, lyapunov_v, lyapunov_v_i
from agent.core.estimator import propagate
from agent.core.leader import LeaderTrajectory
from agent.core.safety import closest_pairs
from ground.recording.reader import EstimateSeries, Recording, RecordingError
from ground.sim.engine import RunResult, Snapshot, one_follower_note
from gscommon.kinds import EventKind
from gscommon.scenario import Scenario
from gscommon.truth import CONTACT_EVENT  # the plant's, on events/plant

__all__ = ["AgentTrack", "FieldData", "assignment_on", "closest_pairs", "field_auction",
           "field_contacts", "field_data", "field_run", "field_safety"]

SWAP_EVENT = EventKind.SWAP  # agent/runtime/swapper.py: the initiator's Committed
SAFETY_START, SAFETY_END = EventKind.SAFETY_START, EventKind.SAFETY_END  # collision filter
_MAX_SNAPSHOTS = 40  # as the simulator


@dataclass(frozen=True)
class AgentTrack:
    """One agent on its own control ticks during the mission (m ticks)."""

    agent: int
    tau_s: np.ndarray  # (m,) mission time of the tick [s]
    p: np.ndarray  # (m, d) [m]
    v: np.ndarray  # (m, d) [m/s]
    est_used: np.ndarray  # (m, 3, d) the estimate the tick controlled with
    slot: np.ndarray  # (m,) 0-based
    v_i: np.ndarray  # (m,) V_i, eq. (8)
    est_tau_s: np.ndarray  # (m,) mission time the broadcast estimate is valid at
    p_hat0: np.ndarray  # (m, d) p_hat0 valid at est_tau_s
    control_dt_s: float


@dataclass(frozen=True)
class FieldData:
    """Everything reconstructed from a recording, before resampling (n agents, dim d)."""

    sc: Scenario
    offset_s: float  # wall clock - mission clock [s]
    t_end_s: float  # last mission time covered by the leader and the agents
    leader_t_s: np.ndarray  # (L,) mission time, increasing
    leader_p: np.ndarray  # (L, d)
    tracks: tuple[AgentTrack, ...]  # agent index order (agent i at index i - 1)
    truth: tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, ...]  # (tau, pos, vel)
    # mission time from which every agent is in the recording: 0 unless the recorder
    # started after the mission did (more than LATE_START_S into it)
    t_start_s: float = 0.0

    @property
    def late(self) -> bool:
        """The recording starts after the mission did (:data:`LATE_START_S`)."""
        return self.t_start_s > 0.0

    @property
    def control_dt_s(self) -> float:
        """The agents' control period: the scenario's when the measured one is within 5 %
        of it (stamps carry tick jitter), else the measured median."""
        measured = float(np.median([tr.control_dt_s for tr in self.tracks]))
        nominal = 1.0 / self.sc.control.rate_hz
        return nominal if abs(measured - nominal) <= 0.05 * nominal else measured

    @property
    def delta_source(self) -> str:
        have = sum(t is not None for t in self.truth)
        return "truth" if have == len(self.truth) else "estimates" if have == 0 else "mixed"

    def p0(self, t: np.ndarray) -> np.ndarray:
        """Leader position (m, d) at mission times ``t`` (m,)."""
        return _interp_rows(t, self.leader_t_s, self.leader_p)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """(n, m, d) positions at times ``t`` (m,): truth, else the estimates' p."""
        out = []
        for tr, tru in zip(self.tracks, self.truth, strict=True):
            if tru is not None:
                out.append(_interp_rows(t, tru[0], tru[1]))
            else:
                out.append(_interp_rows(t, tr.tau_s, tr.p))
        return np.stack(out)

    def velocities(self, t: np.ndarray) -> np.ndarray:
        out = []
        for tr, tru in zip(self.tracks, self.truth, strict=True):
            if tru is not None:
                out.append(_interp_rows(t, tru[0], tru[2]))
            else:
                out.append(_interp_rows(t, tr.tau_s, tr.v))
        return np.stack(out)

    def slots(self, t: np.ndarray) -> np.ndarray:
        """(n, m) 0-based slot of each agent's latest tick at or before ``t``."""
        rows = []
        for tr in self.tracks:
            idx = np.clip(np.searchsorted(tr.tau_s, t, side="right") - 1, 0, None)
            rows.append(tr.slot[idx])
        return np.stack(rows)


def _interp_rows(t: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation of the rows of ``fp`` (k, ...) sampled at ``xp`` (k,) to ``t``
    (m,) -> (m, ...); held constant outside [xp[0], xp[-1]]."""
    flat = fp.reshape(len(xp), -1)
    cols = [np.interp(t, xp, flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, axis=-1).reshape((len(t), *fp.shape[1:]))


def _mission_offset(rec: Recording) -> tuple[float, np.ndarray, np.ndarray]:
    ld = rec.leader
    if ld is None or len(ld.t_s) == 0:
        raise RecordingError(f"{rec.path}: no leader state recorded (key leader/state): "
                             "was the leader on this swarm?")
    run = ld.running
    if run.sum() < 2:
        raise RecordingError(f"{rec.path}: the leader's mission clock never ran in this "
                             "recording (all leader samples have running = false)")
    offset = float(np.median(ld.stamp_s[run] - ld.t_s[run]))
    t, idx = np.unique(ld.t_s[run], return_index=True)
    return offset, t, ld.p[run][idx]


LATE_START_S = 0.5  # a recording whose agents start later than this joined mid-mission


def _track(es: EstimateSeries, sc: Scenario, offset_s: float) -> AgentTrack | None:
    d = sc.dim
    if es.p.shape[1] != d:
        raise RecordingError(f"agent {es.agent}: estimates are {es.p.shape[1]}-D, the "
                             f"scenario {sc.name} is {d}-D: wrong scenario for this recording?")
    if len(es.stamp_s) < 3:
        return None
    h = float(np.median(np.diff(es.stamp_s)))
    if not 0 < h < 1.0:
        h = 1.0 / sc.control.rate_hz
    est_tau = es.stamp_s - offset_s  # mission time the estimate is valid at
    tau = est_tau - h  # mission time of the tick that produced the broadcast
    keep = np.flatnonzero(tau > 0.0)
    if len(keep) < 2:
        return None
    if np.any(es.slot[keep] >= sc.n_agents):
        raise RecordingError(f"agent {es.agent}: slot {int(es.slot[keep].max()) + 1} beyond "
                             f"the scenario's {sc.n_agents} slots: wrong scenario?")
    if sc.control.estimator_init == "leader":
        init = LeaderTrajectory.from_config(sc.leader).stacked(0.0)
    else:
        init = np.zeros((3, d))
    prev = keep - 1
    prev_ok = (prev >= 0) & (tau[np.maximum(prev, 0)] > 0.0)
    # a tick without its previous broadcast in the recording controlled with an estimate
    # the recording does not hold: the scenario's initial one at the mission start, else
    # unknown (a recorder that joined mid-mission) -- such ticks are left out
    known = prev_ok | (tau[keep] <= LATE_START_S)
    keep, prev, prev_ok = keep[known], prev[known], prev_ok[known]
    if len(keep) < 2:
        return None
    prev_c = np.maximum(prev, 0)
    gap = tau[keep] - est_tau[prev_c]
    used = np.where(prev_ok[:, None, None],
                    propagate(es.est[prev_c], np.where(prev_ok, gap, 0.0)),
                    init[None])
    p, v, slot = es.p[keep], es.v[keep], es.slot[keep]
    e1, e2 = error_surfaces(p, v, used, sc.goals[slot], sc.control.k1)
    v_i = lyapunov_v_i(e1, e2)  # eq. (8) per tick
    return AgentTrack(es.agent, tau[keep], p, v, used, slot, v_i, est_tau[keep],
                      es.est[keep, 0, :], h)


def _end_of_flight(last_tick_s: list[float], stagger_s: float = 1.0) -> float:
    """The mission time until which the swarm flew: the earliest last tick among the agents
    that stopped together at the end (within ``stagger_s`` of the last one). Agents stop one
    after the other at shutdown, and a stopped agent's vehicle holds while the leader moves
    on, so later times would show that tail as formation error; an agent that died earlier
    (more than ``stagger_s`` before the end) does not cut the run short."""
    last = max(last_tick_s)
    return min(t for t in last_tick_s if t >= last - stagger_s)


def field_data(rec: Recording, sc: Scenario) -> FieldData:
    """Reconstruct the agents' tracks, the leader and the truth on the mission clock."""
    offset, lt, lp = _mission_offset(rec)
    if lp.shape[1] != sc.dim:
        raise RecordingError(f"{rec.path}: the leader is {lp.shape[1]}-D, the scenario "
                             f"{sc.name} is {sc.dim}-D: wrong scenario for this recording?")
    if not rec.estimates:
        raise RecordingError(f"{rec.path}: no follower estimates recorded (keys ctl/<id>, "
                             "est/<cell>/<id>)")
    tracks: list[AgentTrack] = []
    missing: list[int] = []
    for agent in range(1, sc.n_agents + 1):
        es = rec.estimates.get(agent)
        tr = _track(es, sc, offset) if es is not None else None
        if tr is None:
            missing.append(agent)
        else:
            tracks.append(tr)
    if missing:
        raise RecordingError(f"{rec.path}: no mission-time estimates from agent(s) "
                             f"{', '.join(map(str, missing))} of scenario {sc.name} "
                             f"({sc.n_agents} agents)")
    truth: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
    for agent in range(1, sc.n_agents + 1):
        ts = rec.truth.get(agent)
        if ts is None or len(ts.t_plant_s) < 2:
            truth.append(None)
            continue
        lat = ts.rx_ns * 1e-9 - ts.t_plant_s
        tau = ts.t_plant_s + float(np.min(lat)) - offset
        tau_u, idx = np.unique(tau, return_index=True)
        truth.append((tau_u, ts.pos_m[idx, : sc.dim], ts.vel_m_s[idx, : sc.dim]))
    t_end = min(float(lt[-1]), _end_of_flight([float(tr.tau_s[-1]) for tr in tracks]))
    # every agent and the leader from here on (a recorder started mid-mission)
    t_start = max(float(lt[0]), *(float(tr.tau_s[0]) for tr in tracks))
    t_start = t_start if t_start > LATE_START_S else 0.0
    if t_end <= t_start:
        raise RecordingError(f"{rec.path}: no mission time covered"
                             + (f" (every agent recorded from t = {t_start:.2f} s only)"
                                if t_start else ""))
    return FieldData(sc, offset, t_end, lt, lp, tuple(tracks), tuple(truth), t_start)


def _edges(slot_adj: np.ndarray, slot_of: np.ndarray) -> tuple[tuple[int, int], ...]:
    adj = slot_adj[np.ix_(slot_of, slot_of)]
    ii, jj = np.nonzero(np.triu(adj | adj.T, k=1))
    return tuple(zip(ii.tolist(), jj.tolist(), strict=True))


def _pair_v(fd: FieldData, t: float, agents: tuple[int, ...],
            slots: tuple[int, ...]) -> float:
    """Sum of V_a at ``t`` over ``agents`` (a pair or a cycle) in ``slots`` (0-based)
    instead of their own."""
    total = 0.0
    tt = np.array([t])
    for a, s in zip(agents, slots, strict=True):
        tr = fd.tracks[a]
        p = _interp_rows(tt, tr.tau_s, tr.p)
        v = _interp_rows(tt, tr.tau_s, tr.v)
        est = _interp_rows(tt, tr.tau_s, tr.est_used)
        e1, e2 = error_surfaces(p, v, est, fd.sc.goals[[s]], fd.sc.control.k1)
        total += lyapunov_v(e1, e2)
    return total


def _swaps(rec: Recording, fd: FieldData) -> list[dict[str, Any]]:
    n = fd.sc.n_agents
    seen: set[Any] = set()
    out: list[dict[str, Any]] = []
    for _, ev in rec.events:
        if ev.kind != SWAP_EVENT:
            continue
        d = ev.data
        try:  # a pair, or a k-party cycle: agents[i] takes the slot agents[i + 1] held
            t = float(d["t"])
            ags = [int(x) for x in d["agents"]]
            before = [int(x) for x in d["slots_before"]]
        except (KeyError, TypeError, ValueError):
            continue
        if not (math.isfinite(t) and 2 <= len(ags) == len(before) == len(set(ags))
                and all(1 <= x <= n for x in (*ags, *before))):
            continue
        ident = d.get("txn") or (round(t, 4), *ags)
        if ident in seen:
            continue
        seen.add(ident)
        rec_d = dict(d)
        rec_d["t"] = t
        after = before[1:] + before[:1]
        rec_d["agents"], rec_d["slots_before"], rec_d["slots_after"] = ags, before, after
        tv = np.array([t])
        idx = tuple(a - 1 for a in ags)
        others = sum(float(np.interp(tv, tr.tau_s, tr.v_i)[0])
                     for k, tr in enumerate(fd.tracks) if k not in idx)
        rec_d["V_before"] = others + _pair_v(fd, t, idx, tuple(s - 1 for s in before))
        rec_d["V_after"] = others + _pair_v(fd, t, idx, tuple(s - 1 for s in after))
        out.append(rec_d)
    out.sort(key=lambda r: r["t"])
    return out


def assignment_on(rec: Recording, sc: Scenario) -> bool:
    """Whether the agents ran goal assignment (their telemetry says so; else the scenario)."""
    flags = [tel.assignment for _, tel in rec.telemetry]
    return any(flags) if flags else sc.assignment.enabled


def field_auction(rec: Recording) -> dict[str, Any] | None:
    """What the field's mission-start auction did (policy ``auction``): the leader's
    ``mission_start`` event's gate outcome (``auction``: agreed / timeout / overridden, its
    digest) and the followers' ``auction_done`` events (``done``: how many applied it,
    ``abandoned``, the median ``duration_s``, ``sent`` messages per agent); None when the
    recording has no gate (another policy, --no-ga, a recording made before the field ran
    the auction)."""
    gate: dict[str, Any] | None = None
    done: list[dict[str, Any]] = []
    abandoned = 0
    for _, ev in rec.events:
        if ev.kind == EventKind.MISSION_START and ev.agent == 0 and "auction" in ev.data:
            gate = {"auction": ev.data.get("auction"),
                    "digest": ev.data.get("auction_digest", ""),
                    "wait_s": ev.data.get("auction_wait_s")}
        elif ev.kind == EventKind.AUCTION_DONE:
            if ev.data.get("outcome") == "applied":
                done.append(ev.data)
            else:
                abandoned += 1
    if gate is None:
        return None
    gate["done"], gate["abandoned"] = len(done), abandoned
    if done:
        gate["duration_s_median"] = float(np.median([d.get("duration_s", 0.0) for d in done]))
        gate["sent_median"] = float(np.median([d.get("sent", 0) for d in done]))
        gate["cycles_applied"] = int(done[0].get("cycles_applied", 0))
    return gate


def field_run(rec: Recording, sc: Scenario, dt_s: float = 0.01, name: str = "field",
              fd: FieldData | None = None) -> RunResult:
    """The recording as a RunResult on a uniform grid t = 0, dt_s, ... (see module doc);
    a recording that starts mid-mission (:attr:`FieldData.late`) from the first grid time
    at which every agent is in it, its integrals over that recorded span only."""
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, found {dt_s}")
    fd = fd or field_data(rec, sc)
    n = sc.n_agents
    t0 = math.ceil(fd.t_start_s / dt_s - 1e-9) * dt_s
    grid = np.arange(t0, fd.t_end_s + 1e-9, dt_s)
    v_tot = np.zeros(len(grid))
    for tr in fd.tracks:
        v_tot += np.interp(grid, tr.tau_s, tr.v_i)
    p0 = fd.p0(grid)  # (m, d)
    pos = fd.positions(grid)  # (n, m, d)
    slots = fd.slots(grid)  # (n, m)
    delta = pos - p0[None] - sc.goals[slots]
    dsq = np.sum(delta * delta, axis=(0, 2))
    err = np.stack([np.linalg.norm(_interp_rows(grid, tr.est_tau_s, tr.p_hat0) - p0, axis=1)
                    for tr in fd.tracks]).max(axis=0)
    # the scenario's policy (with its mission-start auction when the field ran it, see
    # field_auction); "none" when they flew without GA, as the sim's without_ga
    res = RunResult(name=name, seed=sc.seed,
                    policy=sc.assignment.policy if assignment_on(rec, sc) else "none")
    res.t = [round(float(x), 9) for x in grid]
    res.v = v_tot.tolist()
    res.sum_delta_sq = dsq.tolist()
    res.est_err = err.tolist()
    res.integral_v = float(np.sum(v_tot[1:]) * dt_s)
    res.integral_sum_delta_sq = float(np.sum(dsq[1:]) * dt_s)
    res.final_delta = np.linalg.norm(delta[:, -1], axis=1).tolist()
    res.final_slot_of = [int(s) for s in slots[:, -1]]
    res.swaps = _swaps(rec, fd)
    res.wall_s = fd.t_end_s
    res.snapshots = _snapshots(res.swaps, fd, sc)
    _closest_over_run(res, pos, n)
    res.safety = field_safety(rec, sc)
    res.filter_active = field_filter_active(rec, grid)
    kinds = Counter(ev.kind for _, ev in rec.events
                    if ev.kind.startswith("swap_") or ev.kind == EventKind.SLOT_CHANGE)
    res.assigner_stats = {"source": "field recording", "committed": len(res.swaps),
                          "events": dict(sorted(kinds.items())),
                          "delta_from": fd.delta_source, "agents": n}
    return res


def _snapshots(swaps: list[dict[str, Any]], fd: FieldData, sc: Scenario) -> list[Snapshot]:
    """The formation before and after each swap (at most _MAX_SNAPSHOTS) and at the
    scenario's ``snapshot_t_s``, with the control graph mapped through slot_of."""
    slot_adj = sc.slot_adjacency().astype(bool)
    out: list[Snapshot] = []

    def snap(t: float, label: str, slot_of: np.ndarray, hl: tuple[int, ...] = ()) -> None:
        tt = np.array([t])
        out.append(Snapshot(t, label, fd.positions(tt)[:, 0], fd.p0(tt)[0], slot_of.copy(),
                            _edges(slot_adj, slot_of), hl))

    for sw in swaps:
        if len(out) >= _MAX_SNAPSHOTS:
            break
        t = sw["t"]
        ags = [a - 1 for a in sw["agents"]]
        before = fd.slots(np.array([t]))[:, 0]
        after = before.copy()
        for a, s0, s1 in zip(ags, sw["slots_before"], sw["slots_after"], strict=True):
            before[a], after[a] = s0 - 1, s1 - 1
        hl = tuple(sorted(ags))
        snap(t, "before", before, hl)
        snap(t, "after", after, hl)
    if fd.t_start_s <= sc.snapshot_t_s <= fd.t_end_s:
        snap(sc.snapshot_t_s, "snapshot", fd.slots(np.array([sc.snapshot_t_s]))[:, 0])
    return out


def _closest_over_run(res: RunResult, pos: np.ndarray, n: int) -> None:
    """``min_distance`` at every grid time and the closest approach of the run, from the
    positions ``pos`` (n, m, d) [m]."""
    dmin, ii, jj = closest_pairs(pos)
    res.min_distance = dmin.tolist() if n > 1 else [-1.0] * len(res.t)
    if n < 2:
        res.min_separation_note = one_follower_note(n)
    elif not len(res.t):
        res.min_separation_note = "no pair: no positions in the recording"
    if n > 1 and len(res.t):
        k = int(np.argmin(dmin))
        res.min_separation_m, res.min_separation_t_s = float(dmin[k]), res.t[k]
        res.min_separation_pair = (int(ii[k]) + 1, int(jj[k]) + 1)


def _finite(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def field_contacts(rec: Recording, offset_s: float) -> list[dict[str, Any]]:
    """The plant's contact events, oldest first, duplicates dropped: each the event's data
    (``vehicles``, ``phase``, ``distance_m``, ``plant_t_s``, ...) plus ``t_s``, the mission
    time of its wall stamp (``offset_s`` = wall - mission clock)."""
    out: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    for _, ev in rec.events:
        if ev.kind != CONTACT_EVENT:
            continue
        d = ev.data
        veh = d.get("vehicles")
        dist = _finite(d.get("distance_m"))
        if (not isinstance(veh, list) or len(veh) != 2 or
                not all(type(v) is int for v in veh) or dist is None or
                d.get("phase") not in ("start", "end")):
            continue
        ident = (tuple(veh), d["phase"], d.get("plant_t_s"))
        if ident in seen:
            continue
        seen.add(ident)
        c = dict(d)
        c["t_s"] = ev.t_us * 1e-6 - offset_s if ev.t_us > 0 else None
        out.append(c)
    out.sort(key=lambda c: (c["t_s"] is None, c["t_s"] or 0.0))
    return out


def field_filter_active(rec: Recording, grid: np.ndarray) -> list[int]:
    """How many followers were giving way (an intervention between its safety_start and
    the end its safety_end reports) at each time of ``grid`` [mission s]; an intervention
    without an end lasts to the end of the grid."""
    starts: dict[int, float] = {}
    spans: list[tuple[float, float]] = []
    for _, ev in sorted(rec.events, key=lambda x: x[0]):
        t = _finite(ev.data.get("t_s"))
        if t is None or ev.agent < 1:
            continue
        if ev.kind == SAFETY_START:
            starts.setdefault(ev.agent, t)
        elif ev.kind == SAFETY_END and ev.agent in starts:
            t0 = starts.pop(ev.agent)
            dur = _finite(ev.data.get("duration_s"))
            spans.append((t0, t0 + dur if dur is not None and dur >= 0 else t))
    end = float(grid[-1]) if len(grid) else 0.0
    spans += [(t0, end) for t0 in starts.values()]
    count = np.zeros(len(grid), dtype=int)
    for t0, t1 in spans:
        count += (grid >= t0 - 1e-9) & (grid <= t1 + 1e-9)
    return count.tolist()


def field_safety(rec: Recording, sc: Scenario) -> dict[str, Any]:
    """The agents' collision-filter statistics, the simulator's ``safety`` keys:
    ``interventions`` (safety_start events), ``active_agent_s`` (sum of the safety_end
    durations), ``agents_intervening`` (distinct agents), plus ``by_agent`` (id ->
    interventions). Duplicate deliveries (same agent, kind and t_s) count once."""
    starts: Counter[int] = Counter()
    active_s = 0.0
    seen: set[tuple[int, str, Any]] = set()
    for _, ev in rec.events:
        if ev.kind not in (SAFETY_START, SAFETY_END) or ev.agent < 1:
            continue
        ident = (ev.agent, ev.kind, ev.data.get("t_s", ev.t_us))
        if ident in seen:
            continue
        seen.add(ident)
        if ev.kind == SAFETY_START:
            starts[ev.agent] += 1
        elif (dur := _finite(ev.data.get("duration_s"))) is not None and dur >= 0:
            active_s += dur
    return {"enabled": sc.safety.enabled, "separation_m": sc.safety.min_separation_m,
            "interventions": sum(starts.values()), "active_agent_s": active_s,
            "agents_intervening": len(starts),
            "by_agent": {str(a): c for a, c in sorted(starts.items())}}
