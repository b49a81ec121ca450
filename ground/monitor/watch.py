"""A passive observer of a swarm on zenoh: the newest telemetry, ground truth, leader
state and plant statistics (``plant/stats``) and every event, plus payload bytes per
publisher (for the monitor, ``goalswap up``, tests and benchmarks). Samples are read from
RingChannels by :meth:`drain`; nothing here blocks.

With a ``state`` (:class:`ground.monitor.state.MonitorState`) every decoded message, every
liveliness change (``alive/<id>``, ``ready/<id>``), the ground commands on ``cmd``, the
estimate beacons and every malformed payload are also handed to it; ``history=False``
stops the unbounded ``events``/``acks`` lists from growing (a long-running monitor).
Liveliness callbacks run on zenoh threads and only append to a deque.

Nothing is believed on its payload's word alone: a message whose claimed sender is not the
one its key names (gscommon/binding.py: telemetry, events, acks, estimates) is dropped and
counted (``forged``; the state logs it as a malformed payload of that source), and telemetry
or a leader state stamped in the future (telemetry: more than two 10 Hz periods + 20 ms
ahead of our wall clock; the leader: COMMAND_AHEAD_US) is dropped and counted (``future``)
before it replaces the newest one.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from ground.monitor.state import MonitorState
from gscommon.binding import COMMAND_AHEAD_US, is_future, max_ahead_us, sender_mismatch
from gscommon.keys import Keys, agent_of_key
from gscommon.plant_stats import PlantStats, decode_plant_stats, implausible
from gscommon.truth import TruthDecodeError, TruthSample, decode_truth
from gscommon.wire import (
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Telemetry,
    WireError,
    decode,
)

__all__ = ["SwarmWatch"]

# which message type belongs on which subscription (anything else there is malformed)
_EXPECTED: dict[str, type] = {"telemetry": Telemetry, "leader": LeaderState, "events": Event,
                              "acks": CommandAck, "cmd": Command, "estimates": Estimate}
TELEMETRY_AHEAD_US = max_ahead_us(0.1)  # agents publish telemetry at ~10 Hz


def _wall_us() -> int:
    return time.time_ns() // 1000


@dataclass
class SwarmWatch:
    session: zenoh.Session
    keys: Keys
    count_bytes: bool = False
    state: MonitorState | None = None
    history: bool = True
    telemetry: dict[int, Telemetry] = field(default_factory=dict)
    truth: dict[int, TruthSample] = field(default_factory=dict)
    leader: LeaderState | None = None
    plant_stats: PlantStats | None = None
    events: list[Event] = field(default_factory=list)
    acks: list[CommandAck] = field(default_factory=list)
    bytes_by_key: Counter[str] = field(default_factory=Counter)
    bad: int = 0
    forged: int = 0  # sender mismatches dropped
    future: int = 0  # telemetry / leader states stamped in our future, dropped
    wall_us: Callable[[], int] = _wall_us  # the clock stamps are compared with

    def __post_init__(self) -> None:
        ring = zenoh.handlers.RingChannel
        k = self.keys
        s = self.session
        # the leader first: truth drained in the same batch is then compared with it
        self._subs = [
            ("leader", s.declare_subscriber(k.leader(), ring(16))),
            ("telemetry", s.declare_subscriber(k.telemetry("*"), ring(1024))),
            ("truth", s.declare_subscriber(k.truth("*"), ring(1024))),
            ("events", s.declare_subscriber(k.events("*"), ring(4096))),
            ("acks", s.declare_subscriber(k.ack("*"), ring(1024))),
            ("plant", s.declare_subscriber(k.plant_stats(), ring(4))),
        ]
        self._liveliness: deque[tuple[str, str, bool]] = deque()
        self._liv_subs: list[Any] = []
        if self.state is not None:
            # a command is drained before the acks it caused (the log reads in order)
            self._subs.insert(3, ("cmd", s.declare_subscriber(k.cmd(), ring(256))))
            self._subs.append(("estimates", s.declare_subscriber(k.est_all(), ring(2048))))
            for token in ("alive", "ready"):
                pattern = k.alive("*") if token == "alive" else k.ready("*")
                self._liv_subs.append(s.liveliness().declare_subscriber(
                    pattern, self._liveliness_handler(token), history=True))
        if self.count_bytes:
            self._subs.append(("bytes", s.declare_subscriber(k.all(), ring(65536))))

    def _liveliness_handler(self, token: str) -> Callable[[zenoh.Sample], None]:
        q = self._liveliness

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
            q.append((token, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))
        return on_sample

    def drain(self) -> None:
        """Take every pending liveliness change and sample (nothing blocks)."""
        st = self.state
        while self._liveliness:
            token, key, up = self._liveliness.popleft()
            agent = agent_of_key(key)
            if st is not None:
                if agent is not None:
                    st.on_liveliness(token, agent, up)
                else:
                    st.on_malformed(f"liveliness {token}", f"key {key[-60:]!r}")
        for kind, sub in self._subs:
            while (smp := sub.try_recv()) is not None:
                buf = smp.payload.to_bytes()
                if kind == "bytes":
                    self.bytes_by_key[str(smp.key_expr)] += len(buf)
                else:
                    self._take(kind, buf, str(smp.key_expr))
        if st is not None:
            st.tick()

    def _take(self, kind: str, buf: bytes, key: str = "") -> None:
        """Decode one payload of subscription ``kind`` that arrived on ``key``, keep it and
        hand it to the state; count what does not decode, is not what ``kind`` carries,
        does not come from the sender its key names, or is stamped in our future."""
        st = self.state
        try:
            if kind == "truth":
                tr = decode_truth(buf)
                self.truth[tr.vehicle_id] = tr
                if st is not None:
                    st.on_truth(tr)
                return
            if kind == "plant":
                self._take_plant(decode_plant_stats(buf))
                return
            msg = decode(buf)
        except (WireError, TruthDecodeError) as exc:
            self._bad(kind, str(exc))
            return
        if not self._believed(kind, key, msg):
            return
        if isinstance(msg, Telemetry):
            self.telemetry[msg.agent] = msg
        elif isinstance(msg, LeaderState):
            self.leader = msg
        elif isinstance(msg, Event):
            if self.history:
                self.events.append(msg)
        elif isinstance(msg, CommandAck) and self.history:
            self.acks.append(msg)
        if st is not None:
            st.ingest(msg)

    def _take_plant(self, stats: PlantStats) -> None:
        """Keep a plant report unless it cannot be the plant's (then counted as bad)."""
        if (why := implausible(stats)) is not None:
            self._bad("plant", f"implausible statistics: {why}")
        else:
            self.plant_stats = stats

    def _believed(self, kind: str, key: str, msg: object) -> bool:
        """False (counted, and reported to the state) for a message of another type than
        ``kind`` carries, one whose claimed sender is not its key's, or telemetry / a
        leader state stamped in our future."""
        st = self.state
        if not isinstance(msg, _EXPECTED[kind]):
            self._bad(kind, f"a {type(msg).__name__} on {kind}")
            return False
        if (why := sender_mismatch(self.keys.root, key, msg)) is not None:
            self.forged += 1
            if st is not None:
                st.on_malformed(f"{kind} (sender mismatch)", why)
            return False
        if ((isinstance(msg, Telemetry) and is_future(msg.t_us, self.wall_us(),
                                                      TELEMETRY_AHEAD_US))
                or (isinstance(msg, LeaderState)
                    and is_future(msg.stamp_us, self.wall_us(), COMMAND_AHEAD_US))):
            self.future += 1
            if st is not None:
                st.on_malformed(f"{kind} (future stamp)", "stamped ahead of our clock")
            return False
        return True

    def _bad(self, kind: str, reason: str) -> None:
        self.bad += 1
        if self.state is not None:
            self.state.on_malformed(kind, reason)

    def mission_time_s(self) -> float:
        """Mission clock of the newest leader sample, -1 before the mission runs."""
        self.drain()
        ld = self.leader
        return ld.t_us * 1e-6 if ld is not None and ld.running else -1.0

    def close(self) -> None:
        for sub in self._liv_subs:
            sub.undeclare()
        self._liv_subs.clear()
        for _, sub in self._subs:
            sub.undeclare()
        self._subs.clear()
