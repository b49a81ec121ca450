"""Messages of the two-phase swap protocol and the estimate-broadcast fields it relies on.

Everything here is a frozen dataclass plus a pure codec-friendly form:
``to_dict()`` gives plain ints/floats/bools/strings/lists (what msgpack carries), and
:func:`message_from_dict` / :meth:`Broadcast.from_dict` rebuild the dataclass or raise one
error type, :class:`ProtocolError`, on anything malformed (missing or unknown keys, wrong
types, bools where ints are expected, NaN/inf, bad shapes, unknown ``kind``).

Numbering: inside the dataclasses agents and slots are 0-based *indices* (like
``agent/core/assignment.py``); the dict (wire) form uses 1-based *ids* like every
user-facing output (``SwapRecord.as_dict``, zenoh keys ``est/<cell>/<agent>``). The codec
converts; nothing else does.

See docs/swap-protocol.md for the protocol these messages implement.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gscommon.errors import GoalswapError

__all__ = ["MAX_CYCLE_LEN", "Ack", "Broadcast", "Decision", "Member", "Message", "Prepare",
           "ProtocolError", "Query", "TxnId", "Vote", "VOTE_REASONS", "cycle_moves",
           "fits_swarm", "message_from_dict", "message_to_dict"]

# The longest exchange a PREPARE or decision may carry: alpha, the partner and up to
# MAX_CYCLE_LEN - 2 further cycle partners (``[assignment] max_cycle_len`` is capped by it).
MAX_CYCLE_LEN = 8


class ProtocolError(GoalswapError):
    """A swap-protocol payload that does not validate. ``key`` names the offending field."""

    def __init__(self, message: str, key: str = "") -> None:
        self.key = key
        super().__init__(f"swap message: [{key}] {message}" if key else f"swap message: {message}")


@dataclass(frozen=True, order=True)
class TxnId:
    """A transaction: its initiator (agent index) and the initiator's sequence number (>= 1,
    strictly increasing per initiator, so "older than the last one seen" is decidable)."""

    initiator: int
    seq: int

    def to_list(self) -> list[int]:
        return [self.initiator + 1, self.seq]

    def __str__(self) -> str:
        return f"{self.initiator + 1}.{self.seq}"


class _WireForm:
    """``to_dict``/``from_dict`` on every message class (the codec lives in the functions)."""

    def to_dict(self) -> dict[str, Any]:
        return message_to_dict(self)  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, d: object) -> Any:
        msg = message_from_dict(d)
        if not isinstance(msg, cls):
            raise ProtocolError(f"expected a {cls.__name__.lower()}, found "
                                f"{type(msg).__name__.lower()}", "kind")
        return msg


@dataclass(frozen=True)
class Member:
    """A participant m of N_bar_alpha u N_bar_beta - {alpha, beta} with the claim (slot, epoch)
    the initiator believes it holds; m refuses when its own claim differs."""

    agent: int
    slot: int
    epoch: int


def cycle_moves(initiator: int, partner: int | None, slot_a: int, slot_b: int,
                cycle: tuple[Member, ...]) -> tuple[tuple[int, int, int], ...]:
    """(agent, from slot, to slot) of every agent an exchange moves. alpha goes a -> b; a
    pair's partner b -> a; in a k-cycle (``cycle`` the further partners, each with the slot
    it holds) the partner goes b -> cycle[0].slot, cycle[i] -> cycle[i + 1].slot and the last
    one -> a: every mover takes the slot of the next one (a pair is the 2-cycle)."""
    if partner is None:
        return ((initiator, slot_a, slot_b),)
    chain = [(partner, slot_b), *((m.agent, m.slot) for m in cycle)]
    out = [(initiator, slot_a, slot_b)]
    for k, (agent, slot) in enumerate(chain):
        out.append((agent, slot, chain[k + 1][1] if k + 1 < len(chain) else slot_a))
    return tuple(out)


@dataclass(frozen=True)
class Prepare(_WireForm):
    """Phase 1, initiator alpha -> partner beta and every member.

    ``t_s`` is alpha's clock at the first send; ``p``/``v`` (d,) and ``est`` (3, d) flattened
    row-major to 3d floats are alpha's state for beta's re-evaluation; ``heard`` alpha's comm
    neighbours (Assumption 6); ``e_cur``/``e_new`` alpha's own evaluation (for the log).

    ``partner`` None makes it a MOVE: alpha alone moves from ``slot_a`` into the vacant
    ``slot_b`` (``epoch_b``: at least the highest epoch alpha knows on it), the members are the
    holders of the slots adjacent to either, and ``e_cur``/``e_new`` are alpha's own cost at
    a and at b (docs/swap-protocol.md, "Faults").

    ``cycle`` (empty for a pair): the further partners of a k-party cycle (k = 2 +
    len(cycle)) with the claims alpha believes they hold, in cycle order: alpha takes
    slot_b, the partner takes cycle[0].slot, ..., the last takes slot_a (:func:`cycle_moves`;
    docs/swap-protocol.md, "k-party cycles"); ``e_cur``/``e_new`` are then the sums over
    the cycle's agents."""

    txn: TxnId
    t_s: float
    partner: int | None
    slot_a: int
    epoch_a: int
    slot_b: int
    epoch_b: int
    members: tuple[Member, ...]
    p: tuple[float, ...]
    v: tuple[float, ...]
    est: tuple[float, ...]
    heard: tuple[int, ...]
    e_cur: float
    e_new: float
    cycle: tuple[Member, ...] = ()

    @property
    def src(self) -> int:
        return self.txn.initiator

    @property
    def new_epoch(self) -> int:
        """E_T: the epoch every new claim gets if T commits (a Lamport step: one above every
        mover's epoch); for a move, alpha's new claim on b, above every epoch alpha knows on
        b and its own."""
        return max(self.epoch_a, self.epoch_b, *(m.epoch for m in self.cycle)) + 1

    def moves(self) -> tuple[tuple[int, int, int], ...]:
        """(agent, from slot, to slot) of every agent T moves (:func:`cycle_moves`)."""
        return cycle_moves(self.src, self.partner, self.slot_a, self.slot_b, self.cycle)

    def partners(self) -> frozenset[int]:
        """The agents that change slot besides alpha (in doubt until they learn the
        outcome): the partner and the cycle's further partners; none for a move."""
        if self.partner is None:
            return frozenset()
        return frozenset({self.partner, *(m.agent for m in self.cycle)})

    @property
    def is_move(self) -> bool:
        """A MOVE (no partner): alpha alone moves into the vacant slot_b."""
        return self.partner is None

    def participants(self) -> frozenset[int]:
        """The agents that vote: the partner (none for a move) and every member."""
        return frozenset(m.agent for m in self.members) | self.partners()


