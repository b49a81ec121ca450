"""agent.runtime.mavcodec against pymavlink (the reference), byte for byte."""

from __future__ import annotations

import os
import random
import struct

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime import mavcodec  # noqa: E402


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_crc_matches_pymavlink():
    rng = random.Random(1)
    for n in (0, 1, 7, 60, 280):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert mavcodec.crc_x25(data) == mavlink.x25crc(data).crc


def test_set_position_target_is_byte_identical_to_pymavlink():
    rng = random.Random(2)
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=191)
    for k in range(600):  # seq wraps; zero accelerations exercise payload truncation
        acc = [0.0, 0.0, 0.0] if k % 5 == 0 else [rng.uniform(-9, 9) for _ in range(3)]
        if k % 7 == 0:
            acc[2] = 0.0
        t_ms = rng.randrange(2**32)
        seq = mav.seq
        want = mav.set_position_target_local_ned_encode(
            t_ms, 7, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F, 0, 0, 0, 0, 0, 0, *acc, 0,
            0).pack(mav)
        got = mavcodec.encode_set_position_target_local_ned(
            seq, 7, 191, t_ms, 7, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F,
            afx=acc[0], afy=acc[1], afz=acc[2])
        assert got == want, k
        # and pymavlink parses it back
        m = mavlink.MAVLink(None).parse_char(got)
        assert m is not None and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"


@pytest.mark.parametrize("vals", [(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
                                  (5, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0),  # truncated payload
                                  (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)])
def test_local_position_ned_decodes_like_pymavlink(vals):
    src = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    buf = src.local_position_ned_encode(*vals).pack(src)
    fr = mavcodec.split_frame(buf)
    assert fr is not None and fr.crc_ok
    assert (fr.msgid, fr.sysid, fr.compid) == (32, 3, 1)
    got = mavcodec.decode_local_position_ned(fr.payload)
    ref = mavlink.MAVLink(None).parse_char(buf)
    assert got == (ref.time_boot_ms, ref.x, ref.y, ref.z, ref.vx, ref.vy, ref.vz)
    assert got[1:] == tuple(_f32(x) for x in vals[1:])


def test_heartbeat_decodes_like_pymavlink():
    src = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    buf = src.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                               157, 6 << 16, mavlink.MAV_STATE_ACTIVE).pack(src)
    fr = mavcodec.split_frame(buf)
    assert fr is not None and fr.crc_ok and fr.msgid == 0
    assert mavcodec.decode_heartbeat(fr.payload) == (6 << 16, mavlink.MAV_TYPE_QUADROTOR,
                                                    mavlink.MAV_AUTOPILOT_PX4, 157,
                                                    mavlink.MAV_STATE_ACTIVE, 3)


def test_what_is_not_one_v2_frame_is_left_to_pymavlink():
    src = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    one = src.local_position_ned_encode(1, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0).pack(src)
    assert mavcodec.split_frame(one + one) is None  # two frames in one datagram
    assert mavcodec.split_frame(one[:-1]) is None  # cut short
    assert mavcodec.split_frame(b"\xfe" + one[1:]) is None  # v1 magic
    assert mavcodec.split_frame(b"") is None
    bad = bytearray(one)
    bad[12] ^= 0x40
    fr = mavcodec.split_frame(bytes(bad))
    assert fr is not None and fr.crc_ok is False
    other = src.sys_status_encode(1, 1, 1, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0).pack(src)
    fr = mavcodec.split_frame(other)
    assert fr is not None and fr.msgid == 1 and fr.crc_ok is None  # not checked here


def test_fuzz_only_frame_or_none():
    rng = random.Random(3)
    src = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    good = src.local_position_ned_encode(1, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0).pack(src)
    for _ in range(3000):
        buf = bytearray(good)
        for _ in range(rng.randrange(1, 4)):
            op = rng.randrange(3)
            if op == 0 and buf:
                buf[rng.randrange(len(buf))] = rng.randrange(256)
            elif op == 1 and buf:
                del buf[rng.randrange(len(buf)):]
            else:
                buf += bytes(rng.randrange(256) for _ in range(rng.randrange(20)))
        fr = mavcodec.split_frame(bytes(buf))
        if fr is not None and fr.msgid == 32 and fr.crc_ok:
            mavcodec.decode_local_position_ned(fr.payload)
