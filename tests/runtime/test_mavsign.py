"""gscommon.mavsign and the signed setpoint of agent.runtime.mavcodec, byte for byte against
pymavlink (the reference implementation of MAVLink 2 signing)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime import mavcodec  # noqa: E402
from gscommon.mavsign import (  # noqa: E402
    NEW_STREAM_WINDOW,
    Signer,
    SigningKeyError,
    Verdict,
    Verifier,
    key_from_bytes,
    load_key,
    signature,
    signing_timestamp,
)

KEY = bytes(range(32))
T0 = 339_000_000_000  # a signing timestamp in 2025 (10 us units since 2015)


def _signing_mav(key: bytes, link_id: int, timestamp: int, sysid: int = 7,
                 compid: int = 191) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.link_id = key, link_id
    mav.signing.timestamp, mav.signing.sign_outgoing = timestamp, True
    return mav


def _parser(key: bytes) -> mavlink.MAVLink:
    p = mavlink.MAVLink(None)
    p.signing.secret_key = key
    p.signing.timestamp = T0
    p.robust_parsing = True
    return p


def test_signing_timestamp_counts_10_us_since_2015() -> None:
    epoch_ns = 1_420_070_400 * 10**9
    assert signing_timestamp(epoch_ns) == 0
    assert signing_timestamp(epoch_ns + 1_000_000_000) == 100_000
    assert signing_timestamp(epoch_ns + 25_000) == 2
    assert signing_timestamp(0) == 0  # a clock before 2015 does not go negative


@pytest.mark.parametrize("link_id", [0, 1, 255])
def test_signature_block_is_pymavlinks(link_id: int) -> None:
    mav = _signing_mav(KEY, link_id, T0 + 12345)
    frame = mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)
    assert frame[2] & 1 and len(frame) > 13
    assert signature(KEY, frame[:-13], link_id, T0 + 12345) == frame[-13:]


def test_signed_setpoint_is_pymavlinks_frame_byte_for_byte() -> None:
    mav = _signing_mav(KEY, 0, T0)
    signer = Signer(KEY, 0)
    for seq, accel in enumerate([(0.5, -0.25, 1.0), (0.0, 0.0, 0.0), (-3.0, 2.0, -9.5)]):
        mav.seq = seq
        ref = mav.set_position_target_local_ned_encode(
            1234 + seq, 7, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F, 0, 0, 0, 0, 0, 0,
            *accel, 0, 0).pack(mav)
        ours = signer.sign(mavcodec.encode_set_position_target_local_ned(
            seq, 7, 191, 1234 + seq, 7, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F,
            afx=accel[0], afy=accel[1], afz=accel[2], incompat_flags=1), T0 + seq)
        assert ours == ref
        # and pymavlink's receiver, holding the key, takes it as correctly signed
        (msg,) = _parser(KEY).parse_buffer(ours)
        assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.get_signed()
        assert (msg.afx, msg.afy, msg.afz) == pytest.approx(accel)


def test_signer_timestamps_strictly_increase_even_when_the_clock_stalls() -> None:
    s = Signer(KEY)
    stamps = [s.next_timestamp(now) for now in (T0, T0, T0 - 50, T0 + 10, T0 + 10)]
    assert stamps == [T0, T0 + 1, T0 + 2, T0 + 10, T0 + 11]
    with pytest.raises(ValueError, match="32 bytes"):
        Signer(b"short")


def _frame(key: bytes, ts: int, link_id: int = 0) -> bytes:
    mav = _signing_mav(key, link_id, ts, sysid=7, compid=1)
    return bytes(mav.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0, 0, 0).pack(mav))


def test_verifier_accepts_signed_rejects_unsigned_forged_and_replayed() -> None:
    v = Verifier(KEY, lambda: T0)
    f1, f2 = _frame(KEY, T0), _frame(KEY, T0 + 5)
    assert v.check(f1, 7, 1) is Verdict.OK
    assert v.check(f1, 7, 1) is Verdict.REPLAY  # the same frame again
    assert v.check(f2, 7, 1) is Verdict.OK
    assert v.check(f1, 7, 1) is Verdict.REPLAY  # older than the stream's newest
    # another stream (link id) is independent
    assert v.check(_frame(KEY, T0 + 1, link_id=1), 7, 1) is Verdict.OK
    unsigned = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    raw = bytes(unsigned.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0, 0, 0).pack(unsigned))
    assert v.check(raw, 7, 1) is Verdict.UNSIGNED
    assert v.check(_frame(bytes(32), T0 + 9), 7, 1) is Verdict.BAD_SIGNATURE
    tampered = bytearray(_frame(KEY, T0 + 10))
    tampered[12] ^= 0x01  # one payload bit
    assert v.check(tampered, 7, 1) is Verdict.BAD_SIGNATURE


def test_a_forged_frame_with_a_future_timestamp_does_not_lock_the_sender_out() -> None:
    v = Verifier(KEY, lambda: T0)
    assert v.check(_frame(KEY, T0), 7, 1) is Verdict.OK
    forged = _frame(bytes(32), (1 << 48) - 10)  # wrong key, far-future timestamp
    assert v.check(forged, 7, 1) is Verdict.BAD_SIGNATURE
    assert v.check(_frame(KEY, T0 + 1), 7, 1) is Verdict.OK
    # pymavlink's own check records the forged timestamp first (why sim_plant overrides it)
    p = _parser(KEY)
    p.parse_buffer(_frame(KEY, T0))
    p.parse_buffer(forged)
    (m,) = p.parse_buffer(_frame(KEY, T0 + 1))
    assert m.get_type() == "BAD_DATA"


def test_a_new_stream_more_than_a_minute_old_is_a_replay() -> None:
    now = T0 + 2 * NEW_STREAM_WINDOW
    v = Verifier(KEY, lambda: now)
    assert v.check(_frame(KEY, now - NEW_STREAM_WINDOW - 1), 7, 1) is Verdict.REPLAY
    assert v.check(_frame(KEY, now - NEW_STREAM_WINDOW + 100), 7, 1) is Verdict.OK


def test_key_formats() -> None:
    assert key_from_bytes(b"ab" * 32) == bytes.fromhex("ab" * 32)
    assert key_from_bytes(b"  " + b"AB" * 32 + b"\n") == bytes.fromhex("ab" * 32)
    raw = bytes(range(200, 232))
    assert key_from_bytes(raw) == raw
    # a passphrase: SHA-256, as MAVProxy's `signing setup PASSPHRASE`
    import hashlib
    assert key_from_bytes(b"my passphrase\n") == hashlib.sha256(b"my passphrase").digest()
    with pytest.raises(ValueError, match="empty"):
        key_from_bytes(b" \n")


def test_load_key_names_the_file_and_warns_when_others_may_read_it(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with pytest.raises(SigningKeyError, match=r"--mavlink-key .*nokey: cannot read"):
        load_key(tmp_path / "nokey", "--mavlink-key")
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    with pytest.raises(SigningKeyError, match=r"empty.key: not a signing key \(empty"):
        load_key(empty, "--mavlink-key")
    good = tmp_path / "vehicle-1.key"
    good.write_text(KEY.hex() + "\n")
    good.chmod(0o600)
    with caplog.at_level(logging.WARNING):
        assert load_key(good) == KEY
    assert not caplog.records
    good.chmod(0o644)
    with caplog.at_level(logging.WARNING):
        assert load_key(good) == KEY
    assert "readable by group or others" in caplog.text and KEY.hex() not in caplog.text
