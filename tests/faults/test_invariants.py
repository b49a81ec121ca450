"""ground/faults/invariants.py on synthetic records: each check passes a clean run and
fires on a record that violates it (a check that cannot fail is worthless)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from ground.faults.invariants import (
    CheckParams,
    Claim,
    Fault,
    Timeline,
    check,
    live_at,
    slot_conflicts,
    status_problems,
    timeline_from_recording,
    vehicle_failsafes,
)
from ground.recording.reader import load_recording
from ground.recording.record import McapSink
from gscommon.keys import Keys
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample, encode_truth
from gscommon.wire import LeaderState, Telemetry, encode

GOALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
END = 10.0
RATE = 100.0


def _tel(agent: int, t: float, slot: int, epoch: int = 0, hz: float = RATE,
         flying: bool = True, state: str = "held", path: bool = True) -> Claim:
    return Claim(t, agent, slot, epoch, hz, flying, "offboard" if flying else "lost_offboard",
                 state, path)


def clean(end: float = END) -> Timeline:
    """Three agents on their goals around a leader moving at 0.2 m/s along x, telemetry at
    10 Hz, truth at 20 Hz, every token up at t = -1."""
    tl = Timeline(goals=GOALS, rate_hz=RATE, end_s=end)
    t_tel = np.arange(0.0, end + 1e-9, 0.1)
    t_tru = np.arange(0.0, end + 1e-9, 0.05)
    lead = np.stack([0.2 * t_tru, 0.0 * t_tru], axis=-1)
    tl.leader = (t_tru, lead)
    for a in (1, 2, 3):
        tl.claims[a] = [_tel(a, float(t), a - 1) for t in t_tel]
        tl.alive[a] = [(-1.0, True)]
        tl.truth[a] = (t_tru, lead + GOALS[a - 1])
    return tl


FAULT = Fault("kill agent 3", 2.0, 2.0, (3,))
P = CheckParams(min_separation_m=0.2, converge_tol_m=0.1)


def test_a_clean_run_passes_every_check():
    v = check(clean(), FAULT, P)
    assert v.ok, v.problems
    f = v.figures
    assert f.slot_violations == 0 and f.safe_s == 0.0 and f.reconverge_s == 0.0
    assert f.detection_s is None  # nobody reacted: nothing happened
    assert f.min_distance_m == pytest.approx(np.sqrt(2.0))
    assert "ok" in v.line()


def test_a_slot_held_twice_after_the_settle_time_fails_a():
    tl = clean()
    # agent 3 restarts at t = 3 in slot 2 (0-based 1, agent 2's) and keeps it
    tl.claims[3] = [c if c.t_s < 3.0 else _tel(3, c.t_s, 1) for c in tl.claims[3]]
    v = check(tl, FAULT, P)
    assert not v.ok
    assert any(p.startswith("(a) slot 2 held by agents [2, 3]") for p in v.problems), v.problems
    assert v.figures.slot_violations > 100
    assert v.figures.safe_s == pytest.approx(END - FAULT.t0_s + P.step_s, abs=0.06)


def test_a_conflict_resolved_within_the_settle_time_passes_but_is_timed():
    tl = clean()
    tl.claims[3] = [_tel(3, c.t_s, 1) if 2.5 <= c.t_s < 3.5 else c for c in tl.claims[3]]
    v = check(tl, FAULT, P)
    assert not any(p.startswith("(a)") for p in v.problems), v.problems
    assert v.figures.safe_s == pytest.approx(1.5, abs=0.11)  # conflict ends ~3.45
    assert slot_conflicts(tl, 0.0)[0][1:] == (1, (2, 3))


def test_a_dead_agents_stale_claim_does_not_count():
    tl = clean()
    tl.alive[3] = [(-1.0, True), (2.0, False)]
    tl.claims[3] = [c if c.t_s < 2.0 else _tel(3, c.t_s, 1) for c in tl.claims[3]]
    v = check(tl, FAULT, P)
    assert not any(p.startswith(("(a)", "(c)")) for p in v.problems), v.problems
    assert live_at(tl.alive[3], 1.0) and not live_at(tl.alive[3], 2.5)
    assert not live_at([], 0.0)


def test_two_vehicles_too_close_after_the_settle_time_fail_b():
    tl = clean()
    t, p = tl.truth[3]
    p = p.copy()
    late = t >= 6.0
    p[late] = tl.truth[2][1][late] + [0.05, 0.0]  # vehicle 3 parks 5 cm from vehicle 2
    tl.truth[3] = (t, p)
    v = check(tl, FAULT, P)
    assert any(x.startswith("(b) vehicles 2 and 3 0.050 m apart") for x in v.problems), \
        v.problems
    assert v.figures.min_distance_m == pytest.approx(0.05)


def test_a_survivor_that_does_not_converge_fails_c_and_has_no_reconverge_time():
    tl = clean()
    t, p = tl.truth[1]
    tl.truth[1] = (t, p + np.where(t[:, None] >= 3.0, [0.5, 0.0], 0.0))  # drifts at 3 s
    v = check(tl, FAULT, P)
    assert any(x.startswith("(c) agent 1 ends 0.500 m from its goal") for x in v.problems)
    assert v.figures.reconverge_s is None


def test_reconverge_time_is_from_the_fault_until_the_error_stays_small():
    tl = clean()
    t, p = tl.truth[1]
    tl.truth[1] = (t, p + np.where((t[:, None] >= 2.0) & (t[:, None] < 4.0), 0.5, 0.0))
    v = check(tl, FAULT, P)
    assert v.ok, v.problems
    assert v.figures.reconverge_s == pytest.approx(2.0, abs=0.06)


def test_a_live_agent_whose_vehicle_has_no_truth_at_the_end_fails_c():
    tl = clean()
    t, p = tl.truth[2]
    tl.truth[2] = (t[t < 5.0], p[t < 5.0])  # the plant stopped reporting vehicle 2
    tl.truth[1] = (t, tl.truth[1][1])
    v = check(tl, FAULT, P)
    assert any(x.startswith("(c) agent 2 is live at the end but holds no slot or has no "
                            "truth") for x in v.problems), v.problems


def test_a_live_agent_losing_its_rate_fails_d_but_not_before_the_settle_time():
    tl = clean()
    tl.claims[2] = [_tel(2, c.t_s, 1, hz=40.0) if 2.0 <= c.t_s < 3.0 else c
                    for c in tl.claims[2]]
    assert check(tl, FAULT, P).ok  # within the settle time (2.1 s after the fault)
    tl.claims[2] = [_tel(2, c.t_s, 1, hz=40.0) if 7.0 <= c.t_s < 7.5 else c
                    for c in tl.claims[2]]
    assert check(tl, FAULT, P).ok  # 5 of 60 samples: a dip (machine load), not a lost rate
    tl.claims[2] = [_tel(2, c.t_s, 1, hz=40.0) if 7.0 <= c.t_s < 9.0 else c
                    for c in tl.claims[2]]
    v = check(tl, FAULT, P)
    assert any(x.startswith("(d) agent 2's loop below 0.8 x 100 Hz in 20 of 60 telemetry "
                            "samples (lowest 40 Hz at t = 7.00 s)") for x in v.problems), \
        v.problems
    # a restarted agent's first second reports no rate: not a drop
    tl = clean()
    tl.alive[3] = [(-1.0, True), (2.0, False), (6.0, True)]
    tl.claims[3] = [c if c.t_s < 2.0 or c.t_s >= 6.9 else _tel(3, c.t_s, 2, hz=0.0)
                    for c in tl.claims[3] if c.t_s < 2.0 or c.t_s >= 6.0]
    assert check(tl, FAULT, P).ok, check(tl, FAULT, P).problems


def test_detection_is_the_first_reaction_of_another_agent():
    tl = clean()
    tl.events = [(1.0, 2, "neighbour_left", {}), (2.3, 3, "neighbour_left", {}),
                 (2.4, 1, "swap", {}), (2.45, 1, "vehicle", {"state": "offboard"}),
                 (2.6, 2, "neighbour_left", {"agent": 3})]
    assert check(tl, FAULT, P).figures.detection_s == pytest.approx(0.6)
    tl.events.insert(4, (2.5, 1, "vehicle", {"state": "lost_offboard"}))
    assert check(tl, FAULT, P).figures.detection_s == pytest.approx(0.5)


def test_a_short_recording_is_a_problem():
    v = check(clean(end=3.0), FAULT, P)
    assert any("before the settle time" in x for x in v.problems)


def test_status_must_match_what_up_printed():
    ok = {"result": "ok", "died": {}}
    assert status_problems(0, ok) == []
    assert status_problems(1, {"result": "stopped: SIGINT", "died": {"agent3": -9}}) == []
    assert status_problems(1, {"result": "failed: agent3 died", "died": {"agent3": -9}}) == []
    assert status_problems(1, ok) == ["up.json says 'ok' but up exited 1"]
    died_ok = status_problems(1, {"result": "ok", "died": {"agent3": -9}})
    assert "up.json says 'ok' although agent3 died" in died_ok
    assert status_problems(0, {"result": "ok", "died": {"plant": -9}}) == [
        "up.json says 'ok' although plant died", "up exited 0 although plant died"]
    assert status_problems(0, {"result": "collision", "died": {}}) == [
        "up exited 0 but up.json says 'collision'"]
    assert status_problems(3, None) == ["up exited 3 without writing up.json"]


def test_a_recording_becomes_a_timeline_on_the_mission_clock(tmp_path: Path,
                                                             pentagon: Scenario):
    """Through a real MCAP file: telemetry, liveliness, truth and the leader, shifted by
    the leader's receive-minus-mission offset."""
    keys = Keys("fx")
    buf = io.BytesIO()
    sink = McapSink(buf, "fx", {"swarm": "fx"})
    t0_ns = 1_700_000_000 * 10**9  # wall clock of mission t = 0, received 2 ms later
    for k in range(50):
        t_us = k * 100_000
        rx = t0_ns + t_us * 1000 + 2_000_000
        sink.write_sample(keys.leader(), encode(LeaderState(t_us, t0_ns // 1000 + t_us, True,
                                                            (0.02 * k, 0.0), (0.2, 0.0),
                                                            (0.0, 0.0))), rx)
        sink.write_sample(keys.telemetry(2), encode(Telemetry(
            2, t0_ns // 1000 + t_us, 1, 3, 0.0, 0.0, 0.0, 0.0, (1, 3), 99.0, 0.1, 0.2, 1.0,
            "offboard armed=True", True)), rx)
        sink.write_sample(keys.truth(2), encode_truth(TruthSample(
            2, k * 0.1, (0.02 * k + 0.246, 0.757, 10.0), (0.2, 0.0, 0.0), (0.0, 0.0, 0.0),
            True, "OFFBOARD")), rx)
        if k == 0:
            sink.write_liveliness(keys.alive(2), True, rx)
            sink.write_liveliness(keys.ready(2), True, rx)
        if k == 30:
            sink.write_liveliness(keys.alive(2), False, rx)
    sink.close(t0_ns + 6 * 10**9)
    path = tmp_path / "r.mcap"
    path.write_bytes(buf.getvalue())
    rec = load_recording(path)
    assert [(key.rsplit("/", 2)[-2], up) for _, key, up in rec.liveliness] == [
        ("alive", True), ("ready", True), ("alive", False)]
    tl = timeline_from_recording(rec, pentagon)
    assert list(tl.alive) == [2]
    assert tl.alive[2][0] == (pytest.approx(0.0, abs=1e-6), True)
    assert tl.alive[2][1] == (pytest.approx(3.0, abs=1e-6), False)
    c = tl.claims[2][10]
    assert (c.t_s, c.slot, c.epoch, c.loop_hz) == (pytest.approx(1.0, abs=1e-6), 1, 3, 99.0)
    t, p = tl.truth[2]
    assert p.shape == (50, 2) and t[10] == pytest.approx(1.0, abs=1e-6)
    assert tl.end_s == pytest.approx(4.9, abs=1e-6)
    # on its goal (slot 2 of the pentagon) while live (its token goes at 3 s): error ~0
    v = check(tl, Fault("none", 0.5, 0.5, end_s=2.9),
              CheckParams(settle_s=0.5, converge_window_s=0.5))
    assert v.figures.reconverge_s == 0.0
    assert json.loads(json.dumps(v.figures.__dict__))["slot_violations"] == 0


