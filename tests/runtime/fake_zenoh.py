"""A stand-in for the part of zenoh.Session the follower and the leader declare on: it
logs declarations ("+key", "pub key <congestion>", "+token key", "+liv key"), puts and
undeclarations ("-..."), and can make the ``fail_at``-th declaration raise."""

from __future__ import annotations


class FakeEntity:
    """A declared zenoh entity: logs its undeclaration (and puts, for publishers)."""

    def __init__(self, ses: FakeSession, key: str, name: str) -> None:
        self.ses, self.key, self.name = ses, key, name
        self.undeclared = False

    def undeclare(self) -> None:
        self.undeclared = True
        self.ses.log.append(f"-{self.name}")

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self.ses.log.append(f"put {self.key}")

    def try_recv(self) -> None:
        return None


class FakeLiveliness:
    def __init__(self, ses: FakeSession) -> None:
        self.ses = ses

    def declare_token(self, key: str) -> FakeEntity:
        return self.ses._declare(f"token {key}", key)

    def declare_subscriber(self, key: str, handler: object, history: bool = False) -> FakeEntity:
        return self.ses._declare(f"liv {key}", key)


class FakeSession:
    """The part of zenoh.Session the follower uses; the ``fail_at``-th declaration raises."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.log: list[str] = []
        self.entities: list[FakeEntity] = []
        self.fail_at = fail_at
        self.closed = False

    def _declare(self, name: str, key: str) -> FakeEntity:
        if self.fail_at is not None and len(self.entities) == self.fail_at:
            raise RuntimeError(f"declaring {name} failed")
        ent = FakeEntity(self, key, name)
        self.entities.append(ent)
        self.log.append(f"+{name}")
        return ent

    def declare_subscriber(self, key: str, handler: object, **kw: object) -> FakeEntity:
        return self._declare(key, key)

    def declare_publisher(self, key: str, congestion_control: object = None,
                          priority: object = None, express: bool = False) -> FakeEntity:
        ent = self._declare(f"pub {key}", key)
        self.log[-1] = f"pub {key} {congestion_control}"
        return ent

    def liveliness(self) -> FakeLiveliness:
        return FakeLiveliness(self)

    def close(self) -> None:
        self.closed = True
