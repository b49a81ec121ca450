"""MAVLink behaviour through pymavlink on loopback against a real PlantServer thread."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pytest
from conftest import PORTS, PlantFactory
from plant_client import NAN, Client, poll
from plant_scenarios import di2_scenario, di3_scenario, quad_scenario

from sim_plant.errors import PortInUseError
from sim_plant.px4 import Mode
from sim_plant.server import PlantOptions, PlantServer

ClientFactory = Callable[..., Client]

ARM, TAKEOFF, LAND, SET_MODE = 400, 22, 21, 176
LOITER, OFFBOARD, POSCTL = 50593792, 393216, 196608


def enter_offboard(c: Client, srv: PlantServer, vid: int = 1, arm: bool = True,
                   accel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    """One acceleration setpoint, then switch to OFFBOARD (and arm): PX4's code accepts the
    switch while the latest setpoint is younger than COM_OF_LOSS_T (MAVSDK's pattern)."""
    c.drain()  # the telemetry that queued while the test was not reading
    c.accel(*accel, target=vid)
    assert c.command(SET_MODE, 1, 6, 0, target=vid) == 0
    if arm:
        assert c.command(ARM, 1, target=vid) == 0
    assert srv.endpoint(vid).commander.mode is Mode.OFFBOARD


def test_discovery_and_heartbeat_content(make_plant: PlantFactory,
                                         make_client: ClientFactory) -> None:
    make_plant(quad_scenario(2))
    c1 = make_client(PORTS.offboard_remote)
    c2 = make_client(PORTS.offboard_remote + 1)
    hb = c1.wait("HEARTBEAT", timeout_s=2.5)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot) == (2, 12)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    assert hb.custom_mode == LOITER and hb.system_status == 3
    assert c2.wait("HEARTBEAT", timeout_s=2.5).get_srcSystem() == 2
    t0 = time.monotonic()
    c1.wait("HEARTBEAT", timeout_s=2.0)
    assert 0.85 < time.monotonic() - t0 < 1.15  # 1 Hz


def test_telemetry_content_and_rates(make_plant: PlantFactory,
                                     make_client: ClientFactory) -> None:
    make_plant(quad_scenario(2))
    c = make_client()
    lpn = c.wait("LOCAL_POSITION_NED")
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((0.0, -1.0, 0.0))  # paper y = +1 (west)
    ss = c.wait("SYS_STATUS", timeout_s=2.5)
    assert ss.onboard_control_sensors_health & 0x10000023 == 0x10000023
    assert c.wait("EXTENDED_SYS_STATE", timeout_s=2.5).landed_state == 1
    c.wait("ATTITUDE")
    t0, n, last_ms = time.monotonic(), 0, None
    monotone = True
    while time.monotonic() - t0 < 0.5:
        m = c.recv(0.05)
        if m is not None and m.get_type() == "LOCAL_POSITION_NED":
            n += 1
            monotone &= last_ms is None or m.time_boot_ms >= last_ms
            last_ms = m.time_boot_ms
    assert 40 <= n <= 60 and monotone  # 100 Hz default on the offboard link
    # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED at 20 Hz
    assert c.command(511, 32, 50_000) == 0
    c.drain()
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 1.0:
        m = c.recv(0.05)
        n += m is not None and m.get_type() == "LOCAL_POSITION_NED"
    assert 15 <= n <= 25
    c.mav.command_long_send(1, 1, 510, 0, 32, 0, 0, 0, 0, 0, 0)
    assert c.wait("MESSAGE_INTERVAL").interval_us == 50_000
    assert c.command(511, 32, -1) == 0
    assert c.command(511, 9999, 1000) == 4  # FAILED: no such stream


def test_request_message_home_and_autopilot_version(make_plant: PlantFactory,
                                                    make_client: ClientFactory) -> None:
    make_plant(quad_scenario(1))
    c = make_client()
    c.wait("HEARTBEAT", timeout_s=2.5)
    c.mav.command_long_send(1, 1, 512, 0, 242, NAN, NAN, NAN, NAN, NAN, NAN)
    home = c.wait("HOME_POSITION")
    assert (home.x, home.y, home.z) == pytest.approx((0.0, -1.0, 0.0))
    assert home.latitude == pytest.approx(473977420, abs=1000)
    assert c.wait("COMMAND_ACK", lambda m: m.command == 512).result == 0
    c.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    av = c.wait("AUTOPILOT_VERSION")
    assert av.capabilities & 8192  # MAVLink 2
    assert c.command(520, 1) == 0
    assert c.command(512, 4242) == 2  # DENIED: not a message we produce
    assert c.command(512, NAN) == 2


