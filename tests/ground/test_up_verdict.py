"""``goalswap up``'s verdict (ground/launch/verdict.py), pure: the plant's health from its
``plant/stats`` samples, the result line and the exit status."""

from __future__ import annotations

import pytest

from ground.launch.verdict import (
    DEGRADED_SKIP_SHARE,
    EXIT_DEGRADED,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SWARM_FAILSAFE,
    FlightLog,
    PlantHealth,
    exit_status,
    hold_check,
    judge,
    plant_timing,
    print_summary,
    run_result,
)
from gscommon.kinds import EventKind
from gscommon.plant_stats import PlantStats
from gscommon.truth import TruthSample
from gscommon.wire import Event, Telemetry


def _stats(t: float, overruns: int = 0, rtf: float = 1.0, skipped: float = 0.0) -> PlantStats:
    return PlantStats(t, int(t * 1000), rtf, overruns, skipped, 0)


def test_plant_warnings_are_relayed_when_the_overruns_pass_1_10_100_and_each_1000():
    h = PlantHealth()
    assert h.update(None) is None and h.update(_stats(1.0)) is None
    said = []
    for t, n in enumerate([1, 1, 5, 9, 10, 99, 250, 999, 1000, 1500, 2300], start=2):
        s = _stats(float(t), n, 0.9, n * 0.2)
        said.append(h.update(s))
        assert h.update(s) is None  # the same sample again (no new one on the key)
    assert [w is not None for w in said] == [True, False, False, False, True, False, True,
                                             False, True, False, True]
    assert h.warnings == 5
    assert said[0] == ("the plant's physics fell behind the wall clock (1 times, 0.200 s of "
                       "simulated time skipped so far): the machine is overloaded, vehicles "
                       "lag the mission clock")
    assert h.latest is not None and h.latest.overruns == 2300


def test_a_plant_that_skipped_many_steps_at_once_warns_once():
    h = PlantHealth()
    assert h.update(_stats(1.0, 150)) is not None
    assert h.warnings == 1


def test_plant_behind_shows_what_the_newest_report_says_and_a_forgery_does_not_latch():
    # a forged report (73 overruns, plausible figures) between two genuine ones with none:
    # 'PLANT BEHIND' for one report period, then the real plant's 0 again
    h = PlantHealth()
    h.update(_stats(5.0))
    assert not h.behind
    assert h.update(_stats(5.5, 73, 0.8, 1.0)) is not None and h.behind
    h.update(_stats(6.0))
    assert not h.behind and h.latest is not None and h.latest.overruns == 0
    # a real plant that fell behind stays behind: its counters are over its life
    h.update(_stats(7.0, 2, 0.9, 0.4))
    h.update(_stats(8.0, 2, 0.9, 0.4))
    assert h.behind


def test_a_report_stamped_after_the_plant_process_started_is_dropped():
    h = PlantHealth()
    h.update(_stats(3.0), plant_age_s=4.0)
    assert h.update(_stats(3600.0, 500, 0.5, 100.0), plant_age_s=4.5) is None
    assert h.dropped == 1 and not h.behind and h.warnings == 0
    assert h.latest is not None and h.latest.wall_s == 3.0


def test_plant_timing_is_up_json_plant():
    assert plant_timing(None) is None
    assert plant_timing(_stats(10.0, 3, 0.95, 0.5)) == {"real_time_factor": 0.95,
                                                        "skipped_s": 0.5, "overruns": 3,
                                                        "restarts": 0}


@pytest.mark.parametrize(("result", "rtf", "collision", "want"), [
    ("ok", 1.0, None, "ok"),
    ("ok", 1.0 - DEGRADED_SKIP_SHARE, None, "ok"),
    ("ok", 0.97, None, "degraded: the plant's physics ran at 0.97x real time (0.3 s skipped)"),
    ("stopped: SIGINT", 0.5, None, "degraded: the plant's physics ran at 0.50x"),
    ("failed: the router died", 0.5, None, "failed: the router died"),
    ("ok", None, None, "ok"),
    ("ok", 1.0, "collision: vehicles 1 and 2", "collision: vehicles 1 and 2"),
    ("stopped: SIGINT", 0.5, "collision: vehicles 1 and 2", "collision: vehicles 1 and 2 "
     "(degraded: the plant's physics ran at 0.50x"),
])
def test_run_result(result, rtf, collision, want):
    plant = None if rtf is None else {"real_time_factor": rtf, "skipped_s": 0.3}
    got = run_result(result, plant, collision)
    assert got.startswith(want), got
    if result.startswith("stopped") and rtf is not None and rtf < 0.9:
        assert got.endswith("performance (stopped: SIGINT)" + (")" if collision else ""))


