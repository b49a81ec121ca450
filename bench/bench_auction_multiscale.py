"""A multiscale auction against the project's: does it make the mission-start assignment's
message cost per agent independent of N? (issue 13's last open target)

A SIMULATION of the message exchange on the t = 0 costs of ``goalswap scenario grid|sphere
--n N`` (seed 0, the ``cost_to_go`` criterion, estimates at the leader; the generated
formations' R is the initial box's diagonal, so the communication graph is complete and a
broadcast reaches everyone in one round). Every message is counted per agent: sent (mean,
max) and received (mean, max).

``project``: agent/core/auction.py ``distributed_auction`` itself (global eps-scaling, relays
suppressed: one broadcast per bid on these formations), run for its totals, and the same
synchronous rounds replayed here (``jacobi``) for the per-agent distribution; the replay's
totals are checked against the project's (bids and rounds must agree, else the bench fails).

``multiscale`` (this bench's variant; Bertsekas' auction with similar objects on a cell tree,
in the spirit of the multiscale transport solvers of Merigot and Schmitzer):

* Cells. Level 0 is the agents and goals themselves. Level k >= 1 cuts space into cubes of
  side h_k = 2^(k-1) h_1 (h_1 = ``--cell`` goal spacings); an agent cell is the agents in a
  cube, a goal cell the goals in it. The top level K is the first with at most
  ``--top-cells`` agent cells.
* Representatives. Each agent cell of level k >= 1 has one representative, a member that
  is not yet the representative of another level where one exists (the member nearest the
  cell's centroid among those), so no agent carries more than one level's work.
* Up (aggregation). Every agent sends its (p, v) to its level-1 representative; each
  level-k representative sends its cell's (count, sum p, sum v) to its level-(k + 1)
  representative: one message each (none to itself).
* A level's auction. Level k's costs are the cost of the cell centroids (agent cell mean
  state, goal cell mean position): for the quadratic cost_to_go the block mean differs
  from that only by a term per agent cell and one per goal cell, which does not change
  the optimal transport plan. All members of an agent cell are interchangeable units; the
  representative bids for all its free units at once (similar objects: its units take
  distinct goals in one message, each seeing the prices its earlier units raised), so it
  sends one broadcast per round in which it has a free unit. Prices are per goal at
  every level (a goal cell's goals are similar objects and end within eps of each other).
  Synchronous rounds across representatives (a goal goes to its highest bid; ties to
  the higher unit index), as in the project's auction on a complete graph.
* Down (refinement). A level's final prices seed the next level's; its claims are split
  among the child cells by the parent representative (an assignment of the parent's
  claimed goals to its units on the finer level's costs) and sent to each child
  representative in one message. A unit keeps its claim when it is eps-complementary slack
  under the finer costs and eps; only the others bid. Level k's eps is the top level's
  (spread / 4) divided by ``--level-factor`` per level; level 0 then continues with the
  project's eps-scaling (/5 per phase, claims that stay eps-CS kept) down to the project's
  final eps, 1e-4 spread / n, so the result carries the same n eps guarantee.

Received. Every broadcast is heard by every agent (complete graph); what is counted as
received is what an agent must process: a bid on a goal among those it tracks (its
``--track`` cheapest goals at level 0, its cell's ``--track`` cheapest goal cells at a coarse
level), and every tree message addressed to it. ``outside`` counts bids on a goal outside
the bidder's own tracked set (0 means the tracked sets were enough).

``budget B`` (``--budget``): the second candidate, a bid budget per agent, then completion
and bounded pairwise exchanges (``budgeted``). ``--sensitivity``: what one fine phase costs
from the optimal prices with a given error (``sensitivity``): why no coarse-to-fine seed is
enough on these formations. ``--near A``: agents that start within A spacings of a goal
instead (the optimum's displacement bounded whatever N). docs/paper-notes.md ("A
multiscale auction and a bid budget") has the measured tables.

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_auction_multiscale.py \
        --budget 10 15 --repair-rounds 30 --verbose
    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_auction_multiscale.py \
        --sensitivity 0 0.1 0.3 1
    .venv/bin/python bench/bench_auction_multiscale.py --sizes 25 100 --kinds grid
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.core import auction as A  # noqa: E402
from agent.core.assignment import comm_adjacency  # noqa: E402
from agent.core.auction import assignment_costs, mission_candidates  # noqa: E402
from ground.scenario_gen import generate  # noqa: E402
from ground.sim.engine import LockstepSim, SimConfig  # noqa: E402
from gscommon.scenario import parse_scenario  # noqa: E402

SCALE = 5.0  # the project's eps-scaling factor
REL_TOL = 1e-4  # the project's final eps: REL_TOL * spread / n


@dataclass
class Instance:
    """The t = 0 assignment problem of a generated formation. p, v: (n, d) [m], [m/s];
    est: (n, 3, d) the leader's state; goals: (n, d) [m]; cost: (n, n) cost_to_go."""

    p: np.ndarray
    v: np.ndarray
    est: np.ndarray
    goals: np.ndarray
    k1: float
    k2: float
    cost: np.ndarray
    comm: np.ndarray

    def block_cost(self, acell: np.ndarray, gcell: np.ndarray) -> np.ndarray:
        """(n, n) the cost of agent i's cell centroid state to goal g's cell centroid."""
        pa, va = _cell_means(self.p, acell), _cell_means(self.v, acell)
        gg = _cell_means(self.goals, gcell)
        na, ng = pa.shape[0], gg.shape[0]
        m = max(na, ng)
        # assignment_costs wants square (n, d) inputs: pad, then cut
        pad = lambda a: np.vstack([a, np.repeat(a[-1:], m - a.shape[0], axis=0)])  # noqa: E731
        est = np.broadcast_to(self.est[:1], (m, 3, self.p.shape[1])).copy()
        cc = assignment_costs(pad(pa), pad(va), est, pad(gg), self.k1, self.k2, "cost_to_go")
        out: np.ndarray = cc[:na, :ng][acell][:, gcell]
        return out


