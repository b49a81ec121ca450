"""``goalswap up``'s verdict (ground/launch/verdict.py), pure: the plant's health from its
``plant/stats`` samples, the result line and the exit status."""

from __future__ import annotations

import pytest

from ground.launch.verdict import (
    DEGRADED_SKIP_SHARE,
    PlantHealth,
    exit_status,
    plant_timing,
    print_summary,
    run_result,
)
from gscommon.plant_stats import PlantStats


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


@pytest.mark.parametrize(("result", "started", "clean", "code"), [
    ("ok", True, True, 0), ("stopped: SIGINT", True, True, 0), ("ok", True, False, 1),
    ("ok", False, True, 1), ("degraded: ...", True, True, 1), ("collision: ...", True, True, 1),
    ("failed: ...", True, True, 1),
])
def test_exit_status(result, started, clean, code):
    assert exit_status(result, started, clean) == code


def test_print_summary(capsys):
    print_summary({"sim": {}})
    assert capsys.readouterr().out == ""
    print_summary({"field": {"n_swaps": 3, "integral_V": 0.61234, "integral_sum_delta_sq": 2.5,
                             "final": {"t": 8.0, "max_delta_norm": 0.0123},
                             "min_separation_m": 0.4321, "min_separation_pair": [2, 4]}})
    assert capsys.readouterr().out == ("field run: 3 swaps, int V dt = 0.6123, int sum|d|^2 dt "
                                       "= 2.5, max|d| at t = 8.00 s: 0.0123 m, closest pair "
                                       "2-4 0.432 m\n")
