"""``goalswap health ROLE``: exit 0 if that role of a swarm is alive on zenoh, else 1.

Used by the docker-compose healthchecks (``goalswap compose``), and by hand:

    goalswap health router   [--zenoh tcp/127.0.0.1:7447]  a client session opens
    goalswap health leader   [--swarm S]                   a valid leader/state sample arrives
    goalswap health plant    [--swarm S] [--id I]          a valid truth sample (of vehicle I)
                                                           arrives (the plant runs --truth S)
    goalswap health follower --id I [--swarm S] [--ready]  liveliness token alive/I
                                                           (with --ready: ready/I, its vehicle
                                                           is in OFFBOARD)

Everything is bounded by ``--timeout`` (default 5 s): opening the session, waiting for the
sample or token, closing. The answer is one line: ``ok: ...`` on stdout (exit 0) or the
reason on stderr (exit 1). Bad arguments are user errors (exit 2).

Cheap on purpose (a compose file runs one per service every few seconds): it imports zenoh,
msgpack and the wire codec only, and samples are handed from zenoh's callback thread to the
main thread through a queue (decoding happens there).
"""

from __future__ import annotations

import argparse
import queue
import re
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from gscommon.errors import GoalswapError
from gscommon.keys import MAX_AGENT_ID, Keys
from gscommon.secure import MONITOR, RoleCreds, add_secure_argument, creds_from, secure_endpoints
from gscommon.validate import OneLineParser, count, number

__all__ = ["HealthError", "HealthResult", "build_parser", "check", "main"]

ROLES = ("router", "leader", "plant", "follower")
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|unixsock-stream)/[^\s\"']+")


class HealthError(GoalswapError):
    """Arguments that cannot describe a check (exit 2, not 'unhealthy')."""


@dataclass(frozen=True)
class HealthResult:
    ok: bool
    reason: str


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="goalswap health",
        description="Exit 0 if ROLE of the swarm is alive on zenoh, else 1 with the reason "
                    "(for docker-compose healthchecks).")
    ap.add_argument("role", choices=(*ROLES, "agent"),
                    help="router | leader | plant | follower (= agent)")
    ap.add_argument("--id", type=count(1, MAX_AGENT_ID, "an id"), default=None,
                    help="follower id (required for follower); vehicle id for plant "
                         "(default: any vehicle)")
    ap.add_argument("--swarm", default="default", help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None, metavar="ENDPOINT",
                    help="zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447)")
    ap.add_argument("--timeout", type=number(0.0, 600.0, lo_open=True, unit="s", what="seconds"),
                    default=5.0, metavar="S",
                    help="give up after S seconds (default 5)")
    ap.add_argument("--ready", action="store_true",
                    help="follower: require ready/<id> (vehicle in OFFBOARD), not only alive")
    add_secure_argument(ap, MONITOR)
    return ap


def _validate(args: argparse.Namespace) -> tuple[str, Keys, list[str], RoleCreds | None]:
    role = "follower" if args.role == "agent" else args.role
    try:
        keys = Keys(args.swarm)
    except ValueError as exc:
        raise HealthError(f"--swarm: {exc}") from None
    if role == "follower" and args.id is None:
        raise HealthError("follower: --id I is required")
    if args.id is not None and role in ("router", "leader"):
        raise HealthError(f"--id is not used for {role}")
    if args.ready and role != "follower":
        raise HealthError("--ready is only for follower")
    creds = creds_from(args.secure, MONITOR)  # a health check only reads: the monitor role
    endpoints = (secure_endpoints(args.zenoh) if creds is not None
                 else list(args.zenoh or ["tcp/127.0.0.1:7447"]))
    for ep in endpoints:
        if not _ENDPOINT.fullmatch(ep):
            raise HealthError(f"--zenoh {ep!r}: expected e.g. tcp/127.0.0.1:7447")
    return role, keys, endpoints, creds


