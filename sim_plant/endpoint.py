"""One vehicle's MAVLink endpoint: decoded messages -> commander events; telemetry encoding.

Adapter layer: it translates between pymavlink message objects and the pure
:class:`~sim_plant.commander.Commander` / :class:`~sim_plant.telemetry.StreamScheduler`,
converts frames only through :mod:`gscommon.frames`, and counts everything it drops. The
decisions (accept, reject, which mode) are the commander's.

Target ids: a message addressed to another system (target_system not 0 and not our system
id) or another component (not 0 and not 1) is dropped and counted, never ACKed - as PX4
does. Sources are *not* filtered by system id: a companion often uses the vehicle's own.

Parameters (:mod:`sim_plant.params`, PX4's ``mavlink_parameters.cpp`` behaviour):
PARAM_REQUEST_LIST answers every parameter as PARAM_VALUE (param_count, param_index) on the
asking link; PARAM_REQUEST_READ by index when param_index >= 0, else by id; PARAM_SET
applies the value to this vehicle's commander config and answers PARAM_VALUE on every link
of the vehicle (the protocol's broadcast, so a GCS sees a companion's change), with the
current value when the set is refused. An unknown name gets PX4's STATUSTEXT
``[pm] unknown param: NAME`` and no PARAM_VALUE.

Missions (the plant stores none; what PX4's ``mavlink_mission.cpp`` answers for an empty
mission, so a ground station's connect-time download ends at once instead of timing out):
MISSION_REQUEST_LIST gets MISSION_COUNT 0 of the asked mission type; MISSION_REQUEST_INT /
MISSION_REQUEST (there is no item) MISSION_ACK MAV_MISSION_ERROR; MISSION_CLEAR_ALL
MISSION_ACK ACCEPTED; an upload (MISSION_COUNT) of 0 items ACCEPTED, of more
MAV_MISSION_NO_SPACE (the plant flies no missions).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Any

import numpy as np

from gscommon.frames import attitude_world_to_frd, world_to_ned
from sim_plant.commander import COMMANDER_COMMANDS, Command, Commander, Observation
from sim_plant.errors import ParamRejected, SetpointRejected
from sim_plant.link import Link, mavlink
from sim_plant.params import PARAMS, ParamSpec, encode_value, find, get_value, set_value
from sim_plant.px4 import (
    BASE_MODE_ARMED,
    BASE_MODE_AUTO,
    BASE_MODE_CUSTOM,
    BASE_MODE_GUIDED,
    BASE_MODE_STABILIZE,
    Mode,
    Result,
)
from sim_plant.setpoints import Limits, setpoint_from_local_ned
from sim_plant.telemetry import MSG, STREAMABLE, StreamScheduler
from sim_plant.world import World

__all__ = ["HOME_LAT_DEG", "HOME_LON_DEG", "VehicleEndpoint"]

log = logging.getLogger(__name__)

# PX4 SITL's default home; local positions are mapped to lat/lon with a flat-earth model.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
_EARTH_R_M = 6378137.0

MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_GET_MESSAGE_INTERVAL = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
INT32_MAX = 2**31 - 1
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
_PARAM_TYPES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
_MISSION_TYPES = frozenset({"MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                            "MISSION_CLEAR_ALL", "MISSION_COUNT"})
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1  # ours (sim_plant/link.py sends as it)

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
            mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
            mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 |
                 mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
                 mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
_FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 0  # behaves like PX4 v1.14 (dev)


class VehicleEndpoint:
    """The vehicle in row ``index`` of ``world`` (system id ``sysid`` = instance + 1)."""

    def __init__(self, index: int, sysid: int, world: World, commander: Commander,
                 scheduler: StreamScheduler, limits: Limits, links: dict[str, Link],
                 counters: Counter[str], boot_s: float) -> None:
        self.index = index
        self.sysid = sysid
        self.world = world
        self.commander = commander
        self.scheduler = scheduler
        self.limits = limits
        self.links = links
        self.counters = counters
        self.boot_s = boot_s
        self.now_s = boot_s  # plant clock, set by the server before every call

    # ------------------------------------------------------------------ state

    def observation(self, on_ground: np.ndarray | None = None) -> Observation:
        """The commander's view of this vehicle; ``on_ground`` (n,) if already computed."""
        st, i = self.world.state, self.index
        p, v = st.pos[i], st.vel[i]
        if self.world.planar:
            landed = False  # the commander decides for planar vehicles
        else:
            landed = bool((self.world.on_ground() if on_ground is None else on_ground)[i])
        return Observation((float(p[0]), float(p[1]), float(p[2])),
                           (float(v[0]), float(v[1]), float(v[2])), landed)

    def time_boot_ms(self) -> int:
        return int((self.now_s - self.boot_s) * 1000.0) & 0xFFFFFFFF

    def time_usec(self) -> int:
        return int((self.now_s - self.boot_s) * 1e6)

    # ------------------------------------------------------------------ inbound

    def handle(self, msg: Any, link: Link) -> None:
        """Dispatch one decoded message that arrived on ``link``."""
        typ = msg.get_type()
        c = self.counters
        if typ == "HEARTBEAT":
            c["rx_heartbeats"] += 1
        elif typ in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(msg.target_system, msg.target_component):
                return
            if typ == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                          msg.param6, msg.param7)
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                          float(msg.y), msg.z)
            cmd = Command(int(msg.command), tuple(float(x) for x in params))  # type: ignore[arg-type]
            result = self._command(cmd, link)
            c[f"ack_{result.name.lower()}"] += 1
            link.mav.command_ack_send(cmd.command, int(result), 0, 0, msg.get_srcSystem(),
                                      msg.get_srcComponent())
        elif typ == "SET_MODE":
            if not self._for_us(msg.target_system, 0):
                return
            result = self.commander.set_mode(int(msg.base_mode), int(msg.custom_mode),
                                             self.now_s, self.observation())
            c[f"ack_{result.name.lower()}"] += 1
            link.mav.command_ack_send(mavlink.MAV_CMD_DO_SET_MODE, int(result), 0, 0,
                                      msg.get_srcSystem(), msg.get_srcComponent())
        elif typ == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._for_us(msg.target_system, msg.target_component):
                return
            self._setpoint(msg)
        elif typ in _PARAM_TYPES or typ in _MISSION_TYPES:
            (self._param if typ in _PARAM_TYPES else self._mission)(typ, msg, link)
        elif typ == "TIMESYNC":
            if msg.tc1 == 0:
                # pymavlink's TIMESYNC has (tc1, ts1) only: no target fields to fill
                link.mav.timesync_send(int((self.now_s - self.boot_s) * 1e9), msg.ts1)
        else:
            c["rx_unsupported"] += 1
        self._log_events()

    def _for_us(self, target_system: int, target_component: int) -> bool:
        if target_system in (0, self.sysid) and target_component in (0, AUTOPILOT_COMPONENT):
            return True
        self.counters["rx_wrong_target"] += 1
        return False

    def _setpoint(self, msg: Any) -> None:
        c = self.counters
        try:
            sp, clamped = setpoint_from_local_ned(
                int(msg.type_mask), int(msg.coordinate_frame), (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), self.limits,
                planar=self.world.planar)
        except SetpointRejected as exc:
            c["setpoint_nonfinite" if "non-finite" in exc.reason else "setpoint_rejected"] += 1
            return
        c["setpoints"] += 1
        if clamped:
            c["setpoint_clamped"] += 1
        self.commander.setpoint(sp, self.now_s)

    def _param(self, typ: str, msg: Any, link: Link) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        c = self.counters
        c[f"rx_{typ.lower()}"] += 1
        if typ == "PARAM_REQUEST_LIST":
            for spec in PARAMS:
                self._param_value(link, spec)
            return
        if typ == "PARAM_REQUEST_READ" and msg.param_index >= 0:
            if msg.param_index < len(PARAMS):
                self._param_value(link, PARAMS[msg.param_index])
            else:
                self._statustext(link, f"[pm] unknown param index: {msg.param_index}")
            return
        name = str(msg.param_id)
        found = find(name)
        if found is None:
            c["param_unknown"] += 1
            self._statustext(link, f"[pm] unknown param: {name}"[:50])
            return
        spec = found[1]
        if typ == "PARAM_SET":
            try:
                self.commander.config = set_value(self.commander.config, spec,
                                                  float(msg.param_value), int(msg.param_type))
                c["param_set"] += 1
                log.info("vehicle %d: parameter %s = %s", self.sysid, spec.name,
                         get_value(self.commander.config, spec))
            except ParamRejected as exc:
                c["param_rejected"] += 1
                log.warning("vehicle %d: PARAM_SET refused: %s", self.sysid, exc)
                self._statustext(link, f"[pm] {exc}"[:50])
            for other in self.links.values():
                self._param_value(other, spec)
            return
        self._param_value(link, spec)

    def _mission(self, typ: str, msg: Any, link: Link) -> None:
        """The mission protocol's answers for an empty mission (module doc)."""
        if not self._for_us(msg.target_system, msg.target_component):
            return
        self.counters[f"rx_{typ.lower()}"] += 1
        kind = int(getattr(msg, "mission_type", 0) or 0)
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        if typ == "MISSION_REQUEST_LIST":
            link.mav.mission_count_send(*to, 0, kind)
            return
        if typ == "MISSION_CLEAR_ALL" or (typ == "MISSION_COUNT" and int(msg.count) == 0):
            result = mavlink.MAV_MISSION_ACCEPTED
        elif typ == "MISSION_COUNT":
            result = mavlink.MAV_MISSION_NO_SPACE
        else:  # MISSION_REQUEST_INT / MISSION_REQUEST: the mission has no item
            result = mavlink.MAV_MISSION_ERROR
        link.mav.mission_ack_send(*to, result, kind)

    def _param_value(self, link: Link, spec: ParamSpec) -> None:
        value = get_value(self.commander.config, spec)
        link.mav.param_value_send(spec.name.encode(), encode_value(spec, value),
                                  spec.param_type, len(PARAMS), PARAMS.index(spec))

    def _statustext(self, link: Link, text: str) -> None:
        link.mav.statustext_send(mavlink.MAV_SEVERITY_INFO,
                                 text.encode("ascii", errors="replace"))

    def _command(self, cmd: Command, link: Link) -> Result:
        self.counters["commands"] += 1
        p = cmd.params
        if cmd.command in COMMANDER_COMMANDS:
            return self.commander.command(cmd, self.now_s, self.observation())
        if cmd.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.scheduler.set_interval(self.index, link.kind, p[0], p[1], self.now_s)
        if cmd.command == MAV_CMD_GET_MESSAGE_INTERVAL:
            if not math.isfinite(p[0]) or int(p[0]) not in STREAMABLE:
                return Result.DENIED
            period = self.scheduler.interval_s(self.index, link.kind, int(p[0]))
            # MESSAGE_INTERVAL.interval_us is an int32: a period set from a huge float
            # (SET_MESSAGE_INTERVAL takes a float32, up to 3.4e38 us) reads back clamped
            # instead of raising in the packer (found by the fuzzer, docs/fuzzing.md)
            link.mav.message_interval_send(int(p[0]),
                                           -1 if math.isinf(period)
                                           else min(round(period * 1e6), INT32_MAX))
            return Result.ACCEPTED
        if cmd.command == MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]) or p[0] != int(p[0]) or int(p[0]) not in STREAMABLE:
                return Result.DENIED
            self.send(link, int(p[0]))
            return Result.ACCEPTED
        if cmd.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send(link, MSG.AUTOPILOT_VERSION)
            return Result.ACCEPTED
        return Result.UNSUPPORTED

    def _log_events(self) -> None:
        for ev in self.commander.drain_events():
            log.info("vehicle %d: %s %s", self.sysid, ev.kind, ev.detail)

    def tick(self, on_ground: np.ndarray | None = None) -> None:
        self.commander.tick(self.now_s, self.observation(on_ground))
        self._log_events()

    # ------------------------------------------------------------------ outbound

    def send(self, link: Link, msg_id: int) -> None:
        """Encode and send message ``msg_id`` with the current state on ``link``."""
        mav = link.mav
        i = self.index
        cmdr = self.commander
        if msg_id == MSG.HEARTBEAT:
            base = BASE_MODE_CUSTOM | (BASE_MODE_ARMED if cmdr.armed else 0)
            base |= BASE_MODE_STABILIZE | BASE_MODE_GUIDED
            if cmdr.mode is not Mode.POSCTL:
                base |= BASE_MODE_AUTO
            mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                               cmdr.mode.custom_mode,
                               mavlink.MAV_STATE_ACTIVE if cmdr.armed else
                               mavlink.MAV_STATE_STANDBY)
        elif msg_id == MSG.LOCAL_POSITION_NED:
            p = world_to_ned(self.world.state.pos[i])
            v = world_to_ned(self.world.state.vel[i])
            mav.local_position_ned_send(self.time_boot_ms(), p[0], p[1], p[2], v[0], v[1], v[2])
        elif msg_id == MSG.ATTITUDE:
            att, rates = self.world.attitude()
            a = attitude_world_to_frd(att[i])
            r = attitude_world_to_frd(rates[i])
            mav.attitude_send(self.time_boot_ms(), a[0], a[1], a[2], r[0], r[1], r[2])
        elif msg_id == MSG.SYS_STATUS:
            mav.sys_status_send(_SENSORS, _SENSORS, _SENSORS, 100, 16200, -1, 100, 0, 0, 0, 0,
                                0, 0)
        elif msg_id == MSG.EXTENDED_SYS_STATE:
            mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                        int(cmdr.landed_state))
        elif msg_id == MSG.GLOBAL_POSITION_INT:
            p_ned = world_to_ned(self.world.state.pos[i])
            v_ned = world_to_ned(self.world.state.vel[i])
            lat, lon = _latlon(p_ned)
            home_ned = world_to_ned(np.array(cmdr.home))
            alt_m = cmdr.config.home_alt_amsl_m - p_ned[2]
            rel_m = home_ned[2] - p_ned[2]
            yaw_ned = attitude_world_to_frd(self.world.attitude()[0][i])[2]
            hdg = int(round(math.degrees(yaw_ned) * 100)) % 36000
            mav.global_position_int_send(self.time_boot_ms(), lat, lon, int(alt_m * 1000),
                                         int(rel_m * 1000), _cm(v_ned[0]), _cm(v_ned[1]),
                                         _cm(v_ned[2]), hdg)
        elif msg_id == MSG.HOME_POSITION:
            h = world_to_ned(np.array(cmdr.home))
            lat, lon = _latlon(h)
            alt_mm = int((cmdr.config.home_alt_amsl_m - h[2]) * 1000)
            mav.home_position_send(lat, lon, alt_mm, h[0], h[1], h[2], [1.0, 0.0, 0.0, 0.0],
                                   0.0, 0.0, 0.0, self.time_usec())
        elif msg_id == MSG.AUTOPILOT_VERSION:
            mav.autopilot_version_send(_CAPABILITIES, _FLIGHT_SW_VERSION, 0, 0, 0,
                                       b"simplant", b"\0" * 8, b"\0" * 8, 0, 0,
                                       0x53494D0000 + self.sysid)


def _cm(v_m_s: float) -> int:
    return int(max(-32768, min(32767, round(v_m_s * 100.0))))


def _latlon(p_ned: np.ndarray) -> tuple[int, int]:
    lat = HOME_LAT_DEG + math.degrees(p_ned[0] / _EARTH_R_M)
    lon = HOME_LON_DEG + math.degrees(p_ned[1] / (_EARTH_R_M * math.cos(math.radians(
        HOME_LAT_DEG))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))