def test_an_empty_mission_is_answered_as_px4_does(make_plant: PlantFactory,
                                                  make_client: ClientFactory) -> None:
    """newuser pass 2, section 9: QGroundControl asks for the mission on connect and got no
    answer (it retries, then reports a timeout). PX4 answers MISSION_COUNT 0."""
    srv = make_plant(quad_scenario(1))
    c = make_client()
    c.wait("HEARTBEAT", timeout_s=2.5)
    c.mav.mission_request_list_send(1, 1, 0)
    cnt = c.wait("MISSION_COUNT")
    assert (cnt.count, cnt.mission_type, cnt.get_srcComponent()) == (0, 0, 1)
    assert cnt.target_system == 255  # to the asker (the client's system id)
    c.mav.mission_request_list_send(1, 1, 1)  # the geofence
    assert c.wait("MISSION_COUNT").mission_type == 1
    c.mav.mission_request_int_send(1, 1, 0, 0)
    assert c.wait("MISSION_ACK").type == 1  # MAV_MISSION_ERROR: there is no item 0
    c.mav.mission_clear_all_send(1, 1, 0)
    assert c.wait("MISSION_ACK").type == 0
    c.mav.mission_count_send(1, 1, 3, 0)
    assert c.wait("MISSION_ACK").type == 4  # MAV_MISSION_NO_SPACE: the plant flies none
    c.mav.mission_request_list_send(7, 1, 0)  # another system's: dropped, as PX4 does
    with pytest.raises(AssertionError):
        c.wait("MISSION_COUNT", timeout_s=0.3)
    assert srv.endpoint(1).counters["rx_mission_request_list"] == 2


def test_command_acks_and_mode_changes(make_plant: PlantFactory,
                                       make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1))
    c = make_client()
    assert c.command(ARM, NAN, NAN, NAN, NAN, NAN, NAN, NAN) == 2  # DENIED
    assert c.command(SET_MODE, 1, 6, 0) == 1  # OFFBOARD without setpoints: TEMP. REJECTED
    assert c.command(SET_MODE, 1, 1, 0) == 1  # MANUAL needs RC
    assert c.command(SET_MODE, 1, 99, 0) == 3  # UNSUPPORTED
    assert c.command(12345) == 3  # unknown command: UNSUPPORTED
    assert c.command(SET_MODE, 1, 3, NAN) == 0
    c.wait("HEARTBEAT", lambda m: m.custom_mode == POSCTL, timeout_s=2.5)
    # COMMAND_INT and SET_MODE work too
    c.mav.command_int_send(1, 1, 0, SET_MODE, 0, 0, 1, 4, 3, 0, 0, 0, 0)
    assert c.wait("COMMAND_ACK", lambda m: m.command == SET_MODE).result == 0
    assert srv.endpoint(1).commander.mode is Mode.AUTO_LOITER
    c.mav.set_mode_send(1, 1, POSCTL)
    poll(lambda: srv.endpoint(1).commander.mode is Mode.POSCTL, 2.0, "SET_MODE to POSCTL")
    assert c.command(ARM, 1) == 0
    c.wait("HEARTBEAT", lambda m: m.base_mode & 128 and m.system_status == 4, timeout_s=2.5)
    assert c.command(TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 488.0 + 1.2) == 0  # param7 is AMSL
    lpn = c.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.0, timeout_s=6.0)
    assert lpn.z > -1.5  # climb reads negative z
    c.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER, timeout_s=3.0)
    assert c.wait("EXTENDED_SYS_STATE", timeout_s=2.5).landed_state == 2  # IN_AIR
    assert c.command(ARM, 0) == 1  # disarm in the air: TEMPORARILY_REJECTED
    assert c.command(LAND) == 0
    assert c.wait("EXTENDED_SYS_STATE", timeout_s=2.5).landed_state == 4  # LANDING
    c.wait("LOCAL_POSITION_NED", lambda m: m.z > -0.02, timeout_s=6.0)
    c.wait("HEARTBEAT", lambda m: not m.base_mode & 128, timeout_s=5.0)  # auto-disarm


