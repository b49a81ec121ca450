"""Start real goalswap processes on loopback for integration tests (bounded in time)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_offset(n: int) -> int:
    """A port offset such that 14540+o.., 14580+o.., 18570+o.. for n vehicles are free."""
    for attempt in range(200):
        off = 20000 + (os.getpid() * 37 + attempt * 211) % 20000
        ok = True
        for base in (14540, 14580, 18570):
            for i in range(n):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    try:
                        s.bind(("127.0.0.1", base + off + i))
                    except OSError:
                        ok = False
            if not ok:
                break
        if ok and base + off + n < 65000:
            return off
    raise RuntimeError("no free UDP port range")


class Procs:
    """Child processes with logs; ``stop()`` sends SIGTERM then SIGKILL after a deadline."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed with the proc
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([sys.executable, "-m", "ground.cli", *args], cwd=ROOT, stdout=log,
                             stderr=subprocess.STDOUT, env=env)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def stop(self, timeout_s: float = 10.0) -> dict[str, int | None]:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        codes: dict[str, int | None] = {}
        for name, p in self.procs.items():
            try:
                codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
                codes[name] = None
        return codes


def wait_for(cond: Callable[[], bool], timeout_s: float, what: str,
             poll_s: float = 0.2) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
