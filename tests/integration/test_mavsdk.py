"""The plant as MAVSDK (PX4's own client library, ``pip install mavsdk``) sees it.

One plant (a PlantServer thread: real UDP sockets on PX4 SITL's port scheme, shifted to a
free range) hosts three quadrotors for the whole module. MAVSDK connects the way users do:
as a companion computer on vehicle 1's and vehicle 2's offboard/API ports (``udpin`` on
14540+o+i, one MAVSDK instance each: discovery of one vehicle) and as a ground station on
the shared GCS port 14550+o (one instance: discovery of several). mavsdk >= 4 is the native
binding (libmavsdk in-process; there is no mavsdk_server to start). Every await is bounded.

Vehicle 1: ``action`` arm / takeoff / hold / land / disarm and PX4's refusals, then the
offboard-loss failsafe (its companion dies). Vehicle 2: ``offboard`` (one setpoint, then
``start()``; acceleration, velocity, position; stop), ``return_to_launch``. Vehicle 3: the
agent's own MAVLink code path (agent/runtime/supervised.py) flies it while MAVSDK watches
on the GCS link. The tests run in file order and share the vehicles' state. docs/plant.md
has the matrix these tests check.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import time
from collections import Counter
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine, Iterator
from typing import Any, TypeVar

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

mavsdk = pytest.importorskip("mavsdk", minversion="4.1")

from mavsdk import ComponentType  # noqa: E402
from mavsdk.asyncio import Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.action import ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.offboard import (  # noqa: E402
    AccelerationNed,
    OffboardError,
    OffboardResult,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

from agent.offboard import OffboardState, OffboardSupervisor  # noqa: E402
from agent.runtime.supervised import SupervisedVehicle  # noqa: E402
from agent.runtime.vehicle import VehicleLink  # noqa: E402
from ground.launch.processes import free_udp_offset, port_bound  # noqa: E402
from sim_plant.px4 import Mode  # noqa: E402
from sim_plant.server import PlantOptions, PlantServer, PortConfig  # noqa: E402
from tests.plant.plant_client import Client  # noqa: E402
from tests.plant.plant_scenarios import quad_scenario  # noqa: E402

pytestmark = pytest.mark.integration

N_VEHICLES = 3
T = TypeVar("T")


class Vehicle:
    """One MAVSDK system with the plugins the tests use."""

    def __init__(self, system: Any) -> None:
        self.system = system
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.telemetry = TelemetryAsync(system)


class Harness:
    """The module's event loop, plant and MAVSDK instances; ``run`` bounds every await."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        offset = free_udp_offset(N_VEHICLES, gcs=True)
        while port_bound(14550 + offset, udp=True):
            offset += 1  # pragma: no cover - the shared GCS port is taken
        self.ports = PortConfig().shifted(offset)
        self.srv = PlantServer(quad_scenario(N_VEHICLES), PlantOptions(ports=self.ports))
        self.instances: dict[str, Any] = {}  # "companion1", "companion2", "gcs"
        self.vehicles: dict[int, Vehicle] = {}  # companion link, by vehicle id
        self.watch: dict[int, Vehicle] = {}  # GCS link, by vehicle id
        self.discovery_s: dict[str, float] = {}

    def run(self, coro: Coroutine[Any, Any, T], timeout_s: float = 10.0) -> T:
        return self.loop.run_until_complete(asyncio.wait_for(coro, timeout_s))

    async def _discover(self, name: str, kind: Any, url: str, n: int) -> dict[int, Vehicle]:
        t0 = time.monotonic()
        inst = Mavsdk(Configuration.create_with_component_type(kind))
        self.instances[name] = inst
        await inst.add_any_connection(url)
        systems: dict[int, Any] = {}
        while len(systems) < n:
            await asyncio.sleep(0.05)
            for s in await inst.get_systems():
                if await s.is_connected() and await s.has_autopilot():  # after a HEARTBEAT
                    systems[await s.get_system_id()] = s
        self.discovery_s[name] = time.monotonic() - t0
        return {vid: Vehicle(s) for vid, s in systems.items()}

    def open(self) -> None:
        self.srv.start()
        p = self.ports
        for vid in (1, 2):
            found = self.run(self._discover(f"companion{vid}", ComponentType.COMPANION_COMPUTER,
                                            f"udpin://127.0.0.1:{p.offboard_remote + vid - 1}",
                                            1), 15.0)
            assert list(found) == [vid], found
            self.vehicles.update(found)
        self.watch = self.run(self._discover("gcs", ComponentType.GROUND_STATION,
                                             f"udpin://127.0.0.1:{p.gcs_remote}", N_VEHICLES),
                              15.0)

    def destroy(self, name: str) -> None:
        inst = self.instances.pop(name, None)
        if inst is not None:
            inst.destroy()  # synchronous: stops libmavsdk's threads, closes its sockets

    def close(self) -> None:
        for name in list(self.instances):
            with contextlib.suppress(Exception):
                self.destroy(name)
        self.srv.stop()
        self.loop.close()

    def truth(self, vid: int) -> np.ndarray:
        """Plant ground truth, paper frame (x north, y west, z up) [m]."""
        return np.array(self.srv.world.state.pos[vid - 1], dtype=float)

    async def truth_until(self, vid: int, cond: Callable[[np.ndarray], bool]) -> np.ndarray:
        """Poll the truth every 20 ms until ``cond`` (bounded by :meth:`run`)."""
        while not cond(p := self.truth(vid)):
            await asyncio.sleep(0.02)
        return p

    def mode(self, vid: int) -> Mode:
        return self.srv.endpoint(vid).commander.mode


