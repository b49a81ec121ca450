"""agent.runtime.vehicle.VehicleLink over a loopback UDP socket: the polled socket, the
mavcodec fast path, the pymavlink fallback, frames and sequence numbers."""

from __future__ import annotations

import os
import socket
import struct

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import numpy.testing as npt  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime.vehicle import VehicleLink  # noqa: E402
from gscommon.frames import ned_to_world, world_to_ned  # noqa: E402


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
        veh.send(port, veh.mav.local_position_ned_encode(5, 1.5, -2.0, -10.0, 0.25, 0.5, -1.0))
        veh.send(port, veh.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                                mavlink.MAV_AUTOPILOT_PX4, 128 | 1, 6 << 16,
                                                mavlink.MAV_STATE_ACTIVE))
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
