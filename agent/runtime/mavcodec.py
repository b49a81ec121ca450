"""A small MAVLink v2 codec for the agent's hot path, pure functions over bytes.

At 100 Hz the agent receives one LOCAL_POSITION_NED and sends one
SET_POSITION_TARGET_LOCAL_NED per tick; pymavlink's generic parser and packer spend
~15 us and ~10 us of Python on each (a state machine per byte, message objects). This module
handles exactly those frames (plus HEARTBEAT) with ``struct`` and a table-driven X.25 CRC;
everything else is left to pymavlink, which stays the reference: tests/runtime/test_mavcodec.py
checks the output byte for byte against pymavlink and the decoder on pymavlink-packed frames.

Frame (v2): 0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE), payload
(trailing zero bytes truncated), CRC-16/MCRF4XX (X.25) over bytes 1.. of header + payload
+ the message's CRC_EXTRA byte, then 13 bytes of signature when incompat bit 0 is set
(gscommon/mavsign.py computes and checks those; the encoder here sets the bit when asked,
so that the CRC covers it as the signing specification requires).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["HEARTBEAT_ID", "LOCAL_POSITION_NED_ID", "SET_POSITION_TARGET_LOCAL_NED_ID",
           "Frame", "LocalPositionNed", "crc_x25", "decode_heartbeat",
           "decode_local_position_ned", "encode_set_position_target_local_ned", "split_frame",
           "split_frames"]

STX_V2: int = mavlink.PROTOCOL_MARKER_V2  # 0xFD
HEARTBEAT_ID: int = mavlink.MAVLINK_MSG_ID_HEARTBEAT
LOCAL_POSITION_NED_ID: int = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
SET_POSITION_TARGET_LOCAL_NED_ID: int = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
CRC_EXTRA: dict[int, int] = {
    HEARTBEAT_ID: mavlink.MAVLink_heartbeat_message.crc_extra,
    LOCAL_POSITION_NED_ID: mavlink.MAVLink_local_position_ned_message.crc_extra,
    SET_POSITION_TARGET_LOCAL_NED_ID:
        mavlink.MAVLink_set_position_target_local_ned_message.crc_extra,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK: mavlink.MAVLink_command_ack_message.crc_extra,
}
_SPT_CRC_EXTRA = CRC_EXTRA[SET_POSITION_TARGET_LOCAL_NED_ID]
_IFLAG_SIGNED: int = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN: int = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = 0
        tmp = byte
        for _ in range(8):  # X.25 reflected polynomial 0x8408, one byte folded in
            crc = (crc >> 1) ^ 0x8408 if (crc ^ tmp) & 1 else crc >> 1
            tmp >>= 1
        out.append(crc)
    return tuple(out)


_CRC_TABLE = _table()


def crc_x25(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX as MAVLink uses it (pymavlink's ``x25crc``), continued from ``crc``."""
    tab = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ tab[(crc ^ b) & 0xFF]
    return crc


class Frame(NamedTuple):
    """One v2 frame's header fields and its (possibly truncated) payload."""

    msgid: int
    seq: int
    sysid: int
    compid: int
    payload: bytes
    crc_ok: bool | None  # None: not checked (no CRC_EXTRA known here)


_HDR = struct.Struct("<BBBBBBBHB")  # stx len incompat compat seq sys comp msgid_lo msgid_hi


def split_frame(buf: bytes) -> Frame | None:
    """The frame if ``buf`` is exactly one MAVLink v2 frame, else None (caller falls back
    to pymavlink: v1, several frames in one datagram, garbage). The CRC is checked for the
    messages whose CRC_EXTRA this module knows."""
    n = len(buf)
    if n < 12 or buf[0] != STX_V2:
        return None
    plen, incompat = buf[1], buf[2]
    want = 12 + plen + (_SIGNATURE_LEN if incompat & _IFLAG_SIGNED else 0)
    if n != want or incompat & ~_IFLAG_SIGNED:
        return None
    _, _, _, _, seq, sysid, compid, lo, hi = _HDR.unpack_from(buf)
    msgid = lo | hi << 16
    end = 10 + plen
    payload = buf[10:end]
    extra = CRC_EXTRA.get(msgid)
    if extra is None:
        return Frame(msgid, seq, sysid, compid, payload, None)
    crc = crc_x25(memoryview(buf)[1:end])
    crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ extra) & 0xFF]
    return Frame(msgid, seq, sysid, compid, payload,
                 crc == (buf[end] | buf[end + 1] << 8))


