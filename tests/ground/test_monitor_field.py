"""The ground station against a real five-agent pentagon swarm on loopback: ``goalswap
monitor --once --json`` as a child process, then ``goalswap command pause|resume|hold``
with every agent's ack and the effect in telemetry and in the monitor's event log."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agent.runtime.zsession import open_session
from ground.launch.processes import (
    Procs,
    SwarmPorts,
    free_tcp_port,
    free_udp_offset,
    start_swarm,
    wait_for,
)
from ground.monitor.state import SCHEMA, MonitorState
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def goalswap(*args: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ground.cli", *args], capture_output=True,
                          text=True, timeout=timeout_s, cwd=ROOT)


def test_monitor_and_commands_on_a_real_swarm(tmp_path):  # noqa: PLR0915 - one swarm, many checks
    sc_path = str(SCENARIOS / "pentagon.toml")
    sc = load_scenario(sc_path)
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(sc.n_agents), f"gm{port}")
    keys = Keys(ports.swarm)
    net = ["--swarm", ports.swarm, "--zenoh", ports.endpoint]
    procs = Procs(tmp_path)
    session = watch = None
    try:
        start_swarm(procs, sc_path, sc.n_agents, ports, plant_args=["--hover-altitude-m", "10"])
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        session = open_session("client", [ports.endpoint])
        state = MonitorState(ports.swarm, sc)
        watch = SwarmWatch(session, keys, state=state, history=False)
        wait_for(lambda: watch.mission_time_s() > 4.0, 40,
                 "4 s of mission time (all vehicles OFFBOARD)")

        r = goalswap("monitor", "--once", "--json", "--scenario", sc_path, *net)
        assert r.returncode == 0, r.stderr
        snap = json.loads(r.stdout)
        assert snap["schema"] == SCHEMA and snap["scenario"] == "pentagon"
        assert snap["alive"] == 5 and snap["expected"] == 5
        assert snap["mission"]["leader"] == "running" and snap["mission"]["t_s"] > 4.0
        agents = snap["agents"]
        assert [a["id"] for a in agents] == [1, 2, 3, 4, 5]
        assert all(a["alive"] and a["status"] == "ok" for a in agents), agents
        assert sorted(a["slot"] for a in agents) == [1, 2, 3, 4, 5]  # a permutation
        # flying: |delta| is known for everyone. 4 s in, the lockstep sim has max |delta|
        # 0.057 m (`goalswap sim --duration 4`); 0.15 m allows for the field's start at rest,
        # a loaded machine and up to 50 ms of leader motion between truth and leader sample
        deltas = [a["delta_m"] for a in agents]
        assert all(isinstance(d, float) and d < 0.15 for d in deltas), deltas
        assert isinstance(snap["sum_delta_sq"], float) and isinstance(snap["V"], float)
        assert all(a["assignment"] is True for a in agents)

        def assignment(on: bool) -> bool:
            watch.drain()
            tels = watch.telemetry
            return len(tels) == 5 and all(t.assignment is on for t in tels.values())

        r = goalswap("command", "pause", *net)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "pause" in r.stdout and "5/5 accepted" in r.stdout
        wait_for(lambda: assignment(False), 3, "telemetry with assignment off")
        r = goalswap("command", "resume", *net)
        assert r.returncode == 0 and "5/5 accepted" in r.stdout, r.stdout + r.stderr
        wait_for(lambda: assignment(True), 3, "telemetry with assignment on")
        r = goalswap("command", "hold", *net)
        assert r.returncode == 0 and "5/5 accepted" in r.stdout, r.stdout + r.stderr

        # the monitor's event log shows each command and every agent's ack
        watch.drain()
        log = state.snapshot(events=200)["events"]
        for cmd in ("pause", "resume", "hold"):
            sent = [e for e in log if e["kind"] == "cmd" and e["data"]["cmd"] == cmd]
            assert sent, (cmd, log)
            seq = sent[0]["data"]["seq"]
            acked = {e["agent"] for e in log
                     if e["kind"] == "ack" and e["data"]["seq"] == seq}
            assert acked == {1, 2, 3, 4, 5}, (cmd, log)
        assert not procs.dead(), procs.dead()
    finally:
        codes = procs.stop(order=[f"agent{i}" for i in range(1, 6)])
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
    assert all(c == 0 for c in codes.values()), (codes, {n: procs.log(n)[-800:] for n in codes})
