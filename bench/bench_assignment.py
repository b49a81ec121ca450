"""Assignment policies against the centralised optimum (issue 13's target table).

Scenarios x seeds x policies x {ideal, protocol} in the lockstep simulator; per group the
median over seeds of

* ∫Σ|δ|² and ∫V of the run divided by those of the Hungarian baseline of the same seed
  (``hungarian_slots``: the optimal assignment of the t = 0 positions, no online swaps) and
  by those without assignment; the worst seed's ∫Σ|δ|² ratio to none (>1: worse than none);
* swaps (online exchanges) and swap-backs (an exchange that puts a pair back in the slots
  it left in an earlier exchange), summed over seeds; the mission-start auction's cycles;
* protocol messages per agent per second (the swap protocol's, over the in-memory link with
  the field's per-hop latency) and the mission-start auction's broadcasts per agent (one
  round = one broadcast of the changed (price, bidder) entries to the neighbours in range);
* wall time of the assigner per assignment instant [ms] and of the mission-start auction.

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_assignment.py
    .venv/bin/python bench/bench_assignment.py --example1-seeds 3 --sizes 25 --seeds 1

Further tables, each instead of the default run (docs/paper-notes.md):

* ``--large``: grids and spheres of 250 and 1,000 (ideal assigner, seed 0, ``--large-duration``
  s, collision filter off: its QP, not the assignment, is what a dense 1,000-agent start
  costs per step) -- none, Hungarian, the auction policy, with the step's wall time;
* ``--auction-scaling``: the mission-start auction alone on the t = 0 costs of
  ``goalswap scenario grid|sphere --n N`` for N = 25 ... 1,000, global and local (16
  candidates): rounds, broadcasts / entries / bids per agent, wall time, gap to scipy's
  optimum, and the exponent a of a fit cost ~ N^a;
* ``--beyond``: scenarios/pentagon_fast.toml, seeds 0-9: none, Hungarian at t = 0, the
  auction at t = 0 only, auction + online exchanges;
* ``--schedules``: the auction policy through the protocol with even and geometric
  instants ([assignment] schedule): integral ratios, instants, messages per agent per s.
* ``--budget B ...``: the auction policy through the protocol with its mission-start
  auction unbounded and with at most B bids per agent (leftovers take the cheapest free
  goal; the online k-party exchanges repair the rest), on the default run's scenarios:
  ∫Σ|δ|² ÷ Hungarian (median, worst seed), worst ÷ none, swap-backs, and every assignment
  message per agent (mission start mean / max, online per second and per run, total) with
  the fit exponent of the total over N (``budget_table``):

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_assignment.py \
        --budget 6 10 15 --sizes 25 50 --seeds 3

Generated formations are ``goalswap scenario grid|sphere --n N`` (3-D, seed 0 file, the run
seeds 0..S-1); Example 1 is scenarios/pentagon.toml with its 'paper' policy and with
'auction' (the default policy's settings: cost_to_go, every disjoint pair per instant).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # a loaded 2-core machine: eigvalsh 2 s
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.core.assignment import (
    SwapRecord,  # noqa: E402
    comm_adjacency,  # noqa: E402
)
from agent.core.auction import (  # noqa: E402
    LOCAL_AUCTION_CANDIDATES,
    assignment_costs,
    distributed_auction,
)
from agent.core.slots import SlotView  # noqa: E402
from ground.scenario_gen import generate  # noqa: E402
from ground.sim.cli import field_timers  # noqa: E402
from ground.sim.engine import (  # noqa: E402
    Assigner,
    AssignmentView,
    IdealAssigner,
    LockstepSim,
    RunResult,
    SimConfig,
    hungarian_slots,
)
from ground.sim.latency import FIELD_HOPS  # noqa: E402
from ground.sim.protocol_assigner import ProtocolAssigner  # noqa: E402
from gscommon.scenario import (  # noqa: E402
    POLICIES,
    Scenario,
    cycle_len_of,
    load_scenario,
    parse_scenario,
    policy_settings,  # noqa: E402
)

ROOT = Path(__file__).resolve().parents[1]


class Timed:
    """An Assigner that counts the wall time of its inner assigner's steps."""

    def __init__(self, inner: Assigner) -> None:
        self.inner = inner
        self.wall_s = 0.0
        self.instants = 0

    def start(self, table: SlotView) -> AssignmentView:
        return self.inner.start(table)

    def step(self, t_s: float, instant: bool, p: np.ndarray, v: np.ndarray,
             est: np.ndarray) -> tuple[AssignmentView | None, list[SwapRecord]]:
        t0 = time.perf_counter()
        out = self.inner.step(t_s, instant, p, v, est)
        self.wall_s += time.perf_counter() - t0
        self.instants += int(instant)
        return out


