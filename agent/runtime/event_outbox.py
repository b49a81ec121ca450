"""Events that survive a router outage: an agent's (or the leader's) events raised while its
zenoh session has no router are kept here and published when the router is back, marked
late.

Why: a zenoh client whose router is gone drops every ``put`` silently, so the ``failsafe``,
``vehicle`` and ``leader_gone`` events of the very outage the operator must learn about
never reached the monitor or the recording.

"No router" is :func:`has_router`: the session's ``info.routers_zid()`` is empty (about 2 us
a call in zenoh-python 1.x, cheap enough for every event and every telemetry period). Only a
*client* session is checked: a peer may run without any router, and then every event goes
out as before.

Rules (:class:`EventOutbox`, no zenoh of its own: the put and the check are passed in):
``publish`` sends at once when the router is there (after anything still buffered, so the
order is kept), else buffers; at most ``capacity`` events are kept, the oldest dropped and
counted. ``flush`` (the telemetry loop calls it ~10 Hz) sends the buffer once the router is
back. A late event keeps its original ``t_us`` and gets ``data["late"] = True`` and
``data["late_by_s"]`` (how long after it was raised it went out); the first one flushed
after drops also carries ``data["late_dropped"]`` (how many were lost before it).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

from gscommon.wire import Event, encode

__all__ = ["DEFAULT_CAPACITY", "EventOutbox", "has_router"]

DEFAULT_CAPACITY = 256


def has_router(session: Any, mode: str) -> Callable[[], bool]:
    """The "router reachable" check for a session opened in ``mode``: a client's router set
    is not empty; a peer or router session is always 'connected'."""
    info = getattr(session, "info", None)
    if mode != "client" or info is None:  # (None: a test's stand-in session)
        return lambda: True
    return lambda: any(True for _ in info.routers_zid())


class EventOutbox:
    """Publishes encoded events through ``put`` while ``connected()``; buffers them otherwise
    (the module docstring). ``now_us``: the wall clock (microseconds), passed in."""

    def __init__(self, put: Callable[[bytes], Any], connected: Callable[[], bool],
                 now_us: Callable[[], int], capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity {capacity}: expected >= 1")
        self._put, self._connected, self._now_us = put, connected, now_us
        self._buf: deque[Event] = deque()
        self.capacity = capacity
        self.dropped = 0  # dropped since the last flush (reported with the next late one)
        self.dropped_total = 0
        self.late_sent = 0

    @property
    def pending(self) -> int:
        return len(self._buf)

    def publish(self, ev: Event) -> None:
        if self._connected():
            self._send_buffered()
            self._put(encode(ev))
            return
        if len(self._buf) >= self.capacity:
            self._buf.popleft()
            self.dropped += 1
            self.dropped_total += 1
        self._buf.append(ev)

    def flush(self) -> None:
        """Send what is buffered once the router is back (free while nothing is)."""
        if self._buf and self._connected():
            self._send_buffered()

    def _send_buffered(self) -> None:
        now = self._now_us()
        while self._buf:
            ev = self._buf.popleft()
            data = dict(ev.data, late=True, late_by_s=round(max(0, now - ev.t_us) * 1e-6, 3))
            if self.dropped:
                data["late_dropped"] = self.dropped
                self.dropped = 0
            self._put(encode(Event(ev.agent, ev.t_us, ev.kind, data)))
            self.late_sent += 1
