"""The fault campaign's invariants and figures, as pure functions over a decoded recording.

A :class:`Timeline` is a recording (ground/recording/reader.py) put on the mission clock
[s]: each agent's slot claims and loop rate from its telemetry, its ``alive/<id>``
liveliness, the vehicles' true positions (``truth/<vehicle>``; vehicle i is agent i's) and
the leader's state. :func:`check` judges one fault against it:

(a) **slots**: after ``fault end + settle_s`` no slot is claimed by two live agents (an
    agent's claim is its latest telemetry; ``settle_s`` defaults to the field protocol's
    ``ack_timeout_s + lock_ttl_s``, docs/swap-protocol.md "After the system settles");
(b) **separation**: after the settle time no two vehicles (live agent or not: a dead
    agent's vehicle is still in the air) are closer than ``min_separation_m``;
(c) **convergence**: over the last ``converge_window_s`` every survivor (live at the end,
    holding a slot) is within ``converge_tol_m`` of leader + its slot's goal;
(d) **rate**: after the settle time every live agent's telemetry ``loop_hz`` stays at or
    above ``min_rate_fraction`` x the control rate;
(e) **status**: ``goalswap up``'s exit code, its ``up.json`` result and the deaths it
    printed agree (:func:`status_problems`; only for runs launched through ``up``).

Figures per case (:class:`Figures`): detection time (first reaction event after the fault),
time to a safe state (until the last slot or separation violation after the fault),
time to reconverge (from the fault until every survivor stays within the tolerance),
the minimum pairwise distance after the settle time and the number of slot violations.

Times: the recorder's receive clock (``rx_ns``) for everything, shifted onto the mission
clock by the median of ``rx - t`` over the leader's running samples (one host: the
recorder receives within a few ms).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground.recording.reader import Recording
from gscommon.keys import Keys
from gscommon.kinds import parse_vehicle
from gscommon.scenario import Scenario

__all__ = ["DEFAULT_SETTLE_S", "FAILSAFE_STATES", "REACTIONS", "CheckParams", "Claim", "Fault",
           "Figures", "Timeline", "Verdict", "check", "formation_errors", "lasting", "live_at",
           "min_distance", "mission_offset_s", "rate_drops", "separation_violations",
           "slot_conflicts", "status_problems", "timeline_from_recording", "vehicle_failsafes"]

# the field protocol's ack_timeout_s (1.5, agent/core/swap_types.py) + lock_ttl_s (0.6,
# agent/timing.py FIELD_LOCK_TTL_S): every transaction open at the fault has ended
DEFAULT_SETTLE_S = 1.5 + 0.6

# events that show the swarm noticed a fault (detection time); a ``vehicle`` event counts
# when it enters a failsafe state (FAILSAFE_STATES)
REACTIONS = frozenset({"neighbour_left", "swap_conflict", "swap_abort", "swap_ack_timeout",
                       "swap_in_doubt_timeout", "swap_lock_expired", "leader_gone",
                       "failsafe", "fault", "no_vacant_slot", "neighbour_absent",
                       "slot_state", "leader_path", "slot_move"})
FAILSAFE_STATES = frozenset({"lost_offboard", "link_lost", "failed"})


@dataclass(frozen=True)
class Claim:
    """One telemetry sample: at mission time ``t_s`` agent ``agent`` named ``slot``
    (0-based; outside 0..n-1 = no slot) at ``epoch``, its loop ran at ``loop_hz``;
    ``flying``: its vehicle was in OFFBOARD (else disarmed, failsafe, held, link lost: its
    slot is vacant, docs/swap-protocol.md); ``slot_state``: whether it holds that slot
    (``held``) or is ``joining``, ``beaten`` or ``out`` (gscommon.kinds.SlotState);
    ``leader_path``: its control graph reaches the leader."""

    t_s: float
    agent: int
    slot: int
    epoch: int
    loop_hz: float
    flying: bool = True
    vehicle: str = "offboard"  # the telemetry's vehicle state word
    slot_state: str = "held"
    leader_path: bool = True

    @property
    def holds(self) -> bool:
        """It holds its slot: flying, in state ``held``, the slot one of the scenario's."""
        return self.flying and self.slot_state == "held" and self.slot >= 0


