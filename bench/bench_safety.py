"""Collision safety in the lockstep simulator: does anyone come too close, does everyone
arrive, and what does the filter cost the paper's figures of merit?

    .venv/bin/python bench/bench_safety.py [--only crossing dense examples] [--seeds 20]

Prints, per case:
- **crossing**: the antipodal crossings of 6 and 12 (scenarios/antipodal*.toml, assignment
  off) with the filter off and on: closest pair, max distance from the goals at 15 s;
- **dense**: 25 followers with random starts in a box barely larger than their 5 x 5 grid
  formation (starts drawn at least the barrier's separation apart, so a violation is the
  filter's), ``--seeds`` seeds, assignment off and on: violations of min_separation_m, seeds
  where someone is not within 5 cm of its goal at 20 s (deadlock), interventions and the
  agent-seconds the filter was active;
- **examples**: Example 1 over ``--seeds`` seeds and Example 2 (seed 7, 20 s), filter on vs
  off: same exchanges, ratio of int sum|d|^2, closest pair;
- **cost**: ``FollowerCore.tick`` with 13 neighbours heard, filter on and off (us per tick,
  medians of interleaved repeats), and ``filter_accel`` on random 3-D squeezes of 4, 8 and
  12 neighbours (median / p99 / max ms).
A benchmark, not a test: the numbers depend on the seeds, not on the machine (except the
wall times).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from ground.scenario_gen import generate
from ground.sim.engine import LockstepSim, RunResult, SimConfig
from gscommon.scenario import Scenario, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


def _run(sc: Scenario, **kw: object) -> tuple[RunResult, float]:
    t0 = time.perf_counter()
    res = LockstepSim(sc, SimConfig(**kw)).run()  # type: ignore[arg-type]
    return res, time.perf_counter() - t0


def crossing() -> None:
    for name in ("antipodal6", "antipodal12"):
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        for on in (False, True):
            res, wall = _run(sc, assignment=False, safety=on, sample_dt_s=0.05)
            print(f"{name:<12} filter {'on ' if on else 'off'}  closest "
                  f"{res.min_separation_m:6.3f} m (min_separation {sc.safety.min_separation_m:g})"
                  f"  max|d| at {sc.duration_s:g} s {max(res.final_delta):8.4f} m  "
                  f"interventions {res.safety.get('interventions', 0):>3}  wall {wall:5.1f} s",
                  flush=True)


def _dense_scenario(seed: int) -> Scenario:
    base = parse_scenario(generate("grid", 25, 2, spacing=1.0, duration_s=20.0, seed=seed),
                          source=f"<grid25 seed {seed}>")
    d_min = base.safety.min_separation_m + base.safety.margin_m + 0.01
    half = 0.5 * (np.ptp(base.goals, axis=0) + 0.6)  # the formation plus 0.3 m each side
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < base.n_agents:  # rejection sampling: starts that keep the separation
        q = rng.uniform(-half, half)
        if all(np.linalg.norm(q - x) >= d_min for x in pts):
            pts.append(q)
    ini = dataclasses.replace(base.initial, positions=np.array(pts),
                              velocities=np.zeros((base.n_agents, 2)))
    ctl = dataclasses.replace(base.control, estimator_init="leader")
    return dataclasses.replace(base, initial=ini, control=ctl)


def dense(seeds: int) -> None:
    for ga in (False, True):
        viol, stuck, inter, active, closest, walls, ints = 0, 0, [], [], [], [], []
        for seed in range(seeds):
            sc = _dense_scenario(seed)
            res, wall = _run(sc, assignment=ga, control_dt_s=0.01, sample_dt_s=0.05)
            viol += res.min_separation_m < sc.safety.min_separation_m
            stuck += max(res.final_delta) > 0.05
            inter.append(res.safety["interventions"])
            active.append(res.safety["active_agent_s"])
            closest.append(res.min_separation_m)
            walls.append(wall)
            ints.append(res.integral_sum_delta_sq)
        print(f"dense25 assignment {'on ' if ga else 'off'}  {seeds} seeds: violations {viol}, "
              f"not arrived at 20 s {stuck}, closest min/median {min(closest):.3f}/"
              f"{statistics.median(closest):.3f} m (min_separation "
              f"{sc.safety.min_separation_m:g}), interventions median "
              f"{statistics.median(inter):.0f}, filter active median "
              f"{statistics.median(active):.2f} agent-s, int sum|d|^2 median "
              f"{statistics.median(ints):.3g}, wall median {statistics.median(walls):.1f} s",
              flush=True)


def examples(seeds: int) -> None:
    pent = load_scenario(ROOT / "scenarios/pentagon.toml")
    same, ratios, c_on, c_off, inter = 0, [], [], [], []
    for seed in range(1, seeds + 1):
        on, _ = _run(pent, seed=seed)
        off, _ = _run(pent, seed=seed, safety=False)
        same += [s["agents"] for s in on.swaps] == [s["agents"] for s in off.swaps]
        ratios.append(on.integral_sum_delta_sq / off.integral_sum_delta_sq)
        c_on.append(on.min_separation_m)
        c_off.append(off.min_separation_m)
        inter.append(on.safety["interventions"])
    print(f"Example 1, {seeds} seeds: same exchanges {same}/{seeds}; int sum|d|^2 on/off "
          f"median {statistics.median(ratios):.3f} (range {min(ratios):.3f}-{max(ratios):.3f});"
          f" closest median on {statistics.median(c_on):.3f} / off "
          f"{statistics.median(c_off):.3f} m, min on {min(c_on):.3f} / off {min(c_off):.3f} m "
          f"(separation {pent.safety.min_separation_m:g}); seeds with interventions "
          f"{sum(1 for x in inter if x)}", flush=True)
    sph = load_scenario(ROOT / "scenarios/sphere14.toml")
    on, w_on = _run(sph, duration_s=20.0)
    off, w_off = _run(sph, duration_s=20.0, safety=False)
    print(f"Example 2 (20 s): exchanges on {[s['agents'] for s in on.swaps]}\n"
          f"                 exchanges off {[s['agents'] for s in off.swaps]}\n"
          f"  int sum|d|^2 on/off {on.integral_sum_delta_sq / off.integral_sum_delta_sq:.4f}, "
          f"closest on {on.min_separation_m:.3f} / off {off.min_separation_m:.3f} m "
          f"(separation {sph.safety.min_separation_m:g}), interventions "
          f"{on.safety['interventions']}, wall on/off {w_on:.1f}/{w_off:.1f} s", flush=True)


def cost() -> None:
    from agent.core.safety import SafetyParams, filter_accel
    from agent.follower import FollowerCore
    from gscommon.wire import Estimate, LeaderState

    sc = parse_scenario(generate("grid", 14, 2, duration_s=600.0), source="<grid14>")
    us = {False: [], True: []}  # type: dict[bool, list[float]]
    now = 10_000_000
    for _ in range(5):
        for on in (False, True):
            core = FollowerCore(sc, 1, 0.01, safety=on)
            core.on_leader(LeaderState(now, now, True, (0.0, 0.0), (0.2, 0.0), (0.0, 0.0)), now)
            for j in range(2, 15):
                g = tuple(float(x) for x in sc.goals[j - 1])
                core.on_estimate(Estimate(j, j - 1, 0, now, g, (0.1, 0.0), (0.0,) * 6), now)
            p, v = np.array(sc.goals[0]), np.array([0.1, 0.0])
            t0 = time.perf_counter()
            for _ in range(5000):
                core.tick(now, p, v)
            us[on].append((time.perf_counter() - t0) / 5000 * 1e6)
    print(f"FollowerCore.tick, 13 neighbours heard, none binding: filter off "
          f"{statistics.median(us[False]):.1f} us, on {statistics.median(us[True]):.1f} us",
          flush=True)
    prm = SafetyParams(0.21, 2.0, 3.0, 20.0, 10.0)
    rng = np.random.default_rng(0)
    for k, lo, hi in ((4, 0.3, 0.8), (8, 0.2, 0.6), (12, 0.15, 0.4)):
        ts = []
        for _ in range(200):
            dirs = rng.normal(size=(k, 3))
            dirs /= np.linalg.norm(dirs, axis=1)[:, None]
            qs = (dirs * rng.uniform(lo, hi, size=(k, 1))).tolist()
            ws = rng.normal(size=(k, 3)).tolist()
            u = tuple(rng.normal(size=3) * 5)
            t0 = time.perf_counter()
            filter_accel(u, (0.0, 0.0, 0.0), tuple(rng.normal(size=3)), qs, ws, prm)
            ts.append((time.perf_counter() - t0) * 1e3)
        ts.sort()
        print(f"filter_accel, {k:>2} neighbours {lo}-{hi} m in 3-D (D 0.21 m): median "
              f"{ts[100]:.2f} ms, p99 {ts[197]:.2f} ms, max {ts[-1]:.2f} ms", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", choices=("crossing", "dense", "examples", "cost"),
                    default=["crossing", "dense", "examples", "cost"])
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    if "crossing" in args.only:
        crossing()
    if "dense" in args.only:
        dense(args.seeds)
    if "examples" in args.only:
        examples(args.seeds)
    if "cost" in args.only:
        cost()


if __name__ == "__main__":
    main()
