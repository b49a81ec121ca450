"""Seed corpora: every wire message kind encoded, every swap-protocol message, and
pymavlink-packed frames of every message the plant and the agent handle (so that a fuzzer
starts from inputs that decode and goes deep from there)."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.core.swap_messages import (  # noqa: E402
    Ack,
    Broadcast,
    Decision,
    Member,
    Prepare,
    Query,
    TxnId,
    Vote,
    message_to_dict,
)
from gscommon.plant_stats import PlantStats, encode_plant_stats  # noqa: E402
from gscommon.truth import TruthSample, encode_truth  # noqa: E402
from gscommon.wire import (  # noqa: E402
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Swap,
    Telemetry,
    encode,
)

PREPARE = Prepare(TxnId(0, 3), 1.25, 1, 0, 2, 1, 4, (Member(2, 2, 0), Member(4, 3, 1)),
                  (0.5, -1.0), (0.0, 0.25), (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), (1, 2, 4), 2.0, 1.5)
MOVE = Prepare(TxnId(1, 2), 3.5, None, 1, 2, 0, 4, (Member(4, 4, 1),), (0.5, -1.0),
               (0.0, 0.25), (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), (0, 4), 1.5, 0.25)
SWAP_MESSAGES = (PREPARE, MOVE, Vote(TxnId(0, 3), 1, True, "ok", 2.0, 1.0),
                 Vote(TxnId(0, 3), 2, False, "locked", 2.0, 1.0),
                 Decision(TxnId(0, 3), True, 1, 0, 1, 5),
                 Decision(TxnId(1, 2), True, None, 1, 0, 5),
                 Ack(TxnId(0, 3), 1), Query(TxnId(0, 3), 1))


def swap_dicts() -> list[dict[str, object]]:
    import numpy as np

    out = [message_to_dict(m) for m in SWAP_MESSAGES]
    out.append(Broadcast(1, 2.5, 1, 3, TxnId(0, 2), np.array([0.5, 1.0, 2.0]),
                         np.zeros(3), np.ones((3, 3)), frozenset({0, 2})).to_dict())
    return out


def wire_messages(me: int = 1) -> list[object]:
    """One message of every kind (2-D and 3-D where it matters), addressed to agent ``me``."""
    z3, z2 = (0.0, 0.0, 0.0), (0.0, 0.0)
    msgs: list[object] = [
        Estimate(2, 1, 3, 1_000_000, (1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (0.5,) * 9, (1, 3),
                 None, (0.0, 0.1, 0.0)),
        Estimate(3, 2, 0, 5, (1.0, 2.0), z2, (0.0,) * 6, (), (2, 7), ()),
        LeaderState(1_000_000, 1_700_000_000_000_000, True, (1.0, 2.0, 3.0), z3, z3),
        LeaderState(5, 6, False, z2, z2, z2),
        Telemetry(2, 1_000_000, 1, 2, 0.1, 0.2, 0.3, 0.01, (1, 3), 100.0, 0.1, 0.5, 40.0,
                  "OFFBOARD armed", True, 1.0, 2.0, 10.0, False, 3.0, "held", True),
        Event(2, 5, "swap", {"txn": [1, 3], "partner": 3, "slots": [1, 2]}),
        Event(0, 5, "mission_start", {}),
        Event(0, 9, "mission_end", {}),
        Event(0, 9, "contact", {"a": 1, "b": 2, "dist_m": 0.1}),
        Command("start", 1), Command("hold", 2, me), Command("resume", 3, 0, True),
        Command("land", 4, me), Command("pause", 5),
        CommandAck(2, "hold", 2, True, "holding"),
    ]
    msgs += [Swap(2, me, message_to_dict(m)) for m in SWAP_MESSAGES]
    return msgs


def wire_payloads(me: int = 1) -> list[bytes]:
    return [encode(m) for m in wire_messages(me)]  # type: ignore[arg-type]


def truth_payloads() -> list[bytes]:
    return [encode_truth(TruthSample(1, 2.5, (1.0, 2.0, -3.0), (0.0, 0.1, 0.0),
                                     (0.0, 0.0, 0.5), True, "OFFBOARD"))]


def plant_stats_payloads() -> list[bytes]:
    return [encode_plant_stats(PlantStats(10.0, 2500, 1.0, 0, 0.0, 1))]


def _packed(msgs: list[mavlink.MAVLink_message], sysid: int, compid: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return [bytes(m.pack(mav)) for m in msgs]


def plant_inbound_frames(vehicle: int = 1) -> list[bytes]:
    """What a companion or a GCS sends to a vehicle: every message the plant handles."""
    m = mavlink
    msgs = [
        m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID,
                                    0, 0, m.MAV_STATE_ACTIVE, 3),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                       0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                                       21196, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0,
                                       0, 0),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 4, 6, 0, 0,
                                       0, 0),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                       0, 5),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0,
                                       0),
        m.MAVLink_command_long_message(vehicle, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32,
                                       10000, 0, 0, 0, 0, 0),
        m.MAVLink_command_int_message(vehicle, 1, m.MAV_FRAME_GLOBAL, m.MAV_CMD_DO_SET_MODE,
                                      0, 0, 1, 6, 0, 0, 0, 0, 0),
        m.MAVLink_set_mode_message(vehicle, 1, 6 << 16),
        m.MAVLink_set_position_target_local_ned_message(0, vehicle, 1, m.MAV_FRAME_LOCAL_NED,
                                                        0x0C3F, 0, 0, 0, 0, 0, 0, 1, 0, -1,
                                                        0, 0),
        m.MAVLink_set_position_target_local_ned_message(0, vehicle, 1, m.MAV_FRAME_LOCAL_NED,
                                                        0x0DF8, 1, 2, -3, 0, 0, 0, 0, 0, 0,
                                                        0, 0),
        m.MAVLink_timesync_message(0, 123456789),
        m.MAVLink_param_request_list_message(vehicle, 1),
        m.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7),
    ]
    return _packed(msgs, 255, m.MAV_COMP_ID_ONBOARD_COMPUTER)


def agent_inbound_frames(vehicle: int = 1) -> list[bytes]:
    """What a vehicle sends its agent: positions, heartbeats in every PX4 mode the agent
    tells apart, command acks, and a frame it drops by its header."""
    m = mavlink
    custom = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    armed = custom | m.MAV_MODE_FLAG_SAFETY_ARMED
    msgs = [
        m.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3),
        m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, armed,
                                    6 << 16, m.MAV_STATE_ACTIVE, 3),
        m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, custom,
                                    (4 << 16) | (6 << 24), m.MAV_STATE_STANDBY, 3),
        m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, armed,
                                    (4 << 16) | (3 << 24), m.MAV_STATE_ACTIVE, 3),
        m.MAVLink_command_ack_message(m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 255, 191),
        m.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0),
    ]
    return _packed(msgs, vehicle, m.MAV_COMP_ID_AUTOPILOT1)


def crc_extras() -> dict[int, int]:
    return {msgid: cls.crc_extra for msgid, cls in mavlink.mavlink_map.items()}
