"""agent/runtime/event_outbox.py: events buffered while the router is gone, published late
(a fake router flag and clock; the real router outage is tests/integration/test_event_outbox.py)."""

from __future__ import annotations

import pytest

from agent.runtime.event_outbox import EventOutbox, has_router
from gscommon.wire import Event, decode


class _Net:
    def __init__(self) -> None:
        self.up = True
        self.sent: list[Event] = []
        self.t_us = 1_000_000

    def put(self, b: bytes) -> None:
        msg = decode(b)
        assert isinstance(msg, Event)
        self.sent.append(msg)


def _outbox(net: _Net, capacity: int = 3) -> EventOutbox:
    return EventOutbox(net.put, lambda: net.up, lambda: net.t_us, capacity)


def _ev(k: int, t_us: int) -> Event:
    return Event(2, t_us, "failsafe", {"n": k})


def test_events_go_out_at_once_while_the_router_is_there():
    net = _Net()
    ob = _outbox(net)
    ob.publish(_ev(1, 5))
    assert net.sent == [_ev(1, 5)] and ob.pending == 0


def test_events_raised_without_a_router_go_out_late_and_in_order_when_it_is_back():
    net = _Net()
    ob = _outbox(net, capacity=3)
    net.up = False
    for k in range(5):  # 5 events, room for 3: the two oldest are dropped and counted
        ob.publish(_ev(k, 1_000_000 + k))
    assert net.sent == [] and ob.pending == 3 and ob.dropped_total == 2
    ob.flush()
    assert net.sent == []
    net.up, net.t_us = True, 3_500_000
    ob.publish(_ev(9, 3_500_000))  # a new one goes after the buffered ones
    assert [e.data["n"] for e in net.sent] == [2, 3, 4, 9]
    first, *_, last = net.sent
    assert first.t_us == 1_000_002  # the original timestamp is kept
    assert first.data == {"n": 2, "late": True, "late_by_s": 2.5, "late_dropped": 2}
    assert net.sent[1].data == {"n": 3, "late": True, "late_by_s": 2.5}
    assert last == _ev(9, 3_500_000)  # on time: not marked
    assert ob.late_sent == 3 and ob.pending == 0


def test_flush_sends_the_buffer_without_a_new_event():
    net = _Net()
    ob = _outbox(net)
    net.up = False
    ob.publish(_ev(1, 10))
    net.up = True
    ob.flush()
    assert [e.data["late"] for e in net.sent] == [True]


def test_peer_sessions_never_buffer_and_capacity_is_checked():
    assert has_router(object(), "peer")()
    with pytest.raises(ValueError, match="capacity 0"):
        EventOutbox(lambda b: None, lambda: True, lambda: 0, capacity=0)