def test_forced_disarm_in_air_kills(make_plant: PlantFactory,
                                    make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(1))
    c = make_client()
    assert c.command(ARM, 1) == 0
    assert c.command(TAKEOFF) == 0
    c.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.5, timeout_s=5.0)
    assert c.command(20) == 0  # NAV_RTL: already above home, so it goes straight to land
    poll(lambda: srv.endpoint(1).commander.mode is Mode.AUTO_LAND, 2.0, "RTL -> AUTO.LAND")
    assert c.command(ARM, 0, 21196) == 0
    assert not srv.endpoint(1).commander.armed
    c.wait("LOCAL_POSITION_NED", lambda m: m.z > -0.01, timeout_s=3.0)  # fell


def test_wrong_target_is_dropped_and_counted(make_plant: PlantFactory,
                                             make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1))
    # a companion computer using the vehicle's own system id (1/195): must not be filtered
    c = make_client(sysid=1, compid=195)
    c.mav.command_long_send(7, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 99, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    c.mav.set_position_target_local_ned_send(0, 3, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 1, 0, 0,
                                             0, 0)
    poll(lambda: srv.counters[1]["rx_wrong_target"] == 3, 2.0, "three wrong-target drops")
    assert not srv.endpoint(1).commander.armed
    assert srv.counters[1]["commands"] == 0
    assert c.command(ARM, 1) == 0


def test_acceleration_setpoints_move_the_vehicle_the_right_way(
        make_plant: PlantFactory, make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1))
    c = make_client()
    c.command(511, 30, 10_000)  # ATTITUDE at 100 Hz
    enter_offboard(c, srv, accel=(0.0, 0.0, -2.0))  # 2 m/s^2 up (NED down = -2)
    start = c.wait("LOCAL_POSITION_NED")
    c.stream_until(lambda: c.accel(0.0, 0.0, -2.0), lambda: False
                   if (m := c.conn.messages.get("LOCAL_POSITION_NED")) is None
                   else m.z < start.z - 0.5, timeout_s=3.0, period_s=0.02)
    lpn = c.conn.messages["LOCAL_POSITION_NED"]
    assert lpn.vz < -0.5  # climbing: z and vz negative in NED
    # north acceleration: nose down (negative pitch), x grows
    x0 = lpn.x
    want = -math.atan(2.0 / 9.81)
    c.stream_until(lambda: c.accel(2.0, 0.0, 0.0),
                   lambda: abs(c.conn.messages["ATTITUDE"].pitch - want) < 0.01, timeout_s=2.0,
                   period_s=0.02)
    assert abs(c.conn.messages["ATTITUDE"].roll) < 0.01
    c.stream_until(lambda: c.accel(2.0, 0.0, 0.0),
                   lambda: c.conn.messages["LOCAL_POSITION_NED"].x > x0 + 0.3, timeout_s=2.0,
                   period_s=0.02)
    # east acceleration: right wing down = positive roll
    c.stream_until(lambda: c.accel(0.0, 2.0, 0.0),
                   lambda: c.conn.messages["ATTITUDE"].roll > 0.15, timeout_s=2.0,
                   period_s=0.02)
    assert srv.counters[1]["setpoints"] > 50


def test_offboard_loss_failsafe_timing_and_hold(make_plant: PlantFactory,
                                                make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(1))
    c = make_client()
    assert c.command(ARM, 1) == 0
    assert c.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 1.0) == 0
    poll(lambda: srv.endpoint(1).commander.mode is Mode.AUTO_LOITER, 5.0, "take-off done")
    enter_offboard(c, srv, arm=False)
    cmdr = srv.endpoint(1).commander
    c.accel(0.0, 0.0, 0.0)
    t_last = time.monotonic()
    poll(lambda: cmdr.mode is not Mode.OFFBOARD, 2.0, "offboard-loss failsafe", step_s=0.002)
    dt = time.monotonic() - t_last
    assert 0.98 <= dt <= 1.15, dt  # COM_OF_LOSS_T = 1.0 s, commander at 50 Hz
    assert cmdr.mode is Mode.AUTO_LOITER
    hb = c.wait("HEARTBEAT", lambda m: m.custom_mode == LOITER, timeout_s=2.5)
    assert hb.base_mode & 128  # still armed, holding
    p0 = c.wait("LOCAL_POSITION_NED")
    poll(lambda: time.monotonic() - t_last > 1.8, 3.0, "hold period")
    c.drain()
    p1 = c.wait("LOCAL_POSITION_NED")
    assert math.dist((p0.x, p0.y, p0.z), (p1.x, p1.y, p1.z)) < 0.2


