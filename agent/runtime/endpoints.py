"""The follower's zenoh entities and their lifetime.

Everything is declared inside one ``ExitStack`` whose first entry closes the session: on
exit — and when a declaration half-way through start-up raises — whatever was declared is
undeclared (newest first) and the session closed. The entities that change while flying
(the leader stream, the control neighbours' ``ctl/<id>``, ``swap/<id>/<me>`` publishers, the
``ready/<id>`` token) are kept here too and follow what agent/streams.py decides: the
leader stream and a former neighbour's ``ctl/<id>`` linger a while after they stop being
wanted, and both ``swap/<id>/<me>`` publishers of an agent are declared when it is first
heard, so the first exchanges of a mission declare nothing (a quiet mission start). zenoh
callbacks append to a deque and return: the tick reads the liveliness ones; the swap inbox
and the ground commands (:class:`Arrivals`) also wake the event loop, which handles them at
once instead of at the next tick (docs/architecture-notes.md, "Field agent, per tick").
"""

from __future__ import annotations

import contextlib
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from agent.runtime.cells import CellSubscriptions
from agent.runtime.zsession import close_or_exit
from agent.streams import CTL_LINGER_S, LEADER_LINGER_S, ctl_changes, leader_unsubscribe_due
from gscommon.keys import CellGrid, Keys, agent_of_key

__all__ = ["AgentEndpoints", "Arrivals", "auction_key"]

SWAP_INBOX_DEPTH = 256  # what the swap inbox keeps between two drains (oldest dropped)
CMD_INBOX_DEPTH = 16
AUCTION_INBOX_DEPTH = 256  # the mission-start auction's messages (agent/runtime/auctioneer.py)


def auction_key(keys: Keys, agent: int | str) -> str:
    """``auction/<id>``: agent ``id``'s mission-start auction broadcasts (its own key only;
    every follower and the leader read ``auction/*``, ground/secure/acl.py)."""
    return keys.auction(agent)


def _undeclare(entity: Any) -> None:
    with contextlib.suppress(Exception):  # ending anyway: one failure must not stop the rest
        entity.undeclare()


