"""One ``goalswap up`` of Example 1 as a user runs it, watched live by a Foxglove WebSocket
client: the run that tests/integration/test_up.py's main-job checks and
tests/integration/test_foxglove.py's live-view checks both read (the session fixture
``example1_up`` in conftest.py), so that dev.py test starts that swarm once, not twice."""

from __future__ import annotations

import asyncio
import json
import os
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import websockets

from ground.launch.processes import free_tcp_port, free_udp_offset
from tests.conftest import SCENARIOS

PENTAGON = str(SCENARIOS / "pentagon.toml")
FLIGHT_S = 8.0  # mission seconds of the shared run
SUBPROTOCOL = "foxglove.sdk.v1"
WANTED = ("/scene", "/metrics", "/log", "/tf", "/agent/1/telemetry")


def up_cmd(out: Path | str, *extra: str, n: int = 5, scenario: str = PENTAGON
           ) -> tuple[list[str], str]:
    """``goalswap up SCENARIO --headless`` on free ports and a swarm name of its own."""
    port = free_tcp_port()
    swarm = f"up{port}"
    return [sys.executable, "-m", "ground.cli", "up", scenario, "--headless", "--out", str(out),
            "--router-port", str(port), "--port-offset", str(free_udp_offset(n, gcs=True)),
            "--swarm", swarm, *extra], swarm


class Lines:
    """A child's output stream, read on a thread (the test polls it)."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, f: Any) -> None:
        for line in f:
            self.lines.append(line)

    def find(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if needle in line:
                    return line
            time.sleep(0.05)
        raise AssertionError(f"no {needle!r} in {''.join(self.lines)[-2000:]}")

    def text(self, timeout_s: float = 10.0) -> str:
        """Everything, once the stream has ended (the child exited)."""
        self._t.join(timeout_s)
        return "".join(self.lines)


async def _connect(url: str, until: float) -> Any:
    """A client of the server at ``url``, retried until it is up (or ``until``)."""
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2)
        except (OSError, websockets.InvalidHandshake, TimeoutError):
            if time.monotonic() > until:
                raise
            await asyncio.sleep(0.1)


def _subscriptions(d: dict[str, Any], channels: dict[str, dict[str, Any]],
                   by_sub: dict[int, str]) -> list[dict[str, int]]:
    """Note an advertisement's channels; the subscriptions to ask for (WANTED ones)."""
    subs = []
    for c in d["channels"]:
        channels[c["topic"]] = c
        if c["topic"] in WANTED:
            sid = len(by_sub) + 1
            by_sub[sid] = c["topic"]
            subs.append({"id": sid, "channelId": c["id"]})
    return subs


async def watch_foxglove(url: str, until: float
                         ) -> tuple[str, dict[str, dict[str, Any]],
                                    dict[str, list[tuple[int, bytes]]]]:
    """Connect, subscribe to WANTED and collect message data until the server goes away
    or ``until`` (monotonic): (negotiated subprotocol, channels by topic, data by topic)."""
    ws = await _connect(url, until)
    channels: dict[str, dict[str, Any]] = {}
    by_sub: dict[int, str] = {}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in WANTED}
    try:
        while time.monotonic() < until:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise" and (subs := _subscriptions(d, channels, by_sub)):
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif m[0] == 1:  # message data: opcode, subscription id u32, log time u64, data
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                got[by_sub[sid]].append((log_time, m[13:]))
    except websockets.ConnectionClosed:
        pass
    finally:
        await ws.close()
    return str(ws.subprotocol), channels, got


@dataclass(frozen=True)
class Example1Up:
    """What the shared run left: its directory, up's exit code and output, and what the
    Foxglove client saw while it flew."""

    run_dir: Path
    proc: subprocess.CompletedProcess[str]
    subprotocol: str
    channels: dict[str, dict[str, Any]]
    got: dict[str, list[tuple[int, bytes]]]


def fly_example1(here: Path) -> Example1Up:
    """``goalswap up`` of Example 1 for FLIGHT_S with --compare-sim, started in ``here``
    (not the repository: relative paths, as a user in a terminal would give them; every
    process of the swarm must read them from the user's directory), secured by default,
    its Foxglove view on a free port watched by a client from start to end."""
    fox_port = free_tcp_port()
    cmd = up_cmd("run", "--duration", str(FLIGHT_S), "--compare-sim", "--foxglove-port",
                 str(fox_port), scenario=os.path.relpath(PENTAGON, here))[0]
    proc = subprocess.Popen(cmd, cwd=here, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    out, err = Lines(proc.stdout), Lines(proc.stderr)
    try:
        line = err.find("Foxglove: ws://127.0.0.1:", 30)
        url = line.split("Foxglove: ", 1)[1].split()[0]
        sub, channels, got = asyncio.run(watch_foxglove(url, time.monotonic() + 150))
        rc = proc.wait(150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    done = subprocess.CompletedProcess(cmd, rc, out.text(), err.text())
    return Example1Up(here / "run", done, sub, channels, got)
