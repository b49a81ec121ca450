"""The follower's loop statistics for telemetry (pure; the clocks are passed in): tick
rate and lateness, estimate rate and latency, CPU share."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

__all__ = ["LoopReport", "LoopStats", "percentile"]


def percentile(ordered: list[float], q: float) -> float:
    """numpy.percentile's default (linear) of an ascending non-empty list, without the
    array round trip (telemetry runs at 10 Hz over up to 2000 samples)."""
    pos = (len(ordered) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return float(ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo))


@dataclass(frozen=True)
class LoopReport:
    loop_hz: float  # ticks per second over the last ~1 s (0 until 0.5 s are covered)
    late_p50_ms: float
    late_p99_ms: float
    rx_per_s: float  # estimates received per second
    lat_p50_ms: float  # estimate latency; -1 before any was received
    lat_p99_ms: float
    cpu_pct: float  # this process' CPU since the last >= 1 s window, % of one core


@dataclass
class LoopStats:
    """Fed by the tick (:meth:`tick`, :meth:`estimate`), read by telemetry
    (:meth:`report`, which recomputes the percentiles every ``pct_every`` calls)."""

    wall_s: float  # monotonic clock at start
    cpu_s: float  # process CPU time at start
    pct_every: int = 5
    n_loops: int = 0
    rx_count: int = 0
    late_ms: deque[float] = field(default_factory=lambda: deque(maxlen=200))
    lat_ms: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    _hist: deque[tuple[float, int, int]] = field(default_factory=deque)
    _pcts: tuple[float, float, float, float] = (0.0, 0.0, -1.0, -1.0)
    _reports: int = 0

    def tick(self, late_ms: float) -> None:
        self.n_loops += 1
        self.late_ms.append(late_ms)

    def estimate(self, latency_ms: float) -> None:
        self.rx_count += 1
        self.lat_ms.append(latency_ms)

    def report(self, now_s: float, cpu_s: float) -> LoopReport:
        if self._reports % self.pct_every == 0:
            late = sorted(self.late_ms) or [0.0]
            lat = sorted(self.lat_ms) or [-1.0]
            self._pcts = (percentile(late, 50), percentile(late, 99), percentile(lat, 50),
                          percentile(lat, 99))
        self._reports += 1
        hist = self._hist
        hist.append((now_s, self.n_loops, self.rx_count))
        while hist[0][0] < now_s - 1.05:
            hist.popleft()
        span = hist[-1][0] - hist[0][0]
        ticks = (hist[-1][1] - hist[0][1]) / span if span >= 0.5 else 0.0
        rx = (hist[-1][2] - hist[0][2]) / max(span, 0.1)
        cpu_pct = 100.0 * (cpu_s - self.cpu_s) / max(now_s - self.wall_s, 1e-6)
        if now_s - self.wall_s >= 1.0:
            self.wall_s, self.cpu_s = now_s, cpu_s
        p = self._pcts
        return LoopReport(float(ticks), p[0], p[1], float(rx), p[2], p[3], cpu_pct)
