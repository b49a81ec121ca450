"""Example 1 across three hosts (network namespaces on a bridged LAN, root only): the figures
of docs/deployment.md's "Across several machines".

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_multihost.py [--runs 3]
        [--mission 10] [--keep DIR]

Flies the section's recipe (ground/launch/netns_hosts.py: routers on A, B, C connected to
A's; plant, leader, recorder and followers 1-2 on A; followers 3-5 on B over MAVLink/UDP
across the LAN; the monitor on C) --runs times and prints per run, from the recording on A
and the monitor's snapshots on C:

* the exchanges (time, pair, the pair's hosts) and how many had their two agents on
  different hosts; ∫V dt and ∫Σ‖δ‖² dt over the mission; max final ‖δ_i‖;
* the estimate latency (publish -> the recorder on A receives it) p50 / p99 by the sender's
  host: A's estimates go agent -> router A -> recorder, B's agent -> router B -> the veth
  LAN -> router A -> recorder; the difference is the link's and the second router's cost
  (the recorder's 10 ms poll adds to both alike); and each host's agents' own estimate
  latency (telemetry lat p50, every neighbour pooled);
* what the monitor on C saw (agents alive / with telemetry), wall time and load average.

Then the medians over the runs. Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ground.launch.netns_hosts import figures, fly_multihost, netns_unavailable  # noqa: E402

SCENARIO = str(ROOT / "scenarios/pentagon.toml")
SPLIT = {"A": (1, 2), "B": (3, 4, 5)}


def _one(k: int, work: Path, mission_s: float) -> dict[str, Any] | None:
    load0 = os.getloadavg()[0]
    run = fly_multihost(SCENARIO, work / f"run{k}", SPLIT, mission_s=mission_s)
    load1 = os.getloadavg()[0]
    bad = {n: c for n, c in run.codes.items() if c != 0}
    head = f"run {k}  wall {run.wall_s:4.1f} s  load {load0:.2f}->{load1:.2f}"
    if run.problems or bad or run.namespaces_left:
        print(f"{head}  FAILED: {run.problems} exit codes {bad} namespaces left "
              f"{run.namespaces_left} (logs in {run.run_dir / 'logs'})", flush=True)
        return None
    f = figures(run, SCENARIO)
    lat = f["est_latency_ms"]
    pairs = "  ".join(f"{s['agents'][0]}-{s['agents'][1]}({''.join(s['hosts'])})@{s['t']:.2f}s"
                      for s in f["swaps"])
    mon = f["monitor"]
    print(f"{head}\n"
          f"      exchanges {f['n_swaps']} (across hosts {f['n_cross_host']}): {pairs}\n"
          f"      intV {f['integral_v']:.4f}  intSumD2 {f['integral_sum_delta_sq']:.4f}  "
          f"max final |delta| {max(f['final_delta_m']):.4f} m\n"
          f"      estimate latency at the recorder on A, p50/p99 ms: from A "
          f"{lat['A']['p50']:.2f}/{lat['A']['p99']:.2f} (n {lat['A']['n']}), from B "
          f"{lat['B']['p50']:.2f}/{lat['B']['p99']:.2f} (n {lat['B']['n']}); "
          f"B - A p50 {lat['B']['p50'] - lat['A']['p50']:+.2f}\n"
          f"      agents' own estimate latency p50 ms: on A "
          f"{f['agent_lat_p50_ms'].get('A', float('nan')):.2f}, on B "
          f"{f['agent_lat_p50_ms'].get('B', float('nan')):.2f}\n"
          f"      monitor on {mon['host']}: {mon['running']} snapshots while running, "
          f"agents seen {mon['max_seen']} alive {mon['max_alive']}", flush=True)
    return f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--mission", type=float, default=10.0, help="mission seconds (10)")
    ap.add_argument("--keep", type=Path, help="keep the run directories here")
    args = ap.parse_args(argv)
    why = netns_unavailable()
    if why:
        print(f"bench_multihost: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="gs-multihost-") as tmp:
        work = args.keep or Path(tmp)
        print(f"Example 1 over hosts A {SPLIT['A']} / B {SPLIT['B']} / C (monitor), "
              f"{args.runs} run(s) of {args.mission:g} s, {time.strftime('%H:%M:%S')}, "
              f"{os.cpu_count()} cores", flush=True)
        figs = [f for k in range(1, args.runs + 1) if (f := _one(k, work, args.mission))]
    if not figs:
        return 1

    def med(get: Any) -> float:
        return statistics.median(get(f) for f in figs)
    print(f"median of {len(figs)} ok run(s): exchanges {med(lambda f: f['n_swaps']):g} "
          f"(across hosts {med(lambda f: f['n_cross_host']):g})  "
          f"intV {med(lambda f: f['integral_v']):.4f}  "
          f"intSumD2 {med(lambda f: f['integral_sum_delta_sq']):.4f}\n"
          f"      estimate latency p50/p99 ms from A "
          f"{med(lambda f: f['est_latency_ms']['A']['p50']):.2f}/"
          f"{med(lambda f: f['est_latency_ms']['A']['p99']):.2f}, from B "
          f"{med(lambda f: f['est_latency_ms']['B']['p50']):.2f}/"
          f"{med(lambda f: f['est_latency_ms']['B']['p99']):.2f}; B - A p50 "
          f"{med(lambda f: f['est_latency_ms']['B']['p50'] - f['est_latency_ms']['A']['p50']):+.2f}"
          f"\n      exchanges per run: "
          + "; ".join(" ".join(f"{s['agents'][0]}-{s['agents'][1]}" for s in f["swaps"])
                      for f in figs), flush=True)
    return 0 if len(figs) == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
