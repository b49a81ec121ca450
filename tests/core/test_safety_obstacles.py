"""Obstacles in the collision filter (agent/core/safety.py): vehicles that do not avoid (a
dead follower's), their predicted motion (LostVehicle) and going round them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.core import scalar
from agent.core.lost_vehicle import LostVehicle, hold_reach_s, hold_settle_s
from agent.core.safety import Obstacle, SafetyParams, filter_accel, obstacle_constraint
from sim_plant.control import PositionGains, position_control

# Example 1's filter: separation 0.2 + margin 0.031, alpha 12.5, the plant's 50 m/s^2
EX1 = SafetyParams(0.231, 12.5, 3.0, 50.0, 2.0)
PRM = SafetyParams(separation_m=0.5, brake_m_s2=2.0, gain_per_s=3.0, max_accel_m_s2=8.0,
                   range_m=10.0)


def _dist_to(ob: Obstacle, p: np.ndarray) -> float:
    """Distance from p to the obstacle's centre point or segment, minus its radius."""
    a = np.asarray(ob.p, dtype=float)
    if ob.end is None:
        return float(np.linalg.norm(p - a)) - ob.radius_m
    s = np.asarray(ob.end, dtype=float) - a
    t = float(np.clip(np.dot(p - a, s) / max(float(np.dot(s, s)), 1e-18), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * s))) - ob.radius_m


def _fly(p: np.ndarray, goals: np.ndarray, obstacles: list[Obstacle], prm: SafetyParams,
         t_end: float, dt: float = 0.005) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Double integrators with a PD law to their goals through the filter, each also
    keeping out of the static ``obstacles``: (closest pair ever, closest approach to an
    obstacle ever, final positions, the path of agent 0)."""
    p = p.astype(float)
    v = np.zeros_like(p)
    pair, near = math.inf, math.inf
    path = []
    for _ in range(int(t_end / dt)):
        u = np.clip(-2.0 * (p - goals) - 2.5 * v, -8.0, 8.0)
        out = u.copy()
        for i in range(len(p)):
            others = [k for k in range(len(p)) if k != i]
            out[i] = filter_accel(tuple(u[i]), tuple(p[i]), tuple(v[i]),
                                  [tuple(p[k]) for k in others],
                                  [tuple(v[k]) for k in others], prm, obstacles).u
        p = p + v * dt + 0.5 * out * dt * dt
        v = v + out * dt
        path.append(p[0].copy())
        if len(p) > 1:
            d = np.linalg.norm(p[:, None] - p[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            pair = min(pair, float(d.min()))
        near = min(near, min(_dist_to(ob, q) for ob in obstacles for q in p))
    return pair, near, p, np.array(path)


@pytest.mark.parametrize("dim", [2, 3])
def test_an_agent_goes_round_a_static_obstacle_dead_ahead(dim: int):
    """The goal lies straight beyond a vehicle that holds (and does not avoid): the agent
    passes it (on its right: an exact tie) and arrives, never closer than the separation."""
    z = (5.0,) if dim == 3 else ()
    start = np.array([(-2.0, 0.0) + z])
    goal = np.array([(2.0, 0.0) + z])
    ob = Obstacle((0.0, 0.0) + z)
    _, near, end, path = _fly(start, goal, [ob], PRM, 14.0)
    assert near >= PRM.separation_m - 0.01
    assert np.linalg.norm(end - goal) < 0.05
    assert path[:, 1].min() < -0.4  # round it to the right of its heading (+x): -y


def test_a_goal_passing_left_of_an_obstacle_is_followed_on_the_left():
    """Example 1's control law (eq. 7) trailing its goal, which moves with the leader at
    0.2 m/s along x and passes 0.1 m to the left of a vehicle holding at (1, -0.1): the
    agent goes round on the goal's side and is back on its goal (< 0.05 m) 8 s in. (Nudged
    to the right instead, the goal's pull held it behind the obstacle: 0.72 m off at 8 s.)"""
    ob = Obstacle((1.0, -0.1))
    p, v = [0.0, 0.0], [0.0, 0.0]
    dt, t, near, ys = 0.01, 0.0, math.inf, []
    while t < 8.0 - 1e-9:
        x = [0.2 * t, 0.0, 0.2, 0.0, 0.0, 0.0]  # the leader's p, v, u (2-D, flattened)
        u, _, _ = scalar.backstepping(p, v, x, (0.0, 0.0), 0.5, 1.0, 2)
        cmd = filter_accel(u, p, v, [], [], EX1, [ob]).u
        for k in range(2):
            p[k] += v[k] * dt + 0.5 * cmd[k] * dt * dt
            v[k] += cmd[k] * dt
        t += dt
        near = min(near, math.dist(p, ob.p))
        if abs(p[0] - 1.0) < 0.1:
            ys.append(p[1])
    assert near >= EX1.separation_m - 0.005
    assert min(ys) > -0.1  # it passed above (left of) the obstacle
    assert math.dist(p, (0.2 * t, 0.0)) < 0.05


