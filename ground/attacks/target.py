"""The swarm under attack and the attacker's means: zenoh sessions (with no credentials, or
with one role's credentials from a secure profile: the insider) and plain UDP sockets that
speak unsigned MAVLink 2 to a vehicle's or an agent's port.

Credentials come from the profile directory of docs/deployment.md "Security"
(``gscommon.secure.load_profile``); a secured endpoint is ``tls/HOST:PORT``.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gscommon.errors import GoalswapError
from gscommon.keys import Keys
from gscommon.scenario import Scenario

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["AttackError", "CannotConnect", "Target", "mav_sender", "open_as"]

CONNECT_TIMEOUT_MS = 2000  # an attacker's session: fail fast (a denied client retries)
GCS_SYSID, GCS_COMPID = 255, 190  # what a ground station uses (QGroundControl's ids)


class AttackError(GoalswapError):
    """An attack could not be carried out (no target state to forge from, bad target)."""


class CannotConnect(AttackError):
    """The attacker's zenoh session was refused (what a secured router does to a client
    without valid credentials)."""


@dataclass
class Target:
    """One swarm: its router endpoint, key space and scenario; the vehicles' UDP port
    offset (None: unknown, the MAVLink rows are not run) and whether their GCS links are
    up; the secure profile directory (None: an insecure swarm); ``kill``: stop a process
    of the swarm by name (``leader``), only when the replay started the swarm itself."""

    endpoint: str
    keys: Keys
    sc: Scenario
    udp_offset: int | None = None
    gcs: bool = False
    profile_dir: Path | None = None
    kill: Callable[[str], float] | None = None

    @property
    def secure(self) -> bool:
        return self.profile_dir is not None

    def creds(self, role: str | None) -> Any:
        """The ``RoleCreds`` of ``role`` in the profile (None: no credentials)."""
        if role is None:
            return None
        if self.profile_dir is None:
            raise AttackError(f"credentials of {role!r} asked for, but the swarm has no "
                              "secure profile")
        try:
            from gscommon.secure import load_profile  # type: ignore[import-not-found,unused-ignore]
        except ImportError:
            raise AttackError("gscommon.secure (the secure profile API) is not on this "
                              "branch") from None
        return load_profile(self.profile_dir).role(role)

    def session(self, role: str | None) -> Any:
        """A zenoh client session as ``role`` (None: no credentials), or
        :class:`CannotConnect`."""
        from agent.runtime.zsession import open_session

        creds = self.creds(role)
        kw: dict[str, Any] = {} if creds is None else {"creds": creds}
        try:
            session = open_session("client", [self.endpoint], timeout_ms=CONNECT_TIMEOUT_MS,
                                   **kw)
        except TypeError as exc:  # open_session without creds= (the profile API missing)
            raise AttackError(f"open_session takes no credentials on this branch: {exc}"
                              ) from None
        except Exception as exc:  # noqa: BLE001 - ZenohError, or zenoh's own
            raise CannotConnect(str(exc)[:200]) from None
        return session

    # ------------------------------------------------------------------ MAVLink ports
    def _port(self, base: int, vehicle: int) -> int:
        if self.udp_offset is None:
            raise AttackError("the vehicles' UDP port offset is unknown")
        return base + self.udp_offset + vehicle - 1

    def offboard_port(self, vehicle: int) -> int:
        """The plant's offboard (API) link of ``vehicle``: PX4 SITL's 14580 + i."""
        return self._port(14580, vehicle)

    def gcs_port(self, vehicle: int) -> int:
        """The plant's GCS link of ``vehicle``: 18570 + i."""
        if not self.gcs:
            raise AttackError("the vehicles have no GCS links in this run")
        return self._port(18570, vehicle)

    def agent_port(self, agent: int) -> int:
        """The agent's own MAVLink port (it listens, udpin): 14540 + i."""
        return self._port(14540, agent)


@contextlib.contextmanager
def open_as(target: Target, role: str | None) -> Iterator[Any]:
    """``with open_as(t, role) as session``: closed whatever happens."""
    s = target.session(role)
    try:
        yield s
    finally:
        with contextlib.suppress(Exception):
            s.close()


class MavSender:
    """An unsigned MAVLink 2 sender on its own UDP socket (another local process)."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def send(self, msg: Any, port: int) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    def acks(self, wait_s: float) -> list[tuple[int, int]]:
        """(command, result) of the COMMAND_ACKs that reach this socket within ``wait_s``."""
        out: list[tuple[int, int]] = []
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                time.sleep(0.01)
                continue
            with contextlib.suppress(Exception):
                for m in self.parser.parse_buffer(data) or []:
                    if m.get_type() == "COMMAND_ACK":
                        out.append((int(m.command), int(m.result)))
        return out

    def close(self) -> None:
        self.sock.close()


@contextlib.contextmanager
def mav_sender(sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> Iterator[MavSender]:
    s = MavSender(sysid, compid)
    try:
        yield s
    finally:
        s.close()
