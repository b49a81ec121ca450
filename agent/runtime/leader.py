"""``goalswap leader``: the virtual leader (node 0) on the mission clock.

Publishes ``leader/state`` (t, p0, v0, u0 of the scenario's trajectory, exact derivatives)
at the control rate. Before the mission starts it publishes the t = 0 position at rest with
``running = false``; the mission clock starts when every follower of the scenario is alive
with its vehicle in OFFBOARD (liveliness ``ready/<id>``; ``--wait alive`` uses ``alive/<id>``),
or on a ``start`` command with ``--wait start``, or at once with ``--wait none``. A ``hold``
or ``pause`` command does not stop the leader: pausing is the assignment's business,
holding the vehicles'.

Events on ``events/leader``: ``mission_start`` (stamped with the leader's wall clock) and,
when it stops in order after a start (``--duration`` reached, SIGINT/SIGTERM),
``mission_end``. It holds the liveliness token ``leader/alive`` and announces a 2 s zenoh
lease, so a hung or cut-off leader loses it in ~2 s. The followers act on all three
(agent/leader_watch.py): hold at a mission end, fail safe when the token stays gone or a
second mission start shows a restarted leader.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time
from collections import deque

import zenoh

from agent.core.leader import LeaderTrajectory
from agent.runtime.zsession import DEFAULT_ROUTER, close_or_exit, open_session
from gscommon.keys import Keys, agent_of_key
from gscommon.kinds import EventKind
from gscommon.scenario import load_scenario
from gscommon.wire import Command, Event, LeaderState, WireError, decode, encode

__all__ = ["main"]

LEASE_MS = 2000


def _now_us() -> int:
    return time.time_ns() // 1000


async def run_leader(args: argparse.Namespace) -> int:  # noqa: C901, PLR0915 - being split (issue 9)
    sc = load_scenario(args.scenario)
    keys = Keys(args.swarm)
    traj = LeaderTrajectory.from_config(sc.leader)
    rate = args.rate_hz or sc.control.rate_hz
    period = 1.0 / rate
    # a 2 s lease: a hung leader or a cut link loses its leader/alive token in ~2 s rather
    # than zenoh's default 10 s, and the agents' leader-loss failsafe (agent/leader_watch.py)
    # acts 1 s after that
    session = open_session(args.mode, connect=args.zenoh, listen=args.listen,
                           lease_ms=LEASE_MS)
    alive: set[int] = set()
    joins: deque[tuple[str, bool]] = deque()

    def on_alive(sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        joins.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    pub = session.declare_publisher(keys.leader(), congestion_control=zenoh.CongestionControl.DROP,
                                    express=True)
    ev_pub = session.declare_publisher(keys.events("leader"),
                                       congestion_control=zenoh.CongestionControl.BLOCK)
    token_key = keys.ready("*") if args.wait == "ready" else keys.alive("*")
    liv = session.liveliness().declare_subscriber(token_key, on_alive, history=True)
    cmds = session.declare_subscriber(keys.cmd(), zenoh.handlers.RingChannel(16))
    # agents watch this token: gone mid-mission (process killed, network cut and the zenoh
    # lease expired) they fail safe after --leader-loss-s (agent/runtime/main.py)
    token = session.liveliness().declare_token(keys.leader_alive())
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    start_mono: float | None = None
    if args.wait == "none":
        start_mono = time.monotonic()
    t_next = time.monotonic()
    bad = 0
    announced = False
    try:
        while not stop.is_set():
            while joins:
                key, up = joins.popleft()
                agent = agent_of_key(key)
                if agent is not None:
                    (alive.add if up else alive.discard)(agent)
            while (smp := cmds.try_recv()) is not None:
                try:
                    msg = decode(smp.payload.to_bytes())
                except WireError:
                    bad += 1
                    continue
                if isinstance(msg, Command) and msg.cmd == "start" and start_mono is None:
                    start_mono = time.monotonic()
            if start_mono is None and args.wait in ("alive", "ready") and \
                    alive >= set(range(1, sc.n_agents + 1)):
                start_mono = time.monotonic()
            if start_mono is not None and not announced:
                ev_pub.put(encode(Event(0, _now_us(), EventKind.MISSION_START,
                                        {"followers_ready": len(alive)})))
                print(f"goalswap leader: mission clock started ({len(alive)} followers "
                      f"{args.wait})", flush=True)
                announced = True
            now = time.monotonic()
            if start_mono is None:
                p, _, _ = traj.state(0.0)
                msg_l = LeaderState(0, _now_us(), False, tuple(p), (0.0,) * sc.dim,
                                    (0.0,) * sc.dim)
            else:
                t = now - start_mono
                p, v, u = traj.state(t)
                msg_l = LeaderState(int(t * 1e6), _now_us(), True, tuple(p), tuple(v), tuple(u))
            pub.put(encode(msg_l))
            if args.duration is not None and start_mono is not None and \
                    now - start_mono >= args.duration:
                break
            t_next += period
            delay = t_next - time.monotonic()
            if delay < -10 * period:  # fell far behind (suspended?): re-phase, don't burst
                t_next = time.monotonic()
                delay = 0.0
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=max(0.0, delay))
        if start_mono is not None:  # in order (--duration or SIGINT/SIGTERM): the followers hold
            ev_pub.put(encode(Event(0, _now_us(), EventKind.MISSION_END,
                                    {"mission_s": round(time.monotonic() - start_mono, 2)})))
    finally:
        token.undeclare()
        liv.undeclare()
        cmds.undeclare()
        pub.undeclare()
        ev_pub.undeclare()
        close_or_exit(session, "goalswap leader")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="goalswap leader", description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--swarm", default="default", help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--listen", action="append", default=[], help="listen endpoint (peer mode)")
    ap.add_argument("--rate-hz", type=float, default=None, help="default: scenario control rate")
    ap.add_argument("--wait", choices=("ready", "alive", "start", "none"), default="ready",
                    help="start the mission clock when every follower's vehicle is in OFFBOARD "
                         "(ready, default), when all followers are alive, on a start "
                         "command, or at once")
    ap.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds of mission time")
    args = ap.parse_args(argv)
    args.zenoh = args.zenoh or [DEFAULT_ROUTER]
    return asyncio.run(run_leader(args))


if __name__ == "__main__":
    sys.exit(main())