@dataclass
class Timeline:
    """A run on the mission clock [s]. ``truth[v]``: (t (m,), p (m, d) [m]) of vehicle v;
    ``leader``: (t (k,), p (k, d)); ``alive[a]``: (t, alive) token changes, sorted;
    ``events``: (t, agent, kind, data), sorted."""

    goals: np.ndarray  # (n, d) [m] relative to the leader, slot k at row k
    rate_hz: float
    claims: dict[int, list[Claim]] = field(default_factory=dict)
    alive: dict[int, list[tuple[float, bool]]] = field(default_factory=dict)
    truth: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    leader: tuple[np.ndarray, np.ndarray] | None = None
    events: list[tuple[float, int, str, dict[str, Any]]] = field(default_factory=list)
    end_s: float = 0.0

    @property
    def n_slots(self) -> int:
        return int(self.goals.shape[0])


@dataclass(frozen=True)
class Fault:
    """What was done and when [mission s]: ``t0_s`` start, ``t1_s`` end (= t0 for a kill),
    ``agents``: the agents it hit directly (none for the router, the plant, loss)."""

    name: str
    t0_s: float
    t1_s: float
    agents: tuple[int, ...] = ()
    end_s: float = math.inf  # the planned end of the mission: later records are the shutdown


@dataclass(frozen=True)
class CheckParams:
    settle_s: float = DEFAULT_SETTLE_S
    min_separation_m: float = 0.2
    converge_tol_m: float = 0.1
    converge_window_s: float = 1.0
    min_rate_fraction: float = 0.8
    # share of an agent's telemetry after the settle time allowed below that rate: the
    # machine is shared (2 cores), dips come from load, a lost rate is sustained
    max_slow_share: float = 0.25
    startup_s: float = 1.0  # a (re)started agent's first telemetry reports no rate yet
    step_s: float = 0.05  # sampling grid of the slot and formation checks
    # a slot held twice counts when it lasts at least this long: telemetry comes at 10 Hz,
    # so both sides of a committed exchange can show the same slot for up to one period
    min_conflict_s: float = 0.25


@dataclass(frozen=True)
class Figures:
    detection_s: float | None  # fault -> first reaction event (None: nobody reacted)
    safe_s: float  # fault -> end of the last slot/separation violation (0: none)
    reconverge_s: float | None  # fault -> every survivor within tolerance for good
    min_distance_m: float  # closest pair after the settle time
    slot_violations: int  # grid samples after the settle time with a slot held twice

    def text(self) -> str:
        def s(x: float | None) -> str:
            return "-" if x is None else f"{x:.2f}"

        return (f"detect {s(self.detection_s)} s, safe {s(self.safe_s)} s, reconverge "
                f"{s(self.reconverge_s)} s, min dist {self.min_distance_m:.3f} m, slot "
                f"violations {self.slot_violations}")


@dataclass
class Verdict:
    fault: Fault
    figures: Figures
    problems: list[str] = field(default_factory=list)  # (a)-(e) violated, one line each
    notes: list[str] = field(default_factory=list)  # worth saying, not a violation
    # live at the end but out of the formation (no slot held, or no leader path): a run
    # that ends so is not 'ok' (status_problems)
    out_at_end: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def line(self) -> str:
        return (f"{self.fault.name}: {self.figures.text()}: "
                + ("ok" if self.ok else "; ".join(self.problems)))


