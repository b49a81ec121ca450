"""What the field's mission-start auction costs in messages, without processes and in the
field.

    .venv/bin/python bench/bench_field_auction.py SCENARIO.toml [...] [--seeds 5]
    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_field_auction.py --field \
        scenarios/pentagon.toml scenarios/sphere14.toml --runs 3 [--root /work/main]

``--field``: flies each scenario with ``[assignment] policy = "auction"`` (and that
policy's defaults) by ``goalswap up --headless --duration 3`` from the checkout ``--root``
(default this one; its .venv's python, so another checkout's code runs), and reads the
recording: per follower, the ``auction/<id>`` messages it published and their bytes (the
recorder hears every one), its ``auction_done`` event (messages received, freeze -> result
seconds), and the leader's gate (agreed / timeout, its wait after every vehicle was ready).
Prints one line per run and the medians per scenario; the same command on two checkouts
in the same go is the comparison.

Runs every follower's agent/core/auction_agent.py state machine on the scenario's t = 0
state (vehicles at rest, the estimate at ``estimator_init``, the criterion ``cost_to_go``)
over an in-memory network: each change is sent to the agents within R, and deliveries are
taken in random order (seeded). Prints per scenario the medians over seeds of messages sent
per agent (the median agent and the busiest), the message size, the mean degree of the
communication graph, and the rounds agent/core/auction.py's synchronous
``distributed_auction`` needs on the same instance; checks every agent ends done with one
digest. Without loss the agents need no whole copy, so none is sent here; the field agent
coalesces a burst of arrivals into one send (agent/runtime/endpoints.py ``Arrivals``) and
adds the whole copy every RESEND_S (1 s) as loss repair.
"""

from __future__ import annotations

import argparse
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.core.auction import assignment_costs, distributed_auction  # noqa: E402
from agent.core.auction_agent import AuctionAgent  # noqa: E402
from agent.core.auction_wire import AuctionMsg, encode_auction  # noqa: E402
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
        emit(a)  # the freeze's first send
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


def _policy_auction(toml: str) -> str:
    """``toml`` with policy auction and that policy's defaults (as bench_fidelity.py)."""
    out = []
    for line in toml.splitlines():
        if line.split("=")[0].strip() in ("policy", "criterion", "period_s",
                                          "max_swaps_per_instant"):
            continue
        out.append(line)
        if line.strip() == "[assignment]":
            out.append('policy = "auction"')
    return "\n".join(out) + "\n"


def _read_run(run_dir: Path, n: int) -> dict[str, Any]:
    """Per follower: auction messages published and bytes (from the recording's raw
    auction/<id> channels), its auction_done event; the leader's gate."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from ground.recording.reader import load_recording
    from gscommon.kinds import EventKind

    path = run_dir / "recording.mcap"
    chan: dict[int, int] = {}
    msgs = [0] * (n + 1)
    size = [0] * (n + 1)
    with open(path, "rb") as f:
        for r in StreamReader(f, record_size_limit=1 << 30).records:
            if isinstance(r, Channel) and "/auction/" in r.topic:
                tail = r.topic.rpartition("/")[2]
                if tail.isdigit() and 1 <= int(tail) <= n:
                    chan[r.id] = int(tail)
            elif isinstance(r, Message) and r.channel_id in chan:
                a = chan[r.channel_id]
                msgs[a] += 1
                size[a] += len(r.data)
    rec = load_recording(path)
    done: dict[int, dict[str, Any]] = {}
    gate: dict[str, Any] = {}
    for _, ev in rec.events:
        if ev.kind == EventKind.AUCTION_DONE:
            done[ev.agent] = ev.data
        elif ev.kind == EventKind.MISSION_START and ev.agent == 0:
            gate = dict(ev.data)
    applied = [d for d in done.values() if d.get("outcome") == "applied"]
    med = statistics.median
    return {"sent": med(msgs[1:]), "sent_max": max(msgs[1:]),
            "bytes": med(size[1:]), "bytes_max": max(size[1:]),
            "received": med([d.get("received", 0) for d in done.values()] or [0]),
            "duration_s": med([d.get("duration_s", 0.0) for d in applied] or [float("nan")]),
            "applied": len(applied), "digests": len({d.get("digest") for d in applied}),
            "gate": gate.get("auction", "none"), "wait_s": gate.get("auction_wait_s"),
            "caught_up": sum(bool(d.get("caught_up")) for d in applied)}


def field(paths: list[str], runs: int, root: Path, duration: float) -> None:
    """``--field`` (module doc)."""
    from gscommon.scenario import load_scenario as load

    py = root / ".venv" / "bin" / "python"
    base = Path(tempfile.mkdtemp(prefix="goalswap-fauction-"))
    print(f"field auction from {root} ({py}), {runs} runs each, {duration:g} s flights, "
          f"run dirs under {base}", flush=True)
    for path in paths:
        src = Path(path).resolve()
        scen = base / src.name
        scen.write_text(_policy_auction(src.read_text()))
        n = load(scen).n_agents
        rows = []
        for k in range(runs):
            run_dir = base / f"{src.stem}-{k + 1}"
            cmd = [str(py), "-m", "ground.cli", "up", str(scen), "--headless", "--duration",
                   f"{duration:g}", "--no-figures", "--out", str(run_dir)]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=600)
            wall = time.perf_counter() - t0
            (base / f"{src.stem}-{k + 1}.log").write_text(proc.stdout + proc.stderr)
            if not (run_dir / "recording.mcap").is_file():
                print(f"{src.name} run {k + 1}: exit {proc.returncode}, no recording",
                      flush=True)
                continue
            r = _read_run(run_dir, n)
            rows.append(r)
            print(f"{src.name} run {k + 1} (exit {proc.returncode}, {wall:.0f} s): gate "
                  f"{r['gate']} (wait {r['wait_s']} s), applied {r['applied']}/{n} "
                  f"({r['digests']} digest(s), {r['caught_up']} caught up); per follower "
                  f"sent {r['sent']:g} (max {r['sent_max']}), {r['bytes']:g} B "
                  f"(max {r['bytes_max']}), received {r['received']:g}; freeze->result "
                  f"{r['duration_s']:.3g} s", flush=True)
        if rows:
            def med(k: str, rows: list[dict[str, Any]] = rows) -> float:
                xs = [float(r[k]) for r in rows if isinstance(r[k], int | float)]
                return statistics.median(xs) if xs else float("nan")

            agreed = sum(r["gate"] == "agreed" for r in rows)
            print(f"{src.name} medians of {len(rows)}: sent per follower {med('sent'):g}, "
                  f"bytes {med('bytes'):g}, received {med('received'):g}, freeze->result "
                  f"{med('duration_s'):.3g} s, gate wait {med('wait_s'):.3g} s; gate agreed "
                  f"in {agreed} of {len(rows)}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_field_auction",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--field", action="store_true", help="fly them (module doc)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0, help="--field: mission seconds")
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1],
                    help="--field: the checkout whose code flies")
    args = ap.parse_args(argv)
    if args.field:
        field(args.scenarios, args.runs, args.root.resolve(), args.duration)
        return 0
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