@pytest.mark.parametrize(("result", "started", "code"), [
    ("ok", True, 0), ("stopped: SIGINT", True, 0), ("ok", False, 1),
    ("degraded: ...", True, 3), ("degraded: swarm-wide failsafe: ...", True, 4),
    ("collision: ...", True, 1), ("failed: ...", True, 1),
])
def test_exit_status(result, started, code):
    assert exit_status(result, started) == code


def _tel(agent: int, vehicle: str, t_us: int = 1) -> Telemetry:
    return Telemetry(agent, t_us, 0, 0, 0.0, 0.0, 0.0, 0.0, (), 100.0, 0.0, 0.0, 0.0, vehicle,
                     True)


def _truth(vid: int, speed: float) -> TruthSample:
    return TruthSample(vid, 1.0, (0.0, 0.0, 10.0), (speed, 0.0, 0.0), (0.0, 0.0, 0.0), True,
                       "AUTO.LOITER")


OFF = "offboard armed=True mode=6.0"


def test_a_child_that_died_fails_the_run_whatever_the_flight_said():
    """up printed the death and exited 1, while up.json said ok (issue 10)."""
    log = FlightLog(5)
    log.on_death("agent3", -9, 4.2)
    v = judge("ok", True, log)
    assert v.result == "failed: agent3 died (exit -9) at t = 4.20 s"
    assert v.exit_code == EXIT_FAILED
    v = judge("stopped: SIGINT", True, log)
    assert v.result == "failed: agent3 died (exit -9) at t = 4.20 s (stopped: SIGINT)"
    assert v.exit_code == EXIT_FAILED


def test_a_death_the_start_already_reported_is_not_said_twice():
    log = FlightLog(5)
    log.on_death("plant", 1, None)
    log.on_death("agent2", -9, None)
    v = judge("failed: plant died before the mission started (see above)", False, log)
    assert v.result == ("failed: plant died before the mission started (see above) "
                        "(failed: agent2 died (exit -9))")
    # "stopped: the leader died" is the flight's stop reason, not a failure: said as one
    log = FlightLog(5)
    log.on_death("leader", -9, 3.0)
    assert judge("stopped: the leader died", True, log).result == (
        "failed: leader died (exit -9) at t = 3.00 s (stopped: the leader died)")


def test_the_stop_and_the_start_fail_the_run_too():
    assert judge("ok", False).result == "failed: the mission did not run"
    v = judge("ok", True, unclean={"plant": None})
    assert v.result.startswith("failed: children did not exit cleanly") and "plant None" in \
        v.result and v.exit_code == EXIT_FAILED
    v = judge("ok", True, still_bound=[7447])
    assert v.result == "failed: ports still bound after the stop: [7447]"
    assert judge("ok", True, FlightLog(5)) == judge("ok", True)
    assert judge("ok", True).exit_code == EXIT_OK


def test_a_vehicle_failsafe_degrades_the_run_and_names_the_vehicle():
    log = FlightLog(3)
    tels = {i: _tel(i, OFF) for i in (1, 2, 3)}
    log.observe(0.0, 1.0, tels)
    assert judge("ok", True, log).result == "ok"
    tels[2] = _tel(2, "lost_offboard armed=False mode=4.3", 2)
    log.observe(0.1, 1.1, tels)
    tels[2] = _tel(2, OFF, 3)  # it came back: the failsafe still happened
    log.observe(0.2, 1.2, tels)
    v = judge("ok", True, log)
    assert v.result == "degraded: vehicle failsafe: agent 2 lost_offboard at t = 1.10 s"
    assert v.exit_code == EXIT_DEGRADED