class Arrivals:
    """The samples of one callback subscriber, handed from zenoh's thread to the event loop.

    The zenoh callback (:meth:`on_sample`) appends the sample and, unless a wake-up is
    already pending, schedules ``handler`` on the event loop with
    ``loop.call_soon_threadsafe``: one wake-up per burst, not per sample. The handler runs
    on the loop's thread and drains with :meth:`try_recv` (the tick drains too, as it
    did the RingChannel this replaces). The flag is cleared *before* the handler drains and
    set *after* the sample is appended, so a sample appended while a handler drains is
    either seen by that drain or schedules the next one: none waits for the tick. Before
    :meth:`wake_with` binds a loop (start-up), samples only queue. At most ``depth`` are
    kept, the oldest dropped first (``dropped`` counts them), like the ring was. Each sample
    keeps the wall-clock time zenoh's thread handed it over (``last_arrival_us`` after
    :meth:`try_recv`): agent/runtime/hops.py splits a hop there."""

    def __init__(self, depth: int) -> None:
        self._q: deque[tuple[Any, int]] = deque(maxlen=depth)  # (sample, arrival us)
        self.last_arrival_us: int | None = None  # when the sample try_recv gave arrived
        self._wake: Callable[[], None] | None = None
        self._pending = False
        self.dropped = 0
        self.wakeups = 0

    def wake_with(self, loop: Any, handler: Callable[[], None]) -> None:
        """Run ``handler`` on ``loop`` after samples arrive (from now on)."""

        def run() -> None:
            self._pending = False  # before draining: see the class docstring
            handler()

        def wake() -> None:
            loop.call_soon_threadsafe(run)

        self._wake = wake

    def on_sample(self, sample: Any) -> None:  # zenoh thread: hand over only
        q = self._q
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((sample, time.time_ns() // 1000))  # wall clock, as the send stamps
        wake = self._wake
        if wake is not None and not self._pending:
            self._pending = True
            self.wakeups += 1
            with contextlib.suppress(RuntimeError):  # the loop closed: we are ending
                wake()

    def try_recv(self) -> Any:
        """The oldest sample not yet drained, or None."""
        try:
            sample, self.last_arrival_us = self._q.popleft()
        except IndexError:
            return None
        return sample


class AgentEndpoints:
    """Subscribers (``*_sub``: RingChannels polled by the tick; ``swap_sub`` and ``cmd_sub``
    are :class:`Arrivals` of callback subscribers), publishers (``*_pub``) and tokens of
    follower ``agent_id`` on ``session``; a context manager. ``clock``: monotonic
    seconds, for the lingering subscriptions; ``ctl_linger_s``, ``leader_linger_s``: how
    long they linger (agent/streams.py)."""

    def __init__(self, session: Any, keys: Keys, agent_id: int, grid: CellGrid,
                 counters: Counter[str] | None = None, *,
                 clock: Callable[[], float] = time.monotonic,
                 ctl_linger_s: float = CTL_LINGER_S,
                 leader_linger_s: float = LEADER_LINGER_S, auction: bool = False) -> None:
        self.session, self.keys, self.id = session, keys, agent_id
        self.clock, self.ctl_linger_s, self.leader_linger_s = clock, ctl_linger_s, leader_linger_s
        # declarations made while flying, counted as decl_<what>_pre / _run (before the
        # mission clock runs / after): bench/bench_start_burst.py reads them at agent_stop
        self.counters: Counter[str] = Counter() if counters is None else counters
        self.running = False  # the agent sets it once the leader's mission clock runs
        self.membership: deque[tuple[int, bool]] = deque()  # (agent, token up) of alive/*
        self.readiness: deque[tuple[int, bool]] = deque()  # (agent, token up) of ready/*
        self.tel_sub: Any = None  # telemetry/* while joining (agent/placement.py)
        self.leader_liv: deque[bool] = deque()  # the leader's token: PUT True, DELETE False
        self.leader_sub: Any = None  # None while not listening to leader/state
        self.ctl_subs: dict[int, Any] = {}  # the control neighbours' (read by the tick)
        self.ctl_lingering: dict[int, tuple[Any, float]] = {}  # former: (sub, since [s])
        self._linger_due = float("inf")  # when the oldest lingering one expires
        self._leader_unwanted_since: float | None = None
        self.swap_pubs: dict[tuple[int, bool], Any] = {}
        self.ready_token: Any = None
        # the mission-start auction (``auction``): auction/* in, auction/<me> out
        self.auction_sub: Arrivals | None = None
        self.auction_pub: Any = None
        self._auction = auction
        self._followed: tuple[int, ...] | None = None
        self._stack = contextlib.ExitStack()
        self._stack.callback(close_or_exit, session, f"agent{agent_id}")
        try:
            self._declare_all(session, keys, grid)
        except BaseException:
            self._stack.close()
            raise

    def _add(self, entity: Any) -> Any:
        self._stack.callback(_undeclare, entity)
        return entity

    def _declare_all(self, s: Any, k: Keys, grid: CellGrid) -> None:
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        self._stack.callback(self._close_dynamic)
        self._add(s.liveliness().declare_token(k.alive(self.id)))
        self._add(s.liveliness().declare_subscriber(k.alive("*"), self._on_alive,
                                                    history=True))
        self._add(s.liveliness().declare_subscriber(k.ready("*"), self._on_ready,
                                                    history=True))
        self.follow_leader(True)
        self._add(s.liveliness().declare_subscriber(k.leader_alive(), self._on_leader_alive,
                                                    history=True))
        self.leader_ev_sub = self._add(s.declare_subscriber(k.events("leader"),
                                                            zenoh.handlers.RingChannel(8)))
        self.swap_sub = Arrivals(SWAP_INBOX_DEPTH)
        self._add(s.declare_subscriber(k.swap_inbox(self.id), self.swap_sub.on_sample))
        self.cmd_sub = Arrivals(CMD_INBOX_DEPTH)
        self._add(s.declare_subscriber(k.cmd(), self.cmd_sub.on_sample))
        self.tel_pub = self._add(s.declare_publisher(k.telemetry(self.id),
                                                     congestion_control=drop))
        self.ev_pub = self._add(s.declare_publisher(k.events(self.id), congestion_control=block))
        self.ack_pub = self._add(s.declare_publisher(k.ack(self.id), congestion_control=block))
        self.cells = CellSubscriptions(s, k, grid, self.id, count=self.count)
        self._stack.callback(self.cells.close)
        self.ctl_pub = self._add(s.declare_publisher(k.ctl(self.id), congestion_control=drop,
                                                     express=True))
        if self._auction:
            self.auction_sub = Arrivals(AUCTION_INBOX_DEPTH)
            self._add(s.declare_subscriber(auction_key(k, "*"), self.auction_sub.on_sample))
            # below the estimates (DATA) and the swap protocol (INTERACTIVE_HIGH), and DROP:
            # a BLOCK put on a low priority could stall this loop behind their traffic; a
            # dropped delta is repaired by the whole copy every RESEND_S
            # (agent/runtime/auctioneer.py)
            self.auction_pub = self._add(s.declare_publisher(
                auction_key(k, self.id), congestion_control=drop,
                priority=zenoh.Priority.DATA_LOW))

    def _close_dynamic(self) -> None:
        for ent in (self.leader_sub, self.ready_token, self.tel_sub, *self.swap_pubs.values(),
                    *self.ctl_subs.values(), *(sub for sub, _ in self.ctl_lingering.values())):
            if ent is not None:
                _undeclare(ent)
        self.leader_sub, self.ready_token, self.tel_sub = None, None, None
        self.swap_pubs.clear()
        self.ctl_subs.clear()
        self.ctl_lingering.clear()

    def __enter__(self) -> AgentEndpoints:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    # ------------------------------------------------------------------ zenoh threads
    def _on_alive(self, sample: zenoh.Sample) -> None:  # hand over only
        agent = agent_of_key(str(sample.key_expr))
        if agent is not None:
            self.membership.append((agent, sample.kind == zenoh.SampleKind.PUT))

    def _on_ready(self, sample: zenoh.Sample) -> None:  # hand over only
        agent = agent_of_key(str(sample.key_expr))
        if agent is not None:
            self.readiness.append((agent, sample.kind == zenoh.SampleKind.PUT))

    def _on_leader_alive(self, sample: zenoh.Sample) -> None:  # hand over only
        self.leader_liv.append(sample.kind == zenoh.SampleKind.PUT)

    # ------------------------------------------------------------------ what changes
    def count(self, what: str) -> None:
        """One (un)declaration of ``what`` (``decl_ctl``, ``undecl_cell_sub``, ...)."""
        self.counters[f"{what}_run" if self.running else f"{what}_pre"] += 1

    def follow_leader(self, want: bool) -> str | None:
        """(Un)subscribe ``leader/state``; the change made ("leader_subscribe" or
        "leader_unsubscribe"), or None. Not wanted any more, it lingers
        ``leader_linger_s`` first (at mission start every agent whose slot is not
        leader-linked stops wanting it at once)."""
        if want:
            self._leader_unwanted_since = None
            if self.leader_sub is None:
                self.leader_sub = self.session.declare_subscriber(
                    self.keys.leader(), zenoh.handlers.RingChannel(4))
                self.count("decl_leader")
                return "leader_subscribe"
            return None
        if self.leader_sub is None:
            return None
        t = self.clock()
        if self._leader_unwanted_since is None:
            self._leader_unwanted_since = t
        if not leader_unsubscribe_due(self._leader_unwanted_since, t, self.leader_linger_s):
            return None
        self.leader_sub.undeclare()
        self.leader_sub, self._leader_unwanted_since = None, None
        self.count("undecl_leader")
        return "leader_unsubscribe"

    def follow_neighbours(self, nbrs: Sequence[int]) -> None:
        """``ctl/<id>`` of ``nbrs`` in :attr:`ctl_subs` (new ones declared, or revived from
        the lingering ones, before former ones are let go); a former neighbour's lingers in
        :attr:`ctl_lingering` for ``ctl_linger_s`` before it is undeclared."""
        nbrs = tuple(nbrs)
        if nbrs == self._followed and not self.ctl_lingering:
            return
        t = self.clock()
        if nbrs == self._followed and t < self._linger_due:
            return
        self._followed = nbrs
        since = {j: s for j, (_, s) in self.ctl_lingering.items()}
        ch = ctl_changes(nbrs, self.ctl_subs, since, t, self.ctl_linger_s)
        for j in ch.declare:
            self.ctl_subs[j] = self.session.declare_subscriber(self.keys.ctl(j),
                                                               zenoh.handlers.RingChannel(8))
            self.count("decl_ctl")
        for j in ch.revive:
            self.ctl_subs[j] = self.ctl_lingering.pop(j)[0]
            self.count("revive_ctl")
        for j in ch.retire:
            self.ctl_lingering[j] = (self.ctl_subs.pop(j), t)
        for j in ch.expire:
            self.ctl_lingering.pop(j)[0].undeclare()
            self.count("undecl_ctl")
        self._linger_due = min((s + self.ctl_linger_s for _, s in self.ctl_lingering.values()),
                               default=float("inf"))

    def swap_pub(self, dest: int, reliable: bool) -> Any:
        """The publisher of ``swap/<dest>/<me>``: BLOCK for protocol messages that must not
        vanish, DROP for the idempotent acks (one of each, keyed by both). The first call
        for ``dest`` declares both (the agent calls it when ``dest`` is first heard, long
        before the first exchange needs them)."""
        pub = self.swap_pubs.get((dest, reliable))
        if pub is None:
            for rel in (True, False):
                cc = zenoh.CongestionControl.BLOCK if rel else zenoh.CongestionControl.DROP
                if (dest, rel) not in self.swap_pubs:
                    self.swap_pubs[(dest, rel)] = self.session.declare_publisher(
                        self.keys.swap(dest, self.id), congestion_control=cc,
                        priority=zenoh.Priority.INTERACTIVE_HIGH)
                    self.count("decl_swap_pub")
            pub = self.swap_pubs[(dest, reliable)]
        return pub

    def follow_telemetry(self, want: bool) -> None:
        """Subscribe ``telemetry/*`` or not (a joiner learns every agent's claim from it)."""
        if want and self.tel_sub is None:
            self.tel_sub = self.session.declare_subscriber(self.keys.telemetry("*"),
                                                           zenoh.handlers.RingChannel(256))
            self.count("decl_tel_sub")
        elif not want and self.tel_sub is not None:
            self.tel_sub.undeclare()
            self.tel_sub = None
            self.count("undecl_tel_sub")

    def set_ready(self, want: bool) -> None:
        """Hold the ``ready/<id>`` liveliness token or not."""
        if want and self.ready_token is None:
            self.ready_token = self.session.liveliness().declare_token(self.keys.ready(self.id))
            self.count("decl_ready")
        elif not want and self.ready_token is not None:
            self.ready_token.undeclare()
            self.ready_token = None
            self.count("undecl_ready")
