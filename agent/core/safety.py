"""Collision avoidance: a distributed safety filter on the paper's acceleration u (eq. 7).

The paper's controller treats followers as points; goal exchanges make their paths cross.
Every follower runs its command through this filter, which changes it as little as possible
(a QP) so that no pair comes closer than the separation D (docs/safety.md):

    min_u  1/2 |u - u_nom|^2   s.t.   -n_ij . u <= c_ij   for every neighbour j within R

Barrier (Wang, Ames & Egerstedt, "Safety barrier certificates for collisions-free
multirobot systems", IEEE T-RO 2017), for double integrators with braking acceleration
alpha each, dp = p_i - p_j, dv = v_i - v_j, r = |dp|, A = 2 alpha:

    h_ij = sqrt(2 A (r - D)) + dp . dv / r          (h >= 0: the pair can still stop
                                                      before r = D by braking at alpha)

and the condition dh/dt >= -gain h, with d(dp.dv/r)/dt = (|dv|^2 + dp.du)/r - (dp.dv)^2/r^3,
is linear in du = u_i - u_j:

    -dp . du <= b_ij = gain h r + |dv|^2 - (dp.dv)^2 / r^2 + A (dp.dv) / sqrt(2 A (r - D))

Responsibility is split equally: agent i takes -dp.u_i <= b_ij / 2 (and j the mirror), so
the pair's condition holds when both do their half; normalised by r that is
``-n.u_i <= c`` with n = dp / r, c = b_ij / (2 r), capped at the vehicle's limit. Inside D
(a start closer than D, or a neighbour that did not do its half) the square root is
mirrored, h = -sqrt(2 A (D - r)) + dp.dv / r: the same condition then asks the pair to
separate at a speed growing with the violation, smoothly, instead of a jump to full
braking at r = D.

The QP has a handful of half-spaces and is solved by :mod:`agent.core.qp` (Hildreth's
dual coordinate ascent with an exact polish; a single constraint in one step). Symmetric
crossings can stall behind each other: when the filter corrects u it also deflects the
command to the right of the most constraining neighbour (x, y, z-up frame), in proportion
to the correction, so that pairs pass each other on consistent sides (a right-hand rule;
zero when the filter is inactive).

Obstacles (:class:`Obstacle`) are vehicles that take no part in this: a dead follower's
vehicle flying its last setpoint and then braking into its failsafe hold
(agent/core/lost_vehicle.py predicts where, docs/safety.md "Dead vehicles"). Agent i then takes
the whole pair condition, with only its own braking alpha to count on, against the
obstacle's predicted motion (velocity, acceleration), an uncertainty radius that may grow,
and a centre on a segment (the braking path): the distance is to the segment's nearest point.
An obstacle dead ahead is passed on the side the nominal command's tangential part points
to (the goal's side; the right-hand rule only on an exact tie), so a survivor whose goal
lies beyond it goes round instead of stalling behind it.

Everything here is pure and in plain floats (one agent has a few neighbours; numpy's call
overhead would dominate, as in agent/core/scalar.py). :func:`pair_constraints` is the same
arithmetic vectorised over all pairs, for the lockstep simulator's check of which agents
need the QP at all; tests hold the two equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agent.core.qp import max_violation, solve_halfspaces, solve_relaxed, solve_small
from gscommon.kinds import EventKind

__all__ = ["InterventionTracker", "Obstacle", "SafetyParams", "SafetyResult", "binding_reach_m",
           "closest_pairs", "constraint", "constraints_of", "filter_accel", "max_violation",
           "obstacle_constraint", "pair_constraints", "solve_halfspaces", "solve_relaxed"]

Vec = Sequence[float]
_EPS = 1e-9


@dataclass(frozen=True)
class SafetyParams:
    """The filter's parameters (scenario ``[safety]``, gscommon.scenario.SafetyConfig)."""

    separation_m: float  # D: min_separation_m + margin_m
    brake_m_s2: float  # alpha
    gain_per_s: float
    max_accel_m_s2: float  # the vehicle's clamp on the command's norm
    range_m: float  # neighbours farther than this are not constrained (comm range R)
    deflect: float = 0.5  # right-hand deflection per unit of correction
    tol_m_s2: float = 1e-6  # a correction below this is "inactive"
    demand_cap_m_s2: float = math.inf  # no constraint asks more than this (lateral limit)

    @classmethod
    def from_scenario(cls, sc: object) -> SafetyParams:
        """From a :class:`gscommon.scenario.Scenario` (typed loosely: agent.core stays free
        of the scenario module's imports)."""
        s = sc.safety  # type: ignore[attr-defined]
        return cls(s.min_separation_m + s.margin_m, s.max_brake_m_s2, s.barrier_gain_per_s,
                   sc.plant.max_accel_m_s2,  # type: ignore[attr-defined]
                   sc.assignment.comm_range_m,  # type: ignore[attr-defined]
                   demand_cap_m_s2=s.lateral_limit_m_s2)

    @property
    def cap_m_s2(self) -> float:
        """The most a single constraint may demand: the vehicle's lateral limit (a
        quadrotor tilts for it; g tan(max_tilt) is below its vertical limit)."""
        return min(self.max_accel_m_s2, self.demand_cap_m_s2)


