"""The zenoh wire format of goalswap: pure ``encode(msg) -> bytes`` / ``decode(buf) -> msg``.

Every payload is a msgpack array ``[VERSION, KIND, ...fields]`` (arrays, not maps: an
estimate at 100 Hz is the dominant traffic, 3-D estimate ~ 110 bytes). ``VERSION`` is the
schema version of that kind (:data:`VERSIONS`), raised whenever the meaning of its fields
changes, so that a process of another version refuses the message instead of misreading it.
Times are integer microseconds of the mission clock (exact, no float drift); vectors are
float32 (5 bytes per number; 1e-4 m resolution at 1 km is far below anything the controller
sees). ``decode`` raises :class:`WireError` — and only that — for anything that does not
validate: not msgpack, unknown kind, wrong schema version, wrong arity or types, NaN/inf, ids
out of range. Callers count and drop; nothing from the network raises into a control loop.

Ids: every id on the wire is 1-based — agent ids (``agent``, ``hears``, ``neighbours``,
``src``/``dst``, a lock's initiator) and slot ids (``slot``). The dataclasses hold
:data:`~gscommon.ids.AgentId` (1-based) and :data:`~gscommon.ids.SlotIndex` (0-based, the
row of the scenario's goals): this codec converts a slot, and nothing else does
(gscommon/ids.py). Estimate and Telemetry are at version 2 since their slot became 1-based
(version 1 carried the 0-based index); Telemetry is at version 3 since it carries
``slot_state`` and ``leader_path`` (issue 10: whether the agent holds its slot and has a
path to the leader); Estimate is at version 3 since it carries ``u``, the acceleration the
agent commands (a vehicle whose agent dies flies on it until the offboard loss is detected:
its neighbours predict where it stops from it). An Estimate may carry a 13th field,
``hops`` (the agent's hop count to the leader, agent/follower.py ``leader_hops``), appended
the way MAVLink 2 appends extension fields: a 12-field version-3 Estimate is still valid and
decodes with ``hops`` -1 (unknown), so the version stays 3.

Kinds:
  ``E`` Estimate  — agent's broadcast (``est/<cell>/<agent>``): what its neighbours need for
                    eq. (2) and Algorithm 1 (own p, v, leader estimate, slot, slot epoch) plus
                    the comm neighbours it hears (Assumption 6 on the partner's view) and the
                    swap transaction it is locked in, if any (the protocol's ``Broadcast``:
                    epochs + lock let anyone reconcile a missed commit).
  ``L`` Leader    — the virtual leader's state (``leader/state``).
  ``S`` Swap      — a swap-protocol message (``swap/<dest>/<src>``), body a plain dict.
  ``T`` Telemetry — per-agent loop and error statistics (``telemetry/<agent>``).
  ``V`` Event     — swaps, joins/leaves, faults, failsafes (``events/<agent>``).
  ``C`` Command   — ground commands (``cmd``): start, pause, resume, hold, land; version 2
                    added ``arm`` (a ``resume`` that may re-arm a disarmed vehicle).
  ``A`` CommandAck
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack

from gscommon.errors import GoalswapError
from gscommon.ids import AgentId, SlotIndex, slot_id, slot_index
from gscommon.kinds import SlotState

__all__ = ["COMMANDS", "VERSIONS", "Command", "CommandAck", "Estimate", "Event",
           "LeaderState", "Message", "Swap", "Telemetry", "WireError", "decode",
           "decode_versioned_map", "encode", "encode_estimate"]

# schema version per kind (the first element of every payload)
VERSIONS = {"E": 3, "L": 1, "S": 1, "T": 3, "V": 1, "C": 2, "A": 1}
_NAMES = {"E": "Estimate", "L": "LeaderState", "S": "Swap", "T": "Telemetry", "V": "Event",
          "C": "Command", "A": "CommandAck"}
_E, _L, _S, _T, _V, _C, _A = (VERSIONS[k] for k in "ELSTVCA")
COMMANDS = ("start", "pause", "resume", "hold", "land", "rtl")
_MAX_ID = 1_000_000
_MAX_PAYLOAD = 64 * 1024
_SLOT_STATES = frozenset(s.value for s in SlotState)


class WireError(GoalswapError):
    """A payload that does not validate; ``str()`` says what was wrong."""


Vec = tuple[float, ...]


@dataclass(frozen=True)
class Estimate:
    agent: AgentId
    slot: SlotIndex  # 0-based here, 1-based on the wire
    epoch: int
    t_us: int
    p: Vec  # (d,) [m] paper frame
    v: Vec  # (d,) [m/s]
    est: Vec  # (3 d,) p_hat0, v_hat0, u_hat0 flattened
    hears: tuple[AgentId, ...] = ()  # agent ids this agent hears (its comm neighbours)
    lock: tuple[AgentId, int] | None = None  # swap txn it is engaged in: (initiator id, seq)
    u: Vec = ()  # (d,) [m/s^2] the acceleration it commands its vehicle; () unknown
    # control-graph hops to a leader-linked holder that hears the leader, through agents
    # whose estimates it uses (0: it is that holder); -1 none known (agent/follower.py)
    hops: int = -1


@dataclass(frozen=True)
class LeaderState:
    t_us: int  # mission clock
    stamp_us: int  # wall clock (unix us) when the state was sampled: receivers' age
    running: bool
    p: Vec
    v: Vec
    u: Vec


@dataclass(frozen=True)
class Swap:
    src: AgentId
    dst: AgentId
    body: dict[str, Any]


@dataclass(frozen=True)
class Telemetry:
    agent: AgentId
    t_us: int
    slot: SlotIndex  # 0-based here, 1-based on the wire (as in Estimate)
    epoch: int
    e1: float  # |e1| [m]
    e2: float  # |e2| [m/s]
    v_i: float  # 1/2 (|e1|^2 + |e2|^2)
    est_err: float  # |p_hat0 - p0| when the agent hears the leader, else NaN -> -1
    neighbours: tuple[AgentId, ...]
    loop_hz: float
    late_p50_ms: float
    late_p99_ms: float
    rx_per_s: float
    vehicle: str  # e.g. "OFFBOARD armed", "no heartbeat"
    assignment: bool  # assignment enabled (not paused)
    lat_p50_ms: float = -1.0  # estimate latency, neighbour's publish -> our receive
    lat_p99_ms: float = -1.0
    cpu_pct: float = -1.0  # this process' CPU over the last second, % of one core
    safety_active: bool = False  # the collision filter changed the command (last 0.25 s)
    closest_m: float = -1.0  # distance to the nearest neighbour this agent hears [m]
    slot_state: str = "held"  # gscommon.kinds.SlotState: held | joining | beaten | out
    leader_path: bool = True  # its control graph reaches the leader (else it holds)


@dataclass(frozen=True)
class Event:
    agent: int  # an AgentId, or 0 for the leader and the plant
    t_us: int
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Command:
    cmd: str
    seq: int
    target: int = 0  # 0 = every agent
    arm: bool = False  # resume: re-arm a disarmed vehicle (version 2; PX4 needs an explicit arm)


@dataclass(frozen=True)
class CommandAck:
    agent: AgentId
    cmd: str
    seq: int
    ok: bool
    detail: str = ""


Message = Estimate | LeaderState | Swap | Telemetry | Event | Command | CommandAck


def _vec(x: Vec) -> list[float]:
    return [float(a) for a in x]


_PACK32 = msgpack.Packer(use_single_float=True)  # what packb(..., use_single_float=True) uses
_FLOAT = frozenset({float})
_INT = frozenset({int})


def encode_estimate(agent: AgentId, slot: SlotIndex, epoch: int, t_us: int, p: Vec, v: Vec,
                    est: Vec, hears: tuple[AgentId, ...] = (),
                    lock: tuple[AgentId, int] | None = None, u: Vec = (),
                    hops: int = -1) -> bytes:
    """``encode(Estimate(agent, ...))`` without building the message: the same bytes (the
    agent's per-tick broadcast; tests/runtime/test_wire.py checks the equality)."""
    vals = (*p, *v, *est, *u)
    if frozenset(map(type, vals)) != _FLOAT or not math.isfinite(sum(vals)):
        return encode(Estimate(agent, slot, epoch, t_us, p, v, est, hears, lock, u, hops))
    body = [_E, "E", agent, slot_id(slot), epoch, t_us, list(p), list(v), list(est),
            list(hears), list(lock) if lock is not None else None, list(u), hops]
    try:
        out = _PACK32.pack(body)
    except (TypeError, ValueError, OverflowError) as exc:
        _PACK32.reset()
        raise WireError(f"cannot encode Estimate: {exc}") from None
    assert isinstance(out, bytes)
    return out


def encode(msg: Message) -> bytes:
    """Pure encoder. Raises :class:`WireError` for a message that could not be decoded back
    (non-finite numbers), so bad data never leaves the process."""
    if isinstance(msg, Estimate):
        body: list[Any] = [_E, "E", msg.agent, slot_id(msg.slot), msg.epoch, msg.t_us,
                           _vec(msg.p), _vec(msg.v), _vec(msg.est), list(msg.hears),
                           list(msg.lock) if msg.lock is not None else None, _vec(msg.u),
                           msg.hops]
        _check_finite(msg.p + msg.v + msg.est + tuple(msg.u), "Estimate")
    elif isinstance(msg, LeaderState):
        _check_finite(msg.p + msg.v + msg.u, "LeaderState")
        body = [_L, "L", msg.t_us, msg.stamp_us, msg.running, _vec(msg.p), _vec(msg.v),
                _vec(msg.u)]
    elif isinstance(msg, Swap):
        body = [_S, "S", msg.src, msg.dst, msg.body]
    elif isinstance(msg, Telemetry):
        body = [_T, "T", msg.agent, msg.t_us, slot_id(msg.slot), msg.epoch, msg.e1, msg.e2,
                msg.v_i, msg.est_err, list(msg.neighbours), msg.loop_hz, msg.late_p50_ms,
                msg.late_p99_ms, msg.rx_per_s, msg.vehicle, msg.assignment, msg.lat_p50_ms,
                msg.lat_p99_ms, msg.cpu_pct, msg.safety_active, msg.closest_m,
                msg.slot_state, msg.leader_path]
    elif isinstance(msg, Event):
        body = [_V, "V", msg.agent, msg.t_us, msg.kind, msg.data]
    elif isinstance(msg, Command):
        body = [_C, "C", msg.cmd, msg.seq, msg.target, msg.arm]
    elif isinstance(msg, CommandAck):
        body = [_A, "A", msg.agent, msg.cmd, msg.seq, msg.ok, msg.detail]
    else:
        raise WireError(f"cannot encode {type(msg).__name__}")
    try:
        out = msgpack.packb(body, use_single_float=isinstance(msg, Estimate | LeaderState))
    except (TypeError, ValueError, OverflowError) as exc:
        raise WireError(f"cannot encode {type(msg).__name__}: {exc}") from None
    assert isinstance(out, bytes)
    return out


def _check_finite(vals: tuple[float, ...], what: str) -> None:
    if not all(math.isfinite(x) for x in vals):
        raise WireError(f"{what}: refusing to encode NaN/inf")


# --------------------------------------------------------------------------- decoding


def _int(x: Any, what: str, lo: int = 0, hi: int = 2**63) -> int:
    if type(x) is not int or not lo <= x <= hi:
        raise WireError(f"{what}: expected an integer in [{lo}, {hi}], found {x!r}")
    return x


def _num(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise WireError(f"{what}: expected a finite number, found {x!r}")
    return float(x)


def _fvec(x: Any, what: str, lengths: tuple[int, ...]) -> Vec:
    if type(x) is not list or len(x) not in lengths:
        raise WireError(f"{what}: expected a list of {' or '.join(map(str, lengths))} numbers")
    # fast path (this runs for every received estimate): floats only, and their sum is
    # finite iff every element is (NaN and inf propagate; float32 values cannot overflow it)
    if all(type(a) is float for a in x) and math.isfinite(sum(x)):
        return tuple(x)
    return tuple(_num(a, what) for a in x)


def _agent(x: Any, what: str) -> AgentId:
    return AgentId(_int(x, what, 1, _MAX_ID))


def _ids(x: Any, what: str) -> tuple[AgentId, ...]:
    if type(x) is not list or len(x) > 10_000:
        raise WireError(f"{what}: expected a list of agent ids")
    if all(type(a) is int and 1 <= a <= _MAX_ID for a in x):
        return tuple(x)
    return tuple(_agent(a, what) for a in x)


def _str(x: Any, what: str, limit: int = 200) -> str:
    if not isinstance(x, str) or len(x) > limit:
        raise WireError(f"{what}: expected a string of at most {limit} characters")
    return x


MAX_MAP_DEPTH = 6  # Swap bodies and event data are flat records with short lists
MAX_MAP_NODES = 4096


def _map(x: Any, what: str) -> dict[str, Any]:
    """A free-form map (Swap.body, Event.data): string keys at every level, at most
    MAX_MAP_DEPTH levels and MAX_MAP_NODES values. msgpack happily decodes ~1000 levels of
    nesting in 3 kB, and code that later formats or walks such a value (repr, json) hits
    the recursion limit — so it never gets past the codec."""
    if not isinstance(x, dict) or not all(isinstance(k, str) for k in x):
        raise WireError(f"{what}: expected a map with string keys")
    stack: list[tuple[Any, int]] = [(x, 1)]
    nodes = 0
    while stack:
        val, depth = stack.pop()
        nodes += 1
        if nodes > MAX_MAP_NODES:
            raise WireError(f"{what}: more than {MAX_MAP_NODES} values")
        if isinstance(val, dict | list):
            if depth > MAX_MAP_DEPTH:
                raise WireError(f"{what}: nested deeper than {MAX_MAP_DEPTH} levels")
            if isinstance(val, dict):
                if not all(isinstance(k, str) for k in val):
                    raise WireError(f"{what}: expected string keys at every level")
                stack.extend((v, depth + 1) for v in val.values())
            else:
                stack.extend((v, depth + 1) for v in val)
    return x


def _arity(body: list[Any], n: int, kind: str) -> None:
    if len(body) != n:
        raise WireError(f"{kind}: expected {n} fields, found {len(body)}")


_ESTIMATE_HEAD = bytes((0x9d, _E)) + b"\xa1E"  # fixarray(13), version, "E"
_LEADER_HEAD = bytes((0x98, _L)) + b"\xa1L"  # fixarray(8), version, "L"
_new = object.__new__


def _fast_estimate(buf: bytes) -> Estimate | None:
    """The common well-formed estimate, validated as :func:`decode` does, or None for
    anything unusual (then the general path decides, and words the error)."""
    try:
        body = msgpack.unpackb(buf, use_list=False)
    except Exception:  # noqa: BLE001 - the general path reports it
        return None
    if type(body) is not tuple or len(body) != 13:
        return None
    _, _, agent, slot, epoch, t_us, p, v, est, hears, lock, u, hops = body
    if type(hops) is not int or not -1 <= hops <= _MAX_ID:
        return None
    if (frozenset(map(type, (agent, slot, epoch, t_us))) != _INT
            or not (1 <= agent <= _MAX_ID and 1 <= slot <= _MAX_ID and 0 <= epoch <= 2**63
                    and 0 <= t_us <= 2**63)):
        return None
    if type(p) is not tuple or type(v) is not tuple or type(est) is not tuple:
        return None
    d = len(p)
    if d not in (2, 3) or len(v) != d or len(est) != 3 * d:
        return None
    if type(u) is not tuple or len(u) not in (0, d):
        return None
    vals = p + v + est + u
    if frozenset(map(type, vals)) != _FLOAT or not math.isfinite(sum(vals)):
        return None
    if type(hears) is not tuple or len(hears) > 10_000:
        return None
    if hears and (frozenset(map(type, hears)) != _INT or min(hears) < 1
                  or max(hears) > _MAX_ID):
        return None
    if lock is not None and (type(lock) is not tuple or len(lock) != 2
                             or frozenset(map(type, lock)) != _INT
                             or not 1 <= lock[0] <= _MAX_ID or not 0 <= lock[1] <= 2**63):
        return None
    # a frozen dataclass' __init__ sets each field through object.__setattr__ (~3x the cost
    # of the whole validation above); filling __dict__ gives the identical object
    msg: Estimate = _new(Estimate)
    msg.__dict__.update(agent=agent, slot=slot_index(slot), epoch=epoch, t_us=t_us, p=p, v=v,
                        est=est, hears=hears, lock=lock, u=u, hops=hops)
    return msg


def _fast_leader(buf: bytes) -> LeaderState | None:
    """The common well-formed leader state (100 Hz to every agent), or None."""
    try:
        body = msgpack.unpackb(buf, use_list=False)
    except Exception:  # noqa: BLE001 - the general path reports it
        return None
    if type(body) is not tuple or len(body) != 8:
        return None
    _, _, t_us, stamp_us, running, p, v, u = body
    if (type(t_us) is not int or type(stamp_us) is not int or type(running) is not bool
            or not (0 <= t_us <= 2**63 and 0 <= stamp_us <= 2**63)):
        return None
    if type(p) is not tuple or type(v) is not tuple or type(u) is not tuple:
        return None
    d = len(p)
    if d not in (2, 3) or len(v) != d or len(u) != d:
        return None
    vals = p + v + u
    if frozenset(map(type, vals)) != _FLOAT or not math.isfinite(sum(vals)):
        return None
    msg: LeaderState = _new(LeaderState)
    msg.__dict__.update(t_us=t_us, stamp_us=stamp_us, running=running, p=p, v=v, u=u)
    return msg


def decode(buf: bytes | bytearray | memoryview) -> Message:
    """Pure decoder: a validated message, or :class:`WireError`."""
    if len(buf) > _MAX_PAYLOAD:
        raise WireError(f"payload of {len(buf)} bytes exceeds {_MAX_PAYLOAD}")
    if buf[:4] == _ESTIMATE_HEAD:  # the dominant traffic: a fast path, same result
        fast: Message | None = _fast_estimate(bytes(buf))
        if fast is not None:
            return fast
    elif buf[:4] == _LEADER_HEAD:
        fast = _fast_leader(bytes(buf))
        if fast is not None:
            return fast
    return _decode_general(buf)


def decode_versioned_map(buf: bytes, version: int, error: type[WireError]) -> dict[str, Any]:
    """The msgpack map ``{"v": version, ...}`` of the plant's payloads (truth, statistics), or
    ``error`` naming what is wrong (not msgpack, not a map, another schema version)."""
    try:
        d = msgpack.unpackb(buf, raw=False, strict_map_key=True)
    except Exception as exc:  # noqa: BLE001 - msgpack raises several types on garbage
        raise error(f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(d, dict):
        raise error("expected a map")
    if d.get("v") != version:
        raise error(f"schema version {d.get('v')!r}, expected {version}")
    return d


def _decode_general(buf: bytes | bytearray | memoryview) -> Message:
    try:
        body = msgpack.unpackb(bytes(buf), raw=False, strict_map_key=True)
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types on garbage
        raise WireError(f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(body, list) or len(body) < 2:
        raise WireError("expected [schema, kind, ...]")
    kind = body[1]
    version = VERSIONS.get(kind) if isinstance(kind, str) else None
    if version is None:
        raise WireError(f"unknown kind {kind!r}")
    if body[0] != version:
        raise WireError(f"{_NAMES[kind]}: schema version {body[0]!r}, expected {version} "
                        "(a process of another goalswap version?)")
    return _DECODERS[kind](body)


def _estimate(body: list[Any]) -> Estimate:
    if len(body) not in (12, 13):  # 12: without hops (module doc)
        raise WireError(f"Estimate: expected 12 or 13 fields, found {len(body)}")
    p = _fvec(body[6], "Estimate.p", (2, 3))
    v = _fvec(body[7], "Estimate.v", (len(p),))
    est = _fvec(body[8], "Estimate.est", (3 * len(p),))
    u = _fvec(body[11], "Estimate.u", (0, len(p)))
    txn = body[10]
    lock: tuple[AgentId, int] | None = None
    if txn is not None:
        if type(txn) is not list or len(txn) != 2:
            raise WireError("Estimate.lock: expected [initiator id, seq] or nil")
        lock = (_agent(txn[0], "Estimate.lock"), _int(txn[1], "Estimate.lock", 0))
    return Estimate(_agent(body[2], "Estimate.agent"),
                    slot_index(_int(body[3], "Estimate.slot", 1, _MAX_ID)),
                    _int(body[4], "Estimate.epoch", 0), _int(body[5], "Estimate.t_us", 0),
                    p, v, est, _ids(body[9], "Estimate.hears"), lock, u,
                    _int(body[12], "Estimate.hops", -1, _MAX_ID) if len(body) == 13 else -1)


def _leader_state(body: list[Any]) -> LeaderState:
    _arity(body, 8, "LeaderState")
    if not isinstance(body[4], bool):
        raise WireError("LeaderState.running: expected a boolean")
    p = _fvec(body[5], "LeaderState.p", (2, 3))
    return LeaderState(_int(body[2], "LeaderState.t_us", 0),
                       _int(body[3], "LeaderState.stamp_us", 0), body[4], p,
                       _fvec(body[6], "LeaderState.v", (len(p),)),
                       _fvec(body[7], "LeaderState.u", (len(p),)))


def _swap(body: list[Any]) -> Swap:
    _arity(body, 5, "Swap")
    return Swap(_agent(body[2], "Swap.src"), _agent(body[3], "Swap.dst"),
                _map(body[4], "Swap.body"))


def _telemetry(body: list[Any]) -> Telemetry:
    _arity(body, 24, "Telemetry")
    if not isinstance(body[16], bool):
        raise WireError("Telemetry.assignment: expected a boolean")
    if not isinstance(body[20], bool):
        raise WireError("Telemetry.safety_active: expected a boolean")
    if not isinstance(body[23], bool):
        raise WireError("Telemetry.leader_path: expected a boolean")
    if not isinstance(body[22], str) or body[22] not in _SLOT_STATES:  # a list: unhashable
        raise WireError(f"Telemetry.slot_state: expected one of {sorted(_SLOT_STATES)}, "
                        f"found {str(body[22])[:20]!r}")
    return Telemetry(_agent(body[2], "Telemetry.agent"),
                     _int(body[3], "Telemetry.t_us", 0),
                     slot_index(_int(body[4], "Telemetry.slot", 1, _MAX_ID)),
                     _int(body[5], "Telemetry.epoch", 0), _num(body[6], "Telemetry.e1"),
                     _num(body[7], "Telemetry.e2"), _num(body[8], "Telemetry.v_i"),
                     _num(body[9], "Telemetry.est_err"), _ids(body[10], "Telemetry.neighbours"),
                     _num(body[11], "Telemetry.loop_hz"), _num(body[12], "Telemetry.late_p50"),
                     _num(body[13], "Telemetry.late_p99"), _num(body[14], "Telemetry.rx"),
                     _str(body[15], "Telemetry.vehicle"), body[16],
                     _num(body[17], "Telemetry.lat_p50"), _num(body[18], "Telemetry.lat_p99"),
                     _num(body[19], "Telemetry.cpu"), body[20],
                     _num(body[21], "Telemetry.closest_m"), body[22], body[23])


def _event(body: list[Any]) -> Event:
    _arity(body, 6, "Event")
    return Event(_int(body[2], "Event.agent", 0, _MAX_ID), _int(body[3], "Event.t_us", 0),
                 _str(body[4], "Event.kind", 40), _map(body[5], "Event.data"))


def _command(body: list[Any]) -> Command:
    _arity(body, 6, "Command")
    cmd = _str(body[2], "Command.cmd", 20)
    if cmd not in COMMANDS:
        raise WireError(f"Command.cmd: expected one of {', '.join(COMMANDS)}, found {cmd!r}")
    if not isinstance(body[5], bool):
        raise WireError(f"Command.arm: expected a boolean, found {body[5]!r}")
    return Command(cmd, _int(body[3], "Command.seq", 0),
                   _int(body[4], "Command.target", 0, _MAX_ID), body[5])


def _command_ack(body: list[Any]) -> CommandAck:
    _arity(body, 7, "CommandAck")
    if not isinstance(body[5], bool):
        raise WireError("CommandAck.ok: expected a boolean")
    return CommandAck(_agent(body[2], "CommandAck.agent"),
                      _str(body[3], "CommandAck.cmd", 20), _int(body[4], "CommandAck.seq", 0),
                      body[5], _str(body[6], "CommandAck.detail"))


# the general decoder of each kind (a body whose version was checked); one per VERSIONS key
_DECODERS: dict[str, Callable[[list[Any]], Message]] = {
    "E": _estimate, "L": _leader_state, "S": _swap, "T": _telemetry, "V": _event,
    "C": _command, "A": _command_ack}
assert _DECODERS.keys() == VERSIONS.keys() == _NAMES.keys()