def swap_backs(swaps: list[dict[str, Any]]) -> int:
    """Exchanges that return a pair (or a k-party cycle's agents) to the slots it held
    before an earlier exchange."""
    seen: set[tuple[tuple[int, int], ...]] = set()
    back = 0
    for s in swaps:
        ags = s["agents"]
        before = dict(zip(ags, s["slots_before"], strict=True))
        after = dict(zip(ags, s["slots_after"], strict=True))
        if tuple(sorted((a, after[a]) for a in ags)) in seen:
            back += 1
        seen.add(tuple(sorted((a, before[a]) for a in ags)))
    return back


class HoldAfterStart:
    """The mission-start auction only: no online exchange (``--beyond``)."""

    def start(self, table: SlotView) -> AssignmentView:
        return AssignmentView.from_table(table)

    def step(self, t_s: float, instant: bool, p: np.ndarray, v: np.ndarray,
             est: np.ndarray) -> tuple[AssignmentView | None, list[SwapRecord]]:
        return None, []


# --max-cycle-len, --no-mission-start, --at-rest (_cycle_options): the online k-party cycles
# of the protocol (docs/swap-protocol.md "k-party cycles") on or off, where t = 0 misleads
RUN_OPTS: dict[str, Any] = {}
CYCLE_LEN: list[int] = []  # [K]: every protocol run's max_cycle_len; empty: the policy's


def _cycle_len(sc: Scenario, policy: str) -> int:
    return CYCLE_LEN[0] if CYCLE_LEN and policy != "paper" else cycle_len_of(sc.assignment,
                                                                            policy)


def _protocol_counts(inner: ProtocolAssigner) -> dict[str, float]:
    st = inner.stats()
    return {"cycles": st["cycles"], "aborts": st["events"].get("abort", 0)}


def _cycle_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--max-cycle-len", type=int, default=None,
                    help="max_cycle_len of the auction policy's protocol runs (2: pairs only; "
                         "default: the policy's)")
    ap.add_argument("--no-mission-start", action="store_true",
                    help="skip the auction policy's t = 0 auction (the field's online part)")
    ap.add_argument("--at-rest", action="store_true", help="every vehicle starts at rest")


def _apply_cycle_options(args: argparse.Namespace) -> None:
    if args.max_cycle_len is not None:
        CYCLE_LEN[:] = [args.max_cycle_len]
    if args.no_mission_start:
        RUN_OPTS["mission_start"] = False
    if args.at_rest:
        RUN_OPTS["at_rest"] = True