# ---------------------------------------------------------------------- from a recording
def mission_offset_s(rec: Recording) -> float:
    """Median of receive time - mission time over the leader's running samples [s]."""
    ld = rec.leader
    if ld is None or not ld.running.any():
        raise ValueError(f"{rec.path}: no running leader sample: the mission never started")
    run = ld.running
    return float(np.median(ld.rx_ns[run] * 1e-9 - ld.t_s[run]))


def timeline_from_recording(rec: Recording, sc: Scenario) -> Timeline:
    """``rec`` on the mission clock, with ``sc``'s goals and control rate."""
    off = mission_offset_s(rec)
    tl = Timeline(goals=np.asarray(sc.goals, dtype=float), rate_hz=sc.control.rate_hz)
    for rx, m in rec.telemetry:
        tl.claims.setdefault(m.agent, []).append(
            Claim(rx * 1e-9 - off, m.agent, int(m.slot), m.epoch, m.loop_hz,
                  parse_vehicle(m.vehicle).in_offboard, str(parse_vehicle(m.vehicle).state),
                  str(getattr(m, "slot_state", "held")), bool(getattr(m, "leader_path", True))))
    alive_prefix = Keys(rec.swarm).alive("") if rec.swarm else None
    for rx, key, up in rec.liveliness:
        if alive_prefix is not None:
            if not key.startswith(alive_prefix):
                continue
            tail = key[len(alive_prefix):]
        else:
            head, sep, tail = key.rpartition("/")
            if not sep or not head.endswith("/alive"):
                continue
        if tail.isdigit():
            tl.alive.setdefault(int(tail), []).append((rx * 1e-9 - off, up))
    d = sc.dim
    for vid, ts in rec.truth.items():
        # by receive time: the reader sorts by the plant's clock, which a restarted plant
        # starts again from 0
        order = np.argsort(ts.rx_ns, kind="stable")
        tl.truth[vid] = (ts.rx_ns[order] * 1e-9 - off, ts.pos_m[order, :d])
    if rec.leader is not None:
        run = rec.leader.running
        tl.leader = (rec.leader.t_s[run], rec.leader.p[run])
    tl.events = [(rx * 1e-9 - off, e.agent, e.kind, e.data) for rx, e in rec.events]
    ends = [c[-1].t_s for c in tl.claims.values() if c] + \
           [float(t[-1]) for t, _ in tl.truth.values() if len(t)]
    tl.end_s = max(ends) if ends else 0.0
    return tl


# ---------------------------------------------------------------------- the checks
def live_at(changes: Sequence[tuple[float, bool]], t: float) -> bool:
    """Whether the token whose (time, alive) ``changes`` are sorted exists at ``t``."""
    i = bisect.bisect_right([c[0] for c in changes], t)
    return bool(changes[i - 1][1]) if i > 0 else False


def claim_at(claims: Sequence[Claim], t: float) -> Claim | None:
    """The latest claim at or before ``t``."""
    i = bisect.bisect_right([c.t_s for c in claims], t)
    return claims[i - 1] if i > 0 else None


def _grid(t_from: float, t_to: float, step_s: float) -> np.ndarray:
    if t_to < t_from:
        return np.zeros(0)
    return np.arange(t_from, t_to + 1e-9, step_s)


def slot_conflicts(tl: Timeline, t_from: float, step_s: float = 0.05
                   ) -> list[tuple[float, int, tuple[int, ...]]]:
    """(t, slot, agents) wherever two or more live agents hold ``slot`` (0-based; flying, in
    slot state ``held``: :attr:`Claim.holds`) at a grid time t >= ``t_from`` (a vehicle in
    failsafe, or an agent joining, beaten or out, holds no slot: where its vehicle hovers is
    the separation check's business)."""
    out = []
    for t in _grid(t_from, tl.end_s, step_s):
        holders: dict[int, list[int]] = {}
        for a, claims in tl.claims.items():
            if not live_at(tl.alive.get(a, ()), float(t)):
                continue
            c = claim_at(claims, float(t))
            if c is not None and c.holds and c.slot < tl.n_slots:
                holders.setdefault(c.slot, []).append(a)
        out += [(float(t), s, tuple(sorted(ags))) for s, ags in sorted(holders.items())
                if len(ags) > 1]
    return out


