"""Structure-aware input construction for the fuzz targets (tests/fuzz/targets.py).

Every target takes one ``bytes`` input. Its first byte picks a *mode*: raw (the rest of the
input is the payload / datagram / file, exactly as a socket would deliver it) or structured
(the rest drives a :class:`Source`, which picks a real seed message and edits it: fields
replaced by NaN, inf, huge or negative integers, wrong types, deep nesting; MAVLink frames
re-framed with a *valid* CRC and, where the receiver checks it, a valid or wrong
signature). The mapping is deterministic, so a coverage-guided engine (atheris) steers the
structured modes as well as the raw one, and a reproducer is just the input bytes.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Sequence
from typing import Any, TypeVar

import msgpack

T = TypeVar("T")


class Source:
    """Reads decisions from fuzzer bytes; once exhausted every read returns zeros."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def byte(self) -> int:
        if self.pos >= len(self.data):
            return 0
        b = self.data[self.pos]
        self.pos += 1
        return b

    def take(self, n: int) -> bytes:
        out = self.data[self.pos:self.pos + n]
        self.pos += len(out)
        return out

    def rest(self) -> bytes:
        return self.take(len(self.data))

    def below(self, n: int) -> int:
        """An integer in [0, n)."""
        if n <= 1:
            return 0
        v = self.byte() if n <= 256 else self.byte() | self.byte() << 8
        return v % n

    def choice(self, seq: Sequence[T]) -> T:
        return seq[self.below(len(seq))]

    def flag(self) -> bool:
        return bool(self.byte() & 1)

    def u32(self) -> int:
        return int.from_bytes(self.take(4).ljust(4, b"\0"), "little")

    def f64(self) -> float:
        return float(struct.unpack("<d", self.take(8).ljust(8, b"\0"))[0])


NAN, INF = math.nan, math.inf
INTERESTING_INTS = (0, 1, -1, 2, 5, 6, 255, 256, 65535, 2**31 - 1, 2**31, 2**32, 2**53 + 1,
                    2**63 - 1, 2**64 - 1, -(2**63), 10**6, 10**6 + 1, -(10**6))
INTERESTING_FLOATS = (0.0, -0.0, NAN, INF, -INF, 1e308, -1e308, 3.4028235e38, 1e-310, 0.5,
                      -1.0, 1e6, 1e12)


def leaf(src: Source) -> Any:
    """One msgpack value from a small family of edge cases (or from the bytes)."""
    k = src.below(12)
    if k < 3:
        return src.choice((INTERESTING_INTS, INTERESTING_FLOATS, (None, True, False))[k])
    if k == 3:
        return src.choice(("", "E", "S", "prepare", "vote", "hold", "start", "land",
                           "mission_start", "held", "x" * 300, "\u00e9\U0001f600"))
    if k == 4:
        return src.take(src.below(8))
    if k == 5:
        return src.f64()
    if k == 6:
        return src.u32() - 2**31
    if k == 7:
        return [src.choice(INTERESTING_FLOATS) for _ in range(src.below(10))]
    if k == 8:
        return [src.choice(INTERESTING_INTS) for _ in range(src.below(6))]
    if k == 9:
        return {src.choice(("a", "kind", "txn", "t", "", "agent")): leaf(src)
                for _ in range(src.below(4))}
    if k == 10:
        return _nested(src)
    return [leaf(src) for _ in range(src.below(4))]


def _nested(src: Source) -> Any:
    """Deep nesting: a codec must refuse it, not recurse into it."""
    v: Any = leaf(src) if src.below(4) else []
    for _ in range(src.below(40)):
        v = [v] if src.flag() else {"k": v}
    return v


def edit(value: Any, src: Source, depth: int = 0) -> Any:
    """``value`` (a decoded msgpack structure) with one edit somewhere inside it."""
    if isinstance(value, list) and value and depth < 4 and src.below(3):
        i = src.below(len(value))
        op = src.below(6)
        out = list(value)
        if op == 0:
            del out[i]
        elif op == 1:
            out.insert(i, leaf(src))
        elif op == 2:
            out[i] = leaf(src)
        else:
            out[i] = edit(out[i], src, depth + 1)
        return out
    if isinstance(value, dict) and value and depth < 4 and src.below(3):
        keys = list(value)
        key = src.choice(keys)
        op = src.below(6)
        out_d = dict(value)
        if op == 0:
            del out_d[key]
        elif op == 1:
            out_d[src.choice(("extra", "", key + "_", "kind"))] = leaf(src)
        elif op == 2:
            out_d[key] = leaf(src)
        else:
            out_d[key] = edit(out_d[key], src, depth + 1)
        return out_d
    return leaf(src)


