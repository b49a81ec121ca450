"""Optional ground truth on zenoh, for the monitor and evaluation - never for agents.

Key ``gs/<swarm>/truth/<vehicle_id>``; msgpack payload (schema version 1), paper frame
(x north, y west, z up), SI units:

    {"v": 1, "id": 3, "t": 12.345, "p": [x, y, z], "vel": [vx, vy, vz],
     "att": [phi, theta, psi], "armed": true, "mode": "OFFBOARD"}

``t`` is the plant clock [s] since the plant started. The same session publishes the
plant's events (gscommon.wire ``Event``, agent 0) on ``gs/<swarm>/events/plant``: vehicle
contacts (:mod:`sim_plant.contact`). :func:`encode_truth` and
:func:`decode_truth` are pure; :func:`decode_truth` raises :class:`TruthDecodeError` for
anything that does not validate. :class:`TruthPublisher` is the zenoh adapter: if zenoh
cannot be opened (no router, bad endpoint) the plant logs one warning and runs without it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgpack

from sim_plant.errors import PlantError

__all__ = ["PLANT_EVENTS", "SCHEMA_VERSION", "TruthDecodeError", "TruthPublisher",
           "TruthSample", "decode_truth", "encode_truth", "plant_events_key", "truth_key"]

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
Vec3 = tuple[float, float, float]


class TruthDecodeError(PlantError):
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


PLANT_EVENTS = "plant"  # the events/<publisher> segment of the plant's events


def truth_key(swarm: str, vehicle_id: int) -> str:
    return f"gs/{swarm}/truth/{vehicle_id}"


def plant_events_key(swarm: str) -> str:
    return f"gs/{swarm}/events/{PLANT_EVENTS}"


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
    try:
        d = msgpack.unpackb(buf, raw=False, strict_map_key=True)
    except Exception as exc:  # noqa: BLE001 - msgpack raises several types on garbage
        raise TruthDecodeError(f"not msgpack: {exc}") from None
    if not isinstance(d, dict):
        raise TruthDecodeError("expected a map")
    if d.get("v") != SCHEMA_VERSION:
        raise TruthDecodeError(f"schema version {d.get('v')!r}, expected {SCHEMA_VERSION}")
    vid, t, armed, mode = d.get("id"), d.get("t"), d.get("armed"), d.get("mode")
    if isinstance(vid, bool) or not isinstance(vid, int) or vid < 1:
        raise TruthDecodeError(f"field 'id': expected a vehicle id >= 1, found {vid!r}")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise TruthDecodeError(f"field 't': expected a finite time, found {t!r}")
    if not isinstance(armed, bool) or not isinstance(mode, str):
        raise TruthDecodeError("fields 'armed'/'mode': expected bool and string")
    return TruthSample(vid, float(t), _vec3(d, "p"), _vec3(d, "vel"), _vec3(d, "att"), armed,
                       mode)


class TruthPublisher:
    """Publishes one sample per hosted vehicle on each :meth:`publish` call, and the plant's
    events (encoded ``Event`` payloads) with :meth:`publish_event`."""

    def __init__(self, swarm: str, vehicle_ids: Sequence[int], connect: Sequence[str],
                 mode: str = "client") -> None:
        import zenoh  # only when truth publishing is asked for

        conf = zenoh.Config()
        conf.insert_json5("mode", f'"{mode}"')
        conf.insert_json5("connect/endpoints", _json_list(connect))
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", "false")
        self._session = zenoh.open(conf)
        self._pubs = {vid: self._session.declare_publisher(
            truth_key(swarm, vid), congestion_control=zenoh.CongestionControl.DROP)
            for vid in vehicle_ids}
        # events are rare and must arrive (a contact is the run's verdict): BLOCK, as the
        # leader's and the agents' event publishers
        self._events = self._session.declare_publisher(
            plant_events_key(swarm), congestion_control=zenoh.CongestionControl.BLOCK)
        self.published = 0
        self.events_published = 0

    def publish(self, samples: Sequence[TruthSample]) -> None:
        for s in samples:
            self._pubs[s.vehicle_id].put(encode_truth(s))
            self.published += 1

    def publish_event(self, payload: bytes) -> None:
        self._events.put(payload)
        self.events_published += 1

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()
        self._events.undeclare()
        self._session.close()


def _json_list(items: Sequence[str]) -> str:
    """A JSON5 list of strings for zenoh's config (endpoints never contain quotes)."""
    for it in items:
        if '"' in it or "\\" in it:
            raise ValueError(f"bad zenoh endpoint {it!r}")
    return "[" + ", ".join(f'"{it}"' for it in items) + "]"
