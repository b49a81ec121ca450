"""A passive observer of a swarm on zenoh: the newest telemetry, ground truth, leader
state and plant statistics (``plant/stats``) and every event, plus payload bytes per
publisher (for the monitor, ``goalswap up``, tests and benchmarks). Samples are read from
RingChannels by :meth:`drain`; nothing here blocks.

With a ``state`` (:class:`ground.monitor.state.MonitorState`) every decoded message, every
liveliness change (``alive/<id>``, ``ready/<id>``), the ground commands on ``cmd``, the
estimate beacons and every malformed payload are also handed to it; ``history=False``
stops the unbounded ``events``/``acks`` lists from growing (a long-running monitor).
Liveliness callbacks run on zenoh threads and only append to a deque.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from ground.monitor.state import MonitorState
from gscommon.keys import Keys, agent_of_key
from gscommon.plant_stats import PlantStats, decode_plant_stats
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
                    self._take(kind, buf)
        if st is not None:
            st.tick()

    def _take(self, kind: str, buf: bytes) -> None:
        """Decode one payload of subscription ``kind``, keep it and hand it to the state;
        count what does not decode or is not what ``kind`` carries."""
        st = self.state
        try:
            if kind == "truth":
                tr = decode_truth(buf)
                self.truth[tr.vehicle_id] = tr
                if st is not None:
                    st.on_truth(tr)
                return
            if kind == "plant":
                self.plant_stats = decode_plant_stats(buf)
                return
            msg = decode(buf)
        except (WireError, TruthDecodeError) as exc:
            self._bad(kind, str(exc))
            return
        if not isinstance(msg, _EXPECTED[kind]):
            self._bad(kind, f"a {type(msg).__name__} on {kind}")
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
