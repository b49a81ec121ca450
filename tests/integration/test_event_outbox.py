"""Events survive a router outage (agent/runtime/event_outbox.py) with a real zenoh router
process killed and started again on the same port: what was raised meanwhile is buffered
and reaches a subscriber of the new router, marked late, with its original timestamp."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import zenoh

from agent.runtime.event_outbox import EventOutbox, has_router
from agent.runtime.zsession import open_session
from ground.launch.processes import free_tcp_port, wait_for
from gscommon.keys import Keys
from gscommon.wire import Event, decode

pytestmark = pytest.mark.integration


def _router(ep: str) -> subprocess.Popen[bytes]:
    p = subprocess.Popen([sys.executable, "-m", "ground.cli", "router", "--listen", ep],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return p


def _now_us() -> int:
    return time.time_ns() // 1000


def test_events_raised_while_the_router_is_down_arrive_late_when_it_is_back():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    key = Keys("outbox").events(3)
    router = _router(ep)
    sessions: list[zenoh.Session] = []
    try:
        time.sleep(0.5)
        wait_for(lambda: router.poll() is None, 5, "the router")
        agent = open_session("client", [ep], timeout_ms=10_000)
        sessions.append(agent)
        pub = agent.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        connected = has_router(agent, "client")
        ob = EventOutbox(pub.put, connected, _now_us)
        wait_for(connected, 10, "the client to see its router")
        router.send_signal(signal.SIGKILL)
        router.wait(5)
        wait_for(lambda: not connected(), 15, "the client to notice the router is gone")
        raised = [Event(3, _now_us(), "failsafe", {"what": "leader_lost", "k": k})
                  for k in range(3)]
        for ev in raised:
            ob.publish(ev)
        assert ob.pending == 3  # not lost into a dead session
        router = _router(ep)
        time.sleep(0.5)
        ground = open_session("client", [ep], timeout_ms=10_000)
        sessions.append(ground)
        sub = ground.declare_subscriber(key, zenoh.handlers.RingChannel(64))
        got: list[Event] = []

        def arrived() -> bool:
            ob.flush()  # the agent's telemetry loop does this ~10 Hz
            while (smp := sub.try_recv()) is not None:
                msg = decode(smp.payload.to_bytes())
                assert isinstance(msg, Event)
                got.append(msg)
            return len(got) >= 3
        # the client reconnects by itself; until the subscriber's declaration reached it
        # the first flush may go nowhere, so wait for both before it flushes
        wait_for(lambda: connected() and bool(pub.matching_status.matching), 30,
                 "the client to reconnect to the new router")
        wait_for(arrived, 10, "the late events")
        assert [e.data["k"] for e in got] == [0, 1, 2]
        assert all(e.data["late"] is True and e.data["late_by_s"] > 0 for e in got)
        assert [e.t_us for e in got] == [e.t_us for e in raised]  # the original stamps
    finally:
        for s in reversed(sessions):
            s.close()
        if router.poll() is None:
            router.terminate()
            router.wait(10)