@pytest.fixture(scope="module")
def h() -> Iterator[Harness]:
    harness = Harness()
    try:
        harness.open()
        yield harness
    finally:
        harness.close()


async def until(poll: Callable[[], Awaitable[T]], cond: Callable[[T], bool],
                period_s: float = 0.05) -> T:
    """Poll ``poll()`` until ``cond`` holds (bounded by the caller's ``Harness.run``)."""
    while True:
        value = await poll()
        if cond(value):
            return value
        await asyncio.sleep(period_s)


async def count_updates(gen: AsyncIterator[Any], window_s: float) -> int:
    """Updates a MAVSDK subscription yields in ``window_s`` (after its first one)."""
    async with contextlib.aclosing(gen) as it:  # type: ignore[type-var]
        await anext(it)
        n, end = 0, time.monotonic() + window_s
        while (left := end - time.monotonic()) > 0:
            try:
                await asyncio.wait_for(anext(it), left)
            except TimeoutError:
                break
            n += 1
        return n


def ned(p_world: np.ndarray) -> tuple[float, float, float]:
    return float(p_world[0]), float(-p_world[1]), float(-p_world[2])


# ---------------------------------------------------------------------- discovery, telemetry


def test_discovery_of_one_and_of_several_vehicles_on_px4_ports(h: Harness) -> None:
    # one vehicle per offboard port 14540+o+i (checked in Harness.open), all three on the
    # one GCS port 14550+o
    assert sorted(h.vehicles) == [1, 2] and sorted(h.watch) == [1, 2, 3]
    for v in [*h.vehicles.values(), *h.watch.values()]:
        assert h.run(v.system.is_connected())
        assert h.run(v.system.component_ids()) == [1]  # the autopilot is component 1
    # MAVSDK finds a vehicle from its 1 Hz heartbeat: within a few seconds
    assert max(h.discovery_s.values()) < 8.0, h.discovery_s


def test_identity_health_and_mode_at_boot(h: Harness) -> None:
    v = h.vehicles[1]
    health = h.run(until(v.telemetry.health, lambda x: x.is_armable), 5.0)
    assert health.is_local_position_ok and health.is_global_position_ok
    assert health.is_home_position_ok
    assert h.run(v.telemetry.flight_mode()) is FlightMode.HOLD  # boots in AUTO.LOITER
    assert h.run(v.telemetry.armed()) is False
    pv = h.run(until(v.telemetry.position_velocity_ned, lambda x: math.isfinite(
        x.position.north_m)), 5.0)
    # quad_scenario: vehicle 1 at (0, 1, 0) paper frame -> NED (0, -1, 0)
    assert (pv.position.north_m, pv.position.east_m) == pytest.approx((0.0, -1.0), abs=0.01)
    home = h.run(until(v.telemetry.home, lambda x: math.isfinite(x.latitude_deg)), 5.0)
    assert home.latitude_deg == pytest.approx(47.397742, abs=1e-4)