@dataclass(frozen=True)
class SafetyResult:
    u: tuple[float, ...]  # (d,) the command to send [m/s^2]
    active: bool  # the filter changed the command
    correction_m_s2: float  # |u - u_nom| (u_nom clamped to the vehicle limit first)
    closest_m: float  # distance to the nearest neighbour given (inf: none)
    closest: int  # index of that neighbour in the input (-1: none)


def constraint(dp: Vec, dv: Vec, prm: SafetyParams) -> tuple[tuple[float, ...], float, float]:
    """(n, c, r) of one neighbour: agent i's half of the pair condition is ``-n.u_i <= c``.
    ``dp = p_i - p_j``, ``dv = v_i - v_j`` (d,)."""
    r2 = sum(a * a for a in dp)
    r = math.sqrt(r2)
    if r < _EPS:  # coincident: any direction, as hard as allowed
        n = (1.0,) + (0.0,) * (len(dp) - 1)
        return n, -prm.brake_m_s2, 0.0
    n = tuple(a / r for a in dp)
    gap = r - prm.separation_m
    big_a = 2.0 * prm.brake_m_s2
    pv = sum(a * b for a, b in zip(dp, dv, strict=True))
    vv = sum(a * a for a in dv)
    s = math.sqrt(2.0 * big_a * max(abs(gap), _EPS))
    h = (s if gap > 0.0 else -s) + pv / r
    b = prm.gain_per_s * h * r + vv - pv * pv / r2 + big_a * pv / s
    # one agent cannot brake harder than its limit: a demand beyond it is capped (the pair
    # then relies on the other's half and the margin)
    return n, max(0.5 * b / r, -prm.cap_m_s2), r


