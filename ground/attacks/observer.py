"""What the swarm did, seen from one read-only zenoh session (the attacks' oracle's eyes).

:class:`Observer` subscribes to every key of the swarm (``gs/<swarm>/**``) and to every
liveliness token under it, and keeps each sample raw: (wall time received [s], key, payload).
Nothing is decoded on zenoh's threads (the callback appends and returns); the judges decode
what they look at. In a secured swarm it connects with the ``monitor`` role's credentials,
which may read everything and send nothing.

It also answers the question the oracle asks first about a forged put: *did the router
deliver it?* The attacker registers each forged payload (:meth:`Observer.forged`) before
it sends it; :meth:`Observer.delivered` says whether one of them came back through the
router. A put the ACL denies never arrives (zenoh denials are silent, docs: "Test an ACL by
what arrives"); one that arrives but changes nothing was dropped by its receiver.

The mission clock is read from the leader's real samples (forged ones are ignored).
"""

from __future__ import annotations

import bisect
import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from gscommon.keys import Keys
from gscommon.wire import LeaderState, Message, WireError, decode

__all__ = ["Observer", "Sample"]

NEWEST_WITHIN_S = 2.0  # newest(): a sample older than this is no "newest" state


@dataclass(frozen=True)
class Sample:
    wall_s: float
    key: str
    payload: bytes


@dataclass
class _Store:
    samples: list[Sample] = field(default_factory=list)  # every sample, in arrival order
    # the same by the key's first segment below the swarm's root ("ctl", "events", ...):
    # the judges poll one kind over a short recent span, and scanning everything on every
    # poll starved zenoh's callback thread of the GIL (the observer fell seconds behind)
    by_top: dict[str, list[Sample]] = field(default_factory=dict)
    tokens: list[tuple[float, str, bool]] = field(default_factory=list)  # (wall, key, up)
    forged: set[bytes] = field(default_factory=set)
    leader: LeaderState | None = None  # newest real leader sample
    offset_s: float | None = None  # wall - mission clock [s]
    lock: threading.Lock = field(default_factory=threading.Lock)


def _wall(s: Sample) -> float:
    return s.wall_s


