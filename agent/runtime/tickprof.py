"""Opt-in CPU accounting of the control tick (``GOALSWAP_TICK_PROFILE=<seconds>`` in the
agent's environment): thread CPU time per tick phase, logged every <seconds> together with
the main thread's and the whole process' CPU, so that what the zenoh threads and the event
loop cost is visible too. For benchmarks (bench/bench_agent.py --profile); off by default,
and then it costs one attribute test per phase."""

from __future__ import annotations

import time
from collections import Counter

__all__ = ["TickProfile"]


class TickProfile:
    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self.ns: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.ticks = 0
        self._t = 0
        self._window = (time.monotonic(), time.thread_time_ns(), time.process_time_ns())

    def start(self) -> None:
        self.ticks += 1
        self._t = time.thread_time_ns()

    def mark(self, phase: str) -> None:
        t = time.thread_time_ns()
        self.ns[phase] += t - self._t
        self._t = t

    def count(self, what: str, n: int = 1) -> None:
        self.counts[what] += n

    def report(self) -> str | None:
        """A summary once per ``every_s`` (then the counters restart), else None."""
        wall0, th0, pr0 = self._window
        wall = time.monotonic() - wall0
        if wall < self.every_s or not self.ticks:
            return None
        th, pr = time.thread_time_ns(), time.process_time_ns()
        n = self.ticks
        per_tick = {k: v / n / 1e3 for k, v in sorted(self.ns.items())}
        tick_us = sum(per_tick.values())
        main_pct = (th - th0) / 1e7 / wall
        proc_pct = (pr - pr0) / 1e7 / wall
        loop_us = (th - th0) / 1e3 / n - tick_us  # event loop, telemetry, heartbeat
        other_us = (pr - pr0 - (th - th0)) / 1e3 / n  # zenoh's and pymavlink-free threads
        txt = (f"tick profile over {n} ticks: " +
               " ".join(f"{k}={v:.1f}" for k, v in per_tick.items()) +
               f" tick={tick_us:.1f} loop+tasks={loop_us:.1f} other_threads={other_us:.1f} "
               f"us/tick; main thread {main_pct:.2f} % process {proc_pct:.2f} %; per tick: " +
               " ".join(f"{k}={v / n:.2f}" for k, v in sorted(self.counts.items())))
        self.ns.clear()
        self.counts.clear()
        self.ticks = 0
        self._window = (time.monotonic(), th, pr)
        return txt
