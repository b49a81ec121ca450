"""The ground's view of vehicle contacts: events / summary in, reports and up's verdict out."""

from __future__ import annotations

from ground.recording.contacts import (
    ContactReport,
    collision_result,
    contacts_from_events,
    contacts_from_summary,
)
from gscommon.wire import Event

WALL0_S = 1_700_000_000.0  # wall clock at mission t = 0


def _ev(t_s: float, phase: str, pair: list[int], d: float, **extra: object) -> Event:
    data = {"vehicles": pair, "distance_m": d, "phase": phase, "plant_t_s": 100.0 + t_s,
            **extra}
    return Event(0, int(round((WALL0_S + t_s) * 1e6)), "contact", data)


def test_live_events_give_one_report_per_contact_with_the_closest_distance() -> None:
    evs = [
        _ev(3.5, "start", [4, 2], 0.19),
        _ev(3.5, "start", [4, 2], 0.19),  # a duplicate delivery
        Event(2, 1, "swap", {"agents": [1, 2]}),
        _ev(1.25, "start", [1, 3], 0.18),
        _ev(4.0, "end", [2, 4], 0.23, min_distance_m=0.07, duration_s=0.5),
        _ev(9.0, "end", [5, 6], 0.23, min_distance_m=0.01, duration_s=2.0),  # start missed
        Event(0, 1, "contact", {"vehicles": "x", "distance_m": 0.1, "phase": "start"}),
    ]
    got = contacts_from_events(evs, WALL0_S)
    assert [(c.vehicles, round(c.t_s or 0, 6), c.distance_m) for c in got] == [
        ((1, 3), 1.25, 0.18), ((2, 4), 3.5, 0.07), ((5, 6), 7.0, 0.01)]
    assert got[0].plant_t_s == 101.25 and got[2].plant_t_s == 107.0
    assert collision_result(got) == ("collision: vehicles 1 and 3 at t = 1.25 s (0.18 m); "
                                     "3 contacts in all")


def test_without_a_mission_clock_the_plant_time_is_shown() -> None:
    (c,) = contacts_from_events([_ev(-2.0, "start", [1, 2], 0.15)], None)
    assert c.t_s is None
    assert collision_result([c]) == "collision: vehicles 1 and 2 at plant t = 98.00 s (0.15 m)"
    before = ContactReport((1, 2), -2.0, 0.15)
    assert collision_result([before]) == ("collision: vehicles 1 and 2 at t = -2.00 s "
                                          "(before the mission) (0.15 m)")
    assert collision_result([]) is None


def test_summary_contacts_as_goalswap_plot_writes_them() -> None:
    summary = {"field": {"contacts": [
        {"vehicles": [2, 4], "distance_m": 0.15, "phase": "start", "plant_t_s": 5.4,
         "min_distance_m": 0.15, "t_s": 0.4},
        {"vehicles": [2, 4], "distance_m": 0.25, "phase": "end", "plant_t_s": 5.9,
         "min_distance_m": 0.12, "duration_s": 0.5, "t_s": 0.9},
    ]}}
    (c,) = contacts_from_summary(summary)
    assert c == ContactReport((2, 4), 0.4, 0.12, 5.4)
    assert collision_result([c]) == "collision: vehicles 2 and 4 at t = 0.40 s (0.12 m)"
    assert contacts_from_summary(None) == [] and contacts_from_summary({"field": {}}) == []
    assert contacts_from_summary({"field": {"contacts": "junk"}}) == []
