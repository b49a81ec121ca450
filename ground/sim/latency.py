"""The swap protocol's per-hop latency as the simulator models it: measured field
distributions, one per message kind, sampled per message (seeded, deterministic).

A hop is the time from a protocol message's send to its handling by the receiver's state
machine (agent/runtime/hops.py stamps and measures it in the field). The model keeps, per
kind (prepare, vote, decision = COMMIT/ABORT, ack, query), the empirical quantile function
at fixed levels, and samples by inverting it with linear interpolation between levels:
the draw reproduces the measured median and tail, not just a mean. A kind with too few
field samples uses the pooled distribution of all kinds (``"all"``). Optional *phases* give
the hops sent early in the mission their own model (the start burst: field hops are slowest
in the first 0.15 s and shorten as it passes).

:data:`FIELD_HOPS` is the shipped measurement (its ``source`` names the command, the commit
and the runs); bench/bench_hops.py measures a new one and prints it in this module's form,
or writes the JSON that ``goalswap sim --latency FILE`` reads.
"""

from __future__ import annotations

import bisect
import json
import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gscommon.errors import GoalswapError

__all__ = ["FIELD", "FIELD_HOPS", "FIELD_HOPS_14", "HOP_KINDS", "LEVELS", "HopLatency",
           "LatencyError", "SizedHops", "load_latency", "quantiles"]

HOP_KINDS = ("prepare", "vote", "decision", "ack", "query")  # as agent/runtime/hops.py
# the quantile levels kept: fine in the tail, where the field's exchanges are lost
LEVELS = (0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99, 1.0)
MIN_SAMPLES = 20  # fewer field samples of a kind: it uses the pooled distribution


class LatencyError(GoalswapError):
    """A latency model that does not validate (names the file or field)."""


def quantiles(samples_s: Sequence[float], levels: Sequence[float] = LEVELS) -> tuple[float, ...]:
    """The empirical quantiles of ``samples_s`` at ``levels`` (linear interpolation between
    order statistics, numpy's default)."""
    xs = sorted(samples_s)
    if not xs:
        raise LatencyError("no samples to take quantiles of")
    out = []
    for q in levels:
        pos = q * (len(xs) - 1)
        lo = math.floor(pos)
        hi = min(lo + 1, len(xs) - 1)
        out.append(xs[lo] + (xs[hi] - xs[lo]) * (pos - lo))
    return tuple(out)


