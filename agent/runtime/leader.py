"""``goalswap leader``: the virtual leader (node 0) on the mission clock.

Publishes ``leader/state`` (t, p0, v0, u0 of the scenario's trajectory, exact derivatives)
at the control rate. Before the mission starts it publishes the t = 0 position at rest with
``running = false``; the mission clock starts when every follower of the scenario is alive
with its vehicle in OFFBOARD (liveliness ``ready/<id>``; ``--wait alive`` uses ``alive/<id>``),
or on a ``start`` command with ``--wait start``, or at once with ``--wait none``; with the
``auction`` policy it also waits (at most ``--auction-timeout`` s) until every follower
reports the same mission-start auction digest on ``auction/<id>`` (agent/mission_clock.py,
"The auction gate"). A ``hold``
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
from typing import Any

import zenoh

from agent.core.auction_wire import decode_auction
from agent.core.leader import LeaderTrajectory
from agent.mission_clock import AUCTION_TIMEOUT_S, MissionClock, leader_sample
from agent.runtime.endpoints import auction_key
from agent.runtime.event_outbox import EventOutbox, has_router
from agent.runtime.zsession import DEFAULT_ROUTER, close_or_exit, open_session
from agent.timing import Pacer
from gscommon.binding import COMMAND_AHEAD_US, is_future
from gscommon.keys import Keys, agent_of_key
from gscommon.kinds import EventKind
from gscommon.scenario import Scenario, load_scenario
from gscommon.secure import LEADER, add_secure_argument, resolve_secure
from gscommon.validate import CONTROL_RATE_HZ, OneLineParser, duration_s, key_segment, number
from gscommon.wire import Command, Event, WireError, decode, encode

__all__ = ["main"]

# a hung leader or a cut link loses its leader/alive token in ~2 s rather than zenoh's
# default 10 s; the followers' leader-loss failsafe (agent/leader_watch.py) acts 1 s later
LEASE_MS = 2000


def _now_us() -> int:
    return time.time_ns() // 1000


class _LeaderIO:
    """The leader's zenoh entities, declared in an ExitStack: whatever was declared is
    undeclared and the session closed on exit, also when a declaration fails half-way."""

    def __init__(self, session: Any, keys: Keys, wait: str, mode: str = "client",
                 auction: tuple[int, int] | None = None) -> None:
        self.joins: deque[tuple[str, bool]] = deque()
        self.future = 0  # commands dropped as stamped in our future
        # the followers' auction messages (key, payload), when ``auction`` = (n, dim)
        self.auction = auction
        self.auction_rx: deque[tuple[str, bytes]] = deque(maxlen=4096)
        self.auction_bad = 0
        self._stack = contextlib.ExitStack()
        self._stack.callback(close_or_exit, session, "goalswap leader")
        try:
            self.pub = self._add(session.declare_publisher(
                keys.leader(), congestion_control=zenoh.CongestionControl.DROP, express=True))
            self.ev_pub = self._add(session.declare_publisher(
                keys.events("leader"), congestion_control=zenoh.CongestionControl.BLOCK))
            # events raised while the router is gone go out late (event_outbox.py)
            self.outbox = EventOutbox(self.ev_pub.put, has_router(session, mode), _now_us)
            token_key = keys.ready("*") if wait == "ready" else keys.alive("*")
            self._add(session.liveliness().declare_subscriber(token_key, self._on_token,
                                                              history=True))
            self.cmds = self._add(session.declare_subscriber(keys.cmd(),
                                                             zenoh.handlers.RingChannel(16)))
            # the followers watch this token (agent/leader_watch.py)
            self._add(session.liveliness().declare_token(keys.leader_alive()))
            if auction is not None:  # the auction gate reads the followers' digests
                self._add(session.declare_subscriber(auction_key(keys, "*"), self._on_auction))
        except BaseException:
            self._stack.close()
            raise

    def _add(self, entity: Any) -> Any:
        self._stack.callback(entity.undeclare)
        return entity

    def _on_token(self, sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        self.joins.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _on_auction(self, sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        self.auction_rx.append((str(sample.key_expr), sample.payload.to_bytes()))

    def __enter__(self) -> _LeaderIO:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def feed(self, clock: MissionClock, t_s: float) -> int:
        """Hand the followers' tokens and the ground's commands to ``clock``; returns the
        number of undecodable commands."""
        while self.joins:
            key, up = self.joins.popleft()
            agent = agent_of_key(key)
            if agent is not None:
                clock.token(agent, up)
        bad = 0
        while (smp := self.cmds.try_recv()) is not None:
            try:
                msg = decode(smp.payload.to_bytes())
            except WireError:
                bad += 1
                continue
            if isinstance(msg, Command):
                # the seq is the ground's wall clock (us): one from our future is a forgery
                # or a broken clock, and is not acted on (gscommon/binding.py)
                if is_future(msg.seq, _now_us(), COMMAND_AHEAD_US):
                    self.future += 1
                    if self.future in (1, 10, 100, 1000):
                        print(f"goalswap leader: dropped {self.future} command(s) stamped in "
                              "the future", file=sys.stderr, flush=True)
                    continue
                clock.command(msg.cmd, t_s)
        self._feed_auction(clock)
        return bad

    def _feed_auction(self, clock: MissionClock) -> None:
        """The digest of each well-formed auction message of the agent its key names (what
        does not decode or speaks for another agent is counted and dropped)."""
        if self.auction is None:
            return
        n, dim = self.auction
        while self.auction_rx:
            key, payload = self.auction_rx.popleft()
            agent = agent_of_key(key)
            try:
                msg = decode_auction(payload, n, dim)
            except WireError:
                self.auction_bad += 1
                continue
            if agent != msg.src + 1:
                self.auction_bad += 1
                continue
            clock.digest(agent, msg.digest)

    def event(self, kind: EventKind, data: dict[str, Any]) -> None:
        self.outbox.publish(Event(0, _now_us(), kind, data))


async def _serve(io: _LeaderIO, sc: Scenario, args: argparse.Namespace,
                 stop: asyncio.Event) -> None:
    """Publish ``leader/state`` at the control rate until ``--duration`` or ``stop``;
    announce the mission's start and (if it started) its end."""
    traj = LeaderTrajectory.from_config(sc.leader)
    gate = sc.assignment.enabled and sc.assignment.policy == "auction" and not args.no_auction
    clock = MissionClock(args.wait, sc.n_agents, auction_gate=gate,
                         auction_timeout_s=args.auction_timeout)
    period = 1.0 / (args.rate_hz or sc.control.rate_hz)
    pacer = Pacer(period, time.monotonic())
    while not stop.is_set():
        io.feed(clock, time.monotonic())
        io.outbox.flush()
        if clock.poll(time.monotonic()):
            auc = clock.auction_summary()
            io.event(EventKind.MISSION_START, {"followers_ready": len(clock.present), **auc})
            note = ""
            if auc:
                note = (f", auction {auc['auction']}: {auc['auction_followers_done']} of "
                        f"{sc.n_agents} followers done, digest {auc['auction_digest'] or '-'}")
                if auc["auction"] != "agreed":
                    note += " (the mission starts on the followers' current claims)"
            print(f"goalswap leader: mission clock started ({len(clock.present)} followers "
                  f"{args.wait}{note})", flush=True)
        now = time.monotonic()
        io.pub.put(encode(leader_sample(traj, sc.dim, clock.mission_t_s(now), _now_us())))
        if clock.finished(now, args.duration):
            break
        delay = pacer.advance(time.monotonic()) - time.monotonic()
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(stop.wait(), timeout=max(0.0, delay))
    mt = clock.mission_t_s(time.monotonic())
    if mt is not None:  # in order (--duration or SIGINT/SIGTERM): the followers hold
        io.event(EventKind.MISSION_END, {"mission_s": round(mt, 2)})