def test_telemetry_rates_and_set_rate(h: Harness) -> None:
    v, w = h.vehicles[2], h.watch[2]
    # defaults: LOCAL_POSITION_NED 100 Hz on the offboard link, 10 Hz on the GCS link
    n_off = h.run(count_updates(v.telemetry.subscribe_position_velocity_ned(), 1.0))
    n_gcs = h.run(count_updates(w.telemetry.subscribe_position_velocity_ned(), 1.0))
    n_att = h.run(count_updates(v.telemetry.subscribe_attitude_euler(), 1.0))
    assert 50 <= n_off <= 130, n_off
    assert 5 <= n_gcs <= 15, n_gcs
    assert 25 <= n_att <= 70, n_att  # ATTITUDE 50 Hz
    # MAVSDK's set_rate_* is SET_MESSAGE_INTERVAL: the plant applies it
    h.run(w.telemetry.set_rate_position_velocity_ned(25.0))
    n_set = h.run(count_updates(w.telemetry.subscribe_position_velocity_ned(), 1.0))
    assert 15 <= n_set <= 35, n_set
    h.run(w.telemetry.set_rate_position_velocity_ned(10.0))


# ---------------------------------------------------------------------- action


def test_action_arm_takeoff_hold_land_disarm(h: Harness) -> None:
    v, tel = h.vehicles[1], h.vehicles[1].telemetry
    h.run(v.action.arm())
    assert h.run(until(tel.armed, bool), 3.0)
    h.run(v.action.takeoff())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.TAKEOFF), 3.0)
    assert h.run(until(tel.in_air, bool), 5.0)
    # AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT (2.5 m), then holds (Hold = AUTO.LOITER)
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.HOLD), 10.0)
    assert h.truth(1)[2] == pytest.approx(2.5, abs=0.2)
    with pytest.raises(ActionError) as err:  # PX4 refuses a disarm in the air
        h.run(v.action.disarm())
    assert err.value.result is ActionResult.COMMAND_DENIED
    h.run(v.action.hold())
    assert h.run(tel.flight_mode()) is FlightMode.HOLD
    h.run(v.action.land())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.LAND), 3.0)
    # lands, then COM_DISARM_LAND (2 s) disarms it and the mode returns to Hold
    h.run(until(tel.armed, lambda a: not a), 15.0)
    assert h.truth(1)[2] == pytest.approx(0.0, abs=0.05)
    assert h.run(until(tel.flight_mode, lambda m: m is FlightMode.HOLD), 3.0)
    # arm and disarm on the ground
    h.run(v.action.arm())
    h.run(until(tel.armed, bool), 3.0)
    h.run(v.action.disarm())
    assert h.run(until(tel.armed, lambda a: not a), 3.0) is False


# ---------------------------------------------------------------------- offboard


def test_offboard_start_without_setpoint_is_no_setpoint_set(h: Harness) -> None:
    v = h.vehicles[2]
    with pytest.raises(OffboardError) as err:  # MAVSDK refuses before sending anything
        h.run(v.offboard.start())
    assert err.value.result is OffboardResult.NO_SETPOINT_SET
    assert h.mode(2) is Mode.AUTO_LOITER


def test_offboard_acceleration_velocity_position_then_return(h: Harness) -> None:
    v, tel, vid = h.vehicles[2], h.vehicles[2].telemetry, 2
    home = h.truth(vid)
    h.run(v.action.arm())
    h.run(until(tel.armed, bool), 3.0)
    # MAVSDK's documented pattern: one setpoint, then start (PX4's offboardCheck.cpp)
    h.run(v.offboard.set_acceleration_ned(AccelerationNed(1.0, 0.0, -2.0)))
    h.run(v.offboard.start())
    assert h.run(v.offboard.is_active())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.OFFBOARD), 3.0)
    # acceleration: 1 m/s^2 north, 2 m/s^2 up (NED down = -2) -> climbs, drifts north
    p = h.run(h.truth_until(vid, lambda p: p[2] > 1.0), 5.0)
    assert 0.2 < p[0] - home[0] < 0.5 * p[2] + 0.2 and abs(p[1] - home[1]) < 0.05
    # velocity: 1 m/s east -> moves east (paper frame y is west: y decreases)
    y0 = h.truth(vid)[1]
    h.run(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0)))
    h.run(until(tel.position_velocity_ned, lambda x: math.dist(
        (x.velocity.north_m_s, x.velocity.east_m_s, x.velocity.down_m_s), (0, 1, 0)) < 0.1),
        5.0)
    h.run(h.truth_until(vid, lambda p: p[1] < y0 - 0.5), 3.0)
    # position: 3 m north of home, 3 m up
    target = home + np.array([3.0, 0.0, 3.0])
    h.run(v.offboard.set_position_ned(PositionNedYaw(*ned(target), 0.0)))
    h.run(h.truth_until(vid, lambda p: bool(np.linalg.norm(p - target) < 0.15)), 15.0)
    pv = h.run(tel.position_velocity_ned())
    assert (pv.position.north_m, pv.position.east_m, pv.position.down_m) == pytest.approx(
        ned(target), abs=0.2)
    # stop: MAVSDK switches to Hold, the vehicle holds where it is
    h.run(v.offboard.stop())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.HOLD), 3.0)
    assert not h.run(v.offboard.is_active())
    # return: RTL flies home, lands (AUTO.LAND), disarms
    h.run(v.action.return_to_launch())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.RETURN_TO_LAUNCH), 3.0)
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.LAND), 15.0)
    h.run(until(tel.armed, lambda a: not a), 15.0)
    p = h.truth(vid)
    assert math.hypot(*(p - home)[:2]) < 1.0 and p[2] == pytest.approx(0.0, abs=0.05)


