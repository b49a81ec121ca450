"""A passive observer of a swarm on zenoh: the newest telemetry, ground truth, leader
state and every event, plus payload bytes per publisher (for the monitor, tests and
benchmarks). Samples are read from RingChannels by :meth:`drain`; nothing here blocks."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import zenoh

from gscommon.keys import Keys
from gscommon.wire import CommandAck, Event, LeaderState, Telemetry, WireError, decode
from sim_plant.truth import TruthDecodeError, TruthSample, decode_truth

__all__ = ["SwarmWatch"]


@dataclass
class SwarmWatch:
    session: zenoh.Session
    keys: Keys
    count_bytes: bool = False
    telemetry: dict[int, Telemetry] = field(default_factory=dict)
    truth: dict[int, TruthSample] = field(default_factory=dict)
    leader: LeaderState | None = None
    events: list[Event] = field(default_factory=list)
    acks: list[CommandAck] = field(default_factory=list)
    bytes_by_key: Counter[str] = field(default_factory=Counter)
    bad: int = 0

    def __post_init__(self) -> None:
        ring = zenoh.handlers.RingChannel
        k = self.keys
        self._subs = [
            ("tel", self.session.declare_subscriber(k.telemetry("*"), ring(1024))),
            ("truth", self.session.declare_subscriber(k.truth("*"), ring(1024))),
            ("leader", self.session.declare_subscriber(k.leader(), ring(16))),
            ("events", self.session.declare_subscriber(k.events("*"), ring(4096))),
            ("acks", self.session.declare_subscriber(k.ack("*"), ring(1024))),
        ]
        if self.count_bytes:
            self._subs.append(("bytes", self.session.declare_subscriber(k.all(), ring(65536))))

    def drain(self) -> None:
        for kind, sub in self._subs:
            while (smp := sub.try_recv()) is not None:
                buf = smp.payload.to_bytes()
                if kind == "bytes":
                    self.bytes_by_key[str(smp.key_expr)] += len(buf)
                    continue
                try:
                    if kind == "truth":
                        tr = decode_truth(buf)
                        self.truth[tr.vehicle_id] = tr
                        continue
                    msg = decode(buf)
                except (WireError, TruthDecodeError):
                    self.bad += 1
                    continue
                if isinstance(msg, Telemetry):
                    self.telemetry[msg.agent] = msg
                elif isinstance(msg, LeaderState):
                    self.leader = msg
                elif isinstance(msg, Event):
                    self.events.append(msg)
                elif isinstance(msg, CommandAck):
                    self.acks.append(msg)

    def mission_time_s(self) -> float:
        """Mission clock of the newest leader sample, -1 before the mission runs."""
        self.drain()
        ld = self.leader
        return ld.t_us * 1e-6 if ld is not None and ld.running else -1.0

    def close(self) -> None:
        for _, sub in self._subs:
            sub.undeclare()
