"""agent.runtime.vehicle.VehicleLink over a loopback UDP socket: the polled socket, the
mavcodec fast path, the pymavlink fallback, frames and sequence numbers."""

from __future__ import annotations

import os
import socket
import struct
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import numpy.testing as npt  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime.vehicle import RELOCK_AFTER_S, VehicleLink  # noqa: E402
from gscommon.frames import ned_to_world, world_to_ned  # noqa: E402
from gscommon.mavsign import signing_timestamp  # noqa: E402
from tests.conftest import examples


def _f32(xs):
    return [struct.unpack("<f", struct.pack("<f", x))[0] for x in xs]


class _Vehicle:
    """A fake flight controller (system 3, component 1) on an ephemeral port."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        self.parser = mavlink.MAVLink(None)

    def send(self, port: int, msg: mavlink.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    def recv(self) -> mavlink.MAVLink_message:
        data, _ = self.sock.recvfrom(4096)
        msgs = self.parser.parse_buffer(data)
        assert msgs and len(msgs) == 1
        return msgs[0]


def _link() -> tuple[VehicleLink, int]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 3, clock=lambda: 42.0)
    link.open()
    return link, port


def _poll_until(link: VehicleLink, n: int) -> None:
    got = 0
    for _ in range(2000):
        got += link.poll()
        if got >= n:
            return
    raise AssertionError(f"{got} of {n} datagrams")


def test_position_heartbeat_and_ack_reach_the_state_in_the_paper_frame():
    link, port = _link()
    veh = _Vehicle()
    try:
        # before the vehicle's first heartbeat (the link) a position is not used
        veh.send(port, veh.mav.local_position_ned_encode(5, 9.0, 9.0, 9.0, 0, 0, 0))
        _poll_until(link, 1)
        assert link.world_state() is None and not link.connected
        veh.send(port, veh.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                                mavlink.MAV_AUTOPILOT_PX4, 128 | 1, 6 << 16,
                                                mavlink.MAV_STATE_ACTIVE))
        veh.send(port, veh.mav.local_position_ned_encode(5, 1.5, -2.0, -10.0, 0.25, 0.5, -1.0))
        veh.send(port, veh.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, 4))
        veh.send(port, veh.mav.sys_status_encode(1, 1, 1, 100, 16200, -1, 100, 0, 0, 0, 0, 0,
                                                 0))  # not used: dropped by its header
        _poll_until(link, 4)
        p, v, t = link.world_state()
        npt.assert_array_equal(p, ned_to_world(np.array([1.5, -2.0, -10.0])))
        npt.assert_array_equal(v, ned_to_world(np.array([0.25, 0.5, -1.0])))
        assert t == 42.0
        st = link.state
        assert st.status is not None and st.status.armed and st.status.offboard
        assert st.acks == [(mavlink.MAV_CMD_DO_SET_MODE, 4)]
        assert (st.rx_frames, st.fast_frames, st.bad_frames) == (4, 2, 0)
        assert link.connected
    finally:
        link.close()
        veh.sock.close()


def test_garbage_and_other_systems_are_dropped():
    link, port = _link()
    veh = _Vehicle()
    other = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    try:
        veh.sock.sendto(b"\xfd\x05garbage-garbage", ("127.0.0.1", port))
        buf = bytearray(veh.mav.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0, 0, 0).pack(veh.mav))
        buf[12] ^= 0xFF  # CRC no longer matches
        veh.sock.sendto(bytes(buf), ("127.0.0.1", port))
        veh.sock.sendto(other.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0, 0, 0).pack(other),
                        ("127.0.0.1", port))
        _poll_until(link, 3)
        assert link.world_state() is None
        assert link.state.bad_frames >= 1 and link.state.rx_frames == 0
    finally:
        link.close()
        veh.sock.close()


def test_setpoints_in_ned_with_one_sequence_for_all_frames():
    link, port = _link()
    veh = _Vehicle()
    try:
        veh.send(port, veh.mav.heartbeat_encode(2, 12, 0, 0, 4))  # the link learns its peer
        _poll_until(link, 1)
        accel = (0.5, -1.25, 2.0)
        link.send_accel(accel, 1234)
        link.send_command("arm")
        link.send_accel(np.array(accel), 1235)
        m1, m2, m3 = veh.recv(), veh.recv(), veh.recv()
        assert m1.get_type() == m3.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        assert m2.get_type() == "COMMAND_LONG"
        assert [m.get_seq() for m in (m1, m2, m3)] == [0, 1, 2]
        assert (m1.get_srcSystem(), m1.get_srcComponent()) == (3, 191)
        assert (m1.time_boot_ms, m1.target_system, m1.target_component) == (1234, 3, 1)
        want = _f32(world_to_ned(np.array(accel)).tolist())
        assert [m1.afx, m1.afy, m1.afz] == want == [m3.afx, m3.afy, m3.afz]
        assert m1.type_mask == 0x0C3F and m1.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    finally:
        link.close()
        veh.sock.close()


# ---------------------------------------------------------------- signing and source lock

KEY = bytes(range(32))


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _signed_vehicle(key: bytes) -> _Vehicle:
    veh = _Vehicle()
    sg = veh.mav.signing
    sg.secret_key, sg.sign_outgoing, sg.link_id = key, True, 0
    sg.timestamp = signing_timestamp(time.time_ns())
    veh.parser.signing.secret_key = KEY
    veh.parser.signing.timestamp = sg.timestamp
    veh.parser.robust_parsing = True
    return veh


def _keyed_link(clock: _Clock, key: bytes | None = KEY) -> tuple[VehicleLink, int]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 3, clock=clock, key=key)
    link.open()
    return link, port


def _hb(veh: _Vehicle) -> mavlink.MAVLink_message:
    return veh.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                    128 | 1, 6 << 16, mavlink.MAV_STATE_ACTIVE)


def _lpn(veh: _Vehicle, x: float) -> mavlink.MAVLink_message:
    return veh.mav.local_position_ned_encode(5, x, 0.0, -1.0, 0, 0, 0)


def test_a_keyed_link_uses_only_correctly_signed_frames_and_signs_all_it_sends():
    clock = _Clock()
    link, port = _keyed_link(clock)
    veh = _signed_vehicle(KEY)
    plain = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    wrong = _signed_vehicle(bytes(32))
    try:
        veh.send(port, _hb(veh))
        veh.send(port, _lpn(veh, 1.0))
        _poll_until(link, 2)
        assert link.connected and link.world_state()[0][0] == 1.0
        # from the vehicle's own address: unsigned, wrongly signed, replayed
        veh.sock.sendto(_lpn(veh, 9.0).pack(plain), ("127.0.0.1", port))
        veh.sock.sendto(_lpn(wrong, 9.0).pack(wrong.mav), ("127.0.0.1", port))
        recorded = _lpn(veh, 9.0).pack(veh.mav)
        veh.sock.sendto(recorded, ("127.0.0.1", port))
        veh.sock.sendto(recorded, ("127.0.0.1", port))
        _poll_until(link, 4)
        assert link.world_state()[0][0] == 9.0  # the first copy of the recorded frame
        c = link.counters
        assert (c["mav_unsigned"], c["mav_bad_signature"], c["mav_replay"]) == (1, 1, 1)
        assert link.problem is None  # the vehicle's frames do verify
        # everything the link sends is signed with the key, timestamps strictly increasing
        link.send_heartbeat()
        link.send_accel((0.5, 0.0, 0.0), 10)
        link.send_command("arm")
        link.send_accel((0.5, 0.0, 0.0), 11)
        got = [veh.recv() for _ in range(4)]
        assert [m.get_type() for m in got] == ["HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED",
                                              "COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED"]
        assert all(m.get_signed() for m in got)
        assert [m.get_seq() for m in got] == [0, 1, 2, 3]
        stamps = [int.from_bytes(m.get_msgbuf()[-12:-6], "little") for m in got]
        assert stamps == sorted(set(stamps))
        assert abs(stamps[0] - signing_timestamp(time.time_ns())) < 500_000  # wall clock, 5 s
    finally:
        link.close()
        veh.sock.close()
        wrong.sock.close()


def test_a_key_mismatch_is_reported_not_silent():
    clock = _Clock()
    link, port = _keyed_link(clock)
    veh = _signed_vehicle(bytes(32))  # the vehicle has another key
    try:
        for _ in range(25):
            veh.send(port, _hb(veh))
        _poll_until(link, 25)
        assert not link.connected and link.state.status is None
        assert link.counters["mav_bad_signature"] == 25
        assert link.problem is not None and "--mavlink-key is not this vehicle's key" in \
            link.problem
    finally:
        link.close()
        veh.sock.close()
    # an unkeyed agent whose vehicle signs: flies nothing, and says why
    link, port = _keyed_link(clock, key=None)
    veh = _signed_vehicle(KEY)
    try:
        for _ in range(25):
            veh.send(port, _hb(veh))
        _poll_until(link, 25)
        assert link.problem is not None and "has no --mavlink-key" in link.problem
    finally:
        link.close()
        veh.sock.close()


@pytest.mark.parametrize("key", [None, KEY])
def test_the_link_locks_onto_the_vehicles_address(key):
    clock = _Clock()
    link, port = _keyed_link(clock, key)
    veh = _signed_vehicle(KEY) if key else _Vehicle()
    spoofer = _Vehicle()  # another local socket, same system id, valid frames
    if key:  # it even holds the key: the lock, not the signature, stops it
        spoofer = _signed_vehicle(KEY)
    try:
        veh.send(port, _hb(veh))
        veh.send(port, _lpn(veh, 1.0))
        _poll_until(link, 2)
        assert link.vehicle_address == veh.sock.getsockname()
        spoofer.send(port, _lpn(spoofer, 50.0))
        spoofer.send(port, _hb(spoofer))
        _poll_until(link, 2)
        assert link.world_state()[0][0] == 1.0
        assert link.counters["mav_wrong_source"] == 2
        # the vehicle silent for RELOCK_AFTER_S: a new address's heartbeat takes the link
        # (a vehicle restarted elsewhere), its position before that heartbeat does not count
        clock.t += RELOCK_AFTER_S + 0.1
        spoofer.send(port, _lpn(spoofer, 60.0))
        spoofer.send(port, _hb(spoofer))
        spoofer.send(port, _lpn(spoofer, 70.0))
        _poll_until(link, 3)
        assert link.vehicle_address == spoofer.sock.getsockname()
        assert link.world_state()[0][0] == 70.0
        assert link.counters["mav_relock"] == 1 and link.counters["mav_wrong_source"] == 3
        # and the old address is now the stranger
        veh.send(port, _lpn(veh, 2.0))
        _poll_until(link, 1)
        assert link.world_state()[0][0] == 70.0 and link.counters["mav_wrong_source"] == 4
    finally:
        link.close()
        veh.sock.close()
        spoofer.sock.close()


def test_several_frames_in_one_datagram_are_each_checked():
    clock = _Clock()
    link, port = _keyed_link(clock)
    veh = _signed_vehicle(KEY)
    plain = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    try:
        # PX4 packs one send cycle's messages into one datagram
        buf = _hb(veh).pack(veh.mav) + _lpn(veh, 4.0).pack(veh.mav) + \
            _lpn(veh, 5.0).pack(plain) + veh.mav.command_ack_encode(176, 0).pack(veh.mav)
        veh.sock.sendto(buf, ("127.0.0.1", port))
        _poll_until(link, 1)
        assert link.state.status is not None and link.world_state()[0][0] == 4.0
        assert link.state.acks == [(176, 0)] and link.counters["mav_unsigned"] == 1
        # a v1 frame cannot carry a signature
        v1 = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        v1.WIRE_PROTOCOL_VERSION = "1.0"
        veh.sock.sendto(_lpn(veh, 6.0).pack(v1, force_mavlink1=True), ("127.0.0.1", port))
        _poll_until(link, 1)
        assert link.world_state()[0][0] == 4.0 and link.state.bad_frames == 1
    finally:
        link.close()
        veh.sock.close()


def test_a_vehicle_restarted_on_the_same_address_keeps_the_link():
    """A plant or PX4 SITL restart: same port, a new process with a new signing state; its
    timestamps start from the wall clock, above everything its predecessor sent."""
    clock = _Clock()
    link, port = _keyed_link(clock)
    veh = _signed_vehicle(KEY)
    addr = veh.sock.getsockname()
    try:
        veh.send(port, _hb(veh))
        veh.send(port, _lpn(veh, 1.0))
        _poll_until(link, 2)
        veh.sock.close()
        clock.t += 1.0  # shorter than RELOCK_AFTER_S: no relock involved
        veh = _signed_vehicle(KEY)
        veh.sock.close()
        veh.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        veh.sock.bind(addr)
        veh.sock.settimeout(2.0)
        veh.send(port, _hb(veh))
        veh.send(port, _lpn(veh, 2.0))
        _poll_until(link, 2)
        assert link.world_state()[0][0] == 2.0
        assert link.vehicle_address == addr and not link.counters
    finally:
        link.close()
        veh.sock.close()


@settings(max_examples=examples(300), deadline=None)
@given(st.data())
def test_no_datagram_raises_and_only_intact_signed_frames_count(data):
    """Random bytes and mutations of valid signed datagrams: never an exception; a position
    is taken only from a frame that still verifies."""
    link = VehicleLink("udpin:127.0.0.1:14540", 3, clock=lambda: 1.0, key=KEY)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
    mav.signing.timestamp = signing_timestamp(time.time_ns())
    addr = ("127.0.0.1", 14580)
    link._on_datagram(bytes(_HB_MSG.pack(mav)), addr)
    good = bytes(mav.local_position_ned_encode(5, 7.0, 0, 0, 0, 0, 0).pack(mav))
    kind = data.draw(st.sampled_from(["random", "flip", "cut", "glue"]))
    if kind == "random":
        buf = data.draw(st.binary(max_size=300))
    elif kind == "flip":
        i = data.draw(st.integers(0, len(good) - 1))
        buf = good[:i] + bytes([good[i] ^ data.draw(st.integers(1, 255))]) + good[i + 1:]
    elif kind == "cut":
        buf = good[:data.draw(st.integers(0, len(good) - 1))]
    else:
        buf = good + data.draw(st.binary(max_size=40))
    link._on_datagram(buf, addr)
    pos = link.world_state()
    if pos is not None:
        assert pos[0][0] == 7.0 and (kind == "glue" or buf == good)


_HB_MSG = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