def test_setpoints_clamped_and_bad_ones_counted(make_plant: PlantFactory,
                                                make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(1))  # max_accel_m_s2 = 8
    c = make_client()
    c.accel(100.0, 0.0, 0.0)
    c.accel(NAN, 0.0, 0.0)
    c.accel(1.0, 0.0, 0.0, type_mask=0x0C3F | 0x200)
    c.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x0DF8, NAN, 0, 0, NAN, NAN, NAN,
                                             NAN, NAN, NAN, NAN, NAN)
    cnt = srv.counters[1]
    poll(lambda: cnt["setpoints"] == 1 and cnt["setpoint_nonfinite"] == 2
         and cnt["setpoint_rejected"] == 1, 2.0, "setpoint counters")
    assert cnt["setpoint_clamped"] == 1
    assert srv.endpoint(1).commander.last_setpoint.acc == pytest.approx((8.0, 0.0, 0.0))


def test_position_and_velocity_setpoints_in_offboard(make_plant: PlantFactory,
                                                     make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(1))
    c = make_client()
    start = time.monotonic()
    c.stream_until(lambda: c.position(2.0, 1.0, -3.0), lambda: time.monotonic() - start > 1.2,
                   timeout_s=3.0)
    assert c.command(SET_MODE, 1, 6, 0) == 0 and c.command(ARM, 1) == 0
    c.stream_until(lambda: c.position(2.0, 1.0, -3.0),
                   lambda: math.dist(_xyz(c), (2.0, 1.0, -3.0)) < 0.1, timeout_s=8.0)
    c.stream_until(lambda: c.velocity(0.0, 1.0, 0.0),
                   lambda: abs(c.conn.messages["LOCAL_POSITION_NED"].vy - 1.0) < 0.05,
                   timeout_s=4.0)
    assert srv.endpoint(1).commander.mode is Mode.OFFBOARD


def _xyz(c: Client) -> tuple[float, float, float]:
    # pymavlink keeps messages per source system and switches to the vehicle's on its first
    # HEARTBEAT: just after that, the newest LOCAL_POSITION_NED may not be there yet
    m = c.conn.messages.get("LOCAL_POSITION_NED")
    return (math.inf, math.inf, math.inf) if m is None else (m.x, m.y, m.z)


def test_planar_vehicle_reports_fixed_altitude(make_plant: PlantFactory,
                                               make_client: ClientFactory) -> None:
    srv = make_plant(di2_scenario(3), hover_altitude_m=4.0, vehicle_ids=(2,))
    c = make_client(PORTS.offboard_remote + 1)  # instance 1 = vehicle 2
    lpn = c.wait("LOCAL_POSITION_NED", sysid=2)
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((2.0, -0.5, -4.0))
    enter_offboard(c, srv, vid=2, accel=(1.0, 0.0, -5.0))
    c.stream_until(lambda: c.accel(1.0, 0.0, -5.0, target=2),
                   lambda: 2.2 < _xyz(c)[0] < math.inf, timeout_s=3.0)
    assert _xyz(c)[2] == pytest.approx(-4.0)


def test_peer_learned_from_first_packet(make_plant: PlantFactory) -> None:
    from pymavlink import mavutil
    make_plant(quad_scenario(1))
    # connect *out* to the plant's local port from an ephemeral port, as a companion may
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{PORTS.offboard_local}",
                                      source_system=255, source_component=190)
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        deadline = time.monotonic() + 3.0
        got = None
        while time.monotonic() < deadline and got is None:
            got = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if got is None:
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert got is not None and got.get_srcSystem() == 1
    finally:
        conn.close()


def test_port_in_use_is_a_clear_error(make_plant: PlantFactory) -> None:
    make_plant(quad_scenario(1))
    with pytest.raises(PortInUseError, match=f"{PORTS.offboard_local}.*already in use"):
        PlantServer(quad_scenario(1), PlantOptions(ports=PORTS))
