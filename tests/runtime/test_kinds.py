"""gscommon/kinds.py: the event kinds and vehicle states as enums — same bytes on the wire
as the free strings they replace, every producer's value in the vocabulary, and what a
consumer does with a value it does not know (show it raw, count it, never raise)."""

from __future__ import annotations

import ast
import random
from pathlib import Path

import pytest

from agent.offboard import OffboardState
from ground.monitor.render import agent_cells
from ground.monitor.state import MonitorState
from ground.monitor.text import event_text
from gscommon.kinds import (
    EventKind,
    HoldCommand,
    HoldReason,
    VehicleReport,
    VehicleState,
    format_vehicle,
    parse_vehicle,
    swap_event_kind,
)
from gscommon.wire import Event, Telemetry, decode, encode

ROOT = Path(__file__).resolve().parents[2]


def test_an_enum_kind_encodes_to_the_bytes_of_its_string():
    ev = Event(3, 1_000, EventKind.SWAP_ABORT, {"what": HoldReason.LEADER_LOST})
    assert encode(ev) == encode(Event(3, 1_000, "swap_abort", {"what": "leader_lost"}))
    assert encode(ev).endswith(b"\xaaswap_abort\x81\xa4what\xableader_lost")
    back = decode(encode(ev))
    assert isinstance(back, Event) and back.kind == EventKind.SWAP_ABORT


def test_every_offboard_state_is_a_vehicle_state():
    for s in OffboardState:
        assert VehicleState(s.value).value == s.value


def _protocol_event_kinds() -> set[str]:
    """The literal kinds of every ``Event(t, "<kind>", ...)`` (or ``kind="<kind>"``) the
    swap protocol's modules build."""
    kinds = set()
    for path in (ROOT / "agent/core").glob("swap_*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id == "Event"):
                continue
            args = [*node.args[1:2], *(k.value for k in node.keywords if k.arg == "kind")]
            kinds |= {a.value for a in args if isinstance(a, ast.Constant)}
    return kinds


def test_every_swap_protocol_event_has_a_kind():
    kinds = _protocol_event_kinds()
    assert {"initiate", "abort", "applied", "conflict"} <= kinds  # the scan sees them
    assert "no_vacant_slot" in kinds
    for k in kinds - {"no_vacant_slot"}:
        assert swap_event_kind(k) == "swap_" + k
    assert swap_event_kind("no_vacant_slot") == EventKind.NO_VACANT_SLOT
    with pytest.raises(ValueError):
        swap_event_kind("no_such_event")


def test_held_and_pending_states():
    s = VehicleState.held(HoldCommand.LAND, HoldReason.LEADER_LOST)
    assert s is VehicleState.LAND_LEADER_LOST and s.hold_reason is HoldReason.LEADER_LOST
    assert not s.in_offboard
    p = VehicleState.pending(HoldCommand.HOLD)
    assert p is VehicleState.OFFBOARD_HOLD_PENDING and p.in_offboard and p.hold_reason is None
    assert VehicleState.OFFBOARD.in_offboard and not VehicleState.LOST_OFFBOARD.in_offboard
    assert sum(s.hold_reason is not None for s in VehicleState) == 12  # 3 commands x 4


@pytest.mark.parametrize("state", list(VehicleState))
def test_vehicle_text_round_trips(state):
    assert format_vehicle(state) == state.value
    assert parse_vehicle(format_vehicle(state)) == VehicleReport(state)
    text = format_vehicle(state, True, 4, 3)
    assert text == f"{state.value} armed=True mode=4.3"
    r = parse_vehicle(text)
    assert r == VehicleReport(state, True, 4, 3) and r.known


def test_unknown_vehicle_text_is_kept_raw():
    r = parse_vehicle("hovering_nicely armed=yes mode=x.7 extra")
    assert r == VehicleReport("hovering_nicely", None, None, 7)
    assert not r.known and not r.in_offboard and r.hold_reason is None
    assert parse_vehicle("   ") == VehicleReport("")
    assert parse_vehicle("z" * 300).state == "z" * 40


def test_parse_vehicle_never_raises_on_garbage():
    rng = random.Random(7)
    alphabet = "abfilnorst_=. 0123456789TrueFalse\x00\u00e9"
    for _ in range(2000):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randrange(0, 60)))
        r = parse_vehicle(text)
        assert isinstance(r.state, str) and len(r.state) <= 40


def _tel(agent: int, vehicle: str) -> Telemetry:
    return Telemetry(agent, 0, agent - 1, 0, 0.1, 0.2, 0.025, -1.0, (), 100.0, 0.5, 2.5,
                     60.0, vehicle, True, 1.5, 3.0, 12.0)


def test_the_monitor_shows_and_counts_what_it_does_not_know(pentagon):
    st = MonitorState("t", pentagon, clock=lambda: 100.0, wall=lambda: 1.7e9)
    st.on_event(Event(2, 0, "brand_new_kind", {"x": 1}))
    assert event_text(Event(2, 0, "brand_new_kind", {"x": 1})) == "brand_new_kind: x=1"
    st.on_telemetry(_tel(1, "hovering_nicely armed=True mode=6.0"))
    st.on_telemetry(_tel(2, "hold_leader_lost armed=True mode=4.3"))
    st.on_telemetry(_tel(3, "offboard_hold_pending armed=True mode=6.0"))
    snap = st.snapshot()
    assert snap["event_counts"]["brand_new_kind"] == 1
    assert snap["events"][-1]["text"] == "brand_new_kind: x=1"
    rows = {a["id"]: a for a in snap["agents"]}
    assert rows[1]["status"] == "ok" and agent_cells(rows[1])[2] == "hovering_nicely*"
    assert rows[2]["status"] == "vehicle"
    assert rows[3]["status"] == "ok"
    assert snap["mission"]["leader"] == "lost"  # unseen: what the followers' watch concluded
