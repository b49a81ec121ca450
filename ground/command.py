"""``goalswap command start|pause|resume|hold|land|rtl``: a ground command over zenoh, and its
acks.

Publishes a :class:`gscommon.wire.Command` on ``gs/<swarm>/cmd`` (BLOCK congestion control)
with a fresh sequence number and waits for a :class:`CommandAck` on ``ack/<id>`` from every
agent that holds an ``alive/<id>`` token (or from ``--target``). Prints, per agent, what
its vehicle did (or why it refused) and who did not answer; exit 0 only if every expected
agent succeeded, 1 otherwise.

What acts on what (agent/runtime/main.py, agent/runtime/leader.py):
  pause   agents stop initiating/accepting goal exchanges (telemetry ``assignment`` off)
  resume  assignment back on, hold cleared, a vehicle that left OFFBOARD re-engages; the
          answer comes once the vehicle is armed in OFFBOARD ("ok (offboard)"), or says
          why not: "failed: disarmed" (a restarted plant or autopilot: the vehicle came
          back disarmed; ``--arm`` asks the agent to arm it and re-enter OFFBOARD, the
          answer then follows what happened), "failed: no vehicle link", "failed: not in
          offboard after 3 s (...)"
  hold    agents stop commanding and ask their vehicle to hold position; answered once a
          heartbeat shows AUTO.LOITER ("holding (AUTO.LOITER)"; a heartbeat from before the
          switch answers nothing) or "failed: not holding ..."
  land    agents ask their vehicle to land; answered likewise (AUTO.LAND, or "landed,
          disarmed" when it touched down first)
  rtl     agents ask their vehicle to return to launch (PX4 Return, AUTO.RTL; it lands at
          home); answered likewise ("returning (AUTO.RTL)")
          hold/land/rtl before take-off (the vehicle never was in OFFBOARD, e.g. before the
          mission): the vehicle stays on the ground, its agent's start-up stops ("held on
          the ground: not taken off (...)"; ``up`` then names it) until ``resume``. After
          take-off, to a landed, disarmed vehicle: nothing is sent ("on the ground,
          disarmed"; rtl "denied: disarmed on the ground").
  start   agents only ack it ("start is the leader's"); the **leader** starts the mission
          clock if it was waiting. The leader sends no CommandAck: its acknowledgement is
          its ``mission_start`` event on ``events/leader`` or a ``running`` leader state
          (if the mission was already running, that is reported as such).

Delivery: the ack subscriber and the membership view are declared first, then the command
publisher waits until it matches a subscriber; zenoh declarations still propagate
asynchronously, so agents that have not answered after ``--retry`` seconds get the same
command (same seq) addressed to them alone, until ``--timeout``. An agent answers a
repeat (same seq) with an acceptance (detail "repeat") without acting or logging it
again, so a repeat whose first ack was lost is harmless.

The decisions are pure: when the membership view is settled enough to publish
(:func:`membership_settled`), and who is expected, what counts as done and the verdict
(:class:`AckTally`); :func:`send_command` only moves bytes.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Callable, Collection
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

import zenoh

from agent.runtime.zsession import DEFAULT_ROUTER, open_session
from gscommon.binding import sender_mismatch
from gscommon.errors import GoalswapError
from gscommon.keys import MAX_AGENT_ID, Keys, agent_of_key
from gscommon.kinds import EventKind
from gscommon.secure import GROUND, add_secure_argument, resolve_secure
from gscommon.validate import OneLineParser, count, key_segment, number
from gscommon.wire import (
    COMMANDS,
    Command,
    CommandAck,
    Event,
    LeaderState,
    WireError,
    decode,
    encode,
)

__all__ = ["AckTally", "CommandError", "main", "membership_settled", "new_seq", "send_command"]


class CommandError(GoalswapError):
    pass


def new_seq(now_ns: int | None = None) -> int:
    """A fresh sequence number: wall-clock microseconds (unique per ground station, and
    increasing across invocations, which a receiver may use to discard old commands)."""
    return (time.time_ns() if now_ns is None else now_ns) // 1000


@dataclass
class AckTally:
    """Which agents were asked, what each answered, and the verdict (pure).

    ``expected`` is fixed when the command is published: the alive agents then (or the
    target). An expected agent whose token disappears before answering is ``left``."""

    cmd: str
    seq: int
    expected: frozenset[int]
    target: int = 0
    accepted: dict[int, str] = field(default_factory=dict)
    refused: dict[int, str] = field(default_factory=dict)
    left: set[int] = field(default_factory=set)
    unexpected: dict[int, bool] = field(default_factory=dict)  # acks from agents not asked
    foreign: int = 0  # acks of other commands / seqs (another ground station)
    forged: int = 0  # acks whose agent is not the one their key names (dropped)
    leader_was_running: bool | None = None  # start only: None = leader not heard before
    leader_running: bool = False
    leader_started: bool = False  # its mission_start event arrived

    def on_ack(self, ack: CommandAck) -> None:
        if ack.seq != self.seq or ack.cmd != self.cmd:
            self.foreign += 1
            return
        if ack.agent not in self.expected:
            self.unexpected[ack.agent] = ack.ok
            return
        if ack.agent in self.accepted or ack.agent in self.refused:
            return  # a repeat answered twice
        (self.accepted if ack.ok else self.refused)[ack.agent] = ack.detail

    def on_left(self, agent: int) -> None:
        if agent in self.expected and agent not in self.accepted and agent not in self.refused:
            self.left.add(agent)

    def on_leader(self, running: bool, mission_start: bool = False) -> None:
        self.leader_running = self.leader_running or running
        self.leader_started = self.leader_started or mission_start

    @property
    def pending(self) -> set[int]:
        return set(self.expected) - set(self.accepted) - set(self.refused) - self.left

    @property
    def leader_ok(self) -> bool:
        return self.cmd != "start" or self.leader_running or self.leader_started

    def done(self) -> bool:
        return not self.pending and self.leader_ok

    def ok(self) -> bool:
        """Every expected agent accepted (and, for start, the mission clock runs)."""
        if not self.expected and self.cmd != "start":
            return False
        return set(self.accepted) == set(self.expected) and self.leader_ok

    def _answer(self, a: int) -> str:
        if a in self.accepted:
            return "accepted" + (f" ({self.accepted[a]})" if self.accepted[a] else "")
        if self.refused.get(a, "").startswith("failed"):  # the vehicle did not do it
            return f"FAILED{self.refused[a][6:]}"
        if a in self.refused:
            return f"REFUSED ({self.refused[a] or 'no reason given'})"
        return "left the swarm before answering" if a in self.left else "no answer"

    def report(self) -> list[str]:
        """Human-readable result, one line per agent."""
        to = "every agent" if self.target == 0 else f"agent {self.target}"
        failed = sum(1 for d in self.refused.values() if d.startswith("failed"))
        refused = len(self.refused) - failed
        lines = [f"{self.cmd} #{self.seq} to {to}: {len(self.accepted)}/{len(self.expected)} "
                 f"accepted" + (f", {failed} failed" if failed else "")
                 + (f", {refused} refused" if refused else "")
                 + (f", {len(self.pending)} no answer" if self.pending else "")
                 + (f", {len(self.left)} left" if self.left else "")]
        if not self.expected:
            lines.append("  no agent alive in the swarm (no alive/<id> liveliness token)"
                         if self.target == 0 else "")
        lines += [f"  agent {a}: {self._answer(a)}" for a in sorted(self.expected)]
        if self.forged:
            lines.append(f"  {self.forged} forged ack(s) dropped (agent not the one its "
                         "ack/<id> key names)")
        for a, ok in sorted(self.unexpected.items()):
            lines.append(f"  agent {a}: {'accepted' if ok else 'refused'} (joined after the "
                         "command was sent)")
        if self.cmd == "start":
            if self.leader_started:
                lines.append("  leader: mission clock started (mission_start event)")
            elif self.leader_running and self.leader_was_running:
                lines.append("  leader: mission clock was already running")
            elif self.leader_running:
                lines.append("  leader: mission clock running")
            elif self.leader_was_running is None:
                lines.append("  leader: not heard (no leader/state) - mission not started")
            else:
                lines.append("  leader: still waiting - did it run with --wait start|ready?")
        return [ln for ln in lines if ln]


def _matching(pub: Any) -> bool:
    """A publisher's matching status (the status object itself is always truthy)."""
    st = pub.matching_status
    return bool(getattr(st, "matching", st))