VOTE_REASONS = ("ok", "busy", "stale", "late", "old", "criterion", "assumption6", "no_view",
                "unavailable", "occupied")


@dataclass(frozen=True)
class Vote(_WireForm):
    """Phase 1 answer, participant -> initiator. The partner's ``e_cur``/``e_new`` are its
    re-evaluation with its fresh state (0.0 from members and refusals before evaluation).
    ``claim``: the voter's own (slot, epoch) when it voted (None: not given), which the
    initiator learns -- a ``stale`` refusal then corrects its picture even out of range.
    ``holder``: with an ``occupied`` refusal of a MOVE, the claim (agent, slot, epoch) that
    holds the slot in the voter's view; with a ``stale`` one, a claim that beats a member's
    the PREPARE names. The initiator learns it too: a holder it cannot hear (it moved there
    across a partition) would otherwise send it back to the same slot for ever while
    another lies vacant, or make it a control neighbour it cannot hear (Assumption 6)."""

    txn: TxnId
    src: int
    yes: bool
    reason: str
    e_cur: float = 0.0
    e_new: float = 0.0
    claim: tuple[int, int] | None = None
    holder: tuple[int, int, int] | None = None


@dataclass(frozen=True)
class Decision(_WireForm):
    """Phase 2, initiator -> every participant: COMMIT (``commit``) or ABORT. On commit alpha
    holds ``slot_b`` and the partner ``slot_a``, both with ``epoch`` = E_T (0 on abort); a
    move's (``partner`` None) leaves ``slot_a`` vacant. A cycle's (``cycle`` as in its
    PREPARE) gives every mover the slot of the next one (:func:`cycle_moves`)."""

    txn: TxnId
    commit: bool
    partner: int | None
    slot_a: int
    slot_b: int
    epoch: int
    cycle: tuple[Member, ...] = ()

    def moves(self) -> tuple[tuple[int, int, int], ...]:
        """(agent, from slot, to slot) of every agent a commit moves."""
        return cycle_moves(self.src, self.partner, self.slot_a, self.slot_b, self.cycle)

    @property
    def src(self) -> int:
        return self.txn.initiator