TRUTH_GAP_S = 0.5  # truth 20 Hz: a longer gap (plant or router down) is not interpolated


def lasting(conflicts: Sequence[tuple[float, int, tuple[int, ...]]], min_s: float,
            step_s: float) -> list[tuple[float, int, tuple[int, ...]]]:
    """The samples of ``conflicts`` (from :func:`slot_conflicts`) that belong to an episode
    (the same slot and agents on consecutive grid samples) lasting at least ``min_s``."""
    out: list[tuple[float, int, tuple[int, ...]]] = []
    runs: dict[tuple[int, tuple[int, ...]], list[tuple[float, int, tuple[int, ...]]]] = {}
    for c in sorted(conflicts, key=lambda x: (x[1], x[2], x[0])):
        run = runs.setdefault((c[1], c[2]), [])
        if run and c[0] - run[-1][0] > 1.5 * step_s:
            if run[-1][0] - run[0][0] + step_s >= min_s - 1e-9:
                out += run
            run.clear()
        run.append(c)
    for run in runs.values():
        if run and run[-1][0] - run[0][0] + step_s >= min_s - 1e-9:
            out += run
    return sorted(out)


def _positions_at(tl: Timeline, t: np.ndarray) -> dict[int, np.ndarray]:
    """Each vehicle's position interpolated at times ``t`` (k,) -> (k, d), NaN outside its
    samples and inside gaps longer than ``TRUTH_GAP_S`` (nothing is made up where the plant
    published nothing)."""
    out = {}
    for v, (ts, p) in tl.truth.items():
        if len(ts) == 0:
            continue
        cols = [np.interp(t, ts, p[:, j], left=np.nan, right=np.nan) for j in range(p.shape[1])]
        pos = np.stack(cols, axis=-1)
        k = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
        if len(ts) > 1:
            pos[(ts[k] - ts[k - 1]) > TRUTH_GAP_S] = np.nan
        out[v] = pos
    return out


def _truth_grid(tl: Timeline, t_from: float, step_s: float) -> np.ndarray:
    # to the last truth of any vehicle: one that stopped reporting is NaN from then on
    ends = [float(ts[-1]) for ts, _ in tl.truth.values() if len(ts)]
    return _grid(t_from, min(max(ends), tl.end_s), step_s) if ends else np.zeros(0)


def separation_violations(tl: Timeline, t_from: float, min_sep_m: float,
                          step_s: float = 0.05) -> list[tuple[float, int, int, float]]:
    """(t, i, j, distance) for every pair of vehicles closer than ``min_sep_m`` at a grid
    time t >= ``t_from``."""
    t = _truth_grid(tl, t_from, step_s)
    pos = _positions_at(tl, t)
    vs = sorted(pos)
    out = []
    for x, i in enumerate(vs):
        for j in vs[x + 1:]:
            d = np.linalg.norm(pos[i] - pos[j], axis=-1)
            for k in np.flatnonzero(d < min_sep_m):
                out.append((float(t[k]), i, j, float(d[k])))
    return sorted(out)


def min_distance(tl: Timeline, t_from: float, step_s: float = 0.05
                 ) -> tuple[float, float, int, int]:
    """(distance, t, i, j) of the closest pair of vehicles at grid times t >= ``t_from``
    (inf when fewer than two vehicles)."""
    t = _truth_grid(tl, t_from, step_s)
    pos = _positions_at(tl, t)
    vs = sorted(pos)
    best = (math.inf, math.nan, 0, 0)
    for x, i in enumerate(vs):
        for j in vs[x + 1:]:
            d = np.linalg.norm(pos[i] - pos[j], axis=-1)
            if d.size and np.isfinite(d).any():
                k = int(np.nanargmin(d))
                if d[k] < best[0]:
                    best = (float(d[k]), float(t[k]), i, j)
    return best