def pair_constraints(p: np.ndarray, v: np.ndarray, prm: SafetyParams
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`constraint` for every ordered pair: (n (N, N, d), c (N, N), r (N, N)).
    ``p``, ``v`` (N, d). Row i holds agent i's constraints; the diagonal has r = inf."""
    n, c, r = constraints_of(p[:, None, :] - p[None, :, :], v[:, None, :] - v[None, :, :],
                             prm)
    np.fill_diagonal(r, np.inf)
    np.fill_diagonal(c, np.inf)
    return n, c, r


def constraints_of(dp: np.ndarray, dv: np.ndarray, prm: SafetyParams
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`constraint` vectorised over leading axes: dp, dv (..., d) -> n (..., d),
    c (...), r (...)."""
    r2 = np.einsum("...k,...k->...", dp, dp)
    r = np.sqrt(r2)
    safe_r = np.maximum(r, _EPS)
    n = dp / safe_r[..., None]
    gap = r - prm.separation_m
    big_a = 2.0 * prm.brake_m_s2
    pv = np.einsum("...k,...k->...", dp, dv)
    vv = np.einsum("...k,...k->...", dv, dv)
    s = np.sqrt(2.0 * big_a * np.maximum(np.abs(gap), _EPS))
    h = np.where(gap > 0.0, s, -s) + pv / safe_r
    b = prm.gain_per_s * h * safe_r + vv - pv * pv / (safe_r * safe_r) + big_a * pv / s
    c = np.maximum(0.5 * b / safe_r, -prm.cap_m_s2)
    c = np.where(r < _EPS, -prm.brake_m_s2, c)
    return n, c, r


@dataclass(frozen=True)
class Obstacle:
    """A vehicle that takes no part in the avoidance (it does not do its half): at
    ``p`` (d,) moving at ``v`` with acceleration ``a``, or, when ``end`` is given, anywhere on
    the segment from ``p`` to ``end`` (at rest: its braking path). ``radius_m`` widens the
    separation by what its position is not known to (growing at ``radius_rate_m_s`` and
    ``radius_acc_m_s2``: time since its last sample)."""

    p: tuple[float, ...]
    v: tuple[float, ...] | None = None  # None: at rest
    a: tuple[float, ...] | None = None
    radius_m: float = 0.0
    radius_rate_m_s: float = 0.0
    radius_acc_m_s2: float = 0.0
    end: tuple[float, ...] | None = None


def _nearest_on(ob: Obstacle, p: Vec) -> tuple[list[float], tuple[float, ...] | None]:
    """The obstacle's point nearest to ``p``, and the segment's unit direction when that
    point lies inside the segment (None: a point, or one of its ends)."""
    d = len(p)
    if ob.end is None:
        return list(ob.p), None
    seg = [ob.end[k] - ob.p[k] for k in range(d)]
    s2 = sum(x * x for x in seg)
    if s2 < _EPS * _EPS:
        return list(ob.p), None
    t = sum((p[k] - ob.p[k]) * seg[k] for k in range(d)) / s2
    if t <= 0.0:
        return list(ob.p), None
    if t >= 1.0:
        return list(ob.end), None
    s = math.sqrt(s2)
    return [ob.p[k] + t * seg[k] for k in range(d)], tuple(x / s for x in seg)


def obstacle_constraint(p: Vec, v: Vec, ob: Obstacle, prm: SafetyParams
                        ) -> tuple[tuple[float, ...], float, float]:
    """(n, c, r) of an obstacle: ``-n.u_i <= c`` keeps agent i (at p, v) outside the
    obstacle's radius + the separation by its own braking alone. With r the distance to
    the obstacle's nearest point q, r_e = r - radius, w = n.(v - v_q) - radius_rate:

        h = sqrt(2 alpha (r_e - D)) + w                 (mirrored inside D, as for a pair)
        dh/dt >= -gain h  <=>  -n.u_i <= gain h + alpha w / sqrt(2 alpha |r_e - D|)
                                        + (|dv_c|^2 - (n.dv_c)^2) / r - n.a_q - radius_acc

    the pair barrier with A = alpha (only i brakes), the obstacle's own acceleration a_q and
    the radius' growth as an approach; dv_c drops the part of dv along the segment when q is
    inside it (a flat side does not curve). Capped at the lateral limit like a pair's."""
    d = len(p)
    q, along = _nearest_on(ob, p)
    dp = [p[k] - q[k] for k in range(d)]
    r = math.sqrt(sum(x * x for x in dp))
    if r < _EPS:  # on it: any direction, as hard as allowed
        return (1.0,) + (0.0,) * (d - 1), -prm.cap_m_s2, 0.0
    n = tuple(x / r for x in dp)
    vq = ob.v if ob.v is not None else (0.0,) * d
    dv = [v[k] - vq[k] for k in range(d)]
    if along is not None:
        t = sum(dv[k] * along[k] for k in range(d))
        dvc = [dv[k] - t * along[k] for k in range(d)]
    else:
        dvc = dv
    nv = sum(n[k] * dv[k] for k in range(d))
    nvc = sum(n[k] * dvc[k] for k in range(d))
    w = nv - ob.radius_rate_m_s
    gap = r - ob.radius_m - prm.separation_m
    alpha = prm.brake_m_s2
    s = math.sqrt(2.0 * alpha * max(abs(gap), _EPS))
    h = (s if gap > 0.0 else -s) + w
    na = sum(n[k] * ob.a[k] for k in range(d)) if ob.a is not None else 0.0
    c = (prm.gain_per_s * h + alpha * w / s + (sum(x * x for x in dvc) - nvc * nvc) / r
         - na - ob.radius_acc_m_s2)
    return n, max(c, -prm.cap_m_s2), r


def binding_reach_m(max_speed_m_s: float, max_command_m_s2: float, prm: SafetyParams
                    ) -> float:
    """A distance beyond which no pair's constraint can bind while every agent is slower
    than ``max_speed_m_s`` and no nominal command exceeds ``max_command_m_s2``: with closing
    speed w <= 2 v, s = sqrt(2 A (r - D)) >= w and h >= s - w, c >= gain (s - w) / 2 - A / 2,
    which exceeds the command once s >= w + 2 (command + A) / gain + 1 (docs/safety.md).
    The simulator looks at the pairs within it only, in large swarms."""
    big_a = 2.0 * prm.brake_m_s2
    w = 2.0 * max_speed_m_s
    s_min = w + 2.0 * (max_command_m_s2 + big_a) / prm.gain_per_s + 1.0
    return prm.separation_m + s_min * s_min / (2.0 * big_a)


def _solve(u0: Vec, normals: Sequence[Vec], bounds: Sequence[float],
           shares: Sequence[float]) -> tuple[list[float], list[float], bool]:
    """The QP, or where its constraints conflict, the relaxed QP (multipliers then mark
    the constraints that the relaxed answer holds at their relaxed bound). The flag: every
    constraint is kept."""
    u, lam = solve_halfspaces(u0, normals, bounds)
    worst = max_violation(u, normals, bounds)
    if worst <= _FEASIBLE_M_S2:
        return u, lam, True
    ur, slack = solve_relaxed(u0, normals, bounds, shares)
    if max_violation(ur, normals, bounds) >= worst:  # Hildreth's answer was the better one
        return u, lam, False
    d = len(u0)
    lam = [1.0 if -sum(nk[i] * ur[i] for i in range(d)) - ck >= qk * slack - 1e-6 else 0.0
           for nk, ck, qk in zip(normals, bounds, shares, strict=True)]
    return ur, lam, False


_FEASIBLE_M_S2 = 1e-4  # a constraint broken by less than this is kept (0.1 mm/s^2)


def _limit(u: list[float], normals: Sequence[Vec], lam: Sequence[float], a_max: float,
           shares: Sequence[float] | None = None) -> list[float]:
    """The vehicle's norm limit, applied so that the binding constraints keep what they
    got: the part of u in the span of the binding normals stays, the rest shrinks (a
    plain rescale would shrink the braking too). With more binding constraints than
    dimensions, those of the nearest neighbours (smallest ``shares``) are kept. Only if
    the binding part alone exceeds the limit is it scaled down (the demands cannot all
    be met)."""
    norm2 = sum(a * a for a in u)
    if norm2 <= a_max * a_max:
        return u
    d = len(u)
    act = [k for k, x in enumerate(lam) if x > 0.0]
    if shares is not None:
        act.sort(key=lambda k: shares[k])
    act = act[:d]
    par = [0.0] * d
    if act:
        g = [[sum(normals[i][q] * normals[j][q] for q in range(d)) for j in act] for i in act]
        coef = solve_small(g, [sum(normals[i][q] * u[q] for q in range(d)) for i in act])
        if coef is not None:
            for k, x in zip(act, coef, strict=True):
                for q in range(d):
                    par[q] += x * normals[k][q]
    p2 = sum(a * a for a in par)
    if p2 >= a_max * a_max:
        return [a * a_max / math.sqrt(p2) for a in par]
    perp = [a - b for a, b in zip(u, par, strict=True)]
    q2 = sum(a * a for a in perp)
    t = math.sqrt((a_max * a_max - p2) / q2) if q2 > 0.0 else 0.0
    return [a + t * b for a, b in zip(par, perp, strict=True)]


def _right_of(direction: Vec) -> tuple[float, ...]:
    """Unit vector to the right of ``direction`` in the horizontal plane (x, y, z-up:
    right of heading h is h x z = (h_y, -h_x, 0)); along -y when ``direction`` is
    vertical."""
    hx, hy = direction[0], direction[1]
    norm = math.hypot(hx, hy)
    if norm < 1e-6:
        out = (0.0, -1.0)
    else:
        out = (hy / norm, -hx / norm)
    return out + (0.0,) * (len(direction) - 2)


@dataclass
class _HalfSpaces:
    """The constraints n . u >= -c that bind one agent this tick, in neighbour order."""

    normals: list[tuple[float, ...]] = field(default_factory=list)
    bounds: list[float] = field(default_factory=list)
    # how much of a conflict's relaxation each constraint takes
    shares: list[float] = field(default_factory=list)
    closest: int = -1
    closest_m: float = math.inf
    violated: bool = False  # whether u_nom breaks one of them
    n_agents: int = 0  # the first n_agents constraints are neighbours', the rest obstacles'


def _add_obstacles(out: _HalfSpaces, u_nom: Vec, p: Vec, v: Vec, n_others: int,
                   obstacles: Sequence[Obstacle], prm: SafetyParams) -> None:
    """Append the obstacles' half-spaces (:func:`obstacle_constraint`) to ``out``; an
    obstacle's index is ``n_others`` + its position in ``obstacles``."""
    out.n_agents = len(out.normals)
    d = len(p)
    prune = math.sqrt(sum(float(a) * float(a) for a in u_nom)) + 2.0 * prm.cap_m_s2
    sep = prm.separation_m
    for k, ob in enumerate(obstacles):
        n, c, r = obstacle_constraint(p, v, ob, prm)
        if not r <= prm.range_m + ob.radius_m:  # beyond R (or NaN)
            continue
        if r < out.closest_m:
            out.closest, out.closest_m = n_others + k, r
        if not c <= prune:
            continue
        out.normals.append(n)
        out.bounds.append(c)
        out.shares.append(min(1.0, max(0.05, (r - ob.radius_m - sep) / sep)))
        if -sum(n[q] * float(u_nom[q]) for q in range(d)) > c:
            out.violated = True


def _half_spaces(u_nom: Vec, p: Vec, v: Vec, others_p: Sequence[Vec], others_v: Sequence[Vec],
                 prm: SafetyParams) -> _HalfSpaces:
    """One half-space per neighbour within R whose barrier can bind (the rest are pruned),
    and the nearest neighbour. :func:`constraint`'s arithmetic unrolled: this runs for
    every neighbour every tick (tests hold the two equal)."""
    d = len(p)
    out = _HalfSpaces()
    r_max2 = prm.range_m * prm.range_m
    sep, big_a, gain = prm.separation_m, 2.0 * prm.brake_m_s2, prm.gain_per_s
    a_max = prm.cap_m_s2
    u_0, u_1 = float(u_nom[0]), float(u_nom[1])
    u_2 = float(u_nom[2]) if d == 3 else 0.0
    p0, p1 = p[0], p[1]
    p2 = p[2] if d == 3 else 0.0
    v0, v1 = v[0], v[1]
    v2 = v[2] if d == 3 else 0.0
    prune = math.sqrt(u_0 * u_0 + u_1 * u_1 + u_2 * u_2) + 2.0 * a_max
    for j, (pj, vj) in enumerate(zip(others_p, others_v, strict=True)):
        dx, dy = p0 - pj[0], p1 - pj[1]
        dz = p2 - pj[2] if d == 3 else 0.0
        r2 = dx * dx + dy * dy + dz * dz
        if not r2 <= r_max2:  # beyond R, or not a number (a NaN neighbour is no neighbour)
            continue
        r = math.sqrt(r2)
        if r < out.closest_m:
            out.closest, out.closest_m = j, r
        if r < _EPS:
            n: tuple[float, ...] = (1.0, 0.0) if d == 2 else (1.0, 0.0, 0.0)
            c = -prm.brake_m_s2
        else:
            ex, ey = v0 - vj[0], v1 - vj[1]
            ez = v2 - vj[2] if d == 3 else 0.0
            pv = dx * ex + dy * ey + dz * ez
            gap = r - sep
            sq = math.sqrt(2.0 * big_a * (gap if gap > _EPS else
                                          (-gap if gap < -_EPS else _EPS)))
            h = (sq if gap > 0.0 else -sq) + pv / r
            b = gain * h * r + (ex * ex + ey * ey + ez * ez) - pv * pv / r2 + big_a * pv / sq
            c = max(0.5 * b / r, -a_max)
            if not c <= prune:  # cannot bind (or NaN: a broken velocity is skipped)
                continue
            n = (dx / r, dy / r) if d == 2 else (dx / r, dy / r, dz / r)
        out.normals.append(n)
        out.bounds.append(c)
        # where constraints conflict, the nearest neighbours' give least: a pair at or
        # inside the separation 5 %, one a separation or more beyond it all of it
        out.shares.append(min(1.0, max(0.05, (r - sep) / sep)))
        if -(n[0] * u_0 + n[1] * u_1 + (n[2] * u_2 if d == 3 else 0.0)) > c:
            out.violated = True
    return out


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)))


