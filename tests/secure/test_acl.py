"""The profile's access rules on a real secured router, tested by what arrives (zenoh denies
silently: a denied put returns normally and is never delivered).

Negative checks end on a *marker*: after the denied puts the same session puts one key it
may put; the router forwards a session's messages in order, so once the marker arrived
anything denied before it would have arrived too."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from typing import Any

import pytest
import zenoh

from agent.runtime.zsession import ZenohError, open_session
from gscommon.secure import Profile

from .conftest import SWARM

pytestmark = pytest.mark.integration

K = f"gs/{SWARM}"
WAIT_S = 5.0
GROUND_SUBS = ("ack/*", "leader/state", "events/leader")  # what goalswap command reads
FOLLOWER_TOKENS = ("alive/*", "ready/*", "leader/alive")  # what an agent watches


def FOLLOWER_SUBS(i: int) -> tuple[str, ...]:  # noqa: N802 - reads as the constant it is
    """What agent ``i`` subscribes to (agent/runtime/endpoints.py, cells.py)."""
    return ("est/0_0/*", "ctl/*", f"swap/{i}/*", "leader/state", "cmd", "events/leader",
            "telemetry/*")


class Tap:
    """Every key (and liveliness change) a session receives on ``subs`` (``tokens``), key
    expressions under the swarm (a subscription the role may not declare receives nothing,
    so each role's tap subscribes as that role's process does)."""

    def __init__(self, session: zenoh.Session, stack: ExitStack, subs: tuple[str, ...] = ("**",),
                 tokens: tuple[str, ...] = ("**",)) -> None:
        self.keys: list[str] = []
        self.tokens: list[str] = []
        self._cv = threading.Condition()
        for sub in subs:
            stack.callback(session.declare_subscriber(f"{K}/{sub}", self._on).undeclare)
        for tok in tokens:
            stack.callback(session.liveliness().declare_subscriber(
                f"{K}/{tok}", self._on_token, history=True).undeclare)

    def _on(self, s: zenoh.Sample) -> None:
        with self._cv:
            self.keys.append(str(s.key_expr))
            self._cv.notify_all()

    def _on_token(self, s: zenoh.Sample) -> None:
        with self._cv:
            self.tokens.append(str(s.key_expr))
            self._cv.notify_all()

    def wait(self, key: str, tokens: bool = False, timeout_s: float = WAIT_S) -> bool:
        seen = self.tokens if tokens else self.keys
        with self._cv:
            return self._cv.wait_for(lambda: f"{K}/{key}" in seen, timeout_s)

    def got(self, key: str) -> bool:
        return f"{K}/{key}" in self.keys


@pytest.fixture
def sessions(profile: Profile, secure_router: str) -> Iterator[Any]:
    with ExitStack() as stack:
        def open_as(role: str) -> zenoh.Session:
            s = open_session("client", [secure_router], creds=profile.role(role))
            stack.callback(s.close)
            return s

        yield open_as, stack


def _publish(session: zenoh.Session, key: str, stack: ExitStack) -> None:
    """Put through a *declared* publisher, as every goalswap process does (the ACL trap:
    a declared publisher drops everything unless it may learn the subscriptions), once it
    matches a subscriber."""
    pub = session.declare_publisher(f"{K}/{key}")
    stack.callback(pub.undeclare)
    deadline = time.monotonic() + WAIT_S
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    pub.put(b"ok")


def test_follower_cannot_publish_as_another_follower_or_the_leader(sessions: Any) -> None:
    open_as, stack = sessions
    tap = Tap(open_as("monitor"), stack)
    f3 = open_as("follower-3")
    forged = ["ctl/2", "est/0_0/2", "telemetry/2", "events/2", "ack/2", "swap/1/2",
              "leader/state", "events/leader", "cmd", "truth/2", "plant/stats"]
    for key in forged:
        f3.put(f"{K}/{key}", b"forged")
    stack.callback(f3.liveliness().declare_token(f"{K}/alive/2").undeclare)
    stack.callback(f3.liveliness().declare_token(f"{K}/leader/alive").undeclare)
    f3.put(f"{K}/ctl/3", b"marker")
    stack.callback(f3.liveliness().declare_token(f"{K}/alive/3").undeclare)
    assert tap.wait("ctl/3"), "follower-3's own ctl/3 did not arrive"
    assert tap.wait("alive/3", tokens=True), "follower-3's own alive/3 token did not arrive"
    assert [k for k in forged if tap.got(k)] == []
    assert f"{K}/alive/2" not in tap.tokens and f"{K}/leader/alive" not in tap.tokens


def test_monitor_and_recorder_cannot_put_or_declare_tokens(sessions: Any) -> None:
    open_as, stack = sessions
    tap = Tap(open_as("ground"), stack, GROUND_SUBS, ("alive/*",))
    for role in ("monitor", "recorder"):
        s = open_as(role)
        for key in ("ack/1", "leader/state", "cmd"):
            s.put(f"{K}/{key}", b"forged")
        stack.callback(s.liveliness().declare_token(f"{K}/alive/1").undeclare)
    f1 = open_as("follower-1")
    f1.put(f"{K}/ack/1", b"marker")
    assert tap.wait("ack/1")
    # the denied puts went out before the marker, from sessions on the same router; give
    # them the marker's own round trip again before judging
    time.sleep(0.2)
    assert tap.keys == [f"{K}/ack/1"]
    assert f"{K}/alive/1" not in tap.tokens


def test_each_role_can_do_what_it_needs(sessions: Any) -> None:  # noqa: PLR0915 - one flow
    open_as, stack = sessions
    f1, f2, leader, ground, plant = (open_as(r) for r in (
        "follower-1", "follower-2", "leader", "ground", "plant"))
    t1, t2 = Tap(f1, stack, FOLLOWER_SUBS(1), FOLLOWER_TOKENS), Tap(
        f2, stack, FOLLOWER_SUBS(2), FOLLOWER_TOKENS)
    tl = Tap(leader, stack, ("cmd",), ("alive/*", "ready/*"))
    tg = Tap(ground, stack, GROUND_SUBS, ("alive/*",))
    tm = Tap(open_as("monitor"), stack)
    tr = Tap(open_as("recorder"), stack)
    # follower 2's own keys, as its agent publishes them
    for key in ("ctl/2", "est/0_0/2", "telemetry/2", "events/2", "ack/2", "swap/1/2"):
        _publish(f2, key, stack)
    stack.callback(f2.liveliness().declare_token(f"{K}/alive/2").undeclare)
    stack.callback(f2.liveliness().declare_token(f"{K}/ready/2").undeclare)
    _publish(leader, "leader/state", stack)
    _publish(leader, "events/leader", stack)
    stack.callback(leader.liveliness().declare_token(f"{K}/leader/alive").undeclare)
    _publish(ground, "cmd", stack)
    for key in ("truth/1", "plant/stats", "events/plant"):
        _publish(plant, key, stack)
    for key in ("ctl/2", "est/0_0/2", "telemetry/2", "swap/1/2", "leader/state",
                "events/leader", "cmd"):
        assert t1.wait(key), f"follower-1 did not receive {key}"
    for key in ("alive/2", "ready/2", "leader/alive"):
        assert t1.wait(key, tokens=True), f"follower-1 did not see token {key}"
    # follower 1 subscribed telemetry/* and swap/1/*: it got telemetry, but follower 2 did
    # not get the swap addressed to follower 1
    assert t1.got("telemetry/2") and not t2.got("swap/1/2")
    assert tl.wait("cmd") and tl.wait("ready/2", tokens=True)
    for key in ("ack/2", "leader/state", "events/leader"):
        assert tg.wait(key), f"ground did not receive {key}"
    assert tg.wait("alive/2", tokens=True)
    for tap in (tm, tr):
        for key in ("ctl/2", "est/0_0/2", "events/2", "ack/2", "swap/1/2", "cmd",
                    "truth/1", "plant/stats", "events/plant", "leader/state"):
            assert tap.wait(key), f"monitor/recorder did not receive {key}"
        assert tap.wait("leader/alive", tokens=True)


def _refused(endpoint: str, creds: Any) -> tuple[str, float]:
    t0 = time.monotonic()
    with pytest.raises(ZenohError) as info:
        open_session("client", [endpoint], creds=creds, timeout_ms=1500)
    return str(info.value), time.monotonic() - t0


def test_no_credentials_other_ca_or_wrong_password_cannot_connect(
        profile: Profile, other_profile: Profile, secure_router: str) -> None:
    msg, took = _refused(secure_router, None)
    assert secure_router in msg and "--secure" in msg and took < 4.0
    msg, took = _refused(secure_router, other_profile.role("follower-1"))
    assert secure_router in msg and "does not verify" in msg and took < 4.0
    mine = profile.role("follower-1")
    msg, took = _refused(secure_router, dataclasses.replace(other_profile.role("follower-1"),
                                                            ca_path=mine.ca_path))
    assert "refused this role's certificate" in msg and took < 4.0
    msg, took = _refused(secure_router, dataclasses.replace(mine, password="guess"))
    assert "refused user 'follower-1' or its password" in msg and took < 5.0
    assert "guess" not in msg and mine.password not in msg


def test_plain_tcp_with_a_profile_is_refused_before_connecting(profile: Profile) -> None:
    with pytest.raises(ZenohError, match="tcp/127.0.0.1:7447 with --secure"):
        open_session("client", ["tcp/127.0.0.1:7447"], creds=profile.role("monitor"))


def test_a_second_follower_with_the_same_role_finds_the_first_ones_token(sessions: Any) -> None:
    """The duplicate-id check at an agent's start (agent/runtime/duplicate.py) is a
    liveliness query on its own alive/<id>: the ACL lets a follower make it and see the
    answer, so a second ``goalswap agent --id 3 --secure`` is refused in a secured swarm
    too; with the first gone, the query finds nothing (a restart starts)."""
    from agent.runtime.duplicate import alive_holders

    open_as, stack = sessions
    first, second = open_as("follower-3"), open_as("follower-3")
    token = first.liveliness().declare_token(f"{K}/alive/3")
    deadline = time.monotonic() + WAIT_S
    while not (held := alive_holders(second, f"{K}/alive/3")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert held == [f"{K}/alive/3"]
    token.undeclare()
    deadline = time.monotonic() + WAIT_S
    while (held := alive_holders(second, f"{K}/alive/3")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert held == []
