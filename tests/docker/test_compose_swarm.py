"""The docker deployment run for real: image built, Example 1 flown by compose, cleaned up.

``python3 dev.py docker`` (marker ``docker``; excluded from ``dev.py test``). With no engine
running, a private ``dockerd`` is started (tests/docker/engine.py) and stopped by its pid at
the end; the base image is a debootstrap'ed Debian (cached tarball), since no image registry
may be reachable. The router service is ``goalswap router`` (``--router goalswap``): the
default ``eclipse/zenoh`` image cannot be pulled without a registry.

What it checks, from the host as a user would: every service's healthcheck goes healthy;
``goalswap monitor --json`` sees the followers exchange goals and the formation converge;
an agent container killed like a crash is restarted by compose's policy and takes a slot
again, with no contact and no slot conflict meanwhile; the recorder wrote its MCAP into the
bind-mounted run directory; ``down -v`` leaves no container, volume or network; the private
daemon leaves no process, mount, directory, interface or iptables rule.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ground.launch.processes import free_udp_offset
from tests.docker import engine as eng

pytestmark = [pytest.mark.docker, pytest.mark.integration]

ROOT = eng.ROOT
BASE_TAG = "goalswap-base:bookworm"
IMAGE = "goalswap:docker-test"
SWARM = "pentagon"
N = 5
HEALTHY = ("router", "plant", "leader", *(f"agent-{i}" for i in range(1, N + 1)))
KILLED = 3
GOALSWAP = [sys.executable, "-m", "ground.cli"]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Monitor:
    """``goalswap monitor --json`` from the host: every snapshot, read on a thread."""

    def __init__(self, zenoh: str, sec: Sequence[str] = ()) -> None:
        self.proc = subprocess.Popen(
            [*GOALSWAP, "monitor", "--swarm", SWARM, "--zenoh", zenoh, "--scenario",
             str(ROOT / "scenarios" / "pentagon.toml"), "--json", "--interval", "0.5", *sec],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
        self.snaps: list[dict[str, Any]] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self.snaps.append(json.loads(line))
            except ValueError:
                continue

    def wait(self, what: str, ok: Callable[[dict[str, Any]], bool], timeout_s: float,
             since: int = 0) -> dict[str, Any]:
        """The first snapshot from index ``since`` on that is ``ok``."""
        t_end = time.monotonic() + timeout_s
        seen = since
        while time.monotonic() < t_end:
            for s in self.snaps[seen:]:
                if ok(s):
                    return s
            seen = len(self.snaps)
            assert self.proc.poll() is None, "the host monitor exited"
            time.sleep(0.2)
        last = self.snaps[-1] if self.snaps else {}
        summary = {k: last.get(k) for k in ("alive", "swaps", "sum_delta_sq", "mission")}
        raise AssertionError(f"monitor: not {what} within {timeout_s:.0f} s; last {summary}")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _flying(s: dict[str, Any]) -> bool:
    return (s["mission"]["t_s"] is not None and s["alive"] == N
            and all(a["ready"] for a in s["agents"]))


def _converged(s: dict[str, Any]) -> bool:
    deltas = [a["delta_m"] for a in s["agents"]]
    return (_flying(s) and s["swaps"] >= 1 and len(deltas) == N
            and all(d is not None and d < 0.05 for d in deltas))


class Swarm:
    """One compose project on the engine in ``env``."""

    def __init__(self, t: eng.Tools, env: dict[str, str], file: Path, project: str) -> None:
        self.t, self.env, self.file, self.project = t, env, file, project

    def compose(self, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
        return eng._run([*self.t.compose, "-p", self.project, "-f", str(self.file), *args],
                        timeout, self.env)

    def docker(self, *args: str, timeout: float = 60) -> str:
        return eng._run([self.t.docker, *args], timeout, self.env).stdout

    def container(self, service: str) -> dict[str, Any]:
        cid = self.docker("ps", "-aq", "--filter",
                          f"label=com.docker.compose.project={self.project}", "--filter",
                          f"label=com.docker.compose.service={service}").split()
        assert len(cid) == 1, f"{service}: containers {cid}"
        info: dict[str, Any] = json.loads(self.docker("inspect", cid[0]))[0]
        return info

    def health(self) -> dict[str, str]:
        out = {}
        for s in HEALTHY:
            h = self.container(s)["State"].get("Health")
            out[s] = h["Status"] if h else "none"
        return out

    def compose_quiet_down(self) -> None:
        """``down -v`` whatever happened before (cleanup after a failure)."""
        subprocess.run([*self.t.compose, "-p", self.project, "-f", str(self.file), "down",
                        "-v", "-t", "5"], env=self.env, capture_output=True, timeout=180)

    def leftovers(self) -> list[str]:
        flt = f"label=com.docker.compose.project={self.project}"
        return [f"{kind}: {x}" for kind, cmd in (
            ("container", ["ps", "-aq", "--filter", flt]),
            ("volume", ["volume", "ls", "-q", "--filter", flt]),
            ("network", ["network", "ls", "-q", "--filter", flt]))
            for x in self.docker(*cmd).split()]


def _wait(what: str, ok: Callable[[], bool], timeout_s: float) -> float:
    t0 = time.monotonic()
    while not ok():
        assert time.monotonic() - t0 < timeout_s, f"not {what} within {timeout_s:.0f} s"
        time.sleep(0.5)
    return time.monotonic() - t0


def _engine_env(t: eng.Tools) -> tuple[dict[str, str], eng.PrivateDockerd | None]:
    """The running engine (DOCKER_HOST or the default socket), else a private one."""
    env = dict(os.environ)
    p = subprocess.run([t.docker, "info", "--format", "{{.ServerVersion}}"],
                       capture_output=True, env=env, timeout=30)
    if p.returncode == 0:
        return env, None
    d = eng.PrivateDockerd(t)
    try:
        d.start()
    except eng.EngineUnavailable as exc:
        left = d.stop()
        pytest.skip(f"no docker engine can start here: {exc}"
                    + (f" (left: {left})" if left else ""))
    env["DOCKER_HOST"] = d.host
    return env, d


@dataclass
class Docker:
    tools: eng.Tools
    env: dict[str, str]
    figures: dict[str, Any]


@pytest.fixture(scope="module")
def docker() -> Iterator[Docker]:
    """An engine with the image built (base from the cache, or debootstrap'ed once); a
    private daemon is stopped afterwards and must leave nothing behind."""
    t_start = time.monotonic()
    try:
        t = eng.tools()
    except eng.EngineUnavailable as exc:
        pytest.skip(str(exc))
    env, private = _engine_env(t)
    figures: dict[str, Any] = {"engine": "private dockerd" if private else "running engine",
                               "compose": " ".join(Path(c).name for c in t.compose)}
    try:
        how, dt = eng.ensure_base(t, env, BASE_TAG)
        figures["base"] = f"{how} {dt:.1f} s"
        t0 = time.monotonic()
        eng._run([t.docker, "build", "--network", "host", "--build-arg", f"BASE={BASE_TAG}",
                  "--build-arg", "PLOTS=0", "-f", str(ROOT / "docker" / "Dockerfile"),
                  "-t", IMAGE, str(ROOT)], 900, env)
        figures["image build s"] = round(time.monotonic() - t0, 1)
        figures["image MB"] = round(int(eng._run(
            [t.docker, "image", "inspect", "--format", "{{.Size}}", IMAGE], 30, env
        ).stdout) / 1e6)
        yield Docker(t, env, figures)
    finally:
        left = private.stop() if private is not None else []
        figures["total s"] = round(time.monotonic() - t_start, 1)
        print("\n[docker] " + json.dumps(figures))
    assert left == [], f"left behind by the private dockerd: {left}"


def _up(d: Docker, tmp_path: Path, *extra: str) -> tuple[Swarm, str, Path]:
    """Write the compose file (host network, free ports), ``up -d``; returns once the
    router answers from the host."""
    port, offset = _free_tcp_port(), free_udp_offset(N, gcs=True)
    runs = tmp_path / "runs"
    runs.mkdir()
    os.chown(runs, 1000, 1000)  # the image's user writes the recording
    file = tmp_path / "docker-compose.yml"
    args = ["compose", "scenarios/pentagon.toml", "--network", "host", "--router",
            "goalswap", "--image", IMAGE, "--publish-port", str(port), "--port-offset",
            str(offset), "--scenarios-dir", str(ROOT / "scenarios"), "--runs-dir",
            str(runs), *extra]
    file.write_text(eng._run([*GOALSWAP, *args], 60, None).stdout)
    swarm = Swarm(d.tools, d.env, file, f"gsdockertest{os.getpid()}{len(extra)}")
    return swarm, f"{'tls' if extra else 'tcp'}/127.0.0.1:{port}", runs


def _fly(d: Docker, swarm: Swarm, zenoh: str, key: str, sec: Sequence[str] = ()) -> Monitor:
    """``up -d``, the host monitor, until converged and every healthcheck healthy."""
    t_up = time.monotonic()
    up = subprocess.Popen([*d.tools.compose, "-p", swarm.project, "-f", str(swarm.file), "up",
                           "-d"], env=d.env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    _wait("router up", lambda: subprocess.run(
        [*GOALSWAP, "health", "router", "--zenoh", zenoh, "--timeout", "2", *sec],
        capture_output=True, timeout=30).returncode == 0 or up.poll() not in (None, 0), 120)
    monitor = Monitor(zenoh, sec)
    out, _ = up.communicate(timeout=240)
    assert up.returncode == 0, f"compose up: {out[-800:]}"
    monitor.wait("flying", _flying, 120)
    d.figures[f"{key}: to a flying swarm s"] = round(time.monotonic() - t_up, 1)
    snap = monitor.wait("exchanged and converged", _converged, 120)
    d.figures[f"{key}: to converged s"] = round(time.monotonic() - t_up, 1)
    d.figures[f"{key}: swaps seen"] = snap["swaps"]
    d.figures[f"{key}: max |delta| mm"] = round(
        1000 * max(a["delta_m"] for a in snap["agents"]), 1)
    _wait("every healthcheck healthy",
          lambda: all(v == "healthy" for v in swarm.health().values()), 120)
    d.figures[f"{key}: all healthy s"] = round(time.monotonic() - t_up, 1)
    return monitor


def _down(swarm: Swarm, runs: Path) -> None:
    swarm.compose("down", "-v", timeout=180)
    assert swarm.leftovers() == []
    rec = runs / SWARM / "recording.mcap"
    assert rec.exists() and rec.stat().st_size > 10_000, f"recording {rec}"


def _crash_and_rejoin(d: Docker, swarm: Swarm, monitor: Monitor) -> None:
    """An agent crashes (SIGKILL to its container's init, from the host): compose's
    on-failure policy restarts it; it takes a slot again and nobody touched anyone."""
    victim = swarm.container(f"agent-{KILLED}")
    os.kill(victim["State"]["Pid"], signal.SIGKILL)
    t_kill = time.monotonic()
    n_before = len(monitor.snaps)
    _wait("agent restarted", lambda: swarm.container(f"agent-{KILLED}")["RestartCount"]
          >= victim["RestartCount"] + 1, 60)
    gone = monitor.wait(f"agent {KILLED} gone", lambda s: s["alive"] < N, 30,
                        since=n_before)

    def rejoined(s: dict[str, Any]) -> bool:
        a = {x["id"]: x for x in s["agents"]}
        return (s["alive"] == N and a.get(KILLED, {}).get("slot_state") == "held"
                and not s["slot_conflicts"])

    monitor.wait(f"agent {KILLED} rejoined", rejoined, 90, since=monitor.snaps.index(gone))
    d.figures["rejoin s after the kill"] = round(time.monotonic() - t_kill, 1)
    after = monitor.snaps[n_before:]
    assert all(s["contacts"]["seen"] == 0 for s in monitor.snaps), "a contact happened"
    closest = [s["closest"] for s in after if s.get("closest")]
    assert closest, "no closest pair in the snapshots during the restart"
    d.figures["closest pair during the restart m"] = round(
        min(c["distance_m"] for c in closest), 3)
    assert not any(c["below_min_separation"] for c in closest)


def test_example1_in_compose(docker: Docker, tmp_path: Path) -> None:
    swarm, zenoh, runs = _up(docker, tmp_path)
    monitor: Monitor | None = None
    try:
        monitor = _fly(docker, swarm, zenoh, "plain")
        _crash_and_rejoin(docker, swarm, monitor)
        monitor.stop()
        monitor = None
        _down(swarm, runs)
    finally:
        if monitor is not None:
            monitor.stop()
        swarm.compose_quiet_down()


def test_example1_secured_profile_in_compose(docker: Docker, tmp_path: Path) -> None:
    """The secured profile (`goalswap secure init`), each service mounting its part: mutual
    TLS, per-role users, deny-by-default rules, MAVLink signing; the host monitor uses the
    monitor role's credentials."""
    prof = tmp_path / "secure"
    eng._run([*GOALSWAP, "secure", "init", str(prof), "--scenario",
              str(ROOT / "scenarios" / "pentagon.toml"), "--swarm", SWARM], 120, None)
    eng._run(["chown", "-R", "1000:1000", str(prof)], 30, None)  # the image's user
    swarm, zenoh, runs = _up(docker, tmp_path, "--secure", str(prof))
    sec = ["--secure", str(prof)]
    monitor: Monitor | None = None
    try:
        monitor = _fly(docker, swarm, zenoh, "secure", sec)
        # without the profile the router lets nobody in
        r = subprocess.run([*GOALSWAP, "health", "router", "--zenoh", zenoh, "--timeout", "3"],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 1, r.stdout + r.stderr
        monitor.stop()
        monitor = None
        _down(swarm, runs)
    finally:
        if monitor is not None:
            monitor.stop()
        swarm.compose_quiet_down()
