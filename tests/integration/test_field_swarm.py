"""Example 1 as real processes on loopback: zenoh router, plant, leader, five agents."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh

from agent.runtime.zsession import open_session
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.wire import Event, LeaderState, Telemetry, decode
from sim_plant.truth import decode_truth
from tests.integration.swarm import ROOT, Procs, free_tcp_port, free_udp_offset, wait_for

pytestmark = pytest.mark.integration


def test_example1_flies_to_the_pentagon(tmp_path):
    sc_path = str(ROOT / "scenarios/pentagon.toml")
    sc = load_scenario(sc_path)
    port = free_tcp_port()
    off = free_udp_offset(sc.n_agents)
    ep = f"tcp/127.0.0.1:{port}"
    swarm = f"it{port}"
    procs = Procs(tmp_path)
    keys = Keys(swarm)
    try:
        procs.start("router", "router", "--listen", ep)
        time.sleep(0.5)
        session = open_session("client", [ep])
        tel = session.declare_subscriber(keys.telemetry("*"), zenoh.handlers.RingChannel(512))
        truth = session.declare_subscriber(keys.truth("*"), zenoh.handlers.RingChannel(512))
        lead = session.declare_subscriber(keys.leader(), zenoh.handlers.RingChannel(8))
        events = session.declare_subscriber(keys.events("*"), zenoh.handlers.RingChannel(512))
        procs.start("plant", "plant", sc_path, "--port-offset", str(off), "--no-gcs",
                    "--hover-altitude-m", "10", "--truth", swarm, "--zenoh-connect", ep)
        procs.start("leader", "leader", sc_path, "--swarm", swarm, "--zenoh", ep)
        for i in range(1, sc.n_agents + 1):
            procs.start(f"agent{i}", "agent", sc_path, "--id", str(i), "--swarm", swarm,
                        "--zenoh", ep, "--mavlink", f"udpin:127.0.0.1:{14540 + off + i - 1}")
        state: dict[str, object] = {"tel": {}, "truth": {}, "leader": None, "events": []}

        def drain() -> None:
            for sub, kind in ((tel, "tel"), (truth, "truth"), (lead, "leader"),
                              (events, "events")):
                while (smp := sub.try_recv()) is not None:
                    buf = smp.payload.to_bytes()
                    if kind == "truth":
                        m = decode_truth(buf)
                        state["truth"][m.vehicle_id] = m  # type: ignore[index]
                        continue
                    msg = decode(buf)
                    if isinstance(msg, Telemetry):
                        state["tel"][msg.agent] = msg  # type: ignore[index]
                    elif isinstance(msg, LeaderState):
                        state["leader"] = msg
                    elif isinstance(msg, Event):
                        state["events"].append(msg)  # type: ignore[union-attr]

        def mission_time() -> float:
            drain()
            ld = state["leader"]
            return ld.t_us * 1e-6 if isinstance(ld, LeaderState) and ld.running else -1.0

        wait_for(lambda: mission_time() > 0, 40, "the mission clock (all vehicles OFFBOARD)")
        wait_for(lambda: mission_time() > 8.0, 30, "8 s of mission time")
        drain()
        ld = state["leader"]
        assert isinstance(ld, LeaderState)
        tels: dict[int, Telemetry] = state["tel"]  # type: ignore[assignment]
        assert sorted(tels) == [1, 2, 3, 4, 5]
        slots = sorted(t.slot for t in tels.values())
        assert slots == [0, 1, 2, 3, 4]  # a permutation of the slots
        deltas = []
        for agent, t in tels.items():
            tr = state["truth"][agent]  # type: ignore[index]
            p = np.asarray(tr.pos_m[:2])
            deltas.append(float(np.linalg.norm(p - np.asarray(ld.p) - sc.goals[t.slot])))
            assert t.loop_hz >= 90, (agent, t.loop_hz)
        # 8 s into Example 1 the lockstep sim has |delta| < 0.02 m (measured 0.005-0.007 m
        # here); the truth is sampled at 20 Hz, so up to 50 ms of leader motion (0.2 m/s)
        # separates it from the leader sample: 0.05 m bounds both with margin
        assert max(deltas) < 0.05, deltas
    finally:
        codes = procs.stop()
        try:
            session.close()
        except Exception:  # noqa: BLE001
            pass
    assert all(c == 0 for c in codes.values()), (codes, {n: procs.log(n)[-800:] for n in codes})
