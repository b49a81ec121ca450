"""``goalswap command start|pause|resume|hold|land``: a ground command over zenoh, and its acks.

Publishes a :class:`gscommon.wire.Command` on ``gs/<swarm>/cmd`` (BLOCK congestion control)
with a fresh sequence number and waits for a :class:`CommandAck` on ``ack/<id>`` from every
agent that holds an ``alive/<id>`` token (or from ``--target``). Prints who accepted, who
refused and who did not answer; exit 0 if every expected agent accepted, 1 otherwise.

What acts on what (agent/runtime/main.py, agent/runtime/leader.py):
  pause   agents stop initiating/accepting goal exchanges (telemetry ``assignment`` off)
  resume  assignment back on, hold cleared, a vehicle that left OFFBOARD re-engages
  hold    agents stop commanding and ask their vehicle to hold position
  land    agents ask their vehicle to land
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

The decisions (who is expected, what counts as done, the verdict) are in the pure
:class:`AckTally`; :func:`send_command` only moves bytes.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from agent.runtime.zsession import DEFAULT_ROUTER, open_session
from gscommon.errors import GoalswapError
from gscommon.keys import Keys, agent_of_key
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

__all__ = ["AckTally", "CommandError", "main", "new_seq", "send_command"]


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

    def report(self) -> list[str]:
        """Human-readable result, one line per agent."""
        to = "every agent" if self.target == 0 else f"agent {self.target}"
        lines = [f"{self.cmd} #{self.seq} to {to}: {len(self.accepted)}/{len(self.expected)} "
                 f"accepted" + (f", {len(self.refused)} refused" if self.refused else "")
                 + (f", {len(self.pending)} no answer" if self.pending else "")
                 + (f", {len(self.left)} left" if self.left else "")]
        if not self.expected:
            lines.append("  no agent alive in the swarm (no alive/<id> liveliness token)"
                         if self.target == 0 else "")
        for a in sorted(self.expected):
            if a in self.accepted:
                lines.append(f"  agent {a}: accepted" + (f" ({self.accepted[a]})"
                                                         if self.accepted[a] else ""))
            elif a in self.refused:
                lines.append(f"  agent {a}: REFUSED ({self.refused[a] or 'no reason given'})")
            elif a in self.left:
                lines.append(f"  agent {a}: left the swarm before answering")
            else:
                lines.append(f"  agent {a}: no answer")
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


def send_command(session: zenoh.Session, keys: Keys, cmd: str, target: int = 0,
                 timeout_s: float = 5.0, retry_s: float = 1.0, seq: int | None = None,
                 clock: Callable[[], float] = time.monotonic) -> AckTally:
    """Publish ``cmd`` and collect the answers until all expected agents answered or
    ``timeout_s`` passed; returns the tally (``tally.ok()`` is the verdict)."""
    if cmd not in COMMANDS:
        raise CommandError(f"command {cmd!r}: expected one of {', '.join(COMMANDS)}")
    joins: deque[tuple[int, bool]] = deque()

    def on_alive(sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        a = agent_of_key(str(sample.key_expr))
        if a is not None:
            joins.append((a, sample.kind == zenoh.SampleKind.PUT))

    ring = zenoh.handlers.RingChannel
    entities: list[Any] = []
    try:
        liv = session.liveliness().declare_subscriber(keys.alive("*"), on_alive, history=True)
        entities.append(liv)
        acks = session.declare_subscriber(keys.ack("*"), ring(1024))
        entities.append(acks)
        leader = session.declare_subscriber(keys.leader(), ring(4))
        entities.append(leader)
        leader_ev = session.declare_subscriber(keys.events("leader"), ring(64))
        entities.append(leader_ev)
        pub = session.declare_publisher(keys.cmd(),
                                        congestion_control=zenoh.CongestionControl.BLOCK,
                                        priority=zenoh.Priority.INTERACTIVE_HIGH)
        entities.append(pub)
        t0 = clock()
        deadline = t0 + timeout_s
        alive: set[int] = set()
        last_change = t0
        leader_running: bool | None = None

        def poll_alive() -> list[tuple[int, bool]]:
            nonlocal last_change
            out = []
            while joins:
                a, up = joins.popleft()
                (alive.add if up else alive.discard)(a)
                out.append((a, up))
                last_change = clock()
            return out

        def poll_leader() -> tuple[bool | None, bool]:
            running: bool | None = None
            started = False
            while (smp := leader.try_recv()) is not None:
                try:
                    m = decode(smp.payload.to_bytes())
                except WireError:
                    continue
                if isinstance(m, LeaderState):
                    running = m.running or bool(running)
            while (smp := leader_ev.try_recv()) is not None:
                try:
                    m = decode(smp.payload.to_bytes())
                except WireError:
                    continue
                if isinstance(m, Event) and m.kind == "mission_start":
                    started = True
            return running, started

        # membership: liveliness history arrives asynchronously (an immediate view can be
        # empty): settle until it has been quiet for 0.3 s, at most 1.5 s; meanwhile the
        # publisher must match a subscriber on cmd (agents, leader) before we publish
        settle_until = min(deadline, t0 + 1.5)
        while clock() < settle_until:
            poll_alive()
            r, _ = poll_leader()
            if r is not None:
                leader_running = r
            quiet = clock() - last_change >= 0.3 and clock() - t0 >= 0.3
            if quiet and _matching(pub) and (target or alive):
                break
            time.sleep(0.02)
        if not _matching(pub):
            raise CommandError(f"nobody subscribes to {keys.cmd()} (no agent or leader of "
                               "this swarm is reachable: swarm name? endpoint?)")
        expected = frozenset({target} if target else alive)
        tally = AckTally(cmd, seq if seq is not None else new_seq(), expected, target,
                         leader_was_running=leader_running)
        pub.put(encode(Command(cmd, tally.seq, target)))
        next_retry = clock() + retry_s
        while True:
            for a, up in poll_alive():
                if not up:
                    tally.on_left(a)
            while (smp := acks.try_recv()) is not None:
                try:
                    m = decode(smp.payload.to_bytes())
                except WireError:
                    continue
                if isinstance(m, CommandAck):
                    tally.on_ack(m)
            r, started = poll_leader()
            tally.on_leader(bool(r), started)
            if tally.done() or clock() >= deadline:
                break
            if clock() >= next_retry:
                for a in sorted(tally.pending):
                    pub.put(encode(Command(cmd, tally.seq, a)))
                next_retry = clock() + retry_s
            time.sleep(0.02)
        return tally
    finally:
        for ent in reversed(entities):
            ent.undeclare()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="goalswap command", description=__doc__.split("\n")[0])
    ap.add_argument("cmd", choices=COMMANDS)
    ap.add_argument("--target", type=int, default=0, help="one agent id (default: every agent)")
    ap.add_argument("--swarm", default="default", help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--timeout", type=float, default=5.0, help="wait for acks this long [s]")
    ap.add_argument("--retry", type=float, default=1.0,
                    help="repeat the command to agents that have not answered after this "
                         "many seconds [s]")
    args = ap.parse_args(argv)
    if args.target < 0:
        raise CommandError(f"--target {args.target}: expected an agent id >= 1")
    if not args.timeout > 0 or not args.retry > 0:
        raise CommandError("--timeout and --retry must be positive seconds")
    try:
        keys = Keys(args.swarm)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    session = open_session(args.mode, connect=args.zenoh or [DEFAULT_ROUTER])
    try:
        tally = send_command(session, keys, args.cmd, args.target, args.timeout, args.retry)
    finally:
        session.close()
    print("\n".join(tally.report()), flush=True)
    return 0 if tally.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
