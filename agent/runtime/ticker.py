"""A fixed-rate tick on the asyncio event loop: a timer callback re-armed with
``loop.call_at`` at t0 + k h (agent/timing.py's :class:`~agent.timing.Pacer`), not a
coroutine around ``asyncio.sleep``: one event-loop iteration per tick instead of two and no
Future per tick, which is most of what a bare 100 Hz loop costs."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from agent.timing import Pacer

__all__ = ["run_ticks"]


async def run_ticks(period_s: float, tick: Callable[[float], None], stop: asyncio.Event) -> int:
    """Call ``tick(late_s)`` every ``period_s`` until ``stop`` is set; returns how often the
    schedule re-phased after falling far behind. An exception from ``tick`` ends the
    ticks and is raised here, as it would have been from a coroutine."""
    loop = asyncio.get_running_loop()
    failed: asyncio.Future[None] = loop.create_future()
    pacer = Pacer(period_s, time.monotonic())  # the default loop's clock is time.monotonic
    handle: asyncio.TimerHandle | None = None

    def fire() -> None:
        nonlocal handle
        try:
            tick(pacer.late_s(time.monotonic()))
        except Exception as exc:  # noqa: BLE001 - handed to the task, which raises it
            failed.set_exception(exc)
            return
        handle = loop.call_at(pacer.advance(time.monotonic()), fire)

    handle = loop.call_at(pacer.next_s, fire)
    stopped = asyncio.ensure_future(stop.wait())
    try:
        await asyncio.wait((failed, stopped), return_when=asyncio.FIRST_COMPLETED)
    finally:
        if handle is not None:
            handle.cancel()
        stopped.cancel()
    if failed.done():
        failed.result()
    return pacer.rephased