def test_a_failsafed_vehicle_holds_no_slot_and_is_no_survivor_but_up_must_say_so():
    tl = clean()
    # agent 3's vehicle fails safe at 3 s and stays there while agent 2 takes slot 3 over
    tl.claims[3] = [c if c.t_s < 3.0 else _tel(3, c.t_s, 2, flying=False)
                    for c in tl.claims[3]]
    tl.claims[2] = [c if c.t_s < 3.5 else _tel(2, c.t_s, 2) for c in tl.claims[2]]
    t, p = tl.truth[2]
    tl.truth[2] = (t, np.where(t[:, None] >= 3.5, tl.leader[1] + GOALS[2] + [0.0, 0.5], p))
    tl.events = [(3.0, 3, "vehicle", {"state": "lost_offboard", "was": "offboard"}),
                 (9.9, 3, "vehicle", {"state": "stopping", "was": "lost_offboard"})]
    v = check(tl, FAULT, P)
    assert not any(x.startswith(("(a)", "(c) agent 3")) for x in v.problems), v.problems
    fs = vehicle_failsafes(tl, 0.0, END)
    assert fs == [(3.0, 3, "lost_offboard")]
    assert status_problems(0, {"result": "ok", "died": {}}, fs) == [
        "up exited 0 ('ok') although the vehicles of agents [3] failed safe (agent 3: "
        "lost_offboard at t = 3.00 s)"]
    assert status_problems(3, {"result": "degraded: vehicle 3 failed safe", "died": {}},
                           fs) == []
    assert v.out_at_end == [3]
    assert status_problems(0, {"result": "ok", "died": {}}, (), v.out_at_end) == [
        "up exited 0 ('ok') although agents [3] ended out of the formation"]


