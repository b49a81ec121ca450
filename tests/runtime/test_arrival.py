"""Swap messages and ground commands are handled when they arrive, not at the next tick:
the zenoh callback (agent/runtime/endpoints.py ``Arrivals``) wakes the event loop, which
runs the follower's handler between ticks (agent/runtime/main.py ``Agent._on_arrival``).
A real asyncio loop and a thread standing in for zenoh's; the session is a fake."""

from __future__ import annotations

import asyncio
import threading
import time
from types import SimpleNamespace
from typing import Any

from agent.core.swap_messages import Prepare, TxnId
from agent.runtime.endpoints import Arrivals
from agent.runtime.main import Agent
from gscommon.wire import Command, Estimate, Swap, decode, encode
from tests.runtime.test_agent_subscriptions import _agent

US = 1_000_000


def _sample(key: str, payload: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))


def _from_thread(fn: Any, *args: Any) -> None:
    """Call ``fn(*args)`` on another thread, as zenoh calls a subscriber's callback."""
    th = threading.Thread(target=fn, args=args)
    th.start()
    th.join()


def test_one_wakeup_per_burst_and_a_sample_during_a_drain_is_not_left_behind():
    async def go() -> tuple[list[int], int]:
        loop = asyncio.get_running_loop()
        arr = Arrivals(8)
        drained: list[int] = []
        done = asyncio.Event()

        def handler() -> None:
            n = 0
            while arr.try_recv() is not None:
                n += 1
            drained.append(n)
            if len(drained) == 1:  # zenoh's thread appends after this drain emptied it
                _from_thread(arr.on_sample, "late")
            else:
                done.set()

        arr.wake_with(loop, handler)

        def burst() -> None:
            for i in range(5):
                arr.on_sample(i)

        _from_thread(burst)
        await asyncio.wait_for(done.wait(), 2.0)
        return drained, arr.wakeups

    drained, wakeups = asyncio.run(go())
    assert drained == [5, 1]  # the burst in one drain; the late sample got its own wake-up
    assert wakeups == 2


def test_a_full_inbox_drops_the_oldest_and_counts_it():
    arr = Arrivals(3)
    for i in range(5):
        arr.on_sample(i)  # no loop bound yet (start-up): samples only queue
    assert [arr.try_recv() for _ in range(4)] == [2, 3, 4, None]
    assert arr.dropped == 2 and arr.wakeups == 0


def _prepare_from_2(t_s: float) -> bytes:
    """Agent 2's PREPARE of a swap with agent 1 (Example 1: slots 2 <-> 1)."""
    prep = Prepare(TxnId(1, 1), t_s, 0, 1, 0, 0, 0, (), (0.0, 0.0), (0.0, 0.0),
                   (0.0,) * 6, (0,), 1.0, 0.5)
    return encode(Swap(2, 1, prep.to_dict()))


def _run_between_ticks(ag: Agent, samples: list[tuple[str, str, bytes]],
                       until: Any) -> float:
    """Deliver ``samples`` ((inbox, key, payload); inbox "swap" or "cmd") from a zenoh-like
    thread to ``ag`` on a running loop that has no tick at all, until ``until()``; the
    seconds it took. The loop's exception handler must stay silent."""
    async def go() -> float:
        loop = asyncio.get_running_loop()
        errors: list[object] = []
        loop.set_exception_handler(lambda lp, ctx: errors.append(ctx))
        ag.listen_on_arrival(loop)
        t0 = time.monotonic()

        def deliver() -> None:
            for inbox, key, payload in samples:
                sub = ag.io.swap_sub if inbox == "swap" else ag.io.cmd_sub
                sub.on_sample(_sample(key, payload))

        _from_thread(deliver)
        while not until():
            assert time.monotonic() - t0 < 2.0, "not handled without a tick"
            await asyncio.sleep(0)
        assert not errors, errors
        return time.monotonic() - t0

    return asyncio.run(go())


def test_a_prepare_arriving_between_ticks_is_answered_before_the_next_tick(pentagon):
    ag, ses = _agent(pentagon, 1)
    took_s = _run_between_ticks(ag, [("swap", "gs/t/swap/1/2", _prepare_from_2(time.time()))],
                                lambda: "put gs/t/swap/2/1" in ses.log)
    assert took_s < ag.period_s  # answered well within what waiting for a tick could cost
    assert ag.counters["swap_rx_arrival"] == 1 and ag.counters["swap_rx_tick"] == 0
    assert ag.counters["swap_tx"] == 1  # the vote went out from the handler


def test_a_command_arriving_between_ticks_is_acted_on_and_acked(pentagon):
    ag, ses = _agent(pentagon, 1)
    acks: list[bytes] = []
    ag.io.ack_pub = SimpleNamespace(put=acks.append)
    ag._event = lambda kind, **data: None  # type: ignore[method-assign]
    seq = time.time_ns() // 1000
    _run_between_ticks(ag, [("cmd", "gs/t/cmd", encode(Command("pause", seq)))],
                       lambda: bool(acks))
    assert not ag.assignment_on
    ack = decode(acks[0])
    assert (ack.cmd, ack.seq, ack.ok) == ("pause", seq, True)  # type: ignore[union-attr]


def test_bad_payloads_through_the_callback_path_are_counted_not_raised(pentagon):
    ag, ses = _agent(pentagon, 1)
    faults: list[dict[str, Any]] = []
    ag._event = lambda kind, **data: faults.append(data)  # type: ignore[method-assign]
    ag.swapper.emit = ag._event  # (it holds the bound method it was built with)
    est = Estimate(2, 1, 0, 5, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6)
    now = time.time()
    bad = [
        ("swap", "gs/t/swap/1/2", b"\xc1garbage"),  # does not decode
        ("swap", "gs/t/swap/1/2", b""),
        ("swap", "gs/t/swap/1/2", encode(est)),  # the wrong kind on a swap key
        ("swap", "gs/t/swap/1/3", encode(Swap(2, 1, {}))),  # key names 3, message 2
        ("swap", "gs/t/swap/1/2", encode(Swap(2, 1, {"kind": "nonsense"}))),  # no such kind
        ("swap", "gs/t/swap/1/2", encode(Swap(2, 1, {"kind": "prepare", "txn": "x"}))),
        ("swap", "gs/t/swap/1/2", _prepare_from_2(now + 60.0)),  # stamped a minute ahead
        ("cmd", "gs/t/cmd", b"\x00\x01"),
        ("cmd", "gs/t/cmd", encode(Command("pause", time.time_ns() // 1000 + 3600 * US))),
        ("swap", "gs/t/swap/1/2", _prepare_from_2(now)),  # and a good one after them all
    ]
    _run_between_ticks(ag, bad, lambda: "put gs/t/swap/2/1" in ses.log)
    assert ag.counters["decode_error"] == 3 and ag.counters["wrong_kind"] == 1
    assert ag.core.faults["sender_mismatch"] == 1 and ag.core.faults["future"] == 2
    assert ag.swapper.errors == 2  # two bodies that are no protocol message, as FAULT events
    assert sum(d.get("what") == "bad swap message" for d in faults) == 2
    assert ag.assignment_on  # the future-stamped pause was not obeyed
    assert ag.counters["swap_tx"] == 1  # only the good PREPARE was answered
