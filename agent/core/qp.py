"""Small quadratic programs for the collision filter (pure, plain floats): the projection
of a command onto a few half-spaces, min |u - u_nom|^2 s.t. -n_k . u <= c_k (unit n_k).

:func:`solve_halfspaces` is Hildreth's dual coordinate ascent (exact in one step for a
single constraint), with an exact polish on the candidate active sets where it converges
slowly (nearly parallel or opposed constraints); :func:`solve_relaxed` is the relaxed
problem for a set with no solution, every constraint relaxed in proportion to its share by
the smallest affordable slack. Work per call is bounded (sweeps, candidate subsets), since
the filter runs every control tick. A handful of constraints: numpy's call overhead would
dominate, so everything is in floats.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

__all__ = ["max_violation", "solve_halfspaces", "solve_relaxed", "solve_small"]

Vec = Sequence[float]


def solve_halfspaces(u_nom: Vec, normals: Sequence[Vec], bounds: Sequence[float],
                     sweeps: int = 60, tol: float = 1e-7) -> tuple[list[float], list[float]]:
    """Hildreth's method: argmin |u - u_nom|^2 subject to -n_k . u <= c_k (unit n_k).
    Returns (u, multipliers). Exact for one constraint; for several it sweeps until no
    constraint is violated by more than ``tol``, or ``sweeps`` runs out: then the active
    set it found is solved exactly (:func:`_polish`); an infeasible set ends at Hildreth's
    compromise (:func:`filter_accel` then solves the relaxed problem)."""
    lam = [0.0] * len(bounds)
    d = len(u_nom)
    sweep = _SWEEPS.get(d, _sweep_any)
    u = [float(a) for a in u_nom]
    for _ in range(sweeps):
        # the largest multiplier change of the sweep: a shrinking multiplier moves u too,
        # so converged means nothing moved (a violated constraint always moves)
        if sweep(u, lam, normals, bounds) <= tol:
            return u, lam
    exact = _polish(u_nom, normals, bounds, lam, tol)
    return exact if exact is not None else (u, lam)


def _sweep_any(u: list[float], lam: list[float], normals: Sequence[Vec],
               bounds: Sequence[float]) -> float:
    """One Hildreth sweep in place; returns the largest |multiplier change|."""
    d = len(u)
    worst = 0.0
    for k, (nk, ck) in enumerate(zip(normals, bounds, strict=True)):
        lk = lam[k]
        new = lk - sum(nk[i] * u[i] for i in range(d)) - ck
        if new < 0.0:
            new = 0.0
        step = new - lk
        if step != 0.0:
            lam[k] = new
            for i in range(d):
                u[i] += step * nk[i]
            worst = max(worst, abs(step))
    return worst


def _sweep2(u: list[float], lam: list[float], normals: Sequence[Vec],
            bounds: Sequence[float]) -> float:
    """:func:`_sweep_any` unrolled for d = 2 (the hot loop of a crowd)."""
    x, y = u
    worst = 0.0
    for k in range(len(bounds)):
        n0, n1 = normals[k]
        lk = lam[k]
        new = lk - n0 * x - n1 * y - bounds[k]
        if new < 0.0:
            new = 0.0
        step = new - lk
        if step != 0.0:
            lam[k] = new
            x += step * n0
            y += step * n1
            if step < 0.0:
                step = -step
            if step > worst:
                worst = step
    u[0], u[1] = x, y
    return worst


def _sweep3(u: list[float], lam: list[float], normals: Sequence[Vec],
            bounds: Sequence[float]) -> float:
    """:func:`_sweep_any` unrolled for d = 3 (3-D, or the relaxed 2-D problem)."""
    x, y, z = u
    worst = 0.0
    for k in range(len(bounds)):
        n0, n1, n2 = normals[k]
        lk = lam[k]
        new = lk - n0 * x - n1 * y - n2 * z - bounds[k]
        if new < 0.0:
            new = 0.0
        step = new - lk
        if step != 0.0:
            lam[k] = new
            x += step * n0
            y += step * n1
            z += step * n2
            if step < 0.0:
                step = -step
            if step > worst:
                worst = step
    u[0], u[1], u[2] = x, y, z
    return worst


_SWEEPS = {2: _sweep2, 3: _sweep3}


def max_violation(u: Vec, normals: Sequence[Vec], bounds: Sequence[float]) -> float:
    """The largest -n_k . u - c_k (<= 0: every constraint kept)."""
    d = len(u)
    return max((-sum(nk[i] * u[i] for i in range(d)) - ck
                for nk, ck in zip(normals, bounds, strict=True)), default=0.0)


def solve_relaxed(u_nom: Vec, normals: Sequence[Vec], bounds: Sequence[float],
                  shares: Sequence[float] | None = None, slack_weight: float = 100.0
                  ) -> tuple[list[float], float]:
    """For a set with no solution (a crowd whose barriers conflict): argmin
    |u - u_nom|^2 + w s^2 subject to -n_k . u <= c_k + q_k s, s >= 0 — every constraint
    relaxed in proportion to its share q_k (default 1: all by the same amount) by the
    smallest affordable s (in m/s^2). Always feasible while some q_k > 0: solved by
    :func:`solve_halfspaces` over z = (u, sqrt(w) s). Returns (u, s)."""
    k = 1.0 / math.sqrt(slack_weight)
    q = [1.0] * len(bounds) if shares is None else list(shares)
    aug, cs = [], []
    for nk, ck, qk in zip(normals, bounds, q, strict=True):
        norm = math.sqrt(1.0 + (qk * k) ** 2)
        aug.append(tuple(a / norm for a in (*nk, qk * k)))
        cs.append(ck / norm)
    z, _ = solve_halfspaces((*u_nom, 0.0), aug, cs)
    return z[:-1], max(0.0, z[-1] * k)


def _polish(u_nom: Vec, normals: Sequence[Vec], bounds: Sequence[float], lam: Sequence[float],
            tol: float) -> tuple[list[float], list[float]] | None:
    """Hildreth converges slowly where constraints are nearly parallel or opposed. Then
    solve the projection exactly: onto the intersection of candidate planes (Gram systems
    of at most d x d), keeping the closest answer that satisfies every constraint; None
    when none does (an infeasible set)."""
    d = len(u_nom)
    u_h = [float(a) for a in u_nom]
    for k, x in enumerate(lam):
        for q in range(d):
            u_h[q] += x * normals[k][q]

    def violated(u: Sequence[float]) -> set[int]:
        return {k for k, (nk, ck) in enumerate(zip(normals, bounds, strict=True))
                if -sum(nk[q] * u[q] for q in range(d)) - ck > tol}

    # the projection lies on the planes of its active set; that set is among the
    # constraints Hildreth made active or left violated, or that u_nom violates; where
    # Hildreth stopped early it may not have reached a constraint of the set yet, so the
    # constraints that the tried projections break join the candidates for a second round
    cand = _distinct(normals, bounds,
                     {k for k, x in enumerate(lam) if x > 0.0} | violated(u_h) | violated(u_nom))
    for _ in range(2):
        if not cand or len(cand) > _POLISH_MAX:  # a bounded amount of work per tick
            return None
        best, broken = _best_projection(u_nom, normals, bounds, sorted(cand), tol)
        if best is not None or broken <= cand:
            break
        cand = _distinct(normals, bounds, cand | broken)
    return None if best is None else (best[1], best[2])


def _distinct(normals: Sequence[Vec], bounds: Sequence[float], cand: set[int]) -> set[int]:
    """``cand`` without the constraints another one of it makes redundant: the same normal
    and a bound no tighter (several neighbours at one point give identical constraints;
    five of them made the candidate set too large to polish, and the filter fell back to
    the relaxed answer, breaking a barrier it could keep by 0.018 m/s^2)."""
    out: set[int] = set()
    for k in sorted(cand, key=lambda i: bounds[i]):  # tightest first
        nk = normals[k]
        if not any(all(abs(a - b) <= 1e-12 for a, b in zip(nk, normals[j], strict=True))
                   for j in out):
            out.add(k)
    return out


def _best_projection(u_nom: Vec, normals: Sequence[Vec], bounds: Sequence[float],
                     cand: Sequence[int], tol: float
                     ) -> tuple[tuple[float, list[float], list[float]] | None, set[int]]:
    """The closest of the projections of ``u_nom`` onto the intersections of at most d of
    the ``cand`` planes that keeps every constraint (squared distance, u, multipliers), or
    None; and the constraints that the rejected projections broke."""
    d = len(u_nom)
    best: tuple[float, list[float], list[float]] | None = None
    broken: set[int] = set()
    for sub in (c for m in range(1, min(d, len(cand)) + 1)
                for c in itertools.combinations(cand, m)):
        g = [[sum(normals[i][q] * normals[j][q] for q in range(d)) for j in sub] for i in sub]
        rhs = [-sum(normals[i][q] * u_nom[q] for q in range(d)) - bounds[i] for i in sub]
        sol = solve_small(g, rhs)
        if sol is None:
            continue
        u = [float(a) for a in u_nom]
        for k, x in zip(sub, sol, strict=True):
            for q in range(d):
                u[q] += x * normals[k][q]
        bad = {k for k, (nk, ck) in enumerate(zip(normals, bounds, strict=True))
               if -sum(nk[q] * u[q] for q in range(d)) - ck > tol}
        if bad:
            broken |= bad
            continue
        dist = sum((a - b) ** 2 for a, b in zip(u, u_nom, strict=True))
        if best is None or dist < best[0]:
            out = [0.0] * len(bounds)
            for k, x in zip(sub, sol, strict=True):
                out[k] = max(x, 0.0)
            best = (dist, u, out)
    return best, broken


_POLISH_MAX = 6  # candidates: at most 41 subsets in 3-D, 56 in the relaxed 4-D problem


def solve_small(a: list[list[float]], b: list[float]) -> list[float] | None:
    """Gaussian elimination with partial pivoting; None when (nearly) singular."""
    m = len(b)
    rows = [list(r) + [b[i]] for i, r in enumerate(a)]
    for col in range(m):
        piv = max(range(col, m), key=lambda r: abs(rows[r][col]))
        if abs(rows[piv][col]) < 1e-12:
            return None
        rows[col], rows[piv] = rows[piv], rows[col]
        for r in range(col + 1, m):
            f = rows[r][col] / rows[col][col]
            for q in range(col, m + 1):
                rows[r][q] -= f * rows[col][q]
    x = [0.0] * m
    for r in range(m - 1, -1, -1):
        x[r] = (rows[r][m] - sum(rows[r][q] * x[q] for q in range(r + 1, m))) / rows[r][r]
    return x