def test_arming_refused_in_offboard_without_recent_setpoints(h: Harness) -> None:
    """A companion sends one setpoint and switches the disarmed vehicle 3 to OFFBOARD, then
    goes quiet. PX4 takes no failsafe action while disarmed (it stays in OFFBOARD) and
    refuses to arm it (the mode's requirement, a recent setpoint, is not met): MAVSDK on the
    GCS link gets COMMAND_DENIED. A Hold request then takes it out of OFFBOARD."""
    vid, w = 3, h.watch[3]
    c = Client(h.ports.offboard_remote + vid - 1)
    try:
        c.wait("HEARTBEAT", timeout_s=3.0, sysid=vid)
        c.accel(0.0, 0.0, 0.0, target=vid)
        assert c.command(176, 1, 6, 0, target=vid) == 0  # one setpoint, then OFFBOARD
    finally:
        c.close()
    h.run(until(w.telemetry.flight_mode, lambda m: m is FlightMode.OFFBOARD), 3.0)
    h.run(asyncio.sleep(1.2))  # the setpoint is older than COM_OF_LOSS_T now
    assert h.mode(vid) is Mode.OFFBOARD
    with pytest.raises(ActionError) as err:
        h.run(w.action.arm())
    assert err.value.result is ActionResult.COMMAND_DENIED
    assert h.run(w.telemetry.armed()) is False
    h.run(w.action.hold())
    h.run(until(w.telemetry.flight_mode, lambda m: m is FlightMode.HOLD), 3.0)


Seen = list[tuple[bool, FlightMode, float, float, float]]


async def _watch(tel: Any, seen: Seen, done: asyncio.Event) -> None:
    """What a ground station shows, every 0.1 s: armed, mode, NED position."""
    while not done.is_set():
        p = (await tel.position_velocity_ned()).position
        seen.append((await tel.armed(), await tel.flight_mode(), p.north_m, p.east_m,
                     p.down_m))
        await asyncio.sleep(0.1)


async def _fly_agent(url: str, vid: int, offset_m: np.ndarray) -> np.ndarray:
    """The follower's path: arm, OFFBOARD, acceleration setpoints (a PD law towards
    ``offset_m`` from where it started), then the agent's exit (hold). The agent's own
    last position estimate (paper frame)."""
    changes: list[str] = []
    async with VehicleLink(url, vid) as link:
        sv = SupervisedVehicle(link, OffboardSupervisor(), lambda *a, **k: None, Counter(),
                               lambda a, b: changes.append(b.value))
        goal = None
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            t = time.monotonic()
            ws = sv.poll(t)
            if ws is not None and sv.sup.streams_setpoints:
                p, v = np.array(ws[0]), np.array(ws[1])
                goal = p + offset_m if goal is None else goal
                u = np.clip(1.2 * (goal - p) - 2.0 * v, -3.0, 3.0) if sv.sup.flying else 0 * p
                link.send_accel(u, int(t * 1000))
                if sv.sup.flying and max(np.linalg.norm(goal - p), np.linalg.norm(v)) < 0.1:
                    break
            await asyncio.sleep(0.02)
        assert sv.sup.flying, (sv.sup.state, changes)
        final = link.world_state()
        await sv.shutdown(sv.poll)  # the agent's exit: AUTO.LOITER, confirmed
        assert sv.sup.state is OffboardState.STOPPED, changes
        assert final is not None
        return np.array(final[0])


