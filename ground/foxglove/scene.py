"""The swarm as Foxglove messages: decoded goalswap messages in, encoded Foxglove messages out.

Pure (no sockets, no clock): :class:`SceneBuilder` is fed the messages a ground process
decoded (telemetry, ground truth, leader state, estimate beacons, events, liveliness) with
their receive time, and returns :class:`FoxOut` records — topic, schema, encoded bytes and
log time — that the live server (``ground/foxglove/server.py``) hands to the Foxglove SDK and
the recorder (``ground/recording/record.py``) writes into its MCAP file. One module builds
both, so a recording replays in Foxglove as the live view showed it (docs/foxglove.md).

Channels (:data:`CHANNELS`; every topic, schema, field and rate in docs/foxglove.md):
  ``/scene`` ``foxglove.SceneUpdate`` (protobuf) and ``/tf`` ``foxglove.FrameTransforms``
  every ``period_s``; ``/metrics`` (JSON) V and Σ‖δ‖² every ``period_s``; ``/log``
  ``foxglove.Log``: swaps and the other logged events, on arrival;
  ``/agent/<id>/telemetry`` and ``/agent/<id>/events`` (JSON, the recording's
  ``goalswap.Telemetry`` / ``goalswap.Event`` JSON schemas under the names
  ``goalswap.foxglove.Telemetry`` / ``goalswap.foxglove.Event``), on arrival.

Frames: everything is in ``world``, the paper frame (x north, y west, z up: right-handed
and z-up, as Foxglove's 3-D panel expects); ``/tf`` gives ``world -> leader`` (the leader's
position, no rotation) so the panel can follow the leader. 2-D scenarios are drawn in the
plane the vehicles hover in: the leader, the goals and the estimates at the median of the
vehicles' true altitude.

Quantities (those of ``goalswap monitor``, ground/monitor/state.py, over the agents this
builder holds: docs/foxglove.md, "/metrics"): p₀ is the newest
leader state propagated to the time it is used (p + v dt + u dt²/2, at most 1 s); the goal of
agent i is p₀ + G[slot_i]; V = Σ V_i over agents whose telemetry is at most
``stale_after_s`` old; Σ‖δ_i‖² with δ_i = p_i − p₀ − G[slot_i] from ground truth (p₀ at the
truth sample's arrival) over agents with fresh truth and a known slot.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from foxglove import Schema
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from foxglove.messages import Duration as FoxDuration

from ground.monitor.state import QUIET_KINDS, WARN_KINDS, propagate_leader
from ground.monitor.text import event_text, late_text, swap_text
from ground.recording.schemas import schema_bytes, to_json
from gscommon.kinds import EventKind
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample
from gscommon.wire import Estimate, Event, LeaderState, Telemetry

__all__ = ["CHANNELS", "FRAME_LEADER", "FRAME_WORLD", "METRICS_SCHEMA", "FoxChannel", "FoxOut",
           "SceneBuilder", "agent_channel", "agent_topic", "arrow_quaternion"]

FRAME_WORLD = "world"
FRAME_LEADER = "leader"
SCENE, TF, METRICS, LOG = "/scene", "/tf", "/metrics", "/log"
DEFAULT_PERIOD_S = 0.1  # 10 Hz: twice the truth's 20 Hz would only cost CPU
STALE_S = 2.0  # telemetry older than this does not count in V (as the monitor)
TRUTH_STALE_S = 1.0  # a vehicle whose truth is older is drawn grey
ENTITY_LIFETIME_S = 1.0  # an entity not refreshed for this long disappears (a gone vehicle)
MAX_AGENTS = 1024  # what a confused publisher can make us remember
_NS = 1_000_000_000


@dataclass(frozen=True)
class FoxChannel:
    """A channel's topic and schema, as MCAP and the Foxglove SDK want them."""

    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" | "jsonschema"
    schema_data: bytes = field(repr=False)
    message_encoding: str  # "protobuf" | "json"

    def sdk_schema(self) -> Schema:
        return Schema(name=self.schema_name, encoding=self.schema_encoding,
                      data=self.schema_data)


