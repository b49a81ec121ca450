"""scenarios/pentagon_fast.toml: the auction policy's online exchanges beat a one-shot
Hungarian assignment at t = 0 (issue 13 "Beyond"; docs/paper-notes.md "Beyond Hungarian").

Fast, spread-out starts: the t = 0 position cost misleads the Hungarian baseline, and the
acceleration limit makes the first quarter second depart from the linear prediction the
mission-start auction optimised, which the online exchange then corrects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ground.sim.engine import (
    AssignmentView,
    IdealAssigner,
    LockstepSim,
    SimConfig,
    hungarian_slots,
)
from gscommon.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


class _HoldAfterStart:
    """The mission-start auction only: no online exchange."""

    def start(self, table):
        return AssignmentView.from_table(table)

    def step(self, t_s, instant, p, v, est):
        return None, []


def test_online_exchanges_beat_a_one_shot_hungarian_on_pentagon_fast():
    sc = load_scenario(ROOT / "scenarios" / "pentagon_fast.toml")
    a, seed, dt = sc.assignment, sc.seed, 0.002
    assert a.policy == "auction" and a.criterion == "cost_to_go"

    def run(cfg, assigner=None):
        return LockstepSim(sc, cfg, "run", assigner).run()

    none = run(SimConfig(assignment=False, seed=seed, control_dt_s=dt))
    hung = run(SimConfig(assignment=False, seed=seed, control_dt_s=dt,
                         initial_slots=hungarian_slots(sc, seed)))
    start_only = run(SimConfig(seed=seed, control_dt_s=dt), _HoldAfterStart())
    online = IdealAssigner(sc.goals, sc.control.k1, sc.control.k2, a.comm_range_m,
                           a.criterion, a.max_swaps_per_instant, a.min_gain, a.max_cycle_len)
    full = run(SimConfig(seed=seed, control_dt_s=dt), online)
    d = {k: r.integral_sum_delta_sq for k, r in
         (("none", none), ("hungarian", hung), ("start", start_only), ("full", full))}
    # the mission-start auction moved agents already; the online part exchanged later
    assert start_only.mission_start is not None
    assert start_only.mission_start["cycles_applied"] >= 1
    assert full.swaps and full.swaps[0]["t"] > 0
    assert d["none"] > d["hungarian"] > d["start"] > d["full"]
    assert d["full"] < 0.8 * d["hungarian"]
    assert np.isfinite(list(d.values())).all()
