"""Per-hop latency of the swap protocol, measured in the field: send stamp -> handling.

Every swap message a follower sends carries its wall-clock send time (us, 8 bytes little
endian) as the zenoh sample's *attachment* (:func:`send_stamp`): the message body and the
wire codec stay as they are, and a receiver that ignores attachments loses nothing. The
receiving inbox calls :meth:`HopStats.record` when it hands the message to the state machine
(on arrival, agent/runtime/main.py ``_on_arrival``; at a tick for what the tick drains), so
a hop's latency is everything the protocol waits for: zenoh routing, the receiver's
wake-up and its queueing. The clock is the one estimate stamps use (``time.time_ns``,
shared by the processes of one machine; across machines it is as good as their clock sync,
as the estimate latency is).

:meth:`HopStats.as_dict` goes into the agent's ``agent_stop`` event; bench/bench_hops.py pools
them across agents and runs into the simulator's latency model (ground/sim/latency.py).

Where the receiver's zenoh thread handed the sample over is known too (the callback
subscriber's arrival stamp, agent/runtime/endpoints.py ``Arrivals``), so a hop splits into
*transit* (send stamp -> zenoh thread: the sender's publish, the router, the receiver's
zenoh thread getting a core) and *wake-up* (zenoh thread -> handled: the event loop getting
the GIL and a core, or the tick, for what the tick drains); ``wake_ms`` per kind.

Nothing from the network raises: an attachment that is not 8 bytes, or a latency outside
[-1 ms, 10 s] (another machine's clock, a forger), is counted (``bad``) and not recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["HOP_KINDS", "HopStats", "read_stamp", "send_stamp"]

HOP_KINDS = ("prepare", "vote", "decision", "ack", "query")
KEEP_PER_KIND = 400  # samples kept per kind and process (an 8-20 s run sends far fewer)
_MIN_US, _MAX_US = -1000, 10_000_000  # outside: clocks that disagree, not a latency


def send_stamp(now_us: int) -> bytes:
    """The attachment of a swap message sent at ``now_us`` (wall clock, us)."""
    return int(now_us).to_bytes(8, "little", signed=True)


def read_stamp(attachment: object) -> int | None:
    """The send time [us] an attachment carries, or None (absent or not 8 bytes)."""
    if attachment is None:
        return None
    to_bytes = getattr(attachment, "to_bytes", None)  # zenoh.ZBytes
    try:
        raw = to_bytes() if callable(to_bytes) else attachment
    except (TypeError, ValueError):  # e.g. an int's to_bytes wants arguments
        return None
    if not isinstance(raw, bytes | bytearray) or len(raw) != 8:
        return None
    return int.from_bytes(raw, "little", signed=True)


@dataclass
class HopStats:
    """Latencies [us] of the swap messages one follower handled, per message kind (the
    ``kind`` of the body: prepare, vote, decision = COMMIT/ABORT, ack, query)."""

    samples_us: dict[str, list[tuple[int, int]]] = field(default_factory=dict)  # (lat, sent)
    wake_us: dict[str, list[int]] = field(default_factory=dict)  # zenoh thread -> handled
    counts: dict[str, int] = field(default_factory=dict)
    unstamped: int = 0
    bad: int = 0

    def record(self, kind: object, sent_us: int | None, now_us: int,
               arrived_us: int | None = None) -> None:
        """A message of ``kind`` sent at ``sent_us`` is handled at ``now_us``; ``arrived_us``:
        when zenoh's thread handed it over (kept as the wake-up ``now_us - arrived_us`` when
        it lies between the two)."""
        if sent_us is None:
            self.unstamped += 1
            return
        lat = now_us - sent_us
        if not isinstance(kind, str) or kind not in HOP_KINDS or not _MIN_US <= lat <= _MAX_US:
            self.bad += 1
            return
        self.counts[kind] = self.counts.get(kind, 0) + 1
        kept = self.samples_us.setdefault(kind, [])
        if len(kept) < KEEP_PER_KIND:
            kept.append((max(0, lat), sent_us))
            if arrived_us is not None and sent_us - 1000 <= arrived_us <= now_us:
                self.wake_us.setdefault(kind, []).append(now_us - arrived_us)

    def as_dict(self) -> dict[str, object]:
        """For the ``agent_stop`` event: per kind the count and the kept samples, each
        [latency ms, send time s on the wall clock] (the time places it in the mission), and
        ``wake_ms``: the wake-up part of the kept samples that have one [ms]."""
        return {"unstamped": self.unstamped, "bad": self.bad, "counts": dict(self.counts),
                "samples": {k: [[round(lat / 1000, 3), round(sent / 1e6, 4)]
                                for lat, sent in v] for k, v in self.samples_us.items()},
                "wake_ms": {k: [round(w / 1000, 3) for w in v]
                            for k, v in self.wake_us.items()}}
