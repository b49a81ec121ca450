"""Scenario generator for N agents: ``goalswap scenario grid|sphere|antipodal --n N > f.toml``.

Goals: ``grid`` is a cubic (3-D) or square (2-D) lattice with spacing ``--spacing``; ``sphere``
a Fibonacci sphere (3-D) or circle (2-D) whose radius gives neighbouring goals about
``--spacing`` apart. The control graph over the slots is the minimum spanning tree of the
goals plus each goal's nearest neighbours (``--k``), so it is connected and local; the slot
nearest the formation centre is leader-linked, and more spread-out slots (at least
``--leader-links``) until the estimator has a 3x margin on its stability bound.
Initial positions are a seeded uniform box around the formation, on the ground (z = 0) for
quadrotors. The communication range defaults to 2.5 spacings (enough for Assumption 6 to
hold for neighbouring pairs of the lattice) or the diagonal of the initial box when that is
longer, so that no control edge starts out of range (the paper assumes the control graph
is a subgraph of the communication graph); with a shorter ``--comm-range`` the generator
names, on stderr, the control edges that start out of range for the seed's draw. The
default holds at large N too (docs/scenario-format.md: a sparse R makes Assumption 6 refuse
the giant cycle of the t = 0 assignment; the auction is made local instead). The
estimator starts at the leader's t = 0 state (known from the mission plan), and the
assignment is left to the project's default policy.

``antipodal`` is the classic collision-avoidance test: N goals on a circle (2-D, or a
horizontal circle at altitude in 3-D), each follower starting on the goal opposite its own,
at rest, assignment off and the leader still — without a safety filter every path goes
through the centre at the same moment.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from gscommon.scenario import smallest_graph_eigenvalue
from gscommon.scenario_checks import out_of_range_edges, range_warning
from gscommon.validate import MAX_AGENTS, MAX_SEED, OneLineParser, count, duration_s, number

__all__ = ["antipodal", "generate", "main", "out_of_range_edges"]


MIN_GOAL_ALTITUDE_M = 2.0
_LENGTH = number(0.0, 1e4, lo_open=True, unit="m", what="a length")


def _grid(n: int, dim: int, spacing: float) -> np.ndarray:
    side = math.ceil(n ** (1.0 / dim) - 1e-9)
    axes = [np.arange(side) for _ in range(dim)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)[:n]
    pts = pts * spacing
    return pts - pts.mean(axis=0)


def _sphere(n: int, dim: int, spacing: float) -> np.ndarray:
    if dim == 2:
        radius = max(spacing, n * spacing / (2 * math.pi))
        ang = 2 * math.pi * np.arange(n) / n
        return radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    radius = max(spacing, spacing * math.sqrt(n / (4 * math.pi)) * 1.1)
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = math.pi * (3 - math.sqrt(5)) * i
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def slot_graph(goals: np.ndarray, k: int) -> list[tuple[int, int]]:
    """Each goal's k nearest neighbours, plus the minimum spanning tree of all goals when
    that kNN graph is not connected; 1-based slot pairs."""
    n = goals.shape[0]
    if n == 1:
        return []
    _, idx = cKDTree(goals).query(goals, k=min(k + 1, n))
    edges = {(min(i, int(j)), max(i, int(j))) for i in range(n) for j in idx[i][1:]}
    rows, cols = np.array(sorted(edges)).T
    knn = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    if connected_components(knn, directed=False)[0] > 1:
        full = np.linalg.norm(goals[:, None] - goals[None], axis=-1)
        mst = minimum_spanning_tree(full).tocoo()
        edges |= {(min(int(a), int(b)), max(int(a), int(b)))
                  for a, b in zip(mst.row, mst.col, strict=True)}
    return sorted((a + 1, b + 1) for a, b in edges)


def _farthest_points(goals: np.ndarray, count: int) -> list[int]:
    """``count`` slot indices spread over the formation, starting at the centre-most goal."""
    first = int(np.argmin(np.linalg.norm(goals - goals.mean(axis=0), axis=1)))
    chosen = [first]
    dist = np.linalg.norm(goals - goals[first], axis=1)
    while len(chosen) < min(count, goals.shape[0]):
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(goals - goals[k], axis=1))
    return chosen


def leader_links_for(goals: np.ndarray, edges: list[tuple[int, int]], minimum: int,
                     gamma: tuple[float, float, float], margin: float = 3.0) -> list[int]:
    """Leader-linked slots (1-based): at least ``minimum``, doubled until the estimator of
    eq. (2) has ``margin`` times the Routh-Hurwitz bound mu_min > g1 / (g2 g3) — large
    formations need many leader links with the paper's gains (docs/paper-notes.md)."""
    n = goals.shape[0]
    need = margin * gamma[0] / (gamma[1] * gamma[2])
    count = minimum
    while True:
        linked = [k + 1 for k in _farthest_points(goals, count)]
        if count >= n or smallest_graph_eigenvalue(n, edges, linked) >= need:
            return sorted(linked)
        count = min(n, 2 * count)


