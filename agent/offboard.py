"""Companion-side offboard start-up and shutdown, as a pure state machine (PX4 rules).

Theory of operation. PX4 refuses OFFBOARD unless its latest setpoint is younger than
COM_OF_LOSS_T (its code, offboardCheck.cpp; its user guide asks senders to stream for > 1 s
at > 2 Hz first, which is what ``stream_before_s`` does: docs/plant.md, "Where PX4's guide
and code differ"), and leaves OFFBOARD on its own (offboard-loss failsafe, pilot). A
companion therefore: waits for the vehicle's HEARTBEAT, streams setpoints, arms, requests
OFFBOARD, and flies; on shutdown it requests a hold (AUTO.LOITER) or a landing. Commands are
re-sent every ``retry_s`` until the HEARTBEAT shows the wanted state (ACKs alone are not
trusted: an ACK can be lost, a heartbeat repeats every second), at most ``max_tries`` times.

If the vehicle leaves OFFBOARD while flying (a failsafe or an operator), the companion does
*not* take it back — as MAVSDK's offboard plugin, it reports it (state ``LOST_OFFBOARD``)
and keeps streaming so an operator can re-engage with a ``resume`` command. When it left
while our setpoints had been flowing without a gap of 0.5 s for ``takeover_stream_s``
(1.5 s: PX4's COM_OF_LOSS_T, 1 s, plus that gap), it was no offboard-loss failsafe: a
ground station or an RC took the vehicle (``taken_over``, with the mode it is in; only an
armed one: a vehicle whose heartbeat comes back disarmed was restarted), which the tools
report as such. (A link that drops our datagrams while we send would read as a
takeover too; the heartbeat's own link would then usually be lost as well.) After PX4's
offboard-loss failsafe (the companion itself stalled) the stream alone takes the vehicle back
to OFFBOARD, as PX4's code clears that failsafe when setpoints resume (docs/plant.md); the
heartbeat then moves ``LOST_OFFBOARD`` to ``OFFBOARD`` ("re-engaged"). A vehicle whose
heartbeat stops for ``link_timeout_s`` (3 s, what ground stations use) is ``LINK_LOST``:
setpoints keep streaming (harmless if nobody listens, and the vehicle is not dropped into
a failsafe if the link comes back), the agent refuses swaps while its own position is stale.
A vehicle whose heartbeat comes back *disarmed* after it flew (a restarted autopilot or
plant) is ``LOST_OFFBOARD``, not armed again: PX4 practice is that only a ground station
arms, explicitly (``resume`` with ``arm``); start-up re-arms only a vehicle that never flew.

A ground hold before take-off (:meth:`hold_on_ground`: the vehicle never was in OFFBOARD)
stops the start-up: back to ``STREAMING``, no arming, and a vehicle armed on the ground is
disarmed (PX4 would disarm it itself after COM_DISARM_PRFLT); :meth:`resume` lets the
start-up go on. Without this a ``hold`` before the mission was followed by arming and
OFFBOARD anyway (docs/deployment.md, "Ground commands before the mission").

Events in: :meth:`heartbeat`, :meth:`tick` (time), :meth:`request_stop`, :meth:`resume`,
:meth:`hold_on_ground`.
Actions out: the commands to send now (``"arm"``, ``"disarm"``, ``"offboard"``, ``"hold"``,
``"land"``).
All transitions are in ``_TRANSITIONS``; anything else raises :class:`IllegalTransition`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["IllegalTransition", "OffboardState", "OffboardSupervisor", "VehicleStatus",
           "command_rejected"]

# PX4's custom modes, its own and not MAVLink's (src/modules/commander/px4_custom_mode.h):
# HEARTBEAT.custom_mode carries the main mode in bits 16-23 and the AUTO sub mode in bits
# 24-31; DO_SET_MODE takes them as param2/param3. Defined once for the agent here
# (tests/runtime/test_offboard.py checks them against pymavlink's mavutil.PX4_CUSTOM_*).
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_LOITER = 3
PX4_SUB_RTL = 5
PX4_SUB_LAND = 6


def command_rejected(result: int) -> bool:
    """A COMMAND_ACK result that is not MAV_RESULT_ACCEPTED (PX4 says why: 1 temporarily
    rejected, 2 denied, ...)."""
    return result != mavlink.MAV_RESULT_ACCEPTED


class IllegalTransition(RuntimeError):
    """The supervisor was driven outside its transition table: a bug, not bad input."""


class OffboardState(Enum):
    WAIT_HEARTBEAT = "wait_heartbeat"
    STREAMING = "streaming"
    ARMING = "arming"
    REQUEST_OFFBOARD = "request_offboard"
    OFFBOARD = "offboard"
    LOST_OFFBOARD = "lost_offboard"
    LINK_LOST = "link_lost"
    STOPPING = "stopping"
    STOPPED = "stopped"
    FAILED = "failed"


S = OffboardState
_TRANSITIONS: dict[OffboardState, frozenset[OffboardState]] = {
    S.WAIT_HEARTBEAT: frozenset({S.STREAMING, S.STOPPED}),
    S.STREAMING: frozenset({S.ARMING, S.REQUEST_OFFBOARD, S.LINK_LOST, S.STOPPING}),
    S.ARMING: frozenset({S.REQUEST_OFFBOARD, S.FAILED, S.LINK_LOST, S.STOPPING, S.STREAMING}),
    S.REQUEST_OFFBOARD: frozenset({S.OFFBOARD, S.FAILED, S.LINK_LOST, S.STOPPING, S.ARMING,
                                   S.STREAMING}),
    S.OFFBOARD: frozenset({S.LOST_OFFBOARD, S.LINK_LOST, S.STOPPING}),
    S.LOST_OFFBOARD: frozenset({S.REQUEST_OFFBOARD, S.LINK_LOST, S.STOPPING, S.OFFBOARD}),
    S.LINK_LOST: frozenset({S.STREAMING, S.OFFBOARD, S.LOST_OFFBOARD, S.STOPPING}),
    S.STOPPING: frozenset({S.STOPPED}),
    S.STOPPED: frozenset(),
    S.FAILED: frozenset({S.STOPPING, S.REQUEST_OFFBOARD, S.STREAMING}),
}


@dataclass(frozen=True)
class VehicleStatus:
    """What a HEARTBEAT says: armed flag and PX4 main/sub mode."""

    armed: bool
    main_mode: int
    sub_mode: int

    @property
    def offboard(self) -> bool:
        return self.main_mode == PX4_MAIN_OFFBOARD

    @property
    def holding(self) -> bool:
        """Out of OFFBOARD in a mode that flies itself: AUTO.LOITER, AUTO.LAND, AUTO.RTL."""
        return self.main_mode == PX4_MAIN_AUTO and self.sub_mode in (PX4_SUB_LOITER,
                                                                     PX4_SUB_LAND, PX4_SUB_RTL)

    @classmethod
    def from_custom_mode(cls, base_mode: int, custom_mode: int) -> VehicleStatus:
        return cls(bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                   (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


@dataclass
class OffboardSupervisor:
    stream_before_s: float = 1.2
    retry_s: float = 0.5
    max_tries: int = 8
    link_timeout_s: float = 3.0
    on_exit: str = "hold"  # or "land"
    state: OffboardState = OffboardState.WAIT_HEARTBEAT
    status: VehicleStatus | None = None
    events: list[str] = field(default_factory=list)
    _last_hb_s: float = -1.0
    _since_s: float = 0.0
    _last_cmd_s: float = -1e9
    _tries: int = 0
    _flew: bool = False  # it was in OFFBOARD once: never re-armed without an operator
    grounded: bool = False  # a ground hold before take-off: the start-up waits (module doc)
    takeover_stream_s: float = 1.5  # PX4's COM_OF_LOSS_T (1 s) + the 0.5 s gap (module doc)
    taken_over: bool = False  # out of OFFBOARD while our setpoints flowed (module doc)

    def _go(self, new: OffboardState, t_s: float, why: str = "") -> None:
        if new not in _TRANSITIONS[self.state]:
            raise IllegalTransition(f"offboard: {self.state.value} -> {new.value}")
        self.events.append(f"{self.state.value} -> {new.value}" + (f" ({why})" if why else ""))
        self.state = new
        self.taken_over = self.taken_over and new is S.LOST_OFFBOARD
        self._flew = self._flew or new is S.OFFBOARD
        self._since_s = t_s
        self._tries = 0
        self._last_cmd_s = -1e9

    @property
    def flying(self) -> bool:
        return self.state is OffboardState.OFFBOARD

    @property
    def flew(self) -> bool:
        """The vehicle was in OFFBOARD (armed) at least once: it has taken off."""
        return self._flew

    def hold_on_ground(self, t_s: float) -> None:
        """A ground hold before take-off: stop the start-up (no arming, no OFFBOARD request)
        until :meth:`resume`; a vehicle armed meanwhile is disarmed."""
        if self._flew or self.state in (S.STOPPING, S.STOPPED):
            return
        self.grounded = True
        if self.state in (S.ARMING, S.REQUEST_OFFBOARD, S.FAILED):
            self._go(S.STREAMING, t_s, "held on the ground by a ground command")

    @property
    def streams_setpoints(self) -> bool:
        """Setpoints go to the vehicle from its first heartbeat until it is stopped (also
        while LINK_LOST: harmless if nobody listens, ready if the link comes back)."""
        return self.state not in (S.WAIT_HEARTBEAT, S.STOPPED)

    def heartbeat(self, t_s: float, status: VehicleStatus, streamed_s: float = 0.0) -> None:
        """A HEARTBEAT at ``t_s``; ``streamed_s``: how long our setpoints have gone out
        without a gap, up to now (VehicleLink.setpoint_stream_s)."""
        self._last_hb_s = t_s
        self.status = status
        st = self.state
        if st is S.WAIT_HEARTBEAT:
            self._go(S.STREAMING, t_s, "heartbeat")
        elif st is S.LINK_LOST:
            self._go(S.OFFBOARD if status.offboard and status.armed else
                     S.LOST_OFFBOARD if (status.armed or self._flew) and not self.grounded
                     else S.STREAMING, t_s,
                     "heartbeat back")
        elif st is S.REQUEST_OFFBOARD and status.offboard and status.armed:
            self._go(S.OFFBOARD, t_s)
        elif st is S.OFFBOARD and not (status.offboard and status.armed):
            # armed: a vehicle back disarmed was restarted (or killed), not taken
            fresh = status.armed and streamed_s >= self.takeover_stream_s
            self._go(S.LOST_OFFBOARD, t_s, f"vehicle mode {status.main_mode}.{status.sub_mode}, "
                                           f"armed={status.armed}"
                                           + (", setpoints flowing: taken over" if fresh else ""))
            self.taken_over = fresh
        elif st is S.LOST_OFFBOARD and status.offboard and status.armed:
            self._go(S.OFFBOARD, t_s, "re-engaged")

    def resume(self, t_s: float, arm: bool = False) -> None:
        """Operator asks to re-engage OFFBOARD after a failsafe; ``arm``: the operator also
        asked to arm a vehicle that is disarmed (never done without that: PX4 practice).
        After a ground hold before take-off it lets the start-up go on (arming included:
        start-up arms a vehicle that never flew)."""
        if self.grounded:
            self.grounded = False
            self._since_s, self._tries, self._last_cmd_s = t_s, 0, -1e9
            return
        if self.state in (S.LOST_OFFBOARD, S.FAILED):
            self._go(S.REQUEST_OFFBOARD, t_s, "resume")
            if arm and self.status is not None and not self.status.armed:
                self._go(S.ARMING, t_s, "resume --arm: vehicle disarmed")

    def request_stop(self, t_s: float) -> None:
        if self.state in (S.STOPPING, S.STOPPED):
            return
        if self.state is S.WAIT_HEARTBEAT:
            self._go(S.STOPPED, t_s, "never connected")
        else:
            self._go(S.STOPPING, t_s, self.on_exit)

    def tick(self, t_s: float) -> list[str]:
        """Commands to send now."""
        st = self.state
        if st in (S.WAIT_HEARTBEAT, S.STOPPED, S.FAILED):
            return []
        if (st is not S.STOPPING and self._last_hb_s >= 0
                and t_s - self._last_hb_s > self.link_timeout_s and st is not S.LINK_LOST):
            self._go(S.LINK_LOST, t_s, "no heartbeat")
            return []
        stat = self.status
        if st is S.STREAMING and self.grounded:
            return self._disarm_on_ground(t_s)
        if st is S.STREAMING and t_s - self._since_s >= self.stream_before_s:
            if stat is not None and stat.armed:
                self._go(S.REQUEST_OFFBOARD, t_s)
            else:
                self._go(S.ARMING, t_s)
            st = self.state
        if st is S.ARMING and stat is not None and stat.armed:
            self._go(S.REQUEST_OFFBOARD, t_s)
            st = self.state
        want = {S.ARMING: "arm", S.REQUEST_OFFBOARD: "offboard",
                S.STOPPING: self.on_exit}.get(st)
        if want is None:
            return []
        if st is S.STOPPING and stat is not None and (stat.holding or not stat.armed):
            self._go(S.STOPPED, t_s, "vehicle holding" if stat.armed else "vehicle disarmed")
            return []
        if t_s - self._last_cmd_s < self.retry_s:
            return []
        if self._tries >= self.max_tries:
            if st is S.STOPPING:
                self._go(S.STOPPED, t_s, f"{want} not confirmed")
            else:
                self._go(S.FAILED, t_s, f"{want} not confirmed after {self._tries} tries")
            return []
        self._tries += 1
        self._last_cmd_s = t_s
        return [want]

    def _disarm_on_ground(self, t_s: float) -> list[str]:
        """Held on the ground: disarm an armed vehicle (every ``retry_s``, ``max_tries``
        times; the heartbeat shows whether it did)."""
        stat = self.status
        if (stat is None or not stat.armed or t_s - self._last_cmd_s < self.retry_s
                or self._tries >= self.max_tries):
            return []
        self._tries += 1
        self._last_cmd_s = t_s
        return ["disarm"]
