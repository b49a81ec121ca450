"""Assignment policies by name (``[assignment] policy``): defaults, validation, the paper
policy unchanged, the auction policy against the Hungarian optimum with the paper's
invariants after every step, and the lockstep's range rule for control edges."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.core.assignment import SwapRecord, comm_adjacency
from agent.core.control import error_surfaces
from agent.core.lyapunov import cost_to_go
from agent.core.slots import SlotView
from ground.cli import main as goalswap
from ground.scenario_gen import generate, out_of_range_edges
from ground.sim.engine import (
    AssignmentView,
    IdealAssigner,
    LockstepSim,
    SimConfig,
    hungarian_slots,
)
from gscommon.scenario import ScenarioError, parse_scenario

ROOT = Path(__file__).resolve().parents[2]


def _text(pentagon_text: str, assignment: str) -> str:
    head, tail = pentagon_text.split("[assignment]\n")
    rest = tail[tail.index("[initial]"):]
    return f"{head}[assignment]\n{assignment}\n{rest}"


@pytest.fixture(scope="module")
def pentagon_text() -> str:
    return (ROOT / "scenarios" / "pentagon.toml").read_text()


def test_policy_defaults_and_validation(pentagon_text):
    sc = parse_scenario(_text(pentagon_text, "comm_range_m = 2.0"))
    a = sc.assignment
    assert (a.policy, a.criterion, a.max_swaps_per_instant, a.period_s) == \
        ("auction", "cost_to_go", 2, 0.05)
    a = parse_scenario(_text(pentagon_text, 'policy = "paper"\ncomm_range_m = 2.0')).assignment
    assert (a.policy, a.criterion, a.max_swaps_per_instant) == ("paper", "paper", 1)
    with pytest.raises(ScenarioError, match=r"\[assignment.policy\] expected one of paper, "
                                            r"auction; found 'greedy'"):
        parse_scenario(_text(pentagon_text, 'policy = "greedy"\ncomm_range_m = 2.0'))


class Checked:
    """An IdealAssigner whose every step is checked against the paper's invariants: the
    assignment stays a permutation, every new control edge is a communication edge
    (Assumption 6), every slot keeps a leader path, and the total cost-to-go does not rise
    at an exchange."""

    def __init__(self, inner: IdealAssigner, comm_range_m: float, goals: np.ndarray,
                 k1: float, k2: float) -> None:
        self.inner, self.r, self.goals, self.k = inner, comm_range_m, goals, (k1, k2)
        self.table: SlotView | None = None
        self.exchanges = 0

    def start(self, table: SlotView) -> AssignmentView:
        assert table.is_permutation()
        self.table = table
        return self.inner.start(table)

    def _j(self, p, v, est, slot_of) -> float:
        e1, e2 = error_surfaces(p, v, est, self.goals[slot_of], self.k[0])
        return float(np.sum(cost_to_go(e1, e2, *self.k)))

    def step(self, t_s, instant, p, v, est) -> tuple[AssignmentView | None, list[SwapRecord]]:
        assert self.table is not None
        before = self.table
        view, recs = self.inner.step(t_s, instant, p, v, est)
        if view is None:
            return view, recs
        after = self.inner.table
        assert after is not None and after.is_permutation()
        comm = comm_adjacency(p, self.r)
        old, new = before.control_adjacency(), after.control_adjacency()
        created = (new == 1) & (old == 0)
        assert np.all(comm[created]), "a new control edge is not a communication edge"
        assert all(after.leader_path(i) for i in range(after.n))
        assert self._j(p, v, est, after.slot_array()) <= \
            self._j(p, v, est, before.slot_array()) + 1e-12
        self.exchanges += len(recs)
        self.table = after
        return view, recs


def _checked_run(sc, seed, policy, duration_s=2.0):
    a = sc.assignment
    inner = IdealAssigner(sc.goals, sc.control.k1, sc.control.k2, a.comm_range_m,
                          "cost_to_go", max(1, sc.n_agents // 2), a.min_gain)
    chk = Checked(inner, a.comm_range_m, sc.goals, sc.control.k1, sc.control.k2)
    cfg = SimConfig(seed=seed, duration_s=duration_s, policy=policy, criterion="cost_to_go")
    return LockstepSim(sc, cfg, policy, chk).run(), chk


def test_auction_reaches_the_hungarian_optimum_on_example_1(pentagon, pentagon_run):
    """Example 1, 5 seeds: the auction policy's ∫Σ|δ|² within 5 % of the Hungarian
    baseline's (median) and below no assignment on every seed; the invariants hold at the
    mission start (checked by Checked.start) and at every online exchange."""
    ratios = []
    for seed in range(5):
        res, _ = _checked_run(pentagon, seed, "auction", 3.0)
        assert res.mission_start is not None and res.mission_start["converged"]
        assert res.mission_start["cost_after"] <= res.mission_start["cost_before"]
        none = pentagon_run(SimConfig(assignment=False, seed=seed, duration_s=3.0))
        hung = LockstepSim(pentagon, SimConfig(assignment=False, seed=seed, duration_s=3.0,
                                               initial_slots=hungarian_slots(pentagon, seed))
                           ).run()
        assert res.integral_sum_delta_sq < none.integral_sum_delta_sq
        ratios.append(res.integral_sum_delta_sq / hung.integral_sum_delta_sq)
    assert float(np.median(ratios)) <= 1.05, ratios


def test_invariants_hold_at_every_online_exchange_of_a_generated_grid():
    """A 2-D grid of 9 whose estimator starts at zero, far from the leader: the t = 0
    costs are misleading, so online exchanges follow; every step is checked (Checked)."""
    text = generate("grid", 9, 2).replace('estimator_init = "leader"', 'estimator_init = "zero"')
    sc = parse_scenario(text, source="<grid9>")
    swaps = 0
    for seed in range(3):
        res, chk = _checked_run(sc, seed, "paper", 2.0)  # paper: exchanges from t_1 on
        swaps += chk.exchanges
        res, chk = _checked_run(sc, seed, "auction", 2.0)
        swaps += chk.exchanges
    assert swaps > 0  # the checks ran on real exchanges


def test_paper_policy_is_the_legacy_idealised_assigner(pentagon):
    """policy = "paper" (what scenarios/pentagon.toml keeps) is Algorithm 1 as before: the
    same run as the engine's IdealAssigner with the paper criterion and one swap per instant,
    to the last bit."""
    a = pentagon.assignment
    assert a.policy == "paper"
    legacy = IdealAssigner(pentagon.goals, pentagon.control.k1, pentagon.control.k2,
                           a.comm_range_m, "paper", 1, a.min_gain)
    r1 = LockstepSim(pentagon, SimConfig(seed=2, duration_s=2.0), "a", legacy).run()
    r2 = LockstepSim(pentagon, SimConfig(seed=2, duration_s=2.0), "b").run()
    assert r1.mission_start is None and r2.mission_start is None
    assert r1.integral_sum_delta_sq == r2.integral_sum_delta_sq and r1.swaps == r2.swaps
    assert len(r2.swaps) > 0


def test_control_edge_longer_than_r_is_absent(pentagon_text):
    """Two followers on one control edge, slot 1 leader-linked, 10 m apart with R = 5: the
    second hears neither the leader nor its neighbour, so its estimate does not move."""
    text = """