def test_a_ground_station_takeover_is_not_called_a_vehicle_failsafe():
    """newuser pass 2, section 9: a MAVSDK RTL of vehicle 2 mid-mission was reported
    "vehicle failsafe: agent 2 lost_offboard"."""
    log = FlightLog(2)
    log.observe(0.0, 1.0, {1: _tel(1, OFF), 2: _tel(2, OFF)})
    log.observe(0.1, 3.5, {1: _tel(1, OFF, 2), 2: _tel(2, "taken_over armed=True mode=4.5", 2)})
    assert not log.failsafes
    v = judge("ok", True, log)
    assert v.result == ("degraded: held by the ground: agent 2 taken over by a ground "
                        "station: mode AUTO.RTL at t = 3.50 s")


def test_every_follower_failing_safe_is_a_swarm_wide_failsafe():
    log = FlightLog(3)
    tels = {i: _tel(i, OFF) for i in (1, 2, 3)}
    log.observe(0.0, 2.0, tels)
    log.observe(0.1, 2.1, tels, [Event(1, 0, EventKind.FAILSAFE, {"what": "leader_lost"})])
    # the hold asked, not switched yet: neither a failsafe nor a ground hold on its own
    log.observe(0.15, 2.15, {i: _tel(i, "offboard_hold_pending armed=True mode=6.0", 2)
                             for i in (2, 3)})
    assert set(log.failsafes) == {1} and not log.holds
    tels = {i: _tel(i, "hold_leader_lost armed=True mode=4.3", 3) for i in (2, 3)}
    log.observe(0.2, 2.2, tels)
    v = judge("ok", True, log)
    assert v.result == ("degraded: swarm-wide failsafe: every follower's vehicle failed safe "
                        "(hold_leader_lost, leader_lost) from t = 2.10 s")
    assert v.exit_code == EXIT_SWARM_FAILSAFE
    # the plant behind as well: kept after the swarm's failsafe, still exit 4
    v = judge("ok", True, log, plant={"real_time_factor": 0.5, "skipped_s": 3.0})
    assert v.exit_code == EXIT_SWARM_FAILSAFE and "(degraded: the plant's physics" in v.result


def test_a_ground_hold_and_a_silent_agent_degrade_the_run():
    held = "hold_commanded armed=True mode=4.3"
    log = FlightLog(2, stale_s=2.0)
    log.observe(0.0, 1.0, {1: _tel(1, OFF), 2: _tel(2, OFF)})
    log.observe(1.0, 2.0, {1: _tel(1, held, 2), 2: _tel(2, OFF, 2)})
    # agent 2's telemetry stops (SIGSTOP, a partition); it comes back 5 s later
    for k in range(2, 6):
        log.observe(float(k), 1.0 + k, {1: _tel(1, held, k + 2), 2: _tel(2, OFF, 2)})
    assert log.flags() == "  HELD 1  LOST 2"  # up's status line: both now
    log.observe(6.0, 7.0, {1: _tel(1, held, 9), 2: _tel(2, OFF, 9)})
    assert log.lost == {2: (5.0, 2.0)}
    assert log.flags() == "  HELD 1  (ended: lost 2)"  # agent 2 is back
    assert FlightLog(2).flags() == ""
    v = judge("ok", True, log)
    assert v.result == ("degraded: held by the ground: agent 1 hold_commanded at t = 2.00 s "
                        "(degraded: lost agent: agent 2 silent for 5.0 s from t = 2.00 s)")
    assert v.exit_code == EXIT_DEGRADED