def _goal_side(start: Vec, n: Vec) -> tuple[float, ...] | None:
    """The unit tangential part of ``start`` relative to the normal ``n`` (the side of an
    obstacle the nominal command, hence the goal, lies on); None on a tie (dead ahead)."""
    d = len(n)
    sn = sum(start[k] * n[k] for k in range(d))
    t = [start[k] - sn * n[k] for k in range(d)]
    tn = math.sqrt(sum(x * x for x in t))
    scale = math.sqrt(sum(float(x) * float(x) for x in start))
    if tn <= _TIE * scale or tn < _EPS:
        return None
    return tuple(x / tn for x in t)


_TIE = 1e-3  # a tangential part below this share of the command is "dead ahead"


def _deflected(start: Vec, hs: _HalfSpaces, u: list[float], lam: list[float], kept: bool,
               corr: float, deflect: float) -> tuple[list[float], list[float], float]:
    """The QP solved again from ``start`` nudged to the right of the most constraining
    neighbour (the nearest of those whose constraint binds) by ``deflect`` x the barrier's
    correction ``corr``: consistent right-hand passing unblocks symmetric crossings (also
    where the crowd's constraints conflict: the 12-crossing deadlocks in the centre without
    it). When that is an obstacle (which does not keep right itself) the nudge goes to the
    side the command's tangential part points to, where the goal lies, and to the right only
    when the obstacle is dead ahead: against a right-hand nudge the goal's pull holds an
    agent whose goal lies left of the obstacle at the point where the two balance. Keeps the
    first solution where the nudged one drops a constraint it kept."""
    # in a conflict every multiplier is a flag; the order must not depend on the input's
    k = min((j for j in range(len(lam)) if lam[j] > 0.0),
            key=lambda j: (hs.shares[j], -lam[j]), default=0)
    side = _goal_side(start, hs.normals[k]) if k >= hs.n_agents else None
    # right: toward the constraining neighbour
    right = side if side is not None else _right_of([-a for a in hs.normals[k]])
    nudged = [start[i] + deflect * corr * right[i] for i in range(len(start))]
    u2, lam2, kept2 = _solve(nudged, hs.normals, hs.bounds, hs.shares)
    if kept2 or not kept:
        u, lam = u2, lam2
    return u, lam, _distance(u, start)


