"""In-memory transport on a virtual clock: seeded delay, jitter (reordering), loss,
duplication and crash injection. Deterministic for a seed; holds no protocol decisions.

A payload sent at t is due at t + delay_s + U(0, jitter_s) (so payloads overtake each
other when jitter_s exceeds their spacing); it is dropped with probability ``loss`` and
copied (with its own delay) with probability ``duplicate``. ``max_consecutive_drops``
bounds the losses in a row per (src, dst) -- the fair-lossy channel the protocol's
liveness and its failure detection assume (see docs/swap-protocol.md). A crashed agent
sends nothing and receives nothing; what it sent before crashing is still delivered
(it was already on the wire); :meth:`MemLink.restart` brings an endpoint back (a new
process under the same address). Links can be cut (:meth:`MemLink.cut`, a partition): what
is sent over a cut link, or due while it is cut, is lost.

``hop_delay(payload, t, rng)`` (optional; t the send time) adds a per-payload delay [s]
drawn from the link's own seeded generator -- the measured field distribution of
ground/sim/latency.py, per message kind and send time -- on top of ``delay_s`` and the
jitter. ``fifo`` keeps every (src, dst) link in send order, as one zenoh publisher's
samples through one router are: a payload is not due before the one sent before it on its
link. With the field model this matters: a field hop's
delay is mostly the receiver's (a busy event loop, the wait for its tick), so a
retransmission does not overtake a slow original there, and must not here.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["Delivery", "LinkModel", "MemLink"]

T = TypeVar("T")


@dataclass(frozen=True)
class LinkModel:
    """How a link misbehaves. Times in seconds, probabilities in [0, 1]."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    max_consecutive_drops: int | None = None

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"LinkModel.{name}: expected a number >= 0, found {val!r}")
        for name in ("loss", "duplicate"):
            val = getattr(self, name)
            if not (math.isfinite(val) and 0 <= val <= 1):
                raise ValueError(f"LinkModel.{name}: expected a probability, found {val!r}")
        if self.max_consecutive_drops is not None and self.max_consecutive_drops < 0:
            raise ValueError("LinkModel.max_consecutive_drops: expected >= 0 or None")


@dataclass(frozen=True)
class Delivery(Generic[T]):
    t_s: float  # due time
    src: int
    dst: int
    payload: T


class MemLink(Generic[T]):
    """A seeded lossy network between integer-addressed endpoints."""

    def __init__(self, model: LinkModel, seed: int = 0,
                 hop_delay: Callable[[T, float, random.Random], float] | None = None,
                 fifo: bool = False) -> None:
        self.model = model
        self._rng = random.Random(seed)
        self._hop_delay = hop_delay
        self._last_due: dict[tuple[int, int], float] | None = {} if fifo else None
        self._heap: list[tuple[float, int, Delivery[T]]] = []
        self._seq = 0
        self._crashed: set[int] = set()
        self._cut: frozenset[tuple[int, int]] = frozenset()
        self._drops_in_row: dict[tuple[int, int], int] = {}
        self.stats = {"sent": 0, "dropped": 0, "duplicated": 0, "delivered": 0,
                      "to_crashed": 0, "cut": 0}

    def crash(self, agent: int) -> None:
        self._crashed.add(agent)

    def restart(self, agent: int) -> None:
        """``agent`` sends and receives again (a new process at the same address)."""
        self._crashed.discard(agent)

    def cut(self, links: Iterable[tuple[int, int]]) -> None:
        """The directed links (src, dst) that are down from now on (replaces the previous
        set; an empty one heals every link)."""
        self._cut = frozenset(links)

    def is_alive(self, agent: int) -> bool:
        return agent not in self._crashed

    @property
    def crashed(self) -> frozenset[int]:
        return frozenset(self._crashed)

    def send(self, t: float, src: int, dst: int, payload: T) -> None:
        """Put ``payload`` on the wire at time t (maybe dropped, delayed, duplicated)."""
        if src in self._crashed:
            return
        m = self.model
        self.stats["sent"] += 1
        key = (src, dst)
        if key in self._cut:
            self.stats["cut"] += 1
            return
        if m.loss > 0 and self._rng.random() < m.loss:
            cap = m.max_consecutive_drops
            if cap is None or self._drops_in_row.get(key, 0) < cap:
                self._drops_in_row[key] = self._drops_in_row.get(key, 0) + 1
                self.stats["dropped"] += 1
                return
        self._drops_in_row[key] = 0
        copies = 2 if m.duplicate > 0 and self._rng.random() < m.duplicate else 1
        self.stats["duplicated"] += copies - 1
        for _ in range(copies):
            due = t + m.delay_s + (self._rng.random() * m.jitter_s if m.jitter_s else 0.0)
            if self._hop_delay is not None:
                due += self._hop_delay(payload, t, self._rng)
            if self._last_due is not None:
                due = self._last_due[key] = max(due, self._last_due.get(key, due))
            self._seq += 1
            heapq.heappush(self._heap, (due, self._seq, Delivery(due, src, dst, payload)))

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def pop_due(self, t: float) -> list[Delivery[T]]:
        """Everything due at or before t, in due order (ties in send order); deliveries to
        crashed agents are discarded."""
        out: list[Delivery[T]] = []
        while self._heap and self._heap[0][0] <= t:
            d = heapq.heappop(self._heap)[2]
            if d.dst in self._crashed:
                self.stats["to_crashed"] += 1
                continue
            if (d.src, d.dst) in self._cut:
                self.stats["cut"] += 1
                continue
            self.stats["delivered"] += 1
            out.append(d)
        return out

    def in_flight(self) -> int:
        return len(self._heap)

    def pending(self) -> list[Delivery[T]]:
        """What is on the wire (for tests that schedule deliveries themselves)."""
        return [d for _, _, d in sorted(self._heap)]

    def take(self, index: int) -> Delivery[T]:
        """Remove and return the ``index``-th payload of :meth:`pending` (adversarial tests)."""
        items = sorted(self._heap)
        item = items.pop(index)
        self._heap = items
        heapq.heapify(self._heap)
        return item[2]
