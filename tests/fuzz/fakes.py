"""A zenoh session stand-in whose subscribers the fuzzer fills: the receivers under test
declare on it exactly as on a real session (their public constructors), and the fuzzer then
delivers (key, payload) samples to any declared subscriber and liveliness changes, with any
key string, to any declared liveliness handler."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import zenoh


class _Bytes:
    __slots__ = ("b",)

    def __init__(self, b: bytes) -> None:
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class Sample:
    __slots__ = ("key_expr", "payload", "kind")

    def __init__(self, key: str, payload: bytes, put: bool = True) -> None:
        self.key_expr, self.payload = key, _Bytes(payload)
        self.kind = zenoh.SampleKind.PUT if put else zenoh.SampleKind.DELETE


class Entity:
    def __init__(self, key: str) -> None:
        self.key = key
        self.q: deque[Sample] = deque()
        self.sent = 0
        self.declared = True

    def try_recv(self) -> Sample | None:
        return self.q.popleft() if self.q else None

    def put(self, payload: bytes, **_kw: object) -> None:
        self.sent += 1

    def undeclare(self) -> None:
        self.declared = False


class _Liveliness:
    def __init__(self, ses: FuzzSession) -> None:
        self.ses = ses

    def declare_token(self, key: str) -> Entity:
        return Entity(key)

    def declare_subscriber(self, key: str, handler: Callable[[Any], None],
                           history: bool = False) -> Entity:
        self.ses.liveliness_handlers.append((key, handler))
        return Entity(key)


class FuzzSession:
    info = None  # has_router(): a stand-in session counts as connected

    def __init__(self) -> None:
        self.subs: list[Entity] = []
        self.liveliness_handlers: list[tuple[str, Callable[[Any], None]]] = []

    def declare_subscriber(self, key: str, handler: object = None, **_kw: object) -> Entity:
        ent = Entity(key)
        self.subs.append(ent)
        return ent

    def declare_publisher(self, key: str, **_kw: object) -> Entity:
        return Entity(key)

    def live_subs(self) -> list[Entity]:
        self.subs = [e for e in self.subs if e.declared]
        return self.subs

    def liveliness(self) -> _Liveliness:
        return _Liveliness(self)

    def put(self, key: str, payload: bytes, **_kw: object) -> None:
        pass

    def close(self) -> None:
        pass


def concrete_key(pattern: str, tail: str) -> str:
    """A key a publisher could put on under subscription ``pattern``: wildcards replaced
    by ``tail`` (a fuzzed segment)."""
    return pattern.replace("**", tail).replace("*", tail)
