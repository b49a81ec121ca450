"""Collision safety in the lockstep simulator: the crossing that piles up without the filter
keeps its separation with it, the paper's Example 1 is unchanged, and the [safety] keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ground.scenario_gen import antipodal
from ground.sim.cli import NO_SAFETY_RUN
from ground.sim.cli import main as sim_main
from ground.sim.engine import LockstepSim, SimConfig
from gscommon.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).parents[2]
PENTAGON = (ROOT / "scenarios/pentagon.toml").read_text()


@pytest.mark.parametrize("name", ["antipodal6", "antipodal12"])
def test_antipodal_crossing_keeps_the_separation_and_arrives(name):
    """Followers each starting on the goal opposite its own, assignment off: without the
    filter every path meets in the centre; with it no pair comes closer than
    min_separation_m and everyone is within 5 cm of its goal by 15 s (no deadlock in the
    centre: the 12-crossing stalled there before the deflection was sized by the barrier's
    own correction)."""
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    cfg = dict(assignment=False, control_dt_s=0.005, sample_dt_s=0.05)
    off = LockstepSim(sc, SimConfig(safety=False, **cfg)).run()
    assert off.min_separation_m < 0.05
    on = LockstepSim(sc, SimConfig(**cfg)).run()
    assert on.min_separation_m >= sc.safety.min_separation_m
    assert max(on.final_delta) < 0.05
    assert on.safety["interventions"] >= sc.n_agents  # every one of them had to give way
    assert min(d for d in on.min_distance if d >= 0) == pytest.approx(on.min_separation_m,
                                                                       abs=0.05)


def test_example1_is_unchanged_by_the_filter(pentagon_run):
    """Example 1's followers never come near each other: the same exchanges and the same
    figures of merit with the filter on and off (three seeds)."""
    for seed in (1, 2, 3):
        on = pentagon_run(SimConfig(seed=seed, duration_s=3.0))
        off = pentagon_run(SimConfig(seed=seed, duration_s=3.0, safety=False))
        assert [s["agents"] for s in on.swaps] == [s["agents"] for s in off.swaps]
        assert on.integral_sum_delta_sq == pytest.approx(off.integral_sum_delta_sq, rel=0.05)


def test_compare_adds_a_run_without_the_filter(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert sim_main(["scenarios/antipodal6.toml", "--compare", "--duration", "4",
                     "--control-rate", "200", "--no-figures", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert NO_SAFETY_RUN in text and "closest" in text
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary[NO_SAFETY_RUN]["safety"]["enabled"] is False
    assert summary["with_ga"]["safety"]["enabled"] is True
    assert summary["without_ga"]["min_separation_m"] >= 0.4
    assert summary[NO_SAFETY_RUN]["min_separation_m"] < 0.05  # assignment off: the pile-up
    assert len(summary["with_ga"]["series"]["min_distance"]) == len(
        summary["with_ga"]["series"]["t"])


def test_safety_defaults_follow_the_vehicle(pentagon, sphere14):
    s = pentagon.safety
    assert s.enabled and s.vehicle_radius_m == 0.05 and s.min_separation_m == 0.2
    assert s.max_brake_m_s2 == pytest.approx(0.25 * pentagon.plant.max_accel_m_s2)
    q = sphere14.safety
    assert q.vehicle_radius_m == 0.1  # the quadrotor's arm length d
    assert q.max_brake_m_s2 == pytest.approx(0.25 * 9.81 * np.tan(0.7))  # tilt-limited
    assert s.response_lag_s == 0.0 and q.response_lag_s > 0.0  # the attitude loop's lag


@pytest.mark.parametrize(("line", "key", "words"), [
    ("min_separation_m = 2.0", "safety.min_separation_m", "smallest goal spacing"),
    ("min_separation_m = 0.05", "safety.min_separation_m", "2 x vehicle_radius_m"),
    ("max_brake_m_s2 = 80.0", "safety.max_brake_m_s2", "max_accel_m_s2"),
    ("enabled = 1", "safety.enabled", "true or false"),
    ("min_sep = 0.3", "safety.min_sep", "unknown key"),
    ("margin_m = -0.1", "safety.margin_m", ">= 0"),
])
def test_bad_safety_keys_are_named(line, key, words):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(PENTAGON + f"\n[safety]\n{line}\n", source="bad.toml")
    assert info.value.key == key and words in str(info.value)


@pytest.mark.parametrize("n", [2, 5, 12])
def test_antipodal_generator_starts_everyone_opposite(n):
    sc = parse_scenario(antipodal(n, 2), source="<gen>")
    p, v = sc.initial_state()
    np.testing.assert_allclose(p, -sc.goals, atol=1e-3)
    assert not v.any() and not sc.assignment.enabled
    sc3 = parse_scenario(antipodal(n, 3, model="quadrotor"), source="<gen>")
    assert sc3.plant.model == "quadrotor" and sc3.initial_state()[0][:, 2].min() > 0


def test_large_swarm_pair_search_equals_all_pairs(monkeypatch):
    """Above DENSE_PAIRS_MAX_N the simulator checks only pairs within the binding reach
    (k-d tree); on the crossing both searches give the same run."""
    sc = load_scenario(ROOT / "scenarios/antipodal6.toml")
    cfg = SimConfig(assignment=False, control_dt_s=0.005, sample_dt_s=0.05, duration_s=4.0)
    dense = LockstepSim(sc, cfg).run()
    monkeypatch.setattr(LockstepSim, "DENSE_PAIRS_MAX_N", 1)
    sparse = LockstepSim(sc, cfg).run()
    assert sparse.min_separation_m == pytest.approx(dense.min_separation_m, abs=1e-9)
    np.testing.assert_allclose(sparse.final_delta, dense.final_delta, atol=1e-9)
    assert sparse.safety == dense.safety
