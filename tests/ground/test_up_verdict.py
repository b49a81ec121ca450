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


def test_plant_timing_is_up_json_plant():
    assert plant_timing(None) is None
    assert plant_timing(_stats(10.0, 3, 0.95, 0.5)) == {"real_time_factor": 0.95,
                                                        "skipped_s": 0.5, "overruns": 3}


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
    log = FlightLog(2, stale_s=2.0)
    log.observe(0.0, 1.0, {1: _tel(1, OFF), 2: _tel(2, OFF)})
    log.observe(1.0, 2.0, {1: _tel(1, "hold_commanded armed=True mode=4.3", 2),
                           2: _tel(2, OFF, 2)})
    # agent 2's telemetry stops (SIGSTOP, a partition); it comes back 5 s later
    for k in range(2, 6):
        log.observe(float(k), 1.0 + k, {1: _tel(1, OFF, k + 2), 2: _tel(2, OFF, 2)})
    log.observe(6.0, 7.0, {1: _tel(1, OFF, 9), 2: _tel(2, OFF, 9)})
    assert log.lost == {2: (5.0, 2.0)}
    assert log.flags() == "  HELD 1  LOST 2"  # up's status line
    assert FlightLog(2).flags() == ""
    v = judge("ok", True, log)
    assert v.result == ("degraded: held by the ground: agent 1 hold_commanded at t = 2.00 s "
                        "(degraded: lost agent: agent 2 silent for 5.0 s from t = 2.00 s)")
    assert v.exit_code == EXIT_DEGRADED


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