def filter_accel(u_nom: Vec, p: Vec, v: Vec, others_p: Sequence[Vec],
                 others_v: Sequence[Vec], prm: SafetyParams,
                 obstacles: Sequence[Obstacle] = ()) -> SafetyResult:
    """The filtered command of one agent at (p, v) (d,) given its neighbours' positions and
    velocities (lists of (d,)) and the obstacles (vehicles that do not avoid, whose whole
    barrier is this agent's); neighbours beyond ``range_m`` are ignored. Returns ``u_nom``
    itself (``active`` False) when no constraint binds. ``SafetyResult.closest`` indexes
    ``others_p`` and then ``obstacles``."""
    hs = _half_spaces(u_nom, p, v, others_p, others_v, prm)
    if obstacles:
        _add_obstacles(hs, u_nom, p, v, len(others_p), obstacles, prm)
    else:
        hs.n_agents = len(hs.normals)
    u0 = tuple(float(a) for a in u_nom)
    if not hs.violated:
        return SafetyResult(u0, False, 0.0, hs.closest_m, hs.closest)
    lim = prm.max_accel_m_s2
    nrm0 = math.sqrt(sum(a * a for a in u0))
    start = u0 if nrm0 <= lim else tuple(a * lim / nrm0 for a in u0)  # the vehicle clamps
    u, lam, kept = _solve(start, hs.normals, hs.bounds, hs.shares)
    # the barrier's own change (the vehicle's clamp of u_nom is not the filter's doing);
    # the deflection is in proportion to it
    corr = _distance(u, start)
    if prm.deflect > 0.0 and prm.deflect * corr > 1e-3:
        u, lam, corr = _deflected(start, hs, u, lam, kept, corr, prm.deflect)
    u = _limit(u, hs.normals, lam, lim, hs.shares)  # the vehicle's clamp, so that we report it
    return SafetyResult(tuple(u), corr > prm.tol_m_s2, corr, hs.closest_m, hs.closest)


