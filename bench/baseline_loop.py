"""Baseline for bench_agent.py: a bare asyncio 100 Hz loop, optionally with an open zenoh
client session (and a liveliness token), measured by its own process_time.

    .venv/bin/python bench/baseline_loop.py [--zenoh tcp/127.0.0.1:7447] [--seconds 10]
                                            [--style sleep|call_at]

``sleep`` (default, the reference): a coroutine around ``asyncio.sleep``; ``call_at``: a
timer callback re-armed with ``loop.call_at``, which is how the agent ticks.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from collections.abc import Callable


async def loop_call_at(seconds: float, rate: float,
                       work: Callable[[], None] | None = None) -> float:
    """A ``loop.call_at`` tick at ``rate`` for ``seconds`` (calling ``work`` each tick):
    returns this process's CPU over the run in % of one core."""
    ev = asyncio.get_running_loop()
    period = 1.0 / rate
    done: asyncio.Future[float] = ev.create_future()
    c0, w0 = time.process_time(), time.monotonic()
    t_next = w0

    def tick() -> None:
        nonlocal t_next
        if time.monotonic() - w0 >= seconds:
            done.set_result(100.0 * (time.process_time() - c0) / (time.monotonic() - w0))
            return
        if work is not None:
            work()
        t_next += period
        ev.call_at(t_next, tick)

    ev.call_at(t_next, tick)
    return await done


async def loop(seconds: float, rate: float) -> float:
    period = 1.0 / rate
    t_next = time.monotonic()
    c0, w0 = time.process_time(), time.monotonic()
    while time.monotonic() - w0 < seconds:
        t_next += period
        await asyncio.sleep(max(0.0, t_next - time.monotonic()))
    return 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--zenoh", default=None)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--style", choices=("sleep", "call_at"), default="sleep")
    args = ap.parse_args()
    session = None
    if args.zenoh:
        from agent.runtime.zsession import open_session

        session = open_session("client", [args.zenoh])
        session.liveliness().declare_token("gs/baseline/alive/0")
    run = loop if args.style == "sleep" else loop_call_at
    pct = asyncio.run(run(args.seconds, args.rate))
    print(f"baseline asyncio {args.rate:.0f} Hz loop ({args.style})"
          f"{' + zenoh session' if session else ''}: {pct:.2f} % of one core")
    if session is not None:
        session.close()


if __name__ == "__main__":
    main()