SETTLE_QUIET_S = 0.3  # membership is settled once no token came or went for this long
SETTLE_MAX_S = 1.5  # ... or after this long in any case
POLL_S = 0.02


def membership_settled(now: float, t0: float, last_change: float, matching: bool,
                       target: int, alive: Collection[int]) -> bool:
    """Whether to stop waiting for the liveliness history and publish (pure).

    The history of ``alive/<id>`` tokens arrives asynchronously, so an immediate view can be
    empty: wait until it has been quiet for :data:`SETTLE_QUIET_S` (counted from ``t0`` too),
    the command publisher matches a subscriber, and there is someone to ask (the target, or
    at least one alive agent). :data:`SETTLE_MAX_S` bounds the wait in the caller."""
    quiet = now - last_change >= SETTLE_QUIET_S and now - t0 >= SETTLE_QUIET_S
    return quiet and matching and bool(target or alive)


class _Exchange:
    """The zenoh entities of one command exchange and the polls over them (bytes only).

    Declared on ``stack``, so leaving it undeclares them in reverse order, also when a
    declaration half-way fails."""

    def __init__(self, session: zenoh.Session, keys: Keys, stack: ExitStack,
                 clock: Callable[[], float]) -> None:
        self.keys = keys
        self.clock = clock
        self.forged = 0  # acks dropped by the sender binding
        self.joins: deque[tuple[int, bool]] = deque()
        self.alive: set[int] = set()
        ring = zenoh.handlers.RingChannel

        def declared(entity: Any) -> Any:
            stack.callback(entity.undeclare)
            return entity

        declared(session.liveliness().declare_subscriber(keys.alive("*"), self._on_alive,
                                                          history=True))
        self.acks = declared(session.declare_subscriber(keys.ack("*"), ring(1024)))
        self.leader = declared(session.declare_subscriber(keys.leader(), ring(4)))
        self.leader_ev = declared(session.declare_subscriber(keys.events("leader"), ring(64)))
        self.pub = declared(session.declare_publisher(
            keys.cmd(), congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH))
        self.last_change = clock()  # of the membership view: no change seen yet

    def _on_alive(self, sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        a = agent_of_key(str(sample.key_expr))
        if a is not None:
            self.joins.append((a, sample.kind == zenoh.SampleKind.PUT))

    def matching(self) -> bool:
        return _matching(self.pub)

    def put(self, command: Command) -> None:
        self.pub.put(encode(command))

    def poll_alive(self) -> list[tuple[int, bool]]:
        """(agent, came) for each token change since the last poll; updates ``alive``."""
        out = []
        while self.joins:
            a, up = self.joins.popleft()
            (self.alive.add if up else self.alive.discard)(a)
            out.append((a, up))
            self.last_change = self.clock()
        return out

    def poll_acks(self) -> list[CommandAck]:
        """The acks that arrived; one whose agent is not its ``ack/<id>`` key's is dropped
        and counted (``forged``): only agent i may answer for agent i."""
        out = []
        for key, m in _drain_keyed(self.acks):
            if not isinstance(m, CommandAck):
                continue
            if sender_mismatch(self.keys.root, key, m) is not None:
                self.forged += 1
                continue
            out.append(m)
        return out

    def poll_leader(self) -> tuple[bool | None, bool]:
        """(running: None if no leader state arrived, mission_start event seen)."""
        running: bool | None = None
        for m in _drain(self.leader):
            if isinstance(m, LeaderState):
                running = m.running or bool(running)
        started = any(isinstance(m, Event) and m.kind == EventKind.MISSION_START
                      and sender_mismatch(self.keys.root, k, m) is None
                      for k, m in _drain_keyed(self.leader_ev))
        return running, started


def _drain(sub: Any) -> list[Any]:
    """Every message waiting on a RingChannel subscriber; undecodable payloads dropped."""
    return [m for _, m in _drain_keyed(sub)]


def _drain_keyed(sub: Any) -> list[tuple[str, Any]]:
    """(key, message) of every message waiting on ``sub``; undecodable payloads dropped."""
    out = []
    while (smp := sub.try_recv()) is not None:
        try:
            out.append((str(smp.key_expr), decode(smp.payload.to_bytes())))
        except WireError:
            continue
    return out


def send_command(session: zenoh.Session, keys: Keys, cmd: str, target: int = 0,
                 timeout_s: float = 5.0, retry_s: float = 1.0, seq: int | None = None,
                 clock: Callable[[], float] = time.monotonic, arm: bool = False) -> AckTally:
    """Publish ``cmd`` and collect the answers until all expected agents answered or
    ``timeout_s`` passed; returns the tally (``tally.ok()`` is the verdict). ``arm``
    (resume): the agents may arm a disarmed vehicle."""
    if cmd not in COMMANDS:
        raise CommandError(f"command {cmd!r}: expected one of {', '.join(COMMANDS)}")
    with ExitStack() as stack:
        ex = _Exchange(session, keys, stack, clock)
        t0 = clock()
        deadline = t0 + timeout_s
        leader_running = _settle(ex, t0, min(deadline, t0 + SETTLE_MAX_S), target)
        if not ex.matching():
            raise CommandError(f"nobody subscribes to {keys.cmd()} (no agent or leader of "
                               "this swarm is reachable: swarm name? endpoint?)")
        expected = frozenset({target} if target else ex.alive)
        tally = AckTally(cmd, seq if seq is not None else new_seq(), expected, target,
                         leader_was_running=leader_running)
        ex.put(Command(cmd, tally.seq, target, arm))
        _collect(ex, tally, deadline, retry_s, arm)
        return tally


def _settle(ex: _Exchange, t0: float, until: float, target: int) -> bool | None:
    """Poll membership and the leader until :func:`membership_settled` or ``until``;
    returns whether the leader's mission clock ran (None: no leader state heard)."""
    leader_running: bool | None = None
    while ex.clock() < until:
        ex.poll_alive()
        r, _ = ex.poll_leader()
        if r is not None:
            leader_running = r
        if membership_settled(ex.clock(), t0, ex.last_change, ex.matching(), target, ex.alive):
            break
        time.sleep(POLL_S)
    return leader_running


def _collect(ex: _Exchange, tally: AckTally, deadline: float, retry_s: float,
             arm: bool = False) -> None:
    """Feed acks, departures and the leader's state into ``tally`` until it is done or
    ``deadline``; every ``retry_s`` the command (same seq) goes again to each agent that
    has not answered, addressed to it alone."""
    next_retry = ex.clock() + retry_s
    while True:
        for a, up in ex.poll_alive():
            if not up:
                tally.on_left(a)
        for ack in ex.poll_acks():
            tally.on_ack(ack)
        tally.forged = ex.forged
        r, started = ex.poll_leader()
        tally.on_leader(bool(r), started)
        if tally.done() or ex.clock() >= deadline:
            return
        if ex.clock() >= next_retry:
            for a in sorted(tally.pending):
                ex.put(Command(tally.cmd, tally.seq, a, arm))
            next_retry = ex.clock() + retry_s
        time.sleep(POLL_S)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="goalswap command", description=__doc__.split("\n")[0])
    ap.add_argument("cmd", choices=COMMANDS)
    ap.add_argument("--target", type=count(0, MAX_AGENT_ID, "an agent id"), default=0,
                    help="one agent id (default 0: every agent)")
    ap.add_argument("--swarm", default="default", type=key_segment,
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--timeout", type=number(0.05, 3600.0, unit="s"), default=5.0,
                    help="wait for acks this long [s] (0.05..3600)")
    ap.add_argument("--retry", type=number(0.05, 3600.0, unit="s"), default=1.0,
                    help="repeat the command to agents that have not answered after this "
                         "many seconds [s]")
    ap.add_argument("--arm", action="store_true",
                    help="resume: arm a vehicle that is disarmed (e.g. after a plant or "
                         "autopilot restart) and re-enter OFFBOARD")
    add_secure_argument(ap, GROUND)
    args = ap.parse_args(argv)
    resolve_secure(ap, args, GROUND, insecure_default=DEFAULT_ROUTER)
    try:
        keys = Keys(args.swarm)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    session = open_session(args.mode, connect=args.zenoh, creds=args.creds)
    try:
        tally = send_command(session, keys, args.cmd, args.target, args.timeout, args.retry,
                             arm=args.arm)
    finally:
        session.close()
    print("\n".join(tally.report()), flush=True)
    return 0 if tally.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
