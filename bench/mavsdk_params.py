"""MAVSDK's param and action plugins against the plant's parameter microservice (a check
that prints what a MAVSDK user sees; mavsdk is in the ``test`` extra, not a runtime need).

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/mavsdk_params.py

One PlantServer thread hosts vehicle 1 of ``scenarios/sphere14.toml`` (a quadrotor) on
PX4 SITL's ports shifted to a free range; MAVSDK connects as a companion (``udpin`` on the
offboard remote port) and runs what the report that led here failed with:
``param.get_param_float("COM_OF_LOSS_T")`` (TIMEOUT after 3 s before),
``get_param_int("COM_OBL_RC_ACT")``, ``get_all_params``, sets and read-backs, and
``action.get/set_takeoff_altitude`` (PARAMETER_ERROR before), then a take-off to the
altitude set. Prints each answer and how long it took; exits 1 if any check fails.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from collections.abc import Awaitable
from pathlib import Path
from typing import Any, TypeVar

os.environ.setdefault("MAVLINK20", "1")

from mavsdk import ComponentType  # noqa: E402
from mavsdk.asyncio import Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402

from ground.launch.processes import free_udp_offset  # noqa: E402
from gscommon.scenario import load_scenario  # noqa: E402
from sim_plant.px4 import Mode  # noqa: E402
from sim_plant.server import PlantOptions, PlantServer, PortConfig  # noqa: E402

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "sphere14.toml"

T = TypeVar("T")
FAILED: list[str] = []


async def timed(what: str, aw: Awaitable[T], timeout_s: float = 5.0) -> T:
    t0 = time.monotonic()
    out = await asyncio.wait_for(aw, timeout_s)
    print(f"{what:<45} -> {out!r:<28} {1000 * (time.monotonic() - t0):7.1f} ms")
    return out


def check(ok: bool, what: str) -> None:
    if not ok:
        FAILED.append(what)
        print(f"FAILED: {what}")


async def main_async(srv: PlantServer, url: str) -> None:
    inst = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    await inst.add_any_connection(url)
    system: Any = None
    while system is None:
        await asyncio.sleep(0.05)
        for s in await inst.get_systems():
            if await s.is_connected() and await s.has_autopilot():
                system = s
    param, action = ParamAsync(system), ActionAsync(system)
    cfg = lambda: srv.endpoint(1).commander.config  # noqa: E731
    v = await timed('param.get_param_float("COM_OF_LOSS_T")',
                    param.get_param_float("COM_OF_LOSS_T"))
    check(v == 1.0, "COM_OF_LOSS_T reads 1.0")
    v = await timed('param.get_param_int("COM_OBL_RC_ACT")',
                    param.get_param_int("COM_OBL_RC_ACT"))
    check(v == 5, "COM_OBL_RC_ACT reads 5")
    allp = await timed("param.get_all_params() (count)",
                       _count(param.get_all_params()))
    check(allp == 7, "7 parameters listed")
    await timed('param.set_param_float("COM_OF_LOSS_T", 0.5)',
                param.set_param_float("COM_OF_LOSS_T", 0.5))
    check(cfg().offboard_loss_timeout_s == 0.5, "COM_OF_LOSS_T 0.5 applied")
    await timed('param.set_param_int("NAV_RCL_ACT", 3)', param.set_param_int("NAV_RCL_ACT", 3))
    check(cfg().nav_rcl_act == 3, "NAV_RCL_ACT 3 applied")
    try:
        await timed('param.set_param_int("COM_OBL_RC_ACT", 6) (refused)',
                    param.set_param_int("COM_OBL_RC_ACT", 6))
    except Exception as exc:  # noqa: BLE001 - printing what MAVSDK reports
        print(f"{'  refused as':<45} -> {exc}")
    check(cfg().com_obl_rc_act == 5, "COM_OBL_RC_ACT 6 refused, still 5")
    v = await timed("action.get_takeoff_altitude()", action.get_takeoff_altitude())
    check(v == 2.5, "takeoff altitude reads 2.5")
    await timed("action.set_takeoff_altitude(4.0)", action.set_takeoff_altitude(4.0))
    check(cfg().takeoff_alt_default_m == 4.0, "MIS_TAKEOFF_ALT 4.0 applied")
    await timed("action.arm()", action.arm())
    await timed("action.takeoff()", action.takeoff())
    cmdr = srv.endpoint(1).commander
    t0 = time.monotonic()
    while cmdr.mode is not Mode.AUTO_LOITER and time.monotonic() - t0 < 10.0:
        await asyncio.sleep(0.05)
    alt = float(srv.world.state.pos[0][2])
    print(f"{'take-off done, altitude [m]':<45} -> {alt:.2f}")
    check(abs(alt - 4.0) < 0.2, "took off to 4 m")
    inst.destroy()


async def _count(aw: Awaitable[Any]) -> int:
    allp = await aw
    return len(allp.int_params) + len(allp.float_params)


def main() -> int:
    offset = free_udp_offset(1, gcs=True)
    ports = PortConfig().shifted(offset)
    srv = PlantServer(load_scenario(SCENARIO),
                      PlantOptions(ports=ports, vehicle_ids=(1,))).start()
    try:
        asyncio.run(main_async(srv, f"udpin://127.0.0.1:{ports.offboard_remote}"))
    finally:
        srv.stop()
    print("all checks passed" if not FAILED else f"{len(FAILED)} check(s) failed")
    return 1 if FAILED else 0


if __name__ == "__main__":
    sys.exit(main())
