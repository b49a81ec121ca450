"""Eq. (2): exact ZOH discretisation, network stability at field rates, tracking error."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest
from scipy.integrate import solve_ivp

from agent.core import LeaderEstimator, LeaderTrajectory, estimator_rhs, propagate
from agent.core.estimator import drive_from_samples
from ground.scenario_gen import generate
from gscommon.scenario import parse_scenario

GAMMA = (100.0, 100.0, 20.0)


def test_exact_step_matches_the_ode_with_held_drive():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 3, 2))
    deg = np.array([1, 2, 4])
    drive = rng.normal(size=(3, 3, 2))
    h = 0.01
    est = LeaderEstimator(GAMMA, h)
    got = est.step(x, deg, drive)

    def f(_t, y):
        return estimator_rhs(y.reshape(3, 3, 2), deg, drive, GAMMA).ravel()

    ref = solve_ivp(f, (0, h), x.ravel(), rtol=1e-11, atol=1e-12, method="DOP853").y[:, -1]
    npt.assert_allclose(got.ravel(), ref, rtol=1e-7, atol=1e-9)


def _lifted_map(adj: np.ndarray, b: np.ndarray, h: float, delay_ticks: int,
                euler: bool = False, horizon_s: float | None = None) -> np.ndarray:
    """The linear map of one field tick for the whole network on one axis (leader at 0),
    state = [x(k), x(k-1), ..., x(k-D)], each agent's neighbours D ticks old (age D h),
    propagated by at most ``horizon_s`` (None: the field's; the mission plan's part of the
    propagation is exogenous, zero here)."""
    n = adj.shape[0]
    size = 3 * n
    dim = size * (delay_ticks + 1)
    est = LeaderEstimator(GAMMA, h)
    cols = []
    for c in range(dim):
        z = np.zeros(dim)
        z[c] = 1.0
        hist = z.reshape(delay_ticks + 1, n, 3, 1)
        cur, old = hist[0], hist[delay_ticks]
        deg = np.zeros(n, dtype=int)
        drive = np.zeros((n, 3, 1))
        for i in range(n):
            nb = [(old[j], delay_ticks * h) for j in np.flatnonzero(adj[i])]
            leader = (np.zeros((3, 1)), 0.0) if b[i] else None
            deg[i], drive[i] = drive_from_samples(h, nb, leader, 1, horizon_s)
        if euler:
            new = cur + h * estimator_rhs(cur, deg, drive, GAMMA)
        else:
            new = est.step(cur, deg, drive)
        cols.append(np.concatenate([new.ravel(), hist[:-1].ravel()]))
    return np.array(cols).T


def _graphs():
    pent = parse_scenario((__import__("pathlib").Path(__file__).parents[2] /
                           "scenarios/pentagon.toml").read_text())
    sph = parse_scenario((__import__("pathlib").Path(__file__).parents[2] /
                          "scenarios/sphere14.toml").read_text())
    grid = parse_scenario(generate("grid", 27, 3, k=6))
    return {"pentagon": pent, "sphere14": sph, "grid27": grid}


@pytest.mark.parametrize("name", ["pentagon", "sphere14", "grid27"])
@pytest.mark.parametrize("delay_ticks", [0, 1, 2])
def test_network_is_stable_at_100hz_with_neighbour_delay(name, delay_ticks):
    sc = _graphs()[name]
    m = _lifted_map(sc.slot_adjacency(), sc.leader_mask(), 0.01, delay_ticks)
    rho = max(abs(np.linalg.eigvals(m)))
    assert rho < 1.0, rho


def _random_graph(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A connected random graph with about n / 4 leader links whose L + B has its smallest
    eigenvalue above 0.1 (twice the Routh-Hurwitz bound g1 / (g2 g3) = 0.05, as the shipped
    graphs: 0.139 pentagon, 0.171 sphere14)."""
    while True:
        a = np.triu((rng.random((n, n)) < 0.4).astype(int), 1)
        a = a + a.T
        b = np.zeros(n, dtype=bool)
        b[rng.choice(n, max(1, n // 4), replace=False)] = True
        if np.linalg.eigvalsh(np.diag(a.sum(1)) - a + np.diag(b.astype(float)))[0] > 0.1:
            return a, b


def test_full_propagation_loses_stability_at_example_2_s_field_latency():
    """The mechanism of issue 12's Example 2 divergence: neighbour samples 50 ms old (the
    field's estimate latency at N = 14 under load, p50 54 ms), propagated by their whole age
    with their own v_hat, u_hat, make the network unstable; with the 15 ms horizon it is
    stable."""
    sc = _graphs()["sphere14"]
    adj, b = sc.slot_adjacency(), sc.leader_mask()
    rho_full = max(abs(np.linalg.eigvals(_lifted_map(adj, b, 0.01, 5, horizon_s=np.inf))))
    rho_cap = max(abs(np.linalg.eigvals(_lifted_map(adj, b, 0.01, 5))))
    assert rho_full > 1.0 > rho_cap, (rho_full, rho_cap)


@pytest.mark.parametrize("delay_ticks", [3, 5, 8, 12])
def test_the_horizon_keeps_the_network_stable_to_120_ms_of_delay(delay_ticks):
    """Shipped graphs and random ones, neighbours up to 12 ticks old (2.4 times the field's
    50 ms staleness limit, beyond which a sample is not used)."""
    rng = np.random.default_rng(delay_ticks)
    graphs = [(sc.slot_adjacency(), sc.leader_mask()) for name, sc in _graphs().items()
              if name != "grid27" or delay_ticks <= 5]  # 27 agents x 13 ticks: too slow
    graphs += [_random_graph(rng, int(rng.integers(4, 11))) for _ in range(3)]
    for adj, b in graphs:
        rho = max(abs(np.linalg.eigvals(_lifted_map(adj, b, 0.01, delay_ticks))))
        assert rho < 1.0, (len(b), rho)


def test_a_sample_beyond_the_horizon_is_propagated_with_the_plan():
    """Own model for 15 ms, the mission plan's leader change for the rest of the age; the
    leader's own sample by its whole age; without a plan only the cap."""
    h = 0.01
    x = np.array([[1.0, 2.0], [0.5, -1.0], [0.2, 0.1]])
    ld = np.array([[3.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    delta = np.array([[0.7, -0.3], [0.1, 0.2], [0.0, 0.05]])
    seen = []

    def plan_delta(e):
        seen.append(e)
        return delta

    deg, drive = drive_from_samples(h, [(x, 0.04)], (ld, 0.04), 2, plan_delta=plan_delta)
    assert deg == 2
    npt.assert_allclose(seen, [0.045 - 0.015])
    npt.assert_allclose(drive, propagate(x, 0.015) + delta + propagate(ld, 0.045))
    _, capped = drive_from_samples(h, [(x, 0.04)], None, 2)
    npt.assert_allclose(capped, propagate(x, 0.015))
    _, young = drive_from_samples(h, [(x, 0.005)], None, 2, plan_delta=plan_delta)
    npt.assert_allclose(young, propagate(x, 0.01))  # within the horizon: unchanged
    assert len(seen) == 1


def test_forward_euler_would_diverge_where_the_exact_step_does_not():
    # a hub with twelve neighbours and the leader: deg 13, local pole ~ -255 s^-1
    n = 13
    adj = np.zeros((n, n), dtype=int)
    adj[0, 1:] = adj[1:, 0] = 1
    b = np.zeros(n, dtype=bool)
    b[0] = True
    rho_euler = max(abs(np.linalg.eigvals(_lifted_map(adj, b, 0.01, 1, euler=True))))
    rho_exact = max(abs(np.linalg.eigvals(_lifted_map(adj, b, 0.01, 1))))
    assert rho_euler > 1.0 > rho_exact


def _run_network(sc, h: float, delay_ticks: int, duration_s: float) -> np.ndarray:
    """Max estimation error |p_hat - p0| over agents, per tick, field-style (delayed)."""
    leader = LeaderTrajectory.from_config(sc.leader)
    adj, b = sc.slot_adjacency(), sc.leader_mask()
    n, d = sc.n_agents, sc.dim
    est = LeaderEstimator(sc.control.gamma, h)
    x = np.zeros((n, 3, d)) if sc.control.estimator_init == "zero" else \
        np.broadcast_to(leader.stacked(0.0), (n, 3, d)).copy()
    hist = [x.copy() for _ in range(delay_ticks + 1)]
    errs = []
    for k in range(int(duration_s / h)):
        t = k * h
        old = hist[-1]
        deg = np.zeros(n, dtype=int)
        drive = np.zeros((n, 3, d))
        for i in range(n):
            nb = [(old[j], delay_ticks * h) for j in np.flatnonzero(adj[i])]
            ld = (leader.stacked(t), 0.0) if b[i] else None
            deg[i], drive[i] = drive_from_samples(h, nb, ld, d)
        x = est.step(x, deg, drive)
        hist = [x.copy()] + hist[:-1]
        errs.append(np.max(np.linalg.norm(x[:, 0] - leader.state(t + h)[0], axis=1)))
    return np.asarray(errs)


# Bounds: the ultimate error scales with the leader's jerk (Assumption 1): 0.025 m/s^3 in
# Example 1, 1.25 m/s^3 in Example 2; 0.2 m is 4 % of Example 2's 5 m sphere.
@pytest.mark.parametrize(("name", "after_3s_m", "last_2s_m"),
                         [("pentagon", 0.05, 0.01), ("sphere14", 0.2, 0.2)])
def test_estimation_error_stays_bounded_and_small(name, after_3s_m, last_2s_m):
    """Field-like: 100 Hz, neighbour estimates one tick old."""
    sc = _graphs()[name]
    errs = _run_network(sc, 0.01, 1, 12.0)
    assert np.all(np.isfinite(errs))
    assert np.max(errs[300:]) < after_3s_m, np.max(errs[300:])
    assert np.max(errs[-200:]) < last_2s_m, np.max(errs[-200:])


def test_propagate_is_exact_for_constant_jerk_free_motion():
    x = np.array([[1.0, 2.0], [0.5, -1.0], [0.2, 0.0]])
    y = propagate(x, 0.3)
    npt.assert_allclose(y[0], x[0] + 0.3 * x[1] + 0.5 * 0.09 * x[2])
    npt.assert_allclose(y[1], x[1] + 0.3 * x[2])
    npt.assert_allclose(y[2], x[2])
