"""The paper's Examples 1 and 2 in the lockstep simulator."""

from __future__ import annotations

import numpy as np
import pytest

from ground.sim.engine import LockstepSim, SimConfig


def test_example1_assignment_helps_on_the_median_of_ten_seeds(pentagon_run):
    v1_with, v1_without, int_with, int_without, swaps = [], [], [], [], 0
    for seed in range(10):
        w = pentagon_run(SimConfig(seed=seed, duration_s=3.0))
        wo = pentagon_run(SimConfig(assignment=False, seed=seed, duration_s=3.0))
        v1_with.append(w.value_at(w.v, 1.0))
        v1_without.append(wo.value_at(wo.v, 1.0))
        int_with.append(w.integral_sum_delta_sq)
        int_without.append(wo.integral_sum_delta_sq)
        swaps += len(w.swaps)
        # Theorem 1's claim on V holds pointwise for Example 1's gains (see test_assignment)
        assert np.all(np.asarray(w.v) <= np.asarray(wo.v) * (1 + 1e-9))
    assert swaps > 0
    assert np.median(v1_with) < np.median(v1_without)
    assert np.median(int_with) < np.median(int_without)


@pytest.fixture(scope="module")
def example2_runs(sphere14):
    with_ga = LockstepSim(sphere14, SimConfig(duration_s=20.0, snapshot_times_s=(5.0,))).run()
    # only its value at 5 s is read: 5 s of it (the same figure as from a 20 s run)
    without = LockstepSim(sphere14, SimConfig(assignment=False, duration_s=5.0,
                                              snapshot_times_s=(5.0,))).run()
    return with_ga, without


def test_example2_swaps_occur_and_help_at_5s(example2_runs):
    with_ga, without = example2_runs
    assert len(with_ga.swaps) > 0
    assert all(sw["V_after"] < sw["V_before"] for sw in with_ga.swaps)
    d5_with = with_ga.value_at(with_ga.sum_delta_sq, 5.0)
    d5_without = without.value_at(without.sum_delta_sq, 5.0)
    assert d5_with < d5_without


def test_example2_all_quadrotors_reach_the_formation(example2_runs):
    with_ga, _ = example2_runs
    # k1 = 0.01 makes e1 decay slowly (closed-loop pole about -0.2 s^-1) from ~32 m at
    # take-off; at 20 s every |delta_i| (measured ~0.4-0.5 m) must be under 1 m, a fifth of
    # the sphere's radius, i.e. each vehicle is unambiguously at its own goal
    assert max(with_ga.final_delta) < 1.0, with_ga.final_delta
    assert np.all(np.isfinite(with_ga.v))