name = "far"
dim = 2
seed = 0
duration_s = 0.1
[slots]
goals = [[0.0, 0.0], [1.0, 0.0]]
[graph]
edges = [[1, 2]]
leader_linked = [1]
[leader]
offset = [1.0, 1.0]
[control]
k1 = 0.5
k2 = 1.0
gamma = [100.0, 100.0, 20.0]
[assignment]
enabled = false
comm_range_m = 5.0
[initial]
positions = [[0.0, 0.0], [10.0, 0.0]]
velocities = [[0.0, 0.0], [0.0, 0.0]]
"""
    sc = parse_scenario(text)
    sim = LockstepSim(sc, SimConfig(assignment=False))
    st = sim._setup()
    for s in range(5):
        sim._advance(st, s * 1e-3, np.zeros((2, 2)))
    assert np.all(st.est[1] == 0.0)
    assert np.all(st.est[0, 0] > 0.0)  # the leader-linked one does hear the leader
    near = parse_scenario(text.replace("[10.0, 0.0]]", "[3.0, 0.0]]"))
    sim = LockstepSim(near, SimConfig(assignment=False))
    st = sim._setup()
    for s in range(5):
        sim._advance(st, s * 1e-3, np.zeros((2, 2)))
    assert np.any(st.est[1] != 0.0)


@pytest.mark.parametrize("kind,n", [("grid", 25), ("grid", 50), ("sphere", 50)])
def test_generated_formations_start_with_every_control_edge_in_range(kind, n):
    sc = parse_scenario(generate(kind, n), source=f"<{kind}{n}>")
    assert sc.control.estimator_init == "leader"
    assert sc.assignment.policy == "auction"
    for seed in range(3):
        assert out_of_range_edges(sc, seed) == []


def test_generator_names_edges_out_of_range(capsys):
    assert goalswap(["scenario", "grid", "--n", "25", "--comm-range", "5"]) == 0
    err = capsys.readouterr().err
    assert "13 of 44 control edges start longer than comm_range_m = 5" in err
    assert "1-2 (7.20 m)" in err


def test_compare_shows_every_policy(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "cmp"
    assert goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                     "--no-figures", "--seed", "0", "--compare", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert {"without_ga", "with_ga", "paper", "auction", "hungarian"} <= set(s)
    assert s["policy"] == "paper" and s["with_ga"]["policy"] == "paper"
    assert s["with_ga"]["integral_sum_delta_sq"] == s["paper"]["integral_sum_delta_sq"]
    assert s["auction"]["mission_start"]["converged"]
    assert s["auction"]["integral_sum_delta_sq"] < s["paper"]["integral_sum_delta_sq"]


def test_mission_start_false_runs_the_auction_policys_online_part_only(pentagon):
    """What `goalswap plot --compare-sim` runs for an auction scenario: the field agents do
    not run the t = 0 auction, so the sim it compares with must not either; the same seed
    with the mission start reaches the optimum at t = 0 and ends below it."""
    base = dict(seed=0, duration_s=1.0, policy="auction", criterion="cost_to_go")
    on = LockstepSim(pentagon, SimConfig(**base), "auction").run()
    off = LockstepSim(pentagon, SimConfig(**base, mission_start=False), "auction").run()
    assert on.mission_start is not None and on.mission_start["converged"]
    assert off.mission_start is None
    assert on.integral_sum_delta_sq < off.integral_sum_delta_sq


# what d6e8446 (before assignment policies existed) computed for these runs, to the last bit
LEGACY_PINS = {"pentagon": (2.0, 1.673033666036377, [(0.05, [2, 5]), (0.1, [3, 5]),
                                                     (0.15, [1, 2])]),
               "sphere14": (1.0, 11765.738223959414, [(0.1, [11, 12]), (0.2, [3, 10]),
                                                      (0.3, [4, 8])])}


@pytest.mark.parametrize("name", sorted(LEGACY_PINS))
def test_paper_policy_reproduces_the_results_from_before_policies(name):
    """The shipped scenarios (policy = "paper") give the very numbers the project gave before
    policies, the range rule and the auction existed (seed 2, the lockstep engine at 1 kHz)."""
    from gscommon.scenario import load_scenario

    dur, integral, first = LEGACY_PINS[name]
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    res = LockstepSim(sc, SimConfig(seed=2, duration_s=dur), name).run()
    assert res.integral_sum_delta_sq == integral
    assert [(s["t"], s["agents"]) for s in res.swaps[:3]] == first


def test_a_mission_start_bid_budget_is_reported_and_off_by_default():
    """SimConfig.auction_budget (a bench knob): a budget of one bid strands agents at t = 0,
    which summary.json's mission_start says; without it the run and its keys are today's."""
    sc = parse_scenario(generate("grid", 9, 2), source="<grid9>")
    base = LockstepSim(sc, SimConfig(seed=1, duration_s=0.5)).run()
    same = LockstepSim(sc, SimConfig(seed=1, duration_s=0.5, auction_budget=None)).run()
    tight = LockstepSim(sc, SimConfig(seed=1, duration_s=0.5, auction_budget=1)).run()
    assert base.mission_start is not None and "budget" not in base.mission_start
    assert same.integral_sum_delta_sq == base.integral_sum_delta_sq
    assert tight.mission_start is not None and tight.mission_start["budget"] == 1
    assert tight.mission_start["stranded"] > 0
    assert tight.mission_start["bids"] <= sc.n_agents
    assert sorted(tight.final_slot_of) == list(range(sc.n_agents))
