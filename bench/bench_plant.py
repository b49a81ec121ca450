"""CPU cost of the plant per hosted vehicle at the default physics and telemetry rates.

    .venv/bin/python bench/bench_plant.py [--seconds 6] [--vehicles 1,14,100] [--model quadrotor]

For each vehicle count, one PlantServer hosts that many vehicles in this process (its loop in
a thread, exactly as ``python -m sim_plant`` runs it) with the default rates: physics
1 kHz, LOCAL_POSITION_NED 100 Hz + ATTITUDE 50 Hz + GLOBAL_POSITION_INT 5 Hz + 1 Hz
HEARTBEAT/SYS_STATUS/EXTENDED_SYS_STATE on the offboard link and 10/10/5/1/1/1 Hz on the GCS
link, commander at 50 Hz. Nothing listens on the remote ports, so each message costs what it
costs to encode and send (sendto on loopback). Prints process CPU time / wall time / n, the
achieved physics rate and the telemetry packet rate.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from gscommon.scenario import Scenario, parse_scenario
from sim_plant.server import PlantOptions, PlantServer, PortConfig

PORT_OFFSET = 30000  # keep clear of a running plant (14580...) and of the tests (24xxx)
# PX4's 14540+i remote ports run into the 14580+i local ports from instance 40 on; the plant
# refuses that layout, so the benchmark moves the offboard remote base out of the way.
PORTS = replace(PortConfig(offboard_remote=20540), gcs_remote=20450).shifted(PORT_OFFSET)


def _scenario(n: int, model: str) -> Scenario:
    positions = [[3.0 * (k % 10), 3.0 * (k // 10), 0.0] for k in range(n)]
    goals = [[float(k), 0.0, 0.0] for k in range(n)]
    edges = [[k, k + 1] for k in range(1, n)]
    return parse_scenario(f"""
name = "bench{n}"
dim = 3
duration_s = 10.0
[slots]
goals = {goals}
[graph]
edges = {edges}
leader_linked = {list(range(1, n + 1))}
[leader]
[control]
k1 = 1.0
k2 = 2.0
gamma = [1.0, 10.0, 10.0]
[assignment]
period_s = 0.1
comm_range_m = 20.0
[initial]
positions = {positions}
[plant]
model = "{model}"
""", source=f"<bench {n}>")


def run_one(n: int, seconds: float, model: str) -> dict[str, float]:
    srv = PlantServer(_scenario(n, model),
                      PlantOptions(ports=PORTS))
    try:
        srv.start()
        time.sleep(0.5)  # warm-up, not measured
        tx0 = sum(c["tx_packets"] for c in srv.counters.values())
        steps0 = srv.stats["steps"]
        cpu0, wall0 = time.process_time(), time.perf_counter()
        time.sleep(seconds)
        cpu1, wall1 = time.process_time(), time.perf_counter()
        steps1 = srv.stats["steps"]
        tx1 = sum(c["tx_packets"] for c in srv.counters.values())
        overruns = srv.stats["overruns"]
        rx = sum(c["rx_datagrams"] for c in srv.counters.values())
        if rx:
            raise RuntimeError(f"{rx} datagrams arrived: something else uses the bench ports")
    finally:
        srv.stop()
    wall = wall1 - wall0
    cpu = cpu1 - cpu0
    return {"n": n, "cpu_frac": cpu / wall, "cpu_per_vehicle": cpu / wall / n,
            "physics_hz": (steps1 - steps0) / wall, "tx_per_s": (tx1 - tx0) / wall,
            "overruns": overruns}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--vehicles", default="1,14,100")
    ap.add_argument("--model", default="quadrotor", choices=["quadrotor", "double_integrator"])
    args = ap.parse_args()
    print(f"model={args.model}  default rates; {args.seconds:.0f} s per row  "
          f"(CPU = process CPU time / wall time; 1.0 = one full core)")
    print(f"{'vehicles':>8} {'CPU total':>10} {'CPU/vehicle':>12} {'physics Hz':>11} "
          f"{'tx msg/s':>9} {'overruns':>9}")
    for n in (int(x) for x in args.vehicles.split(",")):
        r = run_one(n, args.seconds, args.model)
        print(f"{n:>8d} {r['cpu_frac']:>10.3f} {r['cpu_per_vehicle']:>12.4f} "
              f"{r['physics_hz']:>11.0f} {r['tx_per_s']:>9.0f} {r['overruns']:>9.0f}",
              flush=True)


if __name__ == "__main__":
    main()