@dataclass(frozen=True)
class Ack(_WireForm):
    """Participant -> initiator: the decision of ``txn`` has been applied (stops retransmits)."""

    txn: TxnId
    src: int


@dataclass(frozen=True)
class Query(_WireForm):
    """In-doubt partner -> initiator: what was decided for ``txn``? (2PC termination)."""

    txn: TxnId
    src: int


Message = Prepare | Vote | Decision | Ack | Query


def fits_swarm(msg: Prepare | Decision, n: int) -> bool:
    """Whether every agent and slot ``msg`` names is one of a swarm of ``n`` (the codec
    cannot know n; the state machine drops what does not fit)."""
    ms = (*msg.cycle, *(msg.members if isinstance(msg, Prepare) else ()))
    idx = [msg.slot_a, msg.slot_b, *(m.agent for m in ms), *(m.slot for m in ms)]
    if msg.partner is not None:
        idx.append(msg.partner)
    return all(0 <= k < n for k in idx)


@dataclass(frozen=True, eq=False)
class Broadcast:
    """The fields the estimate broadcast (``est/<cell>/<agent>``) must carry for the protocol.

    agent, t_s (sender's clock), slot, epoch (its claim), lock (the txn it is engaged in, or
    None), p/v (d,) [m, m/s], est (3, d) = (p_hat0, v_hat0, u_hat0), heard: the ids whose
    estimates it currently receives (its comm neighbours N_i, for Assumption 6)."""

    agent: int
    t_s: float
    slot: int
    epoch: int
    lock: TxnId | None
    p: np.ndarray
    v: np.ndarray
    est: np.ndarray
    heard: frozenset[int]

    def to_dict(self) -> dict[str, Any]:
        return {"agent": self.agent + 1, "t": float(self.t_s), "slot": self.slot + 1,
                "epoch": self.epoch, "lock": None if self.lock is None else self.lock.to_list(),
                "p": [float(x) for x in self.p], "v": [float(x) for x in self.v],
                "est": [[float(x) for x in row] for row in self.est],
                "heard": sorted(i + 1 for i in self.heard)}

    @classmethod
    def from_dict(cls, d: object) -> Broadcast:
        r = _Dict(d, "broadcast", {"agent", "t", "slot", "epoch", "lock", "p", "v", "est",
                                   "heard"})
        p = r.vec("p")
        dim = len(p)
        est = r.matrix("est", dim)
        lock_raw = r.raw("lock")
        lock = None if lock_raw is None else _txn(lock_raw, "lock")
        return cls(agent=r.ident("agent"), t_s=r.num("t"), slot=r.ident("slot"),
                   epoch=r.count("epoch"), lock=lock, p=np.asarray(p),
                   v=np.asarray(r.vec("v", dim)), est=np.asarray(est).reshape(3, dim),
                   heard=frozenset(r.ident_list("heard")))


# --------------------------------------------------------------------------- dict form


def _members_to_list(ms: tuple[Member, ...]) -> list[list[int]]:
    return [[m.agent + 1, m.slot + 1, m.epoch] for m in ms]


def _opt_id(index: int | None) -> int | None:
    return None if index is None else index + 1


def _cycle_key(cycle: tuple[Member, ...]) -> dict[str, Any]:
    """A pair's messages carry no ``cycle`` key: exactly the wire form of before cycles."""
    return {"cycle": _members_to_list(cycle)} if cycle else {}


