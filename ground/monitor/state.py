"""The monitor's pure core: decoded swarm messages in, a JSON-ready snapshot dict out.

No zenoh, no terminal: :class:`MonitorState` is fed by ``ground/monitor/watch.py`` (or by tests with
synthetic messages) and read by the renderers in ``ground/monitor/render.py``. Time comes
from the injected ``clock`` (receive times, monotonic seconds) and ``wall`` (unix seconds,
for the estimator-error check against wall-stamped estimates).

Quantities (paper notation, slots 1-based in everything shown):
  ‖δ_i‖ = ‖p_i − p₀ − d_slot(i)‖ with p_i the vehicle's ground truth (``truth/<id>``), p₀ the
  leader state propagated to the truth sample's arrival (p + v dt + u dt²/2) and d the
  scenario's goal offsets — needs the scenario; ``None`` (shown "n/a") otherwise.
  V = Σ V_i over agents with fresh telemetry (eq. 8's per-agent V_i = ½(‖e₁‖² + ‖e₂‖²)).
  estimator error ‖p̂₀ − p₀‖: the agent's own figure when it hears the leader, otherwise from
  its 20 Hz estimate beacon against the leader state at the beacon's stamp.
  closest pair: the smallest distance between two agents now, from fresh ground truth when
  the plant publishes it for at least two agents, else from the agents' estimate beacons
  (their own p); flagged against the scenario's ``[safety] min_separation_m`` and contact
  distance 2 x ``vehicle_radius_m``. Contacts: the plant's ``contact`` events.
  formation drift, measured against the leader (not V, which a formation detached from
  its leader can keep small): per agent ‖δ_i‖ from ground truth where the plant publishes it,
  else from the agent's own p in its estimate beacon (p₀ at the beacon's stamp, its slot's
  goal); flagged while the mission runs when above :func:`drift_threshold_m` (half the
  scenario's smallest goal spacing: past it a vehicle is nearer another slot's goal than
  its own). A flagged agent's ``status`` is ``drift`` and the snapshot's ``status`` counts it.

The snapshot schema (``SCHEMA``) is documented in :func:`MonitorState.snapshot`. Numbers that
are unknown, negative sentinels (-1) or non-finite become ``None``; event payloads from the
network are made JSON-safe (depth and size bounded) before they are stored.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.core.safety import closest_pairs
from ground.monitor.text import (
    contact_text,
    event_text,
    finite,
    id_pair,
    late_text,
    swap_text,
)
from gscommon.ids import slot_id
from gscommon.kinds import EventKind, HoldReason, VehicleState, parse_vehicle
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample
from gscommon.wire import Command, CommandAck, Estimate, Event, LeaderState, Telemetry

__all__ = ["DRIFT_SPACING_FRACTION", "SCHEMA", "MonitorState", "drift_threshold_m",
           "json_safe"]

SCHEMA = "goalswap.monitor/1"

# event kinds that are counted but not written to the log: they duplicate a line that is
# (slot_change -> swap, command -> the ack) or fire at every assignment instant
QUIET_KINDS = frozenset({EventKind.SLOT_CHANGE, EventKind.COMMAND, EventKind.SWAP_INITIATE,
                         EventKind.SWAP_ABORT, EventKind.SWAP_APPLIED})
# warnings: these event kinds and the monitor's own log kinds left, nack, malformed
WARN_KINDS = frozenset({EventKind.FAULT, EventKind.COMMAND_REJECTED, EventKind.SWAP_CONFLICT,
                        EventKind.SWAP_LATE_COMMIT, EventKind.SWAP_IN_DOUBT_TIMEOUT,
                        EventKind.SWAP_LOCK_EXPIRED, EventKind.SWAP_ACK_TIMEOUT,
                        EventKind.FAILSAFE, EventKind.LEADER_GONE, "left", "nack", "malformed"})
_V = VehicleState
_BAD_VEHICLE_STATES = frozenset({_V.LOST_OFFBOARD, _V.LINK_LOST, _V.FAILED, _V.HOLD_LEADER_LOST,
                                 _V.LAND_LEADER_LOST, _V.HOLD_LEADER_RESTARTED,
                                 _V.LAND_LEADER_RESTARTED})
DRIFT_SPACING_FRACTION = 0.5


def drift_threshold_m(goals: np.ndarray) -> float:
    """The drift flag's threshold [m]: ``DRIFT_SPACING_FRACTION`` x the smallest distance
    between two goals (``goals``: (n, d) [m]); inf with fewer than two goals."""
    g = np.asarray(goals, dtype=float)
    if g.ndim != 2 or g.shape[0] < 2:
        return math.inf
    d = np.linalg.norm(g[:, None, :] - g[None, :, :], axis=-1)
    d[np.diag_indices_from(d)] = np.inf
    return DRIFT_SPACING_FRACTION * float(d.min())


# bounds on what a hostile or confused publisher can make the monitor remember
MAX_AGENTS = 1024
MAX_KINDS = 128
MAX_TXNS = 4096


def _opt(x: float) -> float | None:
    v = finite(x)
    return None if v is None or v < 0 else v


def json_safe(x: Any, depth: int = 0) -> Any:
    """A JSON-serialisable copy of a network-supplied value: non-finite floats -> None, bytes
    -> hex, unknown types -> repr; nesting, lengths and strings bounded."""
    if depth > 6:
        return "…"
    if x is None or isinstance(x, bool | int):
        return x
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, str):
        return x[:300]
    if isinstance(x, bytes | bytearray | memoryview):
        return bytes(x[:64]).hex()
    if isinstance(x, dict):
        return {str(k)[:60]: json_safe(v, depth + 1) for k, v in list(x.items())[:40]}
    if isinstance(x, list | tuple):
        return [json_safe(v, depth + 1) for v in list(x)[:40]]
    return repr(x)[:100]


def propagate_leader(ld: LeaderState | None, dt_s: float) -> np.ndarray | None:
    """p₀ of leader state ``ld`` propagated by ``dt_s`` (p + v dt + u dt²/2; p itself when
    the mission is not running): (d,) [m]. None without a state, more than 1 s from it, or
    with vectors that do not agree in a dimension of 2 or 3 (what the monitor and the
    Foxglove view draw from)."""
    if ld is None or abs(dt_s) > 1.0:
        return None
    p = np.asarray(ld.p, dtype=float)
    if not len(p) == len(ld.v) == len(ld.u) or len(p) not in (2, 3):
        return None
    if not ld.running:
        return p
    return p + np.asarray(ld.v) * dt_s + 0.5 * np.asarray(ld.u) * dt_s * dt_s


@dataclass
class _Agent:
    id: int
    alive: bool | None = None  # None: no liveliness information yet
    ready: bool = False
    tel: Telemetry | None = None
    tel_rx_s: float = -math.inf
    truth: TruthSample | None = None
    truth_rx_s: float = -math.inf
    est_p: tuple[float, ...] | None = None  # own position in the newest beacon [m]
    est_rx_s: float = -math.inf
    delta_m: float | None = None
    beacon_err_m: float | None = None
    est_delta_m: float | None = None  # ‖δ_i‖ from its beacon (own p, slot, leader at stamp)


@dataclass
class _LogLine:
    seq: int  # 1, 2, ... in arrival order (a renderer prints only lines it has not shown)
    rx_s: float
    wall_s: float
    mission_t_s: float | None
    agent: int | None  # None: the ground or the leader
    kind: str
    level: str  # "info" | "warn"
    text: str
    data: dict[str, Any] = field(default_factory=dict)


class MonitorState:
    """Everything the monitor knows about one swarm, updated by the ``on_*`` methods."""

    def __init__(self, swarm: str, scenario: Scenario | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time, log_len: int = 200,
                 trend_len: int = 60, trend_period_s: float = 0.5,
                 stale_after_s: float = 2.0) -> None:
        self.swarm = swarm
        self.scenario = scenario
        self.clock = clock
        self.wall = wall
        self.stale_after_s = stale_after_s
        self.trend_period_s = trend_period_s
        self.agents: dict[int, _Agent] = {}
        if scenario is not None:
            for i in range(1, scenario.n_agents + 1):
                self.agents[i] = _Agent(i)
        self.leader: LeaderState | None = None
        self.leader_rx_s = -math.inf
        self.log: deque[_LogLine] = deque(maxlen=log_len)
        self.kinds: Counter[str] = Counter()
        self.malformed: Counter[str] = Counter()
        self.swaps = 0
        self._swap_txns: dict[tuple[int, str], None] = {}  # insertion-ordered set
        self.received = 0
        self._log_seq = 0
        self._trend: deque[tuple[float, float | None, float | None]] = deque(maxlen=trend_len)
        self._t0_s = clock()
        self._mission_started = False
        self.contacts = 0  # contact starts seen (the plant's events)
        self._contacts_active: dict[tuple[int, int], None] = {}
        self.drift_threshold_m = (drift_threshold_m(scenario.goals) if scenario is not None
                                  else None)

    # ------------------------------------------------------------------ helpers
    def _agent(self, agent_id: int) -> _Agent | None:
        """The agent's record; None (counted as malformed) once ``MAX_AGENTS`` are known."""
        a = self.agents.get(agent_id)
        if a is None:
            if len(self.agents) >= MAX_AGENTS:
                self.on_malformed("agent table", f"more than {MAX_AGENTS} agent ids")
                return None
            a = self.agents[agent_id] = _Agent(agent_id)
        return a

    def _count(self, kind: str) -> None:
        self.kinds[kind if kind in self.kinds or len(self.kinds) < MAX_KINDS else "other"] += 1

    def mission_time_s(self, now_s: float | None = None) -> float | None:
        """The leader's mission clock now (propagated from the newest sample), None before
        the mission runs."""
        ld = self.leader
        if ld is None or not ld.running:
            return None
        now = self.clock() if now_s is None else now_s
        return ld.t_us * 1e-6 + max(0.0, now - self.leader_rx_s)

    def _log(self, agent: int | None, kind: str, text: str, data: dict[str, Any] | None = None,
             level: str | None = None) -> None:
        now = self.clock()
        lvl = level or ("warn" if kind in WARN_KINDS else "info")
        self._log_seq += 1
        self.log.append(_LogLine(self._log_seq, now, self.wall(), self.mission_time_s(now),
                                 agent, kind, lvl, text, json_safe(data or {})))

    def _leader_at(self, dt_s: float) -> np.ndarray | None:
        """p₀ propagated by dt_s from the newest leader sample: (d,) [m]."""
        return propagate_leader(self.leader, dt_s)

    def _update_delta(self, a: _Agent) -> None:
        sc = self.scenario
        a.delta_m = None
        if sc is None or a.truth is None or a.tel is None or not 0 <= a.tel.slot < sc.n_agents:
            return
        p0 = self._leader_at(a.truth_rx_s - self.leader_rx_s)
        if p0 is None or p0.shape[0] != sc.dim:
            return
        p = np.asarray(a.truth.pos_m[: sc.dim])
        d = float(np.linalg.norm(p - p0 - sc.goals[a.tel.slot]))
        a.delta_m = d if math.isfinite(d) else None

    # ------------------------------------------------------------------ inputs
    def ingest(self, msg: object) -> None:
        """Dispatch a decoded message (gscommon.wire or a TruthSample)."""
        if isinstance(msg, Telemetry):
            self.on_telemetry(msg)
        elif isinstance(msg, TruthSample):
            self.on_truth(msg)
        elif isinstance(msg, LeaderState):
            self.on_leader(msg)
        elif isinstance(msg, Estimate):
            self.on_estimate(msg)
        elif isinstance(msg, Event):
            self.on_event(msg)
        elif isinstance(msg, CommandAck):
            self.on_ack(msg)
        elif isinstance(msg, Command):
            self.on_command(msg)
        else:
            self.on_malformed("unexpected", type(msg).__name__)

    def on_telemetry(self, msg: Telemetry) -> None:
        self.received += 1
        a = self._agent(msg.agent)
        if a is None:
            return
        a.tel = msg
        a.tel_rx_s = self.clock()
        self._update_delta(a)

    def on_truth(self, s: TruthSample) -> None:
        self.received += 1
        a = self._agent(s.vehicle_id)
        if a is None:
            return
        a.truth = s
        a.truth_rx_s = self.clock()
        self._update_delta(a)

    def on_leader(self, msg: LeaderState) -> None:
        self.received += 1
        self.leader = msg
        self.leader_rx_s = self.clock()
        for a in self.agents.values():  # truth that arrived before any leader sample
            if a.delta_m is None and a.truth is not None:
                self._update_delta(a)

    def on_estimate(self, msg: Estimate) -> None:
        """A beacon: estimator error of agents that do not hear the leader themselves."""
        self.received += 1
        a = self._agent(msg.agent)
        ld = self.leader
        if a is None:
            return
        a.est_p, a.est_rx_s = msg.p, self.clock()
        dim = len(msg.p)
        if ld is None or len(ld.p) != dim:
            return
        p0 = self._leader_at((msg.t_us - ld.stamp_us) * 1e-6)
        if p0 is None:
            a.beacon_err_m = a.est_delta_m = None
            return
        err = float(np.linalg.norm(np.asarray(msg.est[:dim]) - p0))
        a.beacon_err_m = err if math.isfinite(err) else None
        sc = self.scenario
        if sc is not None and sc.dim == dim and 0 <= msg.slot < sc.n_agents:
            d = float(np.linalg.norm(np.asarray(msg.p) - p0 - sc.goals[msg.slot]))
            a.est_delta_m = d if math.isfinite(d) else None

    def on_event(self, ev: Event) -> None:
        self.received += 1
        kind, d = ev.kind, ev.data
        self._count(kind)
        who = ev.agent if ev.agent > 0 else None
        if kind == EventKind.SWAP:
            key = (ev.agent, str(d.get("txn", "")))
            if not d.get("txn") or key not in self._swap_txns:
                self._swap_txns[key] = None
                if len(self._swap_txns) > MAX_TXNS:  # forget the oldest
                    del self._swap_txns[next(iter(self._swap_txns))]
                self.swaps += 1
            self._log(who, kind, swap_text(d), d)
            return
        if kind == EventKind.MISSION_START:
            self._mission_started = True
        if kind in QUIET_KINDS:
            return
        if kind == EventKind.CONTACT:
            self._on_contact(d)
            return
        try:
            text = event_text(ev)
        except Exception as exc:  # noqa: BLE001 - a display bug must not stop the monitor
            text = f"{kind} (unprintable data: {type(exc).__name__})"
        self._log(who, kind, text + late_text(d), d)

    def _on_contact(self, d: dict[str, Any]) -> None:
        pair = id_pair(d.get("vehicles"))
        phase = d.get("phase")
        if pair is not None and phase == "start":
            self.contacts += 1
            self._contacts_active[pair] = None
            if len(self._contacts_active) > MAX_TXNS:
                del self._contacts_active[next(iter(self._contacts_active))]
        elif pair is not None and phase == "end":
            self._contacts_active.pop(pair, None)
        self._log(None, EventKind.CONTACT, contact_text(d), d,
                  level="warn" if phase == "start" else "info")

    def on_ack(self, ack: CommandAck) -> None:
        self.received += 1
        kind = "ack" if ack.ok else "nack"
        self._count(kind)
        text = f"{'accepted' if ack.ok else 'REFUSED'} {ack.cmd} #{ack.seq}"
        if ack.detail:
            text += f" ({ack.detail})"
        self._log(ack.agent, kind, text, {"cmd": ack.cmd, "seq": ack.seq, "ok": ack.ok,
                                          "detail": ack.detail})

    def on_command(self, cmd: Command) -> None:
        self.received += 1
        self._count("cmd")
        to = "every agent" if cmd.target == 0 else f"agent {cmd.target}"
        self._log(None, "cmd", f"{cmd.cmd} #{cmd.seq} to {to}",
                  {"cmd": cmd.cmd, "seq": cmd.seq, "target": cmd.target})

    def on_liveliness(self, token: str, agent_id: int, up: bool) -> None:
        """A liveliness sample: ``token`` is "alive" or "ready"; PUT (up) or DELETE."""
        self.received += 1
        a = self._agent(agent_id)
        if a is None:
            return
        if token == "ready":
            a.ready = up
            return
        was = a.alive
        a.alive = up
        if up and was is not True:
            self._log(agent_id, "joined", "joined (alive token)")
        elif not up and was is not False:
            a.ready = False
            self._log(agent_id, "left", "left (alive token gone)")

    def on_malformed(self, source: str, reason: str = "") -> None:
        """A payload that did not decode on ``source`` (telemetry, truth, events, ...)."""
        first = sum(self.malformed.values()) == 0 or self.malformed[source] == 0
        self.malformed[source] += 1
        if first:  # one log line per source, the counters carry the rest
            self._log(None, "malformed", f"malformed payload on {source}: {reason[:100]}",
                      level="warn")

    # ------------------------------------------------------------------ outputs
    def _fresh(self, a: _Agent, now: float) -> bool:
        return a.tel is not None and now - a.tel_rx_s <= self.stale_after_s and a.alive is not False

    def swarm_sums(self, now_s: float | None = None) -> tuple[float | None, float | None]:
        """(V = Σ V_i, Σ‖δ_i‖²) over agents with fresh telemetry; None where nothing counts."""
        now = self.clock() if now_s is None else now_s
        fresh = [a for a in self.agents.values() if self._fresh(a, now)]
        vs = [v for a in fresh if a.tel is not None and (v := finite(a.tel.v_i)) is not None]
        ds = [a.delta_m for a in fresh if a.delta_m is not None]
        return (sum(vs) if vs else None, sum(d * d for d in ds) if ds else None)

    def closest_pair(self, now_s: float | None = None) -> dict[str, Any] | None:
        """The closest pair of agents now (see the module doc), None with fewer than two
        positions: {pair: [i, j], distance_m, source: "truth"|"estimates",
        min_separation_m, contact_m, below_min_separation, contact} (the last four None
        without a scenario)."""
        now = self.clock() if now_s is None else now_s
        live = [a for a in self.agents.values() if a.alive is not False]
        pts: list[tuple[int, tuple[float, ...]]] = [
            (a.id, a.truth.pos_m) for a in live
            if a.truth is not None and now - a.truth_rx_s <= self.stale_after_s]
        source = "truth"
        if len(pts) < 2:
            source = "estimates"
            pts = [(a.id, a.est_p) for a in live
                   if a.est_p is not None and now - a.est_rx_s <= self.stale_after_s]
            dims = Counter(len(p) for _, p in pts)
            if dims:
                dim = dims.most_common(1)[0][0]
                pts = [(i, p) for i, p in pts if len(p) == dim]
        if len(pts) < 2:
            return None
        d, ii, jj = closest_pairs(np.array([p for _, p in pts], dtype=float)[:, None, :])
        dist, i, j = float(d[0]), int(ii[0]), int(jj[0])
        if not math.isfinite(dist):
            return None
        a, b = sorted((pts[i][0], pts[j][0]))
        sc = self.scenario
        sep = sc.safety.min_separation_m if sc is not None else None
        contact = 2.0 * sc.safety.vehicle_radius_m if sc is not None else None
        return {"pair": [a, b], "distance_m": dist, "source": source,
                "min_separation_m": sep, "contact_m": contact,
                "below_min_separation": dist < sep if sep is not None else None,
                "contact": dist < contact if contact is not None else None}

    def drift(self, a: _Agent, now: float) -> tuple[float | None, str | None, bool]:
        """(‖δ_i‖ against the leader [m], its source "truth"|"estimate", flagged): from fresh
        truth where available, else from a fresh beacon; flagged only while the mission
        runs and above the threshold."""
        if a.delta_m is not None and now - a.truth_rx_s <= self.stale_after_s:
            d, src = a.delta_m, "truth"
        elif a.est_delta_m is not None and now - a.est_rx_s <= self.stale_after_s:
            d, src = a.est_delta_m, "estimate"
        else:
            return None, None, False
        thr = self.drift_threshold_m
        running = self.leader is not None and self.leader.running
        return d, src, bool(running and thr is not None and a.alive is not False and d > thr)

    def overall(self, now_s: float | None = None) -> dict[str, Any]:
        """The snapshot's ``status``: ``ok``, or ``warn`` with what is flagged (agents not
        ``ok``, formation drift, separation below the minimum, contacts)."""
        now = self.clock() if now_s is None else now_s
        flags: list[str] = []
        drifting = [a.id for a in self.agents.values() if self.drift(a, now)[2]]
        if drifting:
            flags.append("drift " + ",".join(map(str, drifting)))
        bad: dict[str, list[int]] = {}
        for a in sorted(self.agents.values(), key=lambda a: a.id):
            if (st := self._agent_status(a, now)) not in ("ok", "drift"):
                bad.setdefault(st, []).append(a.id)
        flags += [f"{st} {','.join(map(str, ids))}" for st, ids in sorted(bad.items())]
        flags += [f"slot {c['slot']} held by {'+'.join(map(str, c['agents']))}"
                  for c in self.slot_conflicts(now)]
        c = self.closest_pair(now)
        if c is not None and c.get("contact"):
            flags.append("contact")
        elif c is not None and c.get("below_min_separation"):
            flags.append("below_min_separation")
        if self.contacts:
            flags.append(f"contacts {self.contacts}")
        return {"overall": "warn" if flags else "ok", "flags": flags,
                "drift_threshold_m": self.drift_threshold_m
                if self.drift_threshold_m is not None and math.isfinite(self.drift_threshold_m)
                else None, "drifting": drifting}

    def tick(self) -> None:
        """Record a trend point (V, Σ‖δ‖²) if one is due; call after each batch of input."""
        now = self.clock()
        if self._trend and now - self._trend[-1][0] < self.trend_period_s:
            return
        v, d2 = self.swarm_sums(now)
        self._trend.append((now, v, d2))

    @property
    def seen_anything(self) -> bool:
        return self.received > 0

    def complete(self) -> bool:
        """Every scenario follower has telemetry (and truth, once any truth is published),
        and the leader has been heard."""
        if self.scenario is None or self.leader is None:
            return False
        want = range(1, self.scenario.n_agents + 1)
        any_truth = any(a.truth is not None for a in self.agents.values())
        return all(self.agents[i].tel is not None and
                   (not any_truth or self.agents[i].truth is not None) for i in want)

    def snapshot(self, events: int = 50) -> dict[str, Any]:
        """The monitor's view now, JSON-serialisable (``json.dumps(..., allow_nan=False)``).

        Schema ``goalswap.monitor/1``::

          schema: "goalswap.monitor/1"   swarm: str   scenario: str | null
          wall_unix_s: float             uptime_s: float (since the monitor started)
          mission: {t_s: float|null, leader: "running"|"waiting"|"silent"|"unseen"|
                    "lost"|"restarted"|"ended" (the last three as the followers report),
                    leader_age_s: float|null}
          expected: int|null (scenario followers)   alive: int (alive tokens)
          seen: int (agents with telemetry)
          swaps: int (committed swaps seen since this monitor started, one per transaction)
          V: float|null (Σ V_i)   sum_delta_sq: float|null (Σ‖δ‖² [m²], needs the scenario)
          trend: {period_s, V: [float|null], sum_delta_sq: [float|null]} (oldest first)
          slot_conflicts: [{slot, agents: [int]}] (a slot that several live agents hold)
          closest: {pair: [i, j], distance_m, source: "truth"|"estimates",
                    min_separation_m|null, contact_m|null, below_min_separation: bool|null,
                    contact: bool|null} | null   (see closest_pair)
          contacts: {seen: int (contact starts), active: [[i, j]]} (the plant's events)
          status: {overall: "ok"|"warn", flags: [str] (e.g. "drift 2,3", "vehicle 1",
                   "no_leader_path 2" (the agents of each status that is not ok), "slot 3
                   held by 3+5", "below_min_separation", "contacts 1"),
                   drift_threshold_m: float|null, drifting: [int]}
          malformed: {total: int, by_source: {source: int}}
          event_counts: {kind: int}
          agents: [{id, slot (1-based)|null, epoch|null, alive: bool|null, ready: bool,
                    status: "ok"|"drift"|"stale"|"left"|"silent"|"unknown"|"vehicle"|"joining"|
                            "beaten"|"out"|"no_leader_path",
                    slot_state: "held"|"joining"|"beaten"|"out"|null,
                    leader_path: bool|null (its control graph reaches the leader),
                    vehicle: str|null, assignment: bool|null, neighbours: [int],
                    e1_m, e2_m_s, v_i, delta_m, est_err_m, est_err_src: "agent"|"beacon"|null,
                    drift_m: float|null (‖δ_i‖ from truth, else from its beacon),
                    drift_src: "truth"|"estimate"|null, drift: bool (flagged),
                    loop_hz, late_p50_ms, late_p99_ms, lat_p50_ms, lat_p99_ms, cpu_pct,
                    rx_per_s, telemetry_age_s: float|null,
                    safety_active: bool|null (the collision filter changed the command in
                    the last 0.25 s), closest_m: float|null (nearest neighbour it hears)}]
                   (numbers: float | null)
          events: [{seq, age_s, wall_unix_s, mission_t_s|null, agent|null, kind,
                    level: "info"|"warn", text, data: {...}}]  (oldest first, at most
                    ``events``; seq increases by one per logged line)
        """
        now = self.clock()
        sc = self.scenario
        ld = self.leader
        v, d2 = self.swarm_sums(now)
        mt = self.mission_time_s(now)
        return {
            "schema": SCHEMA,
            "swarm": self.swarm,
            "scenario": sc.name if sc is not None else None,
            "wall_unix_s": round(self.wall(), 3),
            "uptime_s": round(now - self._t0_s, 3),
            "mission": {"t_s": round(mt, 3) if mt is not None else None,
                        "leader": self._leader_status(now),
                        "leader_age_s": (round(now - self.leader_rx_s, 3) if ld is not None
                                         else None)},
            "expected": sc.n_agents if sc is not None else None,
            "alive": sum(1 for a in self.agents.values() if a.alive),
            "seen": sum(1 for a in self.agents.values() if a.tel is not None),
            "swaps": self.swaps,
            "V": v, "sum_delta_sq": d2,
            "trend": {"period_s": self.trend_period_s,
                      "V": [p[1] for p in self._trend],
                      "sum_delta_sq": [p[2] for p in self._trend]},
            "closest": self.closest_pair(now),
            "slot_conflicts": self.slot_conflicts(now),
            "status": self.overall(now),
            "contacts": {"seen": self.contacts,
                         "active": [list(p) for p in self._contacts_active]},
            "malformed": {"total": sum(self.malformed.values()),
                          "by_source": dict(self.malformed)},
            "event_counts": dict(self.kinds),
            "agents": [self._agent_row(self.agents[aid], now) for aid in sorted(self.agents)],
            "events": self._event_rows(events, now),
        }

    def _agent_status(self, a: _Agent, now: float) -> str:
        """The snapshot's ``status`` of one agent (see :meth:`snapshot`)."""
        t = a.tel
        sc = self.scenario
        if a.alive is False:
            return "left"
        if t is None:
            return "silent"
        if now - a.tel_rx_s > self.stale_after_s:
            return "stale"
        if sc is not None and a.id > sc.n_agents:
            return "unknown"
        if parse_vehicle(t.vehicle).state in _BAD_VEHICLE_STATES:
            return "vehicle"
        if t.slot_state != "held":  # joining, beaten (lost its slot), out (none vacant)
            return t.slot_state
        if not t.leader_path:
            return "no_leader_path"
        return "drift" if self.drift(a, now)[2] else "ok"

    def slot_conflicts(self, now_s: float | None = None) -> list[dict[str, Any]]:
        """Slots that two or more fresh, alive agents say they hold (``slot_state`` held):
        the protocol's safety invariant broken, or the moment before it resolves."""
        now = self.clock() if now_s is None else now_s
        by_slot: dict[int, list[int]] = {}
        for a in self.agents.values():
            t = a.tel
            if (t is None or a.alive is False or t.slot_state != "held"
                    or now - a.tel_rx_s > self.stale_after_s):
                continue
            by_slot.setdefault(slot_id(t.slot), []).append(a.id)
        return [{"slot": k, "agents": sorted(v)} for k, v in sorted(by_slot.items())
                if len(v) > 1]

    def _agent_row(self, a: _Agent, now: float) -> dict[str, Any]:
        """One entry of the snapshot's ``agents``."""
        t = a.tel
        age = now - a.tel_rx_s if t is not None else None
        own_err = _opt(t.est_err) if t is not None else None
        est_err, src = ((own_err, "agent") if own_err is not None else
                        (a.beacon_err_m, "beacon") if a.beacon_err_m is not None else
                        (None, None))
        drift_m, drift_src, drifting = self.drift(a, now)
        return {
            "id": a.id,
            "slot": slot_id(t.slot) if t is not None else None,
            "epoch": t.epoch if t is not None else None,
            "alive": a.alive, "ready": a.ready, "status": self._agent_status(a, now),
            "vehicle": t.vehicle if t is not None else None,
            "assignment": t.assignment if t is not None else None,
            "neighbours": list(t.neighbours) if t is not None else [],
            "e1_m": finite(t.e1) if t else None,
            "e2_m_s": finite(t.e2) if t else None,
            "v_i": finite(t.v_i) if t else None,
            "delta_m": a.delta_m,
            "drift_m": drift_m, "drift_src": drift_src, "drift": drifting,
            "est_err_m": est_err, "est_err_src": src,
            "loop_hz": finite(t.loop_hz) if t else None,
            "late_p50_ms": _opt(t.late_p50_ms) if t else None,
            "late_p99_ms": _opt(t.late_p99_ms) if t else None,
            "lat_p50_ms": _opt(t.lat_p50_ms) if t else None,
            "lat_p99_ms": _opt(t.lat_p99_ms) if t else None,
            "cpu_pct": _opt(t.cpu_pct) if t else None,
            "rx_per_s": finite(t.rx_per_s) if t else None,
            "telemetry_age_s": round(age, 3) if age is not None else None,
            "safety_active": t.safety_active if t is not None else None,
            "closest_m": _opt(t.closest_m) if t is not None else None,
            "slot_state": t.slot_state if t is not None else None,
            "leader_path": t.leader_path if t is not None else None,
        }

    def _leader_status(self, now: float) -> str:
        """The snapshot's ``mission.leader`` (see :meth:`snapshot`)."""
        ld = self.leader
        if ld is None:
            leader = "unseen"
        elif now - self.leader_rx_s > self.stale_after_s:
            leader = "silent"
        else:
            return "running" if ld.running else "waiting"
        # what the followers' leader watch concluded (agent/leader_watch.py), so a monitor
        # started after the leader died does not say "mission not started"
        held = {parse_vehicle(a.tel.vehicle).hold_reason for a in self.agents.values()
                if a.tel is not None}
        for reason, word in ((HoldReason.LEADER_RESTARTED, "restarted"),
                             (HoldReason.LEADER_LOST, "lost"), (HoldReason.MISSION_END, "ended")):
            if reason in held:
                return word
        return leader

    def _event_rows(self, events: int, now: float) -> list[dict[str, Any]]:
        """The newest ``events`` log lines, oldest first."""
        evs = list(self.log)[-events:] if events > 0 else []
        return [{"seq": e.seq, "age_s": round(now - e.rx_s, 3),
                 "wall_unix_s": round(e.wall_s, 3),
                 "mission_t_s": round(e.mission_t_s, 3) if e.mission_t_s is not None else None,
                 "agent": e.agent, "kind": e.kind, "level": e.level, "text": e.text,
                 "data": e.data} for e in evs]
