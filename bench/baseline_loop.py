"""Baseline for bench_agent.py: a bare asyncio 100 Hz loop, optionally with an open zenoh
client session (and a liveliness token), measured by its own process_time.

    .venv/bin/python bench/baseline_loop.py [--zenoh tcp/127.0.0.1:7447] [--seconds 10]
"""

from __future__ import annotations

import argparse
import asyncio
import time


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
    args = ap.parse_args()
    session = None
    if args.zenoh:
        from agent.runtime.zsession import open_session

        session = open_session("client", [args.zenoh])
        session.liveliness().declare_token("gs/baseline/alive/0")
    pct = asyncio.run(loop(args.seconds, args.rate))
    print(f"baseline asyncio {args.rate:.0f} Hz loop{' + zenoh session' if session else ''}: "
          f"{pct:.1f} % of one core")
    if session is not None:
        session.close()


if __name__ == "__main__":
    main()
