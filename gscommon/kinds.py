"""The vocabulary of two cross-process contracts, as ``StrEnum``s: the kinds of
``Event.kind`` (``events/<publisher>``) and the follower's vehicle state in
``Telemetry.vehicle`` (``telemetry/<agent>``).

A member *is* its string (``EventKind.SWAP == "swap"``), so the bytes on the wire are the
ones the free strings had and a receiver that decodes a plain ``str`` compares it with a
member directly. What a receiver does not know (a newer producer, garbage) stays a
``str``: consumers show it raw and count it, never raise on it.

``Telemetry.vehicle`` is ``"<state>"`` before the vehicle's first heartbeat and
``"<state> armed=<True|False> mode=<main>.<sub>"`` (PX4's main/sub custom mode) after it:
:func:`format_vehicle` writes it, :func:`parse_vehicle` reads it back.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

__all__ = ["EventKind", "HoldCommand", "HoldReason", "SlotState", "VehicleReport", "VehicleState",
           "format_vehicle", "parse_vehicle", "px4_mode_name", "swap_event_kind"]


class EventKind(StrEnum):
    """``Event.kind``, grouped by producer."""

    # the follower process (agent/runtime/main.py)
    AGENT_START = "agent_start"
    AGENT_STOP = "agent_stop"
    VEHICLE = "vehicle"  # the offboard supervisor changed state (data: state, was)
    NEIGHBOUR_LEFT = "neighbour_left"
    NEIGHBOUR_ABSENT = "neighbour_absent"  # an agent's alive/ready token went (data: agent)
    NEIGHBOUR_PRESENT = "neighbour_present"  # and came back
    # the follower's slot state (agent/placement.py; data: state, was, slot, epoch)
    SLOT_STATE = "slot_state"
    LEADER_PATH = "leader_path"  # the follower gained / lost its leader path (data: ok)
    # the estimate failsafe (agent/estimate_watch.py): braking, why; flying again
    ESTIMATE_HOLD = "estimate_hold"  # data: why (starved / implausible), after_s
    ESTIMATE_REJOIN = "estimate_rejoin"  # data: held_s
    # a joiner found every slot held, or a beaten agent knows no vacant slot: it holds, out
    NO_VACANT_SLOT = "no_vacant_slot"
    COMMAND = "command"  # a ground command acted on
    COMMAND_REJECTED = "command_rejected"  # the vehicle refused a MAVLink command
    COMMAND_RETRY = "command_retry"  # a hold/land the vehicle has not followed yet
    FAULT = "fault"
    # the follower's leader watch (agent/leader_watch.py)
    LEADER_GONE = "leader_gone"
    LEADER_BACK = "leader_back"
    FAILSAFE = "failsafe"
    # the follower's collision filter (agent/core/safety.py)
    SAFETY_START = "safety_start"
    SAFETY_END = "safety_end"
    # the follower's swap protocol (agent/runtime/swapper.py)
    SLOT_CHANGE = "slot_change"
    SWAP = "swap"  # the initiator's commit record
    SWAP_INITIATE = "swap_initiate"
    SWAP_ABORT = "swap_abort"
    SWAP_APPLIED = "swap_applied"
    SWAP_ACK_TIMEOUT = "swap_ack_timeout"
    SWAP_CONFLICT = "swap_conflict"
    SWAP_LATE_COMMIT = "swap_late_commit"
    SWAP_LOCK_EXPIRED = "swap_lock_expired"
    SWAP_IN_DOUBT_TIMEOUT = "swap_in_doubt_timeout"
    SLOT_MOVE = "slot_move"  # a MOVE into a vacant slot committed (data: old/new slot, reason)
    # the follower's mission-start auction (agent/runtime/auctioneer.py; data: outcome
    # applied / abandoned, digest, cycles, messages)
    AUCTION_DONE = "auction_done"
    # the leader (agent/runtime/leader.py); MISSION_END is also the followers' hold
    MISSION_START = "mission_start"
    MISSION_END = "mission_end"
    # the plant (sim_plant/contact.py, on events/plant)
    CONTACT = "contact"


class SlotState(StrEnum):
    """``Telemetry.slot_state``: does this follower hold the slot its telemetry names?"""

    HELD = "held"  # it holds its slot and flies to its goal
    JOINING = "joining"  # started mid-mission: listening for the swarm's claims
    BEATEN = "beaten"  # another live agent's claim wins its slot: it holds, then moves
    OUT = "out"  # no vacant slot to take: it holds (event no_vacant_slot)


# the swap protocol's own event kinds that are not named swap_<kind>
_UNPREFIXED = frozenset({EventKind.NO_VACANT_SLOT})


def swap_event_kind(protocol_kind: str) -> EventKind:
    """The event kind of one of the swap protocol's own events (``"abort"`` ->
    ``swap_abort``, ``"no_vacant_slot"`` -> ``no_vacant_slot``); ValueError for a kind this
    vocabulary lacks (a bug: add it here)."""
    if protocol_kind in _UNPREFIXED:
        return EventKind(protocol_kind)
    return EventKind("swap_" + protocol_kind)


class HoldCommand(StrEnum):
    """What a follower commanded its vehicle to when it left OFFBOARD on purpose."""

    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"  # AUTO.RTL (PX4's Return mode): only on a ground command


class HoldReason(StrEnum):
    """Why: a ground command, or one of the leader watch's decisions."""

    COMMANDED = "commanded"
    LEADER_LOST = "leader_lost"
    LEADER_RESTARTED = "leader_restarted"
    MISSION_END = "mission_end"


