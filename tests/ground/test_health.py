"""``goalswap health ROLE``: the compose healthchecks' probe, against nothing and against a
real router + leader started as child processes on a free loopback port."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from ground.cli import main as cli_main
from ground.launch.processes import Procs, free_tcp_port, wait_for
from tests.conftest import ROOT, SCENARIOS


def health(*args: str, timeout_s: float = 15.0) -> subprocess.CompletedProcess[str]:
    """`goalswap health ...` as docker runs it: a fresh process, exit code and one line."""
    return subprocess.run([sys.executable, "-m", "ground.cli", "health", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout_s)


def health_many(*probes: list[str], timeout_s: float = 15.0
                ) -> list[subprocess.CompletedProcess[str]]:
    """Several independent probes at once (each a fresh process, as docker runs it): the
    ones that must time out wait their ``--timeout`` side by side, not one after another."""
    cmds = [[sys.executable, "-m", "ground.cli", "health", *args] for args in probes]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT) for c in cmds]
    out = []
    try:
        for cmd, p in zip(cmds, procs, strict=True):
            so, se = p.communicate(timeout=timeout_s)
            out.append(subprocess.CompletedProcess(cmd, p.returncode, so, se))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


@pytest.mark.parametrize("role", ["router", "leader", "plant"])
def test_nothing_running_is_unhealthy_at_once(capsys, role):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    t0 = time.monotonic()
    assert cli_main(["health", role, "--zenoh", ep, "--timeout", "4"]) == 1
    assert time.monotonic() - t0 < 2.0  # refused at once, not after the 4 s timeout
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1
    assert cap.err.startswith(f"unhealthy: {role}: no zenoh router at {ep}")


@pytest.mark.parametrize("args, message", [
    (["follower"], "--id I is required"),
    (["leader", "--id", "3"], "--id is not used"),
    (["plant", "--ready"], "--ready is only for follower"),
    (["leader", "--swarm", "a/b"], "--swarm"),
    (["router", "--zenoh", "127.0.0.1:7447"], "--zenoh"),
    (["router", "--timeout", "0"], "--timeout"),
])
def test_bad_arguments_are_user_errors(capsys, args, message):
    assert cli_main(["health", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.integration
def test_router_and_leader_healthy_followers_and_plant_not(tmp_path):
    """Bounded: each probe has a 2-3 s timeout; the whole test takes a few seconds."""
    t_start = time.monotonic()
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = Procs(tmp_path)
    try:
        # before anything runs
        r = health("router", "--zenoh", ep, "--timeout", "2")
        assert r.returncode == 1 and "no zenoh router" in r.stderr
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 10, "router")
        r = health("router", "--zenoh", ep, "--timeout", "3")
        assert (r.returncode, r.stdout.strip()) == (0, f"ok: router: session open at {ep}")
        # a router but no leader yet: bounded by --timeout
        t0 = time.monotonic()
        r = health("leader", "--swarm", "hc", "--zenoh", ep, "--timeout", "1")
        assert r.returncode == 1 and "no sample on gs/hc/leader/state" in r.stderr
        assert time.monotonic() - t0 < 4.0
        procs.start("leader", "leader", str(SCENARIOS / "pentagon.toml"), "--swarm", "hc",
                    "--zenoh", ep)
        r = health("leader", "--swarm", "hc", "--zenoh", ep, "--timeout", "8")
        assert r.returncode == 0, r.stderr + procs.log("leader")
        assert r.stdout.startswith("ok: leader:") and r.stderr == ""
        # the leader of another swarm is not this one's; no follower and no plant runs
        other, follower, ready, plant = health_many(
            ["leader", "--swarm", "other", "--zenoh", ep, "--timeout", "1"],
            ["follower", "--id", "1", "--swarm", "hc", "--zenoh", ep, "--timeout", "1"],
            ["agent", "--id", "2", "--ready", "--swarm", "hc", "--zenoh", ep, "--timeout", "1"],
            ["plant", "--swarm", "hc", "--zenoh", ep, "--timeout", "1"])
        assert other.returncode == 1
        assert follower.returncode == 1 and "gs/hc/alive/1" in follower.stderr
        assert ready.returncode == 1 and "gs/hc/ready/2" in ready.stderr
        assert plant.returncode == 1 and "gs/hc/truth/*" in plant.stderr
        assert procs.dead() == {}
    finally:
        codes = procs.stop(order=["leader", "router"])
    assert codes == {"leader": 0, "router": 0}
    assert time.monotonic() - t_start < 30.0


@pytest.mark.integration
def test_leader_seen_through_a_second_router(tmp_path):
    """The multi-host layout on loopback: router B connects to router A (``--connect``), the
    leader is a client of A, the probe a client of B."""
    t_start = time.monotonic()
    ep_a = f"tcp/127.0.0.1:{free_tcp_port()}"
    ep_b = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs = Procs(tmp_path)
    try:
        procs.start("router_a", "router", "--listen", ep_a)
        wait_for(lambda: "listening" in procs.log("router_a"), 10, "router A")
        procs.start("router_b", "router", "--listen", ep_b, "--connect", ep_a)
        wait_for(lambda: "listening" in procs.log("router_b"), 10, "router B")
        procs.start("leader", "leader", str(SCENARIOS / "pentagon.toml"), "--swarm", "mh",
                    "--zenoh", ep_a)
        r = health("leader", "--swarm", "mh", "--zenoh", ep_b, "--timeout", "8")
        assert r.returncode == 0, r.stderr + procs.log("router_b")
        assert procs.dead() == {}
    finally:
        codes = procs.stop(order=["leader", "router_b", "router_a"])
    assert set(codes.values()) == {0}
    assert time.monotonic() - t_start < 30.0


@pytest.mark.integration
def test_follower_and_plant_healthy_over_the_compose_topology(tmp_path):
    """A plant bound on 0.0.0.0 (as in the compose file) with ground truth, and agent 1
    reaching it with ``--mavlink udpout:`` from its own port: alive at once, ready once its
    vehicle is in OFFBOARD (about 2 s of setpoints and arming)."""
    from ground.launch.processes import free_udp_offset

    t_start = time.monotonic()
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    off = free_udp_offset(1)
    sc = str(SCENARIOS / "pentagon.toml")
    procs = Procs(tmp_path)
    try:
        procs.start("router", "router", "--listen", ep)
        wait_for(lambda: "listening" in procs.log("router"), 10, "router")
        procs.start("plant", "plant", sc, "--vehicles", "1", "--host", "0.0.0.0",
                    "--port-offset", str(off), "--no-gcs", "--hover-altitude-m", "5",
                    "--truth", "hf", "--zenoh-connect", ep)
        r = health("plant", "--id", "1", "--swarm", "hf", "--zenoh", ep, "--timeout", "8")
        assert r.returncode == 0, r.stderr + procs.log("plant")
        r = health("plant", "--id", "2", "--swarm", "hf", "--zenoh", ep, "--timeout", "1")
        assert r.returncode == 1 and "gs/hf/truth/2" in r.stderr
        procs.start("agent1", "agent", sc, "--id", "1", "--swarm", "hf", "--zenoh", ep,
                    "--mavlink", f"udpout:127.0.0.1:{14580 + off}")
        r = health("follower", "--id", "1", "--swarm", "hf", "--zenoh", ep, "--timeout", "8")
        assert r.returncode == 0, r.stderr + procs.log("agent1")
        r = health("follower", "--id", "1", "--ready", "--swarm", "hf", "--zenoh", ep,
                   "--timeout", "10")
        assert r.returncode == 0, r.stderr + procs.log("agent1") + procs.log("plant")
        assert procs.dead() == {}
    finally:
        codes = procs.stop(order=["agent1", "plant", "router"])
    assert codes == {"agent1": 0, "plant": 0, "router": 0}
    assert time.monotonic() - t_start < 30.0
