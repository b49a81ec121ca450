"""The agent's MAVLink link to its own vehicle (PX4, PX4 SITL or sim_plant) over UDP.

URLs: ``udpin:HOST:PORT`` (bind, learn the vehicle's address from its first packet — PX4
SITL's offboard link sends to 14540+i), ``udpout:HOST:PORT`` (send to the vehicle, e.g. a
flight controller's companion port), and MAVSDK's ``udp://HOST:PORT`` (= udpin).

The adapter only moves bytes: it parses with pymavlink (errors counted, never raised), keeps
the newest LOCAL_POSITION_NED / HEARTBEAT, and encodes what it is asked to send. Frames are
converted in gscommon.frames only.
"""

from __future__ import annotations

import asyncio
import os
import time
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
from gscommon.errors import GoalswapError  # noqa: E402
from gscommon.frames import ned_to_world, world_to_ned  # noqa: E402

__all__ = ["MavlinkUrl", "VehicleLink", "VehicleLinkError", "parse_url"]

ACCEL_ONLY_MASK = 0x0C3F  # ignore position, velocity, yaw, yaw rate (PX4 offboard accel)
COMPANION_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER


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


@dataclass
class _State:
    pos_ned: np.ndarray | None = None
    vel_ned: np.ndarray | None = None
    pos_rx_s: float = 0.0
    status: VehicleStatus | None = None
    hb_rx_s: float = 0.0
    new_heartbeat: bool = False
    acks: list[tuple[int, int]] = field(default_factory=list)
    rx_frames: int = 0
    bad_frames: int = 0


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.link.state.bad_frames += 1


class VehicleLink:
    """``async with VehicleLink(url, target_system) as link:`` then read :attr:`state`."""

    def __init__(self, url: str, target_system: int, clock: object = time.monotonic) -> None:
        self.url = parse_url(url)
        self.target_system = target_system
        self.state = _State()
        self._mav = mavlink.MAVLink(None, srcSystem=target_system,
                                    srcComponent=COMPANION_COMPONENT)
        self._mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._transport: asyncio.DatagramTransport | None = None
        self._peer: tuple[str, int] | None = None
        self._clock = clock

    async def __aenter__(self) -> VehicleLink:
        loop = asyncio.get_running_loop()
        try:
            if self.url.mode == "in":
                tr, _ = await loop.create_datagram_endpoint(
                    lambda: _Proto(self), local_addr=(self.url.host, self.url.port))
            else:
                tr, _ = await loop.create_datagram_endpoint(
                    lambda: _Proto(self), remote_addr=(self.url.host, self.url.port))
                self._peer = (self.url.host, self.url.port)
        except OSError as exc:
            raise VehicleLinkError(f"cannot open MAVLink {self.url.mode} "
                                   f"{self.url.host}:{self.url.port}: {exc.strerror or exc} "
                                   "(another agent or tool on that port?)") from None
        self._transport = tr  # type: ignore[assignment]
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    # ------------------------------------------------------------------ receive
    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        st = self.state
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises many types on garbage
            st.bad_frames += 1
            return
        now = self._clock()  # type: ignore[operator]
        for m in msgs:
            if m.get_srcSystem() != self.target_system or m.get_srcComponent() != 1:
                continue
            if self._peer is None and self.url.mode == "in":
                self._peer = addr
            st.rx_frames += 1
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED":
                vals = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz], dtype=float)
                if not np.all(np.isfinite(vals)):
                    st.bad_frames += 1
                    continue
                st.pos_ned, st.vel_ned, st.pos_rx_s = vals[:3], vals[3:], now
            elif kind == "HEARTBEAT":
                st.status = VehicleStatus.from_custom_mode(m.base_mode, m.custom_mode)
                st.hb_rx_s = now
                st.new_heartbeat = True
            elif kind == "COMMAND_ACK":
                st.acks.append((m.command, m.result))
                del st.acks[:-16]
            elif kind == "BAD_DATA":
                st.bad_frames += 1

    @property
    def connected(self) -> bool:
        return self._peer is not None

    def world_state(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(p, v) in the paper frame (3,) and the receive time, or None before any."""
        st = self.state
        if st.pos_ned is None or st.vel_ned is None:
            return None
        return ned_to_world(st.pos_ned), ned_to_world(st.vel_ned), st.pos_rx_s

    # ------------------------------------------------------------------ send
    def _send(self, msg: mavlink.MAVLink_message) -> None:
        if self._transport is None or self._peer is None:
            return
        self._transport.sendto(msg.pack(self._mav), self._peer)

    def send_accel(self, accel_world: np.ndarray, time_boot_ms: int) -> None:
        """Acceleration setpoint (paper frame, (3,)) as PX4 offboard acceleration control."""
        a = world_to_ned(accel_world)
        self._send(self._mav.set_position_target_local_ned_encode(
            time_boot_ms & 0xFFFFFFFF, self.target_system, 1, mavlink.MAV_FRAME_LOCAL_NED,
            ACCEL_ONLY_MASK, 0, 0, 0, 0, 0, 0, float(a[0]), float(a[1]), float(a[2]), 0, 0))

    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(self._mav.command_long_encode(self.target_system, 1, command, 0, *p))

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