def message_to_dict(msg: Message) -> dict[str, Any]:
    """The plain-data form of ``msg`` (1-based ids); inverse of :func:`message_from_dict`."""
    if isinstance(msg, Prepare):
        return {"kind": "prepare", "txn": msg.txn.to_list(), "t": float(msg.t_s),
                "partner": _opt_id(msg.partner), "slot_a": msg.slot_a + 1,
                "epoch_a": msg.epoch_a,
                "slot_b": msg.slot_b + 1, "epoch_b": msg.epoch_b,
                "members": _members_to_list(msg.members), "p": list(msg.p), "v": list(msg.v),
                "est": list(msg.est), "heard": [i + 1 for i in msg.heard],
                "e_cur": float(msg.e_cur), "e_new": float(msg.e_new)} | _cycle_key(msg.cycle)
    if isinstance(msg, Vote):
        return {"kind": "vote", "txn": msg.txn.to_list(), "src": msg.src + 1, "yes": msg.yes,
                "reason": msg.reason, "e_cur": float(msg.e_cur), "e_new": float(msg.e_new),
                "claim": None if msg.claim is None else [msg.claim[0] + 1, msg.claim[1]]} | (
                    {} if msg.holder is None else {"holder": [msg.holder[0] + 1,
                                                              msg.holder[1] + 1, msg.holder[2]]})
    if isinstance(msg, Decision):
        return {"kind": "decision", "txn": msg.txn.to_list(), "commit": msg.commit,
                "partner": _opt_id(msg.partner), "slot_a": msg.slot_a + 1,
                "slot_b": msg.slot_b + 1, "epoch": msg.epoch} | _cycle_key(msg.cycle)
    if isinstance(msg, Ack):
        return {"kind": "ack", "txn": msg.txn.to_list(), "src": msg.src + 1}
    if isinstance(msg, Query):
        return {"kind": "query", "txn": msg.txn.to_list(), "src": msg.src + 1}
    raise TypeError(f"not a swap message: {type(msg).__name__}")


_KEYS: dict[str, set[str]] = {
    "prepare": {"kind", "txn", "t", "partner", "slot_a", "epoch_a", "slot_b", "epoch_b",
                "members", "p", "v", "est", "heard", "e_cur", "e_new"},
    "vote": {"kind", "txn", "src", "yes", "reason", "e_cur", "e_new", "claim"},
    "decision": {"kind", "txn", "commit", "partner", "slot_a", "slot_b", "epoch"},
    "ack": {"kind", "txn", "src"},
    "query": {"kind", "txn", "src"},
}
_OPTIONAL: dict[str, set[str]] = {"prepare": {"cycle"}, "vote": {"holder"},
                                  "decision": {"cycle"}}


def _read_cycle(r: _Dict, partner: int | None, slots: tuple[int, int]) -> tuple[Member, ...]:
    """The optional ``cycle`` of a PREPARE or decision: absent or non-empty, only with a
    partner, at most MAX_CYCLE_LEN agents in all, slots distinct from a, b and each other."""
    if "cycle" not in r.d:
        return ()
    cycle = tuple(Member(*row) for row in r.member_list("cycle"))
    if not cycle:
        raise ProtocolError("expected at least one further partner (a pair has no cycle key)",
                            "cycle")
    if partner is None:
        raise ProtocolError("a move (partner null) has no cycle", "cycle")
    if len(cycle) + 2 > MAX_CYCLE_LEN:
        raise ProtocolError(f"expected at most {MAX_CYCLE_LEN} agents in a cycle, found "
                            f"{len(cycle) + 2}", "cycle")
    all_slots = [*slots, *(m.slot for m in cycle)]
    if len(set(all_slots)) != len(all_slots):
        raise ProtocolError("a cycle's slots (slot_a, slot_b and the cycle's) must be distinct",
                            "cycle")
    return cycle