def test_a_swarm_that_all_failed_safe_fails_c_and_its_failsafes_count_for_e():
    tl = clean()
    for a in (1, 2, 3):
        tl.claims[a] = [c if c.t_s < 3.0 else _tel(a, c.t_s, a - 1, flying=False)
                        for c in tl.claims[a]]
        tl.events.append((3.0, a, "failsafe", {"what": "leader_lost", "action": "hold"}))
    v = check(tl, FAULT, P)
    assert any(x.startswith("(c) no live agent flies the formation") for x in v.problems)
    assert v.figures.reconverge_s is None  # nobody holds a slot at the end
    assert [x[1:] for x in vehicle_failsafes(tl, 0.0, END)] == [(1, "leader_lost"),
                                                                (2, "leader_lost"),
                                                                (3, "leader_lost")]
    # the events lost (raised while the router was down): the telemetry still shows it
    tl.events = []
    assert [x[1:] for x in vehicle_failsafes(tl, 0.0, END)] == [(1, "lost_offboard"),
                                                                (2, "lost_offboard"),
                                                                (3, "lost_offboard")]


def test_truth_is_not_interpolated_across_a_plant_outage():
    tl = clean()
    for v in (1, 2, 3):
        t, p = tl.truth[v]
        keep = (t < 3.0) | (t >= 4.0)  # the plant was down from 3 to 4 s
        # and came back with vehicle 1 two metres off its goal, returning by 5 s
        p = p.copy()
        if v == 1:
            p[(t >= 4.0) & (t < 5.0)] += [2.0, 0.0]
        tl.truth[v] = (t[keep], p[keep])
    from ground.faults.invariants import formation_errors
    g = np.array([3.5, 4.5, 6.0])
    e = formation_errors(tl, g)[1]
    assert np.isnan(e[0]) and e[1] == pytest.approx(2.0) and e[2] == pytest.approx(0.0)