def generate(kind: str, n: int, dim: int = 3, spacing: float = 2.0, k: int = 3,
             seed: int = 0, model: str = "double_integrator", leader_links: int = 1,
             duration_s: float = 10.0, comm_range_m: float | None = None,
             gamma: tuple[float, float, float] = (100.0, 100.0, 20.0)) -> str:
    """TOML text of a generated scenario (validated by the caller with parse_scenario)."""
    if n < 1:
        raise ValueError(f"--n must be >= 1, found {n}")
    if kind not in ("grid", "sphere"):
        raise ValueError(f"kind must be grid or sphere, found {kind!r}")
    goals = _grid(n, dim, spacing) if kind == "grid" else _sphere(n, dim, spacing)
    edges = slot_graph(goals, k)
    linked = leader_links_for(goals, edges, max(1, leader_links), gamma)
    extent = np.ptp(goals, axis=0) + spacing
    lo = -0.5 * extent
    hi = 0.5 * extent
    leader_offset = np.zeros(dim)
    if dim == 3:
        # vehicles live above the ground (the plant, like PX4, cannot go below z = 0): the
        # leader flies high enough that the lowest goal is MIN_GOAL_ALTITUDE_M up, and
        # double integrators start around the formation's altitude
        leader_offset[2] = MIN_GOAL_ALTITUDE_M - float(goals[:, 2].min())
        lo[2] = max(0.0, lo[2] + leader_offset[2])
        hi[2] = hi[2] + leader_offset[2]
    if model == "quadrotor":
        lo = np.append(lo[:2], 0.0)
        hi = np.append(hi[:2], 0.0)
    box_diagonal = float(np.linalg.norm(hi - lo))
    rng_r = comm_range_m if comm_range_m is not None else round(
        max(2.5 * spacing, math.ceil(box_diagonal * 100) / 100), 4)
    fmt = lambda a: "[" + ", ".join(f"{x:.4f}" for x in a) + "]"  # noqa: E731
    lines = [
        f"# Generated by: goalswap scenario {kind} --n {n} --dim {dim} --spacing {spacing} "
        f"--k {k} --seed {seed} --model {model}",
        f'name = "{kind}{n}"',
        f'description = "{kind} of {n} goals, spacing {spacing} m, generated"',
        f"dim = {dim}", f"seed = {seed}", f"duration_s = {duration_s}", "",
        "[slots]", "goals = [", *(f"  {fmt(g)}," for g in goals), "]", "",
        "[graph]", "edges = [" + ", ".join(f"[{a}, {b}]" for a, b in edges) + "]",
        f"leader_linked = {linked}", "",
        "[leader]", f"offset = {fmt(leader_offset)}", f"rate = {fmt([0.2] + [0.0] * (dim - 1))}",
        "",
        "[control]", "k1 = 0.5", "k2 = 1.0", f"gamma = {list(gamma)}",
        'estimator_init = "leader"', "",
        "[assignment]", f"comm_range_m = {rng_r}", "",
        "[initial]", f"position_low = {fmt(lo)}", f"position_high = {fmt(hi)}", "",
        "[plant]", f'model = "{model}"', "",
    ]
    return "\n".join(lines)


