"""``goalswap router``: a zenoh session in router mode (there is no zenohd here; the
zenoh-python router also enforces TLS, user/password and ACL when configured).

With ``--secure DIR`` it listens on TLS only (default ``tls/127.0.0.1:7447``), requires a
client certificate signed by the profile's CA and a known user/password from every session,
and enforces the profile's deny-by-default access rules (``DIR/router/acl.json5``)."""

from __future__ import annotations

import signal
import sys
import threading

from agent.runtime.zsession import close_or_exit, open_session
from gscommon.secure import ROUTER, add_secure_argument, creds_from, secure_endpoints
from gscommon.validate import OneLineParser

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
    creds = creds_from(args.secure, ROUTER)
    if creds is not None:
        listen = secure_endpoints(args.listen, "--listen")
        if args.connect:
            secure_endpoints(args.connect, "--connect")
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
        # wake up now and then: a process-directed SIGTERM may be delivered to one of
        # zenoh's native threads, and Python runs its handler only when the main thread
        # next wakes (a plain stop.wait() may never wake)
        while not stop.wait(0.2):
            pass
    finally:
        close_or_exit(session, "goalswap router")
    return 0


if __name__ == "__main__":
    sys.exit(main())
