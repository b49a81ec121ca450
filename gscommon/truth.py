"""The plant's ground truth on the wire (pure codec): for the monitor and evaluation, never
for agents.

Key ``gs/<swarm>/truth/<vehicle_id>``; msgpack payload (schema version 1), paper frame
(x north, y west, z up), SI units:

    {"v": 1, "id": 3, "t": 12.345, "p": [x, y, z], "vel": [vx, vy, vz],
     "att": [phi, theta, psi], "armed": true, "mode": "OFFBOARD"}

``t`` is the plant clock [s] since the plant started. The same session publishes the
plant's events (gscommon.wire ``Event``, agent 0) on ``gs/<swarm>/events/plant``: vehicle
contacts. :func:`decode_truth` raises :class:`TruthDecodeError` for anything that does
not validate. The plant publishes with ``sim_plant.truth.TruthPublisher``; the ground tools
decode with this module, so they need nothing from the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack

from gscommon.kinds import EventKind
from gscommon.wire import WireError, decode_versioned_map

__all__ = ["CONTACT_EVENT", "PLANT_EVENTS", "SCHEMA_VERSION", "TruthDecodeError", "TruthSample",
           "decode_truth", "encode_truth"]

SCHEMA_VERSION = 1
Vec3 = tuple[float, float, float]


class TruthDecodeError(WireError):
    """A truth payload that does not validate."""


@dataclass(frozen=True)
class TruthSample:
    vehicle_id: int
    t_s: float
    pos_m: Vec3
    vel_m_s: Vec3
    att_rad: Vec3
    armed: bool
    mode: str


PLANT_EVENTS = "plant"  # the events/<publisher> segment: Keys(swarm).events(PLANT_EVENTS)
CONTACT_EVENT = EventKind.CONTACT  # Event.kind of a vehicle contact the plant detected


def encode_truth(s: TruthSample) -> bytes:
    out = msgpack.packb({"v": SCHEMA_VERSION, "id": s.vehicle_id, "t": s.t_s,
                         "p": list(s.pos_m), "vel": list(s.vel_m_s), "att": list(s.att_rad),
                         "armed": s.armed, "mode": s.mode})
    assert isinstance(out, bytes)
    return out


def _vec3(d: dict[str, Any], key: str) -> Vec3:
    val = d.get(key)
    if (not isinstance(val, list) or len(val) != 3 or
            not all(isinstance(x, int | float) and not isinstance(x, bool) and
                    math.isfinite(x) for x in val)):
        raise TruthDecodeError(f"field {key!r}: expected 3 finite numbers, found {val!r}")
    return float(val[0]), float(val[1]), float(val[2])


def decode_truth(buf: bytes) -> TruthSample:
    d = decode_versioned_map(buf, SCHEMA_VERSION, TruthDecodeError)
    vid, t, armed, mode = d.get("id"), d.get("t"), d.get("armed"), d.get("mode")
    if isinstance(vid, bool) or not isinstance(vid, int) or vid < 1:
        raise TruthDecodeError(f"field 'id': expected a vehicle id >= 1, found {vid!r}")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise TruthDecodeError(f"field 't': expected a finite time, found {t!r}")
    if not isinstance(armed, bool) or not isinstance(mode, str):
        raise TruthDecodeError("fields 'armed'/'mode': expected bool and string")
    return TruthSample(vid, float(t), _vec3(d, "p"), _vec3(d, "vel"), _vec3(d, "att"), armed,
                       mode)
