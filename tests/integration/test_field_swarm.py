"""Example 1 as real processes on loopback: zenoh router, plant, leader, five agents, and
``goalswap record`` beside them (its file read back and turned into figures by ``goalswap
plot``: the checks of tests/ground/test_record_integration.py, on this swarm's first 8 s
so that one swarm start serves both)."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
import zenoh

from agent.runtime.zsession import open_session
from ground.launch.processes import (
    Procs,
    SwarmPorts,
    free_tcp_port,
    free_udp_offset,
    start_swarm,
    wait_for,
)
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from tests.conftest import SCENARIOS
from tests.ground.test_record_integration import check_plot, check_recording_file

pytestmark = pytest.mark.integration


def test_example1_flies_to_the_pentagon(tmp_path):  # noqa: PLR0915 - one swarm, many checks
    sc_path = str(SCENARIOS / "pentagon.toml")
    sc = load_scenario(sc_path)
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(sc.n_agents), f"it{port}")
    procs = Procs(tmp_path)
    recording = tmp_path / "run" / "recording.mcap"
    recording.parent.mkdir()
    session = watch = None
    try:
        start_swarm(procs, sc_path, sc.n_agents, ports, plant_args=["--hover-altitude-m", "10"])
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        rec = procs.start("recorder", "record", "--out", str(recording), "--swarm",
                          ports.swarm, "--zenoh", ports.endpoint, "--scenario", sc_path)
        wait_for(lambda: "goalswap record:" in procs.log("recorder"), 10, "the recorder")
        session = open_session("client", [ports.endpoint])
        watch = SwarmWatch(session, Keys(ports.swarm))
        wait_for(lambda: watch.mission_time_s() > 0, 40,
                 "the mission clock (all vehicles OFFBOARD)")
        # hostile input while flying: garbage on every key an agent reads
        keys = Keys(ports.swarm)
        rng = np.random.default_rng(0)
        targets = [keys.est("0_0", 3), keys.est("0_0", 99), keys.leader(), keys.swap(1, 2),
                   keys.cmd()]
        # BLOCK: a put under the default DROP can be dropped in the mission-start burst, and
        # then an agent may receive none of it
        block = zenoh.CongestionControl.BLOCK
        for k in range(300):
            junk = rng.integers(0, 256, size=int(rng.integers(0, 64)), dtype=np.uint8)
            session.put(targets[k % len(targets)], junk.tobytes(), congestion_control=block)
        session.put(keys.leader(), b"\x98\x01\xa1L" + b"\x00" * 7,  # valid-looking, wrong
                    congestion_control=block)
        for _ in range(3):  # for the recorder: what does not decode is kept raw (_raw/...)
            session.put(keys.ctl(4), b"\xc1 not msgpack", congestion_control=block)
        wait_for(lambda: watch.mission_time_s() > 8.0, 30, "8 s of mission time")
        assert not procs.dead(), procs.dead()
        ld = watch.leader
        assert ld is not None
        tels = watch.telemetry
        assert sorted(tels) == [1, 2, 3, 4, 5]
        assert sorted(t.slot for t in tels.values()) == [0, 1, 2, 3, 4]  # a permutation
        deltas = []
        for agent, t in tels.items():
            p = np.asarray(watch.truth[agent].pos_m[:2])
            deltas.append(float(np.linalg.norm(p - np.asarray(ld.p) - sc.goals[t.slot])))
            assert t.loop_hz >= 90, (agent, t.loop_hz)
        # 8 s into Example 1 the lockstep sim has |delta| < 0.02 m (measured 0.005-0.007 m
        # here); the truth is sampled at 20 Hz, so up to 50 ms of leader motion (0.2 m/s)
        # separates it from the leader sample: 0.05 m bounds both with margin
        assert max(deltas) < 0.05, deltas
        assert any(e.kind == "vehicle" and e.data.get("state") == "offboard"
                   for e in watch.events)
        swaps = [e for e in watch.events if e.kind == "swap"]
        assert swaps, "no goal exchange happened"
        for e in swaps:
            assert e.data["e_cur"] > e.data["e_new"] and 0 < e.data["t"] < 8.5
        # the recording ends here, before the faults below: SIGTERM, a clean exit
        rec.send_signal(signal.SIGTERM)
        assert rec.wait(10) == 0, procs.log("recorder")
        # a follower dies: its control neighbours (slots adjacent to its slot) drop it promptly
        procs.procs["agent5"].kill()
        procs.procs["agent5"].wait(5)

        def left(agent: int) -> set[int]:
            watch.drain()
            return {e.agent for e in watch.events
                    if e.kind == "neighbour_left" and e.data.get("agent") == agent}
        wait_for(lambda: len(left(5)) >= 2, 5, "neighbours to notice agent 5 left")
        # the leader hangs mid-mission (SIGSTOP: its zenoh threads stop too, as for a cut
        # link): the router drops it when its 2 s lease runs out, and 1 s (--leader-loss-s)
        # later every agent commands its vehicle to hold instead of flying on along its
        # dead-reckoned leader estimate
        watch.drain()
        assert not [e for e in watch.events if e.kind == "failsafe"]
        procs.procs["leader"].send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()

        def failsafe() -> dict[int, dict]:
            watch.drain()
            return {e.agent: e.data for e in watch.events
                    if e.kind == "failsafe" and e.data.get("what") == "leader_lost"}
        wait_for(lambda: set(failsafe()) >= {1, 2, 3, 4}, 10,
                 "the leader-loss failsafe on agents 1-4")
        assert time.monotonic() - t_stop > 2.0  # the lease, then the loss timeout
        assert all(d["after_s"] >= 1.0 for d in failsafe().values()), failsafe()
        wait_for(lambda: (watch.drain() or True) and all(
            watch.telemetry[i].vehicle.startswith("hold_leader_lost") for i in range(1, 5)),
            8, "every vehicle out of OFFBOARD in hold (telemetry hold_leader_lost)")
        procs.procs["leader"].kill()
        procs.procs["leader"].wait(5)
        # the vehicles stop answering: every agent reports it and keeps running
        procs.stop(only=["plant"])

        def lost() -> set[int]:
            watch.drain()
            return {e.agent for e in watch.events
                    if e.kind == "vehicle" and e.data.get("state") == "link_lost"}
        wait_for(lambda: lost() >= {1, 2, 3, 4}, 8, "link_lost from agents 1-4")
        assert not set(procs.dead()) & {"agent1", "agent2", "agent3", "agent4"}
        agent_codes = procs.stop(only=[f"agent{i}" for i in range(1, 5)])
        assert all(c == 0 for c in agent_codes.values()), agent_codes
        wait_for(lambda: (watch.drain() or True) and
                 sum(e.kind == "agent_stop" for e in watch.events) == 4, 10, "agent_stop events")
        stops = [e for e in watch.events if e.kind == "agent_stop"]
        # every agent counted (and survived) the garbage it was sent
        assert all(e.data["counters"].get("decode_error", 0) > 0 for e in stops), stops
    finally:
        codes = procs.stop(order=[f"agent{i}" for i in range(1, 6)])
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
    codes.pop("agent5", None)  # killed on purpose
    codes.pop("leader", None)
    assert all(c == 0 for c in codes.values()), (codes, {n: procs.log(n)[-800:] for n in codes})
    line = procs.log("recorder").strip().splitlines()[-1]
    assert "messages (" in line and "Estimate" in line and "raw" in line, line
    check_recording_file(recording, Keys(ports.swarm).root, ports.swarm, sc.control.rate_hz)
    check_plot(recording.parent, recording, procs)