def run_one(sc: Scenario, seed: int, policy: str | None, mode: str, dt: float,
            safety: bool | None = None) -> tuple[RunResult, dict[str, float]]:
    """One run: ``policy`` None = no assignment; "hungarian" = the baseline."""
    if policy is None or policy == "hungarian":
        slots = hungarian_slots(sc, seed) if policy == "hungarian" else None
        cfg = SimConfig(assignment=False, seed=seed, control_dt_s=dt, initial_slots=slots,
                        at_rest=RUN_OPTS.get("at_rest", False), safety=safety)
        t0 = time.perf_counter()
        res = LockstepSim(sc, cfg, policy or "none").run()
        steps = max(1, round(sc.duration_s / dt))
        return res, {"ms_per_step": 1e3 * (time.perf_counter() - t0) / steps}
    crit, max_swaps = policy_settings(sc.assignment, sc.n_agents, policy)
    inner: Assigner
    if mode == "protocol":
        # the N = 5 hop model at every size, so figures stay comparable across sizes and
        # with earlier runs (ground/sim/latency.py FIELD picks by size for `goalswap sim`;
        # this machine's N = 14 hops measure its 2 cores, not the protocol)
        inner = ProtocolAssigner(sc, crit, dt, 0.0, 0.0, seed=seed, hops=FIELD_HOPS,
                                 timers=field_timers(sc), max_swaps=max_swaps,
                                 max_cycle_len=_cycle_len(sc, policy))
    else:
        a = sc.assignment
        inner = IdealAssigner(sc.goals, sc.control.k1, sc.control.k2, a.comm_range_m, crit,
                              max_swaps, a.min_gain, _cycle_len(sc, policy))
    timed = Timed(inner)
    cfg = SimConfig(seed=seed, control_dt_s=dt, policy=policy, criterion=crit, safety=safety,
                    **RUN_OPTS)
    t0 = time.perf_counter()
    sim = LockstepSim(sc, cfg, policy, timed)
    res = sim.run()
    steps = max(1, round(sc.duration_s / dt))
    extra = {"assigner_ms_per_instant": 1e3 * timed.wall_s / max(1, timed.instants),
             "ms_per_step": 1e3 * (time.perf_counter() - t0) / steps,
             "instants": float(timed.instants)}
    auc = sim.mission_auction
    if auc is not None and auc.sent_per_agent is not None:
        extra["start_sent_mean"] = float(auc.sent_per_agent.mean())
        extra["start_sent_max"] = float(auc.sent_per_agent.max())
        extra["stranded"] = float(auc.stranded)
    duration = sc.duration_s
    if isinstance(inner, ProtocolAssigner):
        extra["msgs_per_agent_s"] = inner.link.stats["sent"] / sc.n_agents / duration
        extra["online_msgs_per_agent"] = inner.link.stats["sent"] / sc.n_agents
        extra |= _protocol_counts(inner)
    return res, extra


def group(sc: Scenario, seeds: list[int], modes: list[str], dt: float,
          ) -> list[dict[str, Any]]:
    rows: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for seed in seeds:
        none, _ = run_one(sc, seed, None, "ideal", dt)
        hung, _ = run_one(sc, seed, "hungarian", "ideal", dt)
        for mode in modes:
            for pol in POLICIES:
                res, extra = run_one(sc, seed, pol, mode, dt)
                ms = res.mission_start or {}
                rows.setdefault((pol, mode), []).append({
                    "seed": seed,
                    "d_hung": res.integral_sum_delta_sq / hung.integral_sum_delta_sq,
                    "d_none": res.integral_sum_delta_sq / none.integral_sum_delta_sq,
                    "v_hung": res.integral_v / hung.integral_v,
                    "v_none": res.integral_v / none.integral_v,
                    "swaps": len(res.swaps), "swap_backs": swap_backs(res.swaps),
                    "cycles": 0, "aborts": 0,
                    "cycles0": ms.get("cycles_applied", 0),
                    "bcast0_per_agent": ms.get("broadcasts", 0) / sc.n_agents,
                    "rounds0": ms.get("rounds", 0),
                    "auction_wall_s": ms.get("wall_s", 0.0), **extra})
        print(f"  {sc.name} seed {seed} done", file=sys.stderr, flush=True)
    out = []
    for (pol, mode), rs in rows.items():
        def med(k: str, rs: list[dict[str, Any]] = rs) -> float:
            vals = [r[k] for r in rs if k in r]
            return float(statistics.median(vals)) if vals else float("nan")
        out.append({"scenario": sc.name, "n": sc.n_agents, "policy": pol, "mode": mode,
                    "seeds": len(rs), "d_hung": med("d_hung"), "d_none": med("d_none"),
                    "worst_d_none": max(r["d_none"] for r in rs),
                    "v_hung": med("v_hung"), "v_none": med("v_none"),
                    "swaps": sum(r["swaps"] for r in rs),
                    "swap_backs": sum(r["swap_backs"] for r in rs),
                    "cycles": sum(r["cycles"] for r in rs),
                    "aborts": sum(r["aborts"] for r in rs),
                    "cycles0": sum(r["cycles0"] for r in rs),
                    "rounds0": med("rounds0"), "bcast0_per_agent": med("bcast0_per_agent"),
                    "msgs_per_agent_s": med("msgs_per_agent_s"),
                    "assigner_ms_per_instant": med("assigner_ms_per_instant"),
                    "auction_wall_s": med("auction_wall_s")})
    return out


