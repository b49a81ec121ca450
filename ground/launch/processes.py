"""Start a local multi-process swarm: router, plant, leader and one process per follower,
each a real OS process with its own log; stop them all (SIGTERM, then SIGKILL after a
deadline) so that no child and no port is left behind.

Used by the integration tests and the benchmarks; ports are chosen free so that several
swarms (and a PX4 SITL) can share a machine.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Procs", "SwarmPorts", "free_tcp_port", "free_udp_offset", "port_bound",
           "port_owners", "start_swarm", "udp_range_free", "wait_for"]


try:  # resolved in the parent: between fork and exec the child only makes the call
    _PRCTL = ctypes.CDLL(None).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):
    _PRCTL = None


def _child_setup() -> None:
    """Runs in the child between fork and exec (Linux): SIGTERM when the parent dies, so a
    killed launcher leaves no orphan flying. (The child also gets its own session, so a
    Ctrl-C in the terminal reaches only the parent, which stops the children in order.)"""
    if _PRCTL is not None:
        _PRCTL(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


def port_bound(port: int, udp: bool = False) -> bool:
    """True if a process on this machine still holds 127.0.0.1:port (for TCP: a listener
    or a live connection; connections in TIME_WAIT do not count, a server binding with
    SO_REUSEADDR as zenoh does takes the port despite them)."""
    kind = socket.SOCK_DGRAM if udp else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        if not udp:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _socket_inodes(ports: set[int], udp: bool, proc: Path) -> dict[str, int]:
    """socket inode -> local port, for the sockets on ``ports`` in /proc/net/{tcp,udp}[6]
    (TCP: listening or connected, not TIME_WAIT, whose inode is 0)."""
    out: dict[str, int] = {}
    for table in (("udp", "udp6") if udp else ("tcp", "tcp6")):
        try:
            lines = (proc / "net" / table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 10:
                continue
            try:
                port = int(cols[1].rsplit(":", 1)[1], 16)
            except (IndexError, ValueError):
                continue
            if port in ports and cols[9] != "0":
                out[cols[9]] = port
    return out


def port_owners(ports: Sequence[tuple[int, bool]], proc: Path = Path("/proc"),
                ) -> dict[int, tuple[int, str]]:
    """Which processes hold these ports (``(port, udp)`` pairs): port -> (pid, command
    line), from /proc (Linux; the processes this user may look into). A port whose holder
    cannot be seen is left out."""
    inodes: dict[str, int] = {}
    for udp in (False, True):
        want = {p for p, u in ports if u == udp}
        if want:
            inodes.update(_socket_inodes(want, udp, proc))
    found: dict[int, tuple[int, str]] = {}
    if not inodes:
        return found
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:[") and (port := inodes.get(link[8:-1])) is not None:
                if port not in found:
                    try:
                        raw = (entry / "cmdline").read_bytes()
                    except OSError:
                        raw = b""
                    cmd = raw.replace(b"\0", b" ").decode(errors="replace").strip()
                    found[port] = (int(entry.name), cmd or "?")
    return found


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def udp_range_free(offset: int, n: int, gcs: bool = False) -> bool:
    """The PX4 SITL ports 14540+o+i, 14580+o+i (and 18570+o+i with ``gcs``) are free for
    i < n."""
    bases = (14540, 14580, 18570) if gcs else (14540, 14580)
    return not any(port_bound(b + offset + i, udp=True) for b in bases for i in range(n))


def free_udp_offset(n: int, gcs: bool = False) -> int:
    """An offset o >= 20000 with :func:`udp_range_free` (o, n, gcs)."""
    for attempt in range(400):
        off = 20000 + (os.getpid() * 37 + attempt * 211) % 20000
        if 18570 + off + n < 65000 and udp_range_free(off, n, gcs):
            return off
    raise RuntimeError("no free UDP port range for the vehicles")


class Procs:
    """Child processes with one log file each."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, *args: str, prefix: Sequence[str] = ()) -> subprocess.Popen[bytes]:
        """``goalswap ARGS`` (``prefix`` before it: e.g. ``ip netns exec NS``)."""
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - child owns it
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # the children inherit our working directory: the paths a user typed (scenario,
        # --out) mean the same to every process of the swarm
        p = subprocess.Popen([*prefix, sys.executable, "-m", "ground.cli", *args], stdout=log,
                             stderr=subprocess.STDOUT, env=env, start_new_session=True,
                             preexec_fn=_child_setup if _PRCTL is not None else None)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def tail(self, name: str, n: int = 8) -> list[str]:
        """The last ``n`` lines of a child's log."""
        try:
            return self.log(name).splitlines()[-n:]
        except OSError:
            return []

    def dead(self) -> dict[str, int]:
        return {n: rc for n, p in self.procs.items() if (rc := p.poll()) is not None}

    def stop(self, timeout_s: float = 10.0, order: Sequence[str] = (),
             only: Sequence[str] | None = None) -> dict[str, int | None]:
        """SIGTERM the children (``order`` first; ``only`` those if given), wait, SIGKILL
        stragglers; returns exit codes (None = had to be killed)."""
        pool = [n for n in self.procs if only is None or n in only]
        names = [n for n in order if n in pool] + [n for n in pool if n not in order]
        for n in names:
            if self.procs[n].poll() is None:
                self.procs[n].send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int | None] = {}
        for n in names:
            p = self.procs[n]
            try:
                codes[n] = p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
                codes[n] = None
        return codes