def test_a_beaten_agent_holds_no_slot_but_a_held_one_without_leader_path_must_converge():
    tl = clean()
    # agent 3 rejoins into slot 2 but knows it is beaten there: not a double claim
    tl.claims[3] = [c if c.t_s < 3.0 else _tel(3, c.t_s, 1, state="beaten")
                    for c in tl.claims[3]]
    v = check(tl, FAULT, P)
    assert not any(x.startswith(("(a)", "(c)")) for x in v.problems), v.problems
    assert v.notes == ["live at the end but holding no slot: {3: 'beaten'}"]
    # the same agent claiming it as held is a double claim
    tl.claims[3] = [c if c.t_s < 3.0 else _tel(3, c.t_s, 1) for c in tl.claims[3]]
    assert any(x.startswith("(a) slot 2") for x in check(tl, FAULT, P).problems)
    # an agent that holds its slot without a leader path and so stays put fails (c)
    tl = clean()
    tl.claims[1] = [c if c.t_s < 3.0 else _tel(1, c.t_s, 0, path=False) for c in tl.claims[1]]
    t, p = tl.truth[1]
    tl.truth[1] = (t, np.where(t[:, None] >= 3.0, p[t >= 3.0][0], p))
    assert any(x.startswith("(c) agent 1 ends 1.") and x.endswith("without a leader path)")
               for x in check(tl, FAULT, P).problems)


