"""Ground commands before take-off (newuser pass 2, section 3): real router, plant (vehicles 1
and 2) and two agents on loopback. A ``hold`` (agent 1) and a ``land`` (agent 2) given before
the vehicles ever flew were answered "holding (AUTO.LOITER)" from the boot heartbeat, and
the agents then armed and entered OFFBOARD anyway. Now each answers that its vehicle is held
on the ground, neither vehicle arms while held, and ``resume`` lets the start-up go on."""

from __future__ import annotations

import time

import pytest

from agent.runtime.zsession import open_session
from ground.command import send_command
from ground.launch.processes import Procs, SwarmPorts, free_tcp_port, free_udp_offset, wait_for
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.kinds import VehicleReport, parse_vehicle
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration

AGENTS = (1, 2)


def test_hold_and_land_before_take_off_keep_the_vehicles_on_the_ground_until_resume(tmp_path):
    sc = str(SCENARIOS / "pentagon.toml")
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(5), f"cb{port}")
    ep = ports.endpoint
    procs = Procs(tmp_path)
    session = watch = None
    try:
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        for i in AGENTS:
            procs.start(f"agent{i}", "agent", sc, "--id", str(i), "--swarm", ports.swarm,
                        "--zenoh", ep, "--mavlink",
                        f"udpin:127.0.0.1:{14540 + ports.udp_offset + i - 1}")
        session = open_session("client", [ep])
        watch = SwarmWatch(session, Keys(ports.swarm))
        keys = Keys(ports.swarm)

        def reports() -> dict[int, VehicleReport]:
            watch.drain()
            return {i: parse_vehicle(t.vehicle) for i, t in watch.telemetry.items()}

        wait_for(lambda: set(reports()) == set(AGENTS), 20, "both agents' telemetry")
        hold = send_command(session, keys, "hold", target=1, timeout_s=6.0)
        land = send_command(session, keys, "land", target=2, timeout_s=6.0)
        for tally, agent in ((hold, 1), (land, 2)):  # no vehicle yet: nothing has flown
            assert tally.ok(), tally.report()
            assert tally.accepted[agent].startswith("held on the ground: not taken off "
                                                    "(wait_heartbeat, no heartbeat yet)")
        procs.start("plant", "plant", sc, "--vehicles", "1,2", "--port-offset",
                    str(ports.udp_offset), "--no-gcs", "--truth", ports.swarm,
                    "--zenoh-connect", ep)
        wait_for(lambda: all(r.armed is False for r in reports().values()), 20,
                 "both agents to hear their vehicle")
        # the start-up would arm 1.2 s after the first heartbeat and be in OFFBOARD ~1 s
        # later (test_command_restart); held, neither arms in 4 s
        until = time.monotonic() + 4.0
        while time.monotonic() < until:
            rep = reports()
            assert all(str(r.state) == "ground_hold" and r.armed is False
                       for r in rep.values()), rep
            time.sleep(0.2)
        again = send_command(session, keys, "land", target=1, timeout_s=6.0)
        assert again.accepted[1].startswith("held on the ground: not taken off (streaming, "
                                            "disarmed)"), again.report()
        resume = send_command(session, keys, "resume", timeout_s=6.0)
        assert resume.ok(), resume.report()
        assert all(d.startswith("ground hold released") for d in resume.accepted.values())
        wait_for(lambda: all(str(r.state) == "offboard" and r.armed
                             for r in reports().values()) and len(reports()) == 2,
                 20, "both in OFFBOARD after resume")
        assert "mode AUTO.LOITER -> AUTO.LAND" not in procs.log("plant")  # nothing was sent
    finally:
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        procs.stop(timeout_s=8.0, order=("agent1", "agent2", "plant", "router"))
