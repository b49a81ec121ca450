"""The swap protocol's per-hop latency as the simulator models it: measured field
distributions, one per message kind, sampled per message (seeded, deterministic).

A hop is the time from a protocol message's send to its handling by the receiver's state
machine (agent/runtime/hops.py stamps and measures it in the field). The model keeps, per
kind (prepare, vote, decision = COMMIT/ABORT, ack, query), the empirical quantile function
at fixed levels, and samples by inverting it with linear interpolation between levels:
the draw reproduces the measured median and tail, not just a mean. A kind with too few
field samples uses the pooled distribution of all kinds (``"all"``).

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

__all__ = ["FIELD_HOPS", "HOP_KINDS", "LEVELS", "HopLatency", "LatencyError", "load_latency",
           "quantiles"]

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

    def sample_s(self, kind: str, rng: random.Random) -> float:
        """One draw of a ``kind`` hop's latency [s] (inverse CDF, linear between levels)."""
        qs = self.of_kind(kind)
        u = rng.random()
        k = min(bisect.bisect_right(self.levels, u), len(self.levels) - 1)
        lo, hi = self.levels[k - 1], self.levels[k]
        return qs[k - 1] + (qs[k] - qs[k - 1]) * (u - lo) / (hi - lo)

    def quantile_s(self, kind: str, q: float) -> float:
        """The model's q-quantile of a ``kind`` hop [s]."""
        qs = self.of_kind(kind)
        k = min(max(1, bisect.bisect_right(self.levels, q)), len(self.levels) - 1)
        lo, hi = self.levels[k - 1], self.levels[k]
        return qs[k - 1] + (qs[k] - qs[k - 1]) * (q - lo) / (hi - lo)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": "goalswap.hops/1", "source": self.source, "levels": list(self.levels),
                "quantiles_ms": {k: [round(x * 1e3, 3) for x in v]
                                 for k, v in self.quantiles_s.items()},
                "counts": dict(self.counts)}

    @classmethod
    def from_dict(cls, d: object, where: str = "latency model") -> HopLatency:
        if not isinstance(d, Mapping) or d.get("schema") != "goalswap.hops/1":
            raise LatencyError(f"{where}: expected a map with schema 'goalswap.hops/1'")
        try:
            qs = {str(k): tuple(float(x) * 1e-3 for x in v)
                  for k, v in d["quantiles_ms"].items()}
            return cls(tuple(float(x) for x in d["levels"]), qs,
                       {str(k): int(v) for k, v in d.get("counts", {}).items()},
                       str(d.get("source", "")))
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


# Measured on this 2-core machine, 2026-12-22, with helper A's on-arrival receive path
# (branch arrive 3b03f9f merged onto simlat), under the shared lock:
#   flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_hops.py --runs 5 --write F
# (5 x goalswap up scenarios/pentagon.toml --headless --duration 8; 375 hops, every one sent
# in the mission's first second, where Example 1's exchanges are; p50 14.7 ms, p99 73 ms:
# the start burst, not the handling path -- on-arrival or at the tick, the same, see
# docs/architecture-notes.md, "How far the field may lie from the simulator").
# Re-measure after changes to the field's timing and paste --print's output here.
FIELD_HOPS = HopLatency.from_dict({
    "schema": "goalswap.hops/1",
    "source": "bench/bench_hops.py --runs 5 (pentagon, 8 s), on-arrival receive path, "
              "2026-12-22",
    "levels": list(LEVELS),
    "quantiles_ms": {
        "all": [1.216, 3.357, 5.156, 8.037, 14.73, 22.384, 33.808, 43.407, 73.456, 94.652],
        "prepare": [1.594, 4.298, 5.649, 9.155, 17.087, 28.151, 45.63, 57.479, 90.971, 94.652],
        "vote": [2.475, 3.407, 5.44, 8.714, 15.347, 22.726, 31.409, 43.155, 56.108, 67.509],
        "decision": [1.216, 2.826, 4.761, 7.67, 13.615, 20.407, 31.081, 40.192, 70.308, 84.093],
        "ack": [1.721, 4.166, 5.119, 7.812, 12.705, 18.459, 23.771, 27.543, 42.472, 42.746],
    },
    "counts": {"all": 375, "prepare": 110, "vote": 110, "decision": 77, "ack": 78},
})
