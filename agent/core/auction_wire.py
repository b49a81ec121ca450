"""The wire form of the mission-start auction's messages (agent/core/auction_agent.py,
module doc "Deltas"): a msgpack array with float64 prices (digests compare exact bits) and
the goals a delta names (nil: the whole copy). :func:`decode_auction` checks everything that
arrives and raises one :class:`gscommon.wire.WireError` naming what is wrong.

Ids and slots are 0-based inside (the key carries the 1-based sender); positions [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack

from gscommon.wire import WireError

__all__ = ["AUCTION_VERSION", "MAX_AGENTS", "AuctionMsg", "Record", "decode_auction",
           "encode_auction"]

AUCTION_VERSION = 2  # 2: deltas (the goals a message names)
MAX_AGENTS = 1024  # what the decoder accepts (a message is O(n) entries)


@dataclass(frozen=True)
class Record:
    """What apply_cycles needs of one agent, for the copy whose digest is ``h``."""

    agent: int
    slot: int  # its slot when the auction started
    epoch: int
    p: tuple[float, ...]  # its position at the freeze [m]
    c_cur: float  # C[agent, slot]
    c_target: float  # C[agent, its goal in H]


@dataclass(frozen=True)
class AuctionMsg:
    """One agent's broadcast: entries of its copy (phase, price, bidder) for ``goals``
    (None: every goal, the whole copy), its frozen position, the digest ``h`` of its copy
    when that is a complete last-phase assignment ("" otherwise), records for ``h`` (all it
    knows in a whole message), and ``digest``: its final claims' digest once done."""

    src: int
    phase: int
    price: tuple[float, ...]
    bidder: tuple[int, ...]
    p: tuple[float, ...]
    h: str = ""
    records: tuple[Record, ...] = ()
    digest: str = ""
    goals: tuple[int, ...] | None = None

    @property
    def full(self) -> bool:
        return self.goals is None


def encode_auction(msg: AuctionMsg) -> bytes:
    """The msgpack form (ids 0-based inside; the key carries the 1-based sender)."""
    recs = [[r.agent, r.slot, r.epoch, list(r.p), r.c_cur, r.c_target] for r in msg.records]
    goals = None if msg.goals is None else list(msg.goals)
    body = [AUCTION_VERSION, "auction", msg.src, msg.phase, list(msg.price), list(msg.bidder),
            list(msg.p), msg.h, recs, msg.digest, goals]
    out: bytes = msgpack.packb(body, use_single_float=False)
    return out


def _fail(what: str) -> WireError:
    return WireError(f"auction message: {what}")


def _int(x: Any, lo: int, hi: int, what: str) -> int:
    if not isinstance(x, int) or isinstance(x, bool) or not lo <= x <= hi:
        raise _fail(f"{what} {x!r}: expected an integer in {lo}..{hi}")
    return x


def _floats(x: Any, size: int, what: str) -> tuple[float, ...]:
    if not isinstance(x, list | tuple) or len(x) != size:
        raise _fail(f"{what}: expected {size} numbers")
    out = []
    for v in x:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise _fail(f"{what}: {v!r} is not a finite number")
        out.append(float(v))
    return tuple(out)


def _digest(x: Any, what: str) -> str:
    if not isinstance(x, str) or len(x) not in (0, 16) or any(c not in "0123456789abcdef"
                                                              for c in x):
        raise _fail(f"{what} {str(x)[:40]!r}: expected '' or 16 hex digits")
    return x


def _goals(x: Any, n: int) -> tuple[int, ...] | None:
    if x is None:
        return None
    if not isinstance(x, list) or len(x) > n:
        raise _fail(f"goals: expected nil or at most {n} goal indices")
    goals = tuple(_int(g, 0, n - 1, "goal") for g in x)
    if any(a >= b for a, b in zip(goals, goals[1:], strict=False)):
        raise _fail("goals: expected strictly increasing goal indices")
    return goals


def decode_auction(buf: bytes, n: int, dim: int) -> AuctionMsg:
    """The message of :func:`encode_auction` for a swarm of ``n`` agents in ``dim``
    dimensions; WireError (naming what is wrong) for anything else."""
    if not 1 <= n <= MAX_AGENTS:
        raise ValueError(f"decode_auction: n {n} not in 1..{MAX_AGENTS}")
    if len(buf) > 256 + n * (80 + 18 * dim):
        raise _fail(f"{len(buf)} bytes: too long for {n} agents")
    try:
        body = msgpack.unpackb(buf, use_list=True, strict_map_key=True, max_bin_len=0,
                               max_ext_len=0, max_map_len=0)
    except Exception as exc:  # msgpack raises several kinds
        raise _fail(f"not msgpack ({type(exc).__name__})") from None
    if not isinstance(body, list) or len(body) != 11:
        raise _fail("expected an array of 11 fields")
    if body[0] != AUCTION_VERSION or body[1] != "auction":
        raise _fail(f"version/kind {body[0]!r}/{str(body[1])[:20]!r}: expected "
                    f"{AUCTION_VERSION}/'auction'")
    src = _int(body[2], 0, n - 1, "sender")
    phase = _int(body[3], 0, 64, "phase")
    goals = _goals(body[10], n)
    size = n if goals is None else len(goals)
    price = _floats(body[4], size, "prices")
    if not isinstance(body[5], list) or len(body[5]) != size:
        raise _fail(f"bidders: expected {size} integers")
    bidder = tuple(_int(b, -1, n - 1, "bidder") for b in body[5])
    p = _floats(body[6], dim, "position")
    h = _digest(body[7], "state digest")
    if not isinstance(body[8], list) or len(body[8]) > n:
        raise _fail(f"records: expected at most {n}")
    recs = []
    seen: set[int] = set()
    for r in body[8]:
        if not isinstance(r, list) or len(r) != 6:
            raise _fail("record: expected [agent, slot, epoch, p, c_cur, c_target]")
        a = _int(r[0], 0, n - 1, "record agent")
        if a in seen:
            raise _fail(f"record of agent {a + 1} twice")
        seen.add(a)
        c = _floats(r[4:6], 2, "record costs")
        recs.append(Record(a, _int(r[1], 0, n - 1, "record slot"),
                           _int(r[2], 0, 2**62, "record epoch"),
                           _floats(r[3], dim, "record position"), c[0], c[1]))
    if recs and not h:
        raise _fail("records without a state digest")
    return AuctionMsg(src, phase, price, bidder, p, h, tuple(recs), _digest(body[9], "digest"),
                      goals)
