"""``goalswap sim``: outputs, determinism, compare mode."""

from __future__ import annotations

import json
from pathlib import Path

from ground.cli import main as goalswap

ROOT = Path(__file__).resolve().parents[2]
PENTAGON = ROOT / "scenarios" / "pentagon.toml"


def _run(tmp_path, name, *extra):
    out = tmp_path / name
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                   "--out", str(out), *extra])
    assert rc == 0
    return out, json.loads((out / "summary.json").read_text())


def test_compare_writes_summary_and_figures(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out, s = _run(tmp_path, "cmp", "--compare", "--seed", "4")
    assert {"without_ga", "with_ga", "hungarian"} <= set(s)
    assert s["seed"] == 4 and s["scenario"]["name"] == "pentagon"
    for name in ("without_ga", "with_ga", "hungarian"):
        run = s[name]
        assert len(run["series"]["t"]) == len(run["series"]["V"]) == \
            len(run["series"]["sum_delta_sq"]) > 50
        assert run["integral_sum_delta_sq"] > 0
        assert len(run["final"]["delta_norm_per_agent"]) == 5
        assert sorted(run["final"]["slot_of_agent"]) == [1, 2, 3, 4, 5]
    assert s["without_ga"]["n_swaps"] == 0 and s["hungarian"]["n_swaps"] == 0
    assert s["with_ga"]["n_swaps"] > 0
    sw = s["with_ga"]["swaps"][0]
    assert {"t", "agents", "slots_before", "slots_after", "e_cur", "e_new"} <= set(sw)
    assert sw["e_cur"] > sw["e_new"]
    # the optimal one-shot assignment beats the online one on the integral
    assert s["hungarian"]["integral_sum_delta_sq"] <= s["with_ga"]["integral_sum_delta_sq"]
    for png in ("swaps.png", "formation.png", "lyapunov.png", "formation_error.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_same_seed_same_result_other_seed_other_result(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    _, a = _run(tmp_path, "a", "--seed", "3", "--no-figures")
    _, b = _run(tmp_path, "b", "--seed", "3", "--no-figures")
    _, c = _run(tmp_path, "c", "--seed", "5", "--no-figures")
    for s in (a, b, c):
        s["with_ga"].pop("wall_s")
    assert a == b
    assert a["with_ga"]["series"]["V"] != c["with_ga"]["series"]["V"]


def test_cost_to_go_criterion_and_no_ga(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    _, s = _run(tmp_path, "ctg", "--criterion", "cost_to_go", "--seed", "4", "--no-figures")
    assert s["criterion"] == "cost_to_go"
    assert all(sw["criterion"] == "cost_to_go" for sw in s["with_ga"]["swaps"])
    _, s2 = _run(tmp_path, "noga", "--no-ga", "--no-figures")
    assert set(s2) & {"with_ga", "hungarian"} == set()
    assert s2["without_ga"]["n_swaps"] == 0


def test_an_output_path_that_is_a_file_is_refused_before_simulating(tmp_path, capsys):
    taken = tmp_path / "results"
    taken.write_text("someone's notes\n")
    for argv in (["sim", str(PENTAGON), "--out", str(taken)],
                 ["up", str(PENTAGON), "--out", str(taken), "--headless"]):
        assert goalswap(argv) == 2, argv
        err = capsys.readouterr().err
        assert f"--out {taken}: exists and is not a directory" in err, (argv, err)
    assert taken.read_text() == "someone's notes\n"  # nothing lost or overwritten


def test_one_follower_has_no_closest_pair_and_says_so(tmp_path, capsys):
    """``scenario grid --n 1``: no pair to measure. The table shows ``-`` with the reason
    (not ``nan``), summary.json is strict JSON with nulls and a note, and no separation
    figure of a pair that does not exist is drawn."""
    sc = tmp_path / "g1.toml"
    assert goalswap(["scenario", "grid", "--n", "1"]) == 0
    sc.write_text(capsys.readouterr().out)
    out = tmp_path / "out"
    assert goalswap(["sim", str(sc), "--duration", "1.0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "nan" not in text
    row = next(ln for ln in text.splitlines() if ln.startswith("with_ga"))
    assert row.split()[5] == "-"
    assert "- = no pair: the scenario has 1 follower" in text

    def no_nan(c: str) -> float:
        raise AssertionError(f"summary.json holds {c}")
    run = json.loads((out / "summary.json").read_text(), parse_constant=no_nan)["with_ga"]
    assert (run["min_separation_m"], run["min_separation_t_s"],
            run["min_separation_pair"]) == (None, None, None)
    assert run["min_separation_note"] == "no pair: the scenario has 1 follower"
    assert not (out / "separation.png").exists() and (out / "lyapunov.png").exists()


def test_control_edges_beyond_comm_range_are_named_before_simulating(tmp_path, capsys):
    text = PENTAGON.read_text().replace("comm_range_m = 2.0", "comm_range_m = 0.01")
    sc = tmp_path / "short.toml"
    sc.write_text(text)
    assert goalswap(["sim", str(sc), "--duration", "0.2", "--quiet", "--no-figures",
                     "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("goalswap sim: WARNING 5 of 5 control edges start longer than "
                          "comm_range_m = 0.01 ([assignment], seed 1): 1-2 (")


def test_a_leader_no_vehicle_can_follow_is_refused_naming_the_key(tmp_path, capsys):
    sc = tmp_path / "fast.toml"
    sc.write_text(PENTAGON.read_text().replace("rate = [0.2, 0.0]", "rate = [1e6, 0.0]"))
    assert goalswap(["sim", str(sc), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"goalswap sim: error: {sc}: [leader.rate] the leader flies at up "
                          "to 1e+06 m/s") and "[plant] max_accel_m_s2" in err
    assert not (tmp_path / "o").exists()
