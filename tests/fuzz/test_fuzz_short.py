"""The short fuzz campaign ``dev.py test`` runs: every network-facing decoder through its
public entry point, seeded structure-aware mutation (tests/fuzz/engine.py), zero crashes,
and enough inputs accepted that the fuzzer demonstrably gets past the framing (a fuzzer
that only ever hits CRC or msgpack failures proves nothing). ``python3 dev.py fuzz`` runs
the full campaign (>= 1e5 inputs per target, coverage-guided with atheris)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.fuzz import seeds
from tests.fuzz.engine import mutate
from tests.fuzz.gen import MavFramer, Source
from tests.fuzz.targets import all_targets

# inputs per target (the slow receivers get fewer: a scenario parse or an MCAP file load
# costs milliseconds) and the least share of them that must decode
SHORT = {"mcap_reader": (80, 0.3), "scenario": (200, 0.2), "swap_messages": (2000, 0.05),
         "wire": (3000, 0.05)}
DEFAULT = (1500, 0.2)


@pytest.mark.integration  # the plant targets use real UDP on loopback
@pytest.mark.parametrize("name", list(all_targets()))
def test_short_campaign_has_no_crash_and_gets_deep(name: str) -> None:
    n, floor = SHORT.get(name, DEFAULT)
    stats = mutate(all_targets()[name](), n, seed=7)
    assert stats.crashes == 0, "\n".join(
        f"input {r}\n{tb}" for r, tb in zip(stats.reproducers, stats.tracebacks, strict=True))
    assert stats.inputs == n
    assert stats.decoded_share >= floor, stats.line()


def test_framer_builds_frames_that_pymavlink_accepts_with_and_without_signature() -> None:
    """The structured MAVLink mode gets past CRC and signature checks (else the plant and
    agent targets would only exercise rejection)."""
    key = bytes(range(32))
    framer = MavFramer(seeds.crc_extras(), key)
    by_id = {mavlink.MAVLINK_MSG_ID_COMMAND_LONG: [seeds.plant_inbound_frames()[1][10:-2]]}
    plain = framer.v2(mavlink.MAVLINK_MSG_ID_COMMAND_LONG, by_id[76][0], 255, 190)
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = key
    rx.signing.allow_unsigned_callback = lambda _mav, _msgid: True
    msg = rx.parse_char(plain)
    assert msg is not None and msg.get_type() == "COMMAND_LONG" and msg.command == 400
    rx = mavlink.MAVLink(None)  # now as a signing receiver: no unsigned frames
    rx.robust_parsing = True
    rx.signing.secret_key = key
    signed = framer.v2(mavlink.MAVLINK_MSG_ID_COMMAND_LONG, by_id[76][0], 255, 190, sign=key)
    msg = rx.parse_char(signed)
    assert msg is not None and msg.get_type() == "COMMAND_LONG" and msg.get_signed()
    wrong = framer.v2(mavlink.MAVLINK_MSG_ID_COMMAND_LONG, by_id[76][0], 255, 190,
                      sign=bytes(32))
    assert rx.parse_char(wrong).get_type() == "BAD_DATA"
    assert framer.frame(Source(b""), by_id, 1, 1)  # an exhausted input still frames


def test_plant_timesync_request_is_answered_not_an_internal_error() -> None:
    """Regression (found by the fuzzer): a TIMESYNC request made the plant's handler raise
    (pymavlink's timesync_send has no target fields), logged with a traceback per datagram."""
    target = all_targets()["plant_gcs_unsigned"]()
    frame = bytes.fromhex("fd0c000000ffbf6f0000000000000000000015cd5b07aff4")
    assert target.run(b"\x00" + frame)  # handled: Finding is raised on a handler error
    assert target.state["counters"]["rx_handler_errors"] == 0


def test_corrupt_compressed_chunk_is_a_recording_error(tmp_path) -> None:
    """Regression (found by the fuzzer): a corrupt zstd chunk raised ZstdError out of
    load_recording instead of the documented RecordingError."""
    from ground.recording.reader import RecordingError, load_recording
    from tests.fuzz.targets import _mcap_seed

    buf = bytearray(_mcap_seed())
    i = buf.index(b"\x28\xb5\x2f\xfd")  # the first zstd frame's magic
    buf[i + 12:i + 40] = bytes(28)
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(buf[:i + 400]))  # no summary: the reader streams the chunks
    try:
        rec = load_recording(path)
    except RecordingError as exc:
        assert "bad.mcap" in str(exc)
    else:
        assert rec.truncated


@pytest.mark.parametrize("slot_state", [[], {}, ["held"]])
def test_a_telemetry_slot_state_that_is_a_list_or_map_is_a_wire_error(slot_state) -> None:
    """Regression (found by the fuzzer through the follower's and the leader's receive
    paths): an unhashable slot_state raised TypeError out of decode, which no receiver
    catches; one such payload on leader/state or cmd ended the process."""
    import msgpack

    from gscommon.wire import WireError, decode

    body = msgpack.unpackb(seeds.wire_payloads()[4])
    assert body[1] == "T"
    body[22] = slot_state
    with pytest.raises(WireError, match="slot_state"):
        decode(msgpack.packb(body))


@pytest.mark.parametrize("tail", ["\u00b2", "\u0663", "1\u00b9"])
def test_a_key_ending_in_a_non_ascii_digit_names_no_agent(tail: str) -> None:
    """Regression (found by the fuzzer through the leader's receive path): a liveliness key
    ``alive/²`` passed str.isdigit() and int() raised ValueError in agent_of_key."""
    from gscommon.keys import agent_of_key

    assert agent_of_key(f"gs/t/alive/{tail}") is None