def test_a_committed_exchange_seen_one_telemetry_period_late_is_no_double_hold():
    """Agents 2 and 3 swap slots 2 and 3 at 5.0 s; agent 3's telemetry shows it 0.1 s late
    (10 Hz), so for one period both name slot 3 — not a violation, unlike a lasting one."""
    tl = clean()
    tl.claims[2] = [c if c.t_s < 5.0 else _tel(2, c.t_s, 2, 1) for c in tl.claims[2]]
    tl.claims[3] = [c if c.t_s < 5.1 else _tel(3, c.t_s, 1, 1) for c in tl.claims[3]]
    for a, g in ((2, 2), (3, 1)):
        t, p = tl.truth[a]
        tl.truth[a] = (t, np.where(t[:, None] >= 5.0, tl.leader[1] + GOALS[g], p))
    assert slot_conflicts(tl, 4.0)  # the sampling sees it
    v = check(tl, FAULT, P)
    assert v.ok and v.figures.slot_violations == 0, v.problems
    tl.claims[3] = [c if c.t_s < 5.5 else _tel(3, c.t_s, 1, 1) for c in clean().claims[3]]
    assert any(x.startswith("(a) slot 3 held by agents [2, 3] at t = 5.0")
               for x in check(tl, FAULT, P).problems)


def test_a_partitions_settle_time_counts_from_when_the_sides_hear_each_other_again():
    """Link up at t = 5, but the routers reconnect 1.6 s later: agent 3's (the far side's)
    telemetry reaches the recorder again only then. A double hold of slot 2 from 6.9 to
    7.4 s (resolved within the protocol's settle time of the reconnection, as in the
    campaign) is not counted; the same double hold 2.5 s after the reconnection is."""
    from ground.faults.netns import rejoined

    def split(conflict_from: float) -> Timeline:
        tl = clean()
        tl.claims[3] = [c for c in tl.claims[3] if not 3.0 < c.t_s < 6.6]
        tl.claims[3] = [_tel(3, c.t_s, 1) if conflict_from <= c.t_s < conflict_from + 0.5
                        else c for c in tl.claims[3]]
        return tl

    link = Fault("partition [1, 2] | [3] for 2 s", 3.0, 5.0)
    tl = split(6.9)
    f = rejoined(tl, link, (3,))
    assert f.t1_s == pytest.approx(6.6) and "rejoined 1.60 s after link-up" in f.name
    assert check(tl, f, P).ok
    assert not check(tl, link, P).ok  # counted from link-up the double hold would fail (a)
    late = split(6.6 + P.settle_s + 0.4)
    assert any(p.startswith("(a) slot 2 held by agents [2, 3]")
               for p in check(late, rejoined(late, link, (3,)), P).problems)
    # the sides never reconnected: the fault ends at link-up
    cut = clean()
    cut.claims[3] = [c for c in cut.claims[3] if c.t_s <= 3.0]
    assert rejoined(cut, link, (3,)) == link