@dataclass(frozen=True)
class FoxOut:
    """One encoded message on ``channel`` at ``log_time_ns`` (unix ns)."""

    channel: FoxChannel
    data: bytes
    log_time_ns: int


def _proto(topic: str, schema: Schema) -> FoxChannel:
    return FoxChannel(topic, schema.name, schema.encoding, bytes(schema.data), "protobuf")


METRICS_SCHEMA = {
    "title": "goalswap.foxglove.Metrics",
    "description": "Swarm-wide figures, as goalswap monitor computes them (docs/foxglove.md)",
    "type": "object",
    "properties": {
        "t_mission_s": {"type": ["number", "null"], "description": "mission clock [s]"},
        "V": {"type": ["number", "null"], "description": "sum of V_i (eq. 8), fresh telemetry"},
        "sum_delta_sq": {"type": ["number", "null"],
                         "description": "sum of |delta_i|^2 [m^2] from ground truth"},
        "swaps": {"type": "integer", "description": "committed exchanges seen so far"},
        "vehicles": {"type": "integer", "description": "vehicles with fresh ground truth"},
        "max_estimate_error_m": {"type": ["number", "null"],
                                 "description": "max |p_hat0_i - p0| over the beacons [m]"},
    },
}

CHANNELS = {
    SCENE: _proto(SCENE, SceneUpdate.get_schema()),
    TF: _proto(TF, FrameTransforms.get_schema()),
    LOG: _proto(LOG, Log.get_schema()),
    METRICS: FoxChannel(METRICS, "goalswap.foxglove.Metrics", "jsonschema",
                        json.dumps(METRICS_SCHEMA, separators=(",", ":")).encode(), "json"),
}
_JSON_KINDS = {"telemetry": "Telemetry", "events": "Event"}


def agent_topic(agent: int, what: str) -> str:
    """``/agent/<id>/telemetry`` or ``/agent/<id>/events``."""
    return f"/agent/{agent}/{what}"


def agent_channel(agent: int, what: str) -> FoxChannel:
    """The JSON channel ``/agent/<id>/<what>`` (``telemetry`` or ``events``)."""
    kind = _JSON_KINDS[what]
    # not the raw channels' schema name: the recording's reader must not take these copies
    # for the agents' own messages (ground/recording/reader.py reads goalswap.<Kind>)
    return FoxChannel(agent_topic(agent, what), f"goalswap.foxglove.{kind}", "jsonschema",
                      schema_bytes(kind), "json")