def test_hold_then_resume_clears_held_and_a_quick_beaten_moved_is_a_transient():
    """A new user's run (hold, hold, resume, ...): at the resume agent 1 went `beaten` and
    held a new slot 0.33 s later; the status line showed `OUT 1,2,4  HELD 1,2,3,4,5` to the
    end with all five in OFFBOARD at their goals, and the verdict said `degraded: out of
    formation: agent 1 beaten at t = 9.41 s`."""
    from dataclasses import replace

    held = "hold_commanded armed=True mode=4.3"
    log = FlightLog(5)
    log.observe(0.0, 5.0, {i: _tel(i, OFF, 1) for i in range(1, 6)})
    log.observe(0.1, 6.0, {i: _tel(i, held, 2) for i in range(1, 6)})
    assert log.flags() == "  HELD 1,2,3,4,5"
    tels = {i: _tel(i, OFF, 3) for i in range(1, 6)}
    tels[1] = replace(tels[1], slot_state="beaten")
    log.observe(0.2, 9.41, tels)
    assert log.flags() == "  OUT 1  (ended: held 1,2,3,4,5)"
    tels = {i: _tel(i, OFF, 4) for i in range(1, 6)}
    log.observe(0.5, 9.74, tels)  # agent 1 holds a new slot (how: moved)
    log.observe(5.0, 30.0, {i: _tel(i, OFF, 5) for i in range(1, 6)})
    assert log.flags() == "  (ended: out 1; held 1,2,3,4,5)"
    v = judge("ok", True, log)
    assert v.result == "ok" and v.exit_code == EXIT_OK
    assert v.notes == (
        "transient: agent 1 beaten at t = 9.41 s, back in formation 0.33 s later",
        "held by the ground, resumed: " + "; ".join(
            f"agent {i} hold_commanded t = 6.00-9.41 s" for i in range(1, 6)))
    # many re-claims (every slot at a resume): counted, the longest named
    many = FlightLog(6)
    for i in range(1, 7):
        many.observe(0.0, 1.0, {i: replace(_tel(i, OFF, 1), slot_state="beaten")})
        many.observe(0.1, 1.0 + 0.1 * i, {i: _tel(i, OFF, 2)})
    assert judge("ok", True, many).notes == (
        "transient: 6 times out of the formation and back within 1 s (agents 1,2,3,4,5,6; "
        "longest: agent 6 beaten at t = 1.00 s, 0.60 s)",)
    # out for longer than a transient, then back: still a finding, with its span
    log.observe(5.1, 31.0, {**tels, 2: replace(_tel(2, OFF, 6), slot_state="out")})
    log.observe(5.2, 33.5, {**tels, 2: _tel(2, OFF, 7)})
    assert judge("ok", True, log).result == (
        "degraded: out of formation: agent 2 out t = 31.00-33.50 s (2.50 s, then back in "
        "formation)")


def test_control_loops_below_their_rate_degrade_the_run():
    """12 quadrotors on a loaded machine: loops at 20-64 Hz, and the verdict said ok."""
    from dataclasses import replace

    log = FlightLog(3, rate_hz=100.0)
    for k in range(10):
        log.observe(0.1 * k, 1.0 + k, {1: replace(_tel(1, OFF, k + 1), loop_hz=99.0),
                                       2: replace(_tel(2, OFF, k + 1), loop_hz=98.0),
                                       3: replace(_tel(3, OFF, k + 1), loop_hz=97.0)})
    assert judge("ok", True, log).result == "ok"  # at rate: nothing said
    slow = FlightLog(3, rate_hz=100.0)
    for k in range(10):
        slow.observe(0.1 * k, 1.0 + k, {1: replace(_tel(1, OFF, k + 1), loop_hz=64.0),
                                        2: replace(_tel(2, OFF, k + 1), loop_hz=20.0 + k),
                                        3: replace(_tel(3, OFF, k + 1), loop_hz=41.0)})
    v = judge("ok", True, slow)
    assert v.exit_code == EXIT_DEGRADED
    assert v.result.startswith("degraded: the followers' control loops ran below their "
                               "100 Hz rate (median 41 Hz, slowest agent 2 at a median 24 Hz)")


def test_control_loops_somewhat_below_their_rate_are_a_note_not_a_degraded_run():
    """A shared machine dips under 90 Hz often: between half the rate and 90 % of it the
    run stays ok and the verdict notes the rates."""
    from dataclasses import replace

    log = FlightLog(2, rate_hz=100.0)
    for k in range(10):
        log.observe(0.1 * k, 1.0 + k, {1: replace(_tel(1, OFF, k + 1), loop_hz=80.0),
                                       2: replace(_tel(2, OFF, k + 1), loop_hz=70.0)})
    v = judge("ok", True, log)
    assert v.result == "ok" and v.exit_code == 0
    assert any(n.startswith("slow: the followers' control loops ran below their 100 Hz rate "
                            "(median 75 Hz, slowest agent 2 at a median 70 Hz)")
               for n in v.notes), v.notes