async def run_leader(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    session = open_session(args.mode, connect=args.zenoh, listen=args.listen,
                           lease_ms=LEASE_MS, creds=args.creds)
    gate = sc.assignment.enabled and sc.assignment.policy == "auction" and not args.no_auction
    with _LeaderIO(session, Keys(args.swarm), args.wait, args.mode,
                   (sc.n_agents, sc.dim) if gate else None) as io:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await _serve(io, sc, args, stop)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="goalswap leader", description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--swarm", type=key_segment, default="default",
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--listen", action="append", default=[], help="listen endpoint (peer mode)")
    ap.add_argument("--rate-hz", type=number(*CONTROL_RATE_HZ, unit="Hz", what="a control rate"),
                    default=None, help="default: scenario control rate")
    ap.add_argument("--wait", choices=("ready", "alive", "start", "none"), default="ready",
                    help="start the mission clock when every follower's vehicle is in OFFBOARD "
                         "(ready, default), when all followers are alive, on a start "
                         "command, or at once")
    ap.add_argument("--duration", type=duration_s(), default=None,
                    help="stop after this many seconds of mission time")
    ap.add_argument("--auction-timeout", type=number(0.0, 600.0, unit="s", what="a timeout"),
                    default=AUCTION_TIMEOUT_S,
                    help="policy auction: wait at most this long after every follower is "
                         "ready for their mission-start auction digests to agree "
                         f"(default {AUCTION_TIMEOUT_S:g} s)")
    ap.add_argument("--no-auction", action="store_true",
                    help="do not wait for the followers' mission-start auction (they run "
                         "with --no-ga)")
    add_secure_argument(ap, LEADER)
    args = ap.parse_args(argv)
    resolve_secure(ap, args, LEADER, insecure_default=DEFAULT_ROUTER)
    return asyncio.run(run_leader(args))


if __name__ == "__main__":
    sys.exit(main())