def message_from_dict(d: object) -> Message:
    """Rebuild a message from its plain-data form; :class:`ProtocolError` on anything else."""
    if not isinstance(d, Mapping):
        raise ProtocolError(f"expected a map, found {type(d).__name__}")
    kind = d.get("kind")
    if not isinstance(kind, str) or kind not in _KEYS:
        raise ProtocolError(f"unknown kind {kind!r}; expected one of {', '.join(_KEYS)}", "kind")
    r = _Dict(d, kind, _KEYS[kind], _OPTIONAL.get(kind, set()))
    txn = _txn(r.raw("txn"), "txn")
    if kind == "prepare":
        return _prepare_from(r, txn)
    if kind == "vote":
        reason = r.raw("reason")
        if reason not in VOTE_REASONS:
            raise ProtocolError(f"expected one of {', '.join(VOTE_REASONS)}, found {reason!r}",
                                "reason")
        return Vote(txn, r.ident("src"), r.flag("yes"), reason, r.num("e_cur"), r.num("e_new"),
                    r.claim("claim"), r.holder("holder") if "holder" in d else None)
    if kind == "decision":
        dec = Decision(txn, r.flag("commit"), r.opt_ident("partner"), r.ident("slot_a"),
                       r.ident("slot_b"), r.count("epoch"))
        cycle = _read_cycle(r, dec.partner, (dec.slot_a, dec.slot_b))
        if not cycle:
            return dec
        if len({dec.src, dec.partner, *(m.agent for m in cycle)}) != len(cycle) + 2:
            raise ProtocolError("initiator, partner and cycle must be distinct agents", "cycle")
        return replace(dec, cycle=cycle)
    if kind == "ack":
        return Ack(txn, r.ident("src"))
    return Query(txn, r.ident("src"))


def _prepare_from(r: _Dict, txn: TxnId) -> Prepare:
    """A PREPARE's fields, checked (message_from_dict)."""
    p = r.vec("p")
    dim = len(p)
    members = tuple(Member(*row) for row in r.member_list("members"))
    prep = Prepare(
        txn=txn, t_s=r.num("t"), partner=r.opt_ident("partner"), slot_a=r.ident("slot_a"),
        epoch_a=r.count("epoch_a"), slot_b=r.ident("slot_b"), epoch_b=r.count("epoch_b"),
        members=members, p=tuple(p), v=tuple(r.vec("v", dim)),
        est=tuple(r.vec("est", 3 * dim)), heard=tuple(r.ident_list("heard")),
        e_cur=r.num("e_cur"), e_new=r.num("e_new"))
    cycle = _read_cycle(r, prep.partner, (prep.slot_a, prep.slot_b))
    if cycle:
        prep = replace(prep, cycle=cycle)
    agents = [prep.txn.initiator, *(m.agent for m in members), *(m.agent for m in cycle)]
    if prep.partner is not None:
        agents.append(prep.partner)
    if len(set(agents)) != len(agents):
        raise ProtocolError("initiator, partner, cycle and members must be distinct agents",
                            "members")
    if prep.partner is None and prep.slot_a == prep.slot_b:
        raise ProtocolError("a move (partner null) must name two different slots",
                            "slot_b")
    return prep


def _txn(val: object, key: str) -> TxnId:
    if (not isinstance(val, list | tuple) or len(val) != 2
            or not all(_is_int(x) for x in val)):
        raise ProtocolError(f"expected [initiator id, seq], found {val!r}", key)
    ini, seq = int(val[0]), int(val[1])
    if ini < 1 or seq < 1:
        raise ProtocolError(f"expected initiator id >= 1 and seq >= 1, found {val!r}", key)
    return TxnId(ini - 1, seq)


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


