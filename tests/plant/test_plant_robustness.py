"""Signing accept/reject and fuzzed input: the plant drops and counts, and keeps serving."""

from __future__ import annotations

import random
import socket
import struct
from collections import Counter
from collections.abc import Callable

import numpy as np
from conftest import PORTS, PlantFactory
from hypothesis import given, settings
from hypothesis import strategies as st
from plant_client import Client, poll
from plant_scenarios import quad_scenario
from pymavlink.dialects.v20 import common as mavlink

from sim_plant.commander import Commander, CommanderConfig
from sim_plant.dynamics import QuadrotorParams
from sim_plant.endpoint import VehicleEndpoint
from sim_plant.link import Link
from sim_plant.setpoints import Limits
from sim_plant.telemetry import DEFAULT_RATES_HZ, StreamScheduler
from sim_plant.world import World

ClientFactory = Callable[..., Client]
KEY = bytes(range(32))


def test_signing_accepts_signed_and_rejects_unsigned_or_wrong_key(
        make_plant: PlantFactory, make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1), signing_keys={1: KEY})
    cnt = srv.counters[1]
    bad = make_client(signing_key=bytes(32), wait_first=False)  # wrong key
    # it rejects the plant's signed frames, but the socket still learns the plant's address
    poll(lambda: bad.recv(0.01) is bad or bool(bad.conn.clients), 2.0,
         "first datagram from the plant")
    # a forged frame whose timestamp is near the 48-bit end: pymavlink's own check records
    # it before the signature fails, and the real sender's stream (link 0, 255, 190) would
    # then be refused as a replay for good
    bad.mav.signing.timestamp = (1 << 48) - 100
    bad.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    poll(lambda: cnt["rx_bad_signature"] >= 1, 2.0, "wrong-key command rejected")
    bad.close()
    unsigned = make_client()
    unsigned.mav.heartbeat_send(6, 8, 0, 0, 0)  # unsigned heartbeat: still accepted
    unsigned.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    unsigned.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0,
                                                    1, 0, 0, 0, 0)
    poll(lambda: cnt["rx_unsigned"] >= 2 and cnt["rx_heartbeats"] >= 1, 2.0,
         "unsigned command and setpoint rejected")
    assert cnt["commands"] == 0 and cnt["setpoints"] == 0
    assert not srv.endpoint(1).commander.armed
    unsigned.close()
    good = make_client(signing_key=KEY)
    hb = good.wait("HEARTBEAT", timeout_s=2.5)
    assert hb.get_signed()  # the plant signs what it sends
    assert good.command(400, 1) == 0
    assert srv.endpoint(1).commander.armed
    # a recorded signed frame sent again is a replay: not obeyed
    frame = good.mav.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(good.mav)
    n_replay = cnt["rx_replay"]
    good.conn.write(frame)
    good.conn.write(frame)
    poll(lambda: cnt["rx_replay"] > n_replay, 2.0, "the replayed disarm rejected")
    assert cnt["commands"] == 2  # the arm and the first copy of the disarm
    assert cnt["rx_bad_signature"] == 1


def _frames() -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msgs = [
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0C3F, 0, 0, 0, 0,
                                                              0, 0, 1, 0, 0, 0, 0),
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink.MAVLink_command_long_message(1, 1, 176, 0, float("nan"), float("inf"), 0, 0,
                                             0, 0, 0),
    ]
    return [bytes(m.pack(mav)) for m in msgs]


def _fuzz_datagrams(rng: random.Random, n: int) -> list[bytes]:
    frames = _frames()
    out: list[bytes] = []
    for _ in range(n):
        f = bytearray(rng.choice(frames))
        kind = rng.randrange(6)
        if kind == 0:
            out.append(bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300))))
        elif kind == 1:
            out.append(bytes(f[: rng.randrange(1, len(f))]))  # truncated
        elif kind == 2:
            i = rng.randrange(1, len(f))
            f[i] ^= 1 << rng.randrange(8)  # corrupted
            out.append(bytes(f))
        elif kind == 3:
            f[7:10] = struct.pack("<I", 0xABCDEF)[:3]  # unknown message id
            out.append(bytes(f))
        elif kind == 4:
            out.append(bytes(f) + bytes(f[: rng.randrange(1, len(f))]))  # frame + partial
        else:
            out.append(bytes([0xFD, 0xFF, 0xFE]) + bytes(rng.getrandbits(8) for _ in range(20)))
    return out