def formation_errors(tl: Timeline, t: np.ndarray) -> dict[int, np.ndarray]:
    """Per agent live at the grid times ``t`` (k,) and holding a slot (:attr:`Claim.holds`):
    |truth - (leader + goal of its slot)| [m] (k,), NaN where it is not live, holds no slot
    or has no truth."""
    if tl.leader is None or len(tl.leader[0]) == 0:
        return {}
    lt, lp = tl.leader
    lead = np.stack([np.interp(t, lt, lp[:, j]) for j in range(lp.shape[1])], axis=-1)
    pos = _positions_at(tl, t)
    out = {}
    for a, claims in tl.claims.items():
        if a not in pos:
            continue
        err = np.full(len(t), np.nan)
        for k, tk in enumerate(t):
            c = claim_at(claims, float(tk))
            if c is None or not c.holds or c.slot >= tl.n_slots or \
                    not live_at(tl.alive.get(a, ()), float(tk)):
                continue
            err[k] = float(np.linalg.norm(pos[a][k] - lead[k] - tl.goals[c.slot]))
        out[a] = err
    return out


def _started_within(changes: Sequence[tuple[float, bool]], t: float, window_s: float) -> bool:
    """The token appeared in (t - window_s, t]."""
    return any(up and t - window_s < tc <= t for tc, up in changes)


def rate_drops(tl: Timeline, t_from: float, min_fraction: float, startup_s: float = 0.0
               ) -> list[tuple[float, int, float]]:
    """(t, agent, loop_hz) of telemetry after ``t_from`` from a live agent whose loop ran
    below ``min_fraction`` x the control rate (not within ``startup_s`` of its token
    appearing: a process just started has no rate to report)."""
    floor = min_fraction * tl.rate_hz
    return [(c.t_s, a, c.loop_hz) for a, claims in sorted(tl.claims.items()) for c in claims
            if c.t_s >= t_from and c.loop_hz < floor
            and live_at(tl.alive.get(a, ()), c.t_s)
            and not _started_within(tl.alive.get(a, ()), c.t_s, startup_s)]


# telemetry vehicle states of a follower that failed safe (agent/hold.py, gscommon/kinds.py)
FAILSAFE_TELEMETRY = FAILSAFE_STATES | {"hold_leader_lost", "land_leader_lost"}


def vehicle_failsafes(tl: Timeline, t_from: float, t_to: float) -> list[tuple[float, int, str]]:
    """(t, agent, state), sorted, of every follower that stopped flying the formation by
    itself in [t_from, t_to]: its vehicle entering failsafe or losing its link (``vehicle``
    event), its own failsafe (``failsafe`` event, e.g. the leader lost), or — for events
    lost on the way (raised while its session or the router was down) — the first
    telemetry showing such a state."""
    out = [(t, a, str(d.get("state") if kind == "vehicle" else d.get("what")))
           for t, a, kind, d in tl.events if t_from <= t <= t_to and a != 0
           and ((kind == "vehicle" and d.get("state") in FAILSAFE_STATES)
                or kind == "failsafe")]
    seen = {a for _, a, _ in out}
    for a, claims in sorted(tl.claims.items()):
        first = next((c for c in claims if t_from <= c.t_s <= t_to
                      and c.vehicle in FAILSAFE_TELEMETRY), None)
        if first is not None and a not in seen:
            out.append((first.t_s, a, first.vehicle))
    return sorted(out)