class _Dict:
    """Typed, strict access to one decoded map (exactly the expected keys, and any of the
    ``optional`` ones)."""

    def __init__(self, d: object, what: str, keys: set[str],
                 optional: set[str] | frozenset[str] = frozenset()) -> None:
        if not isinstance(d, Mapping):
            raise ProtocolError(f"{what}: expected a map, found {type(d).__name__}")
        found = set(d)
        if not keys <= found or found - keys - optional:
            missing, extra = sorted(keys - found), sorted(map(str, found - keys - optional))
            raise ProtocolError(f"{what}: missing keys {missing}, unknown keys {extra}",
                                (missing or extra)[0])
        self.d = d

    def raw(self, key: str) -> Any:
        return self.d[key]

    def num(self, key: str) -> float:
        x = self.d[key]
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ProtocolError(f"expected a finite number, found {x!r}", key)
        return float(x)

    def count(self, key: str) -> int:
        x = self.d[key]
        if not _is_int(x) or x < 0:
            raise ProtocolError(f"expected an integer >= 0, found {x!r}", key)
        return int(x)

    def ident(self, key: str) -> int:
        x = self.d[key]
        if not _is_int(x) or x < 1:
            raise ProtocolError(f"expected an id >= 1, found {x!r}", key)
        return int(x) - 1

    def opt_ident(self, key: str) -> int | None:
        """An id >= 1 or None (nil on the wire)."""
        return None if self.d[key] is None else self.ident(key)

    def claim(self, key: str) -> tuple[int, int] | None:
        """[slot id >= 1, epoch >= 0] or None (nil)."""
        x = self.d[key]
        if x is None:
            return None
        if (not isinstance(x, list | tuple) or len(x) != 2 or not all(_is_int(e) for e in x)
                or x[0] < 1 or x[1] < 0):
            raise ProtocolError(f"expected [slot id, epoch] or nil, found {x!r}", key)
        return int(x[0]) - 1, int(x[1])

    def holder(self, key: str) -> tuple[int, int, int]:
        """[agent id >= 1, slot id >= 1, epoch >= 0]."""
        x = self.d[key]
        if (not isinstance(x, list | tuple) or len(x) != 3 or not all(_is_int(e) for e in x)
                or x[0] < 1 or x[1] < 1 or x[2] < 0):
            raise ProtocolError(f"expected [agent id, slot id, epoch], found {x!r}", key)
        return int(x[0]) - 1, int(x[1]) - 1, int(x[2])

    def flag(self, key: str) -> bool:
        x = self.d[key]
        if not isinstance(x, bool):
            raise ProtocolError(f"expected true/false, found {x!r}", key)
        return x

    def vec(self, key: str, n: int | None = None) -> list[float]:
        x = self.d[key]
        if not isinstance(x, list | tuple):
            raise ProtocolError(f"expected a list of numbers, found {x!r}", key)
        if n is None and len(x) not in (2, 3):
            raise ProtocolError(f"expected 2 or 3 numbers, found {len(x)}", key)
        if n is not None and len(x) != n:
            raise ProtocolError(f"expected {n} numbers, found {len(x)}", key)
        out = []
        for e in x:
            if isinstance(e, bool) or not isinstance(e, int | float) or not math.isfinite(e):
                raise ProtocolError(f"expected finite numbers, found {e!r}", key)
            out.append(float(e))
        return out

    def matrix(self, key: str, dim: int) -> list[list[float]]:
        x = self.d[key]
        if not isinstance(x, list | tuple) or len(x) != 3:
            raise ProtocolError(f"expected 3 rows of {dim} numbers, found {x!r}", key)
        return [_Dict({key: row}, key, {key}).vec(key, dim) for row in x]

    def ident_list(self, key: str) -> list[int]:
        x = self.d[key]
        if not isinstance(x, list | tuple) or not all(_is_int(e) and e >= 1 for e in x):
            raise ProtocolError(f"expected a list of ids >= 1, found {x!r}", key)
        if len(set(x)) != len(x):
            raise ProtocolError(f"expected distinct ids, found {x!r}", key)
        return [int(e) - 1 for e in x]

    def member_list(self, key: str) -> list[tuple[int, int, int]]:
        x = self.d[key]
        if not isinstance(x, list | tuple):
            raise ProtocolError(f"expected a list of [agent, slot, epoch], found {x!r}", key)
        out = []
        for row in x:
            if (not isinstance(row, list | tuple) or len(row) != 3
                    or not all(_is_int(e) for e in row) or row[0] < 1 or row[1] < 1
                    or row[2] < 0):
                raise ProtocolError(f"expected [agent id, slot id, epoch], found {row!r}", key)
            out.append((int(row[0]) - 1, int(row[1]) - 1, int(row[2])))
        return out