# a colour per agent (tab10), the leader's, the graph's
_PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
            (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5),
            (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
_GREY = Color(r=0.6, g=0.6, b=0.6, a=0.5)
_LEADER = Color(r=0.85, g=0.1, b=0.1, a=1.0)
_EDGE = Color(r=0.7, g=0.7, b=0.7, a=0.9)
_LEADER_LINK = Color(r=0.85, g=0.1, b=0.1, a=0.6)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _color(agent: int, alpha: float = 1.0) -> Color:
    r, g, b = _PALETTE[(agent - 1) % len(_PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


def arrow_quaternion(d: Sequence[float]) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) turning +x (a Foxglove arrow's axis) onto the
    direction ``d`` (3,) — any length > 0. Opposite to +x: half a turn about z."""
    v = np.asarray(d, dtype=float)
    n = float(np.linalg.norm(v))
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"expected a finite non-zero direction, found {tuple(v)}")
    u = v / n
    # 1 + x̂·u, without the cancellation near -x: 1 + u_x = (u_y² + u_z²) / (1 - u_x)
    w = 1.0 + u[0] if u[0] >= 0 else (u[1] * u[1] + u[2] * u[2]) / (1.0 - u[0])
    if w == 0.0:
        return (0.0, 0.0, 1.0, 0.0)
    q = (0.0, float(-u[2]), float(u[1]), float(w))  # (x̂ × u, 1 + x̂·u), normalised
    # math.hypot scales before squaring: near -x every part can be subnormal (d = (-1, 0,
    # 4e-161)), where squaring underflows and numpy's norm came out 0.07 % short
    nq = math.hypot(*q)
    return (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)


def _finite(x: float | None) -> float | None:
    """JSON has no NaN or infinity: such a figure is unknown (None)."""
    return x if x is not None and math.isfinite(x) else None


def _stamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // _NS, nsec=t_ns % _NS)


def _pose(p: Sequence[float] | np.ndarray, q: Quaternion = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=q)


def _pt(p: Sequence[float] | np.ndarray) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


@dataclass
class _Agent:
    truth: TruthSample | None = None
    truth_rx_ns: int = 0
    tel: Telemetry | None = None
    tel_rx_ns: int = 0
    slot: int | None = None  # 0-based index, from the newest telemetry or beacon
    est_p0: tuple[float, ...] | None = None  # p̂₀ of the newest beacon
    est_t_us: int = 0
    alive: bool | None = None


@dataclass
class SceneBuilder:
    """The swarm's Foxglove view (module doc). ``scenario`` gives goals, the control graph
    and the vehicle radius; without one only vehicles, the leader and its estimates are
    drawn. Feed it with :meth:`take` / :meth:`on_liveliness`; :meth:`frame` draws."""

    scenario: Scenario | None = None
    period_s: float = DEFAULT_PERIOD_S
    agents: dict[int, _Agent] = field(default_factory=dict)
    leader: LeaderState | None = None
    leader_rx_ns: int = 0
    swaps: int = 0
    _next_frame_ns: int = 0
    _channels: dict[str, FoxChannel] = field(default_factory=dict)
    _swap_txns: set[tuple[int, str]] = field(default_factory=set)

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"period_s: expected > 0, found {self.period_s}")
        if self.scenario is not None:
            for i in range(1, self.scenario.n_agents + 1):
                self.agents[i] = _Agent()

    # ------------------------------------------------------------------ inputs
    def _agent(self, agent: int) -> _Agent | None:
        a = self.agents.get(agent)
        if a is None and 0 < agent and len(self.agents) < MAX_AGENTS:
            a = self.agents[agent] = _Agent()
        return a

    def take(self, msg: object, rx_ns: int, json_data: bytes | None = None) -> list[FoxOut]:
        """Take one decoded message (its sender already checked against its key) received
        at ``rx_ns``; returns what goes out at once (telemetry, events, log lines).
        ``json_data``: the message's ``to_json`` when the caller has it (the recorder's
        convert() made it), so it is not encoded twice."""
        if isinstance(msg, TruthSample):
            if (a := self._agent(msg.vehicle_id)) is not None:
                a.truth, a.truth_rx_ns = msg, rx_ns
        elif isinstance(msg, LeaderState):
            self.leader, self.leader_rx_ns = msg, rx_ns
        elif isinstance(msg, Estimate):
            if (a := self._agent(msg.agent)) is not None:
                a.slot, a.est_p0, a.est_t_us = msg.slot, tuple(msg.est[: len(msg.p)]), msg.t_us
        elif isinstance(msg, Telemetry):
            if (a := self._agent(msg.agent)) is not None:
                a.tel, a.tel_rx_ns, a.slot = msg, rx_ns, msg.slot
                try:
                    data = to_json(msg) if json_data is None else json_data
                    return [self._json(msg.agent, "telemetry", data, rx_ns)]
                except (TypeError, ValueError):  # not representable as JSON: no copy
                    return []
        elif isinstance(msg, Event):
            return self._event(msg, rx_ns, json_data)
        return []

    def on_liveliness(self, agent: int, up: bool) -> None:
        if (a := self._agent(agent)) is not None:
            a.alive = up

    def _json(self, agent: int, what: str, data: bytes, t_ns: int) -> FoxOut:
        topic = agent_topic(agent, what)
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = agent_channel(agent, what)
        return FoxOut(ch, data, t_ns)

    def _event(self, ev: Event, rx_ns: int, data: bytes | None = None) -> list[FoxOut]:
        out: list[FoxOut] = []
        if data is None:
            try:
                data = to_json(ev)
            except (TypeError, ValueError):  # a non-JSON value inside data: no JSON copy
                data = None
        if data is not None and ev.agent > 0 and self._agent(ev.agent) is not None:
            out.append(self._json(ev.agent, "events", data, rx_ns))
        if ev.kind == EventKind.SWAP:
            key = (ev.agent, str(ev.data.get("txn", "")))
            if not key[1] or key not in self._swap_txns:
                if len(self._swap_txns) < 65536:
                    self._swap_txns.add(key)
                self.swaps += 1
            text, level = swap_text(ev.data), LogLevel.Info
        elif ev.kind in QUIET_KINDS:
            return out
        else:
            try:
                text = event_text(ev) + late_text(ev.data)
            except Exception as exc:  # noqa: BLE001 - a display bug must not stop the view
                text = f"{ev.kind} (unprintable data: {type(exc).__name__})"
            level = LogLevel.Warning if ev.kind in WARN_KINDS else LogLevel.Info
        who = f"agent {ev.agent}" if ev.agent > 0 else "leader/plant"
        log = Log(timestamp=_stamp(rx_ns), level=level, message=text, name=who)
        out.append(FoxOut(CHANNELS[LOG], log.encode(), rx_ns))
        return out

    # ------------------------------------------------------------------ outputs
    def due(self, now_ns: int) -> bool:
        """True when :meth:`frame` should draw again (every ``period_s``)."""
        return now_ns >= self._next_frame_ns

    def leader_at(self, t_ns: int) -> np.ndarray | None:
        """p₀ at wall time ``t_ns`` from the newest leader state: (d,) [m]; None without
        one or more than 1 s from it."""
        return propagate_leader(self.leader, (t_ns - self.leader_rx_ns) / _NS)

    def _lift(self, p: np.ndarray, z: float) -> np.ndarray:
        """A point of the scenario's space in the 3-D world (2-D: at altitude ``z``)."""
        return np.array([p[0], p[1], z]) if p.shape[0] == 2 else p[:3]

    def _fresh_truth(self, now_ns: int) -> dict[int, np.ndarray]:
        return {i: np.asarray(a.truth.pos_m, dtype=float) for i, a in self.agents.items()
                if a.truth is not None and now_ns - a.truth_rx_ns <= TRUTH_STALE_S * _NS
                and a.alive is not False}

    def metrics(self, now_ns: int) -> dict[str, float | int | None]:
        """The ``/metrics`` message (METRICS_SCHEMA) at ``now_ns``."""
        ld = self.leader
        t_mission = (ld.t_us * 1e-6 + max(0.0, (now_ns - self.leader_rx_ns) / _NS)
                     if ld is not None and ld.running else None)
        vs = [a.tel.v_i for a in self.agents.values()
              if a.tel is not None and now_ns - a.tel_rx_ns <= STALE_S * _NS
              and a.alive is not False and math.isfinite(a.tel.v_i) and a.tel.v_i >= 0]
        ds: list[float] = []
        errs: list[float] = []
        sc = self.scenario
        for a in self.agents.values():
            if (sc is not None and a.truth is not None and a.slot is not None
                    and 0 <= a.slot < sc.n_agents and a.alive is not False
                    and now_ns - a.truth_rx_ns <= STALE_S * _NS):
                p0 = self.leader_at(a.truth_rx_ns)
                if p0 is not None and p0.shape[0] == sc.dim:
                    d = np.asarray(a.truth.pos_m[: sc.dim]) - p0 - sc.goals[a.slot]
                    ds.append(float(d @ d))
            if a.est_p0 is not None and ld is not None:
                p0 = self.leader_at(self.leader_rx_ns + (a.est_t_us - ld.stamp_us) * 1000)
                if p0 is not None and p0.shape[0] == len(a.est_p0):
                    errs.append(float(np.linalg.norm(np.asarray(a.est_p0) - p0)))
        return {"t_mission_s": _finite(t_mission), "V": _finite(sum(vs) if vs else None),
                "sum_delta_sq": _finite(sum(ds) if ds else None), "swaps": self.swaps,
                "vehicles": len(self._fresh_truth(now_ns)),
                "max_estimate_error_m": _finite(max(errs) if errs else None)}

    def frame(self, now_ns: int) -> list[FoxOut]:
        """The scene, the leader's transform and the metrics at ``now_ns``."""
        self._next_frame_ns = now_ns + int(self.period_s * _NS)
        pos = self._fresh_truth(now_ns)
        plane_z = float(np.median([p[2] for p in pos.values()])) if pos else 0.0
        p0 = self.leader_at(now_ns)
        p0w = self._lift(p0, plane_z) if p0 is not None else None
        ents = [*self._vehicles(now_ns, pos), *self._goals(now_ns, pos, p0, plane_z),
                *self._graph(now_ns, pos, p0w), *self._leader(now_ns, p0w, plane_z)]
        out = [FoxOut(CHANNELS[SCENE], SceneUpdate(entities=ents).encode(), now_ns)]
        if p0w is not None:
            tf = FrameTransform(timestamp=_stamp(now_ns), parent_frame_id=FRAME_WORLD,
                                child_frame_id=FRAME_LEADER,
                                translation=Vector3(x=float(p0w[0]), y=float(p0w[1]),
                                                    z=float(p0w[2])), rotation=_IDENTITY)
            out.append(FoxOut(CHANNELS[TF], FrameTransforms(transforms=[tf]).encode(), now_ns))
        m = json.dumps(self.metrics(now_ns), allow_nan=False, separators=(",", ":")).encode()
        out.append(FoxOut(CHANNELS[METRICS], m, now_ns))
        return out

    def _entity(self, now_ns: int, eid: str, **prims: object) -> SceneEntity:
        return SceneEntity(timestamp=_stamp(now_ns), frame_id=FRAME_WORLD, id=eid,
                           lifetime=FoxDuration(sec=int(ENTITY_LIFETIME_S), nsec=0),
                           **prims)  # type: ignore[arg-type]

    def _radius(self) -> float:
        sc = self.scenario
        return sc.safety.vehicle_radius_m if sc is not None else 0.1

    def _vehicles(self, now_ns: int, pos: dict[int, np.ndarray]) -> Iterable[SceneEntity]:
        r = self._radius()
        for i, a in sorted(self.agents.items()):
            if a.truth is None:
                continue
            p = np.asarray(a.truth.pos_m, dtype=float)
            fresh = i in pos
            color = _color(i) if fresh else _GREY
            label = f"{i}" + (f" s{a.slot + 1}" if a.slot is not None else "")
            if not fresh:
                label += " (stale)" if a.alive is not False else " (gone)"
            yield self._entity(
                now_ns, f"vehicle/{i}",
                spheres=[SpherePrimitive(pose=_pose(p), size=Vector3(x=2 * r, y=2 * r, z=2 * r),
                                         color=color)],
                texts=[TextPrimitive(pose=_pose(p + np.array([0.0, 0.0, 2 * r])),
                                     billboard=True, font_size=14.0, scale_invariant=True,
                                     color=color, text=label)])

    def _goals(self, now_ns: int, pos: dict[int, np.ndarray], p0: np.ndarray | None,
               plane_z: float) -> Iterable[SceneEntity]:
        sc = self.scenario
        if sc is None or p0 is None or p0.shape[0] != sc.dim:
            return
        s = self._radius()
        for i, a in sorted(self.agents.items()):
            if a.slot is None or not 0 <= a.slot < sc.n_agents:
                continue
            g = self._lift(p0 + sc.goals[a.slot], plane_z)
            yield self._entity(now_ns, f"goal/{i}", cubes=[CubePrimitive(
                pose=_pose(g), size=Vector3(x=s, y=s, z=s), color=_color(i, 0.45))])
            L = float(np.linalg.norm(g - pos[i])) if i in pos else 0.0
            if 1e-6 < L < 1e6:  # on its goal: no arrow; absurd distances neither
                head = min(0.25 * L, 0.12)
                x, y, z, w = arrow_quaternion(g - pos[i])
                yield self._entity(now_ns, f"assignment/{i}", arrows=[ArrowPrimitive(
                    pose=_pose(pos[i], Quaternion(x=x, y=y, z=z, w=w)),
                    shaft_length=L - head, shaft_diameter=0.02, head_length=head,
                    head_diameter=0.06, color=_color(i, 0.9))])

    def _slot_holders(self) -> dict[int, int]:
        """Slot index -> the agent holding it (the lowest id if two claim it)."""
        held: dict[int, int] = {}
        for i, a in sorted(self.agents.items(), reverse=True):
            if a.slot is not None and a.alive is not False:
                held[a.slot] = i
        return held

    def _graph(self, now_ns: int, pos: dict[int, np.ndarray],
               p0w: np.ndarray | None) -> Iterable[SceneEntity]:
        sc = self.scenario
        if sc is None:
            return
        held = self._slot_holders()
        pts: list[Point3] = []
        for si, sj in sc.edges:
            ai, aj = held.get(si - 1, 0), held.get(sj - 1, 0)
            if ai in pos and aj in pos:
                pts += [_pt(pos[ai]), _pt(pos[aj])]
        links: list[Point3] = []
        if p0w is not None:
            for s in sc.leader_linked:
                if (ai := held.get(s - 1, 0)) in pos:
                    links += [_pt(p0w), _pt(pos[ai])]
        lines = []
        if pts:
            lines.append(LinePrimitive(type=LinePrimitiveLineType.LineList, pose=_pose((0, 0, 0)),
                                       thickness=2.0, scale_invariant=True, points=pts,
                                       color=_EDGE))
        if links:
            lines.append(LinePrimitive(type=LinePrimitiveLineType.LineList, pose=_pose((0, 0, 0)),
                                       thickness=2.0, scale_invariant=True, points=links,
                                       color=_LEADER_LINK))
        if lines:
            yield self._entity(now_ns, "control_graph", lines=lines)

    def _leader(self, now_ns: int, p0w: np.ndarray | None,
                plane_z: float) -> Iterable[SceneEntity]:
        if p0w is None:
            return
        r = self._radius()
        yield self._entity(
            now_ns, "leader",
            spheres=[SpherePrimitive(pose=_pose(p0w), size=Vector3(x=r, y=r, z=r),
                                     color=_LEADER)],
            texts=[TextPrimitive(pose=_pose(p0w + np.array([0.0, 0.0, 2 * r])), billboard=True,
                                 font_size=14.0, scale_invariant=True, color=_LEADER,
                                 text="leader")])
        ests = [self._lift(np.asarray(a.est_p0), plane_z) for a in self.agents.values()
                if a.est_p0 is not None and a.alive is not False
                and len(a.est_p0) in (2, 3) and all(map(math.isfinite, a.est_p0))]
        if not ests:
            return
        spread = max(float(np.linalg.norm(e - p0w)) for e in ests)
        small = 0.4 * r
        prims = [SpherePrimitive(pose=_pose(e), size=Vector3(x=small, y=small, z=small),
                                 color=Color(r=0.85, g=0.1, b=0.1, a=0.7)) for e in ests]
        d = 2 * spread
        prims.append(SpherePrimitive(pose=_pose(p0w), size=Vector3(x=d, y=d, z=d),
                                     color=Color(r=0.85, g=0.1, b=0.1, a=0.15)))
        yield self._entity(now_ns, "leader_estimates", spheres=prims)
