"""The monitor's pure core and renderers, fed synthetic messages on a fake clock."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from rich.console import Console

from ground.monitor.render import agent_cells, render_plain, render_rich, sparkline
from ground.monitor.state import SCHEMA, MonitorState, json_safe
from gscommon.truth import TruthSample
from gscommon.wire import Command, CommandAck, Estimate, Event, LeaderState, Telemetry


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def tel(agent: int, slot: int, *, e1: float = 0.1, e2: float = 0.2, est_err: float = -1.0,
        vehicle: str = "offboard armed=True mode=6.0", assignment: bool = True,
        loop_hz: float = 100.0, lat: float = 1.5, cpu: float = 12.0) -> Telemetry:
    return Telemetry(agent, 0, slot, 0, e1, e2, 0.5 * (e1 * e1 + e2 * e2), est_err,
                     (1 + slot % 5, 1 + (slot + 3) % 5), loop_hz, 0.5, 2.5, 60.0, vehicle,
                     assignment, lat, 2 * lat, cpu)


def truth(vid: int, p: tuple[float, float, float]) -> TruthSample:
    return TruthSample(vid, 1.0, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, "OFFBOARD")


@pytest.fixture()
def clock() -> Clock:
    return Clock()


@pytest.fixture()
def st(pentagon, clock) -> MonitorState:
    return MonitorState("t", pentagon, clock=clock, wall=lambda: 1.7e9)


def fly(st: MonitorState, clock: Clock, sc, offsets: dict[int, tuple[float, float]]) -> None:
    """Leader at rest at (1, 2) running; agent i in slot i, at goal + offset."""
    st.on_leader(LeaderState(5_000_000, 0, True, (1.0, 2.0), (0.0, 0.0), (0.0, 0.0)))
    for i in range(1, 6):
        st.on_liveliness("alive", i, True)
        st.on_telemetry(tel(i, i - 1))
        g = sc.goals[i - 1]
        dx, dy = offsets.get(i, (0.0, 0.0))
        st.on_truth(truth(i, (1.0 + g[0] + dx, 2.0 + g[1] + dy, 10.0)))


def test_snapshot_shows_slots_one_based_delta_and_sums(st, clock, pentagon):
    fly(st, clock, pentagon, {2: (0.03, 0.04), 4: (0.0, -0.1)})
    s = st.snapshot()
    assert s["schema"] == SCHEMA and s["scenario"] == "pentagon"
    assert [a["slot"] for a in s["agents"]] == [1, 2, 3, 4, 5]
    deltas = [a["delta_m"] for a in s["agents"]]
    assert_allclose(deltas, [0.0, 0.05, 0.0, 0.1, 0.0], atol=1e-6)  # float32-free: exact
    assert s["sum_delta_sq"] == pytest.approx(0.05**2 + 0.1**2)
    assert s["V"] == pytest.approx(5 * 0.5 * (0.1**2 + 0.2**2))
    assert s["alive"] == 5 and s["expected"] == 5 and s["seen"] == 5
    assert s["mission"] == {"t_s": 5.0, "leader": "running", "leader_age_s": 0.0}
    json.dumps(s, allow_nan=False)  # strict JSON


def test_delta_uses_leader_propagated_to_the_truth_arrival(st, clock, pentagon):
    """p0(t + dt) = p + v dt + u dt^2 / 2 with dt between the two arrivals."""
    st.on_leader(LeaderState(1_000_000, 0, True, (0.0, 0.0), (0.2, 0.0), (0.0, 0.4)))
    st.on_telemetry(tel(1, 0))
    clock.t += 0.05
    g = pentagon.goals[0]
    st.on_truth(truth(1, (0.2 * 0.05 + g[0], 0.5 * 0.4 * 0.05**2 + g[1], 0.0)))
    assert st.snapshot()["agents"][0]["delta_m"] == pytest.approx(0.0, abs=1e-12)
    assert st.mission_time_s() == pytest.approx(1.05)


def test_without_a_scenario_delta_is_na(clock):
    st = MonitorState("t", None, clock=clock)
    st.on_leader(LeaderState(0, 0, False, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    st.on_telemetry(tel(3, 2))
    st.on_truth(truth(3, (0.0, 0.0, 0.0)))
    s = st.snapshot()
    assert s["expected"] is None and s["sum_delta_sq"] is None
    assert [a["id"] for a in s["agents"]] == [3] and s["agents"][0]["delta_m"] is None
    assert s["mission"]["leader"] == "waiting" and s["mission"]["t_s"] is None
    assert "n/a (needs --scenario)" in render_plain(s)


def test_nan_and_sentinels_are_na(st, clock):
    # a Telemetry built in-process can hold NaN (the wire decoder would reject it)
    st.on_telemetry(Telemetry(1, 0, 0, 0, math.nan, math.inf, math.nan, -1.0, (), math.nan,
                              -1.0, -1.0, 0.0, "wait_heartbeat", False, -1.0, -1.0, -1.0))
    s = st.snapshot()
    a = s["agents"][0]
    for k in ("e1_m", "e2_m_s", "v_i", "est_err_m", "loop_hz", "late_p50_ms", "lat_p99_ms",
              "cpu_pct"):
        assert a[k] is None, k
    assert s["V"] is None
    json.dumps(s, allow_nan=False)
    cells = agent_cells(a)
    assert cells[6] == "n/a" and cells[8] == "n/a" and cells[-1] == "n/a"
    assert cells[4] == "-"  # safety filter: not active
    assert "nan" not in render_plain(s).lower()


def test_agents_disappearing(st, clock, pentagon):
    fly(st, clock, pentagon, {})
    st.on_liveliness("alive", 3, False)
    s = st.snapshot()
    a3 = s["agents"][2]
    assert s["alive"] == 4 and a3["status"] == "left" and a3["alive"] is False
    assert s["V"] == pytest.approx(4 * 0.5 * (0.1**2 + 0.2**2))  # 3 no longer counts
    assert s["events"][-1]["kind"] == "left" and s["events"][-1]["agent"] == 3
    assert "left" in render_plain(s).splitlines()[5]  # its row says so
    # telemetry that stops: stale after 2 s, dropped from the sums
    clock.t += 2.5
    st.on_telemetry(tel(1, 0))
    s = st.snapshot()
    assert [a["status"] for a in s["agents"]] == ["ok", "stale", "left", "stale", "stale"]
    assert s["V"] == pytest.approx(0.5 * (0.1**2 + 0.2**2))
    assert s["mission"]["leader"] == "silent"
    # a duplicate DELETE logs nothing new; a rejoin does
    n = len(s["events"])
    st.on_liveliness("alive", 3, False)
    st.on_liveliness("alive", 3, True)
    evs = st.snapshot()["events"]
    assert len(evs) == n + 1 and evs[-1]["kind"] == "joined"


def test_malformed_counted_and_logged_once_per_source(st):
    for _ in range(3):
        st.on_malformed("telemetry", "not msgpack: ExtraData")
    st.on_malformed("truth", "expected a map")
    s = st.snapshot()
    assert s["malformed"] == {"total": 4, "by_source": {"telemetry": 3, "truth": 1}}
    assert [e["kind"] for e in s["events"]] == ["malformed", "malformed"]
    assert "malformed 4 (telemetry 3, truth 1)" in render_plain(s)
    st.ingest(object())  # not a message at all
    assert st.snapshot()["malformed"]["by_source"]["unexpected"] == 1


def test_swaps_counted_once_per_transaction_with_e_cur_to_e_new(st, clock):
    st.on_leader(LeaderState(150_000, 0, True, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    data = {"t": 0.15, "agents": [2, 4], "slots_before": [2, 4], "slots_after": [4, 2],
            "e_cur": 1.2469, "e_new": 1.2460, "criterion": "paper", "txn": "2.1"}
    st.on_event(Event(2, 1, "swap", data))
    st.on_event(Event(2, 1, "swap", data))  # a duplicate delivery
    st.on_event(Event(4, 1, "slot_change", {"old_slot": 4, "new_slot": 2}))  # quiet
    st.on_event(Event(1, 1, "swap", dict(data, txn="1.7", agents=[1, 3])))
    s = st.snapshot()
    assert s["swaps"] == 2
    assert s["event_counts"] == {"swap": 3, "slot_change": 1}
    texts = [e["text"] for e in s["events"]]
    assert texts[0] == "swap agents 2<->4: slots 2,4 -> 4,2  e 1.247 -> 1.246  (t=0.15 s)"
    assert s["events"][0]["mission_t_s"] == 0.15


def test_hostile_event_payloads_render(st):
    st.on_event(Event(7, 1, "swap", {"agents": "x", "e_cur": "[bold red]boom", "e_new": None,
                                     "blob": b"\x00\xff", "deep": [[[[[[[[1]]]]]]]],
                                     "f": math.nan}))
    st.on_event(Event(7, 1, "[link]markup[/link]", {"what": "[red]x" * 50}))
    st.on_event(Event(0, 1, "mission_start", {}))
    s = st.snapshot()
    json.dumps(s, allow_nan=False)
    assert s["events"][0]["data"]["blob"] == "00ff" and s["events"][0]["data"]["f"] is None
    con = Console(file=io.StringIO(), width=200, record=True)
    con.print(render_rich(s))
    text = con.export_text()
    assert "[link]markup[/link]" in text  # shown literally, not parsed as markup
    assert "e n/a -> n/a" in text
    assert "leader: mission clock started (? followers)" in text


def test_commands_and_acks_in_the_log(st):
    st.on_command(Command("pause", 42, 0))
    st.on_ack(CommandAck(1, "pause", 42, True))
    st.on_ack(CommandAck(2, "pause", 42, False, "busy"))
    st.on_event(Event(1, 1, "command", {"cmd": "pause", "seq": 42}))  # duplicates the ack
    st.on_event(Event(3, 1, "command_rejected", {"command": "hold", "result": 4,
                                                 "state": "offboard"}))
    evs = st.snapshot()["events"]
    assert [(e["agent"], e["kind"], e["level"]) for e in evs] == [
        (None, "cmd", "info"), (1, "ack", "info"), (2, "nack", "warn"),
        (3, "command_rejected", "warn")]
    assert evs[0]["text"] == "pause #42 to every agent"
    assert evs[2]["text"] == "REFUSED pause #42 (busy)"
    assert "rejected hold (MAV_RESULT 4)" in evs[3]["text"]


def test_estimator_error_from_beacons_when_the_agent_does_not_hear_the_leader(st, clock):
    st.on_leader(LeaderState(2_000_000, 1_000_000, True, (1.0, 0.0), (0.5, 0.0), (0.0, 0.0)))
    st.on_telemetry(tel(2, 1, est_err=-1.0))
    st.on_telemetry(tel(1, 0, est_err=0.004))
    # a beacon stamped 0.2 s after the leader sample: p0 = (1.1, 0); estimate 0.03 off
    st.on_estimate(Estimate(2, 1, 0, 1_200_000, (0.0, 0.0), (0.0, 0.0),
                            (1.1, 0.03, 0.5, 0.0, 0.0, 0.0)))
    st.on_estimate(Estimate(1, 0, 0, 1_200_000, (0.0, 0.0), (0.0, 0.0),
                            (9.0, 9.0, 0.0, 0.0, 0.0, 0.0)))
    a1, a2 = st.snapshot()["agents"][:2]
    assert a1["est_err_m"] == 0.004 and a1["est_err_src"] == "agent"  # its own figure wins
    assert a2["est_err_m"] == pytest.approx(0.03) and a2["est_err_src"] == "beacon"
    st.on_estimate(Estimate(2, 1, 0, 9_000_000, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6))  # 8 s off
    assert st.snapshot()["agents"][1]["est_err_m"] is None


def test_trend_and_completion(st, clock, pentagon):
    assert not st.complete() and not st.seen_anything
    for k in range(6):
        fly(st, clock, pentagon, {1: (0.1 / (k + 1), 0.0)})
        st.tick()
        st.tick()  # at most one point per period
        clock.t += 0.5
    assert st.complete() and st.seen_anything
    tr = st.snapshot()["trend"]
    assert len(tr["V"]) == 6 and tr["period_s"] == 0.5
    assert tr["sum_delta_sq"][-1] == pytest.approx((0.1 / 6) ** 2)
    assert np.all(np.diff(tr["sum_delta_sq"][1:]) < 0)


def test_unknown_agent_is_flagged(st):
    st.on_telemetry(tel(9, 0))
    assert st.snapshot()["agents"][-1]["status"] == "unknown"


def test_sparkline_log_scale_and_gaps():
    assert sparkline([1.0, 10.0, 100.0, None, 0.0]) == "▁▅█  "
    assert sparkline([]) == ""
    assert sparkline([None, math.nan]) == "  "
    assert sparkline([3.0, 3.0]) == "▁▁"
    assert sparkline([1.0, 1e7], ascii_only=True) == "_@"
    assert len(sparkline([1.0] * 100, width=24)) == 24


def test_plain_render_is_ascii_when_asked_and_shows_status(st, clock, pentagon):
    fly(st, clock, pentagon, {})
    st.on_event(Event(2, 1, "vehicle", {"state": "lost_offboard", "was": "offboard"}))
    out = render_plain(st.snapshot(), status_line="up: 8 processes", ascii_only=True)
    out.encode("ascii")
    lines = out.splitlines()
    assert lines[0].startswith("== goalswap monitor: swarm t (pentagon)  mission 5.00 s")
    assert "alive 5/5" in lines[0] and lines[1] == "up: 8 processes"
    assert "|d| m" in lines[3] and "offboard*" in lines[4]
    assert "vehicle lost_offboard (was offboard)" in out
    assert "\x1b" not in out


def test_json_safe_bounds_network_values():
    v = json_safe({"a": [1, 2.5, math.inf, b"ab", {"b": object()}], 3: "x" * 1000})
    assert v["a"][:4] == [1, 2.5, None, "6162"] and v["a"][4]["b"].startswith("<object")
    assert len(v["3"]) == 300
    json.dumps(v, allow_nan=False)


def test_truth_before_the_first_leader_sample_gets_its_delta_then(st, pentagon):
    st.on_telemetry(tel(1, 0))
    g = pentagon.goals[0]
    st.on_truth(truth(1, (g[0] + 0.3, g[1] + 0.4, 0.0)))
    assert st.snapshot()["agents"][0]["delta_m"] is None
    st.on_leader(LeaderState(0, 0, False, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    assert st.snapshot()["agents"][0]["delta_m"] == pytest.approx(0.5)


def test_a_flood_of_ids_and_kinds_is_bounded(clock):
    from ground.monitor.state import MAX_AGENTS, MAX_KINDS

    st = MonitorState("t", None, clock=clock)
    for i in range(1, MAX_AGENTS + 50):
        st.on_telemetry(tel(i, 0))
    for k in range(MAX_KINDS + 50):
        st.on_event(Event(1, 0, f"kind{k}", {}))
    s = st.snapshot(events=0)
    assert len(s["agents"]) == MAX_AGENTS and s["events"] == []
    assert s["malformed"]["by_source"]["agent table"] == 49
    assert len(s["event_counts"]) == MAX_KINDS + 1 and s["event_counts"]["other"] == 50


def test_plain_lists_only_events_not_shown_before(st):
    for k in range(12):
        st.on_event(Event(1, 0, "fault", {"what": f"f{k}"}))
    s = st.snapshot()
    assert [e["seq"] for e in s["events"]] == list(range(1, 13))
    first = render_plain(s, max_events=8)
    assert "events: (4 earlier not shown)" in first and "fault: f11" in first
    assert "fault: f3 " not in first
    again = render_plain(s, after_seq=10)
    assert "fault: f9" not in again and "fault: f10" in again and "fault: f11" in again
    assert "events:" not in render_plain(s, after_seq=12)


def test_a_monitor_started_after_the_leader_died_says_what_the_followers_concluded(st, clock):
    # no leader sample at all (it died before this monitor started); the followers hold
    for i in range(1, 6):
        st.on_liveliness("alive", i, True)
        st.on_telemetry(tel(i, i - 1, vehicle="hold_leader_lost armed=True mode=4.3"))
    snap = st.snapshot()
    assert snap["mission"]["leader"] == "lost"
    assert [r["status"] for r in snap["agents"]] == ["vehicle"] * 5  # flagged, not "ok"
    assert "mission over  leader lost" in render_plain(snap)
    st.on_telemetry(tel(2, 1, vehicle="hold_mission_end armed=True mode=4.3"))
    st.on_telemetry(tel(1, 0, vehicle="hold_mission_end armed=True mode=4.3"))
    snap = st.snapshot()
    assert snap["mission"]["leader"] == "lost"  # agents 3-5 still report the loss
    for i in range(3, 6):
        st.on_telemetry(tel(i, i - 1, vehicle="hold_mission_end armed=True mode=4.3"))
    snap = st.snapshot()
    assert snap["mission"]["leader"] == "ended"
    assert [r["status"] for r in snap["agents"]] == ["ok"] * 5  # a normal end is no fault


def test_closest_pair_from_truth_flagged_below_min_separation(st, clock, pentagon):
    sep, contact = pentagon.safety.min_separation_m, 2 * pentagon.safety.vehicle_radius_m
    # goals 3 and 4 are 0.936 m apart in y: moved towards each other to halfway between
    # the contact distance and the separation
    gap = 0.5 * (sep + contact)
    off = 0.5 * (2 * 0.468 - gap)
    fly(st, clock, pentagon, {3: (0.0, -off), 4: (0.0, off)})
    s = st.snapshot()
    c = s["closest"]
    assert c["pair"] == [3, 4] and c["source"] == "truth"
    assert c["distance_m"] == pytest.approx(gap)
    assert c["min_separation_m"] == sep and c["contact_m"] == pytest.approx(contact)
    assert c["below_min_separation"] is True and c["contact"] is False
    head = render_plain(s).splitlines()[0]
    assert f"closest 3-4 {gap:.2f} m BELOW min_separation {sep:.3g} m" in head
    rich_head = render_rich(s).renderables[0]
    assert any("red" in str(sp.style) for sp in rich_head.spans)
    json.dumps(s, allow_nan=False)


def test_closest_pair_from_the_estimates_without_fresh_truth(st, clock, pentagon):
    fly(st, clock, pentagon, {})
    clock.t += 5.0  # the truth goes stale
    for i, p in ((1, (0.0, 0.0)), (2, (3.0, 0.0)), (5, (0.0, 0.52))):
        st.on_estimate(Estimate(i, i - 1, 0, 0, p, (0.0, 0.0), (0.0,) * 6))
    c = st.snapshot()["closest"]
    assert c["pair"] == [1, 5] and c["source"] == "estimates"
    assert c["distance_m"] == pytest.approx(0.52)
    assert c["below_min_separation"] is (0.52 < pentagon.safety.min_separation_m)
    head = render_plain(st.snapshot()).splitlines()[0]
    assert "closest 1-5 0.52 m (est.)" in head and "BELOW" not in head
    clock.t += 5.0  # everything stale: no closest pair
    assert st.snapshot()["closest"] is None
    assert "closest" not in render_plain(st.snapshot()).splitlines()[0]


def test_safety_column_and_safety_and_contact_events(st, clock, pentagon):
    from dataclasses import replace

    fly(st, clock, pentagon, {})
    st.on_telemetry(replace(tel(2, 1), safety_active=True, closest_m=0.45))
    s = st.snapshot()
    rows = {a["id"]: a for a in s["agents"]}
    assert rows[2]["safety_active"] is True and rows[2]["closest_m"] == 0.45
    assert rows[1]["safety_active"] is False and rows[1]["closest_m"] is None  # -1: unknown
    assert agent_cells(rows[2])[4] == "on" and agent_cells(rows[1])[4] == "-"
    lines = render_plain(s).splitlines()
    assert lines[2].split()[4] == "safe"  # the column header row: id slot link GA safe
    st.on_event(Event(2, 1, "safety_start", {"t_s": 1.0, "closest_m": 0.45}))
    st.on_event(Event(2, 1, "safety_end", {"t_s": 1.3, "duration_s": 0.3, "closest_m": 0.41,
                                           "max_correction_m_s2": 2.5}))
    st.on_event(Event(0, 1, "contact", {"vehicles": [4, 2], "distance_m": 0.19,
                                        "phase": "start", "plant_t_s": 3.0}))
    s = st.snapshot()
    assert s["contacts"] == {"seen": 1, "active": [[2, 4]]}
    head = render_plain(s).splitlines()[0]
    assert "CONTACTS 1 (now 2-4)" in head
    st.on_event(Event(0, 1, "contact", {"vehicles": [4, 2], "distance_m": 0.23,
                                        "phase": "end", "plant_t_s": 3.5, "duration_s": 0.5,
                                        "min_distance_m": 0.08}))
    s = st.snapshot()
    assert s["contacts"] == {"seen": 1, "active": []}
    ev = s["events"][-4:]
    assert [e["text"] for e in ev] == [
        "safety filter engaged (closest neighbour 0.450 m)",
        "safety filter released after 0.30 s (closest 0.410 m, max correction 2.5 m/s^2)",
        "CONTACT: vehicles 4 and 2 0.190 m apart",
        "contact of vehicles 4 and 2 ended after 0.50 s (closest 0.080 m)"]
    assert [e["level"] for e in ev] == ["info", "info", "warn", "info"]
    out = render_plain(s, max_events=4)
    assert "plant: CONTACT: vehicles 4 and 2" in out and "agent 2: safety filter" in out
    st.on_event(Event(0, 1, "contact", {"vehicles": "x", "phase": None}))  # hostile
    assert "CONTACT: vehicles ? and ?" in st.snapshot()["events"][-1]["text"]
    json.dumps(st.snapshot(), allow_nan=False)


def test_slot_state_and_leader_path_show_and_a_slot_held_twice_is_flagged(st, clock,
                                                                          pentagon):
    """What issue 10's operator could not see: a follower that lost its slot or has no
    path to the leader is not ``ok``, and two live agents on one slot is a header flag."""
    from dataclasses import replace

    from ground.monitor.render import closest_text
    fly(st, clock, pentagon, {})
    st.on_telemetry(replace(tel(2, 1), slot_state="beaten"))
    st.on_telemetry(replace(tel(4, 3), leader_path=False))
    st.on_telemetry(replace(tel(5, 2)))  # agent 5 says it holds slot 3, as agent 3 does
    snap = st.snapshot()
    rows = {a["id"]: a for a in snap["agents"]}
    assert rows[2]["status"] == "beaten" and rows[2]["slot_state"] == "beaten"
    assert rows[4]["status"] == "no_leader_path" and rows[4]["leader_path"] is False
    assert rows[1]["status"] == "ok"
    assert snap["slot_conflicts"] == [{"slot": 3, "agents": [3, 5]}]
    # agent 5 sits at goal 5 but claims slot 3: far from the goal it claims, so drift too
    assert snap["status"]["flags"] == ["drift 5", "beaten 2", "no_leader_path 4",
                                       "slot 3 held by 3+5"]
    assert agent_cells(rows[2])[1] == "2 lost" and agent_cells(rows[4])[1] == "4!"
    text, flagged = closest_text(snap)
    assert "SLOT HELD TWICE 3: 3+5" in text and flagged
    st.on_liveliness("alive", 5, False)  # a dead agent's last word holds nothing
    assert st.snapshot()["slot_conflicts"] == []
    json.dumps(snap, allow_nan=False)


def test_drift_threshold_is_half_the_smallest_goal_spacing(pentagon):
    from ground.monitor.state import drift_threshold_m

    assert drift_threshold_m(np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])) == 0.5
    assert drift_threshold_m(np.zeros((1, 2))) == math.inf
    g = pentagon.goals
    assert drift_threshold_m(g) == pytest.approx(0.5 * np.linalg.norm(g[0] - g[1]))


def test_formation_drift_from_truth_is_flagged_although_v_is_small(st, clock, pentagon):
    """A formation detached from its leader while every agent's V stays small (issue 10):
    the monitor measures each vehicle against p0 + its goal, not V alone."""
    thr = st.drift_threshold_m
    fly(st, clock, pentagon, {2: (thr + 0.2, 0.0), 4: (0.0, 0.9 * thr)})
    s = st.snapshot()
    rows = {a["id"]: a for a in s["agents"]}
    assert rows[2]["drift"] is True and rows[2]["status"] == "drift"
    assert rows[2]["drift_src"] == "truth" and rows[2]["drift_m"] == pytest.approx(thr + 0.2)
    assert rows[4]["drift"] is False and rows[4]["status"] == "ok"  # below the threshold
    assert s["V"] < 0.2  # V says all is well
    assert s["status"]["overall"] == "warn" and s["status"]["drifting"] == [2]
    assert s["status"]["flags"] == ["drift 2"]
    text = render_plain(s)
    assert "status WARN: drift 2 (> 0.47 m from goal vs leader)" in text
    assert "DRIFT" in text.splitlines()[4]  # agent 2's row (header, sums, columns, 1, 2)
    json.dumps(s, allow_nan=False)


def test_without_truth_the_drift_comes_from_the_estimate_beacons(pentagon, clock):
    st = MonitorState("t", pentagon, clock=clock, wall=lambda: 1.7e9)
    st.on_leader(LeaderState(5_000_000, 1_000, True, (1.0, 2.0), (0.0, 0.0), (0.0, 0.0)))
    for i in range(1, 6):
        st.on_liveliness("alive", i, True)
        st.on_telemetry(tel(i, i - 1))
        g = pentagon.goals[i - 1]
        off = 2.5 if i == 3 else 0.0  # agent 3 flies 2.5 m off, relative to the leader
        st.on_estimate(Estimate(i, i - 1, 0, 1_000, (1.0 + g[0] + off, 2.0 + g[1]),
                                (0.0, 0.0), (1.0, 2.0, 0.0, 0.0, 0.0, 0.0)))
    s = st.snapshot()
    rows = {a["id"]: a for a in s["agents"]}
    assert rows[3]["drift"] and rows[3]["drift_src"] == "estimate"
    assert rows[3]["drift_m"] == pytest.approx(2.5, abs=1e-5)
    assert [a["id"] for a in s["agents"] if a["drift"]] == [3]
    assert s["status"]["flags"] == ["drift 3"]
    assert "(est) DRIFT" in render_plain(s)
    # before the mission runs nothing is flagged (vehicles are at their start positions)
    st.on_leader(LeaderState(0, 1_000, False, (1.0, 2.0), (0.0, 0.0), (0.0, 0.0)))
    assert st.snapshot()["status"] == {"overall": "ok", "flags": [],
                                       "drift_threshold_m": st.drift_threshold_m,
                                       "drifting": []}


def test_a_late_event_says_so_in_the_log(st, clock):
    st.on_event(Event(2, 1, "failsafe", {"what": "leader_lost", "after_s": 1.0, "late": True,
                                         "late_by_s": 2.5, "late_dropped": 3}))
    line = st.snapshot()["events"][-1]
    assert line["text"] == ("failsafe: what=leader_lost, after_s=1.0 (LATE: raised 2.5 s "
                            "earlier, router outage; 3 earlier events dropped)")
    assert line["data"]["late"] is True
