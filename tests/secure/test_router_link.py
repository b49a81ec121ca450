"""Two secured routers, the second ``--connect``ing to the first (the multi-host recipe of
docs/deployment.md on loopback): sessions on either side receive what their roles may
receive from sessions on the other, what a role may not send is still dropped across the
link, and a link that cannot work says so, naming the endpoint.

Before the fix the link came up (TCP/TLS ESTABLISHED) and passed nothing, silently: the
router subject asked for the zenoh user ``router``, which the dialling router never learns
about the router it dialled. Negative checks end on a marker as in test_acl.py."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
import zenoh

from agent.runtime.zsession import open_session
from ground.launch.processes import free_tcp_port
from gscommon.secure import Profile

from .conftest import _wait_listening
from .test_acl import FOLLOWER_SUBS, FOLLOWER_TOKENS, GROUND_SUBS, K, Tap, _publish

pytestmark = pytest.mark.integration

LINK_S = 15.0  # the link check reports after 5 s; the first link within ~1 s


class Router:
    """``goalswap router --secure DIR`` in its own process; stdout and stderr kept."""

    def __init__(self, profile_dir: Path, log_dir: Path, name: str,
                 connect: str | None = None) -> None:
        self.port = free_tcp_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        argv = [sys.executable, "-m", "ground.cli", "router", "--secure", str(profile_dir),
                "--listen", self.endpoint]
        if connect:
            argv += ["--connect", connect]
        self.out, self.err = log_dir / f"{name}.out", log_dir / f"{name}.err"
        with self.out.open("wb") as out, self.err.open("wb") as err:
            self.proc = subprocess.Popen(argv, stdout=out, stderr=err)
        _wait_listening(self.port, self.proc, 20.0)

    def wait_line(self, text: str, stderr: bool = False, timeout_s: float = LINK_S) -> str:
        """The first line of its output containing ``text`` (or '' after ``timeout_s``)."""
        path = self.err if stderr else self.out
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in path.read_text(errors="replace").splitlines():
                if text in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        return ""

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def two_routers(profile: Profile, tmp_path_factory: pytest.TempPathFactory
                ) -> Iterator[tuple[Router, Router]]:
    """Router A, and router C connected to it; yields once C says the link passes data."""
    logs = tmp_path_factory.mktemp("routers")
    a = Router(profile.dir, logs, "A")
    try:
        c = Router(profile.dir, logs, "C", connect=a.endpoint)
        try:
            line = c.wait_line("data passes")
            assert line and f"--connect {a.endpoint}" in line, c.err.read_text()
            yield a, c
        finally:
            c.stop()
    finally:
        a.stop()
    for r in (a, c):  # a working link never logged an error
        assert r.err.read_text() == "", r.err.read_text()


@pytest.fixture
def on(profile: Profile, two_routers: tuple[Router, Router]) -> Iterator[Any]:
    """``on(side, role)``: a session of ``role`` on router A or C."""
    eps = {"A": two_routers[0].endpoint, "C": two_routers[1].endpoint}
    with ExitStack() as stack:
        def open_as(side: str, role: str) -> zenoh.Session:
            s = open_session("client", [eps[side]], creds=profile.role(role))
            stack.callback(s.close)
            return s
        yield open_as, stack


def test_each_role_receives_across_the_link_both_ways(on: Any) -> None:
    open_as, stack = on
    leader_a, f1_c, ground_c = open_as("A", "leader"), open_as("C", "follower-1"), open_as(
        "C", "ground")
    mon_c, mon_a = Tap(open_as("C", "monitor"), stack), Tap(open_as("A", "recorder"), stack)
    t1_c = Tap(f1_c, stack, FOLLOWER_SUBS(1), FOLLOWER_TOKENS)
    tl_a = Tap(leader_a, stack, ("cmd",), ("alive/*", "ready/*"))
    tg_c = Tap(ground_c, stack, GROUND_SUBS, ("alive/*",))
    f2_a = open_as("A", "follower-2")
    t2_a = Tap(f2_a, stack, FOLLOWER_SUBS(2), FOLLOWER_TOKENS)
    # A -> C: the leader's state and token, follower 2's estimate and token
    _publish(leader_a, "leader/state", stack)
    stack.callback(leader_a.liveliness().declare_token(f"{K}/leader/alive").undeclare)
    _publish(f2_a, "ctl/2", stack)
    stack.callback(f2_a.liveliness().declare_token(f"{K}/alive/2").undeclare)
    # C -> A: follower 1's estimate, ack and token, the ground's command
    for key in ("ctl/1", "ack/1", "telemetry/1"):
        _publish(f1_c, key, stack)
    stack.callback(f1_c.liveliness().declare_token(f"{K}/ready/1").undeclare)
    _publish(ground_c, "cmd", stack)
    assert t1_c.wait("leader/state") and t1_c.wait("ctl/2") and t1_c.wait("cmd")
    assert t1_c.wait("leader/alive", tokens=True) and t1_c.wait("alive/2", tokens=True)
    assert t2_a.wait("ctl/1") and t2_a.wait("cmd") and t2_a.wait("telemetry/1")
    assert tl_a.wait("cmd") and tl_a.wait("ready/1", tokens=True)
    assert tg_c.wait("ack/1") and tg_c.wait("leader/state") and tg_c.wait("alive/2",
                                                                          tokens=True)
    for key in ("leader/state", "ctl/2"):
        assert mon_c.wait(key), f"the monitor on C did not receive {key} from A"
    for key in ("ctl/1", "ack/1", "cmd"):
        assert mon_a.wait(key), f"the recorder on A did not receive {key} from C"


def test_what_a_role_may_not_send_is_still_dropped_across_the_link(on: Any) -> None:
    open_as, stack = on
    tap_a = Tap(open_as("A", "monitor"), stack)
    plant_a = open_as("A", "plant")  # may receive nothing
    got_plant: list[str] = []
    lock = threading.Lock()

    def on_plant(s: zenoh.Sample) -> None:
        with lock:
            got_plant.append(str(s.key_expr))
    stack.callback(plant_a.declare_subscriber(f"{K}/**", on_plant).undeclare)
    f3_c = open_as("C", "follower-3")
    forged = ["ctl/2", "telemetry/2", "ack/2", "swap/1/2", "leader/state", "cmd",
              "truth/2", "plant/stats"]
    for key in forged:
        f3_c.put(f"{K}/{key}", b"forged")
    stack.callback(f3_c.liveliness().declare_token(f"{K}/alive/2").undeclare)
    stack.callback(f3_c.liveliness().declare_token(f"{K}/leader/alive").undeclare)
    f3_c.put(f"{K}/ctl/3", b"marker")
    stack.callback(f3_c.liveliness().declare_token(f"{K}/alive/3").undeclare)
    assert tap_a.wait("ctl/3") and tap_a.wait("alive/3", tokens=True)
    time.sleep(0.2)  # the marker's round trip again for anything denied before it
    assert [k for k in forged if tap_a.got(k)] == []
    assert f"{K}/alive/2" not in tap_a.tokens and f"{K}/leader/alive" not in tap_a.tokens
    with lock:
        assert got_plant == [], "the plant role received data across the link"


def _profile_copy(profile: Profile, dest: Path, **router_subject: Any) -> Path:
    """``profile`` with the router subject of its access rules changed."""
    shutil.copytree(profile.dir, dest)
    acl_path = dest / "router" / "acl.json5"
    acl = json.loads(acl_path.read_text())
    for sub in acl["subjects"]:
        if sub["id"] == "s-router":
            sub.update(router_subject)
    acl_path.write_text(json.dumps(acl))
    return dest


def test_a_link_that_is_up_but_refused_says_so_on_both_routers(
        profile: Profile, tmp_path: Path) -> None:
    bad = _profile_copy(profile, tmp_path / "bad", usernames=["nobody"])
    a = Router(bad, tmp_path, "A")
    try:
        c = Router(profile.dir, tmp_path, "C", connect=a.endpoint)
        try:
            line = c.wait_line("passes nothing", stderr=True)
            assert f"--connect {a.endpoint}" in line and "error:" in line
            assert a.wait_line("passes nothing", stderr=True)
            assert "data passes" not in c.out.read_text()
        finally:
            c.stop()
    finally:
        a.stop()


def test_an_unreached_connect_endpoint_is_named_with_why(profile: Profile,
                                                         tmp_path: Path) -> None:
    nowhere = f"tls/127.0.0.1:{free_tcp_port()}"
    c = Router(profile.dir, tmp_path, "C", connect=nowhere)
    try:
        line = c.wait_line(f"no link to --connect {nowhere}", stderr=True)
        assert "Connection refused" in line
    finally:
        c.stop()


def test_access_rules_that_refuse_every_dialled_link_are_refused_at_start(
        profile: Profile, tmp_path: Path) -> None:
    """A profile made before the fix: the router subject asks for the user name too."""
    old = _profile_copy(profile, tmp_path / "old", usernames=["router"])
    argv = [sys.executable, "-m", "ground.cli", "router", "--secure", str(old),
            "--connect", f"tls/127.0.0.1:{free_tcp_port()}"]
    run = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    assert run.returncode == 2
    assert f"{old}/router/acl.json5" in run.stderr and "secure init --force" in run.stderr
    # accepting only (no --connect) it still runs: the dialling side is the one that fails
