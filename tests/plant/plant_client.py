"""A pymavlink client for the plant tests: every wait is bounded by a deadline."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported anywhere
from pymavlink import mavutil  # noqa: E402

NAN = math.nan


class Client:
    """A MAVLink client that listens where the plant sends (udpin on the remote port),
    the way MAVSDK/MAVProxy connect to PX4 SITL."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190,
                 host: str = "127.0.0.1", signing_key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:{host}:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.mav = self.conn.mav

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout_s: float = 0.05) -> Any:
        return self.conn.recv_match(blocking=True, timeout=timeout_s)

    def wait(self, mtype: str | list[str], cond: Callable[[Any], bool] = lambda m: True,
             timeout_s: float = 3.0, sysid: int | None = None) -> Any:
        """First message of ``mtype`` (from ``sysid`` if given) with ``cond(msg)``; raise
        AssertionError after ``timeout_s``."""
        types = [mtype] if isinstance(mtype, str) else mtype
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True,
                                     timeout=max(0.01, deadline - time.monotonic()))
            if m is None:
                continue
            if sysid is not None and m.get_srcSystem() != sysid:
                continue
            if cond(m):
                return m
        raise AssertionError(f"no {types} satisfying the condition within {timeout_s} s")

    def drain(self) -> None:
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def command(self, command: int, *params: float, target: int = 1, target_comp: int = 1,
                timeout_s: float = 2.0) -> int:
        """COMMAND_LONG, returns the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target, target_comp, command, 0, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s, sysid=target)
        return int(ack.result)

    def accel(self, north: float, east: float, down: float, target: int = 1,
              type_mask: int = 0x0C3F) -> None:
        self.mav.set_position_target_local_ned_send(0, target, 1, 1, type_mask, 0, 0, 0, 0, 0,
                                                    0, north, east, down, 0, 0)

    def position(self, north: float, east: float, down: float, target: int = 1) -> None:
        self.mav.set_position_target_local_ned_send(0, target, 1, 1, 0x0DF8, north, east,
                                                    down, 0, 0, 0, 0, 0, 0, 0, 0)

    def velocity(self, north: float, east: float, down: float, target: int = 1) -> None:
        self.mav.set_position_target_local_ned_send(0, target, 1, 1, 0x0DC7, 0, 0, 0, north,
                                                    east, down, 0, 0, 0, 0, 0)

    def stream_until(self, send: Callable[[], None], cond: Callable[[], bool],
                     timeout_s: float, period_s: float = 0.05) -> None:
        """Call ``send`` every ``period_s`` (pumping received messages) until ``cond()``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            send()
            end = time.monotonic() + period_s
            while time.monotonic() < end:
                self.recv(timeout_s=max(0.001, end - time.monotonic()))
            if cond():
                return
        raise AssertionError(f"condition not reached within {timeout_s} s")


def poll(cond: Callable[[], bool], timeout_s: float, what: str, step_s: float = 0.01) -> None:
    """Wait for ``cond()`` with a deadline (no fixed sleeps)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(step_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
