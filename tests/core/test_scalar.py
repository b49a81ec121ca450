"""agent.core.scalar (the field agent's per-tick float path) against the numpy core."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from agent.core import scalar
from agent.core.control import backstepping
from agent.core.estimator import LeaderEstimator, drive_from_samples, propagation_horizon_s

GAMMA = (100.0, 100.0, 20.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("h", [0.01, 0.02])
def test_zoh_step_equals_the_numpy_estimator(dim, h):
    rng = np.random.default_rng(dim * 100 + int(h * 1000))
    ref = LeaderEstimator(GAMMA, h)
    fast = scalar.ZohStep(GAMMA, h)
    for deg in range(0, 8):
        for _ in range(20):
            x = rng.normal(size=(3, dim)) * 10
            drive = rng.normal(size=(3, dim)) * 10 * deg
            want = ref.step_one(x, deg, drive if deg else np.zeros((3, dim)))
            got = fast.step(x.ravel().tolist(), deg, drive.ravel().tolist(), dim)
            npt.assert_allclose(np.reshape(got, (3, dim)), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_drive_equals_the_numpy_propagation(dim):
    rng = np.random.default_rng(7 + dim)
    h = 0.01
    for m in range(0, 6):
        samples = [(rng.normal(size=(3, dim)), float(rng.uniform(-0.02, 0.05)))
                   for _ in range(m)]
        leader = (rng.normal(size=(3, dim)), float(rng.uniform(0, 0.05)))
        for ld in (None, leader):
            deg, want = drive_from_samples(h, samples, ld, dim)
            acc = [0.0] * (3 * dim)
            cap = propagation_horizon_s(h)  # neighbours' propagation horizon, not the leader's
            for x, age in samples:
                scalar.propagate_add(acc, x.ravel().tolist(), min(age + 0.5 * h, cap), dim)
            if ld:
                scalar.propagate_add(acc, ld[0].ravel().tolist(), ld[1] + 0.5 * h, dim)
            assert deg == m + (ld is not None)
            npt.assert_allclose(np.reshape(acc, (3, dim)), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_backstepping_equals_eq7_of_the_numpy_core(dim):
    rng = np.random.default_rng(3 + dim)
    for _ in range(50):
        p, v, goal = (rng.normal(size=dim) * 5 for _ in range(3))
        est = rng.normal(size=(3, dim)) * 5
        k1, k2 = float(rng.uniform(0.1, 3)), float(rng.uniform(0.1, 3))
        want = backstepping(p[None], v[None], est[None], goal[None], k1, k2)
        u, e1, e2 = scalar.backstepping(tuple(p), tuple(v), est.ravel().tolist(), tuple(goal),
                                        k1, k2, dim)
        npt.assert_allclose(u, want.u[0], rtol=1e-12, atol=1e-12)
        npt.assert_allclose(e1, want.e1[0], rtol=1e-12, atol=1e-12)
        npt.assert_allclose(e2, want.e2[0], rtol=1e-12, atol=1e-12)


def test_plan_state_equals_the_trajectory(pentagon, sphere14):
    from agent.core.leader import LeaderTrajectory

    for sc in (pentagon, sphere14):
        traj = LeaderTrajectory.from_config(sc.leader)
        plan = scalar.PlanState(traj)
        for t in (0.0, 0.37, 12.5, 101.0):
            npt.assert_allclose(plan(t), traj.stacked(t).ravel(), rtol=1e-12, atol=1e-12)