def _accept(role: str, vehicle: int | None, payload: bytes) -> str | None:
    """None if ``payload`` is a valid sample for the role, else why not."""
    if role == "leader":
        from gscommon.wire import LeaderState, WireError, decode
        try:
            msg = decode(payload)
        except WireError as exc:
            return f"bad leader/state payload ({exc})"
        return None if isinstance(msg, LeaderState) else "leader/state is not a LeaderState"
    from gscommon.truth import TruthDecodeError, decode_truth
    try:
        s = decode_truth(payload)
    except TruthDecodeError as exc:
        return f"bad truth payload ({exc})"
    if vehicle is not None and s.vehicle_id != vehicle:
        return f"truth sample of vehicle {s.vehicle_id}, expected {vehicle}"
    return None


def check(role: str, keys: Keys, endpoints: list[str], timeout_s: float,
          ident: int | None = None, ready: bool = False,
          creds: RoleCreds | None = None) -> HealthResult:
    """One bounded check (see the module docstring); never raises for an unhealthy role."""
    import zenoh

    from agent.runtime.zsession import ZenohError, open_session, tcp_unreachable

    where = ", ".join(endpoints)
    t0 = time.monotonic()
    refused = tcp_unreachable(endpoints, min(1.0, timeout_s))
    if refused:
        return HealthResult(False, f"{role}: no zenoh router at {where} ({refused})")
    try:
        session = open_session("client", connect=endpoints,
                               timeout_ms=max(100, int(timeout_s * 1000)), creds=creds)
    except ZenohError as exc:
        return HealthResult(False, f"{role}: no zenoh router at {where} ({exc})")
    if role == "router":
        with session:
            return HealthResult(True, f"router: session open at {where}")
    # handed over from zenoh's thread; decoded here
    samples: queue.SimpleQueue[tuple[bool, bytes]] = queue.SimpleQueue()
    sub: Any
    if role == "follower":
        key = keys.ready(ident or 0) if ready else keys.alive(ident or 0)
        sub = session.liveliness().declare_subscriber(
            key, lambda s: samples.put((s.kind == zenoh.SampleKind.PUT, b"")), history=True)
        what = f"liveliness token {key}"
    else:
        key = keys.leader() if role == "leader" else keys.truth(ident if ident else "*")
        sub = session.declare_subscriber(
            key, lambda s: samples.put((True, s.payload.to_bytes())))
        what = f"sample on {key}"
    last_bad = ""
    try:
        while (left := timeout_s - (time.monotonic() - t0)) > 0:
            try:
                put, payload = samples.get(timeout=left)
            except queue.Empty:
                break
            if not put:
                continue
            if role == "follower":
                return HealthResult(True, f"{role} {ident}: {what} held")
            bad = _accept(role, ident, payload)
            if bad is None:
                return HealthResult(True, f"{role}: {what} received")
            last_bad = f"; last sample rejected: {bad}"
    finally:
        sub.undeclare()
        session.close()
    label = f"{role} {ident}" if ident is not None else role
    return HealthResult(False, f"{label}: no {what} within {timeout_s:g} s via {where}"
                               f"{last_bad}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    role, keys, endpoints, creds = _validate(args)
    box: list[HealthResult] = []

    def _run() -> None:
        box.append(check(role, keys, endpoints, args.timeout, args.id, args.ready, creds))

    # a daemon thread and a hard bound: a zenoh open/close that hangs must not wedge the
    # healthcheck past its own timeout
    th = threading.Thread(target=_run, name="health", daemon=True)
    th.start()
    th.join(args.timeout + 2.0)
    res = box[0] if box else HealthResult(False, f"{role}: check did not finish within "
                                                 f"{args.timeout + 2.0:g} s")
    if res.ok:
        print(f"ok: {res.reason}", flush=True)
        return 0
    print(f"unhealthy: {res.reason}", file=sys.stderr, flush=True)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
