"""Opening zenoh sessions the same way in every goalswap process (agent, leader, router,
monitor, recorder). Multicast scouting is off (it does not cross docker networks or
routed subnets): endpoints are always explicit."""

from __future__ import annotations

import json
import logging
import os
import re
import socket
import sys
import threading
from collections.abc import Sequence

import zenoh

from gscommon.errors import GoalswapError

__all__ = ["DEFAULT_ROUTER", "ZenohError", "close_or_exit", "open_session", "tcp_unreachable"]

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class ZenohError(GoalswapError):
    pass


def close_or_exit(session: zenoh.Session, who: str, timeout_s: float = 5.0,
                  code: int = 0) -> None:
    """``session.close()``, bounded: zenoh's close can hang (a router's, under SIGTERM).
    Closed in a daemon thread; if it has not returned after ``timeout_s`` the process says
    so on stderr and ends with ``code`` through ``os._exit``, so a supervisor waiting on it
    gets its exit status instead of having to SIGKILL it (everything of ours is flushed by
    then)."""
    done = threading.Event()

    def run() -> None:
        try:
            session.close()
        except Exception as exc:  # noqa: BLE001 - reported, the process is ending anyway
            print(f"{who}: zenoh session close failed: {exc}", file=sys.stderr, flush=True)
        done.set()

    threading.Thread(target=run, name="zenoh-close", daemon=True).start()
    if not done.wait(timeout_s):
        print(f"{who}: zenoh session close did not return within {timeout_s:g} s; exiting",
              file=sys.stderr, flush=True)
        sys.stdout.flush()
        logging.shutdown()
        os._exit(code)


def _endpoints(items: Sequence[str], what: str) -> str:
    for it in items:
        if not isinstance(it, str) or "/" not in it or any(c in it for c in "\"'\\ "):
            raise ZenohError(f"{what} endpoint {it!r}: expected e.g. tcp/127.0.0.1:7447")
    return json.dumps(list(items))


def open_session(mode: str = "client", connect: Sequence[str] = (DEFAULT_ROUTER,),
                 listen: Sequence[str] = (), timeout_ms: int = 5000,
                 lease_ms: int | None = None) -> zenoh.Session:
    """A zenoh session in ``mode`` (client | peer | router). A client with no reachable router
    fails after ``timeout_ms`` with a :class:`ZenohError` naming the endpoints. ``lease_ms``:
    the lease this session announces (zenoh's default 10 s): the other end of a link drops
    it, with its subscriptions and liveliness tokens, after that long without a message
    (keep-alives go every lease / 4 from zenoh's own threads)."""
    if mode not in ("client", "peer", "router"):
        raise ZenohError(f"zenoh mode {mode!r}: expected client, peer or router")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", _endpoints(connect, "connect"))
    conf.insert_json5("listen/endpoints", _endpoints(listen, "listen"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if mode == "client":
        conf.insert_json5("connect/timeout_ms", str(timeout_ms))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    try:
        return zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError, a plain Exception subclass
        where = ", ".join(connect) if mode == "client" else ", ".join(listen) or "(none)"
        raise ZenohError(f"cannot open a zenoh {mode} session ({where}): {_reason(exc)}"
                         + (_probe(connect) if mode == "client" else "")) from None


def _reason(exc: Exception) -> str:
    """zenoh's message without the Rust source locations it appends (" at /root/...")."""
    text = " ".join(str(exc).split())
    return re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", text).strip() or type(exc).__name__


def tcp_unreachable(endpoints: Sequence[str], timeout_s: float = 0.5) -> str:
    """Why none of the tcp endpoints accepts a connection ('' if one does, or if an endpoint
    is not plain tcp): says 'nothing runs there' at once instead of after zenoh's timeout."""
    reasons = []
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if proto != "tcp" or not port.isdigit():
            return ""
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
                return ""
        except OSError as exc:
            reasons.append(f"{addr}: {exc.strerror or exc}")
    return "; ".join(reasons)


def _probe(endpoints: Sequence[str]) -> str:
    refused = tcp_unreachable(endpoints)
    if not refused:
        return ""
    return (f"; nothing answers at {refused} - is `goalswap router` running there? "
            "(or pass --zenoh tcp/HOST:PORT)")
