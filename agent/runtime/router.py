"""``goalswap router``: a zenoh session in router mode (there is no zenohd here; the
zenoh-python router also enforces TLS, user/password and ACL when configured).

With ``--secure DIR`` it listens on TLS only (default ``tls/127.0.0.1:7447``), requires a
client certificate signed by the profile's CA and a known user/password from every session,
and enforces the profile's deny-by-default access rules (``DIR/router/acl.json5``).

It checks its links to other routers (agent/runtime/router_links.py) and says on stderr when
a ``--connect`` endpoint stays unreached (with why, from a TLS handshake of its own) or when
a link is up but passes nothing (the other router's access rules refuse this one), and on
stdout when a link passes data."""

from __future__ import annotations

import json
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

from agent.runtime.router_links import LinkReport, LinkWatch, PeerLink
from agent.runtime.zsession import (
    close_or_exit,
    open_session,
    tcp_unreachable,
    tls_diagnosis,
)
from gscommon.secure import (
    ROUTER,
    SecureError,
    add_secure_argument,
    load_profile,
    router_link_key,
    router_link_refusal,
    secure_endpoints,
)
from gscommon.validate import OneLineParser

if TYPE_CHECKING:
    from gscommon.secure import RoleCreds

__all__ = ["LEASE_MS", "main"]

# the lease this router announces: a router on the far side of a partition (or a hung one)
# is dropped after this long, and with it every liveliness token behind it, so that the
# followers see the other side's agents absent (zenoh's default, 10 s, hid a 12 s partition
# until it healed); as the followers' and the leader's sessions
LEASE_MS = 2000


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="goalswap router", description=__doc__)
    ap.add_argument("--listen", action="append", default=None,
                    help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, "
                         "tls/127.0.0.1:7447 with --secure; tcp/0.0.0.0:7447 to accept "
                         "other hosts)")
    ap.add_argument("--connect", action="append", default=[],
                    help="another router to connect to (multi-host: one router per host)")
    add_secure_argument(ap, ROUTER)
    args = ap.parse_args(argv)
    creds, swarm = None, "_"  # insecure: the link check's tokens go under gs-link/_/
    if args.secure is not None:
        try:
            profile = load_profile(args.secure)
            creds, swarm = profile.role(ROUTER), profile.swarm
            listen = secure_endpoints(args.listen, "--listen")
            if args.connect:
                secure_endpoints(args.connect, "--connect")
                _check_dialled_links(creds)
        except SecureError as exc:
            ap.error(str(exc))
    else:
        listen = args.listen or ["tcp/127.0.0.1:7447"]
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session("router", connect=args.connect, listen=listen, lease_ms=LEASE_MS,
                           creds=creds)
    how = (f"mutual TLS + access rules of profile {args.secure}" if creds is not None
           else "no authentication (insecure)")
    print(f"goalswap router: listening on {', '.join(listen)}; {how}", flush=True)
    try:
        _serve(session, stop, swarm, args.connect, creds)
    finally:
        close_or_exit(session, "goalswap router")
    return 0


def _check_dialled_links(creds: RoleCreds) -> None:
    """Refuse access rules that deny every link this router dials (gscommon/secure.py,
    :func:`router_link_refusal`); rules that are not plain JSON are left to zenoh."""
    assert creds.acl_path is not None  # the router role always has them
    try:
        acl = json.loads(creds.acl_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    why = router_link_refusal(acl, creds.acl_path) if isinstance(acl, dict) else None
    if why:
        raise SecureError(why)


def _aliases(endpoint: str) -> list[str]:
    """``endpoint`` (``proto/host:port``) with its host resolved: the ``dst`` a link to it
    shows in ``session.info.links()``."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    try:
        infos = socket.getaddrinfo(host.strip("[]"), int(port), type=socket.SOCK_STREAM)
    except (OSError, ValueError):
        return []
    return [f"{proto}/{ip}:{port}" if ":" not in ip else f"{proto}/[{ip}]:{port}"
            for ip in {str(i[4][0]) for i in infos}]


def _router_links(session: zenoh.Session) -> list[PeerLink]:
    routers = {str(t.zid) for t in session.info.transports()
               if t.whatami == zenoh.WhatAmI.ROUTER}
    return [PeerLink(str(ln.zid), str(ln.dst)) for ln in session.info.links()
            if str(ln.zid) in routers]


def _say(report: LinkReport, creds: RoleCreds | None) -> None:
    """One line about a link: stdout when it passes data, stderr (``error:``) otherwise."""
    ep, zid = report.endpoint, report.zid
    where = f"--connect {ep}" if report.outbound else f"the router that connected from {ep}"
    if report.kind == "passes":
        print(f"goalswap router: linked with router {zid} ({where}): data passes", flush=True)
        return
    if report.kind == "refused":
        msg = (f"link with router {zid} ({where}) is up but passes nothing: the access "
               "rules of one of the two refuse the other (both routers need the same "
               "profile; its router/acl.json5 must admit CN 'router' without a user name: "
               "a profile of an older goalswap does not, `goalswap secure init --force`), "
               "or that router runs another swarm")
    else:
        why = (tls_diagnosis(ep, creds) if creds is not None and ep.startswith("tls/")
               else tcp_unreachable([ep]) or "TCP connects; is a zenoh router listening?")
        msg = f"no link to --connect {ep} (still retrying): {why}"
    print(f"goalswap router: error: {msg}", file=sys.stderr, flush=True)


def _serve(session: zenoh.Session, stop: threading.Event, swarm: str,
           connect: Sequence[str], creds: RoleCreds | None) -> None:
    """Until ``stop``: hold this router's link token, watch the other routers' and report
    on the links (agent/runtime/router_links.py)."""
    me = str(session.info.zid())
    token = session.liveliness().declare_token(router_link_key(swarm, me))
    tokens = session.liveliness().declare_subscriber(
        router_link_key(swarm, "*"), zenoh.handlers.RingChannel(256), history=True)
    seen: set[str] = set()
    watch = LinkWatch([(ep, _aliases(ep)) for ep in connect], time.monotonic())
    next_check = 0.0
    try:
        # wake up now and then: a process-directed SIGTERM may be delivered to one of
        # zenoh's native threads, and Python runs its handler only when the main thread
        # next wakes (a plain stop.wait() may never wake)
        while not stop.wait(0.2):
            while (smp := tokens.try_recv()) is not None:
                zid = str(smp.key_expr).rpartition("/")[2]
                if smp.kind == zenoh.SampleKind.PUT:
                    seen.add(zid)
                else:
                    seen.discard(zid)
            now = time.monotonic()
            if now >= next_check:
                next_check = now + 1.0
                for report in watch.update(now, _router_links(session), seen):
                    _say(report, creds)
    finally:
        tokens.undeclare()
        token.undeclare()


if __name__ == "__main__":
    sys.exit(main())
