"""Where the mission-start auction's bids per agent come from, and what does not remove
their growth with N (issue 13's open target: message cost per agent independent of N).

The project's auction (agent/core/auction.py ``distributed_auction``, relays suppressed, so
an agent sends one message per bid) against variants of its eps-scaling, on the t = 0
costs of ``goalswap scenario grid|sphere --n N`` (seed 0), every variant on the same
``_Auction`` rounds (synchronous, complete communication graph on these formations):

* ``project``: eps from spread / 4 down to rel_tol x spread / n (1e-4), claims cleared
  every phase; phases grow like log N;
* ``local``: agent i's own eps from s_i / 4 down to ``--tol`` x s_i, s_i the spread of its
  16 cheapest costs (a per-agent eps is Bertsekas' auction too: the result is within
  sum_i eps_i of the optimum); a fixed phase count, whatever N;
* ``local+keep``: and a claim that is still eps-complementary-slack under the next phase's
  eps is kept instead of cleared (only the others bid again);
* ``oracle``: started from the project's own final prices (the best warm start any price
  initialisation could give), eps from s_i / 4 down to the project's final eps; and
  ``oracle+local+keep``.

Per row: phases, bids per agent (= messages per agent), bids per agent in each phase, the
gap to scipy's optimum, and the bound sum_i eps_i over the optimum; per variant a fit
bids ~ N^a.

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_auction_variants.py
    .venv/bin/python bench/bench_auction_variants.py --sizes 25 100 --kinds grid
"""

from __future__ import annotations

import argparse
import os
import sys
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

SCALE = 5.0
LOCAL_K = 16  # the goals whose cost spread is an agent's local scale s_i


def t0_costs(kind: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The cost_to_go matrix at t = 0 (estimates at the leader) and the comm graph."""
    sc = parse_scenario(generate(kind, n), source=f"<{kind}{n}>")
    p, v = sc.initial_state(0)
    lead = LockstepSim(sc, SimConfig(seed=0), "t0").leader.stacked(0.0)
    est = np.broadcast_to(lead[None], (n, 3, sc.dim)).copy()
    cost = assignment_costs(p, v, est, sc.goals, sc.control.k1, sc.control.k2, "cost_to_go")
    return cost, comm_adjacency(p, sc.assignment.comm_range_m)


def run(cost: np.ndarray, comm: np.ndarray, eps0: np.ndarray, eps_final: np.ndarray,
        price0: np.ndarray, keep: bool) -> tuple[A._Auction, list[float]]:
    """The auction's rounds with per-agent eps_k = max(eps0 / 5^k, eps_final); returns it
    and the bids per agent of each phase."""
    n = cost.shape[0]
    m = mission_candidates(n)
    interest = None if m is None else A._cheapest(cost, m)
    auc = A._Auction(-cost, comm.astype(bool) & ~np.eye(n, dtype=bool), interest, True)
    auc.price[:] = price0[None, :]
    phases = 1 + max(0, int(np.ceil(np.log(np.max(eps0 / eps_final)) / np.log(SCALE)
                                    - 1e-9)))
    per, idx = [], np.arange(n)
    for k in range(phases):
        eps = np.maximum(eps0 / SCALE**k, eps_final)
        before = auc.bids
        _bid(auc, eps)
        while not auc.agreed():
            auc.communicate()
            _bid(auc, eps)
        per.append((auc.bids - before) / n)
        if k == phases - 1:
            break
        nxt = np.maximum(eps0 / SCALE ** (k + 1), eps_final)
        if keep:
            val = auc.benefit - auc.price
            auc.mine[val[idx, auc.mine] < val.max(axis=1) - nxt] = -1
            auc.pending = []
        else:
            auc.new_phase()
    return auc, per


def _bid(auc: A._Auction, eps: np.ndarray) -> None:
    """``_Auction.bid`` with agent i's own eps[i]."""
    free = np.flatnonzero(auc.mine < 0)
    if free.size == 0:
        return
    val = auc.benefit[free] - auc.price[free]
    rows = np.arange(free.size)
    j = np.argmax(val, axis=1)
    best = val[rows, j]
    val[rows, j] = -np.inf
    auc.price[free, j] += best - val.max(axis=1) + eps[free]
    auc.bidder[free, j] = free
    auc.pending.append(free * auc.n + j)
    auc.mine[free] = j
    auc.bids += int(free.size)


def main(argv: list[str] | None = None) -> int:
    from scipy.optimize import linear_sum_assignment

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[25, 100, 250, 1000])
    ap.add_argument("--kinds", nargs="*", default=["grid", "sphere"])
    ap.add_argument("--tol", type=float, default=1e-3,
                    help="the local variants' final eps as a share of s_i (default 1e-3)")
    args = ap.parse_args(argv)
    for kind in args.kinds:
        fits: dict[str, list[tuple[int, float]]] = {}
        for n in args.sizes:
            cost, comm = t0_costs(kind, n)
            rows, cols = linear_sum_assignment(cost)
            opt = float(cost[rows, cols].sum())
            m = mission_candidates(n)
            cand = cost if m is None else cost[A._cheapest(cost, m)]
            spread = float(cand.max() - cand.min())
            srt = np.sort(cost, axis=1)[:, :LOCAL_K]
            s_i = srt[:, -1] - srt[:, 0]
            glob0 = np.full(n, spread / 4.0)
            globf = np.full(n, 1e-4 * spread / n)
            base, _ = run(cost, comm, glob0, globf, np.zeros(n), False)
            final = base.price.max(axis=0)  # every goal's price (its holders' copies agree)
            warm = final - final.min()
            variants = {
                "project": (glob0, globf, np.zeros(n), False),
                "local": (s_i / 4.0, args.tol * s_i, np.zeros(n), False),
                "local+keep": (s_i / 4.0, args.tol * s_i, np.zeros(n), True),
                "oracle": (s_i / 4.0, globf, warm, False),
                "oracle+local+keep": (s_i / 4.0, args.tol * s_i, warm, True),
            }
            for label, (e0, ef, p0, keep) in variants.items():
                auc, per = run(cost, comm, e0, ef, p0, keep)
                gap = float(cost[np.arange(n), auc.mine].sum()) / opt - 1.0
                print(f"{kind}{n:<6}{label:<19}phases {len(per):>2}  bids/agent "
                      f"{auc.bids / n:5.1f}  gap {gap:7.1e}  bound/opt "
                      f"{float(np.maximum(e0 / SCALE ** (len(per) - 1), ef).sum()) / opt:7.1e}"
                      f"  per phase " + " ".join(f"{x:.1f}" for x in per), flush=True)
                fits.setdefault(label, []).append((n, auc.bids / n))
        for label, pts in fits.items():
            if len(pts) > 1:
                a = np.polyfit(np.log([q[0] for q in pts]), np.log([q[1] for q in pts]), 1)[0]
                print(f"  {kind} {label}: bids/agent "
                      + " -> ".join(f"{q[1]:.1f}" for q in pts) + f", fit ~ N^{a:.2f}",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
