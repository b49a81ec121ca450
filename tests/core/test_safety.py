"""The collision-avoidance filter (agent/core/safety.py): the QP, the barrier, its closed loop."""

from __future__ import annotations

import math

import numpy as np
import numpy.testing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.safety import (
    InterventionTracker,
    SafetyParams,
    constraint,
    filter_accel,
    max_violation,
    pair_constraints,
    solve_halfspaces,
    solve_relaxed,
)
from tests.conftest import examples

PRM = SafetyParams(separation_m=0.5, brake_m_s2=2.0, gain_per_s=3.0, max_accel_m_s2=8.0,
                   range_m=10.0)

finite = st.floats(-3.0, 3.0, allow_nan=False)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-3 else np.array([1.0] + [0.0] * (len(v) - 1))


@settings(max_examples=examples(300), deadline=None)
@given(dim=st.sampled_from([2, 3]), data=st.data())
def test_the_qp_satisfies_every_constraint_and_is_the_closest_such_command(dim, data):
    """Half-spaces with a known feasible point u*: the answer satisfies each to 1e-6 and is
    no farther from u_nom than u* (it is the projection)."""
    k = data.draw(st.integers(1, 6))
    u_star = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    u_nom = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    normals, bounds = [], []
    for _ in range(k):
        n = _unit(np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim))))
        slack = data.draw(st.floats(0.0, 2.0))
        normals.append(tuple(n))
        bounds.append(float(-n @ u_star + slack))
    u, lam = solve_halfspaces(tuple(u_nom), normals, bounds)
    u = np.array(u)
    # to the filter's own tolerance (safety._FEASIBLE_M_S2, 1e-4 m/s^2): nearly parallel
    # constraints a micro-m/s^2 apart stop Hildreth a micro-m/s^2 short
    for n, c in zip(normals, bounds, strict=True):
        assert -np.dot(n, u) <= c + 1e-4
    assert np.linalg.norm(u - u_nom) <= np.linalg.norm(u_star - u_nom) + 1e-4
    assert all(x >= 0.0 for x in lam)