def closest_pairs(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closest pair at each time of ``pos`` (n, m, d) [m]: (distance (m,) [m], agent
    index i (m,), agent index j (m,)) with i < j (0-based). Loops over i, not over all pairs
    at once: (n - 1, m, d) at most in memory. n < 2 gives inf and -1."""
    n, m = pos.shape[0], pos.shape[1]
    best = np.full(m, np.inf)
    bi = np.full(m, -1, dtype=int)
    bj = np.full(m, -1, dtype=int)
    for i in range(n - 1):
        diff = pos[i + 1:] - pos[i]
        r = np.sqrt(np.einsum("jmd,jmd->jm", diff, diff))  # (n - 1 - i, m)
        k = np.argmin(r, axis=0)
        d = r[k, np.arange(m)]
        better = d < best
        best[better], bi[better], bj[better] = d[better], i, (i + 1 + k)[better]
    return best, bi, bj


class InterventionTracker:
    """Turns per-tick ``active`` flags into interventions with a start and an end: one starts
    at the first active tick and ends after ``hold_s`` without one (so a filter that
    toggles tick by tick is one intervention, not hundreds of events). Pure: time is
    passed in."""

    def __init__(self, hold_s: float = 0.25) -> None:
        self.hold_s = hold_s
        self.active = False
        self.count = 0
        self.active_time_s = 0.0
        self._start_s = 0.0
        self._last_s = 0.0
        self._prev_s: float | None = None
        self._min_m = math.inf
        self._max_corr = 0.0

    def update(self, t_s: float, active: bool, closest_m: float = math.inf,
               correction_m_s2: float = 0.0) -> tuple[EventKind, dict[str, float]] | None:
        """Feed one tick; returns (SAFETY_START | SAFETY_END, data) on a change."""
        dt = 0.0 if self._prev_s is None else max(0.0, t_s - self._prev_s)
        self._prev_s = t_s
        if active:
            self.active_time_s += dt
            self._last_s = t_s
            self._min_m = min(self._min_m, closest_m)
            self._max_corr = max(self._max_corr, correction_m_s2)
            if not self.active:
                self.active = True
                self.count += 1
                self._start_s = t_s
                self._min_m, self._max_corr = closest_m, correction_m_s2
                return EventKind.SAFETY_START, {"t_s": t_s, "closest_m": _finite(closest_m)}
            return None
        if self.active and t_s - self._last_s >= self.hold_s:
            self.active = False
            return EventKind.SAFETY_END, {"t_s": t_s, "duration_s": self._last_s - self._start_s,
                                          "closest_m": _finite(self._min_m),
                                          "max_correction_m_s2": self._max_corr}
        return None


    def close(self, t_s: float) -> tuple[EventKind, dict[str, float]] | None:
        """End an open intervention now (the mission stopped or the vehicle holds): the
        (SAFETY_END, data) to report, or None when none is open."""
        if not self.active:
            return None
        self.active = False
        self._prev_s = None
        return EventKind.SAFETY_END, {"t_s": t_s, "duration_s": self._last_s - self._start_s,
                                      "closest_m": _finite(self._min_m),
                                      "max_correction_m_s2": self._max_corr}


def _finite(x: float) -> float:
    return x if math.isfinite(x) else -1.0
