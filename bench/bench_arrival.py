"""One protocol hop and back through a real router: a message handled on arrival vs at the
next 10 ms tick (agent/runtime/endpoints.py ``Arrivals``, docs/architecture-notes.md
"Protocol I/O on arrival").

    .venv/bin/python bench/bench_arrival.py [--pings 200] [--work-ms 1.0]

A router, an echo process and this one (the pinger), on 127.0.0.1. The echo runs a 100 Hz
``call_at`` tick doing ``--work-ms`` of busy work (a follower's tick, roughly) and answers
every ``ping`` with a ``pong`` either from the handler its zenoh callback wakes
(``arrival``: an :class:`~agent.runtime.endpoints.Arrivals` bound to its loop, as the
follower's swap inbox and commands) or from the tick that drains it (``tick``: the
follower's swap inbox before issue 12). Pings go out one at a time, 5-25 ms apart (seeded,
at random phases of the tick); printed per mode: the round trip p50/p90/p99/max [ms].
"""

from __future__ import annotations

import argparse
import asyncio
import random
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from agent.runtime.endpoints import Arrivals
from agent.runtime.zsession import open_session
from ground.launch.processes import free_tcp_port

ROOT = Path(__file__).resolve().parents[1]
BLOCK = zenoh.CongestionControl.BLOCK


def _echo(endpoint: str, mode: str, work_s: float) -> None:
    """The echo process: answer pings on arrival or at the tick, until killed."""
    session = open_session("client", [endpoint])
    pub = session.declare_publisher("bench/pong", congestion_control=BLOCK)
    inbox = Arrivals(256)
    session.declare_subscriber("bench/ping", inbox.on_sample)

    def drain() -> None:
        while (smp := inbox.try_recv()) is not None:
            pub.put(smp.payload.to_bytes())

    async def run() -> None:
        loop = asyncio.get_running_loop()
        if mode == "arrival":
            inbox.wake_with(loop, drain)
        period_s = 0.01
        next_s = time.monotonic() + period_s

        def tick() -> None:
            nonlocal next_s
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < work_s:  # what a follower's tick costs
                pass
            drain()  # the tick drains too (belt and braces, as the follower's does)
            next_s += period_s
            loop.call_at(next_s, tick)

        loop.call_at(next_s, tick)
        await asyncio.Event().wait()

    asyncio.run(run())


def _ping(endpoint: str, n: int) -> list[float]:
    """``n`` round trips [ms], one at a time."""
    session = open_session("client", [endpoint])
    got = threading.Event()
    rtt: list[float] = []
    sent = [0.0]

    def on_pong(_smp: zenoh.Sample) -> None:
        rtt.append((time.perf_counter() - sent[0]) * 1000)
        got.set()

    sub = session.declare_subscriber("bench/pong", on_pong)
    pub = session.declare_publisher("bench/ping", congestion_control=BLOCK)
    time.sleep(1.0)  # declarations propagate
    rng = random.Random(12)
    for _ in range(n):
        got.clear()
        sent[0] = time.perf_counter()
        pub.put(b"x")
        got.wait(1.0)
        time.sleep(rng.uniform(0.005, 0.025))  # at random phases of the echo's tick
    sub.undeclare()
    pub.undeclare()
    session.close()
    return rtt


def _quantiles(xs: list[float]) -> str:
    s = sorted(xs)
    p50, p90, p99 = (s[min(len(s) - 1, int(f * len(s)))] for f in (0.5, 0.9, 0.99))
    return (f"n={len(s)}  p50 {p50:5.2f}  p90 {p90:5.2f}  p99 {p99:5.2f}  max {s[-1]:5.2f} ms"
            f"  (mean {statistics.fmean(s):5.2f})")


def main() -> None:
    if sys.argv[1:2] == ["--echo"]:  # (internal) the echo process
        _echo(sys.argv[2], sys.argv[3], float(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pings", type=int, default=200)
    ap.add_argument("--work-ms", type=float, default=1.0, help="busy work per echo tick")
    args = ap.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = subprocess.Popen([sys.executable, "-m", "ground.cli", "router", "--listen",
                               endpoint], cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)
        for mode in ("tick", "arrival"):
            echo = subprocess.Popen([sys.executable, __file__, "--echo", endpoint, mode,
                                     str(args.work_ms / 1000)], cwd=ROOT)
            try:
                time.sleep(1.0)
                print(f"{mode:>8}: round trip {_quantiles(_ping(endpoint, args.pings))}",
                      flush=True)
            finally:
                echo.kill()
                echo.wait(10)
    finally:
        router.kill()
        router.wait(10)


if __name__ == "__main__":
    main()
