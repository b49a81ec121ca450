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
from typing import TYPE_CHECKING

import zenoh

from gscommon.errors import GoalswapError

if TYPE_CHECKING:
    from gscommon.secure import RoleCreds

__all__ = ["DEFAULT_ROUTER", "DEFAULT_SECURE_ROUTER", "ZenohError", "close_or_exit",
           "open_session", "tcp_unreachable"]

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_SECURE_ROUTER = "tls/127.0.0.1:7447"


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


def _check_secure(mode: str, connect: Sequence[str], listen: Sequence[str],
                  creds: RoleCreds) -> None:
    """A secured session is a client of a router that enforces the access rules (or that
    router): peer-to-peer links have no one to enforce them, and every link is TLS."""
    if mode == "peer":
        raise ZenohError("--mode peer with --secure: a secured swarm's sessions are clients "
                         "of a router, which enforces the access rules (use --mode client)")
    for ep in (*connect, *listen):
        if not ep.startswith("tls/"):
            raise ZenohError(f"endpoint {ep} with --secure: a secured swarm talks TLS only "
                             f"(use tls/{ep.partition('/')[2]})")


def open_session(mode: str = "client", connect: Sequence[str] = (DEFAULT_ROUTER,),
                 listen: Sequence[str] = (), timeout_ms: int = 5000,
                 lease_ms: int | None = None,
                 creds: RoleCreds | None = None) -> zenoh.Session:
    """A zenoh session in ``mode`` (client | peer | router). A client with no reachable router
    fails after ``timeout_ms`` with a :class:`ZenohError` naming the endpoints. ``lease_ms``:
    the lease this session announces (zenoh's default 10 s): the other end of a link drops
    it, with its subscriptions and liveliness tokens, after that long without a message
    (keep-alives go every lease / 4 from zenoh's own threads). ``creds``: the role's
    credentials from a security profile (gscommon/secure.py): mutual TLS with its
    certificate, its zenoh user and password, and for a router the user dictionary and the
    access rules; every endpoint must then be ``tls/``."""
    if mode not in ("client", "peer", "router"):
        raise ZenohError(f"zenoh mode {mode!r}: expected client, peer or router")
    if creds is not None:
        _check_secure(mode, connect, listen, creds)
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", _endpoints(connect, "connect"))
    conf.insert_json5("listen/endpoints", _endpoints(listen, "listen"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if mode == "client":
        conf.insert_json5("connect/timeout_ms", str(timeout_ms))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if creds is not None:
        for key, value in creds.zenoh_inserts(mode):
            try:
                conf.insert_json5(key, value)
            except Exception as exc:  # noqa: BLE001 - zenoh's ZError
                # the value may be a password: name the key only
                raise ZenohError(f"security profile ({creds.role}): zenoh refused {key}: "
                                 f"{_reason(exc) if 'password' not in key else 'bad value'}"
                                 ) from None
    try:
        return zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError, a plain Exception subclass
        where = ", ".join(connect) if mode == "client" else ", ".join(listen) or "(none)"
        who = f" as {creds.role}" if creds is not None else ""
        raise ZenohError(f"cannot open a zenoh {mode} session{who} ({where}): {_reason(exc)}"
                         + (_probe(connect) if mode == "client" else "")
                         + (_secure_hint(connect, creds) if mode == "client" else "")
                         ) from None


def _secure_hint(endpoints: Sequence[str], creds: RoleCreds | None) -> str:
    """Why a TLS client could not open its session, found with one TLS handshake of our
    own (zenoh only says "Timeout!"): the router's certificate, ours, or the password."""
    tls = [ep for ep in endpoints if ep.startswith("tls/")]
    if not tls:
        return ""
    if creds is None:
        return "; a tls/ endpoint needs the credentials of a security profile (--secure DIR)"
    return "; " + "; ".join(f"{ep}: {tls_diagnosis(ep, creds)}" for ep in tls[:3])


def tls_diagnosis(endpoint: str, creds: RoleCreds, timeout_s: float = 1.0) -> str:
    """One TLS handshake with ``creds`` against ``endpoint`` (``tls/HOST:PORT``): what it
    says about the failure of a zenoh session there."""
    import ssl

    host, _, port = endpoint.partition("/")[2].rpartition(":")
    host = host.strip("[]")
    try:
        ctx = ssl.create_default_context(cafile=str(creds.ca_path))
        ctx.load_cert_chain(str(creds.cert_path), str(creds.key_path))
    except (OSError, ssl.SSLError) as exc:
        return f"cannot load the profile's certificate files ({exc})"
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s) as raw, \
                ctx.wrap_socket(raw, server_hostname=host) as tls:
            try:
                tls.recv(1)  # TLS 1.3: a refused client certificate shows up here
            except TimeoutError:
                pass
    except ssl.SSLCertVerificationError as exc:
        return (f"the router's certificate does not verify against {creds.ca_path} "
                f"({exc.verify_message}): is the router running another profile, or does "
                f"its certificate not name {host} (goalswap secure init --router-host)?")
    except ssl.SSLError as exc:
        return (f"the router refused this role's certificate ({exc.reason}): it was not "
                f"issued by the router's profile")
    except (OSError, ValueError) as exc:
        return f"no TLS connection ({exc})"
    return (f"TLS is accepted both ways, so the router refused user {creds.user!r} or its "
            f"password (is it in the router's profile, router/users?)")


def _reason(exc: Exception) -> str:
    """zenoh's message without the Rust source locations it appends (" at /root/...")."""
    text = " ".join(str(exc).split())
    return re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", text).strip() or type(exc).__name__


def tcp_unreachable(endpoints: Sequence[str], timeout_s: float = 0.5) -> str:
    """Why none of the tcp/tls endpoints accepts a TCP connection ('' if one does, or if an
    endpoint is neither): says 'nothing runs there' at once instead of after zenoh's
    timeout."""
    reasons = []
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if proto not in ("tcp", "tls") or not port.isdigit():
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
            "(or pass --zenoh tcp/HOST:PORT, tls/HOST:PORT with --secure)")
