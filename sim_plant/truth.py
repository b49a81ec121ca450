"""The plant's publisher on zenoh: ground truth (``gs/<swarm>/truth/<id>``, codec in
:mod:`gscommon.truth`), its events (``gs/<swarm>/events/plant``) and its statistics
(``gs/<swarm>/plant/stats``, codec in :mod:`gscommon.plant_stats`).

If zenoh cannot be opened (no router, bad endpoint) the plant logs one warning and runs
without it.
"""

from __future__ import annotations

from collections.abc import Sequence

from gscommon.keys import Keys
from gscommon.plant_stats import PlantStats, encode_plant_stats
from gscommon.truth import PLANT_EVENTS, TruthSample, encode_truth

__all__ = ["TruthPublisher"]


class TruthPublisher:
    """Publishes one sample per hosted vehicle on each :meth:`publish` call, the plant's
    events (encoded ``Event`` payloads) with :meth:`publish_event` and its statistics with
    :meth:`publish_stats`."""

    def __init__(self, swarm: str, vehicle_ids: Sequence[int], connect: Sequence[str],
                 mode: str = "client", inserts: Sequence[tuple[str, str]] = ()) -> None:
        """``inserts``: more zenoh configuration, (key, JSON5 value) pairs: the security
        profile's TLS and credentials of the plant role (gscommon/secure.py)."""
        import zenoh  # only when truth publishing is asked for

        conf = zenoh.Config()
        conf.insert_json5("mode", f'"{mode}"')
        conf.insert_json5("connect/endpoints", _json_list(connect))
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", "false")
        for key, value in inserts:
            conf.insert_json5(key, value)
        self._session = zenoh.open(conf)
        keys = Keys(swarm)
        self._pubs = {vid: self._session.declare_publisher(
            keys.truth(vid), congestion_control=zenoh.CongestionControl.DROP)
            for vid in vehicle_ids}
        # events are rare and must arrive (a contact is the run's verdict): BLOCK, as the
        # leader's and the agents' event publishers
        self._events = self._session.declare_publisher(
            keys.events(PLANT_EVENTS), congestion_control=zenoh.CongestionControl.BLOCK)
        # ~1 Hz, each sample supersedes the last: DROP, so a congested link never stalls
        # the physics loop
        self._stats = self._session.declare_publisher(
            keys.plant_stats(), congestion_control=zenoh.CongestionControl.DROP)
        self.published = 0
        self.events_published = 0

    def publish(self, samples: Sequence[TruthSample]) -> None:
        for s in samples:
            self._pubs[s.vehicle_id].put(encode_truth(s))
            self.published += 1

    def publish_event(self, payload: bytes) -> None:
        self._events.put(payload)
        self.events_published += 1

    def publish_stats(self, stats: PlantStats) -> None:
        self._stats.put(encode_plant_stats(stats))

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()
        self._events.undeclare()
        self._stats.undeclare()
        self._session.close()


def _json_list(items: Sequence[str]) -> str:
    """A JSON5 list of strings for zenoh's config (endpoints never contain quotes)."""
    for it in items:
        if '"' in it or "\\" in it:
            raise ValueError(f"bad zenoh endpoint {it!r}")
    return "[" + ", ".join(f'"{it}"' for it in items) + "]"
