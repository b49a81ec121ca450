"""Backstepping (eqs. 5-7) and the closed-loop error dynamics (eq. 9)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt

from agent.core import LeaderTrajectory, backstepping, error_trajectory
from ground.sim.engine import LockstepSim, SimConfig
from sim_plant.dynamics import double_integrator_step


def test_error_follows_matrix_exponential_of_eq9(pentagon):
    """Controller + double integrator with the leader known exactly: e(t) = expm(A t) e(0)."""
    leader = LeaderTrajectory.from_config(pentagon.leader)
    k1, k2 = pentagon.control.k1, pentagon.control.k2
    p, v = pentagon.initial_state(3)
    goal = pentagon.goals
    dt, steps = 1e-4, 20000
    e1_0 = e2_0 = None
    e1_hist = []
    for s in range(steps + 1):
        x0 = leader.stacked(s * dt)
        est = np.broadcast_to(x0, (5, 3, 2))
        out = backstepping(p, v, est, goal, k1, k2)
        if s == 0:
            e1_0, e2_0 = out.e1.copy(), out.e2.copy()
        if s % 5000 == 0:
            e1_hist.append(out.e1.copy())
        p, v = double_integrator_step(p, v, out.u, dt)
    times = np.arange(0, steps + 1, 5000) * dt
    for i in range(5):
        e1_ref, _ = error_trajectory(e1_0[i], e2_0[i], k1, k2, times)
        npt.assert_allclose(np.asarray(e1_hist)[:, i], e1_ref, atol=2e-3)


def test_vdot_bound_along_a_run_with_the_estimator(pentagon):
    """eq. (10): V' <= -2 k_m V between swaps, with the distributed estimator running."""
    res = LockstepSim(pentagon, SimConfig(assignment=False, duration_s=3.0,
                                          sample_dt_s=0.001)).run()
    v = np.asarray(res.v)
    t = np.asarray(res.t)
    km = min(pentagon.control.k1, pentagon.control.k2)
    ratio = v[1:] / v[:-1]
    bound = np.exp(-2 * km * np.diff(t))
    # the 1 kHz zero-order hold of u perturbs eq. (9) by O(dt^2) per step
    assert np.all(ratio <= bound * (1 + 1e-3)), float(np.max(ratio / bound))
    assert v[-1] < 0.05 * v[0]
