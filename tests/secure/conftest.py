"""A real secured router (``goalswap router --secure``) on a free loopback port, with a profile
made by ``goalswap secure init``, for the tests in this directory."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from ground.launch.processes import free_tcp_port
from ground.secure.init import init_profile
from gscommon.secure import Profile

SWARM = "sec"


@pytest.fixture(scope="session")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Profile:
    return init_profile(tmp_path_factory.mktemp("profile") / "p", [1, 2, 3], swarm=SWARM)


@pytest.fixture(scope="session")
def other_profile(tmp_path_factory: pytest.TempPathFactory) -> Profile:
    return init_profile(tmp_path_factory.mktemp("other") / "p", [1, 2, 3], swarm=SWARM)


def _wait_listening(port: int, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"router exited {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"router not listening on {port} within {timeout_s} s")


@pytest.fixture(scope="session")
def secure_router(profile: Profile, tmp_path_factory: pytest.TempPathFactory
                  ) -> Iterator[str]:
    """The endpoint of a router running ``profile`` (its log is kept for the log test)."""
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("router-log") / "router.log"
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "ground.cli", "router", "--secure",
                                 str(profile.dir), "--listen", ep], stdout=out,
                                stderr=subprocess.STDOUT)
    try:
        _wait_listening(port, proc, 20.0)
        yield ep
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