def _cell_means(x: np.ndarray, cell: np.ndarray) -> np.ndarray:
    cnt = np.bincount(cell)
    out = np.zeros((cnt.size, x.shape[1]))
    np.add.at(out, cell, x)
    return out / np.maximum(cnt, 1)[:, None]


def load(kind: str, n: int, near: float | None = None) -> Instance:
    """The t = 0 problem of ``goalswap scenario KIND --n N`` (seed 0); with ``near``, the
    agents start instead at rest within +-near goal spacings (per axis, uniform) of a
    random permutation of the goals, so the optimum's displacement does not grow with N,
    and the communication graph is taken complete as on the generated formations."""
    sc = parse_scenario(generate(kind, n), source=f"<{kind}{n}>")
    p, v = sc.initial_state(0)
    if near is not None:
        g = np.asarray(sc.goals, dtype=float)
        d = np.linalg.norm(g[:, None] - g[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        sp = float(np.median(d.min(axis=1)))
        rng = np.random.default_rng(0)
        p = g[rng.permutation(n)] + rng.uniform(-near * sp, near * sp, g.shape)
        v = np.zeros_like(p)
    lead = LockstepSim(sc, SimConfig(seed=0), "t0").leader.stacked(0.0)
    est = np.broadcast_to(lead[None], (n, 3, sc.dim)).copy()
    goals = np.asarray(sc.goals, dtype=float)
    cost = assignment_costs(p, v, est, goals, sc.control.k1, sc.control.k2, "cost_to_go")
    return Instance(np.asarray(p, float), np.asarray(v, float), est, goals, sc.control.k1,
                    sc.control.k2, cost,
                    comm_adjacency(p, sc.assignment.comm_range_m) if near is None
                    else np.ones((n, n), dtype=bool))


@dataclass
class Counters:
    """Per agent: messages sent and received, entries sent, unit bids; totals of rounds."""

    n: int
    sent: np.ndarray = field(init=False)
    recv: np.ndarray = field(init=False)
    entries: np.ndarray = field(init=False)
    rounds: int = 0
    outside: int = 0

    def __post_init__(self) -> None:
        self.sent = np.zeros(self.n, dtype=np.int64)
        self.recv = np.zeros(self.n, dtype=np.int64)
        self.entries = np.zeros(self.n, dtype=np.int64)

    def unicast(self, src: int, dst: int, entries: int = 1) -> None:
        if src != dst:
            self.sent[src] += 1
            self.recv[dst] += 1
            self.entries[src] += entries


def jacobi(cost: np.ndarray, price: np.ndarray, mine: np.ndarray, eps: float | np.ndarray,
           group: np.ndarray, rep: np.ndarray, track: np.ndarray, ctr: Counters,
           max_rounds: int = 100_000, budget: np.ndarray | None = None,
           ) -> tuple[np.ndarray, np.ndarray]:
    """Synchronous auction rounds until every unit holds a goal (Bertsekas' bid: the best
    goal's price rises by best - second best + eps).

    cost: (n, n) unit x goal; price: (n,) per goal; mine: (n,) goal held (-1 free).
    group: (n,) the unit's cell; its representative rep[group] bids for all its free units
    in one broadcast, units in index order, each on the prices its earlier units raised
    (similar objects). track: (n, n) bool, the goals a unit's representative processes bids
    on (received counts). budget: (n,) bids a unit has left (None: no limit), decremented
    here; a free unit without budget no longer bids (the rounds end when every unit holds a
    goal or has none left). Returns (mine, price); counts into ctr."""
    n = cost.shape[0]
    price, mine = price.copy(), mine.copy()
    owner = np.full(n, -1, dtype=np.intp)
    owner[mine[mine >= 0]] = np.flatnonzero(mine >= 0)
    ben = -cost
    trk_rep = np.zeros((n, n), dtype=bool)  # the goals each representative tracks
    np.logical_or.at(trk_rep, rep[group], track)
    while True:
        free = np.flatnonzero((mine < 0) if budget is None else (mine < 0) & (budget > 0))
        if free.size == 0:
            return mine, price
        if budget is not None:
            budget[free] -= 1
        if ctr.rounds >= max_rounds:
            raise RuntimeError("jacobi: no convergence")
        ctr.rounds += 1
        # the t-th free unit of every group bids at step t on its group's local prices
        g_of = group[free]
        order = np.lexsort((free, g_of))
        free, g_of = free[order], g_of[order]
        start = np.flatnonzero(np.append(True, g_of[1:] != g_of[:-1]))
        rank = np.arange(free.size) - np.repeat(start, np.diff(np.append(start, free.size)))
        local: dict[int, dict[int, float]] = {}
        bid_goal = np.empty(free.size, dtype=np.intp)
        bid_val = np.empty(free.size)
        for t in range(int(rank.max()) + 1):
            sel = np.flatnonzero(rank == t)
            units = free[sel]
            seen = np.repeat(price[None, :], units.size, axis=0)
            for r, gi in enumerate(g_of[sel]):
                for gk, pk in local.get(int(gi), {}).items():
                    seen[r, gk] = pk
            val = ben[units] - seen
            rows = np.arange(units.size)
            j = np.argmax(val, axis=1)
            best = val[rows, j]
            val[rows, j] = -np.inf
            # the price the unit saw plus the increment best - second + eps (the project's
            # float order, so the replay of its auction is exact)
            b = seen[rows, j] + (best - val.max(axis=1) + (eps if np.ndim(eps) == 0
                                                             else eps[units]))
            bid_goal[sel], bid_val[sel] = j, b
            for r, gi in enumerate(g_of[sel]):
                local.setdefault(int(gi), {})[int(j[r])] = float(b[r])
        # messages: one broadcast per group that bid; received by every representative
        # tracking a goal in it (its own units' tracked sets)
        reps = rep[np.unique(g_of)]
        ctr.sent[reps] += 1
        np.add.at(ctr.entries, rep[g_of], 1)
        ctr.outside += int(np.count_nonzero(~track[free, bid_goal]))
        _count_received(trk_rep, rep[g_of], bid_goal, ctr)
        # a goal goes to its highest bid, ties to the higher unit index
        o = np.lexsort((free, bid_val, bid_goal))
        jg, bv, un = bid_goal[o], bid_val[o], free[o]
        last = np.append(jg[1:] != jg[:-1], True)
        for gk, bk, ui in zip(jg[last], bv[last], un[last], strict=True):
            if owner[gk] >= 0:
                mine[owner[gk]] = -1
            owner[gk], mine[ui], price[gk] = ui, gk, bk
        mine[np.setdiff1d(free, un[last])] = -1


def replay_agrees(inst: Instance) -> bool:
    """``jacobi`` with groups of one, the project's eps-scaling, against
    ``distributed_auction`` (global) on the same costs: the same bids and assignment (on a
    complete graph the two are the same synchronous auction)."""
    cost, n = inst.cost, inst.cost.shape[0]
    idx = np.arange(n)
    ctr = Counters(n)
    spread = float(cost.max() - cost.min())
    eps, eps_f = spread / 4.0, max(REL_TOL * spread / n, 1e-300)
    price, mine = np.zeros(n), np.full(n, -1, dtype=np.intp)
    while True:
        mine, price = jacobi(cost, price, mine, eps, idx, idx, cheapest(cost, 2), ctr)
        if eps <= eps_f:
            break
        eps = max(eps / SCALE, eps_f)
        mine = np.full(n, -1, dtype=np.intp)
    res = A.distributed_auction(cost, inst.comm, rel_tol=REL_TOL)
    return int(ctr.entries.sum()) == res.bids and bool(np.array_equal(mine, res.slot_of))


def _count_received(trk_rep: np.ndarray, sender: np.ndarray, goal: np.ndarray,
                    ctr: Counters) -> None:
    """Agent a receives sender s's broadcast when a tracks a goal bid on in it."""
    senders, which = np.unique(sender, return_inverse=True)
    onehot = np.zeros((goal.size, senders.size))
    onehot[np.arange(goal.size), which.ravel()] = 1.0
    heard = (trk_rep[:, goal].astype(float) @ onehot) > 0
    heard[senders, np.arange(senders.size)] = False
    ctr.recv += heard.sum(axis=1)


def cheapest(cost: np.ndarray, m: int) -> np.ndarray:
    n = cost.shape[0]
    out = np.zeros((n, n), dtype=bool)
    out[np.arange(n)[:, None], np.argsort(cost, axis=1, kind="stable")[:, :m]] = True
    return out


def project(inst: Instance, track_m: int) -> tuple[np.ndarray, Counters, dict[str, object]]:
    """The project's mission-start auction as the engine runs it (``distributed_auction``
    with ``mission_candidates(n)``: global below 200 agents, local with 16 candidates from
    200), its bids recorded per agent. With relays suppressed on a complete graph an agent
    broadcasts once per bid (checked against the auction's own broadcast count)."""
    cost, n = inst.cost, inst.cost.shape[0]
    ctr = Counters(n)
    track = cheapest(cost, track_m)
    orig = A._Auction.bid

    def bid(self: A._Auction, eps: float) -> int:
        free = np.flatnonzero(self.mine < 0)
        out = orig(self, eps)
        if free.size:
            goal = self.mine[free]
            ctr.sent[free] += 1
            ctr.entries[free] += 1
            ctr.rounds += 1
            ctr.outside += int(np.count_nonzero(~track[free, goal]))
            # a bid is processed by every other agent tracking its goal
            hits = track[:, goal].astype(np.int64)
            hits[free, np.arange(free.size)] = 0
            ctr.recv += hits.sum(axis=1)
        return out

    A._Auction.bid = bid  # type: ignore[method-assign]
    note = ""
    try:
        res = A.distributed_auction(cost, inst.comm, rel_tol=REL_TOL,
                                    candidates=mission_candidates(n))
        if not res.converged and res.candidates:
            # the local auction cannot end here (no permutation of candidate pairs):
            # counted as the global auction instead, and said so
            note = f"local ({res.candidates}) infeasible, global counted"
            ctr.__post_init__()
            ctr.outside = 0
            res = A.distributed_auction(cost, inst.comm, rel_tol=REL_TOL)
    finally:
        A._Auction.bid = orig  # type: ignore[method-assign]
    if int(ctr.sent.sum()) != res.bids or res.broadcasts != res.bids or not res.converged:
        raise RuntimeError(f"project auction: bids {res.bids}, broadcasts {res.broadcasts}, "
                           f"recorded {int(ctr.sent.sum())}, converged {res.converged}")
    ctr.rounds = res.rounds
    return res.slot_of, ctr, {"rounds": res.rounds, "bids": res.bids,
                              "broadcasts": res.broadcasts, "candidates": res.candidates,
                              "note": note}


@dataclass
class Level:
    acell: np.ndarray  # (n,) agent -> its agent cell at this level
    gcell: np.ndarray  # (n,) goal -> its goal cell
    rep: np.ndarray  # (n_agent_cells,) agent cell -> representative agent


def hierarchy(inst: Instance, cell_spacings: float, top_cells: int) -> list[Level]:
    """Level 0 (individuals) and the cube levels 1..K (module doc, "Cells", "Representatives")."""
    n = inst.cost.shape[0]
    d = np.linalg.norm(inst.goals[:, None] - inst.goals[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    lo = np.minimum(inst.p.min(axis=0), inst.goals.min(axis=0))
    levels = [Level(np.arange(n), np.arange(n), np.arange(n))]
    role = np.zeros(n, dtype=np.int64)  # levels >= 1 an agent represents
    h = cell_spacings * spacing
    while True:
        ka = np.floor((inst.p - lo) / h).astype(np.int64)
        kg = np.floor((inst.goals - lo) / h).astype(np.int64)
        keys = np.vstack([ka, kg])
        _, inv = np.unique(keys, axis=0, return_inverse=True)
        inv = inv.ravel()
        ua, acell = np.unique(inv[:n], return_inverse=True)
        _, gcell = np.unique(inv[n:], return_inverse=True)
        acell, gcell = acell.ravel(), gcell.ravel()
        cen = _cell_means(inst.p, acell)
        rep = np.empty(ua.size, dtype=np.intp)
        for c in range(ua.size):
            mem = np.flatnonzero(acell == c)
            dist = np.linalg.norm(inst.p[mem] - cen[c], axis=1)
            pick = mem[np.lexsort((dist, role[mem]))[0]]
            rep[c] = pick
            role[pick] += 1
        levels.append(Level(acell, gcell, rep))
        if ua.size <= top_cells or h > 1e6:
            return levels
        h *= 2.0


def multiscale(inst: Instance, cell_spacings: float, top_cells: int, level_factor: float,
               track_m: int, l0_start: float, final_tol: float | None,
               extrapolate: bool = True) -> tuple[np.ndarray, Counters, list[str]]:
    """The multiscale auction of the module doc; returns the assignment, the counters and
    a line per level (cells, eps, rounds, unit bids)."""
    cost, n = inst.cost, inst.cost.shape[0]
    levels = hierarchy(inst, cell_spacings, top_cells)
    ctr = Counters(n)
    notes: list[str] = []
    # up: every agent to its level-1 representative, each level-k one to level k + 1's
    for k in range(1, len(levels)):
        below = levels[k - 1]
        lv = levels[k]
        for c in range(below.rep.size):
            src = int(below.rep[c])
            member = int(np.flatnonzero(below.acell == c)[0])
            ctr.unicast(src, int(lv.rep[lv.acell[member]]), 3)
    spread = float(cost.max() - cost.min())
    srt = np.sort(cost, axis=1)[:, :track_m]
    s_i = srt[:, -1] - srt[:, 0]  # agent i's local cost scale
    eps_f = (np.full(n, max(REL_TOL * spread / n, 1e-300)) if final_tol is None
             else np.maximum(final_tol * s_i, 1e-300))
    price = np.zeros(n)
    mine = np.full(n, -1, dtype=np.intp)
    idx = np.arange(n)
    top = len(levels) - 1
    c_prev = cost
    for k in range(top, -1, -1):
        lv = levels[k]
        ck = cost if k == 0 else inst.block_cost(lv.acell, lv.gcell)
        track = cheapest(cost, track_m) if k == 0 else _cell_track(ck, lv.gcell, track_m)
        if k < top and np.any(mine >= 0):
            if extrapolate:
                # refine each goal's price along its holder's cost: the coarse holder's
                # centroid state kept, the goal moved from its coarse cell's centroid to
                # its finer one (for a cost quadratic in the goal, the gradient of the
                # optimal price there; a term of the agent alone cancels)
                holder = np.empty(n, dtype=np.intp)
                holder[mine] = idx
                up = levels[k + 1]
                mixed = inst.block_cost(up.acell, lv.gcell)
                price = price - (mixed[holder, idx] - c_prev[holder, idx])
            mine = _split_claims(ck, mine, levels[k + 1], lv, ctr)
        r0, b0 = ctr.rounds, int(ctr.entries.sum())
        if k > 0:
            eps = np.full(n, spread / 4.0 / level_factor ** (top - k))
        else:
            eps = np.maximum(s_i / l0_start, eps_f)
        per: list[float] = []
        while True:
            mine = _keep_slack(ck, price, mine, eps)
            b1 = int(ctr.entries.sum())
            mine, price = jacobi(ck, price, mine, eps, lv.acell, lv.rep, track, ctr)
            per.append((int(ctr.entries.sum()) - b1) / n)
            if k > 0 or np.all(eps <= eps_f):
                break
            eps = np.maximum(eps / SCALE, eps_f)
        c_prev = ck
        notes.append(f"L{k}: {lv.rep.size} cells, {int(lv.gcell.max()) + 1} goal cells, "
                     f"eps/spread {float(np.median(eps)) / spread:.1e}, rounds "
                     f"{ctr.rounds - r0}, unit bids {int(ctr.entries.sum()) - b0}"
                     + ("" if k else "  per phase " + " ".join(f"{x:.2f}" for x in per)))
    return mine, ctr, notes


def _cell_track(ck: np.ndarray, gcell: np.ndarray, m: int) -> np.ndarray:
    """(n, n) bool: the goals of each unit's m cheapest goal cells."""
    gc_cost = np.full((ck.shape[0], int(gcell.max()) + 1), np.inf)
    gc_cost[:, gcell] = ck
    gc_rank = np.argsort(np.argsort(gc_cost, axis=1, kind="stable"), axis=1)
    out: np.ndarray = gc_rank[:, gcell] < m
    return out


def _keep_slack(ck: np.ndarray, price: np.ndarray, mine: np.ndarray,
                eps: np.ndarray) -> np.ndarray:
    """Claims that are eps-complementary slack under costs ck kept, the others cleared."""
    val = -ck - price[None, :]
    held = np.flatnonzero(mine >= 0)
    bad = val[held, mine[held]] < val[held].max(axis=1) - eps[held]
    out = mine.copy()
    out[held[bad]] = -1
    return out


def _split_claims(ck: np.ndarray, mine: np.ndarray, parent: Level, child: Level,
                  ctr: Counters) -> np.ndarray:
    """The parent representative hands its cell's claimed goals to its units on the finer
    costs (an assignment within the cell) and sends each child representative one
    message with its units' goals (module doc, "Down")."""
    from scipy.optimize import linear_sum_assignment

    out = np.full_like(mine, -1)
    for c in range(parent.rep.size):
        mem = np.flatnonzero(parent.acell == c)
        goals = mine[mem]
        goals = goals[goals >= 0]
        if goals.size:
            r, g = linear_sum_assignment(ck[np.ix_(mem, goals)])
            out[mem[r]] = goals[g]
        for cc in np.unique(child.acell[mem]):
            ctr.unicast(int(parent.rep[c]), int(child.rep[cc]),
                        1 + int(np.count_nonzero(child.acell[mem] == cc)))
    return out


def budgeted(inst: Instance, bids: int, repair_rounds: int, track_m: int,
             final_tol: float) -> tuple[np.ndarray, Counters, list[str]]:
    """The second candidate: every agent bids at most ``bids`` times, then the assignment is
    completed and repaired by bounded local exchanges, every message counted.

    * Auction: per-agent eps from s_i / 4 down to ``final_tol`` x s_i (/5 per phase, a fixed
      phase count whatever N; bench_auction_variants.py's ``local``), claims that stay
      eps-complementary slack kept across phases; an agent out of budget keeps what it
      holds and stops bidding (stranded if it is outbid).
    * Completion: every stranded agent claims the cheapest goal nobody holds (one
      broadcast; the holders are known from the bids it heard); a goal claimed by several
      goes to the one it costs least, the others try again next round.
    * Repair: up to ``repair_rounds`` rounds; in each, an agent sends one proposal to the
      holder of the goal among its tracked ones whose exchange gains most (gain > 1e-12
      of the cost), each receiver replies to every proposer (accept the best, refuse the
      others), and the accepted pairs that are disjoint commit, best gain first (the
      protocol's locks: an agent in one transaction refuses the others)."""
    cost, n = inst.cost, inst.cost.shape[0]
    ctr = Counters(n)
    track = cheapest(cost, track_m)
    idx = np.arange(n)
    srt = np.sort(cost, axis=1)[:, :track_m]
    s_i = srt[:, -1] - srt[:, 0]
    eps, eps_f = s_i / 4.0, final_tol * s_i
    price, mine = np.zeros(n), np.full(n, -1, dtype=np.intp)
    left = np.full(n, bids, dtype=np.int64)
    while True:
        mine = _keep_slack(cost, price, mine, eps)
        mine[(mine < 0) & (left == 0)] = -1
        mine, price = jacobi(cost, price, mine, eps, idx, idx, track, ctr, budget=left)
        if np.all(eps <= eps_f):
            break
        eps = np.maximum(eps / SCALE, eps_f)
        # an agent out of budget keeps its claim whatever the next eps
        keep = mine.copy()
        mine = _keep_slack(cost, price, mine, eps)
        mine[left == 0] = keep[left == 0]
    stranded0 = int(np.count_nonzero(mine < 0))
    mine = _complete(cost, mine, track, ctr)
    gain0 = float(cost[idx, mine].sum())
    mine, swaps = _repair(cost, mine, track, repair_rounds, ctr)
    return mine, ctr, [f"budget {bids}: stranded after the auction {stranded0}, "
                       f"repair swaps {swaps}, gap before repair "
                       f"{gain0 / float(cost[idx, mine].sum()) - 1.0:.1e} of the repaired"]


def sensitivity(inst: Instance, track_m: int, sigmas: list[float], final_tol: float,
                seed: int = 0) -> list[tuple[str, float, float, float, float]]:
    """What one auction phase (eps_i = final_tol x s_i, every agent free) costs when it
    starts from the optimal prices with an error of sigma x median(s_i): i.i.d. per goal
    ("iid") or a linear tilt across the formation ("tilt", 0 at its centre, +-sigma at its
    ends). The optimal prices: the project's eps-scaling run to its final eps (eps-CS with
    eps = 1e-4 spread / n). Returns (kind, sigma, bids per agent mean, max, gap)."""
    cost, n = inst.cost, inst.cost.shape[0]
    idx = np.arange(n)
    track = cheapest(cost, track_m)
    spread = float(cost.max() - cost.min())
    eps, eps_f = spread / 4.0, max(REL_TOL * spread / n, 1e-300)
    price, mine = np.zeros(n), np.full(n, -1, dtype=np.intp)
    while True:
        mine, price = jacobi(cost, price, mine, eps, idx, idx, track, Counters(n))
        if eps <= eps_f:
            break
        eps = max(eps / SCALE, eps_f)
        mine = np.full(n, -1, dtype=np.intp)
    opt = float(cost[idx, mine].sum())
    srt = np.sort(cost, axis=1)[:, :track_m]
    s_i = srt[:, -1] - srt[:, 0]
    s_med = float(np.median(s_i))
    rng = np.random.default_rng(seed)
    g = inst.goals - inst.goals.mean(axis=0)
    u = np.ones(g.shape[1]) / np.sqrt(g.shape[1])
    tilt = g @ u / np.max(np.abs(g @ u))
    out = []
    # the best seed a coarse level could hand down: the optimal prices themselves, averaged
    # over each level-1 / level-2 goal cell (piecewise constant)
    levels = hierarchy(inst, 2.0, 8)
    for lvl in (1, 2):
        if lvl >= len(levels):
            continue
        gc = levels[lvl].gcell
        avg = (np.bincount(gc, price) / np.bincount(gc))[gc]
        err = avg - price
        ctr = Counters(n)
        m2, _ = jacobi(cost, avg, np.full(n, -1, dtype=np.intp), final_tol * s_i, idx, idx,
                       track, ctr)
        out.append((f"cellavg L{lvl} (rms {float(np.std(err)) / s_med:.2f})", 0.0,
                    float(ctr.sent.mean()), float(ctr.sent.max()),
                    float(cost[idx, m2].sum()) / opt - 1.0))
    for kind in ("iid", "tilt"):
        for sg in sigmas:
            err = sg * s_med * (rng.standard_normal(n) if kind == "iid" else tilt)
            ctr = Counters(n)
            m2, _ = jacobi(cost, price + err, np.full(n, -1, dtype=np.intp), final_tol * s_i,
                           idx, idx, track, ctr)
            out.append((kind, sg, float(ctr.sent.mean()), float(ctr.sent.max()),
                        float(cost[idx, m2].sum()) / opt - 1.0))
    return out


def _complete(cost: np.ndarray, mine: np.ndarray, track: np.ndarray,
              ctr: Counters) -> np.ndarray:
    """budgeted()'s completion: stranded agents claim the cheapest goal nobody holds."""
    n = cost.shape[0]
    mine = mine.copy()
    while np.any(mine < 0):
        ctr.rounds += 1
        held = np.zeros(n, dtype=bool)
        held[mine[mine >= 0]] = True
        free = np.flatnonzero(mine < 0)
        want = np.argmin(np.where(held[None, :], np.inf, cost[free]), axis=1)
        ctr.sent[free] += 1
        ctr.entries[free] += 1
        ctr.recv += track[:, want].sum(axis=1)
        o = np.lexsort((cost[free, want], want))
        first = np.append(True, want[o][1:] != want[o][:-1])
        mine[free[o][first]] = want[o][first]
    return mine


def _repair(cost: np.ndarray, mine: np.ndarray, track: np.ndarray, rounds: int,
            ctr: Counters) -> tuple[np.ndarray, int]:
    """budgeted()'s bounded pairwise exchanges; returns the assignment and the swaps."""
    n = cost.shape[0]
    idx = np.arange(n)
    mine = mine.copy()
    total = float(cost[idx, mine].sum())
    swaps = 0
    for _ in range(rounds):
        ctr.rounds += 1
        owner = np.empty(n, dtype=np.intp)
        owner[mine] = idx
        cur = cost[idx, mine]
        # gain of i exchanging with the holder j of goal g: cur_i + cur_j - c[i,g] - c[j,a_i]
        j = owner[None, :].repeat(n, axis=0)
        gain = np.where(track, cur[:, None] + cur[j] - cost - cost[j, mine[:, None]], -np.inf)
        best_g = np.argmax(gain, axis=1)
        best = gain[idx, best_g]
        prop = np.flatnonzero(best > 1e-12 * max(total, 1e-300))
        if prop.size == 0:
            break
        to = owner[best_g[prop]]
        ctr.sent[prop] += 1  # the proposals
        np.add.at(ctr.recv, to, 1)
        np.add.at(ctr.sent, to, 1)  # a reply to every proposal
        np.add.at(ctr.recv, prop, 1)
        busy = np.zeros(n, dtype=bool)
        for q in np.argsort(-best[prop], kind="stable"):
            a, b = int(prop[q]), int(to[q])
            if busy[a] or busy[b]:  # a receiver accepts one; a locked agent refuses
                continue
            busy[a] = busy[b] = True
            mine[a], mine[b] = mine[b], mine[a]
            swaps += 1
    return mine, swaps


def fit(pts: list[tuple[int, float]]) -> float:
    return float(np.polyfit(np.log([q[0] for q in pts]), np.log([q[1] for q in pts]), 1)[0])


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[25, 100, 250, 1000])
    ap.add_argument("--kinds", nargs="*", default=["grid", "sphere"])
    ap.add_argument("--cell", type=float, default=2.0,
                    help="level-1 cube side in goal spacings (default 2)")
    ap.add_argument("--top-cells", type=int, default=8,
                    help="the top level has at most this many agent cells (default 8)")
    ap.add_argument("--level-factor", type=float, default=2.0,
                    help="eps divided by this per level down (default 2)")
    ap.add_argument("--track", type=int, default=16,
                    help="goals (goal cells) an agent (representative) tracks (default 16)")
    ap.add_argument("--l0-start", type=float, default=4.0,
                    help="level 0 starts at eps_i = s_i / this (s_i: the spread of agent i's "
                         "--track cheapest costs; default 4)")
    ap.add_argument("--final-tol", type=float, default=None,
                    help="level 0 ends at eps_i = this x s_i (relative, as "
                         "bench_auction_variants.py's local variants) instead of the "
                         "project's 1e-4 x spread / n")
    ap.add_argument("--no-extrapolate", action="store_true",
                    help="seed a finer level with the coarse prices as they are")
    ap.add_argument("--budget", type=int, nargs="*", default=[],
                    help="also the bid-budget variant with these budgets per agent")
    ap.add_argument("--repair-rounds", type=int, default=5,
                    help="the budget variant's exchange rounds (default 5)")
    ap.add_argument("--sensitivity", type=float, nargs="*", default=None,
                    help="instead: one phase from the optimal prices with these errors "
                         "(x median s_i), bids per agent (sensitivity())")
    ap.add_argument("--near", type=float, default=None,
                    help="agents start within +-NEAR goal spacings of a goal instead "
                         "(load()): the optimum's displacement bounded whatever N")
    ap.add_argument("--verbose", action="store_true", help="a line per level")
    return ap


def _one(kind: str, n: int, args: argparse.Namespace,
         fits: dict[str, list[tuple[int, float, float]]]) -> None:
    """One formation: every variant's line, the fits' points into ``fits``."""
    from scipy.optimize import linear_sum_assignment

    inst = load(kind, n, args.near)
    rows, cols = linear_sum_assignment(inst.cost)
    opt = float(inst.cost[rows, cols].sum())
    d = np.linalg.norm(inst.goals[:, None] - inst.goals[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    disp = np.linalg.norm(inst.p[rows] - inst.goals[cols], axis=1)
    print(f"{kind}{n:<5} optimum's displacement / goal spacing: median "
          f"{float(np.median(disp)) / float(np.median(d.min(axis=1))):.2f}", flush=True)
    t0 = time.perf_counter()
    pm, pc, tot = project(inst, args.track)
    t1 = time.perf_counter()
    mm, mc, notes = multiscale(inst, args.cell, args.top_cells, args.level_factor,
                               args.track, args.l0_start, args.final_tol,
                               not args.no_extrapolate)
    t2 = time.perf_counter()
    runs = [("project", pm, pc, t1 - t0), ("multiscale", mm, mc, t2 - t1)]
    for b in args.budget:
        t3 = time.perf_counter()
        bm, bc, bn = budgeted(inst, b, args.repair_rounds, args.track,
                              args.final_tol if args.final_tol else 1e-3)
        runs.append((f"budget{b}", bm, bc, time.perf_counter() - t3))
        notes += bn
    for label, mine, ctr, wall in runs:
        if np.unique(mine).size != n or np.any(mine < 0):
            raise RuntimeError(f"{label}: not a permutation")
        gap = float(inst.cost[np.arange(n), mine].sum()) / opt - 1.0
        print(f"{kind}{n:<5} {label:<11} sent/agent mean {ctr.sent.mean():6.2f} max "
              f"{ctr.sent.max():4d}  recv mean {ctr.recv.mean():7.2f} max "
              f"{ctr.recv.max():5d}  entries/agent {ctr.entries.mean():6.2f}  "
              f"rounds {ctr.rounds:5d}  gap {gap:8.1e}  outside {ctr.outside:4d}  "
              f"wall {wall:5.2f} s", flush=True)
        fits.setdefault(label, []).append((n, float(ctr.sent.mean()),
                                           float(ctr.sent.max())))
    print(f"  project's own totals: {tot}", flush=True)
    if n < A.LOCAL_AUCTION_MIN_N and args.near is None:
        if not replay_agrees(inst):
            raise RuntimeError("jacobi's replay disagrees with distributed_auction")
        print("  jacobi's replay of the global auction: same bids and assignment",
              flush=True)
    if args.verbose:
        for line in notes:
            print("   ", line, flush=True)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.sensitivity:
        return _sensitivity_main(args)
    for kind in args.kinds:
        fits: dict[str, list[tuple[int, float, float]]] = {}
        for n in args.sizes:
            _one(kind, n, args, fits)
        for label, pts in fits.items():
            if len(pts) > 1:
                print(f"  {kind} {label}: sent/agent mean "
                      + " -> ".join(f"{q[1]:.2f}" for q in pts)
                      + f" (N^{fit([(q[0], q[1]) for q in pts]):.2f}), max "
                      + " -> ".join(f"{q[2]:.0f}" for q in pts)
                      + f" (N^{fit([(q[0], q[2]) for q in pts]):.2f})", flush=True)
    return 0


def _sensitivity_main(args: argparse.Namespace) -> int:
    for kind in args.kinds:
        rows: dict[tuple[str, float], list[tuple[int, float, float]]] = {}
        for n in args.sizes:
            inst = load(kind, n, args.near)
            for ek, sg, mean, mx, gap in sensitivity(inst, args.track, args.sensitivity,
                                                     args.final_tol or 1e-3):
                print(f"{kind}{n:<5} error {ek:<4} {sg:5.2f} x s_i: bids/agent mean "
                      f"{mean:6.2f} max {mx:4.0f}  gap {gap:8.1e}", flush=True)
                rows.setdefault((ek, sg), []).append((n, mean, mx))
        for (ek, sg), pts in rows.items():
            if len(pts) > 1:
                print(f"  {kind} {ek} {sg:.2f}: mean " + " -> ".join(f"{q[1]:.2f}" for q in pts)
                      + f" (N^{fit([(q[0], q[1]) for q in pts]):.2f}), max "
                      + " -> ".join(f"{q[2]:.0f}" for q in pts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
