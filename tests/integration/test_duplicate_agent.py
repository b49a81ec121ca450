"""A second ``goalswap agent --id 3`` (on another MAVLink port) while the first holds
``alive/3`` is refused before it declares or publishes anything, exit 2 and one line naming
the token (agent/runtime/duplicate.py); a follower restarted after a ``kill -9`` of the
first starts (its predecessor's token is gone with its session). Real router and agents on
loopback; no plant is needed: an agent declares its token before its vehicle answers."""

from __future__ import annotations

import signal

import pytest

from agent.runtime.zsession import open_session
from ground.launch.processes import Procs, free_tcp_port, free_udp_offset, wait_for
from gscommon.keys import Keys
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration


def test_a_second_agent_with_a_live_id_is_refused_and_a_restarted_one_starts(tmp_path):
    sc = str(SCENARIOS / "pentagon.toml")
    port = free_tcp_port()
    ep, swarm = f"tcp/127.0.0.1:{port}", f"dup{port}"
    off = free_udp_offset(5)
    keys = Keys(swarm)
    procs = Procs(tmp_path)

    def agent(name: str, mav_port: int) -> None:
        procs.start(name, "agent", sc, "--id", "3", "--swarm", swarm, "--zenoh", ep,
                    "--mavlink", f"udpin:127.0.0.1:{mav_port}")

    session = None
    try:
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        session = open_session("client", [ep])
        seen: list[str] = []  # every key agent 3 puts or declares, in arrival order
        sub = session.declare_subscriber(f"gs/{swarm}/**",
                                         lambda s: seen.append(str(s.key_expr)))
        tok = session.liveliness().declare_subscriber(
            keys.alive(3), lambda s: seen.append(f"{s.kind} {s.key_expr}"), history=True)
        agent("first", 14540 + off)
        wait_for(lambda: "agent_start" in procs.log("first"), 20, "the first agent 3")
        agent("second", 14541 + off)
        rc = procs.procs["second"].wait(20)
        log = procs.log("second")
        assert rc == 2, log
        assert f"agent 3 is already alive ({keys.alive(3)}); refusing" in log, log
        assert "agent_start" not in log, log
        assert procs.procs["first"].poll() is None  # the first flies on, undisturbed
        n_before = len(seen)
        # the restart a supervisor (or dev.py faults kill_restart) makes: kill -9, start again
        procs.procs["first"].send_signal(signal.SIGKILL)
        procs.procs["first"].wait(5)
        agent("restarted", 14542 + off)
        wait_for(lambda: "agent_start" in procs.log("restarted"), 20, "the restarted agent 3")
        assert procs.procs["restarted"].poll() is None
        assert "already alive" not in procs.log("restarted")
        assert len(seen) > n_before  # the restarted one publishes (the test hears it)
        sub.undeclare()
        tok.undeclare()
    finally:
        if session is not None:
            session.close()
        procs.stop(timeout_s=8.0, order=("restarted", "second", "first", "router"))