def antipodal(n: int, dim: int = 2, spacing: float = 2.0, model: str = "double_integrator",
              duration_s: float = 15.0, max_accel_m_s2: float = 5.0) -> str:
    """TOML text of the antipodal crossing: goals on a circle whose neighbouring goals are
    ``spacing`` apart (at least 1 m radius), follower i starts at the goal opposite slot i.
    Every slot is leader-linked (the leader is still; the estimator plays no part), the
    control graph is the ring, R covers the whole circle, and the gains k1 = 1, k2 = 2
    converge within a few seconds once the crossing is resolved."""
    if n < 2:
        raise ValueError(f"--n must be >= 2 for a crossing, found {n}")
    if model == "quadrotor" and dim != 3:
        raise ValueError("--model quadrotor needs --dim 3")
    radius = max(1.0, spacing / (2.0 * math.sin(math.pi / n)))
    ang = 2 * math.pi * np.arange(n) / n
    ring = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    alt = 10.0 if dim == 3 else 0.0
    goals = ring if dim == 2 else np.column_stack([ring, np.zeros(n)])
    start = -goals
    if dim == 3:
        start[:, 2] = alt
    edges = [(k + 1, (k + 1) % n + 1) for k in range(n)] if n > 2 else [(1, 2)]
    fmt = lambda a: "[" + ", ".join(f"{x:.4f}" for x in a) + "]"  # noqa: E731
    offset = [0.0] * dim
    if dim == 3:
        offset[2] = alt
    lines = [
        f"# Generated by: goalswap scenario antipodal --n {n} --dim {dim} --spacing {spacing} "
        f"--model {model} --duration {duration_s}",
        "# Each follower starts on the goal opposite its own: every path crosses the centre.",
        f'name = "antipodal{n}"',
        f'description = "antipodal crossing of {n} followers on a {radius:.3g} m circle"',
        f"dim = {dim}", "seed = 0", f"duration_s = {duration_s}", "",
        "[slots]", "goals = [", *(f"  {fmt(g)}," for g in goals), "]", "",
        "[graph]", "edges = [" + ", ".join(f"[{a}, {b}]" for a, b in edges) + "]",
        f"leader_linked = {list(range(1, n + 1))}", "",
        "[leader]", f"offset = {fmt(offset)}", "",
        "[control]", "k1 = 1.0", "k2 = 2.0", "gamma = [100.0, 100.0, 20.0]",
        'estimator_init = "leader"', "",
        "[assignment]", "enabled = false", "period_s = 0.1",
        f"comm_range_m = {2.0 * radius + spacing:.4f}", "",
        "[initial]", "positions = [", *(f"  {fmt(q)}," for q in start), "]",
        f"velocities = {[[0.0] * dim for _ in range(n)]}", "",
        "[plant]", f'model = "{model}"', f"max_accel_m_s2 = {max_accel_m_s2}", "",
        "[safety]", "# a 0.2 m class vehicle: 0.4 m minimum separation (4 radii)",
        "vehicle_radius_m = 0.1", "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="goalswap scenario", description=__doc__.split("\n")[0])
    ap.add_argument("kind", choices=("grid", "sphere", "antipodal"))
    ap.add_argument("--n", type=count(1, MAX_AGENTS, "a number of followers"), required=True,
                    help=f"number of followers (1..{MAX_AGENTS})")
    ap.add_argument("--dim", type=int, default=3, choices=(2, 3),
                    help="dimension (default 3; antipodal 2)")
    ap.add_argument("--spacing", type=_LENGTH, default=2.0, help="goal spacing [m] (default 2)")
    ap.add_argument("--k", type=count(1, 64, "a neighbour count"), default=3,
                    help="nearest neighbours per slot in the control graph (default 3)")
    ap.add_argument("--seed", type=count(0, MAX_SEED, "a seed"), default=0,
                    help="seed of the random initial positions (default 0)")
    ap.add_argument("--model", choices=("double_integrator", "quadrotor"),
                    default="double_integrator",
                    help="plant model (default double_integrator; quadrotor needs --dim 3)")
    ap.add_argument("--leader-links", type=count(1, MAX_AGENTS, "a number of slots"), default=1,
                    help="at least this many leader-linked slots (default 1; more are added "
                         "until the estimator is stable with a 3x margin)")
    ap.add_argument("--duration", type=duration_s(), default=None,
                    help="seconds (default 10; antipodal 15)")
    ap.add_argument("--comm-range", type=_LENGTH, default=None,
                    help="communication range R [m] (default: the larger of 2.5 spacings "
                         "and the initial box's diagonal)")
    args = ap.parse_args(argv)
    if args.model == "quadrotor" and args.dim != 3:
        ap.error("--model quadrotor needs --dim 3")
    from gscommon.scenario import parse_scenario

    try:
        if args.kind == "antipodal":
            dim = args.dim if "--dim" in (argv or sys.argv) else 2
            text = antipodal(args.n, dim, args.spacing, args.model,
                             15.0 if args.duration is None else args.duration)
        else:
            text = generate(args.kind, args.n, args.dim, args.spacing, args.k, args.seed,
                            args.model, args.leader_links,
                            10.0 if args.duration is None else args.duration,
                            args.comm_range)
    except ValueError as exc:
        ap.error(str(exc))
    sc = parse_scenario(text, source="<generated>")  # never emit a file we would reject
    if args.kind != "antipodal" and (warning := range_warning(sc)) is not None:
        print(f"goalswap scenario: {warning}", file=sys.stderr)
    sys.stdout.write(text)
    return 0
