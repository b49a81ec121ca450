"""The virtual leader process: mission clock on a start command; peer mode without a router."""

from __future__ import annotations

import numpy as np
import pytest

from agent.core import LeaderTrajectory
from agent.runtime.zsession import open_session
from ground.launch.processes import Procs, free_tcp_port, wait_for
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.wire import Command, encode
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_leader_waits_for_start_then_flies_the_trajectory(tmp_path, mode):
    sc_path = str(SCENARIOS / "sphere14.toml")
    traj = LeaderTrajectory.from_config(load_scenario(sc_path).leader)
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = Procs(tmp_path)
    session = watch = None
    try:
        if mode == "client":
            procs.start("router", "router", "--listen", ep)
            wait_for(lambda: "listening" in procs.log("router"), 10, "router")
            procs.start("leader", "leader", sc_path, "--swarm", "lt", "--zenoh", ep,
                        "--wait", "start")
            session = open_session("client", [ep])
        else:  # no router at all: the leader listens as a peer, we connect to it
            procs.start("leader", "leader", sc_path, "--swarm", "lt", "--mode", "peer",
                        "--listen", ep, "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}",
                        "--wait", "start")
            session = None

            def try_open() -> bool:
                nonlocal session
                try:
                    session = open_session("peer", [ep], timeout_ms=500)
                    return True
                except Exception:  # noqa: BLE001 - not listening yet
                    return False
            wait_for(try_open, 15, "the leader's peer endpoint")
        assert session is not None
        watch = SwarmWatch(session, Keys("lt"))
        wait_for(lambda: (watch.drain() or True) and watch.leader is not None, 15,
                 "leader samples")
        assert watch.leader is not None and not watch.leader.running
        np.testing.assert_allclose(watch.leader.p, traj.state(0.0)[0], atol=1e-5)
        session.put(Keys("lt").cmd(), encode(Command("start", 1)))
        wait_for(lambda: watch.mission_time_s() > 1.0, 10, "1 s of mission time")
        ld = watch.leader
        p, v, _ = traj.state(ld.t_us * 1e-6)
        np.testing.assert_allclose(ld.p, p, atol=1e-4)
        np.testing.assert_allclose(ld.v, v, atol=1e-4)
        assert any(e.kind == "mission_start" for e in watch.events)
    finally:
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        codes = procs.stop()
    assert all(c == 0 for c in codes.values()), {n: procs.log(n)[-500:] for n in codes}