def status_problems(returncode: int, up_json: Mapping[str, Any] | None,
                    failsafes: Sequence[tuple[float, int, str]] = (),
                    out_at_end: Sequence[int] = ()) -> list[str]:
    """Where ``goalswap up``'s exit code, ``up.json``'s result, the deaths it reported, the
    vehicles that failed safe during the mission (``failsafes``) and the followers out of the
    formation at its end (``out_at_end``), both from the recording, disagree (empty when they
    match). Exit codes as ground/launch/verdict.py: 0 ok/stopped, 1 failed/collision,
    3 degraded, 4 swarm-wide failsafe."""
    if up_json is None:
        return [f"up exited {returncode} without writing up.json"]
    result = str(up_json.get("result", ""))
    died = dict(up_json.get("died") or {})
    out = []
    if result == "ok" and returncode != 0:
        out.append(f"up.json says 'ok' but up exited {returncode}")
    if returncode == 0 and result != "ok" and not result.startswith("stopped"):
        out.append(f"up exited 0 but up.json says {result!r}")
    if died and result == "ok":
        out.append(f"up.json says 'ok' although {', '.join(sorted(died))} died")
    if died and returncode == 0:
        out.append(f"up exited 0 although {', '.join(sorted(died))} died")
    if out_at_end and (result == "ok" or returncode == 0):
        out.append(f"up {'exited 0' if returncode == 0 else 'wrote ok'} ({result!r}) although "
                   f"agents {list(out_at_end)} ended out of the formation")
    if failsafes and (result == "ok" or returncode == 0):
        t, a, state = failsafes[0]
        agents = sorted({x[1] for x in failsafes})
        out.append(f"up {'exited 0' if returncode == 0 else 'wrote ok'} ({result!r}) although "
                   f"the vehicles of agents {agents} failed safe (agent {a}: {state} at "
                   f"t = {t:.2f} s)")
    return out


# ---------------------------------------------------------------------- one case
def _last_bad(ts: Sequence[float]) -> float | None:
    return max(ts) if ts else None


def _convergence(tl: Timeline, grid: np.ndarray, errs: dict[int, np.ndarray],
                 p: CheckParams) -> tuple[list[str], list[str]]:
    """(c): (problems, notes) over the last ``converge_window_s`` of ``grid``."""
    problems: list[str] = []
    last = grid >= (grid[-1] - p.converge_window_s) if len(grid) else grid.astype(bool)
    live_end = {a: c for a in sorted(tl.claims) if live_at(tl.alive.get(a, ()), tl.end_s)
                and (c := claim_at(tl.claims[a], tl.end_s)) is not None}
    survivors = [a for a, c in live_end.items() if c.holds]
    grounded = {a: c.vehicle if not c.flying else c.slot_state
                for a, c in live_end.items() if not c.holds}
    notes = [f"live at the end but holding no slot: {grounded}"] if grounded else []
    if grounded and not survivors:
        problems.append(f"(c) no live agent flies the formation at the end ({grounded})")
    for a in survivors:
        e = errs.get(a)
        tail = e[last] if e is not None else np.zeros(0)
        if tail.size == 0 or np.isnan(tail).all():
            problems.append(f"(c) agent {a} is live at the end but holds no slot or has no "
                            f"truth in the last {p.converge_window_s:g} s")
        elif np.nanmax(tail) > p.converge_tol_m:
            path = "" if tl.claims[a][-1].leader_path else ", without a leader path"
            problems.append(f"(c) agent {a} ends {np.nanmax(tail):.3f} m from its goal "
                            f"(tolerance {p.converge_tol_m:g} m{path})")
    return problems, notes


def _rate(tl: Timeline, settled: float, p: CheckParams) -> list[str]:
    """(d): agents whose loop ran slow in more than ``max_slow_share`` of their samples."""
    problems = []
    drops = rate_drops(tl, settled, p.min_rate_fraction, p.startup_s)
    for a in sorted({x[1] for x in drops}):
        mine = [x for x in drops if x[1] == a]
        n = sum(1 for c in tl.claims[a]
                if c.t_s >= settled and live_at(tl.alive.get(a, ()), c.t_s))
        if len(mine) > p.max_slow_share * n:
            t, _, hz = min(mine, key=lambda x: x[2])
            problems.append(f"(d) agent {a}'s loop below {p.min_rate_fraction:g} x "
                            f"{tl.rate_hz:g} Hz in {len(mine)} of {n} telemetry samples "
                            f"(lowest {hz:.0f} Hz at t = {t:.2f} s)")
    return problems