@dataclass(frozen=True)
class HopLatency:
    """Per-kind quantile functions of the hop latency [s] at ``levels``; ``"all"`` is the
    pooled one (required), the fallback for a kind not listed. ``counts``: field samples
    behind each; ``source``: how it was measured."""

    levels: tuple[float, ...]
    quantiles_s: Mapping[str, tuple[float, ...]]
    counts: Mapping[str, int]
    source: str = ""
    # (until_s, model): a hop sent before mission time until_s (increasing) uses the first
    # such phase's model -- the start burst -- and one sent after the last uses this one
    phases: tuple[tuple[float, HopLatency], ...] = ()

    def __post_init__(self) -> None:
        lv = self.levels
        if len(lv) < 2 or lv[0] != 0.0 or lv[-1] != 1.0 or any(
                b <= a for a, b in zip(lv, lv[1:], strict=False)):
            raise LatencyError(f"levels: expected increasing from 0 to 1, found {list(lv)}")
        if "all" not in self.quantiles_s:
            raise LatencyError("quantiles: expected an 'all' entry (the pooled distribution)")
        for kind, qs in self.quantiles_s.items():
            if kind != "all" and kind not in HOP_KINDS:
                raise LatencyError(f"quantiles.{kind}: expected one of all, "
                                   f"{', '.join(HOP_KINDS)}")
            if len(qs) != len(lv):
                raise LatencyError(f"quantiles.{kind}: expected {len(lv)} values (one per "
                                   f"level), found {len(qs)}")
            if not all(math.isfinite(x) and x >= 0 for x in qs) or any(
                    b < a for a, b in zip(qs, qs[1:], strict=False)):
                raise LatencyError(f"quantiles.{kind}: expected non-decreasing seconds >= 0, "
                                   f"found {list(qs)}")

        ends = [u for u, _ in self.phases]
        if any(not math.isfinite(u) for u in ends) or any(
                b <= a for a, b in zip(ends, ends[1:], strict=False)):
            raise LatencyError(f"phases: expected increasing finite until_s, found {ends}")

    def at(self, t_s: float) -> HopLatency:
        """The model of a hop sent at mission time ``t_s``."""
        for until_s, m in self.phases:
            if t_s < until_s:
                return m
        return self

    @classmethod
    def of_timed(cls, samples: Mapping[str, Sequence[tuple[float, float]]],
                 edges_s: Sequence[float], source: str = "",
                 levels: Sequence[float] = LEVELS) -> HopLatency:
        """The model of (latency s, mission time of the send s) samples per kind, one phase
        per window before each of ``edges_s``; the last window is the model itself (all the
        samples when none was sent in it: a run whose exchanges all came early)."""
        edges = sorted(edges_s)
        bounds = [-math.inf, *edges, math.inf]

        def window(lo: float, hi: float) -> dict[str, list[float]]:
            return {k: [lat for lat, t in v if lo <= t < hi] for k, v in samples.items()}

        phases = []
        for lo, hi in zip(bounds[:-2], bounds[1:-1], strict=True):
            w = window(lo, hi)
            if any(w.values()):
                phases.append((hi, cls.of_samples(w, f"t < {hi:g} s", levels)))
        last = window(bounds[-2], math.inf)
        if not any(last.values()):  # nothing sent after the last edge: every sample serves
            last = window(-math.inf, math.inf)
        rest = cls.of_samples(last, source, levels)
        return cls(rest.levels, rest.quantiles_s, rest.counts, source, tuple(phases))

    @classmethod
    def of_samples(cls, samples_s: Mapping[str, Sequence[float]], source: str = "",
                   levels: Sequence[float] = LEVELS) -> HopLatency:
        """The model of field samples per kind [s]: a kind with fewer than MIN_SAMPLES falls
        back to the pool of all kinds."""
        pool = [x for xs in samples_s.values() for x in xs]
        qs = {"all": quantiles(pool, levels)}
        counts = {"all": len(pool)}
        for kind in HOP_KINDS:
            xs = samples_s.get(kind, ())
            if len(xs) >= MIN_SAMPLES:
                qs[kind] = quantiles(xs, levels)
                counts[kind] = len(xs)
        return cls(tuple(levels), qs, counts, source)

    def of_kind(self, kind: str) -> tuple[float, ...]:
        return self.quantiles_s.get(kind) or self.quantiles_s["all"]

    def sample_s(self, kind: str, rng: random.Random, t_s: float = math.inf) -> float:
        """One draw of the latency [s] of a ``kind`` hop sent at mission time ``t_s``
        (inverse CDF, linear between levels)."""
        m = self.at(t_s) if self.phases else self
        qs = m.of_kind(kind)
        u = rng.random()
        lv = m.levels
        k = min(bisect.bisect_right(lv, u), len(lv) - 1)
        lo, hi = lv[k - 1], lv[k]
        return qs[k - 1] + (qs[k] - qs[k - 1]) * (u - lo) / (hi - lo)

    def quantile_s(self, kind: str, q: float) -> float:
        """The model's q-quantile of a ``kind`` hop [s]."""
        qs = self.of_kind(kind)
        k = min(max(1, bisect.bisect_right(self.levels, q)), len(self.levels) - 1)
        lo, hi = self.levels[k - 1], self.levels[k]
        return qs[k - 1] + (qs[k] - qs[k - 1]) * (q - lo) / (hi - lo)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "schema": "goalswap.hops/1", "source": self.source, "levels": list(self.levels),
            "quantiles_ms": {k: [round(x * 1e3, 3) for x in v]
                             for k, v in self.quantiles_s.items()},
            "counts": dict(self.counts)}
        if self.phases:
            out["phases"] = [{"until_s": u, **m.to_dict()} for u, m in self.phases]
        return out

    @classmethod
    def from_dict(cls, d: object, where: str = "latency model") -> HopLatency:
        if not isinstance(d, Mapping) or d.get("schema") != "goalswap.hops/1":
            raise LatencyError(f"{where}: expected a map with schema 'goalswap.hops/1'")
        try:
            qs = {str(k): tuple(float(x) * 1e-3 for x in v)
                  for k, v in d["quantiles_ms"].items()}
            phases = tuple((float(ph["until_s"]), cls.from_dict(ph, f"{where}: phases"))
                           for ph in d.get("phases", ()))
            return cls(tuple(float(x) for x in d["levels"]), qs,
                       {str(k): int(v) for k, v in d.get("counts", {}).items()},
                       str(d.get("source", "")), phases)
        except LatencyError as exc:
            raise LatencyError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise LatencyError(f"{where}: expected levels and quantiles_ms lists of numbers "
                               f"({type(exc).__name__}: {exc})") from None


