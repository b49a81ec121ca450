"""Real-time factor of the lockstep simulator for generated 3-D swarms.

    .venv/bin/python bench/bench_sim.py [--n 100 1000] [--duration 2] [--control-rate 100]

Prints, per N: virtual seconds simulated per wall second (median of --repeats runs), wall
ms per control step, and swaps. Double-integrator plant (the batch path); the quadrotor
line uses 1 kHz physics. The collision filter is off unless ``--safety``: its QP runs in
Python per intervening agent, and a generated grid's random start box is dense enough that
most agents intervene at once (N = 300: 277 of them, ~45x the filter-off wall time) — the
batch path measures the paper's core. A benchmark, not a test: the numbers depend on the
machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

from ground.scenario_gen import generate
from ground.sim.engine import LockstepSim, SimConfig
from gscommon.scenario import parse_scenario


def run(n: int, model: str, duration: float, rate: float, repeats: int,
        safety: bool = False) -> None:
    sc = parse_scenario(generate("grid", n, 3, model=model, duration_s=duration))
    rtfs, swaps = [], 0
    for _ in range(repeats):
        cfg = SimConfig(duration_s=duration, control_dt_s=1.0 / rate, sample_dt_s=0.1,
                        safety=safety)
        t0 = time.perf_counter()
        res = LockstepSim(sc, cfg).run()
        wall = time.perf_counter() - t0
        rtfs.append(duration / wall)
        swaps = len(res.swaps)
    rtf = statistics.median(rtfs)
    steps = duration * rate
    print(f"N={n:>6} {model:<17} control {rate:>5.0f} Hz  RTF {rtf:8.2f}x  "
          f"{1e3 * duration / rtf / steps:7.3f} ms/step  swaps {swaps:>4}  "
          f"leader links {len(sc.leader_linked)}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--control-rate", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quadrotor", action="store_true", help="also the quadrotor plant")
    ap.add_argument("--safety", action="store_true", help="with the collision filter")
    args = ap.parse_args()
    for n in args.n:
        run(n, "double_integrator", args.duration, args.control_rate, args.repeats,
            args.safety)
        if args.quadrotor:
            run(n, "quadrotor", args.duration, 1000.0, 1, args.safety)


if __name__ == "__main__":
    main()