class VehicleState(StrEnum):
    """The first word of ``Telemetry.vehicle``."""

    # the offboard supervisor's own states (agent/offboard.py OffboardState, same values)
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
    # out of OFFBOARD on purpose: <HoldCommand>_<HoldReason>
    HOLD_COMMANDED = "hold_commanded"
    LAND_COMMANDED = "land_commanded"
    HOLD_LEADER_LOST = "hold_leader_lost"
    LAND_LEADER_LOST = "land_leader_lost"
    HOLD_LEADER_RESTARTED = "hold_leader_restarted"
    LAND_LEADER_RESTARTED = "land_leader_restarted"
    HOLD_MISSION_END = "hold_mission_end"
    LAND_MISSION_END = "land_mission_end"
    RTL_COMMANDED = "rtl_commanded"
    RTL_LEADER_LOST = "rtl_leader_lost"
    RTL_LEADER_RESTARTED = "rtl_leader_restarted"
    RTL_MISSION_END = "rtl_mission_end"
    # asked to leave OFFBOARD, the vehicle has not switched yet: offboard_<HoldCommand>_pending
    OFFBOARD_HOLD_PENDING = "offboard_hold_pending"
    OFFBOARD_LAND_PENDING = "offboard_land_pending"
    OFFBOARD_RTL_PENDING = "offboard_rtl_pending"
    # a ground hold/land/rtl before take-off: start-up stopped, on the ground (agent/hold.py)
    GROUND_HOLD = "ground_hold"
    # out of OFFBOARD while the agent's setpoints flowed: a ground station or RC took it
    TAKEN_OVER = "taken_over"

    @classmethod
    def held(cls, cmd: HoldCommand, reason: HoldReason) -> VehicleState:
        return cls(f"{cmd}_{reason}")

    @classmethod
    def pending(cls, cmd: HoldCommand) -> VehicleState:
        return cls(f"offboard_{cmd}_pending")

    @property
    def in_offboard(self) -> bool:
        """The vehicle is in OFFBOARD (flying the formation, or about to leave it)."""
        return self in _IN_OFFBOARD

    @property
    def hold_reason(self) -> HoldReason | None:
        """Why the vehicle holds, for the ``<command>_<reason>`` states; else None."""
        return _HELD.get(self)


_IN_OFFBOARD = frozenset({VehicleState.OFFBOARD, VehicleState.OFFBOARD_HOLD_PENDING,
                          VehicleState.OFFBOARD_LAND_PENDING,
                          VehicleState.OFFBOARD_RTL_PENDING})
_HELD = {VehicleState.held(c, r): r for c in HoldCommand for r in HoldReason}
_STATES = {s.value: s for s in VehicleState}


@dataclass(frozen=True)
class VehicleReport:
    """``Telemetry.vehicle`` read back. ``state`` is a plain ``str`` (at most 40
    characters) when it is not a :class:`VehicleState`; ``armed``/``main_mode``/``sub_mode``
    are None when absent or unreadable."""

    state: VehicleState | str
    armed: bool | None = None
    main_mode: int | None = None
    sub_mode: int | None = None

    @property
    def known(self) -> bool:
        return isinstance(self.state, VehicleState)

    @property
    def in_offboard(self) -> bool:
        return isinstance(self.state, VehicleState) and self.state.in_offboard

    @property
    def hold_reason(self) -> HoldReason | None:
        return self.state.hold_reason if isinstance(self.state, VehicleState) else None


def format_vehicle(state: VehicleState, armed: bool | None = None, main_mode: int = 0,
                   sub_mode: int = 0) -> str:
    """``Telemetry.vehicle``: the state alone while no heartbeat was heard (``armed`` None),
    else with the heartbeat's armed flag and PX4 main.sub mode."""
    if armed is None:
        return str(state)
    return f"{state} armed={armed} mode={main_mode}.{sub_mode}"


_PX4_MODES = {(1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 1): "AUTO.READY",
              (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER", (4, 4): "AUTO.MISSION",
              (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND", (5, 0): "ACRO", (6, 0): "OFFBOARD",
              (7, 0): "STABILIZED"}


def px4_mode_name(main_mode: int | None, sub_mode: int | None) -> str:
    """PX4's name of a main.sub custom mode (px4_custom_mode.h), else ``main.sub``."""
    return _PX4_MODES.get((main_mode or 0, sub_mode or 0), f"{main_mode}.{sub_mode}")


def _int(s: str) -> int | None:
    return int(s) if s.isdigit() and len(s) <= 6 else None


def parse_vehicle(text: str) -> VehicleReport:
    """Read a ``Telemetry.vehicle`` from the network; never raises (unknown words are
    kept raw or ignored)."""
    words = text.split()
    if not words:
        return VehicleReport("")
    first = words[0]
    state: VehicleState | str = _STATES.get(first, first[:40])
    armed: bool | None = None
    main = sub = None
    for w in words[1:]:
        key, _, val = w.partition("=")
        if key == "armed" and val in ("True", "False"):
            armed = val == "True"
        elif key == "mode":
            m, _, s = val.partition(".")
            main, sub = _int(m), _int(s)
    return VehicleReport(state, armed, main, sub)