def test_a_follower_restarted_by_hand_is_alive_again_and_noted():
    log = FlightLog(2)
    log.observe(0.0, 1.0, {1: _tel(1, OFF, 1), 2: _tel(2, OFF, 1)})
    log.on_death("agent2", -9, 4.0)
    log.observe(5.0, 6.0, {1: _tel(1, OFF, 2), 2: _tel(2, OFF, 1)}, dead={2})
    assert not log.revived and log.lost == {}
    log.observe(6.0, 7.0, {1: _tel(1, OFF, 3), 2: _tel(2, OFF, 50)}, dead={2})
    assert log.revived == {"agent2": 7.0}
    log.on_death("agent2", -9, None)  # up says every death again at the end (live: lost it)
    v = judge("ok", True, log)
    assert v.result == "failed: agent2 died (exit -9) at t = 4.00 s, restarted outside up"
    assert v.notes == ("restarted outside up: agent2 (alive again at t = 7.00 s)",)


def test_a_restarted_plant_is_judged_from_its_own_start():
    """kill -9 of the plant at t = 27 s and a restart by hand: the new plant jumps its
    physics to the mission clock (27.2 s skipped at once); `PLANT BEHIND` showed to the end
    and the verdict blamed an overloaded machine (0.46x real time)."""
    h = PlantHealth()
    for t in range(1, 28):
        h.update(_stats(float(t)))
    assert not h.behind
    h.update(PlantStats(1.0, 500, 0.5, 1, 27.2, 0))  # the new plant's first report
    assert h.restarts == 1 and not h.behind
    h.update(PlantStats(31.0, 30_500, 30.5 / 31.0, 1, 27.2, 0))  # 30 s later, at rate
    assert not h.behind
    timing = plant_timing(h.latest, h.restarts)
    assert timing is not None and timing["skipped_s"] == 0.0 and timing["restarts"] == 1
    assert timing["real_time_factor"] == pytest.approx(1.0)
    assert judge("ok", True, plant=timing).result == "ok"
    # a restarted plant that then falls behind is said to, as the restarted one
    h.update(PlantStats(41.0, 36_000, 36.0 / 41.0, 3, 32.2, 0))
    timing = plant_timing(h.latest, h.restarts)
    assert h.behind and timing is not None
    assert judge("ok", True, plant=timing).result.startswith(
        "degraded: the restarted plant's physics ran at 0.89x real time (5.0 s skipped)")


def test_ports_held_by_processes_up_did_not_start_are_a_note_not_a_failure():
    v = judge("ok", True, still_bound=[], foreign={14542: "pid 4242: goalswap agent s.toml"})
    assert v.result == "ok" and v.exit_code == EXIT_OK
    assert v.notes == ("ports held by processes up did not start, left running (stop them "
                       "yourself): 14542 (pid 4242: goalswap agent s.toml)",)


def test_a_dead_follower_is_a_death_not_a_lost_agent():
    log = FlightLog(2)
    log.observe(0.0, 1.0, {1: _tel(1, OFF), 2: _tel(2, OFF)})
    log.observe(5.0, 6.0, {1: _tel(1, OFF, 2), 2: _tel(2, OFF)}, dead={2})
    assert log.lost == {}


def test_hold_check_believes_telemetry_and_truth_together():
    held = "hold_leader_lost armed=True mode=4.3"
    tels = {1: _tel(1, held), 2: _tel(2, held), 3: _tel(3, OFF)}
    c = hold_check([1, 2, 3], tels, {1: _truth(1, 0.01), 2: _truth(2, 0.5), 3: _truth(3, 0.0)})
    assert c.held == (1,) and c.not_held == (2, 3) and not c.all_held
    assert c.text == ("followers 2,3 do NOT hold (from telemetry and truth: 1 hold_leader_lost "
                      "0.01 m/s, 2 hold_leader_lost 0.50 m/s, 3 offboard 0.00 m/s)")
    c = hold_check([1, 2, 3], tels, {}, dead={3})
    assert c.all_held and c.text == ("followers 1,2 hold (from telemetry: 1 hold_leader_lost, "
                                     "2 hold_leader_lost)")
    assert not hold_check([1], {}, {}).all_held


