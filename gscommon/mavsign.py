"""MAVLink 2 message signing: key files, the signature, and the receiver's replay rules.

Pure (hashlib and struct only; no pymavlink, which the agent and the plant import and
tests/runtime/test_mavsign.py uses as the reference, byte for byte). The MAVLink signing
specification (mavlink.io, "Message signing"):

* a signed frame has bit 0 of ``incompat_flags`` set *before* its CRC is computed, and 13
  bytes after the CRC: ``link_id`` (1 byte), ``timestamp`` (6 bytes little endian, units of
  10 us since 2015-01-01 00:00 UTC) and ``signature`` (6 bytes) = the first 6 bytes of
  SHA-256(secret_key + header + payload + CRC + link_id + timestamp);
* a sender's timestamps are strictly increasing (here: the wall clock, or the previous
  timestamp + 1 when the clock has not moved on);
* a receiver keeps, per stream (link_id, system id, component id), the newest timestamp it
  accepted and rejects a frame whose timestamp is not newer (a replay); a stream it has not
  seen is accepted only if its timestamp is less than one minute behind the receiver's own
  clock. The stream table is updated only *after* the signature verified (pymavlink's
  ``check_signature`` updates it before: a forged frame with a far-future timestamp then
  locks the genuine sender out; sim_plant/link.py overrides it).

Key files (the agent's ``--mavlink-key`` and the plant's ``--signing-key``) hold one of,
surrounding whitespace ignored: 64 hexadecimal digits (the 32-byte key; what ``goalswap
secure init`` writes), exactly 32 raw bytes, or anything else - a passphrase hashed with
SHA-256 into the key, which is what MAVProxy's ``signing setup PASSPHRASE`` does.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import struct
from collections.abc import Callable
from enum import Enum
from pathlib import Path

from gscommon.errors import GoalswapError

__all__ = ["IFLAG_SIGNED", "NEW_STREAM_WINDOW", "SIGNATURE_LEN", "Signer", "SigningKeyError",
           "Verdict", "Verifier", "key_from_bytes", "load_key", "signature",
           "signing_timestamp"]

log = logging.getLogger(__name__)

IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
KEY_LEN = 32
MAVLINK_EPOCH_NS = 1_420_070_400 * 1_000_000_000  # 2015-01-01 00:00:00 UTC
NEW_STREAM_WINDOW = 6_000_000  # one minute in 10 us units (the specification's limit)
_TS_MAX = (1 << 48) - 1
_LINK_TS = struct.Struct("<BQ")


class SigningKeyError(GoalswapError, ValueError):
    """A key file that cannot be read or holds no key (the message names the file)."""


def signing_timestamp(unix_ns: int) -> int:
    """The signing timestamp of wall-clock time ``unix_ns`` [ns since 1970]: 10 us units
    since 2015-01-01, 48 bits."""
    ts = (unix_ns - MAVLINK_EPOCH_NS) // 10_000
    return ts if 0 <= ts <= _TS_MAX else (0 if ts < 0 else _TS_MAX)


def signature(key: bytes, frame: bytes | bytearray | memoryview, link_id: int,
              timestamp: int) -> bytes:
    """The 13-byte signature block for ``frame`` (a whole v2 frame up to and including its
    CRC, computed with bit 0 of incompat_flags set)."""
    tail = _LINK_TS.pack(link_id, timestamp)[:7]
    return tail + hashlib.sha256(b"".join((key, frame, tail))).digest()[:6]


class Signer:
    """The sending side of one link: its key, link id and strictly increasing timestamps."""

    __slots__ = ("key", "last", "link_id")

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes, found {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link id {link_id}: expected 0..255")
        self.key, self.link_id, self.last = key, link_id, -1

    def next_timestamp(self, now: int) -> int:
        """The timestamp of the next frame at clock reading ``now`` (10 us units)."""
        ts = now if now > self.last else self.last + 1
        self.last = ts
        return ts

    def sign(self, frame: bytes, now: int) -> bytes:
        """``frame`` (incompat bit 0 already set, CRC included) with its signature."""
        return frame + signature(self.key, frame, self.link_id, self.next_timestamp(now))


class Verdict(Enum):
    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"  # a timestamp not newer than its stream's, or a new stream too old


class Verifier:
    """The receiving side: checks a frame's signature, then its timestamp (see the module
    docstring). ``clock()`` is the receiver's signing timestamp now (10 us units), read only
    when a new stream appears; ``streams`` maps (link_id, sysid, compid) to the newest
    accepted timestamp, and only frames whose signature verified ever add to it."""

    __slots__ = ("clock", "key", "streams")

    def __init__(self, key: bytes, clock: Callable[[], int]) -> None:
        if len(key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes, found {len(key)}")
        self.key, self.clock = key, clock
        self.streams: dict[tuple[int, int, int], int] = {}

    def check(self, frame: bytes | bytearray, sysid: int, compid: int) -> Verdict:
        """The verdict on one whole v2 ``frame`` from (``sysid``, ``compid``); accepted
        timestamps are recorded."""
        if len(frame) < 12 + SIGNATURE_LEN or not frame[2] & IFLAG_SIGNED:
            return Verdict.UNSIGNED
        mac = hashlib.sha256(b"".join((self.key, frame[:-6]))).digest()[:6]
        if not hmac.compare_digest(mac, frame[-6:]):
            return Verdict.BAD_SIGNATURE
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], sysid, compid)
        last = self.streams.get(stream)
        if last is None:
            if ts + NEW_STREAM_WINDOW < self.clock():
                return Verdict.REPLAY
        elif ts <= last:
            return Verdict.REPLAY
        self.streams[stream] = ts
        return Verdict.OK


def key_from_bytes(raw: bytes) -> bytes:
    """The 32-byte secret key encoded by a key file's content ``raw`` (ValueError if none)."""
    if len(raw) == KEY_LEN and raw.strip() == raw and not _is_text(raw):
        return raw
    text = raw.decode("utf-8", errors="strict").strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("empty key file")
    return hashlib.sha256(text.encode("utf-8")).digest()


def _is_text(raw: bytes) -> bool:
    return raw.isascii() and all(32 <= b < 127 for b in raw)


def load_key(path: str | os.PathLike[str], option: str = "signing key") -> bytes:
    """Read a key file; :class:`SigningKeyError` naming ``option`` and the file on any
    problem. A key file others may read is used, with a warning (docker secrets are
    mounted 0444; ``goalswap secure init`` writes 0600)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        mode = p.stat().st_mode
    except OSError as exc:
        raise SigningKeyError(f"{option} {p}: cannot read the signing key: "
                              f"{exc.strerror or exc}") from None
    try:
        key = key_from_bytes(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"{option} {p}: not a signing key ({exc}); expected 64 hex "
                              "digits, 32 raw bytes or a passphrase") from None
    if mode & 0o077:
        log.warning("%s %s: readable by group or others (mode %o); chmod 600 it", option, p,
                    mode & 0o777)
    return key
