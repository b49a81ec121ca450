"""What ``goalswap record`` writes for each zenoh sample: pure conversion of our msgpack
payloads to JSON messages with a JSON Schema per message kind (MCAP ``jsonschema`` /
``json``, which Foxglove Studio and the ``mcap`` CLI read without a plug-in).

One channel per key expression (topic = the key, e.g. ``gs/s1/ctl/3``); its kind follows
from the key (``leader/state`` -> LeaderState, ``est/<cell>/<id>`` and ``ctl/<id>`` ->
Estimate, ``swap/<dest>/<src>`` -> Swap, ``telemetry/<id>`` -> Telemetry, ``events/<id>`` ->
Event, ``cmd`` -> Command, ``ack/<id>`` -> CommandAck, ``truth/<id>`` -> Truth,
``plant/stats`` -> PlantStats), or, for a key outside that table, from the payload. The JSON
object mirrors the message dataclass field by field (gscommon/wire.py, gscommon/truth.py,
gscommon/plant_stats.py), so :func:`message_from_json` gives the dataclass back; tuples
become arrays and units are those of the dataclass (integer microseconds ``t_us``, metres,
paper frame). Ids are 1-based as on the wire: ``slot`` is the slot id, which the dataclass
holds as the 0-based index (gscommon/ids.py; converted here).

Each schema carries a ``version`` (a keyword JSON Schema tools ignore): the version of the
payload it was recorded from (``gscommon.wire.VERSIONS``), so a reader can refuse a
recording whose fields mean something else (:data:`VERSION_CHANGES`).

A payload that does not decode, or decodes to a kind the key does not carry, is returned
as :class:`Undecodable` (the recorder keeps its bytes on a raw channel and counts it).
:func:`convert` never raises for network input.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from gscommon.ids import slot_id, slot_index
from gscommon.plant_stats import SCHEMA_VERSION as PLANT_STATS_VERSION
from gscommon.plant_stats import PlantStats, decode_plant_stats
from gscommon.truth import SCHEMA_VERSION as TRUTH_VERSION
from gscommon.truth import TruthDecodeError, TruthSample, decode_truth
from gscommon.wire import (
    VERSIONS,
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Message,
    Swap,
    Telemetry,
    WireError,
    decode,
)

__all__ = ["KINDS", "LIVELINESS", "RAW_ENCODING", "RAW_PREFIX", "SCHEMAS", "VERSION_CHANGES",
           "Converted", "Undecodable", "convert", "expected_kind", "kind_of", "liveliness_json",
           "message_from_json", "schema_bytes", "schema_version", "to_json"]

RAW_PREFIX = "_raw/"  # topic of the raw channel of key K: "_raw/K"
RAW_ENCODING = "application/octet-stream"
LIVELINESS = "Liveliness"
_MAX_NS = 2**64 - 1

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_UINT = {"type": "integer", "minimum": 0}
_BOOL = {"type": "boolean"}
_STR = {"type": "string"}


def _vec(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _NUM, "description": desc}


def _ids(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _INT, "description": desc}


def _obj(title: str, desc: str, props: dict[str, Any], version: int = 1,
         optional: tuple[str, ...] = ()) -> dict[str, Any]:
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": f"goalswap.{title}",
            "version": version, "description": desc, "type": "object", "properties": props,
            "required": [k for k in props if k not in optional]}


# what changed at each version of a kind (for the reader's refusal of an older recording)
VERSION_CHANGES: dict[str, dict[int, str]] = {
    "Estimate": {2: "slot is the 1-based slot id; version 1 carried the 0-based index",
                 3: "u, the commanded acceleration, added"},
    "Telemetry": {2: "slot is the 1-based slot id; version 1 carried the 0-based index",
                  3: "slot_state and leader_path added"},
}


SCHEMAS: dict[str, dict[str, Any]] = {
    "Estimate": _obj("Estimate", "A follower's broadcast (ctl/<id> every tick, est/<cell>/<id> "
                     "at the beacon rate): own state and leader estimate, eq. (2).", {
        "agent": {**_INT, "description": "agent id (1-based)"},
        "slot": {**_INT, "minimum": 1, "description": "slot id (1-based)"},
        "epoch": {**_UINT, "description": "slot epoch of the swap protocol"},
        "t_us": {**_UINT, "description": "validity time of est, wall clock [us since epoch]; "
                                         "p and v were sampled one control period earlier"},
        "p": _vec("own position (d,) [m], paper frame (x north, y west, z up)"),
        "v": _vec("own velocity (d,) [m/s]"),
        "est": _vec("leader estimate p_hat0, v_hat0, u_hat0 flattened (3 d,)"),
        "hears": _ids("agent ids this agent hears (its comm neighbours)"),
        "lock": {"type": ["array", "null"], "items": _INT,
                 "description": "swap transaction it is locked in: [initiator id, seq]"},
        "u": _vec("the acceleration it commands its vehicle (d,) [m/s^2]; [] unknown"),
        "hops": {"type": "integer", "minimum": -1,
                 "description": "its hop count to the leader through the estimates it uses "
                                "(0: leader-linked and hearing the leader; -1 none known; "
                                "absent in recordings from before it existed)"},
    }, VERSIONS["E"], optional=("hops",)),
    "LeaderState": _obj("LeaderState", "The virtual leader (node 0), leader/state.", {
        "t_us": {**_UINT, "description": "mission clock [us]"},
        "stamp_us": {**_UINT, "description": "wall clock when sampled [us since epoch]"},
        "running": {**_BOOL, "description": "mission clock running"},
        "p": _vec("p0 (d,) [m]"), "v": _vec("v0 (d,) [m/s]"), "u": _vec("u0 (d,) [m/s^2]"),
    }, VERSIONS["L"]),
    "Swap": _obj("Swap", "A two-phase swap protocol message, swap/<dest>/<src>.", {
        "src": {**_INT, "description": "sender id"},
        "dst": {**_INT, "description": "destination id"},
        "body": {"type": "object", "description": "protocol message (agent/core/swap_messages)"},
    }, VERSIONS["S"]),
    "Telemetry": _obj("Telemetry", "Per-agent loop and error statistics, telemetry/<id>.", {
        "agent": _INT, "t_us": {**_UINT, "description": "wall clock [us since epoch]"},
        "slot": {**_INT, "minimum": 1, "description": "slot id (1-based)"}, "epoch": _UINT,
        "e1": {**_NUM, "description": "|e1| [m], eq. (5)"},
        "e2": {**_NUM, "description": "|e2| [m/s], eq. (5)"},
        "v_i": {**_NUM, "description": "V_i = 1/2 (|e1|^2 + |e2|^2), eq. (8)"},
        "est_err": {**_NUM, "description": "|p_hat0 - p0| [m] if leader-linked, else -1"},
        "neighbours": _ids("control neighbours (agent ids)"),
        "loop_hz": _NUM, "late_p50_ms": _NUM, "late_p99_ms": _NUM, "rx_per_s": _NUM,
        "vehicle": _STR, "assignment": _BOOL, "lat_p50_ms": _NUM, "lat_p99_ms": _NUM,
        "cpu_pct": _NUM,
        "safety_active": {**_BOOL, "description": "the collision filter changed the command "
                                                  "in the last 0.25 s"},
        "closest_m": {**_NUM, "description": "distance to the nearest neighbour the agent "
                                             "hears [m], -1 unknown"},
        "slot_state": {**_STR, "description": "held | joining | beaten | out: whether the "
                                              "agent holds the slot it names"},
        "leader_path": {**_BOOL, "description": "its control graph reaches the leader (else "
                                                "it holds)"},
    }, VERSIONS["T"]),
    "Event": _obj("Event", "Swaps, joins/leaves, faults, failsafes, events/<id>.", {
        "agent": {**_UINT, "description": "agent id (0 = the leader)"},
        "t_us": {**_UINT, "description": "wall clock [us since epoch] (0: not stamped)"},
        "kind": _STR, "data": {"type": "object"},
    }, VERSIONS["V"]),
    "Command": _obj("Command", "A ground command, cmd.", {
        "cmd": {**_STR, "enum": ["start", "pause", "resume", "hold", "land"]},
        "seq": _UINT, "target": {**_UINT, "description": "agent id, 0 = every agent"},
        "arm": {**_BOOL, "description": "resume: re-arm a disarmed vehicle (version 2)"},
    }, VERSIONS["C"]),
    "CommandAck": _obj("CommandAck", "An agent's acknowledgement, ack/<id>.", {
        "agent": _INT, "cmd": _STR, "seq": _UINT, "ok": _BOOL, "detail": _STR,
    }, VERSIONS["A"]),
    "Truth": _obj("Truth", "Ground truth from the plant, truth/<id> (never read by agents).", {
        "vehicle_id": _INT,
        "t_s": {**_NUM, "description": "plant clock [s] since the plant started"},
        "pos_m": _vec("position (3,) [m], paper frame"),
        "vel_m_s": _vec("velocity (3,) [m/s]"),
        "att_rad": _vec("roll, pitch, yaw (3,) [rad]"),
        "armed": _BOOL, "mode": _STR,
    }, TRUTH_VERSION),
    "PlantStats": _obj("PlantStats", "The plant's statistics, plant/stats (~1 Hz and once when "
                       "it stops): did its physics keep real time?", {
        "wall_s": {**_NUM, "description": "wall time since the plant started [s]"},
        "steps": {**_UINT, "description": "physics steps run"},
        "real_time_factor": {**_NUM, "description": "simulated / wall time over the plant's "
                                                    "life (1.0: real time)"},
        "overruns": {**_UINT, "description": "times the loop skipped physics time"},
        "skipped_s": {**_NUM, "description": "physics time skipped in total [s]"},
        "contacts": {**_UINT, "description": "vehicle contacts seen"},
    }, PLANT_STATS_VERSION),
    LIVELINESS: _obj(LIVELINESS, "A liveliness token appearing/disappearing (alive/<id>, "
                     "ready/<id>).", {"key": _STR, "alive": _BOOL}),
}
KINDS = tuple(k for k in SCHEMAS if k != LIVELINESS)

_TYPES: dict[str, type] = {"Estimate": Estimate, "LeaderState": LeaderState, "Swap": Swap,
                           "Telemetry": Telemetry, "Event": Event, "Command": Command,
                           "CommandAck": CommandAck, "Truth": TruthSample,
                           "PlantStats": PlantStats}
_BY_TYPE = {v: k for k, v in _TYPES.items()}
_SEGMENT = {"est": "Estimate", "ctl": "Estimate", "swap": "Swap", "telemetry": "Telemetry",
            "events": "Event", "ack": "CommandAck", "truth": "Truth"}


def schema_bytes(kind: str) -> bytes:
    return json.dumps(SCHEMAS[kind], separators=(",", ":")).encode()


def schema_version(data: bytes) -> int | None:
    """The ``version`` of a recorded schema (1 when it has none: recordings made before
    schemas had one), None for data that is not a JSON object."""
    try:
        d = json.loads(data)
    except ValueError:
        return None
    if not isinstance(d, dict):
        return None
    v = d.get("version", 1)
    return v if type(v) is int else None


def expected_kind(key: str, root: str) -> str | None:
    """The kind carried by ``key`` under ``root`` (``gs/<swarm>``); None if not in the table."""
    if not key.startswith(root + "/"):
        return None
    parts = key[len(root) + 1:].split("/")
    if parts == ["leader", "state"]:
        return "LeaderState"
    if parts == ["cmd"]:
        return "Command"
    if parts == ["plant", "stats"]:
        return "PlantStats"
    n_parts = 3 if parts[0] == "est" else 2
    if len(parts) == n_parts and parts[0] in _SEGMENT:
        return _SEGMENT[parts[0]]
    return None


Decoded = Message | TruthSample | PlantStats


def kind_of(msg: Decoded) -> str:
    return _BY_TYPE[type(msg)]


def to_json(msg: Decoded) -> bytes:
    """The JSON message for ``msg`` (compact, UTF-8)."""
    # the instance dict, not dataclasses.asdict: a flat message needs no deep copy (3x faster)
    fields = getattr(msg, "__dict__", None)
    if fields is None:
        fields = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
    if isinstance(msg, Estimate | Telemetry):
        fields = {**fields, "slot": slot_id(msg.slot)}
    return json.dumps(fields, separators=(",", ":"), allow_nan=False).encode()


def liveliness_json(key: str, alive: bool) -> bytes:
    return json.dumps({"key": key, "alive": alive}, separators=(",", ":")).encode()


def _tuples(x: Any) -> Any:
    return tuple(x) if isinstance(x, list) else x


def message_from_json(kind: str, data: bytes | str) -> Decoded:
    """Inverse of :func:`to_json` (the reader's side). Raises ValueError/TypeError/KeyError
    for JSON that does not fit ``kind``."""
    d = json.loads(data)
    if not isinstance(d, dict):
        raise ValueError(f"{kind}: expected a JSON object")
    cls = _TYPES[kind]
    fields = {f.name for f in dataclasses.fields(cls)}
    if set(d) - fields:
        raise ValueError(f"{kind}: unexpected fields {sorted(set(d) - fields)}")
    args = {k: (v if k in ("body", "data") else _tuples(v)) for k, v in d.items()}
    if cls is Estimate or cls is Telemetry:
        sid = args.get("slot")
        if type(sid) is not int:
            raise TypeError(f"{kind}.slot: expected an integer slot id, found {sid!r}")
        args["slot"] = slot_index(sid)
    return cls(**args)


@dataclass(frozen=True)
class Converted:
    kind: str
    data: bytes  # JSON
    publish_time_ns: int | None  # the payload's own stamp, when it has one on the wall clock
    msg: Decoded | None = dataclasses.field(default=None, repr=False, compare=False)  # decoded


@dataclass(frozen=True)
class Undecodable:
    reason: str


def _stamp_ns(msg: Decoded) -> int | None:
    us: int | None = None
    if isinstance(msg, Estimate | Telemetry | Event):
        us = msg.t_us
    elif isinstance(msg, LeaderState):
        us = msg.stamp_us
    if not us:
        return None
    ns = us * 1000
    return ns if 0 < ns <= _MAX_NS else None


def convert(key: str, payload: bytes, root: str) -> Converted | Undecodable:
    """Decode one sample of ``key`` (under ``root`` = ``gs/<swarm>``) into its JSON message."""
    want = expected_kind(key, root)
    try:
        msg: Decoded = (decode_truth(payload) if want == "Truth" else
                        decode_plant_stats(payload) if want == "PlantStats" else
                        decode(payload))
    except (WireError, TruthDecodeError) as exc:
        return Undecodable(str(exc)[:200])
    except Exception as exc:  # noqa: BLE001 - a decoder bug must not stop a recording
        return Undecodable(f"decoder failed: {type(exc).__name__}: {exc}"[:200])
    kind = kind_of(msg)
    if want is not None and kind != want:
        return Undecodable(f"a {kind} on a key that carries {want}")
    try:
        data = to_json(msg)
    except (TypeError, ValueError) as exc:  # e.g. a non-JSON value inside Event.data
        return Undecodable(f"not representable as JSON: {exc}"[:200])
    except Exception as exc:  # noqa: BLE001 - e.g. RecursionError: never stop a recording
        return Undecodable(f"not representable as JSON: {type(exc).__name__}"[:200])
    return Converted(kind, data, _stamp_ns(msg), msg)
