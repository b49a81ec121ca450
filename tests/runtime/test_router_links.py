"""The router's link check (agent/runtime/router_links.py) on a fake clock: what a user of
``goalswap router --connect`` is told about each link, and that nothing is repeated."""

from __future__ import annotations

from agent.runtime.router_links import LinkReport, LinkWatch, PeerLink

EP = "tls/127.0.0.1:7447"
A = PeerLink("aa", "tls/127.0.0.1:7447")  # the router we dialled
IN = PeerLink("cc", "tls/127.0.0.1:50000")  # a router that dialled us


def _watch() -> LinkWatch:
    return LinkWatch([(EP, [])], now_s=0.0, grace_s=5.0)


def test_a_link_whose_token_arrives_is_reported_passing_once() -> None:
    w = _watch()
    assert w.update(1.0, [A], set()) == []
    assert w.update(1.5, [A], {"aa"}) == [LinkReport("passes", EP, "aa", True)]
    assert w.update(9.0, [A], {"aa"}) == []


def test_a_link_up_without_the_token_is_refused_after_the_grace_only() -> None:
    w = _watch()
    assert w.update(1.0, [A, IN], set()) == []
    assert w.update(5.9, [A, IN], set()) == []
    got = w.update(6.0, [A, IN], set())
    assert got == [LinkReport("refused", EP, "aa", True),
                   LinkReport("refused", IN.dst, "cc", False)]
    assert w.update(30.0, [A, IN], set()) == []  # said once
    # the other side was fixed (its token now arrives): said so
    assert w.update(31.0, [A, IN], {"aa", "cc"}) == [
        LinkReport("passes", EP, "aa", True), LinkReport("passes", IN.dst, "cc", False)]


def test_a_connect_endpoint_without_a_link_is_unreached_and_judged_afresh() -> None:
    w = _watch()
    assert w.update(4.9, [], set()) == []
    assert w.update(5.0, [], set()) == [LinkReport("unreached", EP, None, True)]
    assert w.update(20.0, [], set()) == []
    assert w.update(21.0, [A], {"aa"}) == [LinkReport("passes", EP, "aa", True)]
    # the link drops (the other router stopped): unreached again after the grace
    assert w.update(22.0, [], set()) == []
    assert w.update(27.0, [], set()) == [LinkReport("unreached", EP, None, True)]


def test_a_resolved_address_counts_as_the_endpoint() -> None:
    w = LinkWatch([("tls/localhost:7447", ["tls/127.0.0.1:7447"])], now_s=0.0, grace_s=5.0)
    assert w.update(1.0, [A], set()) == []  # linked: not unreached
    assert w.update(6.0, [A], set()) == [LinkReport("refused", "tls/localhost:7447", "aa",
                                                    True)]


def test_a_token_that_goes_while_the_link_stays_is_judged_again() -> None:
    w = _watch()
    assert w.update(1.0, [A], {"aa"})[0].kind == "passes"
    assert w.update(2.0, [A], set()) == []
    assert w.update(6.9, [A], set()) == []
    assert w.update(7.0, [A], set()) == [LinkReport("refused", EP, "aa", True)]
