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

Source lock: the link locks onto the vehicle's address with the first valid HEARTBEAT of
the target system (component 1); from then on a datagram from any other address is dropped
unread and counted (``mav_wrong_source``), and before it only that heartbeat is used. Like
PX4, which keeps the first client address its UDP link hears, the lock does not follow a
new address while the vehicle speaks; it moves (``mav_relock``, a warning) only to a new
address that sends a valid heartbeat after the locked one has been silent ``RELOCK_AFTER_S``
- a vehicle restarted on a new address (a container with a new IP). A plant or PX4 SITL
restart keeps its address (it sends from its bound port), so the lock holds through it.

Signing (``key``, the agent's ``--mavlink-key``): every frame sent is MAVLink 2 signed (link
id 0, wall-clock timestamps, gscommon/mavsign.py; the hot-path setpoint by mavcodec +
mavsign, commands and heartbeats by pymavlink's signing with the same timestamp sequence),
and only frames whose signature verifies are used; the others are counted
(``mav_unsigned``, ``mav_bad_signature``, ``mav_replay``). Frames that are not whole v2
frames (v1, garbage) cannot be signed and are dropped. When ``PROBLEM_AFTER_FRAMES`` of
the vehicle's frames in a row fail, :attr:`VehicleLink.problem` says why (a key mismatch, or a
vehicle without a key) and it is logged as an error every ``PROBLEM_LOG_PERIOD_S``; the
same when this link has no key but the vehicle signs (its commands would be refused).
"""

from __future__ import annotations

import logging
import math
import os
import socket
import time
from collections import Counter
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
    PX4_SUB_RTL,
    VehicleStatus,
)
from agent.runtime import mavcodec  # noqa: E402
from gscommon.errors import GoalswapError  # noqa: E402
from gscommon.frames import ned_to_world, world_to_ned  # noqa: E402
from gscommon.mavsign import (  # noqa: E402
    IFLAG_SIGNED,
    Signer,
    Verdict,
    Verifier,
    signing_timestamp,
)

__all__ = ["RELOCK_AFTER_S", "MavlinkUrl", "VehicleLink", "VehicleLinkError", "parse_url"]

log = logging.getLogger(__name__)

RELOCK_AFTER_S = 3.0  # the locked address silent this long: a new one may take over
PROBLEM_AFTER_FRAMES = 20  # rejected vehicle frames, none verified: say why
PROBLEM_LOG_PERIOD_S = 10.0
SIGNING_LINK_ID = 0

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


_URL_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT or udp://HOST:PORT"
_SERIAL = ("serial:", "serial://", "/dev/", "com", "tty")


def parse_url(url: str) -> MavlinkUrl:
    """``--mavlink``'s URL; a :class:`VehicleLinkError` says what is wrong with it (a port
    outside 1-65535, a serial device: bridge it to UDP with mavlink-router)."""
    for prefix, mode in (("udpin://", "in"), ("udpout://", "out"), ("udp://", "in"),
                         ("udpin:", "in"), ("udpout:", "out")):
        if url.startswith(prefix):
            rest = url[len(prefix):]
            host, sep, port = rest.rpartition(":")
            if not sep or not port.isdigit():
                raise VehicleLinkError(f"MAVLink URL {url!r}: expected a port number after "
                                       f"the host ({_URL_FORMS})")
            port_i = int(port)
            if not 0 < port_i < 65536:
                raise VehicleLinkError(f"MAVLink URL {url!r}: port {port_i} out of range "
                                       "(1-65535)")
            return MavlinkUrl(mode, host or "0.0.0.0", port_i)
    if url.lower().startswith(_SERIAL):
        raise VehicleLinkError(
            f"MAVLink URL {url!r}: serial links are not supported; bridge the flight "
            "controller's serial port to UDP with mavlink-router on the companion computer "
            "and point --mavlink at its UDP endpoint (e.g. udpin:127.0.0.1:14540; "
            "docs/deployment.md, \"Real PX4 instead of the plant\")")
    raise VehicleLinkError(f"MAVLink URL {url!r}: expected {_URL_FORMS}")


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


_REJECTED = {Verdict.UNSIGNED: "mav_unsigned", Verdict.BAD_SIGNATURE: "mav_bad_signature",
             Verdict.REPLAY: "mav_replay"}


SETPOINT_GAP_S = 0.5  # a setpoint stream with a gap this long restarts (half COM_OF_LOSS_T)


class VehicleLink:
    """``async with VehicleLink(url, target_system) as link:``; call :meth:`poll` each tick,
    then read :attr:`state`. ``key``: the 32-byte MAVLink 2 signing key (None: unsigned, as
    before); ``counters``: where the ``mav_*`` drop counters go (the agent's)."""

    def __init__(self, url: str, target_system: int,
                 clock: Callable[[], float] = time.monotonic, key: bytes | None = None,
                 counters: Counter[str] | None = None,
                 wall_ns: Callable[[], int] = time.time_ns) -> None:
        self.url = parse_url(url)
        self.target_system = target_system
        self.state = _State()
        self.counters: Counter[str] = Counter() if counters is None else counters
        self._mav = mavlink.MAVLink(None, srcSystem=target_system,
                                    srcComponent=COMPANION_COMPONENT)
        self._mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None
        self.last_setpoint_s: float | None = None  # time.monotonic() of the newest setpoint
        self._stream_since_s = 0.0  # when the current gap-free setpoint stream began
        self._locked: tuple[str, int] | None = None  # the vehicle's address, once linked
        self._locked_rx_s = 0.0
        self._clock = clock
        self._wall_ns = wall_ns
        self._signer = Signer(key, SIGNING_LINK_ID) if key is not None else None
        self._verifier = (Verifier(key, lambda: signing_timestamp(self._wall_ns()))
                          if key is not None else None)
        if key is not None:
            sg = self._mav.signing
            sg.secret_key, sg.link_id, sg.sign_outgoing = key, SIGNING_LINK_ID, True
        self._rejected = 0  # vehicle frames rejected by the signature check in a row
        self._signed_seen = 0  # signed vehicle frames while we have no key
        self.problem: str | None = None
        self._problem_logged_s = -1e9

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
        locked = self._locked
        if (locked is not None and addr != locked
                and self._clock() - self._locked_rx_s < RELOCK_AFTER_S):
            self.counters["mav_wrong_source"] += 1  # the vehicle speaks: not even parsed
            return
        fr = mavcodec.split_frame(data)
        if fr is not None:
            self._on_frame(fr, data, addr)
            return
        frames = mavcodec.split_frames(data)
        if frames is not None:
            for fr, raw in frames:
                self._on_frame(fr, raw, addr)
        elif self._verifier is not None:
            self.state.bad_frames += 1  # v1 or garbage: nothing here can carry a signature
        else:
            self._on_other(data, addr)

    def _on_frame(self, fr: mavcodec.Frame, raw: bytes, addr: tuple[str, int]) -> None:
        """One whole v2 frame (the hot path: positions and heartbeats)."""
        st = self.state
        if fr.sysid != self.target_system or fr.compid != AUTOPILOT_COMPONENT:
            return
        if fr.crc_ok is False:
            st.bad_frames += 1
            return
        if not self._admit(raw, fr.msgid, addr):
            return
        st.rx_frames += 1
        if fr.msgid not in _USED:
            return
        if fr.msgid == mavcodec.LOCAL_POSITION_NED_ID:
            st.fast_frames += 1
            m = mavcodec.decode_local_position_ned(fr.payload)
            self._position(m.x, m.y, m.z, m.vx, m.vy, m.vz)
        elif fr.msgid == mavcodec.HEARTBEAT_ID:
            st.fast_frames += 1
            custom, _, _, base, _, _ = mavcodec.decode_heartbeat(fr.payload)
            self._heartbeat(base, custom)
        else:  # COMMAND_ACK: pymavlink decodes it (its CRC too)
            self._decode_other(raw, addr, admitted=True)

    def _admit(self, raw: bytes | None, msgid: int, addr: tuple[str, int]) -> bool:
        """Whether a frame of the target autopilot (``raw``: its bytes, None when only
        pymavlink's parse of an unsigned link has it) may be used: its signature (with a
        key), then its source (the lock)."""
        ver = self._verifier
        if ver is not None:
            assert raw is not None
            verdict = ver.check(raw, self.target_system, AUTOPILOT_COMPONENT)
            if verdict is not Verdict.OK:
                self.counters[_REJECTED[verdict]] += 1
                self._rejected += 1
                if self._rejected >= PROBLEM_AFTER_FRAMES:
                    self._report("signature", verdict)
                return False
            self._rejected = 0
            if self.problem is not None:
                self.problem = None
        elif raw is not None and raw[2] & IFLAG_SIGNED:
            self._signed_seen += 1
            if self._signed_seen == PROBLEM_AFTER_FRAMES:
                self._report("unkeyed", Verdict.OK)
        if addr == self._locked:
            self._locked_rx_s = self._clock()
            return True
        if msgid != mavcodec.HEARTBEAT_ID:  # before the link (or from a new address)
            if self._locked is not None:
                self.counters["mav_wrong_source"] += 1
            return False
        self._lock(addr)
        return True

    def _lock(self, addr: tuple[str, int]) -> None:
        if self._locked is not None:
            self.counters["mav_relock"] += 1
            log.warning("vehicle %d: MAVLink link moves from %s:%d to %s:%d (the old address "
                        "was silent %.1f s)", self.target_system, *self._locked, *addr,
                        self._clock() - self._locked_rx_s)
        self._locked = addr
        self._locked_rx_s = self._clock()
        if self.url.mode == "in":
            self._peer = addr

    def _report(self, kind: str, verdict: Verdict) -> None:
        now = self._clock()
        if self.problem is not None and now - self._problem_logged_s < PROBLEM_LOG_PERIOD_S:
            return
        if kind == "signature":
            if verdict is Verdict.UNSIGNED:
                why = ("its frames are unsigned: the vehicle has no signing key (give the "
                       "plant --signing-key / provision PX4 with SETUP_SIGNING) or they are "
                       "forged")
            elif verdict is Verdict.REPLAY:
                why = ("its frames carry old timestamps: a replay, or a vehicle clock more "
                       "than a minute behind this host's")
            else:
                why = ("its frames fail the signature check: --mavlink-key is not this "
                       "vehicle's key (or the frames are forged)")
            self.problem = (f"vehicle {self.target_system}: {self._rejected} frames in a row "
                            f"rejected, none verified; {why}")
        else:
            self.problem = (f"vehicle {self.target_system} signs its MAVLink frames but this "
                            "agent has no --mavlink-key: the vehicle will refuse its commands "
                            "and setpoints")
        self._problem_logged_s = now
        log.error("%s", self.problem)

    def _on_other(self, data: bytes, addr: tuple[str, int]) -> None:
        """Anything else on an unsigned link (v1, garbage): pymavlink's parser."""
        self._decode_other(data, addr, admitted=False)

    def _decode_other(self, data: bytes, addr: tuple[str, int], admitted: bool) -> None:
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
            kind = m.get_type()
            if not admitted:
                msgid = m.get_msgId()
                if not self._admit(None, msgid, addr):
                    continue
                st.rx_frames += 1
            if kind == "LOCAL_POSITION_NED":
                self._position(m.x, m.y, m.z, m.vx, m.vy, m.vz)
            elif kind == "HEARTBEAT":
                self._heartbeat(m.base_mode, m.custom_mode)
            elif kind == "COMMAND_ACK":
                st.acks.append((m.command, m.result))
                del st.acks[:-16]

    def _position(self, x: float, y: float, z: float, vx: float, vy: float,
                  vz: float) -> None:
        st = self.state
        if not math.isfinite(x + y + z + vx + vy + vz):
            st.bad_frames += 1
            return
        st.pos_ned, st.vel_ned, st.pos_rx_s = (x, y, z), (vx, vy, vz), self._clock()
        st._world = None

    def _heartbeat(self, base_mode: int, custom_mode: int) -> None:
        st = self.state
        st.status = VehicleStatus.from_custom_mode(base_mode, custom_mode)
        st.hb_rx_s = self._clock()
        st.new_heartbeat = True

    @property
    def connected(self) -> bool:
        return self._peer is not None

    @property
    def vehicle_address(self) -> tuple[str, int] | None:
        """The address the link is locked to (None before the vehicle's first heartbeat)."""
        return self._locked

    @property
    def signing(self) -> bool:
        return self._signer is not None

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
        signer = self._signer
        if signer is not None:  # pymavlink signs with the next timestamp of our sequence
            self._mav.signing.timestamp = signer.next_timestamp(
                signing_timestamp(self._wall_ns()))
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
        signer = self._signer
        buf = mavcodec.encode_set_position_target_local_ned(
            mav.seq, mav.srcSystem, mav.srcComponent, time_boot_ms & 0xFFFFFFFF,
            self.target_system, AUTOPILOT_COMPONENT, mavlink.MAV_FRAME_LOCAL_NED,
            ACCEL_ONLY_MASK, afx=a[0], afy=a[1], afz=a[2],
            incompat_flags=IFLAG_SIGNED if signer is not None else 0)
        if signer is not None:
            buf = signer.sign(buf, signing_timestamp(self._wall_ns()))
        self._count_sent(len(buf))
        self._sendto(buf)
        now = time.monotonic()
        if self.last_setpoint_s is None or now - self.last_setpoint_s > SETPOINT_GAP_S:
            self._stream_since_s = now
        self.last_setpoint_s = now

    def setpoint_stream_s(self, t: float) -> float:
        """How long (up to ``t``, time.monotonic()) our setpoints have gone out without a gap
        of ``SETPOINT_GAP_S``; 0 when the newest is older than that. The supervisor tells a
        ground station's takeover from an offboard-loss failsafe by it."""
        last = self.last_setpoint_s
        if last is None or t - last > SETPOINT_GAP_S:
            return 0.0
        return t - self._stream_since_s

    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(self._mav.command_long_encode(self.target_system, AUTOPILOT_COMPONENT,
                                                 command, 0, *p))

    def send_command(self, name: str) -> None:
        """``arm``, ``offboard``, ``hold``, ``land``, ``rtl``, ``disarm``."""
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
        elif name == "rtl":
            self._command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_AUTO, PX4_SUB_RTL)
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