def test_fuzzed_datagrams_are_dropped_and_counted_and_plant_survives(
        make_plant: PlantFactory, make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1))
    c = make_client()
    rng = random.Random(1234)
    cnt = srv.counters[1]
    base = cnt["rx_datagrams"]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dgrams = _fuzz_datagrams(rng, 3000)
    try:
        for k in range(0, len(dgrams), 100):  # paced: UDP drops what overflows the buffer
            # the real client stays alive (1 Hz heartbeats in real life), so the fuzzer's
            # valid frames from another address must not steal the link
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
            for dgram in dgrams[k:k + 100]:
                sock.sendto(dgram, (PORTS.host, PORTS.offboard_local))
            sent = k + len(dgrams[k:k + 100])
            poll(lambda s=sent: cnt["rx_datagrams"] - base >= s, 3.0, f"{sent} datagrams read")
    finally:
        sock.close()
    for key in ("rx_bad_crc", "rx_truncated", "rx_bad_prefix", "rx_unknown_msgid"):
        assert cnt[key] > 0, (key, dict(cnt))
    assert cnt["rx_handler_errors"] == 0
    # still alive and answering on the real client's link
    c.drain()
    c.wait("HEARTBEAT", timeout_s=2.5)
    assert c.command(400, 0, 21196) == 0  # forced disarm always works
    assert srv._thread is not None and srv._thread.is_alive()
    assert cnt["peer_changes"] == 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_parse_and_dispatch_never_raise(data: bytes) -> None:
    """Offline: arbitrary bytes (and those bytes after a valid prefix) through the same
    parse + dispatch path; allowed outcomes are 'handled' or 'counted'."""
    ep, link = _offline_endpoint()
    for dgram in (data, _frames()[0][:10] + data, _frames()[1] + data):
        for msg in link._parse(dgram):
            ep.handle(msg, link)
    assert link.mav.buf_len() == 0
    link.close()


_cache: dict[str, tuple[VehicleEndpoint, Link]] = {}


def _offline_endpoint() -> tuple[VehicleEndpoint, Link]:
    if "ep" not in _cache:
        counters: Counter[str] = Counter()
        world = World("quadrotor", np.zeros((1, 3)), QuadrotorParams())
        link = Link("offboard", 1, "127.0.0.1", 0, 9, counters)  # port 0: any free port
        sched = StreamScheduler()
        sched.add_link(0, "offboard", DEFAULT_RATES_HZ["offboard"], 0.0)
        cmdr = Commander.create(CommanderConfig(), (0.0, 0.0, 0.0))
        ep = VehicleEndpoint(0, 1, world, cmdr, sched, Limits(), {"offboard": link},
                             counters, 0.0)
        _cache["ep"] = (ep, link)
    ep, link = _cache["ep"]
    # Link.close is called per example; reopen cheaply by replacing the socket
    if link.sock.fileno() < 0:
        link.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        link.sock.bind(("127.0.0.1", 0))
    return ep, link


def test_a_huge_message_interval_reads_back_clamped() -> None:
    """SET_MESSAGE_INTERVAL takes a float (up to 3.4e38 us); GET_MESSAGE_INTERVAL answers in
    an int32. The reply to the read-back raised in pymavlink's packer (the handler error the
    fuzzer found, docs/fuzzing.md); it is clamped to the int32 range now."""
    ep, link = _offline_endpoint()
    ld = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    set_iv = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ld, 3.0e38, 0, 0, 0, 0, 0)
    get_iv = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, ld, 0, 0, 0, 0, 0, 0)
    sent: list[object] = []
    real = link.mav.message_interval_send

    def spy(msg_id: int, interval_us: int) -> None:
        sent.append(interval_us)
        real(msg_id, interval_us)

    link.mav.message_interval_send = spy
    try:
        ep.handle(set_iv, link)
        ep.handle(get_iv, link)  # raised struct.error before
    finally:
        link.mav.message_interval_send = real
    assert sent == [2**31 - 1]