def test_print_summary(capsys):
    print_summary({"sim": {}})
    assert capsys.readouterr().out == ""
    print_summary({"field": {"n_swaps": 3, "integral_V": 0.61234, "integral_sum_delta_sq": 2.5,
                             "final": {"t": 8.0, "max_delta_norm": 0.0123},
                             "min_separation_m": 0.4321, "min_separation_pair": [2, 4]}})
    assert capsys.readouterr().out == ("field run: 3 swaps, int V dt = 0.6123, int sum|d|^2 dt "
                                       "= 2.5, max|d| at t = 8.00 s: 0.0123 m, closest pair "
                                       "2-4 0.432 m\n")
    # one follower: no pair, and the line says why instead of nothing (or nan)
    print_summary({"field": {"n_swaps": 0, "integral_V": 0.5, "integral_sum_delta_sq": 1.0,
                             "final": {"t": 8.0, "max_delta_norm": 0.01},
                             "min_separation_m": None, "min_separation_pair": None,
                             "min_separation_note": "no pair: the scenario has 1 follower"}})
    assert capsys.readouterr().out.endswith(
        "closest pair - (no pair: the scenario has 1 follower)\n")
    # with goalswap up --compare-sim: a second line, the field/sim ratios
    cmp = {"integral_sum_delta_sq_ratio_field_over_sim": 1.2, "integral_V_ratio_field_over_sim":
           1.05, "field_exchanges": [[1, 2]], "sim_exchanges": [[1, 2]], "same_exchanges": True,
           "field_swap_backs": [], "sim_swap_backs": []}
    print_summary({"field": {"n_swaps": 1}, "compare_sim": cmp})
    assert capsys.readouterr().out.splitlines()[1] == (
        "compare-sim: field/sim int sum|d|^2 = 1.2, int V = 1.05; exchanges same (field 1-2; "
        "sim 1-2); swap-backs field 0, sim 0")


def test_a_follower_out_of_the_formation_degrades_the_run():
    from dataclasses import replace

    log = FlightLog(3)
    log.observe(0.0, 1.0, {1: _tel(1, OFF), 2: replace(_tel(2, OFF), slot_state="joining"),
                           3: _tel(3, OFF)})
    assert judge("ok", True, log).result == "ok"  # a join phase is no fault
    log.observe(0.1, 1.5, {1: replace(_tel(1, OFF), leader_path=False),
                           2: replace(_tel(2, OFF), slot_state="out"), 3: _tel(3, OFF)})
    v = judge("ok", True, log)
    assert v.result == ("degraded: out of formation: agent 1 no_leader_path at t = 1.50 s; "
                        "agent 2 out at t = 1.50 s")
    assert v.exit_code == EXIT_DEGRADED


def test_a_leader_path_lost_to_a_ground_hold_is_the_hold_not_out_of_formation():
    """`goalswap command hold` at t = 8 s (a new user's run): agent 1 reported
    hold_commanded, then agent 3 lost its leader path because agent 1 left the views. The
    run was called "out of formation: agent 3 no_leader_path"; the finding is the hold."""
    from dataclasses import replace

    held = "hold_commanded armed=True mode=4.3"
    log = FlightLog(3)
    log.observe(0.0, 8.0, {1: _tel(1, OFF), 2: _tel(2, OFF), 3: _tel(3, OFF)})
    log.observe(0.1, 8.8, {1: _tel(1, held, 2), 2: _tel(2, OFF, 2), 3: _tel(3, OFF, 2)})
    log.observe(0.2, 9.3, {1: _tel(1, held, 3), 2: _tel(2, OFF, 3),
                           3: replace(_tel(3, OFF, 3), leader_path=False)})
    v = judge("ok", True, log)
    assert v.result == "degraded: held by the ground: agent 1 hold_commanded at t = 8.80 s"
