"""Several hosts on one machine: network namespaces on a LAN (root only; ``ip netns``,
``ip link``, no netem), and the multi-host recipe of docs/deployment.md ("Across several
machines") flown across them with real processes.

Topology (one run; names unique per run, the subnet private to the run's namespaces)::

        namespace "switch": bridge br0 (no process, no address)
          |                  |                  |          veth pairs, one per host
      host A 10.47.0.1   host B 10.47.0.2   host C 10.47.0.3
      router :7447       router :7447       router :7447
                         --connect A        --connect A
      plant (0.0.0.0)    followers          monitor (JSON lines)
      leader, recorder   (MAVLink udpout
      followers          to A's plant)

Every host has its own loopback and port space, so each uses the documented ports (tcp/7447,
PX4 SITL's 14540+i / 14580+i / 18570+i) exactly as a real machine would; no interface of a
run is in the root namespace, so nothing of it is reachable from (or collides with) the
machine's own loopback. :class:`Lan` builds and removes the namespaces (removing a namespace
removes its veth end); :class:`HostProcs` starts ``goalswap`` commands inside them and stops
them in order. :func:`fly_multihost` runs the recipe and judges nothing: it returns what
happened (:class:`MultihostRun`) for the integration test and the bench to judge.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ground.launch.processes import Procs
from ground.recording.field_run import field_run
from ground.recording.reader import load_recording
from gscommon.scenario import load_scenario

__all__ = ["ROUTER_PORT", "Host", "HostProcs", "Lan", "MultihostRun", "figures", "fly_multihost",
           "ip", "netns_unavailable", "recipe", "wait_listening"]

ROUTER_PORT = 7447  # the documented router port, on every host
OFFBOARD_PORT = 14580  # the plant's (PX4 SITL's) offboard port of vehicle 1
_RUNS = itertools.count()


def netns_unavailable() -> str:
    """Why this process cannot build namespaces ('' if it can)."""
    if os.geteuid() != 0:
        return "needs root (ip netns add)"
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    probe = f"gsprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ""


def ip(*args: str) -> None:
    """``ip ARGS``; raises RuntimeError with ip's own message when it fails."""
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


def wait_listening(ns: str, host: str, port: int, timeout_s: float = 15.0) -> None:
    """Wait until a TCP connect to ``host:port`` from inside namespace ``ns`` succeeds."""
    deadline = time.monotonic() + timeout_s
    probe = (f"import socket,sys; s=socket.socket(); s.settimeout(0.2); "
             f"sys.exit(s.connect_ex(({host!r}, {port})))")
    while time.monotonic() < deadline:
        if subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", probe],
                          capture_output=True).returncode == 0:
            return
        time.sleep(0.2)
    raise RuntimeError(f"nothing listens on {host}:{port} in {ns} after {timeout_s:g} s")


@dataclass(frozen=True)
class Host:
    name: str  # the name the recipe uses ("A")
    ns: str  # its network namespace
    addr: str  # its LAN address