def test_agent_flies_while_mavsdk_watches_on_the_gcs_link(h: Harness) -> None:
    """The follower's MAVLink path (VehicleLink + OffboardSupervisor, as `goalswap agent`
    runs them) flies vehicle 3 on its offboard port; MAVSDK on the GCS port sees it arm,
    enter OFFBOARD, move where the agent steers it, and hold when the agent stops."""
    vid, seen, done = 3, [], asyncio.Event()

    async def both() -> np.ndarray:
        watcher = asyncio.create_task(_watch(h.watch[vid].telemetry, seen, done))
        try:
            return await _fly_agent(f"udpin:127.0.0.1:{h.ports.offboard_remote + vid - 1}",
                                    vid, np.array([2.0, 0.0, 2.0]))  # 2 m north, 2 m up
        finally:
            await asyncio.sleep(1.5)  # one more GCS heartbeat after the hold
            done.set()
            await watcher

    p_agent = h.run(both(), 40.0)
    modes = [m for _, m, *_ in seen]
    assert seen[0][0] is False and modes[0] is FlightMode.HOLD  # disarmed, holding
    first_off = modes.index(FlightMode.OFFBOARD)
    assert all(a for a, *_ in seen[first_off:])  # armed from OFFBOARD on
    assert modes[-1] is FlightMode.HOLD and seen[-1][0] is True  # the agent's exit: hold
    # what MAVSDK saw last, what the agent saw, and the truth agree (NED vs paper frame)
    last = np.array(seen[-1][2:])
    assert last == pytest.approx(ned(p_agent), abs=0.15)
    assert last == pytest.approx(ned(h.truth(vid)), abs=0.15)
    assert last - np.array(seen[0][2:]) == pytest.approx((2.0, 0.0, -2.0), abs=0.2)


def test_offboard_loss_failsafe_after_com_of_loss_t(h: Harness) -> None:
    """Vehicle 1's companion (a MAVSDK instance streaming setpoints at 20 Hz) dies in
    OFFBOARD: after COM_OF_LOSS_T (1 s) the plant holds (AUTO.LOITER), as MAVSDK on the GCS
    link reports (FlightMode.HOLD), still armed, where the loss was detected."""
    v, vid, tel = h.vehicles[1], 1, h.watch[1].telemetry
    h.run(v.action.arm())
    h.run(until(tel.armed, bool), 3.0)
    h.run(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.0, 0.0)))
    h.run(v.offboard.start())
    h.run(h.truth_until(vid, lambda p: p[2] > 1.5), 8.0)
    h.run(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.OFFBOARD), 3.0)
    cmdr = h.srv.endpoint(vid).commander
    h.destroy("companion1")  # the setpoints stop
    last = cmdr.last_setpoint_s
    deadline = time.monotonic() + 3.0
    while cmdr.mode is Mode.OFFBOARD and time.monotonic() < deadline:
        time.sleep(0.002)
    lost_after_s = h.srv.now_s() - (last if last is not None else math.inf)
    assert cmdr.mode is Mode.AUTO_LOITER
    assert cmdr.last_setpoint_s == last  # nothing arrived after the companion died
    assert 1.0 <= lost_after_s <= 1.15, lost_after_s  # COM_OF_LOSS_T, commander at 50 Hz
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.HOLD), 2.5)
    assert h.run(tel.armed())
    z0 = h.truth(vid)[2]
    h.run(asyncio.sleep(1.0))
    assert h.truth(vid)[2] == pytest.approx(z0, abs=0.2)  # holds


def test_setpoints_back_take_the_vehicle_back_to_offboard(h: Harness) -> None:
    """After the failsafe, a new companion on vehicle 1's port sets one setpoint and never
    calls ``offboard.start()``: the plant goes back to OFFBOARD by itself (PX4's mode
    fallback clears with its condition, failsafe/framework.cpp), MAVSDK's GCS link reports
    OFFBOARD and the vehicle flies the new setpoint. ``offboard.stop()`` then holds."""
    vid, tel = 1, h.watch[1].telemetry
    assert h.mode(vid) is Mode.AUTO_LOITER and h.run(tel.armed())  # the previous test's hold
    found = h.run(h._discover("companion1b", ComponentType.COMPANION_COMPUTER,
                              f"udpin://127.0.0.1:{h.ports.offboard_remote}", 1), 15.0)
    v = found[vid]
    z0 = h.truth(vid)[2]
    h.run(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.0, 0.0)))  # streams at 20 Hz
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.OFFBOARD), 3.0)
    assert h.mode(vid) is Mode.OFFBOARD
    h.run(h.truth_until(vid, lambda p: p[2] > z0 + 0.5), 5.0)  # climbs at the new setpoint
    h.run(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
    h.run(v.offboard.stop())
    h.run(until(tel.flight_mode, lambda m: m is FlightMode.HOLD), 3.0)
    h.destroy("companion1b")