class Observer:
    """A read-only tap on swarm ``keys`` at ``endpoint`` (see the module).

    ``open_session``: the session factory (``agent.runtime.zsession.open_session`` with
    the observer's credentials already bound: the caller decides them)."""

    def __init__(self, keys: Keys, open_session: Callable[[], Any]) -> None:
        self.keys = keys
        self._open = open_session
        self._store = _Store()
        self._session: Any = None
        self._subs: list[Any] = []

    def connect(self, timeout_s: float = 20.0, alive: Callable[[], None] = lambda: None
                ) -> None:
        """Open the session once the router listens (bounded; ``alive`` raises when the
        swarm is gone)."""
        deadline = time.monotonic() + timeout_s
        while True:
            alive()
            try:
                self._session = self._open()
                break
            except Exception as exc:  # noqa: BLE001 - zenoh raises plain Exceptions
                if time.monotonic() > deadline:
                    raise ConnectionError(f"observer: no session within {timeout_s:g} s: "
                                          f"{exc}") from None
                time.sleep(0.2)
        st, leader_key = self._store, self.keys.leader()

        skip = len(self.keys.root) + 1

        def on_sample(smp: Any) -> None:  # zenoh's thread: append only
            key, payload = str(smp.key_expr), smp.payload.to_bytes()
            sample = Sample(time.time(), key, payload)
            top = key[skip:].partition("/")[0]
            with st.lock:
                st.samples.append(sample)
                st.by_top.setdefault(top, []).append(sample)
            if key == leader_key and payload not in st.forged:
                with contextlib.suppress(WireError):
                    m = decode(payload)
                    if isinstance(m, LeaderState):
                        st.leader = m
                        if m.running and st.offset_s is None:
                            st.offset_s = (m.stamp_us - m.t_us) * 1e-6

        def on_token(smp: Any) -> None:
            import zenoh

            with st.lock:
                st.tokens.append((time.time(), str(smp.key_expr),
                                  smp.kind == zenoh.SampleKind.PUT))

        s = self._session
        self._subs = [s.declare_subscriber(self.keys.all(), on_sample),
                      s.liveliness().declare_subscriber(self.keys.all(), on_token,
                                                        history=True)]

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs = []
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None

    # ------------------------------------------------------------------ forged payloads
    def forged(self, payload: bytes) -> bytes:
        """Register ``payload`` as forged (before it is sent); returns it."""
        with self._store.lock:
            self._store.forged.add(payload)
        return payload

    def delivered(self, payloads: set[bytes], after_s: float, wait_s: float) -> bool:
        """Whether one of ``payloads`` arrived after wall time ``after_s``, waiting up to
        ``wait_s`` for it."""
        deadline = time.monotonic() + wait_s
        k = 0
        while True:
            with self._store.lock:
                new = self._store.samples[k:]
            k += len(new)
            if any(s.wall_s >= after_s and s.payload in payloads for s in new):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)

    # ------------------------------------------------------------------ reading
    @property
    def leader(self) -> LeaderState | None:
        """The newest real leader sample."""
        return self._store.leader

    def mission_t(self) -> float:
        """The mission clock now [s] (-inf before it runs)."""
        off = self._store.offset_s
        return -math.inf if off is None else time.time() - off

    def wait_mission(self, t_s: float, timeout_s: float,
                     alive: Callable[[], None] = lambda: None) -> float:
        deadline = time.monotonic() + timeout_s
        while (now := self.mission_t()) < t_s:
            alive()
            if time.monotonic() > deadline:
                raise TimeoutError(f"mission time {t_s:g} s not reached within "
                                   f"{timeout_s:g} s")
            time.sleep(0.02)
        return now

    def samples(self, prefix: str, after_s: float = 0.0) -> list[Sample]:
        """Real (not forged) samples whose key starts with ``gs/<swarm>/<prefix>``."""
        full = f"{self.keys.root}/{prefix}"
        st = self._store
        with st.lock:
            bucket = st.by_top.get(prefix.partition("/")[0], [])
            snap = bucket[bisect.bisect_left(bucket, after_s, key=_wall):]
            forged = set(st.forged)
        return [s for s in snap if s.key.startswith(full) and s.payload not in forged]

    def messages(self, prefix: str, kind: type[Any], after_s: float = 0.0
                 ) -> Iterator[tuple[float, str, Any]]:
        """(wall, key, message) of the real samples under ``prefix`` that decode to
        ``kind``."""
        for s in self.samples(prefix, after_s):
            try:
                m: Message = decode(s.payload)
            except WireError:
                continue
            if isinstance(m, kind):
                yield s.wall_s, s.key, m

    def newest(self, prefix: str, kind: type[Any]) -> Any:
        """The newest real message of ``kind`` under ``prefix`` received in the last
        :data:`NEWEST_WITHIN_S` (None if none)."""
        for s in reversed(self.samples(prefix, time.time() - NEWEST_WITHIN_S)):
            with contextlib.suppress(WireError):
                m = decode(s.payload)
                if isinstance(m, kind):
                    return m
        return None

    def tokens(self, after_s: float = 0.0) -> list[tuple[float, str, bool]]:
        with self._store.lock:
            return [t for t in self._store.tokens if t[0] >= after_s]

    def wait_for(self, pred: Callable[[], Any], timeout_s: float, poll_s: float = 0.1
                 ) -> Any:
        """Poll ``pred`` every ``poll_s`` until it returns something truthy (returned) or
        ``timeout_s``. Not faster: a judge decodes what arrived since the attack, and
        polling that at 50 Hz starved zenoh's callback thread of the GIL."""
        deadline = time.monotonic() + timeout_s
        while True:
            got = pred()
            if got or time.monotonic() > deadline:
                return got
            time.sleep(poll_s)