def _print(rows: list[dict[str, Any]]) -> None:
    head = (f"{'scenario':<10}{'N':>5} {'policy':<8}{'mode':<9}{'seeds':>5}{'d/hung':>8}"
            f"{'d/none':>8}{'worst':>7}{'V/hung':>8}{'V/none':>8}{'swaps':>6}{'back':>5}"
            f"{'cyc0':>5}{'rnd0':>6}{'bc0/ag':>7}{'msg/ag/s':>9}{'ms/inst':>8}{'auc s':>7}"
            f"{'kcyc':>5}{'abort':>6}")
    print(head)
    for r in rows:
        print(f"{r['scenario']:<10}{r['n']:>5} {r['policy']:<8}{r['mode']:<9}{r['seeds']:>5}"
              f"{r['d_hung']:>8.3f}{r['d_none']:>8.3f}{r['worst_d_none']:>7.2f}"
              f"{r['v_hung']:>8.3f}{r['v_none']:>8.3f}{r['swaps']:>6}{r['swap_backs']:>5}"
              f"{r['cycles0']:>5}{r['rounds0']:>6.0f}{r['bcast0_per_agent']:>7.1f}"
              f"{r['msgs_per_agent_s']:>9.2f}{r['assigner_ms_per_instant']:>8.2f}"
              f"{r['auction_wall_s']:>7.2f}{r['cycles']:>5}{r['aborts']:>6}")


def large(kinds: list[str], sizes: list[int], dt: float, duration_s: float) -> None:
    """``--large``: none, Hungarian and the auction policy (ideal), seed 0, filter off."""
    print(f"{'scenario':<12}{'policy':<10}{'d/hung':>8}{'d/none':>8}{'swaps':>6}{'cyc0':>6}"
          f"{'cand':>5}{'cert':>5}{'rnd0':>6}{'bc0/ag':>7}{'auc s':>7}{'ms/step':>9}"
          f"{'ms/inst':>8}")
    for kind in kinds:
        for n in sizes:
            t0 = time.perf_counter()
            sc = parse_scenario(generate(kind, n, duration_s=duration_s), source=f"<{kind}{n}>")
            parse_s = time.perf_counter() - t0
            none, ex_none = run_one(sc, 0, None, "ideal", dt, safety=False)
            hung, _ = run_one(sc, 0, "hungarian", "ideal", dt, safety=False)
            auc, ex = run_one(sc, 0, "auction", "ideal", dt, safety=False)
            ms = auc.mission_start or {}
            for name, res, e in (("none", none, ex_none), ("auction", auc, ex)):
                print(f"{sc.name:<12}{name:<10}"
                      f"{res.integral_sum_delta_sq / hung.integral_sum_delta_sq:>8.3f}"
                      f"{res.integral_sum_delta_sq / none.integral_sum_delta_sq:>8.3f}"
                      f"{len(res.swaps):>6}{ms.get('cycles_applied', 0) if res is auc else 0:>6}"
                      f"{ms.get('candidates', 0) if res is auc else 0:>5}"
                      f"{str(ms.get('certified', '-'))[0] if res is auc else '-':>5}"
                      f"{ms.get('rounds', 0) if res is auc else 0:>6}"
                      f"{ms.get('broadcasts', 0) / n if res is auc else 0:>7.1f}"
                      f"{ms.get('wall_s', 0.0) if res is auc else 0:>7.2f}"
                      f"{e.get('ms_per_step', float('nan')):>9.2f}"
                      f"{e.get('assigner_ms_per_instant', float('nan')):>8.2f}", flush=True)
            print(f"  ({sc.name}: scenario generated and parsed in {parse_s:.1f} s)", flush=True)


