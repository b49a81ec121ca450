"""Scenario files are read as bytes and every rate, period, range, gain and count is
bounded (gscommon/scenario.py with the bounds of gscommon/validate.py): a file outside them
is refused with one ScenarioError naming the key and the allowed range."""

from __future__ import annotations

from pathlib import Path

import pytest

from gscommon.scenario import ScenarioError, decode_utf8, load_scenario, parse_scenario
from gscommon.validate import MAX_AGENTS

ROOT = Path(__file__).parents[2]
PENTAGON = (ROOT / "scenarios/pentagon.toml").read_text(encoding="utf-8")


def _refused(old: str, new: str) -> ScenarioError:
    assert old in PENTAGON
    with pytest.raises(ScenarioError) as info:
        parse_scenario(PENTAGON.replace(old, new, 1), source="bad.toml")
    return info.value


def test_non_utf8_file_names_the_file_offset_and_line(tmp_path):
    data = PENTAGON.encode("utf-8")
    at = data.index(b"duration_s")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(data[:at] + b"# caf\xe9\n" + data[at:])
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    line = data[:at].count(b"\n") + 1
    assert str(info.value) == (f"{bad}: [-] not UTF-8 text: byte 0xe9 at offset {at + 5} "
                               f"(line {line}); TOML files are UTF-8")


def test_utf8_with_byte_order_mark_and_non_ascii_text_load(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + PENTAGON.replace('description = "', 'description = "Ω ', 1)
                  .encode("utf-8"))
    sc = load_scenario(f)
    assert sc.name == "pentagon" and sc.description.startswith("Ω ")
    assert decode_utf8("é".encode(), "x") == "é"


def test_a_directory_is_a_read_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path)


@pytest.mark.parametrize("old, new, key, allowed", [
    ("rate_hz = 100.0", "rate_hz = 1e9", "control.rate_hz", "[1, 1000]"),
    ("rate_hz = 100.0", "rate_hz = 0.5", "control.rate_hz", "[1, 1000]"),
    ("period_s = 0.05", "period_s = 1e-6", "assignment.period_s", "[0.001, 3600]"),
    ("period_s = 0.05", "period_s = 1e6", "assignment.period_s", "[0.001, 3600]"),
    ("comm_range_m = 2.0", "comm_range_m = 1e9", "assignment.comm_range_m", "(0, 100000]"),
    ("max_swaps_per_instant = 1", "max_swaps_per_instant = 1000000",
     "assignment.max_swaps_per_instant", "1..2"),
    ("duration_s = 10.0", "duration_s = 1e7", "duration_s", "(0, 86400]"),
    ("k2 = 1.0", "k2 = 1e9", "control.k2", "(0, 10000]"),
    ("physics_dt_s = 0.001", "physics_dt_s = 1e-9", "plant.physics_dt_s", "[0.0001, 0.1]"),
    ("physics_dt_s = 0.001", "physics_dt_s = 1.0", "plant.physics_dt_s", "[0.0001, 0.1]"),
    ("max_accel_m_s2 = 50.0", "max_accel_m_s2 = 1e6", "plant.max_accel_m_s2", "(0, 1000]"),
    ("snapshot_t_s = 1.0", "snapshot_t_s = 1e9", "figures.snapshot_t_s", "[0, 86400]"),
])
def test_out_of_range_numbers_name_key_and_range(old, new, key, allowed):
    err = _refused(old, new)
    assert err.key == key
    assert f"expected a number in {allowed}" in err.message or \
        f"expected an integer in {allowed}" in err.message
    assert str(err).startswith(f"bad.toml: [{key}] ")


def test_gains_above_the_bound_are_refused():
    err = _refused("gamma = [100.0, 100.0, 20.0]", "gamma = [100.0, 1e9, 20.0]")
    assert err.key == "control.gamma" and "<= 10000" in err.message


def test_the_bounds_themselves_are_accepted():
    text = (PENTAGON.replace("rate_hz = 100.0", "rate_hz = 1000.0")
            .replace("period_s = 0.05", "period_s = 0.001")
            .replace("max_swaps_per_instant = 1", "max_swaps_per_instant = 2"))
    sc = parse_scenario(text, source="edge.toml")
    assert sc.control.rate_hz == 1000.0 and sc.assignment.period_s == 0.001
    assert sc.assignment.max_swaps_per_instant == 2


def test_more_slots_than_max_agents_is_refused_before_the_pairwise_checks():
    n = MAX_AGENTS + 1
    goals = ", ".join(f"[{i}.0, 0.0]" for i in range(n))
    text = PENTAGON.split("[slots]")[0] + f"[slots]\ngoals = [{goals}]\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="huge.toml")
    assert info.value.key == "slots.goals"
    assert f"expected 1..{MAX_AGENTS} slots, found {n}" in info.value.message


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")))
def test_shipped_scenarios_are_inside_the_bounds(path):
    assert load_scenario(path).n_agents >= 1


SPHERE14 = (ROOT / "scenarios/sphere14.toml").read_text(encoding="utf-8")


def _quad(line: str) -> ScenarioError:
    text = SPHERE14.replace("[figures]", f"[plant.quadrotor]\n{line}\n\n[figures]", 1)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="quad.toml")
    return info.value


@pytest.mark.parametrize("line, key, words", [
    ("ref_omega = 0.0", "plant.quadrotor.ref_omega", "positive"),  # was ZeroDivisionError
    ("mass = -1.0", "plant.quadrotor.mass", "positive"),
    ("k_smc = 1e9", "plant.quadrotor.k_smc", "(0, 10000]"),
    ("max_tilt_rad = 3.0", "plant.quadrotor.max_tilt_rad", "(0, 1.5]"),
    ("boundary_layer = -0.1", "plant.quadrotor.boundary_layer", ">= 0"),
    ("bogus = 1.0", "plant.quadrotor.bogus", "unknown key (known here: arm, boundary_layer"),
])
def test_quadrotor_parameters_are_bounded_and_known(line, key, words):
    err = _quad(line)
    assert err.key == key and words in err.message


def test_quadrotor_table_covers_exactly_the_model_parameters():
    import dataclasses

    from gscommon.scenario import QUADROTOR_MAX, QUADROTOR_ZERO_ALLOWED
    from sim_plant.dynamics import QuadrotorParams

    fields = {f.name: f.default for f in dataclasses.fields(QuadrotorParams)}
    assert set(QUADROTOR_MAX) == set(fields)
    for name, default in fields.items():  # the model's defaults are inside the bounds
        assert (0.0 <= default if name in QUADROTOR_ZERO_ALLOWED else 0.0 < default)
        assert default <= QUADROTOR_MAX[name]
    text = SPHERE14.replace("[figures]", "[plant.quadrotor]\nboundary_layer = 0.0\n\n"
                                         "[figures]", 1)
    assert parse_scenario(text, "q.toml").plant.quadrotor == {"boundary_layer": 0.0}