@dataclass
class SwarmPorts:
    router_port: int
    udp_offset: int
    swarm: str
    endpoint: str = field(init=False)

    def __post_init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{self.router_port}"


ROUTER_PRIORITY_BOOST = 10  # nice -10 for the router's autogroup when permitted


def raise_priority(pid: int, boost: int = ROUTER_PRIORITY_BOOST) -> bool:
    """Run process ``pid`` at nice -``boost`` where the OS allows (root / CAP_SYS_NICE): its
    own nice value and, because every child has a session of its own and Linux shares CPU
    between session autogroups before nice values count, its autogroup's. Returns whether
    both took. The router forwards every sample of the swarm: starved on a saturated
    2-core machine, it queued them for up to seconds (docs/architecture-notes.md, "Swap
    commit latency at N = 14")."""
    done = True
    try:
        os.setpriority(os.PRIO_PROCESS, pid, -boost)
    except OSError:
        done = False
    autogroup = Path(f"/proc/{pid}/autogroup")
    if autogroup.exists():
        try:
            autogroup.write_text(f"{-boost}\n")
        except OSError:
            done = False
    return done


def start_swarm(procs: Procs, scenario: str, n_agents: int, ports: SwarmPorts,
                agent_args: Sequence[str] = (), plant_args: Sequence[str] = (),
                leader_args: Sequence[str] = (), router_boost: bool = True) -> None:
    """Router (with ``router_boost`` its priority raised where permitted,
    :func:`raise_priority`), plant (with ground truth), leader and ``n_agents`` followers."""
    ep = ports.endpoint
    router = procs.start("router", "router", "--listen", ep)
    if router_boost:
        raise_priority(router.pid)
    time.sleep(0.3)
    procs.start("plant", "plant", scenario, "--port-offset", str(ports.udp_offset),
                "--no-gcs", "--truth", ports.swarm, "--zenoh-connect", ep, *plant_args)
    procs.start("leader", "leader", scenario, "--swarm", ports.swarm, "--zenoh", ep,
                *leader_args)
    for i in range(1, n_agents + 1):
        procs.start(f"agent{i}", "agent", scenario, "--id", str(i), "--swarm", ports.swarm,
                    "--zenoh", ep, "--mavlink",
                    f"udpin:127.0.0.1:{14540 + ports.udp_offset + i - 1}", *agent_args)


def wait_for(cond: Callable[[], bool], timeout_s: float, what: str,
             poll_s: float = 0.2) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(poll_s)
    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