def _t0_costs(sc: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The mission-start auction's inputs: the cost_to_go matrix of the t = 0 states with
    the estimate at the leader (the generator's estimator_init) and the t = 0 graph."""
    sim = LockstepSim(sc, SimConfig(seed=seed), "t0")
    p, v = sc.initial_state(seed)
    est = np.broadcast_to(sim.leader.stacked(0.0)[None], (sc.n_agents, 3, sc.dim)).copy()
    cost = assignment_costs(p, v, est, sc.goals, sc.control.k1, sc.control.k2, "cost_to_go")
    return cost, comm_adjacency(p, sc.assignment.comm_range_m)


def auction_scaling(kinds: list[str], sizes: list[int], global_max_n: int,
                    candidates: int) -> None:
    """``--auction-scaling``: per-agent cost of the global and the local auction vs N."""
    from scipy.optimize import linear_sum_assignment

    print(f"{'scenario':<12}{'auction':<9}{'deg':>5}{'rounds':>7}{'bc/ag':>7}{'ent/ag':>8}"
          f"{'bids/ag':>8}{'wall s':>8}{'gap':>9}{'cert':>5}")
    for kind in kinds:
        fits: dict[str, list[tuple[int, float, float, float]]] = {}
        for n in sizes:
            sc = parse_scenario(generate(kind, n), source=f"<{kind}{n}>")
            cost, comm = _t0_costs(sc, 0)
            rows, cols = linear_sum_assignment(cost)
            opt = float(cost[rows, cols].sum())
            for label, m in (("global", None), (f"local{candidates}", candidates)):
                if m is None and n > global_max_n:
                    continue
                t0 = time.perf_counter()
                res = distributed_auction(cost, comm, candidates=m)
                wall = time.perf_counter() - t0
                gap = float(cost[np.arange(n), res.slot_of].sum()) / opt - 1.0
                print(f"{sc.name:<12}{label:<9}{comm.sum(axis=1).mean():>5.0f}{res.rounds:>7}"
                      f"{res.broadcasts / n:>7.1f}{res.entries_sent / n:>8.1f}"
                      f"{res.bids / n:>8.1f}{wall:>8.2f}{gap:>9.1e}"
                      f"{str(res.certified)[0]:>5}", flush=True)
                fits.setdefault(label, []).append((n, res.rounds, res.broadcasts / n,
                                                   res.entries_sent / n, res.bids / n))
        for label, pts in fits.items():
            if len(pts) < 2:
                continue
            ln = np.log([q[0] for q in pts])
            slopes = [float(np.polyfit(ln, np.log([q[i] for q in pts]), 1)[0])
                      for i in (1, 2, 3, 4)]
            print(f"  {kind} {label}: fit ~ N^a over N = {pts[0][0]}..{pts[-1][0]}: "
                  f"rounds a = {slopes[0]:.2f}, broadcasts/agent a = {slopes[1]:.2f}, "
                  f"entries/agent a = {slopes[2]:.2f}, bids/agent a = {slopes[3]:.2f}",
                  flush=True)


def beyond(seeds: int, dt: float) -> None:
    """``--beyond``: none / Hungarian at t = 0 / auction at t = 0 only / auction + online."""
    sc = load_scenario(ROOT / "scenarios" / "pentagon_fast.toml")
    a = sc.assignment
    ratios: dict[str, list[float]] = {"none": [], "auction_t0": [], "auction_online": []}
    for seed in range(seeds):
        none, _ = run_one(sc, seed, None, "ideal", dt)
        hung, _ = run_one(sc, seed, "hungarian", "ideal", dt)
        cfg = SimConfig(seed=seed, control_dt_s=dt)
        start = LockstepSim(sc, cfg, "auction", HoldAfterStart()).run()
        full = LockstepSim(sc, cfg, "auction", IdealAssigner(
            sc.goals, sc.control.k1, sc.control.k2, a.comm_range_m, a.criterion,
            a.max_swaps_per_instant, a.min_gain, a.max_cycle_len)).run()
        h = hung.integral_sum_delta_sq
        row = {"none": none.integral_sum_delta_sq / h,
               "auction_t0": start.integral_sum_delta_sq / h,
               "auction_online": full.integral_sum_delta_sq / h}
        for k, val in row.items():
            ratios[k].append(val)
        print(f"pentagon_fast seed {seed}: ∫Σ|δ|² ÷ Hungarian  none {row['none']:.3f}  "
              f"auction t=0 {row['auction_t0']:.3f}  auction+online "
              f"{row['auction_online']:.3f}  (online swaps {len(full.swaps)})", flush=True)
    pairs = list(zip(ratios["auction_online"], ratios["auction_t0"], strict=True))
    better = sum(f < t - 1e-9 for f, t in pairs)
    worse = sum(f > t + 1e-9 for f, t in pairs)
    print("median: " + "  ".join(f"{k} {statistics.median(v):.3f}" for k, v in ratios.items())
          + f"; online better than t=0 only on {better} of {seeds} seeds, worse on {worse}")


def budget_table(todo: list[tuple[Scenario, int, float]], budgets: list[int]) -> None:
    """``--budget B ...``: the auction policy through the protocol with the mission-start
    auction unbounded (today's) and with at most B bids per agent (distributed_auction
    ``budget``: leftovers take the cheapest free goal), the online k-party exchanges
    repairing the rest; per scenario the median and worst seed of ∫Σ|δ|² ÷ Hungarian, the
    worst seed ÷ none, swap-backs, and every assignment message per agent: mission-start
    broadcasts (bids, keeps, completion; mean and the busiest agent's, medians over seeds),
    the online protocol's (per second and per run), their total; then per formation kind
    the exponent a of a fit total ~ N^a."""
    print(f"{'scenario':<10}{'N':>5} {'budget':<7}{'seeds':>5}{'d/hung':>8}{'worst':>7}"
          f"{'wst/none':>9}{'back':>5}{'strand':>7}{'t0 mean':>8}{'t0 max':>7}{'on/ag/s':>8}"
          f"{'on/ag':>7}{'total':>7}{'swaps':>6}{'kcyc':>5}", flush=True)
    fits: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for sc, seeds, dt in todo:
        per: dict[str, list[dict[str, float]]] = {}
        for seed in range(seeds):
            none, _ = run_one(sc, seed, None, "ideal", dt)
            hung, _ = run_one(sc, seed, "hungarian", "ideal", dt)
            for b in [None, *budgets]:
                RUN_OPTS["auction_budget"] = b
                try:
                    res, ex = run_one(sc, seed, "auction", "protocol", dt)
                finally:
                    RUN_OPTS.pop("auction_budget", None)
                per.setdefault("none" if b is None else str(b), []).append({
                    "d_hung": res.integral_sum_delta_sq / hung.integral_sum_delta_sq,
                    "d_none": res.integral_sum_delta_sq / none.integral_sum_delta_sq,
                    "back": swap_backs(res.swaps), "swaps": len(res.swaps),
                    "strand": ex.get("stranded", 0.0), "t0_mean": ex.get("start_sent_mean", 0.0),
                    "t0_max": ex.get("start_sent_max", 0.0),
                    "on_s": ex.get("msgs_per_agent_s", 0.0),
                    "on": ex.get("online_msgs_per_agent", 0.0), "kcyc": ex.get("cycles", 0.0)})
            print(f"  {sc.name} seed {seed} done", file=sys.stderr, flush=True)
        for label, rs in per.items():
            def med(k: str, rs: list[dict[str, float]] = rs) -> float:
                return float(statistics.median(r[k] for r in rs))
            total = med("t0_mean") + med("on")
            kind = sc.name.rstrip("0123456789") if sc.n_agents >= 25 else sc.name
            fits.setdefault((kind, label), []).append((sc.n_agents, total))
            print(f"{sc.name:<10}{sc.n_agents:>5} {label:<7}{len(rs):>5}{med('d_hung'):>8.3f}"
                  f"{max(r['d_hung'] for r in rs):>7.3f}{max(r['d_none'] for r in rs):>9.3f}"
                  f"{sum(int(r['back']) for r in rs):>5}{med('strand'):>7.0f}"
                  f"{med('t0_mean'):>8.1f}{med('t0_max'):>7.0f}{med('on_s'):>8.2f}"
                  f"{med('on'):>7.1f}{total:>7.1f}{sum(int(r['swaps']) for r in rs):>6}"
                  f"{sum(int(r['kcyc']) for r in rs):>5}", flush=True)
    for (kind, label), pts in fits.items():
        if len(pts) >= 2:
            a = float(np.polyfit(np.log([q[0] for q in pts]), np.log([q[1] for q in pts]),
                                 1)[0])
            print(f"  {kind} budget {label}: total messages per agent ~ N^{a:.2f} over N = "
                  f"{pts[0][0]}..{pts[-1][0]}", flush=True)


SCHEDULE_VARIANTS: tuple[tuple[str, str], ...] = (
    ("even 0.05", ""),
    ("even 0.2", "period_s = 0.2\n"),
    ("geo .01 x1.5 ..0.5", 'schedule = "geometric"\nperiod_s = 0.01\ngrowth = 1.5\n'
                           "period_max_s = 0.5\n"),
    ("geo .05 x1.5 ..1", 'schedule = "geometric"\ngrowth = 1.5\nperiod_max_s = 1.0\n'),
    ("geo .01 x2 ..2", 'schedule = "geometric"\nperiod_s = 0.01\ngrowth = 2.0\n'
                       "period_max_s = 2.0\n"),
)


def schedules(names: list[str], seeds: list[int], dt: float) -> None:
    """``--schedules``: the auction policy (protocol) under each instant schedule, per seed
    (the online part acts on few seeds, so a median would hide it)."""
    print(f"{'scenario':<15}{'seed':>5} {'schedule':<20}{'d/hung':>8}{'V/hung':>8}{'swaps':>6}"
          f"{'instants':>9}{'msg/ag/s':>9}")
    for name in names:
        text = (ROOT / "scenarios" / f"{name}.toml").read_text()
        base = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        for seed in seeds:
            hung, _ = run_one(base, seed, "hungarian", "ideal", dt)
            for label, extra in SCHEDULE_VARIANTS:
                body = text.replace('policy = "paper"', 'policy = "auction"').replace(
                    'criterion = "paper"', 'criterion = "cost_to_go"').replace(
                    "max_swaps_per_instant = 1\n", "")
                body = body.replace("period_s = 0.05\n", "")
                body = body.replace("[assignment]\n", "[assignment]\n" + extra)
                sc = parse_scenario(body, source=f"<{name} {label}>")
                res, ex = run_one(sc, seed, "auction", "protocol", dt)
                print(f"{base.name:<15}{seed:>5} {label:<20}"
                      f"{res.integral_sum_delta_sq / hung.integral_sum_delta_sq:>8.3f}"
                      f"{res.integral_v / hung.integral_v:>8.3f}{len(res.swaps):>6}"
                      f"{ex.get('instants', 0.0):>9.0f}{ex.get('msgs_per_agent_s', 0.0):>9.2f}",
                      flush=True)


def _todo(args: argparse.Namespace) -> list[tuple[Scenario, int, float]]:
    """The default run's (scenario, seeds, control dt): Example 1, then the generated."""
    todo: list[tuple[Scenario, int, float]] = []
    if args.example1_seeds > 0:
        todo.append((load_scenario(ROOT / "scenarios" / "pentagon.toml"), args.example1_seeds,
                     1.0 / args.control_rate))
    for kind in args.kinds:
        for n in args.sizes:
            todo.append((parse_scenario(generate(kind, n), source=f"<{kind}{n}>"),
                         args.big_seeds if n >= 100 else args.seeds, 1.0 / args.generated_rate))
    return todo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--example1-seeds", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=3, help="seeds per generated formation")
    ap.add_argument("--big-seeds", type=int, default=1,
                    help="seeds per generated formation of 100 or more (default 1: a protocol "
                         "run of 100 agents takes minutes)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[25, 50, 100])
    ap.add_argument("--kinds", nargs="*", default=["grid", "sphere"])
    ap.add_argument("--modes", nargs="*", default=["ideal", "protocol"])
    ap.add_argument("--control-rate", type=float, default=1000.0,
                    help="lockstep rate [Hz] of Example 1 (default 1000)")
    ap.add_argument("--generated-rate", type=float, default=250.0,
                    help="lockstep rate [Hz] of the generated formations (default 250)")
    ap.add_argument("--json", default=None, help="write the rows here")
    ap.add_argument("--large", action="store_true",
                    help="instead: grids and spheres of --large-sizes (module doc)")
    ap.add_argument("--large-sizes", type=int, nargs="*", default=[250, 1000])
    ap.add_argument("--large-duration", type=float, default=2.0)
    ap.add_argument("--auction-scaling", action="store_true",
                    help="instead: the mission-start auction's cost per agent vs N")
    ap.add_argument("--scaling-sizes", type=int, nargs="*", default=[25, 50, 100, 250, 1000])
    ap.add_argument("--global-max-n", type=int, default=250,
                    help="largest N the global auction runs at in --auction-scaling")
    ap.add_argument("--beyond", action="store_true",
                    help="instead: scenarios/pentagon_fast.toml, none / Hungarian / auction")
    ap.add_argument("--beyond-seeds", type=int, default=10)
    ap.add_argument("--schedules", action="store_true",
                    help="instead: the auction policy under each instant schedule")
    ap.add_argument("--schedule-seeds", type=int, nargs="*", default=[0, 5, 7])
    ap.add_argument("--budget", type=int, nargs="*", default=None,
                    help="instead: the auction policy (protocol) unbounded and with these "
                         "bid budgets per agent (budget_table)")
    _cycle_options(ap)
    args = ap.parse_args(argv)
    _apply_cycle_options(args)
    t_start = time.perf_counter()
    if args.large or args.auction_scaling or args.beyond or args.schedules:
        if args.auction_scaling:
            auction_scaling(args.kinds, args.scaling_sizes, args.global_max_n,
                            LOCAL_AUCTION_CANDIDATES)
        if args.large:
            large(args.kinds, args.large_sizes, 1.0 / args.generated_rate, args.large_duration)
        if args.beyond:
            beyond(args.beyond_seeds, 1.0 / args.control_rate)
        if args.schedules:
            schedules(["pentagon", "pentagon_fast"], args.schedule_seeds,
                      1.0 / args.control_rate)
        print(f"wall {time.perf_counter() - t_start:.0f} s")
        return 0
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    if args.budget is not None and any(b < 1 for b in args.budget):
        ap.error(f"--budget: every budget must be >= 1 bid per agent, found {args.budget}")
    todo = _todo(args)
    if args.budget is not None:
        budget_table(todo, args.budget)
        print(f"wall {time.perf_counter() - t0:.0f} s")
        return 0
    for sc, seeds, dt in todo:  # each group printed (and saved) when done
        new = group(sc, list(range(seeds)), args.modes, dt)
        rows += new
        _print(new)
        sys.stdout.flush()
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))
    print(f"wall {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
