"""The agent's MAVLink link to its own vehicle (PX4, PX4 SITL or sim_plant) over UDP.

URLs: ``udpin:HOST:PORT`` (bind, learn the vehicle's address from its first packet — PX4
SITL's offboard link sends to 14540+i), ``udpout:HOST:PORT`` (send to the vehicle, e.g. a
flight controller's companion port), and MAVSDK's ``udp://HOST:PORT`` (= udpin).

The adapter only moves bytes. Its socket is non-blocking and *polled* by the control tick
(:meth:`VehicleLink.poll`), not registered with the event loop: a datagram then costs no
loop wake-up of its own. Frames on the hot path (LOCAL_POSITION_NED, HEARTBEAT) are decoded
by agent/runtime/mavcodec.py, frames the agent does not use are dropped by their header,
and everything else (COMMAND_ACK, MAVLink v1, several frames per datagram, garbage) goes
through pymavlink (errors counted, never raised). The setpoint is encoded by mavcodec (byte
for byte pymavlink's frame, sharing its sequence counter); commands and heartbeats by
pymavlink. It keeps the newest LOCAL_POSITION_NED / HEARTBEAT. Frames are converted in
gscommon.frames only.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.offboard import (  # noqa: E402
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_SUB_LAND,
    PX4_SUB_LOITER,
    VehicleStatus,
)
from agent.runtime import mavcodec  # noqa: E402
from gscommon.errors import GoalswapError  # noqa: E402
from gscommon.frames import ned_to_world, world_to_ned  # noqa: E402

__all__ = ["MavlinkUrl", "VehicleLink", "VehicleLinkError", "parse_url"]

# PX4 offboard acceleration: ignore position, velocity, yaw and yaw rate (0x0C3F)
ACCEL_ONLY_MASK = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1


class VehicleLinkError(GoalswapError):
    pass


@dataclass(frozen=True)
class MavlinkUrl:
    mode: str  # "in" | "out"
    host: str
    port: int


def parse_url(url: str) -> MavlinkUrl:
    for prefix, mode in (("udpin:", "in"), ("udpout:", "out"), ("udp://", "in"),
                         ("udpout://", "out"), ("udpin://", "in")):
        if url.startswith(prefix):
            rest = url[len(prefix):]
            host, _, port = rest.rpartition(":")
            try:
                port_i = int(port)
            except ValueError:
                break
            if not 0 < port_i < 65536:
                break
            return MavlinkUrl(mode, host or "0.0.0.0", port_i)
    raise VehicleLinkError(f"MAVLink URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT "
                           "or udp://HOST:PORT")


def _axis_signs(convert: Callable[[np.ndarray], np.ndarray]) -> tuple[float, float, float]:
    """The per-axis signs of a gscommon.frames conversion, which is a diagonal flip (the
    one place the frames are defined); checked on the basis so that a change there cannot
    go unnoticed here. Applied to 3 floats per message without a numpy round trip."""
    out = convert(np.eye(3))
    signs = np.diag(out)
    if not (np.array_equal(out, np.diag(signs)) and np.all(np.abs(signs) == 1.0)):
        raise AssertionError("gscommon.frames is no longer a diagonal sign flip")
    return (float(signs[0]), float(signs[1]), float(signs[2]))


_NED_TO_WORLD = _axis_signs(ned_to_world)
_WORLD_TO_NED = _axis_signs(world_to_ned)

# messages the agent reads; any other frame from the vehicle is dropped by its header
_USED = frozenset({mavcodec.LOCAL_POSITION_NED_ID, mavcodec.HEARTBEAT_ID,
                   mavlink.MAVLINK_MSG_ID_COMMAND_ACK})


@dataclass
class _State:
    pos_ned: tuple[float, float, float] | None = None
    vel_ned: tuple[float, float, float] | None = None
    pos_rx_s: float = 0.0
    status: VehicleStatus | None = None
    hb_rx_s: float = 0.0
    new_heartbeat: bool = False
    acks: list[tuple[int, int]] = field(default_factory=list)
    rx_frames: int = 0
    bad_frames: int = 0
    fast_frames: int = 0  # decoded by mavcodec
    _world: tuple[tuple[float, ...], tuple[float, ...], float] | None = None


class VehicleLink:
    """``async with VehicleLink(url, target_system) as link:``; call :meth:`poll` each tick,
    then read :attr:`state`."""

    def __init__(self, url: str, target_system: int, clock: object = time.monotonic) -> None:
        self.url = parse_url(url)
        self.target_system = target_system
        self.state = _State()
        self._mav = mavlink.MAVLink(None, srcSystem=target_system,
                                    srcComponent=COMPANION_COMPONENT)
        self._mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None
        self._clock = clock

    async def __aenter__(self) -> VehicleLink:
        self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        try:
            info = socket.getaddrinfo(self.url.host, self.url.port, socket.AF_INET,
                                      socket.SOCK_DGRAM)
            addr = (str(info[0][4][0]), int(info[0][4][1]))
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.setblocking(False)
                if self.url.mode == "in":
                    sock.bind(addr)
                else:
                    sock.bind(("0.0.0.0", 0))
                    self._peer = (addr[0], addr[1])
            except OSError:
                sock.close()
                raise
        except OSError as exc:
            raise VehicleLinkError(f"cannot open MAVLink {self.url.mode} "
                                   f"{self.url.host}:{self.url.port}: {exc.strerror or exc} "
                                   "(another agent or tool on that port?)") from None
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # ------------------------------------------------------------------ receive
    def poll(self, max_datagrams: int = 64) -> int:
        """Read every datagram waiting (at most ``max_datagrams``); returns how many."""
        sock = self._sock
        if sock is None:
            return 0
        n = 0
        while n < max_datagrams:
            try:
                data, addr = sock.recvfrom(4096)
            except BlockingIOError:
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                self.state.bad_frames += 1
                break
            n += 1
            self._on_datagram(data, addr)
        return n

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        fr = mavcodec.split_frame(data)
        if fr is not None and fr.msgid != mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            self._on_frame(fr, addr)
        else:
            self._on_other(data, addr)

    def _on_frame(self, fr: mavcodec.Frame, addr: tuple[str, int]) -> None:
        """One v2 frame split by mavcodec (the hot path: positions and heartbeats)."""
        st = self.state
        if fr.sysid != self.target_system or fr.compid != AUTOPILOT_COMPONENT:
            return
        if fr.crc_ok is False:
            st.bad_frames += 1
            return
        self._seen(addr)
        st.rx_frames += 1
        if fr.msgid not in _USED:
            return
        st.fast_frames += 1
        if fr.msgid == mavcodec.LOCAL_POSITION_NED_ID:
            m = mavcodec.decode_local_position_ned(fr.payload)
            self._position(m.x, m.y, m.z, m.vx, m.vy, m.vz)
        else:
            custom, _, _, base, _, _ = mavcodec.decode_heartbeat(fr.payload)
            self._heartbeat(base, custom)

    def _on_other(self, data: bytes, addr: tuple[str, int]) -> None:
        """Anything else (v1, several frames, COMMAND_ACK, garbage): pymavlink's parser."""
        st = self.state
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises many types on garbage
            st.bad_frames += 1
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                st.bad_frames += 1
                continue
            if (m.get_srcSystem() != self.target_system
                    or m.get_srcComponent() != AUTOPILOT_COMPONENT):
                continue
            self._seen(addr)
            st.rx_frames += 1
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED":
                self._position(m.x, m.y, m.z, m.vx, m.vy, m.vz)
            elif kind == "HEARTBEAT":
                self._heartbeat(m.base_mode, m.custom_mode)
            elif kind == "COMMAND_ACK":
                st.acks.append((m.command, m.result))
                del st.acks[:-16]

    def _seen(self, addr: tuple[str, int]) -> None:
        if self._peer is None and self.url.mode == "in":
            self._peer = addr

    def _position(self, x: float, y: float, z: float, vx: float, vy: float,
                  vz: float) -> None:
        st = self.state
        if not math.isfinite(x + y + z + vx + vy + vz):
            st.bad_frames += 1
            return
        st.pos_ned, st.vel_ned, st.pos_rx_s = (x, y, z), (vx, vy, vz), self._clock()  # type: ignore[operator]
        st._world = None

    def _heartbeat(self, base_mode: int, custom_mode: int) -> None:
        st = self.state
        st.status = VehicleStatus.from_custom_mode(base_mode, custom_mode)
        st.hb_rx_s = self._clock()  # type: ignore[operator]
        st.new_heartbeat = True

    @property
    def connected(self) -> bool:
        return self._peer is not None

    def world_state(self) -> tuple[tuple[float, ...], tuple[float, ...], float] | None:
        """(p, v) in the paper frame (3 floats each) and the receive time, or None before
        any position."""
        st = self.state
        if st.pos_ned is None or st.vel_ned is None:
            return None
        if st._world is None:
            sx, sy, sz = _NED_TO_WORLD
            (x, y, z), (vx, vy, vz) = st.pos_ned, st.vel_ned
            st._world = ((sx * x, sy * y, sz * z), (sx * vx, sy * vy, sz * vz), st.pos_rx_s)
        return st._world

    # ------------------------------------------------------------------ send
    def _sendto(self, buf: bytes) -> None:
        if self._sock is None or self._peer is None:
            return
        try:
            self._sock.sendto(buf, self._peer)
        except OSError:  # full buffer (BlockingIOError), unreachable: a lost datagram
            self.state.bad_frames += 1

    def _send(self, msg: mavlink.MAVLink_message) -> None:
        if self._sock is None or self._peer is None:
            return
        buf = msg.pack(self._mav)
        self._count_sent(len(buf))
        self._sendto(buf)

    def _count_sent(self, nbytes: int) -> None:
        mav = self._mav  # what MAVLink.send does after packing: one sequence for all frames
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += nbytes

    def send_accel(self, accel_world: np.ndarray | tuple[float, ...],
                   time_boot_ms: int) -> None:
        """Acceleration setpoint (paper frame, 3 values) as PX4 offboard acceleration
        control."""
        if self._sock is None or self._peer is None:
            return
        sx, sy, sz = _WORLD_TO_NED
        ax, ay, az = accel_world
        a = (sx * float(ax), sy * float(ay), sz * float(az))
        mav = self._mav
        buf = mavcodec.encode_set_position_target_local_ned(
            mav.seq, mav.srcSystem, mav.srcComponent, time_boot_ms & 0xFFFFFFFF,
            self.target_system, AUTOPILOT_COMPONENT, mavlink.MAV_FRAME_LOCAL_NED,
            ACCEL_ONLY_MASK, afx=a[0], afy=a[1], afz=a[2])
        self._count_sent(len(buf))
        self._sendto(buf)
    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(self._mav.command_long_encode(self.target_system, AUTOPILOT_COMPONENT,
                                                 command, 0, *p))

    def send_command(self, name: str) -> None:
        """``arm``, ``offboard``, ``hold``, ``land``, ``disarm``."""
        custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if name == "arm":
            self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        elif name == "disarm":
            self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        elif name == "offboard":
            self._command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_OFFBOARD, 0.0)
        elif name == "hold":
            self._command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_AUTO, PX4_SUB_LOITER)
        elif name == "land":
            self._command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_AUTO, PX4_SUB_LAND)
        else:
            raise ValueError(f"unknown vehicle command {name!r}")

    def request_position_rate(self, rate_hz: float) -> None:
        """LOCAL_POSITION_NED at ``rate_hz``; ATTITUDE off (the agent does not use it, and
        parsing it costs as much as the position stream)."""
        self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      float(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED), 1e6 / rate_hz)
        self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      float(mavlink.MAVLINK_MSG_ID_ATTITUDE), -1.0)

    def send_heartbeat(self) -> None:
        self._send(self._mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                              mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mavlink.MAV_STATE_ACTIVE))