class Lan:
    """Hosts ``names`` (one namespace each, loopback up) joined by veth pairs to a bridge in
    one more namespace, addresses ``<subnet>.1``, ``.2``, ... in the order given."""

    def __init__(self, names: Sequence[str], subnet: str = "10.47.0") -> None:
        if not names or len(set(names)) != len(names) or len(names) > 9:
            raise ValueError(f"expected 1..9 distinct host names, found {list(names)}")
        tag = f"{os.getpid() % 100_000}{next(_RUNS) % 10}"
        self.tag = tag
        self.switch = f"gsh{tag}sw"
        self.hosts = {n: Host(n, f"gsh{tag}{k}", f"{subnet}.{k + 1}")
                      for k, n in enumerate(names)}
        self._made: list[str] = []

    def build(self) -> None:
        ip("netns", "add", self.switch)
        self._made.append(self.switch)
        ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        ip("-n", self.switch, "link", "set", "br0", "up")
        for k, h in enumerate(self.hosts.values()):
            ip("netns", "add", h.ns)
            self._made.append(h.ns)
            ip("-n", h.ns, "link", "set", "lo", "up")
            near, far = f"gsl{self.tag}{k}", f"gsp{self.tag}{k}"
            ip("link", "add", near, "netns", h.ns, "type", "veth", "peer", "name", far,
               "netns", self.switch)
            ip("-n", self.switch, "link", "set", far, "master", "br0")
            ip("-n", self.switch, "link", "set", far, "up")
            ip("-n", h.ns, "addr", "add", f"{h.addr}/24", "dev", near)
            ip("-n", h.ns, "link", "set", near, "up")

    def namespaces(self) -> list[str]:
        """The namespaces this LAN made and has not removed yet."""
        return list(self._made)

    def teardown(self) -> None:
        for ns in reversed(self._made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made = []

    def __enter__(self) -> Lan:
        try:
            self.build()
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.teardown()


class HostProcs:
    """``goalswap`` commands run inside the hosts' namespaces, one log each (``run_dir``)."""

    def __init__(self, run_dir: Path) -> None:
        self.procs = Procs(run_dir)

    def start(self, name: str, host: Host, *args: str) -> None:
        self.procs.start(name, *args, prefix=("ip", "netns", "exec", host.ns))

    def names(self) -> list[str]:
        return list(self.procs.procs)

    def log(self, name: str) -> str:
        try:
            return self.procs.log(name)
        except OSError:
            return ""

    def dead(self) -> dict[str, int]:
        return self.procs.dead()

    def stop(self, groups: Sequence[Sequence[str]]) -> dict[str, int | None]:
        """SIGTERM group by group (each waited for, SIGKILL after 8 s); every process not in
        a group last."""
        named = {n for g in groups for n in g}
        codes: dict[str, int | None] = {}
        for g in [*groups, [n for n in self.names() if n not in named]]:
            if members := [n for n in g if n in self.procs.procs]:
                codes.update(self.procs.stop(timeout_s=8.0, only=members))
        return codes


@dataclass
class MultihostRun:
    """What one flight across the namespaces did (nothing judged)."""

    hosts: dict[str, Host]
    host_of: dict[int, str]  # follower id -> host name
    run_dir: Path
    recording: Path
    commands: dict[str, tuple[str, list[str]]] = field(default_factory=dict)  # name -> host, argv
    codes: dict[str, int | None] = field(default_factory=dict)
    died_early: dict[str, int] = field(default_factory=dict)  # exited before the stop
    snapshots: list[dict[str, Any]] = field(default_factory=list)  # the monitor's, on host C
    problems: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    namespaces_left: list[str] = field(default_factory=list)


def _snapshots(text: str) -> list[dict[str, Any]]:
    out = []
    for line in text.splitlines():
        with contextlib.suppress(ValueError):
            s = json.loads(line)
            if isinstance(s, dict) and s.get("schema") == "goalswap.monitor/1":
                out.append(s)
    return out


def _mission_t(text: str) -> float:
    """Mission time in the monitor's last complete snapshot (-1 if none or not started)."""
    for line in reversed(text.splitlines()[-5:]):
        snaps = _snapshots(line)
        if snaps:
            t = (snaps[0].get("mission") or {}).get("t_s")
            return float(t) if isinstance(t, (int, float)) else -1.0
    return -1.0


def recipe(scenario: str, swarm: str, lan: Lan, split: Mapping[str, Sequence[int]],
           mission_s: float, recording: Path) -> list[tuple[str, str, list[str]]]:
    """The docs' commands, in start order: (process name, host name, goalswap argv). Host
    "A" runs the router others connect to, the plant, the leader and the recorder; every
    other host a router connected to A's; the last host the monitor; followers as ``split``.
    """
    a = lan.hosts["A"]
    ep = f"tcp/{a.addr}:{ROUTER_PORT}"
    sw = ("--swarm", swarm)
    cmds: list[tuple[str, str, list[str]]] = [
        ("router@A", "A", ["router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}"])]
    cmds += [(f"router@{h}", h, ["router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}",
                                  "--connect", ep]) for h in lan.hosts if h != "A"]
    cmds += [("plant", "A", ["plant", scenario, "--host", "0.0.0.0", "--truth", swarm]),
             ("recorder", "A", ["record", "--out", str(recording), *sw, "--scenario", scenario]),
             ("leader", "A", ["leader", scenario, *sw, "--duration", f"{mission_s:g}"])]
    for h, ids in split.items():
        for i in ids:
            link = ([] if h == "A" else
                    ["--mavlink", f"udpout:{a.addr}:{OFFBOARD_PORT + i - 1}"])
            cmds.append((f"agent{i}", h, ["agent", scenario, "--id", str(i), *sw, *link]))
    last = list(lan.hosts)[-1]
    cmds.append(("monitor", last, ["monitor", *sw, "--scenario", scenario, "--json",
                                   "--interval", "0.5"]))
    return cmds


def fly_multihost(scenario: str, run_dir: Path, split: Mapping[str, Sequence[int]],
                  mission_s: float = 10.0, start_timeout_s: float = 60.0,
                  hosts: Sequence[str] = ("A", "B", "C")) -> MultihostRun:
    """Fly ``scenario`` with the followers split over hosts as ``split`` ({"A": (1, 2), "B":
    (3, 4, 5)}), ``mission_s`` of mission time (the leader's ``--duration``), then stop
    everything in order and remove the namespaces (also on failure or interruption)."""
    t0 = time.monotonic()
    run_dir = Path(run_dir)
    swarm = "multihost"
    run = MultihostRun({}, {i: h for h, ids in split.items() for i in ids}, run_dir,
                       run_dir / "recording.mcap")
    lan = Lan(hosts)
    procs = HostProcs(run_dir / "logs")
    try:
        lan.build()
        run.hosts = dict(lan.hosts)
        _start_all(procs, lan, recipe(scenario, swarm, lan, split, mission_s, run.recording),
                   run)
        _watch_flight(procs, run, mission_s, start_timeout_s)
    except (RuntimeError, TimeoutError) as exc:
        run.problems.append(str(exc))
    finally:
        try:
            agents = [n for n in procs.names() if n.startswith("agent")]
            run.codes = procs.stop([["monitor"], agents, ["leader"], ["recorder"], ["plant"],
                                    [f"router@{h}" for h in reversed(hosts)]])
        finally:
            lan.teardown()
    run.snapshots = _snapshots(procs.log("monitor"))
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    run.namespaces_left = [ns for ns in [lan.switch, *(h.ns for h in run.hosts.values())]
                           if ns in listed.split()]
    run.wall_s = time.monotonic() - t0
    return run


def _start_all(procs: HostProcs, lan: Lan, cmds: list[tuple[str, str, list[str]]],
               run: MultihostRun) -> None:
    for name, h, argv in cmds:
        run.commands[name] = (h, argv)
        procs.start(name, lan.hosts[h], *argv)
        if name.startswith("router@"):  # the others connect to it: it listens first
            wait_listening(lan.hosts[h].ns, "127.0.0.1", ROUTER_PORT)


def _watch_flight(procs: HostProcs, run: MultihostRun, mission_s: float,
                  start_timeout_s: float) -> None:
    """Until the leader ends the mission (it exits 0 after ``mission_s``), following the
    monitor's snapshots; a process that dies meanwhile is recorded and ends the watch."""
    deadline = time.monotonic() + start_timeout_s
    started = False
    while True:
        if dead := {n: rc for n, rc in procs.dead().items() if n != "leader" or rc != 0}:
            run.died_early = dead
            raise RuntimeError(f"processes exited before the stop: {dead}")
        if procs.dead().get("leader") == 0:
            return
        if not started and _mission_t(procs.log("monitor")) > 0:
            started = True
            deadline = time.monotonic() + mission_s + 30.0
        if time.monotonic() > deadline:
            raise TimeoutError("the mission did not " + (
                f"end within {mission_s:g} s + 30 s" if started else
                f"start within {start_timeout_s:g} s (the monitor on the last host saw no "
                "running leader)"))
        time.sleep(0.25)


def _pct(xs: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs, dtype=float), q)) if len(xs) else float("nan")