def test_two_agents_head_on_through_an_obstacle_pass_it_on_opposite_sides():
    """Two agents swapping ends of a line with a holding vehicle in its middle: both keep
    right of it (the tie), so they pass it and each other on consistent sides, never
    closer than the separation to it or to each other, and both arrive."""
    start = np.array([[-2.0, 0.0], [2.0, 0.0]])
    goals = start[::-1].copy()
    pair, near, end, _ = _fly(start, goals, [Obstacle((0.0, 0.0))], PRM, 16.0)
    assert pair >= PRM.separation_m - 0.01
    assert near >= PRM.separation_m - 0.01
    np.testing.assert_allclose(end, goals, atol=0.05)


def test_an_obstacle_takes_the_whole_barrier():
    """Against a neighbour that avoids too, an agent does half (c = b / 2r); against an
    obstacle it brakes alone: closing at 1 m/s from 0.8 m it must brake harder, and an
    obstacle coming at it (its velocity and acceleration) asks more still."""
    from agent.core.safety import constraint
    _, c_pair, _ = constraint((-0.8, 0.0), (1.0, 0.0), PRM)
    _, c_ob, _ = obstacle_constraint((-0.8, 0.0), (1.0, 0.0), Obstacle((0.0, 0.0)), PRM)
    assert c_ob < c_pair
    _, c_coming, _ = obstacle_constraint((-0.8, 0.0), (1.0, 0.0),
                                         Obstacle((0.0, 0.0), (-0.5, 0.0), (-1.0, 0.0)), PRM)
    assert c_coming < c_ob
    # its radius moves its surface closer: the same state asks more
    _, c_wide, _ = obstacle_constraint((-0.8, 0.0), (1.0, 0.0),
                                       Obstacle((0.0, 0.0), radius_m=0.1), PRM)
    assert c_wide < c_ob


def test_the_plants_hold_overshoot_and_settling():
    """docs/plant.md's hold loop (k_p 1, k_v 3): 0.233 s of overshoot per m/s of entry
    speed, settled (2 %) 2.7 s after entering it; critically and overdamped loops too."""
    assert hold_reach_s(1.0, 3.0) == pytest.approx(0.2331, abs=1e-4)
    assert hold_settle_s(1.0, 3.0) == pytest.approx(4.0 / 1.5)
    for kp, kv in ((1.0, 4.0), (0.5, 6.0)):  # critically damped, overdamped
        reach = hold_reach_s(kp, kv)
        x, xd, peak = 0.0, 1.0, 0.0
        for _ in range(20000):
            xd += (-kv * xd - kv * kp * x) * 1e-4
            x += xd * 1e-4
            peak = max(peak, x)
        assert reach == pytest.approx(peak, rel=1e-3)