@settings(max_examples=examples(200), deadline=None)
@given(dim=st.sampled_from([2, 3]), data=st.data())
def test_a_command_that_keeps_every_barrier_is_returned_unchanged(dim, data):
    """Neighbours whose constraints the nominal command already keeps: u is u_nom, bit for
    bit, and the filter says it is inactive."""
    u_nom = tuple(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    p = np.zeros(dim)
    v = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    others_p, others_v = [], []
    for _ in range(data.draw(st.integers(0, 5))):
        q = np.array(data.draw(st.lists(st.floats(-9.0, 9.0), min_size=dim, max_size=dim)))
        w = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
        if np.linalg.norm(q) <= PRM.separation_m:
            continue
        n, c, _ = constraint(tuple(p - q), tuple(v - w), PRM)
        if -np.dot(n, u_nom) <= c:
            others_p.append(tuple(q))
            others_v.append(tuple(w))
    res = filter_accel(u_nom, tuple(p), tuple(v), others_p, others_v, PRM)
    assert res.u == tuple(float(a) for a in u_nom)
    assert not res.active and res.correction_m_s2 == 0.0


@settings(max_examples=examples(200), deadline=None)
@given(dim=st.sampled_from([2, 3]), data=st.data())
def test_one_neighbour_the_filtered_command_keeps_its_barrier(dim, data):
    """A single neighbour (the QP is exact in one step): the answer keeps the constraint
    unless the vehicle's acceleration limit cut it, and changes u only when needed."""
    p = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    q = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    v = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    w = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    u_nom = np.array(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    prm = SafetyParams(0.5, 2.0, 3.0, 100.0, 10.0, deflect=0.0)
    res = filter_accel(tuple(u_nom), tuple(p), tuple(v), [tuple(q)], [tuple(w)], prm)
    n, c, _ = constraint(tuple(p - q), tuple(v - w), prm)
    assert -np.dot(n, res.u) <= c + 1e-9
    if -np.dot(n, u_nom) <= c:
        assert res.u == tuple(float(a) for a in u_nom)
    elif np.linalg.norm(res.u) < prm.max_accel_m_s2 - 1e-9:
        # the projection onto the half-space: the change is along n only
        du = np.array(res.u) - u_nom
        npt.assert_allclose(du, np.dot(du, n) * np.array(n), atol=1e-9)
    else:  # the limit binds: the barrier keeps its share, the rest of u yields to the clamp
        assert np.linalg.norm(res.u) <= prm.max_accel_m_s2 + 1e-9


def test_at_the_acceleration_limit_the_barrier_wins_over_the_tangential_command():
    """The example hypothesis found (p, q 0.5 m apart, closing at 1 m/s, u_nom sideways): the
    barrier asks the whole limit along n, so the sideways part of u_nom goes, not the
    barrier (the old test demanded a change along n only and failed here)."""
    prm = SafetyParams(0.5, 2.0, 3.0, 100.0, 10.0, deflect=0.0)
    res = filter_accel((0.0, 1.0), (0.0, 0.0), (-1.0, 0.0), [(-0.5, 0.0)], [(0.0, 0.0)], prm)
    n, c, _ = constraint((0.5, 0.0), (-1.0, 0.0), prm)
    assert -np.dot(n, res.u) <= c + 1e-9
    assert np.linalg.norm(res.u) <= prm.max_accel_m_s2 + 1e-9


def test_vectorised_pair_constraints_equal_the_scalar_ones():
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        p = rng.uniform(-2, 2, size=(7, dim))
        p[3] = p[2] + 0.1  # one pair inside the separation
        v = rng.normal(size=(7, dim))
        n, c, r = pair_constraints(p, v, PRM)
        for i in range(7):
            for j in range(7):
                if i == j:
                    continue
                ns, cs, rs = constraint(tuple(p[i] - p[j]), tuple(v[i] - v[j]), PRM)
                npt.assert_allclose(n[i, j], ns, atol=1e-12)
                npt.assert_allclose(c[i, j], cs, rtol=1e-9, atol=1e-12)
                npt.assert_allclose(r[i, j], rs, atol=1e-12)


def test_inside_the_separation_the_constraint_pushes_apart():
    """At rest inside D the pair must accelerate apart, the more the deeper it is."""
    n, c, r = constraint((0.3, 0.0), (0.0, 0.0), PRM)
    assert n == (1.0, 0.0) and r == 0.3
    assert c < 0.0  # -n.u <= c < 0: some acceleration away from the neighbour
    _, c_deeper, _ = constraint((0.1, 0.0), (0.0, 0.0), PRM)
    assert c_deeper < c
    _, c_leaving, _ = constraint((0.3, 0.0), (1.0, 0.0), PRM)  # already separating fast
    assert c_leaving > 0.0


def _fly(p: np.ndarray, goals: np.ndarray, prm: SafetyParams | None, t_end: float,
         dt: float = 0.005) -> tuple[float, np.ndarray]:
    """Double integrators with a PD law to their goals, through the filter: (closest
    distance ever, final positions)."""
    v = np.zeros_like(p)
    closest = math.inf
    for _ in range(int(t_end / dt)):
        u = np.clip(-2.0 * (p - goals) - 2.5 * v, -8.0, 8.0)
        if prm is not None:
            out = u.copy()
            for i in range(len(p)):
                others = [k for k in range(len(p)) if k != i]
                res = filter_accel(tuple(u[i]), tuple(p[i]), tuple(v[i]),
                                   [tuple(p[k]) for k in others],
                                   [tuple(v[k]) for k in others], prm)
                out[i] = res.u
            u = out
        p = p + v * dt + 0.5 * u * dt * dt
        v = v + u * dt
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        closest = min(closest, float(d.min()))
    return closest, p


def test_a_head_on_pair_keeps_its_distance_and_still_passes():
    """Two vehicles swapping places along one line: unfiltered they meet; filtered they
    never come closer than the separation (to the discretisation) and the right-hand
    deflection lets both reach their goals (no deadlock on the line)."""
    start = np.array([[-2.0, 0.0], [2.0, 0.0]])
    goals = start[::-1].copy()
    closest, _ = _fly(start, goals, None, 6.0)
    assert closest < 0.05
    closest, end = _fly(start, goals, PRM, 12.0)
    assert closest >= PRM.separation_m - 0.01
    npt.assert_allclose(end, goals, atol=0.05)


def test_four_way_crossing_in_3d_keeps_the_separation():
    start = np.array([[-2.0, 0.0, 5.0], [2.0, 0.0, 5.0], [0.0, -2.0, 5.0], [0.0, 2.0, 5.0]])
    goals = np.array([[2.0, 0.0, 5.0], [-2.0, 0.0, 5.0], [0.0, 2.0, 5.0], [0.0, -2.0, 5.0]])
    closest, end = _fly(start, goals, PRM, 15.0)
    assert closest >= PRM.separation_m - 0.01
    npt.assert_allclose(end, goals, atol=0.05)


def test_interventions_have_one_start_and_one_end():
    tr = InterventionTracker(hold_s=0.25)
    events = []
    t = 0.0
    pattern = [False] * 10 + [True, False, True, True, False, True] + [False] * 40
    for active in pattern:
        ev = tr.update(t, active, closest_m=0.6, correction_m_s2=1.5)
        if ev is not None:
            events.append(ev)
        t += 0.01
    assert [k for k, _ in events] == ["safety_start", "safety_end"]
    start, end = events[0][1], events[1][1]
    assert math.isclose(start["t_s"], 0.1)
    assert math.isclose(end["duration_s"], 0.05)
    assert end["max_correction_m_s2"] == 1.5 and end["closest_m"] == 0.6
    assert tr.count == 1 and not tr.active


def test_conflicting_constraints_are_relaxed_by_the_least_common_amount():
    """Two neighbours on either side each demand 2 m/s^2 away: no command keeps both. The
    relaxed QP keeps them equally broken, by the least amount (2 m/s^2: u = 0 breaks each by
    2, any push breaks one more), and stays close to u_nom."""
    normals = [(1.0, 0.0), (-1.0, 0.0)]
    bounds = [-2.0, -2.0]
    u, s = solve_relaxed((0.5, 1.0), normals, bounds)
    assert s == pytest.approx(2.0, abs=0.05)
    assert u[1] == pytest.approx(1.0, abs=1e-6)  # the free axis is untouched
    assert max_violation(u, normals, bounds) == pytest.approx(s, abs=0.05)
    res = filter_accel((0.5, 1.0), (0.0, 0.0), (0.0, 0.0), [(0.3, 0.0), (-0.3, 0.0)],
                       [(0.0, 0.0), (0.0, 0.0)], SafetyParams(0.5, 2.0, 3.0, 8.0, 10.0))
    assert res.active


def test_the_vehicle_limit_does_not_undo_the_braking():
    """A command far above the vehicle's limit towards a neighbour: the answer respects the
    limit and still keeps the barrier (the limit shrinks the part of u the barrier does not
    need, not the braking)."""
    prm = SafetyParams(separation_m=0.42, brake_m_s2=1.25, gain_per_s=3.0, max_accel_m_s2=5.0,
                       range_m=10.0)
    p, v, q, w = (0.0, 0.0), (1.0, 0.0), (0.8, 0.15), (-1.0, 0.0)
    n, c, _ = constraint((p[0] - q[0], p[1] - q[1]), (v[0] - w[0], v[1] - w[1]), prm)
    for u_nom in ((8.0, 0.0), (5.0, 0.0), (30.0, 0.0), (0.0, 30.0)):
        res = filter_accel(u_nom, p, v, [q], [w], prm)
        assert np.linalg.norm(res.u) <= prm.max_accel_m_s2 + 1e-9
        assert -np.dot(n, res.u) <= c + 1e-6, u_nom


@settings(max_examples=examples(300), deadline=None)
@given(dim=st.sampled_from([2, 3]), data=st.data())
def test_when_a_command_can_keep_every_barrier_the_filter_finds_one(dim, data):
    """Random neighbours around the agent: whenever the constraints they give admit a
    command (checked with scipy's linprog), the filtered command keeps them all."""
    from scipy.optimize import linprog

    prm = SafetyParams(0.4, 2.0, 3.0, 1e6, 10.0, deflect=0.0)
    coord = st.floats(-1.5, 1.5, allow_nan=False)
    p = tuple(data.draw(st.lists(coord, min_size=dim, max_size=dim)))
    v = tuple(data.draw(st.lists(finite, min_size=dim, max_size=dim)))
    u_nom = tuple(data.draw(st.lists(st.floats(-20, 20), min_size=dim, max_size=dim)))
    k = data.draw(st.integers(1, 7))
    qs = [tuple(data.draw(st.lists(coord, min_size=dim, max_size=dim))) for _ in range(k)]
    ws = [tuple(data.draw(st.lists(finite, min_size=dim, max_size=dim))) for _ in range(k)]
    cons = [constraint(tuple(a - b for a, b in zip(p, q, strict=True)),
                       tuple(a - b for a, b in zip(v, w, strict=True)), prm)
            for q, w in zip(qs, ws, strict=True)]
    normals = np.array([c[0] for c in cons])
    bounds = np.array([c[1] for c in cons])
    # feasible for a command a vehicle could fly (|u_i| <= 100 m/s^2): nearly opposite
    # constraints can otherwise be "feasible" only at millions of m/s^2 sideways
    lp = linprog(np.r_[np.zeros(dim), 1.0],
                 A_ub=np.hstack([-normals, -np.ones((k, 1))]), b_ub=bounds,
                 bounds=[(-100.0, 100.0)] * dim + [(0, None)])
    res = filter_accel(u_nom, p, v, qs, ws, prm)
    worst = max_violation(res.u, [tuple(n) for n in normals], bounds.tolist())
    if lp.status == 0 and lp.x[-1] < 1e-7:  # feasible
        assert worst <= 1e-3
    assert all(math.isfinite(a) for a in res.u)



def test_neighbours_at_one_point_do_not_make_a_keepable_barrier_break():
    """Five neighbours at the same point give five identical constraints: the polish keeps
    one of them, finds the projection and every barrier is kept (the candidate set was too
    large to polish and the relaxed answer broke one by 0.018 m/s^2; found by hypothesis
    in test_when_a_command_can_keep_every_barrier_the_filter_finds_one)."""
    prm = SafetyParams(0.4, 2.0, 3.0, 1e6, 10.0, deflect=0.0)
    p, v = (-1.15625, 0.0), (0.0, 0.0)
    qs = [(-0.5, 1.0), *[(0.0, 0.0)] * 5, (-1.25, -0.25)]
    ws = [(0.0, -1.0), *[(0.0, 0.0)] * 6]
    cons = [constraint((p[0] - q[0], p[1] - q[1]), (v[0] - w[0], v[1] - w[1]), prm)
            for q, w in zip(qs, ws, strict=True)]
    res = filter_accel((4.0, 0.0), p, v, qs, ws, prm)
    assert max_violation(res.u, [c[0] for c in cons], [c[1] for c in cons]) <= 1e-6
    # the projection scipy's linprog agrees is feasible: (2.6075, 0.6746)
    assert res.u == pytest.approx((2.6075347, 0.6746435), abs=1e-6)

def test_a_constraint_hildreth_had_not_reached_is_found_by_the_polish():
    """Found by the property test above: 3-D, a neighbour on top of the agent, one just
    below and one closing fast. Hildreth's 60 sweeps stop before the fourth constraint
    becomes active, so the active set is not among the first candidates; the exact polish
    adds the constraints its projections break and finds the feasible answer."""
    prm = SafetyParams(0.4, 2.0, 3.0, 1e6, 10.0, deflect=0.0)
    p, v, u_nom = (0.0, 0.0, -0.25), (0.0, 0.0, 0.0), (0.0, 0.0, 9.0)
    qs = [(1.0, 1.5, -1.0), (1.5, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -0.25)]
    ws = [(0.0, 0.0, 0.0), (-2.5, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
    cons = [constraint(tuple(a - b for a, b in zip(p, q, strict=True)),
                       tuple(a - b for a, b in zip(v, w, strict=True)), prm)
            for q, w in zip(qs, ws, strict=True)]
    res = filter_accel(u_nom, p, v, qs, ws, prm)
    assert max_violation(res.u, [c[0] for c in cons], [c[1] for c in cons]) <= 1e-6
    # the closest such command: on the planes of the neighbour above (x), the fast one and
    # the upper-left one
    np.testing.assert_allclose(res.u, (2.0, -2.8827, -16.8614), atol=1e-3)


def test_a_nan_neighbour_is_no_neighbour():
    nan = float("nan")
    res = filter_accel((1.0, 0.0), (0.0, 0.0), (0.0, 0.0), [(nan, 0.0), (0.3, 0.0)],
                       [(0.0, 0.0), (0.0, nan)], PRM)
    assert res.u == (1.0, 0.0) and not res.active


def test_an_open_intervention_ends_when_closed():
    tr = InterventionTracker(hold_s=0.25)
    assert tr.close(0.0) is None
    assert tr.update(1.0, True, 0.5, 2.0)[0] == "safety_start"
    tr.update(1.1, True, 0.45, 3.0)
    kind, data = tr.close(1.15)
    assert kind == "safety_end" and math.isclose(data["duration_s"], 0.1)
    assert data["closest_m"] == 0.45 and not tr.active
    assert tr.update(1.2, True)[0] == "safety_start"  # a new one after