def figures(run: MultihostRun, scenario: str) -> dict[str, Any]:
    """The run's figures from its recording (host A's recorder) and the monitor's snapshots
    (the last host): exchanges (all, and those whose two agents are on different hosts),
    ∫V dt, ∫Σ‖δ‖² dt, the final ‖δ_i‖, and the estimate latency by the sender's host.

    Estimate latency = the recorder's receive time - the estimate's publish time (its stamp
    minus one control period: agent/runtime/main.py publishes at stamp - h), over the
    mission; the recorder polls its subscribers every 10 ms, which adds 0..10 ms to every
    sample alike, so the difference between hosts is what the link (and the second router)
    costs. ``agent_lat_p50_ms``: each host's agents' own figure (telemetry ``lat_p50_ms``,
    every neighbour pooled), median over the mission."""
    sc = load_scenario(scenario)
    rec = load_recording(run.recording)
    res = field_run(rec, sc)
    swaps: list[dict[str, Any]] = []
    for s in res.swaps:
        pair = [int(a) for a in s["agents"]]
        swaps.append({"t": round(float(s["t"]), 3), "agents": pair,
                      "hosts": [run.host_of.get(a, "?") for a in pair]})
    period_ms = 1e3 / sc.control.rate_hz
    ld = rec.leader
    lo_ns, hi_ns = ((int(ld.rx_ns[ld.running][0]), int(ld.rx_ns[ld.running][-1]))
                    if ld is not None and ld.running.any() else (0, 2**63 - 1))
    lat: dict[str, list[float]] = {h: [] for h in run.hosts}
    for agent, es in rec.estimates.items():
        inside = (es.rx_ns >= lo_ns) & (es.rx_ns <= hi_ns)
        ms = es.rx_ns[inside] / 1e6 - es.stamp_s[inside] * 1e3 + period_ms
        lat.setdefault(run.host_of.get(agent, "?"), []).extend(ms.tolist())
    tel: dict[str, list[float]] = {}
    for rx, t in rec.telemetry:
        if lo_ns <= rx <= hi_ns and t.lat_p50_ms >= 0:
            tel.setdefault(run.host_of.get(t.agent, "?"), []).append(t.lat_p50_ms)
    running = [s for s in run.snapshots if (s.get("mission") or {}).get("leader") == "running"]
    return {
        "swaps": swaps, "n_swaps": len(swaps),
        "n_cross_host": sum(s["hosts"][0] != s["hosts"][1] for s in swaps),
        "integral_v": res.integral_v, "integral_sum_delta_sq": res.integral_sum_delta_sq,
        "final_delta_m": res.final_delta, "final_slot_of": res.final_slot_of,
        "est_latency_ms": {h: {"n": len(v), "p50": _pct(v, 50), "p99": _pct(v, 99)}
                           for h, v in lat.items() if v},
        "agent_lat_p50_ms": {h: _pct(v, 50) for h, v in tel.items()},
        "monitor": {"host": run.commands.get("monitor", ("?", []))[0],
                    "snapshots": len(run.snapshots), "running": len(running),
                    "max_seen": max((int(s.get("seen") or 0) for s in running), default=0),
                    "max_alive": max((int(s.get("alive") or 0) for s in running), default=0),
                    "last": running[-1] if running else None},
    }
