"""A network partition that heals: two network namespaces, one zenoh router each, joined by
a veth pair whose link the case sets down and up again (root only; ``ip netns`` /
``ip link``, no netem).

Topology (addresses from a /16 chosen per run, interface names unique per run)::

    root namespace: plant, leader, recorder, the MAVLink relay
       | veth rA (10.x.2.1 - 10.x.2.2)         | veth rB (10.x.3.1 - 10.x.3.2)
    namespace A: router A, followers 1, 2      namespace B: router B, followers 3, 4, 5
       +------------ veth AB (10.x.1.1 - 10.x.1.2): router B connects to router A -----+

The leader, the recorder and the plant's truth publisher are clients of router A, so while
the AB link is down side B hears neither side A nor the leader; MAVLink keeps working on
both sides through the root namespace: the plant sends each vehicle's datagrams to
127.0.0.1 as always, and :class:`UdpRelay` forwards them over rA/rB to the follower (which
binds its namespace's address) and the answers back, so the plant sees the usual ports.

Everything is torn down in ``__exit__`` — processes first (SIGTERM, then SIGKILL), then the
namespaces (deleting a namespace deletes its veth ends) — even when the case fails.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ground.launch.netns_hosts import ip as _ip
from ground.launch.netns_hosts import netns_unavailable, wait_listening
from ground.launch.processes import free_tcp_port, free_udp_offset
from gscommon.errors import GoalswapError

if TYPE_CHECKING:
    from ground.faults.harness import CaseResult
    from ground.faults.invariants import Fault, Timeline

__all__ = ["Partition", "UdpRelay", "netns_unavailable", "rejoined", "run_partition_case"]


class UdpRelay:
    """Forwards vehicle datagrams between the plant's 127.0.0.1 ports and followers in other
    namespaces: ``links``: (local port the follower would bind, the plant's port for that
    vehicle, the root-side address of the follower's namespace, the follower's address)."""

    def __init__(self, links: Sequence[tuple[int, int, str, str]]) -> None:
        self.sel = selectors.DefaultSelector()
        self._socks: list[socket.socket] = []
        for port, plant_port, root_addr, agent_addr in links:
            near = self._sock(("127.0.0.1", port))
            far = self._sock((root_addr, 0))
            self.sel.register(near, selectors.EVENT_READ, (far, (agent_addr, port)))
            self.sel.register(far, selectors.EVENT_READ, (near, ("127.0.0.1", plant_port)))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-relay", daemon=True)

    def _sock(self, addr: tuple[str, int]) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(addr)
        s.setblocking(False)
        self._socks.append(s)
        return s

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self.sel.select(0.1):
                src: socket.socket = key.fileobj  # type: ignore[assignment]
                out, dest = key.data
                for _ in range(64):
                    try:
                        data = src.recv(65536)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    with contextlib.suppress(OSError):
                        out.sendto(data, dest)

    def __enter__(self) -> UdpRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for s in self._socks:
            s.close()
        self.sel.close()


class Partition:
    """The namespaces, links and processes of one partition case (see the module)."""

    def __init__(self, scenario: str, run_dir: Path, side_a: Sequence[int],
                 side_b: Sequence[int], agent_args: Sequence[str] = ()) -> None:
        self.scenario, self.run_dir = scenario, Path(run_dir)
        self.side_a, self.side_b = tuple(side_a), tuple(side_b)
        self.agent_args = tuple(agent_args)
        tag = os.getpid() % 100_000
        self.ns_a, self.ns_b = f"gsfa{tag}", f"gsfb{tag}"
        self.net = f"10.{100 + tag % 150}"
        self.addr = {"ab_a": f"{self.net}.1.1", "ab_b": f"{self.net}.1.2",
                     "ra_root": f"{self.net}.2.1", "ra_ns": f"{self.net}.2.2",
                     "rb_root": f"{self.net}.3.1", "rb_ns": f"{self.net}.3.2"}
        self.ifs = {"ab_a": f"gab{tag}", "ab_b": f"gba{tag}", "ra_root": f"gra{tag}",
                    "ra_ns": f"gar{tag}", "rb_root": f"grb{tag}", "rb_ns": f"gbr{tag}"}
        self.port_a, self.port_b = free_tcp_port(), free_tcp_port()
        n = len(self.side_a) + len(self.side_b)
        self.offset = free_udp_offset(n, gcs=False)
        self.swarm = f"part{self.port_a}"
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.relay: UdpRelay | None = None
        self._made: list[str] = []
        self._root_links: list[str] = []

    # ------------------------------------------------------------------ network
    def build(self) -> None:
        a, i = self.addr, self.ifs
        for ns in (self.ns_a, self.ns_b):
            _ip("netns", "add", ns)
            self._made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("link", "add", i["ab_a"], "netns", self.ns_a, "type", "veth", "peer", "name",
            i["ab_b"], "netns", self.ns_b)
        for root_end, ns_end, ns in (("ra_root", "ra_ns", self.ns_a),
                                     ("rb_root", "rb_ns", self.ns_b)):
            _ip("link", "add", i[root_end], "type", "veth", "peer", "name", i[ns_end],
                "netns", ns)
            self._root_links.append(i[root_end])
            _ip("addr", "add", f"{a[root_end]}/24", "dev", i[root_end])
            _ip("link", "set", i[root_end], "up")
            _ip("-n", ns, "addr", "add", f"{a[ns_end]}/24", "dev", i[ns_end])
            _ip("-n", ns, "link", "set", i[ns_end], "up")
        _ip("-n", self.ns_a, "addr", "add", f"{a['ab_a']}/24", "dev", i["ab_a"])
        _ip("-n", self.ns_b, "addr", "add", f"{a['ab_b']}/24", "dev", i["ab_b"])
        _ip("-n", self.ns_a, "link", "set", i["ab_a"], "up")
        _ip("-n", self.ns_b, "link", "set", i["ab_b"], "up")

    def link(self, up: bool) -> None:
        """Set the inter-router link (both ends) up or down."""
        state = "up" if up else "down"
        _ip("-n", self.ns_a, "link", "set", self.ifs["ab_a"], state)
        _ip("-n", self.ns_b, "link", "set", self.ifs["ab_b"], state)

    # ------------------------------------------------------------------ processes
    def _start(self, name: str, ns: str | None, *args: str) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.run_dir / f"{name}.log", "wb")  # noqa: SIM115 - the child owns it
        cmd = [sys.executable, "-m", "ground.cli", *args]
        if ns is not None:
            cmd = ["ip", "netns", "exec", ns, *cmd]
        self.procs[name] = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        log.close()

    def _wait_port(self, ns: str, host: str, port: int, timeout_s: float = 15.0) -> None:
        try:
            wait_listening(ns, host, port, timeout_s)
        except RuntimeError:
            raise RuntimeError(f"router in {ns} did not listen on {host}:{port}") from None

    def start(self, mission_s: float, recording: Path) -> None:
        """Routers, relay, plant, recorder, leader, then the followers on both sides."""
        a = self.addr
        ep_a = f"tcp/{a['ra_ns']}:{self.port_a}"  # router A as the root namespace reaches it
        self._start("routerA", self.ns_a, "router", "--listen", f"tcp/0.0.0.0:{self.port_a}")
        self._wait_port(self.ns_a, "127.0.0.1", self.port_a)
        self._start("routerB", self.ns_b, "router", "--listen", f"tcp/0.0.0.0:{self.port_b}",
                    "--connect", f"tcp/{a['ab_a']}:{self.port_a}")
        self._wait_port(self.ns_b, "127.0.0.1", self.port_b)
        links = []
        for i in (*self.side_a, *self.side_b):
            root, ns_addr = (("ra_root", "ra_ns") if i in self.side_a else
                             ("rb_root", "rb_ns"))
            port = 14540 + self.offset + i - 1
            links.append((port, 14580 + self.offset + i - 1, a[root], a[ns_addr]))
        self.relay = UdpRelay(links).__enter__()
        s = self.scenario
        self._start("plant", None, "plant", s, "--port-offset", str(self.offset), "--no-gcs",
                    "--truth", self.swarm, "--zenoh-connect", ep_a)
        self._start("recorder", None, "record", "--out", str(recording), "--swarm",
                    self.swarm, "--zenoh", ep_a, "--scenario", s, "--duration",
                    f"{mission_s + 30:g}")
        self._start("leader", None, "leader", s, "--swarm", self.swarm, "--zenoh", ep_a)
        for i in (*self.side_a, *self.side_b):
            ns, host, port = ((self.ns_a, a["ra_ns"], self.port_a) if i in self.side_a
                              else (self.ns_b, a["rb_ns"], self.port_b))
            self._start(f"agent{i}", ns, "agent", s, "--id", str(i), "--swarm", self.swarm,
                        "--zenoh", f"tcp/127.0.0.1:{port}", "--mavlink",
                        f"udpin:{host}:{14540 + self.offset + i - 1}", *self.agent_args)

    def dead(self) -> dict[str, int]:
        return {n: rc for n, p in self.procs.items() if (rc := p.poll()) is not None}

    def stop(self) -> dict[str, int | None]:
        """Followers, then leader and recorder, plant, routers (SIGTERM; SIGKILL after 8 s)."""
        codes: dict[str, int | None] = {}
        groups = ([n for n in self.procs if n.startswith("agent")], ["leader", "recorder"],
                  ["plant"], ["routerB", "routerA"])
        for group in groups:
            for n in group:
                p = self.procs.get(n)
                if p is not None and p.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(p.pid, signal.SIGTERM)
            deadline = time.monotonic() + 8.0
            for n in group:
                p = self.procs.get(n)
                if p is None:
                    continue
                try:
                    codes[n] = p.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)
                    codes[n] = None
        return codes

    # ------------------------------------------------------------------ lifetime
    def __enter__(self) -> Partition:
        try:
            self.build()
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.teardown()

    def teardown(self) -> None:
        try:
            self.stop()
        finally:
            if self.relay is not None:
                self.relay.__exit__()
                self.relay = None
            for ns in self._made:
                subprocess.run(["ip", "netns", "del", ns], capture_output=True)
            for dev in self._root_links:  # normally gone with its peer's namespace
                subprocess.run(["ip", "link", "del", dev], capture_output=True)
            self._made, self._root_links = [], []


PARTITION_AT_S = 3.0
# longer than the 2 s lease the routers announce each other (agent/runtime/router.py; the
# agents' and the leader's sessions announce 2 s to their own router too): past it each side
# drops the other's liveliness tokens (and side B the leader's), a real partition, not a few
# late samples
PARTITION_DOWN_S = 5.0
PARTITION_AFTER_S = 10.0  # flown after healing: settle time + reconvergence (both sides drift apart
# while split: side A has no leader-linked slot after the first exchanges, side B no leader)


def rejoined(tl: Timeline, fault: Fault, far_side: Sequence[int]) -> Fault:
    """``fault`` ending when the two sides hear each other again rather than at link-up:
    the first telemetry sample of a ``far_side`` agent the recorder (a client of router A)
    receives after the link came up. The routers reconnect only after their own retry
    (measured: 1.6 s after link-up), and the protocol's settle time (ack timeout + lock
    TTL) counts from when its messages can cross again: a claim made on each side while
    split cannot be resolved before. Without such a sample (the sides never reconnected)
    the fault ends at link-up, and the checks say what that left."""
    firsts = [c.t_s for a in far_side for c in tl.claims.get(a, ()) if c.t_s > fault.t1_s]
    if not firsts:
        return fault
    back = min(firsts)
    return dataclasses.replace(fault, t1_s=back, name=f"{fault.name}, sides rejoined "
                                                     f"{back - fault.t1_s:.2f} s after link-up")


def run_partition_case(work_dir: Path, scenario: str, side_a: Sequence[int] = (1, 2),
                       side_b: Sequence[int] = (3, 4, 5), at_s: float = PARTITION_AT_S,
                       down_s: float = PARTITION_DOWN_S,
                       after_s: float = PARTITION_AFTER_S) -> CaseResult:
    """Fly ``scenario`` split over two namespaces, set the link between the routers down at
    mission time ``at_s`` for ``down_s``, fly ``after_s`` more and judge the recording.

    The followers run with ``--leader-loss-action none``: side B loses the leader with the
    link, and the default leader-loss hold would keep it held after healing (by design:
    ``resume`` is the operator's), which would hide what the partition did to the slots."""
    from ground.faults.harness import (
        CaseResult,
        CaseSpec,
        HarnessError,
        SwarmTap,
        on_recording_clock,
        params_for,
    )
    from ground.faults.invariants import Fault, check, timeline_from_recording
    from ground.recording.reader import load_recording
    from gscommon.keys import Keys
    from gscommon.scenario import load_scenario

    t_wall = time.monotonic()
    run_dir = Path(work_dir) / "partition"
    duration = at_s + down_s + after_s
    spec = CaseSpec("partition", lambda run: Fault("partition", 0, 0), duration_s=duration,
                    agent_args=("--leader-loss-action", "none"), check_status=False)
    sc = load_scenario(scenario)
    problems: list[str] = []
    fault: Fault | None = None
    rec_path = run_dir / "recording.mcap"
    with Partition(scenario, run_dir, side_a, side_b, spec.agent_args) as part:
        tap = SwarmTap(f"tcp/{part.addr['ra_ns']}:{part.port_a}", Keys(part.swarm))
        try:
            part.start(duration, rec_path)
            tap.connect()
            tap.wait_mission(0.0, timeout_s=60.0)
            t0 = tap.wait_mission(at_s)
            part.link(False)
            tap.wait_mission(t0 + down_s)
            part.link(True)
            t1 = tap.mission_t()
            fault = Fault(f"partition {list(side_a)} | {list(side_b)} for {down_s:g} s",
                          t0, t1, (), end_s=duration - 0.2)
            tap.wait_mission(duration)
            if dead := part.dead():
                problems.append(f"processes died: {dead}")
        except (HarnessError, RuntimeError) as exc:
            problems.append(f"harness: {exc}")
        finally:
            tap.close()
    verdict = None
    if fault is not None:
        try:
            rec = load_recording(rec_path)
            tl = timeline_from_recording(rec, sc)
            verdict = check(tl, rejoined(tl, on_recording_clock(fault, tap.seen.offset_s, rec),
                                         side_b),
                            params_for(sc, {}))
            problems += verdict.problems
        except (OSError, ValueError, GoalswapError) as exc:
            problems.append(f"recording: {exc}")
    return CaseResult(spec, verdict, None, None, problems, time.monotonic() - t_wall, run_dir,
                      os.getloadavg()[0])