def _plant_flight(p: np.ndarray, v: np.ndarray, u: np.ndarray, detect_s: float,
                  t_end: float, dt: float = 0.001):
    """A vehicle flying acceleration ``u`` until ``detect_s``, then the plant's hold at the
    position of that moment (sim_plant.control, the P-P loop): yields (t, p)."""
    d = len(p)
    pp = np.zeros((1, 3))
    vv = np.zeros((1, 3))
    pp[0, :d], vv[0, :d] = p, v
    hold = None
    nan = np.full((1, 3), np.nan)
    t = 0.0
    while t < t_end:
        if t < detect_s:
            a = np.zeros((1, 3))
            a[0, :d] = u
        else:
            if hold is None:
                hold = pp.copy()
            a = position_control(pp, vv, hold, nan, nan, PositionGains(), 50.0)
            a[0, d:] = 0.0
        pp, vv, t = pp + vv * dt + 0.5 * a * dt * dt, vv + a * dt, t + dt
        yield t, pp[0, :d].copy()


@pytest.mark.parametrize("dim", [2, 3])
def test_a_dead_vehicle_stays_inside_what_is_predicted_of_it(dim: int):
    """Random last states (|v| <= 1.5 m/s, |u| <= 3 m/s^2), the last setpoint up to 20 ms
    after the sample, the loss detected at the commander's next 50 Hz tick: at every
    instant of the next 5 s the vehicle is inside one of the obstacles LostVehicle gives
    (the flying point, the braking segment, then the hold point)."""
    rng = np.random.default_rng(7)
    worst = -math.inf
    for _ in range(12):
        p, v, u = rng.uniform(-1, 1, dim), rng.uniform(-1.5, 1.5, dim), rng.uniform(-3, 3, dim)
        last_sp = rng.uniform(0.0, 0.02)
        lost = LostVehicle(tuple(p), tuple(v), tuple(u), 0.0, last_sp + 0.005)
        detect = last_sp + 1.0 + rng.uniform(0.0, 0.02)
        for k, (t, q) in enumerate(_plant_flight(p, v, u, detect, 5.0, dt=0.002)):
            if k % 10 == 0:
                worst = max(worst, min(_dist_to(ob, q) for ob in lost.obstacles(t)))
    assert worst <= 1e-6


def _survivor_run(obstacles_at, t_end: float = 4.0, dt: float = 0.005):
    """The campaign's kill-after-commit geometry (measured 2026-12-24): the dead vehicle
    flies at up to 1.5 m/s toward (1, 0.2) as its follower dies, then overshoots in its
    hold by 0.3 m and comes back; a survivor follows it to the goal (1.2, 0.1), which lies on
    that overshoot. Returns the closest true distance between the two."""
    p0, v0, u0 = np.array([0.0, 0.63]), np.array([0.1, -0.05]), np.array([1.4, -0.7])
    dead = _plant_flight(p0, v0, u0, 1.0, t_end, dt=0.001)
    p, v = np.array([0.45, -0.13]), np.zeros(2)
    goal = np.array([1.2, 0.1])
    closest, t = math.inf, 0.0
    q = p0
    while t < t_end - 2 * dt:
        for _ in range(5):  # the dead vehicle at 1 kHz, the survivor at 200 Hz
            _, q = next(dead)
        u = np.clip(-2.0 * (p - goal) - 2.5 * v, -8.0, 8.0)
        cmd = filter_accel(tuple(u), tuple(p), tuple(v), [], [], EX1, obstacles_at(t)).u
        p, v, t = p + v * dt + 0.5 * np.array(cmd) * dt * dt, v + np.array(cmd) * dt, t + dt
        closest = min(closest, float(np.linalg.norm(p - q)))
    return closest


def test_a_survivor_keeps_the_separation_from_a_vehicle_braking_into_its_hold():
    """With the prediction (last setpoint for COM_OF_LOSS_T, the hold's braking path), the
    survivor never comes closer than Example 1's 0.2 m; with the dead vehicle kept as one
    static point where its last setpoint takes it (the campaign's earlier model) it does
    (in the field: 0.02 m)."""
    p0, v0, u0 = (0.0, 0.63), (0.1, -0.05), (1.4, -0.7)
    lost = LostVehicle(p0, v0, u0, 0.0, 0.005)
    assert _survivor_run(lost.obstacles) >= 0.2
    old = Obstacle(tuple(p + w + 0.5 * a for p, w, a in zip(p0, v0, u0, strict=True)))
    assert _survivor_run(lambda t: [old]) < 0.2
