"""Scenario validation: every bad file gets an error naming file, key and expectation."""

from __future__ import annotations

from pathlib import Path

import pytest

from ground.cli import main as goalswap
from ground.scenario_gen import generate
from gscommon.scenario import ScenarioError, load_scenario, parse_scenario

PENTAGON = (Path(__file__).parents[2] / "scenarios/pentagon.toml").read_text()


def _bad(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="bad.toml")
    return info.value


@pytest.mark.parametrize(("old", "new", "key", "words"), [
    ("dim = 2", "dim = 4", "dim", "expected 2 or 3"),
    ("[0.796, 0.0],", "[0.796, 0.0, 1.0],", "slots.goals", "expected numbers with shape"),
    ("\nk1 = 0.5", "\nk1 = -0.5", "control.k1", "positive"),
    ("gamma = [100.0, 100.0, 20.0]", "gamma = [100.0, -1.0, 20.0]", "control.gamma",
     "positive"),
    ("seed = 1", "seed = 1\ncolour = 'red'", "colour", "unknown key"),
    ("period_s = 0.05", "period_s = 0.05\nperiod = 1", "assignment.period", "unknown key"),
    ('criterion = "paper"', 'criterion = "best"', "assignment.criterion", "expected one of"),
    ("edges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]", "edges = [[1, 2], [3, 4], [4, 5]]",
     "graph", "spanning tree"),
    ("edges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]", "edges = [[1, 2], [2, 9]]",
     "graph.edges", "1..5"),
    ("leader_linked = [1]", "leader_linked = []", "graph.leader_linked", "non-empty"),
    ("duration_s = 10.0", "duration_s = nan", "duration_s", "finite"),
    ("position_high = [0.7, 0.7]", "position_high = [-0.9, 0.7]", "initial.position_low",
     "<="),
    ('model = "double_integrator"', 'model = "quadrotor"', "plant.model", "dim = 3"),
])
def test_bad_scenarios_name_the_key(old, new, key, words):
    assert old in PENTAGON
    err = _bad(PENTAGON.replace(old, new, 1))
    assert err.key == key
    assert words in err.message
    assert str(err).startswith("bad.toml: [" + key + "]")


def test_not_toml_and_missing_file(tmp_path):
    assert "not valid TOML" in str(_bad("name = \n"))
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path / "nope.toml")


def test_unstable_estimator_graph_is_rejected():
    text = PENTAGON.replace("edges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]",
                            "edges = [[1, 2], [2, 3], [3, 4], [4, 5]]")
    text = text.replace("gamma = [100.0, 100.0, 20.0]", "gamma = [100.0, 10.0, 5.0]")
    err = _bad(text)
    assert err.key == "graph" and "Routh-Hurwitz" in err.message


def test_cli_reports_a_bad_scenario_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(PENTAGON.replace("k1 = 0.5", "k1 = 'fast'"))
    rc = goalswap(["sim", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "control.k1" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["grid", "sphere"])
@pytest.mark.parametrize("n", [1, 7, 64])
def test_generated_scenarios_validate(kind, n):
    sc = parse_scenario(generate(kind, n, 3))
    assert sc.n_agents == n and sc.dim == 3
    assert sc.leader_linked


def test_scenario_command_writes_a_valid_file(capsys):
    assert goalswap(["scenario", "grid", "--n", "30", "--dim", "2"]) == 0
    sc = parse_scenario(capsys.readouterr().out)
    assert sc.n_agents == 30 and sc.dim == 2
