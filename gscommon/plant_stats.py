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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack

from gscommon.wire import WireError, decode_versioned_map

__all__ = ["SCHEMA_VERSION", "PlantStats", "PlantStatsDecodeError", "decode_plant_stats",
           "encode_plant_stats"]

SCHEMA_VERSION = 1
_MAX_COUNT = 2**63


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
