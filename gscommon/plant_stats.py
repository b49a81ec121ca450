"""The plant's running statistics on the wire (pure codec), for ``goalswap up`` and the
recording: whether the simulated physics kept up with the wall clock.

Key ``gs/<swarm>/plant/stats`` (:meth:`gscommon.keys.Keys.plant_stats`), published by the
plant about once a second and once more when it stops; msgpack map (schema version 1):

    {"v": 1, "t": 12.0, "steps": 12000, "rtf": 1.0, "overruns": 0, "skipped": 0.0,
     "contacts": 0}

``t`` [s] is the plant's wall time since it started, ``steps`` the physics steps run,
``rtf`` the real-time factor over the plant's life (simulated time / wall time), ``overruns``
how often the loop fell more than its catch-up limit behind and skipped physics time,
``skipped`` [s] the physics time skipped in total, ``contacts`` the vehicle contacts seen —
the figures the plant's log lines carry. :func:`decode_plant_stats` raises
:class:`PlantStatsDecodeError` for anything that does not validate.

:func:`implausible` says why a decoded report cannot have come from the plant's loop
(sim_plant/server.py): it runs the steps due on its clock, ``steps x dt <= t - skipped``,
and each overrun skips at least one step, so ``overruns <= steps`` and ``overruns > 0``
exactly when ``skipped > 0``. The key carries no sender id (only the plant may put there in
a secured swarm: ground/secure/acl.py); a reader drops what fails these checks, as the
agents drop a forged or implausible estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack

from gscommon.wire import WireError, decode_versioned_map

__all__ = ["SCHEMA_VERSION", "PlantStats", "PlantStatsDecodeError", "decode_plant_stats",
           "encode_plant_stats", "implausible"]

SCHEMA_VERSION = 1
_MAX_COUNT = 2**63
_TIME_SLACK = 1e-6  # relative: float rounding of steps x dt and of the plant's clock


class PlantStatsDecodeError(WireError):
    """A plant statistics payload that does not validate."""


@dataclass(frozen=True)
class PlantStats:
    wall_s: float  # wall time since the plant started [s]
    steps: int  # physics steps run
    real_time_factor: float  # simulated time / wall time over the plant's life
    overruns: int  # times the loop skipped physics time
    skipped_s: float  # physics time skipped in total [s]
    contacts: int  # vehicle contacts (starts) seen


def encode_plant_stats(s: PlantStats) -> bytes:
    for name in ("wall_s", "real_time_factor", "skipped_s"):
        if not math.isfinite(getattr(s, name)):
            raise WireError(f"PlantStats.{name}: refusing to encode NaN/inf")
    out = msgpack.packb({"v": SCHEMA_VERSION, "t": float(s.wall_s), "steps": s.steps,
                         "rtf": float(s.real_time_factor), "overruns": s.overruns,
                         "skipped": float(s.skipped_s), "contacts": s.contacts})
    assert isinstance(out, bytes)
    return out


def _num(d: dict[str, Any], key: str) -> float:
    x = d.get(key)
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) or x < 0:
        raise PlantStatsDecodeError(f"field {key!r}: expected a finite number >= 0, found {x!r}")
    return float(x)


def _count(d: dict[str, Any], key: str) -> int:
    x = d.get(key)
    if type(x) is not int or not 0 <= x <= _MAX_COUNT:
        raise PlantStatsDecodeError(f"field {key!r}: expected a count >= 0, found {x!r}")
    return x


def decode_plant_stats(buf: bytes) -> PlantStats:
    d = decode_versioned_map(buf, SCHEMA_VERSION, PlantStatsDecodeError)
    return PlantStats(_num(d, "t"), _count(d, "steps"), _num(d, "rtf"), _count(d, "overruns"),
                      _num(d, "skipped"), _count(d, "contacts"))


def implausible(s: PlantStats) -> str | None:
    """Why ``s`` cannot be a report of the plant's loop (the module docstring), or None.
    Simulated time is ``real_time_factor x wall_s`` (= steps x dt)."""
    if s.overruns > s.steps:
        return f"{s.overruns} overruns in {s.steps} steps (each overrun runs at least one)"
    if (s.overruns > 0) != (s.skipped_s > 0):
        return (f"{s.overruns} overruns with {s.skipped_s:g} s of physics skipped (every "
                f"overrun skips time, and only an overrun does)")
    simulated_s = s.real_time_factor * s.wall_s
    if simulated_s + s.skipped_s > s.wall_s * (1 + _TIME_SLACK) + _TIME_SLACK:
        return (f"{simulated_s:g} s simulated + {s.skipped_s:g} s skipped exceed the "
                f"plant's {s.wall_s:g} s of wall time")
    return None
