"""Seeded impairment of the estimate samples a follower receives (``goalswap agent --impair``):
the fault campaign's loss, added delay and jitter, applied in the transport adapter (the
inbox) before a sample is decoded, so the follower core sees exactly what a lossy, slow
network would hand it.

Theory of operation: :meth:`EstimateImpairment.admit` draws, per sample, whether it is lost
(probability ``loss``) and, if not, when it is delivered: ``now + delay + U(-jitter,
+jitter)`` (never before ``now``); :meth:`EstimateImpairment.due` hands out, in delivery
order, every held sample whose time has come. Jitter larger than the spacing of a sender's
samples reorders them, which the receiver counts and drops as ``reordered`` — as it would
over a real network. Delivery happens at the receiver's next tick after the due time (the
inbox is drained once per control period). Pure: time is passed in, the random stream is
``random.Random(seed)`` so a seeded run drops and delays the same samples of the same
arrival sequence.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["MAX_DELAY_MS", "EstimateImpairment", "ImpairError", "ImpairSpec", "parse_impair"]

MAX_DELAY_MS = 10_000.0  # beyond this every sample is stale anyway (5 beacon periods)
MAX_HELD = 100_000  # bound on held samples (100 Hz x 10 neighbours x 10 s of delay)

T = TypeVar("T")


class ImpairError(ValueError):
    """A bad ``--impair`` specification (the message names the field and the value)."""


@dataclass(frozen=True)
class ImpairSpec:
    """``loss``: probability a sample is dropped, 0 <= loss < 1; ``delay_ms``, ``jitter_ms``:
    added latency and its half-width [ms]; ``seed``: the random stream's seed."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0

    def __str__(self) -> str:
        return (f"loss={self.loss:g},delay_ms={self.delay_ms:g},jitter_ms={self.jitter_ms:g},"
                f"seed={self.seed}")


_FIELDS = ("loss", "delay_ms", "jitter_ms", "seed")


def parse_impair(text: str) -> ImpairSpec:
    """``loss=0.3,delay_ms=20,jitter_ms=10,seed=7`` (any subset, any order) -> ImpairSpec.
    Raises :class:`ImpairError` naming the bad field."""
    vals: dict[str, float] = {}
    for part in text.split(","):
        name, eq, raw = part.strip().partition("=")
        if not eq or name not in _FIELDS:
            raise ImpairError(f"expected name=value with name one of {', '.join(_FIELDS)}, "
                              f"found {part.strip()!r}")
        if name in vals:
            raise ImpairError(f"{name} given twice")
        try:
            x = float(raw)
        except ValueError:
            raise ImpairError(f"{name}: expected a number, found {raw!r}") from None
        if not math.isfinite(x):
            raise ImpairError(f"{name}: expected a finite number, found {raw!r}")
        vals[name] = x
    loss = vals.get("loss", 0.0)
    if not 0.0 <= loss < 1.0:
        raise ImpairError(f"loss: expected a probability 0 <= loss < 1, found {loss:g}")
    for name in ("delay_ms", "jitter_ms"):
        if not 0.0 <= vals.get(name, 0.0) <= MAX_DELAY_MS:
            raise ImpairError(f"{name}: expected 0..{MAX_DELAY_MS:g} ms, found "
                              f"{vals[name]:g}")
    seed = vals.get("seed", 0.0)
    if seed != int(seed) or not 0 <= seed < 2**63:
        raise ImpairError(f"seed: expected an integer >= 0, found {seed:g}")
    return ImpairSpec(loss, vals.get("delay_ms", 0.0), vals.get("jitter_ms", 0.0), int(seed))


class EstimateImpairment(Generic[T]):
    """Loss, delay and jitter for a stream of received samples (see the module docstring).
    ``lost`` and ``overflow`` count what was dropped (``overflow``: more than ``MAX_HELD``
    samples held at once, which only an absurd delay at a high rate reaches)."""

    def __init__(self, spec: ImpairSpec) -> None:
        self.spec = spec
        self._rng = random.Random(spec.seed)
        self._held: list[tuple[int, int, T]] = []  # (due_us, arrival seq, sample)
        self._seq = 0
        self.lost = 0
        self.overflow = 0
        self._passthrough = spec.delay_ms == 0.0 and spec.jitter_ms == 0.0

    def admit(self, sample: T, now_us: int) -> None:
        """A sample that arrived at ``now_us`` [us]: dropped, or held until its due time."""
        sp = self.spec
        if sp.loss > 0.0 and self._rng.random() < sp.loss:
            self.lost += 1
            return
        if len(self._held) >= MAX_HELD:
            self.overflow += 1
            return
        delay_ms = sp.delay_ms
        if sp.jitter_ms > 0.0:
            delay_ms += self._rng.uniform(-sp.jitter_ms, sp.jitter_ms)
        due = now_us + max(0, int(round(delay_ms * 1000.0)))
        self._seq += 1
        heapq.heappush(self._held, (due, self._seq, sample))

    def due(self, now_us: int) -> Iterator[T]:
        """The held samples due at or before ``now_us``, in delivery-time order (arrival
        order among equal times; without delay and jitter: arrival order)."""
        held = self._held
        while held and (self._passthrough or held[0][0] <= now_us):
            yield heapq.heappop(held)[2]

    @property
    def held(self) -> int:
        return len(self._held)
