"""A leader no vehicle of the model can follow is refused at load, naming the key and the
vehicle's limit; control edges that start beyond comm_range_m are named in a warning
(gscommon/scenario_checks.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gscommon.scenario import ScenarioError, load_scenario, parse_scenario
from gscommon.scenario_checks import leader_peaks, range_warning

ROOT = Path(__file__).parents[2]
PENTAGON = (ROOT / "scenarios/pentagon.toml").read_text(encoding="utf-8")
SPHERE = (ROOT / "scenarios/sphere14.toml").read_text(encoding="utf-8")


def _refused(text: str, old: str, new: str) -> ScenarioError:
    assert old in text
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text.replace(old, new, 1), source="bad.toml")
    return info.value


def test_a_leader_faster_than_any_vehicle_can_reach_names_rate_and_the_vehicle_limit():
    # the new user's [leader] rate = [1e6, 0.0]: accepted, then V(1 s) = 2e13 in the sim
    err = _refused(PENTAGON, "rate = [0.2, 0.0]", "rate = [1e6, 0.0]")
    assert err.key == "leader.rate"
    assert "the leader flies at up to 1e+06 m/s" in err.message
    assert "50 m/s^2 ([plant] max_accel_m_s2)" in err.message
    assert str(err).startswith("bad.toml: [leader.rate] ")


def test_a_leader_accelerating_beyond_the_vehicle_names_amplitude_and_the_limit():
    err = _refused(PENTAGON, "omega = [0.0, 0.5]", "omega = [0.0, 20.0]")  # 0.2 x 400
    assert err.key == "leader.amplitude"
    assert "up to 80 m/s^2" in err.message and "at most the vehicles' 50 m/s^2" in err.message


def test_the_quadrotors_limit_is_its_tilt_not_max_accel():
    # 12 x 0.9^2 = 9.7 m/s^2: below [plant] max_accel_m_s2 = 20, above g tan(0.7) = 8.26
    text = SPHERE.replace("amplitude = [10.0, 10.0, 0.0]", "amplitude = [12.0, 12.0, 0.0]")
    err = _refused(text, "omega = [0.5, 0.5, 0.0]", "omega = [0.9, 0.9, 0.0]")
    assert err.key == "leader.amplitude"
    assert "8.263 m/s^2 (the quadrotor's lateral limit" in err.message


def test_shipped_leaders_are_followable_and_the_peaks_are_the_closed_form():
    sc = load_scenario(ROOT / "scenarios/sphere14.toml")
    pk = leader_peaks(sc.leader, sc.duration_s)  # a circle of radius 10 at 0.5 rad/s
    np.testing.assert_allclose(pk.accel, 10 * 0.5 ** 2, rtol=1e-6)
    np.testing.assert_allclose(pk.speed, np.hypot(10 * 0.5, 1.0), rtol=1e-6)


def test_comm_range_below_every_start_distance_names_the_key_and_the_edges():
    sc = parse_scenario(PENTAGON.replace("comm_range_m = 2.0", "comm_range_m = 0.01"), "r.toml")
    w = range_warning(sc)
    assert w is not None
    assert w.startswith("5 of 5 control edges start longer than comm_range_m = 0.01 "
                        "([assignment], seed 1): 1-2 (")
    assert "never come" in w  # below min_separation_m: they will not close in either
    assert range_warning(load_scenario(ROOT / "scenarios/pentagon.toml")) is None
