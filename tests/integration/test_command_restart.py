"""``goalswap command`` after the plant restarted (issue 10): real router, plant (vehicles 1
and 2 only) and two agents on loopback. The plant is killed and started again: its vehicles
come back disarmed, the agents report lost_offboard and never re-arm them on their own. A
plain ``resume`` answers ``failed: disarmed`` per agent (not "2/2 accepted"); ``resume
--arm`` arms each vehicle and re-enters OFFBOARD, and says so once the heartbeat shows it."""

from __future__ import annotations

import signal
import time

import pytest

from agent.runtime.zsession import open_session
from ground.command import send_command
from ground.launch.processes import Procs, SwarmPorts, free_tcp_port, free_udp_offset, wait_for
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.kinds import parse_vehicle
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration

AGENTS = (1, 2)


def test_resume_after_a_plant_restart_needs_arm_and_says_what_the_vehicles_did(tmp_path):
    sc = str(SCENARIOS / "pentagon.toml")
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(5), f"cr{port}")
    ep = ports.endpoint
    procs = Procs(tmp_path)
    plant = ("plant", sc, "--vehicles", "1,2", "--port-offset", str(ports.udp_offset),
             "--no-gcs", "--truth", ports.swarm, "--zenoh-connect", ep)
    session = watch = None
    try:
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        procs.start("plant", *plant)
        for i in AGENTS:
            procs.start(f"agent{i}", "agent", sc, "--id", str(i), "--swarm", ports.swarm,
                        "--zenoh", ep, "--mavlink",
                        f"udpin:127.0.0.1:{14540 + ports.udp_offset + i - 1}")
        session = open_session("client", [ep])
        watch = SwarmWatch(session, Keys(ports.swarm))

        def states() -> dict[int, str]:
            watch.drain()
            return {i: str(parse_vehicle(t.vehicle).state) for i, t in watch.telemetry.items()}

        wait_for(lambda: states() == {1: "offboard", 2: "offboard"}, 40, "both in OFFBOARD")
        procs.procs["plant"].send_signal(signal.SIGKILL)
        procs.procs["plant"].wait(5)
        time.sleep(0.5)
        procs.start("plant2", *plant)
        wait_for(lambda: states() == {1: "lost_offboard", 2: "lost_offboard"}, 20,
                 "both agents to see their vehicle back, disarmed")
        time.sleep(2.0)
        assert states() == {1: "lost_offboard", 2: "lost_offboard"}  # not re-armed by itself
        keys = Keys(ports.swarm)
        plain = send_command(session, keys, "resume", timeout_s=6.0)
        assert not plain.ok() and not plain.accepted, plain.report()
        assert all(d.startswith("failed: disarmed") for d in plain.refused.values()), \
            plain.report()
        assert set(plain.refused) == set(AGENTS)
        assert states() == {1: "lost_offboard", 2: "lost_offboard"}
        armed = send_command(session, keys, "resume", timeout_s=8.0, arm=True)
        assert armed.ok(), armed.report()
        assert armed.accepted == {1: "offboard (re-armed)", 2: "offboard (re-armed)"}
        wait_for(lambda: states() == {1: "offboard", 2: "offboard"}, 5, "both in OFFBOARD")
        assert {i: parse_vehicle(t.vehicle).armed for i, t in watch.telemetry.items()} == \
            {1: True, 2: True}
    finally:
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        procs.stop(timeout_s=8.0, order=("agent1", "agent2", "plant2", "plant", "router"))
