"""What the field's mission-start auction costs in messages, without processes.

    .venv/bin/python bench/bench_field_auction.py SCENARIO.toml [...] [--seeds 5]

Runs every follower's agent/core/auction_agent.py state machine on the scenario's t = 0
state (vehicles at rest, the estimate at ``estimator_init``, the criterion ``cost_to_go``)
over an in-memory network: each change is sent to the agents within R, and deliveries are
taken in random order (seeded). Prints per scenario the medians over seeds of messages sent
per agent (the median agent and the busiest), the message size, the mean degree of the
communication graph, and the rounds agent/core/auction.py's synchronous
``distributed_auction`` needs on the same instance; checks every agent ends done with one
digest. An upper bound of the field's count: the field agent coalesces a burst of arrivals
into one send (agent/runtime/endpoints.py ``Arrivals``) and adds a resend every 0.25 s.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.core.auction import assignment_costs, distributed_auction  # noqa: E402
from agent.core.auction_agent import AuctionAgent, AuctionMsg, encode_auction  # noqa: E402
from agent.core.leader import LeaderTrajectory  # noqa: E402
from agent.core.slots import SlotGraph  # noqa: E402
from gscommon.scenario import load_scenario  # noqa: E402


def one(path: str, seed: int) -> dict[str, float]:
    sc = load_scenario(path)
    p, v = sc.initial_state(seed)
    v = np.zeros_like(v)
    n, d = p.shape
    x0 = (LeaderTrajectory.from_config(sc.leader).stacked(0.0)
          if sc.control.estimator_init == "leader" else np.zeros((3, d)))
    cost = assignment_costs(p, v, np.repeat(x0[None], n, 0), np.asarray(sc.goals, dtype=float),
                            sc.control.k1, sc.control.k2, "cost_to_go")
    r = sc.assignment.comm_range_m
    comm = np.sum((p[:, None] - p[None]) ** 2, axis=-1) <= r * r
    np.fill_diagonal(comm, False)
    graph = SlotGraph.of(sc)
    agents = [AuctionAgent(i, graph, r) for i in range(n)]
    rng = random.Random(seed)
    pool: list[tuple[int, AuctionMsg]] = []
    sent = [0] * n
    size: list[int] = []

    def emit(a: AuctionAgent) -> None:
        m = a.outgoing()
        if m is None:
            return
        sent[a.me] += 1
        size.append(len(encode_auction(m)))
        pool.extend((j, m) for j in np.flatnonzero(comm[a.me]))

    for a in agents:
        a.start(cost[a.me], p[a.me], a.me, 0)
        emit(a)
    while pool:
        j, m = pool.pop(rng.randrange(len(pool)))
        agents[j].on_message(m)
        emit(agents[j])
    outs = [a.outcome for a in agents]
    if any(o is None for o in outs) or len({o.digest for o in outs if o}) != 1:
        raise SystemExit(f"{path} seed {seed}: the agents did not end on one result")
    return {"n": n, "sent": statistics.median(sent), "sent_max": max(sent),
            "bytes": statistics.median(size), "degree": float(comm.sum(1).mean()),
            "rounds": distributed_auction(cost, comm).rounds}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_field_auction",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)
    for path in args.scenarios:
        rows = [one(path, s) for s in range(args.seeds)]

        def med(k: str, rows: list[dict[str, float]] = rows) -> float:
            return statistics.median(r[k] for r in rows)

        print(f"{Path(path).name}: n = {int(rows[0]['n'])}, {args.seeds} seeds, all agree; "
              f"messages sent per agent median {med('sent'):g} (busiest {med('sent_max'):g}), "
              f"{med('bytes'):g} bytes each; mean degree {med('degree'):.1f}; "
              f"distributed_auction rounds {med('rounds'):g}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