def edited_msgpack(seeds: Sequence[bytes], src: Source) -> bytes:
    """A seed payload decoded, edited 1-4 times, packed again (float32 or float64)."""
    base = msgpack.unpackb(src.choice(seeds), raw=False, strict_map_key=False)
    for _ in range(src.below(4) // 2):  # none (re-encoded only), one, rarely more
        base = edit(base, src)
    try:
        out = msgpack.packb(base, use_single_float=src.flag())
    except (OverflowError, ValueError, TypeError):
        return bytes(src.rest())  # an unpackable edit (int > 2**64): raw bytes instead
    assert isinstance(out, bytes)
    return out


# --------------------------------------------------------------------------- MAVLink

_MAVLINK_EPOCH_S = 1420070400.0
_F32_SPECIAL = tuple(struct.pack("<f", x) for x in (NAN, INF, -INF, 3.4028235e38, -1e30,
                                                      0.0, 1.0, 400.0, 21196.0, 176.0))


def _x25(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


class MavFramer:
    """MAVLink v2 (and v1) frames with a correct CRC for any payload bytes, signed with
    ``key`` or ``wrong_key`` or unsigned as the fuzzer decides. ``crc_extra``: msgid ->
    CRC_EXTRA of the dialect the receiver parses (pymavlink's table)."""

    def __init__(self, crc_extra: dict[int, int], key: bytes | None = None) -> None:
        self.crc_extra, self.key = crc_extra, key
        self.timestamp = int((1_900_000_000 - _MAVLINK_EPOCH_S) * 100_000)

    def v2(self, msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0,
           sign: bytes | None = None, link_id: int = 0, crc_ok: bool = True) -> bytes:
        payload = payload[:255]
        incompat = 1 if sign is not None else 0
        head = bytes((0xFD, len(payload), incompat, 0, seq & 0xFF, sysid & 0xFF,
                      compid & 0xFF)) + (msgid & 0xFFFFFF).to_bytes(3, "little")
        crc = _x25(head[1:] + payload)
        crc = _x25(bytes((self.crc_extra.get(msgid, 0),)), crc)
        if not crc_ok:
            crc ^= 0x5A5A
        frame = head + payload + crc.to_bytes(2, "little")
        if sign is None:
            return frame
        self.timestamp += 1
        tail = bytes((link_id,)) + self.timestamp.to_bytes(6, "little")
        sig = hashlib.sha256(sign + frame + tail).digest()[:6]
        return frame + tail + sig

    def v1(self, msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0) -> bytes:
        payload = payload[:255]
        head = bytes((0xFE, len(payload), seq & 0xFF, sysid & 0xFF, compid & 0xFF,
                      msgid & 0xFF))
        crc = _x25(bytes((self.crc_extra.get(msgid & 0xFF, 0),)), _x25(head[1:] + payload))
        return head + payload + crc.to_bytes(2, "little")

    def frame(self, src: Source, payloads: dict[int, list[bytes]], sysid: int,
              compid: int, depth: int = 0) -> bytes:
        """One datagram: a seed message's payload with fields overwritten (float slots
        set to NaN/inf/huge, integer bytes from the input), under a valid CRC, mostly from
        the expected system/component, signed or not; sometimes two frames or junk. An
        exhausted input reads as zeros, which pick the plain case at every choice."""
        msgid = src.u32() & 0xFFFFFF if src.below(8) == 7 else src.choice(sorted(payloads))
        pl = _edited_payload(src, payloads.get(msgid) or [b""])
        sys_id = src.byte() if src.below(6) == 5 else sysid
        comp_id = src.byte() if src.below(6) == 5 else compid
        signing = src.below(6)
        sign = None
        if self.key is not None and signing < 3:
            sign = self.key
        elif signing == 3:
            sign = bytes(32)  # wrong key
        out = self.v2(msgid, pl, sys_id, comp_id, src.byte(), sign, src.below(3),
                      crc_ok=src.below(16) != 15)
        tail = src.below(10)
        if tail == 1 and depth < 3:
            out += self.frame(src, payloads, sysid, compid, depth + 1)  # two in one datagram
        elif tail == 2:
            out = self.v1(msgid, pl, sys_id, comp_id, src.byte())
        elif tail == 3:
            out = out[:src.below(len(out) + 1)]
        elif tail == 4:
            out += src.take(src.below(16))
        return out


def _edited_payload(src: Source, choices: list[bytes]) -> bytes:
    pl = bytearray(src.choice(choices))
    for _ in range(src.below(5)):
        if not pl:
            break
        i = src.below(len(pl)) & ~3
        if src.flag():
            pl[i:i + 4] = src.choice(_F32_SPECIAL)
        else:
            pl[i] = src.byte()
    k = src.below(8)
    if k == 1:
        pl = pl.rstrip(b"\0")  # v2 truncation, possibly to nothing
    elif k == 2:
        pl += src.take(src.below(32))  # longer than the message
    elif k == 3:
        pl = pl[:src.below(len(pl) + 1)]
    return bytes(pl)


def pymavlink_payload(frame: bytes) -> tuple[int, bytes]:
    """(msgid, payload) of one packed v2 frame."""
    assert frame[0] == 0xFD, "expected a MAVLink 2 frame"
    return int.from_bytes(frame[7:10], "little"), frame[10:10 + frame[1]]
