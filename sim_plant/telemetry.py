"""Telemetry stream scheduling: which message is due on which link, when (pure).

One :class:`StreamScheduler` serves every hosted vehicle: a heap of (due time, stream key)
so that a loop only touches the streams that are due (100 vehicles x 2 links x 7 streams
would otherwise be 1,400 checks per loop pass). Keys are ``(vehicle_index, link, msg_id)``.

MAV_CMD_SET_MESSAGE_INTERVAL semantics: interval -1 disables, 0 restores the default,
> 0 is the interval in microseconds. A stream whose due time was missed (the loop stalled)
is not sent in a burst: its next due time restarts from now.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from sim_plant.px4 import Result

__all__ = ["DEFAULT_RATES_HZ", "MSG", "STREAMABLE", "StreamScheduler"]


class MSG:
    """MAVLink message ids the plant produces."""

    HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
    ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
    LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
    EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE


STREAMABLE = frozenset({MSG.HEARTBEAT, MSG.SYS_STATUS, MSG.ATTITUDE, MSG.LOCAL_POSITION_NED,
                        MSG.GLOBAL_POSITION_INT, MSG.HOME_POSITION, MSG.EXTENDED_SYS_STATE,
                        MSG.AUTOPILOT_VERSION})

# Defaults per link ("offboard" = the companion/API link, "gcs" = ground station link).
# LOCAL_POSITION_NED at 100 Hz on the offboard link: the agent's control loop needs it at
# least at its own rate (PX4's onboard default is ~30 Hz; agents ask for more).
DEFAULT_RATES_HZ: Mapping[str, Mapping[int, float]] = {
    "offboard": {MSG.HEARTBEAT: 1.0, MSG.SYS_STATUS: 1.0, MSG.EXTENDED_SYS_STATE: 1.0,
                 MSG.LOCAL_POSITION_NED: 100.0, MSG.ATTITUDE: 50.0,
                 MSG.GLOBAL_POSITION_INT: 5.0},
    "gcs": {MSG.HEARTBEAT: 1.0, MSG.SYS_STATUS: 1.0, MSG.EXTENDED_SYS_STATE: 1.0,
            MSG.LOCAL_POSITION_NED: 10.0, MSG.ATTITUDE: 10.0, MSG.GLOBAL_POSITION_INT: 5.0},
}

StreamKey = tuple[int, str, int]


class StreamScheduler:
    """Due times of periodic streams. ``t_s`` is the plant clock [s]."""

    def __init__(self) -> None:
        self._interval_s: dict[StreamKey, float] = {}
        self._default_s: dict[StreamKey, float] = {}
        self._gen: dict[StreamKey, int] = {}
        self._heap: list[tuple[float, int, StreamKey]] = []

    def add_link(self, vehicle: int, link: str, rates_hz: Mapping[int, float],
                 t_s: float, phase: float = 0.0) -> None:
        """Register a link's default streams. The first message of each is due at
        ``t_s + phase * period``; ``phase`` in [0, 1) staggers vehicles so that 100 of them do
        not all send in the same millisecond."""
        for msg_id, rate in rates_hz.items():
            key = (vehicle, link, msg_id)
            period = 1.0 / rate if rate > 0 else math.inf
            self._default_s[key] = period
            self._set(key, period, t_s + (phase % 1.0) * period if rate > 0 else t_s)
        for msg_id in STREAMABLE - set(rates_hz):
            self._default_s[(vehicle, link, msg_id)] = math.inf

    def interval_s(self, vehicle: int, link: str, msg_id: int) -> float:
        """Current interval [s]; inf when the stream is off."""
        return self._interval_s.get((vehicle, link, msg_id), math.inf)

    def set_interval(self, vehicle: int, link: str, msg_id: float, interval_us: float,
                     t_s: float) -> Result:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL; returns the COMMAND_ACK result."""
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or msg_id != int(msg_id):
            return Result.DENIED
        key = (vehicle, link, int(msg_id))
        if key not in self._default_s:
            return Result.FAILED  # PX4: no such stream
        if interval_us < 0:
            period = math.inf
        elif interval_us == 0:
            period = self._default_s[key]
        else:
            period = interval_us * 1e-6
        self._set(key, period, t_s)
        return Result.ACCEPTED

    def pop_due(self, t_s: float) -> list[StreamKey]:
        """Streams due at ``t_s`` (each once), rescheduled for their next period."""
        out: list[StreamKey] = []
        heap = self._heap
        while heap and heap[0][0] <= t_s:
            due, gen, key = heapq.heappop(heap)
            if self._gen.get(key) != gen:
                continue  # superseded by a later set_interval
            out.append(key)
            period = self._interval_s[key]
            nxt = due + period
            if nxt <= t_s:
                nxt = t_s + period
            heapq.heappush(heap, (nxt, gen, key))
        return out

    def next_due_s(self) -> float:
        return self._heap[0][0] if self._heap else math.inf

    def _set(self, key: StreamKey, period: float, t_s: float) -> None:
        self._interval_s[key] = period
        gen = self._gen.get(key, 0) + 1
        self._gen[key] = gen
        if math.isfinite(period):
            heapq.heappush(self._heap, (t_s, gen, key))