def split_frames(buf: bytes) -> list[tuple[Frame, bytes]] | None:
    """Every frame of a datagram holding several whole v2 frames back to back (PX4 packs
    the messages of one send cycle into one datagram), each with its raw bytes; None if
    any part is not a whole v2 frame (v1, garbage, a frame cut short)."""
    out: list[tuple[Frame, bytes]] = []
    i, n = 0, len(buf)
    while i < n:
        if n - i < 12 or buf[i] != STX_V2:
            return None
        plen, incompat = buf[i + 1], buf[i + 2]
        if incompat & ~_IFLAG_SIGNED:
            return None
        end = i + 12 + plen + (_SIGNATURE_LEN if incompat & _IFLAG_SIGNED else 0)
        if end > n:
            return None
        raw = buf[i:end]
        fr = split_frame(raw)
        if fr is None:
            return None
        out.append((fr, raw))
        i = end
    return out or None


class LocalPositionNed(NamedTuple):
    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


_LPN = struct.Struct("<Iffffff")
_HB = struct.Struct("<IBBBBB")


def _pad(payload: bytes, size: int) -> bytes:
    return payload if len(payload) >= size else payload + bytes(size - len(payload))


def decode_local_position_ned(payload: bytes) -> LocalPositionNed:
    """LOCAL_POSITION_NED (#32) from a (truncated) v2 payload."""
    return LocalPositionNed._make(_LPN.unpack_from(_pad(payload, _LPN.size)))


def decode_heartbeat(payload: bytes) -> tuple[int, int, int, int, int, int]:
    """HEARTBEAT (#0): (custom_mode, type, autopilot, base_mode, system_status,
    mavlink_version) from a (truncated) v2 payload."""
    vals: tuple[int, int, int, int, int, int] = _HB.unpack_from(_pad(payload, _HB.size))
    return vals


_SPT = struct.Struct("<IfffffffffffHBBB")
_SPT_HEAD = struct.Struct("<BBBBBBBHB")


def encode_set_position_target_local_ned(
        seq: int, sysid: int, compid: int, time_boot_ms: int, target_system: int,
        target_component: int, coordinate_frame: int, type_mask: int,
        x: float = 0.0, y: float = 0.0, z: float = 0.0, vx: float = 0.0, vy: float = 0.0,
        vz: float = 0.0, afx: float = 0.0, afy: float = 0.0, afz: float = 0.0,
        yaw: float = 0.0, yaw_rate: float = 0.0, incompat_flags: int = 0) -> bytes:
    """SET_POSITION_TARGET_LOCAL_NED (#84) as a v2 frame, byte for byte what pymavlink's
    ``set_position_target_local_ned_encode(...).pack(mav)`` produces. With
    ``incompat_flags = 1`` (signed) the header says so and the caller appends the
    signature (gscommon.mavsign.Signer.sign): pymavlink's signed frame, byte for byte."""
    payload = _SPT.pack(time_boot_ms, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate,
                        type_mask, target_system, target_component, coordinate_frame)
    payload = payload.rstrip(b"\x00") or payload[:1]  # v2 truncation keeps >= 1 byte
    head = _SPT_HEAD.pack(STX_V2, len(payload), incompat_flags, 0, seq & 0xFF, sysid, compid,
                          SET_POSITION_TARGET_LOCAL_NED_ID, 0)
    crc = crc_x25(payload, crc_x25(memoryview(head)[1:]))
    crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ _SPT_CRC_EXTRA) & 0xFF]
    return head + payload + struct.pack("<H", crc)
