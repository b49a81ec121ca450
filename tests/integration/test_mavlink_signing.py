"""MAVLink 2 signing and the source lock with real components on loopback: a zenoh router
process, two `goalswap agent` processes and a plant (PlantServer thread, real UDP sockets).

Agent 1 holds its vehicle's key and flies it (armed, OFFBOARD); forged input is then sent
from other sockets: unsigned AUTO.LAND and forced-disarm commands to the vehicle's offboard
and GCS ports (rejected, counted, the vehicle stays in OFFBOARD armed) and spoofed
LOCAL_POSITION_NED to the agent's port (dropped, counted). Agent 2 holds the wrong key: it
says so (an error in its log and a FAULT event), it does not hang silently."""

from __future__ import annotations

import os
import re
import socket
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ground.launch.processes import Procs, free_tcp_port, free_udp_offset, wait_for  # noqa: E402
from gscommon.scenario import load_scenario  # noqa: E402
from sim_plant.px4 import Mode  # noqa: E402
from sim_plant.server import PlantOptions, PlantServer, PortConfig  # noqa: E402
from tests.conftest import SCENARIOS  # noqa: E402

pytestmark = pytest.mark.integration

KEY1 = bytes(range(32))
KEY2 = bytes(range(100, 132))
WRONG = bytes(range(1, 33))


def _key_file(tmp: Path, name: str, key: bytes) -> str:
    p = tmp / name
    p.write_text(key.hex() + "\n")
    p.chmod(0o600)
    return str(p)


def _counter(log: str, name: str) -> int:
    """A counter from the agent's agent_stop event line (its counters dict)."""
    m = re.search(rf"event agent_stop .*'{name}': (\d+)", log)
    return int(m.group(1)) if m else 0


def test_signed_agent_flies_and_forged_mavlink_is_rejected(tmp_path: Path) -> None:
    sc_path = str(SCENARIOS / "pentagon.toml")
    sc = load_scenario(sc_path)
    offset = free_udp_offset(sc.n_agents, gcs=True)
    ports = PortConfig().shifted(offset)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    swarm = f"sig{offset}"
    procs = Procs(tmp_path)
    srv = PlantServer(sc, PlantOptions(ports=ports, vehicle_ids=(1, 2), hover_altitude_m=10.0,
                                       signing_keys={1: KEY1, 2: KEY2}))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        srv.start()
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 15, "the router")
        for i, key in ((1, KEY1), (2, WRONG)):
            procs.start(f"agent{i}", "agent", sc_path, "--id", str(i), "--swarm", swarm,
                        "--zenoh", ep,
                        "--mavlink", f"udpin:127.0.0.1:{ports.offboard_remote + i - 1}",
                        "--mavlink-key", _key_file(tmp_path, f"vehicle-{i}.key", key))
        cmdr1 = srv.endpoint(1).commander
        wait_for(lambda: cmdr1.armed and cmdr1.mode is Mode.OFFBOARD, 40,
                 "vehicle 1 armed in OFFBOARD by its signing agent")
        c1 = srv.counters[1]
        assert c1["setpoints"] > 0 and c1["rx_bad_signature"] == c1["rx_unsigned"] == 0
        # the mismatched agent: a clear error and a FAULT event, its vehicle untouched
        wait_for(lambda: "is not this vehicle's key" in procs.log("agent2"), 15,
                 "agent 2 reporting the key mismatch")
        log2 = procs.log("agent2")
        assert "ERROR" in log2 and "event fault" in log2 and WRONG.hex() not in log2
        assert not srv.endpoint(2).commander.armed
        assert "agent2" not in procs.dead()

        # forged commands, unsigned, from another socket, to the offboard and GCS ports
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)  # posing as agent 1
        land = forger.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                          4, 6, 0, 0, 0, 0)  # AUTO.LAND
        disarm = forger.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            0, 21196, 0, 0, 0, 0, 0)  # forced disarm
        n_before, commands_before = c1["rx_unsigned"], c1["commands"]
        for port in (ports.offboard_local, ports.gcs_local):
            for msg in (land, disarm):
                attacker.sendto(msg.pack(forger), ("127.0.0.1", port))
        wait_for(lambda: c1["rx_unsigned"] >= n_before + 4, 5, "the forged commands counted",
                 poll_s=0.02)
        assert cmdr1.armed and cmdr1.mode is Mode.OFFBOARD
        assert c1["commands"] == commands_before  # none of them reached the commander

        # spoofed positions to the agent's port from another local socket
        spoof = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for k in range(20):
            frame = spoof.local_position_ned_encode(k, 50.0, 50.0, -10.0, 0, 0, 0).pack(spoof)
            attacker.sendto(frame, ("127.0.0.1", ports.offboard_remote))
        # (the agent reads its socket every tick and on the way out: the stop counts them all)
        procs.stop(order=["agent1", "agent2"], only=["agent1", "agent2"])
        log1 = procs.log("agent1")
        assert _counter(log1, "mav_wrong_source") >= 20, log1[-2000:]
        assert _counter(log1, "mav_bad_signature") == _counter(log1, "mav_unsigned") == 0
        assert _counter(log1, "mav_replay") == 0
    finally:
        attacker.close()
        procs.stop()
        srv.stop()