def load_latency(path: str | Path) -> HopLatency:
    """A model written by ``bench/bench_hops.py --write FILE``."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise LatencyError(f"{p}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise LatencyError(f"{p}: not JSON ({exc.msg}, line {exc.lineno})") from None
    return HopLatency.from_dict(data, str(p))


# Measured on this 2-core machine, 2026-12-22, on main after protocol I/O on arrival, the
# quiet start (one BLAS thread per field process) and eq. (2)'s catch-up after a stall:
#   .venv/bin/python bench/bench_hops.py --runs 5 --phases --write F
# (5 x goalswap up scenarios/pentagon.toml --headless --duration 8; 209 hops, all sent in
# the mission's first 0.25 s, where Example 1's exchanges are: p50 1.2 ms, p99 3.7 ms).
# One pooled model: split at 0.15 s / 0.25 s the windows differ by less than their scatter
# (p50 1.27 / 1.00 ms). Before (tick-polled, and the OpenBLAS workers of every follower
# spinning at mission start) the same command measured p50 14.7 ms, p99 77 ms, and 22 ms
# p50 before 0.15 s; see docs/architecture-notes.md, "How far the field may lie from the
# simulator". Re-measure after changes to the field's timing and paste the model here.
FIELD_HOPS = HopLatency.from_dict({
    "schema": "goalswap.hops/1",
    "source": "bench/bench_hops.py --runs 5 --phases (pentagon, 8 s), on arrival, one BLAS "
              "thread, 2026-12-22",
    "levels": list(LEVELS),
    "quantiles_ms": {
        "all": [0.373, 0.43, 0.523, 0.767, 1.192, 1.727, 2.283, 2.669, 3.69, 3.997],
        "prepare": [0.534, 0.623, 0.714, 0.996, 1.398, 1.939, 2.465, 2.77, 3.752, 3.997],
        "vote": [0.373, 0.433, 0.521, 0.646, 0.928, 1.235, 1.667, 1.914, 2.208, 2.281],
        "decision": [0.382, 0.403, 0.497, 0.738, 1.125, 1.681, 2.066, 2.724, 3.168, 3.315],
        "ack": [0.384, 0.404, 0.452, 0.916, 1.364, 2.012, 2.494, 3.026, 3.709, 3.713],
    },
    "counts": {"all": 209, "prepare": 52, "vote": 52, "decision": 52, "ack": 53},
})


# Example 2's size, measured the same way (2026-12-24, main 6b8d62c, router at nice -10, paper
# policy, so that the online protocol has exchanges to time):
#   .venv/bin/python bench/bench_hops.py --scenario scenarios/sphere14.toml --duration 20 \
#       --runs 4 --phases --write F
# 948 hops, p50 24 ms, p99 69 ms: a hop at N = 14 waits for a core behind 13 other
# followers, the plant and the router (docs/architecture-notes.md, "Swap commit latency at
# N = 14"), and the exchanges spread over the whole run, so there is no start phase. Three
# helpers' editors and unit tests shared the machine (load 2 before, 26 at the end): an
# idle machine gives shorter hops (bench/bench_agent.py: hop p50 8-13 ms on an idle one).
FIELD_HOPS_14 = HopLatency.from_dict({
    "schema": "goalswap.hops/1",
    "source": "bench/bench_hops.py --scenario scenarios/sphere14.toml --duration 20 --runs 4 "
              "(paper policy), 2026-12-24, main 6b8d62c",
    "levels": list(LEVELS),
    "quantiles_ms": {
        "all": [1.089, 6.547, 9.533, 14.99, 24.174, 34.922, 47.634, 53.157, 69.172, 96.111],
        "prepare": [1.089, 5.043, 7.707, 11.554, 17.518, 26.884, 33.934, 41.794, 49.011, 51.541],
        "vote": [2.183, 9.659, 12.93, 20.479, 30.722, 42.466, 52.079, 57.535, 74.162, 96.111],
        "decision": [2.79, 6.253, 7.264, 13.843, 20.907, 29.173, 42.136, 48.913, 61.846, 70.912],
        "ack": [4.336, 8.931, 12.014, 18.293, 28.735, 42.781, 52.874, 58.914, 70.89, 87.312],
    },
    "counts": {"all": 948, "prepare": 275, "vote": 275, "decision": 197, "ack": 201},
})

@dataclass(frozen=True)
class SizedHops:
    """Field models measured at several swarm sizes, (n_agents, model) by increasing size. A
    swarm uses the model measured at the size nearest its own on a log scale: on one machine
    a hop's latency grows with the number of processes that share its cores (transit through
    the router and each receiver's wait for a core), so a 14-agent swarm's hops are not a
    5-agent swarm's. A swarm larger than the largest measured uses that one, which then
    under-states its field's latency (this 2-core machine cannot fly more than ~14 agents,
    docs/architecture-notes.md)."""

    by_size: tuple[tuple[int, HopLatency], ...]

    def __post_init__(self) -> None:
        sizes = [n for n, _ in self.by_size]
        if not sizes or any(n < 1 for n in sizes) or sizes != sorted(set(sizes)):
            raise LatencyError(f"sized hop models: expected increasing sizes >= 1, found {sizes}")

    def size_for(self, n_agents: int) -> int:
        """The measured size nearest ``n_agents`` (log scale; ties go to the larger)."""
        x = math.log(max(1, n_agents))
        return min((n for n, _ in self.by_size), key=lambda n: (abs(math.log(n) - x), -n))

    def for_size(self, n_agents: int) -> HopLatency:
        """The model measured nearest ``n_agents``."""
        return dict(self.by_size)[self.size_for(n_agents)]


FIELD = SizedHops(((5, FIELD_HOPS), (14, FIELD_HOPS_14)))  # what `--latency field` means