def _reconverge_s(grid: np.ndarray, errs: dict[int, np.ndarray], t0_s: float,
                  tol_m: float) -> float | None:
    """From ``t0_s`` until the worst formation error stays within ``tol_m`` (None: never)."""
    if not len(grid):
        return None
    stack = np.array([errs[a] for a in errs]) if errs else np.zeros((0, len(grid)))
    if not stack.size or np.isnan(stack[:, -1]).all():
        return None  # nobody holds a slot at the end: nothing reconverged
    worst = np.nanmax(np.where(np.isnan(stack), -np.inf, stack), axis=0)
    over = np.flatnonzero(worst > tol_m)
    if not over.size:
        return 0.0
    return float(grid[over[-1] + 1] - t0_s) if over[-1] + 1 < len(grid) else None


def check(tl: Timeline, fault: Fault, p: CheckParams = CheckParams()) -> Verdict:
    """Judge ``fault`` against ``tl`` (up to ``fault.end_s``) with (a)-(d) and measure the
    figures."""
    tl = dataclasses.replace(tl, end_s=min(tl.end_s, fault.end_s))
    settled = fault.t1_s + p.settle_s
    problems: list[str] = []
    if tl.end_s < settled + p.converge_window_s:
        problems.append(f"the recording ends at t = {tl.end_s:.2f} s, before the settle "
                        f"time {settled:.2f} s + {p.converge_window_s:g} s")
    conflicts_all = lasting(slot_conflicts(tl, fault.t0_s, p.step_s), p.min_conflict_s,
                            p.step_s)
    conflicts = [c for c in conflicts_all if c[0] >= settled]
    if conflicts:
        t, s, ags = conflicts[0]
        problems.append(f"(a) slot {s + 1} held by agents {list(ags)} at t = {t:.2f} s "
                        f"({len(conflicts)} samples after the settle time {settled:.2f} s)")
    seps_all = separation_violations(tl, fault.t0_s, p.min_separation_m, p.step_s)
    seps = [x for x in seps_all if x[0] >= settled]
    if seps:
        t, i, j, d = min(seps, key=lambda x: x[3])
        problems.append(f"(b) vehicles {i} and {j} {d:.3f} m apart at t = {t:.2f} s "
                        f"(< min_separation_m {p.min_separation_m:g}; {len(seps)} samples)")
    grid = _truth_grid(tl, fault.t0_s, p.step_s)
    errs = formation_errors(tl, grid)
    conv, notes = _convergence(tl, grid, errs, p)
    problems += conv + _rate(tl, settled, p)
    out_at_end = [a for a in sorted(tl.claims) if live_at(tl.alive.get(a, ()), tl.end_s)
                  and (c := claim_at(tl.claims[a], tl.end_s)) is not None
                  and not (c.holds and c.leader_path)]
    detection = next((t - fault.t0_s for t, a, kind, d in tl.events
                      if fault.t0_s <= t <= tl.end_s and a != 0
                      and ((kind in REACTIONS and (a not in fault.agents or kind == "failsafe"))
                           or (kind == "vehicle" and d.get("state") in FAILSAFE_STATES))),
                     None)
    bad = _last_bad([c[0] for c in conflicts_all] + [x[0] for x in seps_all])
    safe = 0.0 if bad is None else bad + p.step_s - fault.t0_s
    figures = Figures(detection, safe, _reconverge_s(grid, errs, fault.t0_s, p.converge_tol_m),
                      min_distance(tl, settled, p.step_s)[0], len(conflicts))
    return Verdict(fault, figures, problems, notes, out_at_end)
