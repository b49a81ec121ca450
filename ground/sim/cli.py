"""``goalswap sim``: run a scenario in one process on a virtual clock, write summary + figures."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from typing import Any

from agent.core.assignment import CRITERIA
from agent.core.swap_types import SwapTimers
from agent.streams import beacon_every
from agent.timing import field_swap_timers
from ground.progress import ProgressBar
from ground.sim.engine import LockstepSim, RunResult, SimConfig, hungarian_slots
from ground.sim.est_link import EstLinkSpec
from ground.sim.latency import FIELD, HopLatency, SizedHops, load_latency
from ground.sim.protocol_assigner import ProtocolAssigner
from gscommon.errors import make_output_dir
from gscommon.scenario import POLICIES, Scenario, cycle_len_of, load_scenario, policy_settings
from gscommon.scenario_checks import range_warning
from gscommon.validate import (
    BEACON_DEFAULT_HZ,
    MAX_SEED,
    OneLineParser,
    count,
    duration_s,
    number,
)

__all__ = ["NO_SAFETY_RUN", "est_link_spec", "field_timers", "main", "resolve_latency",
           "run_scenario"]

NO_SAFETY_RUN = "with_ga_no_safety"  # --compare's run with assignment, filter off
# virtual time: no real-time bound, but each step costs; 10 kHz is ten times the paper's
# continuous-time setting (1 kHz)
SIM_CONTROL_RATE_HZ = (1.0, 10000.0)


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="goalswap sim",
        description="Simulate a scenario (lockstep, deterministic) and write summary.json and "
                    "the paper's figures.")
    ap.add_argument("scenario", help="scenario TOML file (e.g. scenarios/pentagon.toml)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--no-ga", action="store_true", help="run without goal assignment only")
    mode.add_argument("--compare", action="store_true",
                      help="run without assignment (without_ga), with the scenario's policy "
                           "(with_ga), with each policy (paper, auction), the Hungarian "
                           "baseline, and with assignment but without the collision filter "
                           "(when the scenario enables it)")
    ap.add_argument("--policy", choices=POLICIES, default=None,
                    help="assignment policy of the with-GA run: 'paper' = Algorithm 1 as "
                         "published; 'auction' = a distributed auction at mission start, then "
                         "online pairwise exchanges (default: the scenario's [assignment] "
                         "policy, whose default is auction)")
    ap.add_argument("--criterion", choices=CRITERIA, default=None,
                    help="swap criterion of the with-GA run (default: the scenario's, or the "
                         "policy's default)")
    ap.add_argument("--seed", type=count(0, MAX_SEED, "a seed"), default=None,
                    help="seed of the random initial conditions (default: the scenario's)")
    ap.add_argument("--duration", type=duration_s(), default=None,
                    help="seconds of virtual time")
    ap.add_argument("--control-rate", type=number(*SIM_CONTROL_RATE_HZ, unit="Hz", what="a rate"),
                    default=1000.0,
                    help="controller/estimator rate in the lockstep sim [Hz] (default 1000: the "
                         "paper's continuous-time setting; the field runs the scenario's rate)")
    ap.add_argument("--assignment", choices=("ideal", "protocol"), default="ideal",
                    help="how the with-GA run assigns: 'ideal' = Algorithm 1 atomically at "
                         "t_k; 'protocol' = the two-phase swap protocol, one state machine per "
                         "agent over an in-memory link (default ideal)")
    ap.add_argument("--latency", default=None, metavar="field|constant|FILE",
                    help="per-hop delay of the protocol's messages with --assignment protocol: "
                         "'field' = the field's measured distribution per message kind, drawn "
                         "per message (ground/sim/latency.py; the default); 'constant' = "
                         "--delay-ms plus U(0, --jitter-ms); FILE = a model written by "
                         "bench/bench_hops.py --write (default: field, or constant when "
                         "--delay-ms or --jitter-ms is given)")
    ap.add_argument("--delay-ms", type=number(0.0, 10000.0, unit="ms", what="a delay"),
                    default=None,
                    help="constant protocol message delay [ms], added to a --latency model "
                         "(default: 5 with --latency constant, else 0)")
    ap.add_argument("--jitter-ms", type=number(0.0, 10000.0, unit="ms", what="a jitter"),
                    default=0.0,
                    help="extra protocol message delay U(0, J) [ms] (default 0)")
    ap.add_argument("--loss", type=number(0.0, 1.0, hi_open=True, what="a probability"),
                    default=0.0,
                    help="protocol message loss probability with --assignment protocol "
                         "(default 0)")
    est = ap.add_argument_group(
        "estimate link", "delay, jitter and loss of the followers' estimate samples, as "
        "`goalswap agent --impair` applies them in the field (ground/sim/est_link.py; default: "
        "none, each agent reads its neighbours' estimates of the same step)")
    est.add_argument("--est-delay-ms", type=number(0.0, 10000.0, unit="ms", what="a delay"),
                     default=None, help="added estimate delay [ms]")
    est.add_argument("--est-jitter-ms", type=number(0.0, 10000.0, unit="ms", what="a jitter"),
                     default=None, help="estimate delay jitter: + U(-J, +J) [ms], never below 0")
    est.add_argument("--est-loss", type=number(0.0, 1.0, hi_open=True, what="a probability"),
                     default=None, help="estimate sample loss probability")
    est.add_argument("--est-stale-ms", type=number(0.1, 10000.0, unit="ms", what="an age"),
                     default=None,
                     help="a sample older than this is unused, as the agent's --stale-ms "
                          "(default 50)")
    est.add_argument("--est-horizon-ms", default=None, metavar="MS|inf",
                     help="longest propagation of a neighbour's sample (default: the field's, "
                          "15 ms at 100 Hz; 'inf': unlimited, eq. (2) before issue 12's fix)")
    est.add_argument("--est-seed", type=count(0, MAX_SEED, "a seed"), default=None,
                     help="the estimate link's random stream (default: the run's seed)")
    ap.add_argument("--at-rest", action="store_true",
                    help="start the followers at rest (zero velocity), as the plant and real "
                         "vehicles do, instead of the scenario's initial velocities; use it to "
                         "compare with a field run (goalswap up)")
    ap.add_argument("--no-safety", action="store_true",
                    help="every run without the collision-avoidance filter (the scenario's "
                         "[safety] enabled = false does the same)")
    ap.add_argument("--out", default="runs/sim", help="output folder (default runs/sim)")
    ap.add_argument("--no-figures", action="store_true", help="write summary.json only")
    ap.add_argument("--quiet", action="store_true", help="no progress bar, no result table")
    return ap


def resolve_latency(spec: str | None, delay_ms: float | None, jitter_ms: float
                    ) -> tuple[HopLatency | SizedHops | None, float]:
    """(per-hop model or None, constant delay [s]) of the ``--latency``/``--delay-ms``
    options (see their help); ``field`` is :data:`FIELD`, the field's models by swarm size."""
    if spec is None:
        spec = "constant" if delay_ms is not None or jitter_ms > 0 else "field"
    if spec == "constant":
        return None, (5.0 if delay_ms is None else delay_ms) / 1e3
    model = FIELD if spec == "field" else load_latency(spec)
    return model, (delay_ms or 0.0) / 1e3


def est_link_spec(args: argparse.Namespace, seed: int) -> EstLinkSpec | None:
    """The ``--est-*`` options as an :class:`EstLinkSpec`, or None when none is given."""
    opts = (args.est_delay_ms, args.est_jitter_ms, args.est_loss, args.est_stale_ms,
            args.est_horizon_ms)
    if all(o is None for o in opts):
        return None
    horizon: float | None = None
    if args.est_horizon_ms is not None:
        text = str(args.est_horizon_ms).strip().lower()
        try:
            horizon = math.inf if text == "inf" else float(text) / 1e3
        except ValueError:
            horizon = -1.0
        if not horizon >= 0:
            raise SystemExit(f"goalswap sim: --est-horizon-ms: expected milliseconds >= 0 or "
                             f"'inf', found {args.est_horizon_ms!r}")
    return EstLinkSpec(delay_s=(args.est_delay_ms or 0.0) / 1e3,
                       jitter_s=(args.est_jitter_ms or 0.0) / 1e3,
                       loss=args.est_loss or 0.0,
                       stale_s=(50.0 if args.est_stale_ms is None else args.est_stale_ms) / 1e3,
                       horizon_s=horizon, seed=seed if args.est_seed is None else args.est_seed)


def field_timers(sc: Scenario) -> SwapTimers:
    """The swap timers a field follower of ``sc`` runs (agent/timing.py), at the default
    beacon rate: what the simulator uses when it models the field's per-hop latency."""
    rate = sc.control.rate_hz
    return field_swap_timers(rate, beacon_every(rate, min(BEACON_DEFAULT_HZ, rate)))


def run_scenario(sc: Scenario, names: list[str], criterion: str | None, seed: int | None,
                 duration_s: float | None, control_dt_s: float,
                 progress: bool = False, assignment: str = "ideal", delay_s: float = 0.0,
                 loss: float = 0.0, at_rest: bool = False,
                 safety: bool | None = None, hops: HopLatency | SizedHops | None = FIELD,
                 jitter_s: float = 0.0, policy: str | None = None,
                 mission_start: bool = True,
                 est_link: EstLinkSpec | None = None) -> dict[str, RunResult]:
    """Run the named variants (``without_ga``, ``with_ga``, ``hungarian``,
    ``with_ga_no_safety``: with assignment, collision filter off; ``paper``, ``auction``:
    with that policy and its defaults, docs/scenario-format.md) of ``sc``. ``with_ga`` runs
    ``policy`` (None: the scenario's) with ``criterion`` (None: the policy's); a policy
    run that would repeat ``with_ga`` is a copy of it. ``safety`` False turns the filter off
    in every run (None: the scenario's).

    ``assignment="protocol"`` makes ``with_ga`` use the distributed swap protocol, each
    message delayed by a draw of ``hops`` for its kind (default: the field's distribution
    measured at the swarm size nearest ``sc``'s, :class:`SizedHops`; None: none) plus
    ``delay_s`` + U(0, ``jitter_s``), and lost with probability ``loss``. With a ``hops``
    model the agents run the field's swap timers (:func:`field_timers`), else the protocol's
    defaults. ``mission_start`` False skips the auction policy's t = 0 auction (as a field
    run whose auction gate timed out). ``est_link`` delays, jitters and loses the estimate
    samples in every run (ground/sim/est_link.py)."""
    runs: dict[str, RunResult] = {}
    if isinstance(hops, SizedHops):
        hops = hops.for_size(sc.n_agents)
    snaps = (sc.snapshot_t_s,)
    own = sc.assignment.policy if policy is None else policy
    own_crit = criterion or policy_settings(sc.assignment, sc.n_agents, own)[0]
    for name in names:
        with_ga = name in ("with_ga", NO_SAFETY_RUN, *POLICIES)
        pol = name if name in POLICIES else own
        crit, max_swaps = policy_settings(sc.assignment, sc.n_agents, pol)
        if pol == own:
            crit = own_crit
        if name in POLICIES and pol == own and crit == own_crit and "with_ga" in runs:
            runs[name] = dataclasses.replace(runs["with_ga"], name=name)
            continue
        cfg = SimConfig(assignment=with_ga, criterion=crit, policy=pol, seed=seed,
                        duration_s=duration_s, control_dt_s=control_dt_s,
                        snapshot_times_s=snaps, at_rest=at_rest, mission_start=mission_start,
                        initial_slots=hungarian_slots(sc, seed) if name == "hungarian" else None,
                        safety=False if name == NO_SAFETY_RUN else safety, est_link=est_link)
        assigner = None
        if with_ga and assignment == "protocol":
            assigner = ProtocolAssigner(sc, crit, control_dt_s, delay_s, loss,
                                        seed=sc.seed if seed is None else seed,
                                        jitter_s=jitter_s, hops=hops,
                                        timers=None if hops is None else field_timers(sc),
                                        max_swaps=max_swaps,
                                        max_cycle_len=cycle_len_of(sc.assignment, pol))
        sim = LockstepSim(sc, cfg, name, assigner)
        bar = ProgressBar(f"{sc.name}:{name}") if progress else None
        t0 = time.perf_counter()
        res = sim.run(progress=bar.update if bar else None)
        res.wall_s = time.perf_counter() - t0
        if assigner is not None:
            res.assigner_stats = assigner.stats()
        if bar:
            bar.close()
        runs[name] = res
    return runs


def summary_dict(sc: Scenario, runs: dict[str, RunResult], criterion: str,
                 seed: int | None, control_dt_s: float, assignment: str = "ideal",
                 delay_s: float = 0.0, loss: float = 0.0,
                 at_rest: bool = False, hops: HopLatency | SizedHops | None = FIELD,
                 jitter_s: float = 0.0) -> dict[str, Any]:
    if isinstance(hops, SizedHops):
        hops = hops.for_size(sc.n_agents)
    out: dict[str, Any] = {
        "schema": "goalswap.summary/1",
        "scenario": {"name": sc.name, "source": sc.source, "n_agents": sc.n_agents,
                     "dim": sc.dim},
        "seed": sc.seed if seed is None else seed,
        "criterion": criterion,
        "control_dt_s": control_dt_s,
        "mode": "lockstep",
        "assignment": assignment,
        "initial_velocity": "zero" if at_rest else "scenario",
    }
    if assignment == "protocol":
        out["link"] = {"delay_ms": delay_s * 1e3, "loss": loss}
        if jitter_s:
            out["link"]["jitter_ms"] = jitter_s * 1e3
        if hops is not None:
            out["link"]["hops"] = hops.to_dict()
    for name, run in runs.items():
        d = run.summary()
        d["V_at_snapshot"] = run.value_at(run.v, sc.snapshot_t_s)
        d["snapshot_t_s"] = sc.snapshot_t_s
        d["wall_s"] = run.wall_s
        out[name] = d
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    sc = load_scenario(args.scenario)
    if (far := range_warning(sc, args.seed)) is not None:  # the draw this run starts from
        print(f"goalswap sim: WARNING {far}", file=sys.stderr, flush=True)
    policy = args.policy or sc.assignment.policy
    criterion = args.criterion or policy_settings(sc.assignment, sc.n_agents, policy)[0]
    # the options' ranges are checked by the parser (gscommon/validate.py)
    hops, delay_s = resolve_latency(args.latency, args.delay_ms, args.jitter_ms)
    jitter_s = args.jitter_ms / 1e3
    out = make_output_dir(args.out)  # before the simulation, not after it
    names = (["without_ga", "with_ga", *POLICIES, "hungarian"] if args.compare
             else ["without_ga"] if args.no_ga else ["with_ga"])
    if args.compare and sc.safety.enabled and not args.no_safety:
        names.append(NO_SAFETY_RUN)
    control_dt = 1.0 / args.control_rate
    show = not args.quiet and sys.stderr.isatty()
    link = est_link_spec(args, sc.seed if args.seed is None else args.seed)
    runs = run_scenario(sc, names, criterion, args.seed, args.duration, control_dt, show,
                        args.assignment, delay_s, args.loss, args.at_rest,
                        False if args.no_safety else None, hops, jitter_s, policy,
                        est_link=link)
    summary = summary_dict(sc, runs, criterion, args.seed, control_dt, args.assignment,
                           delay_s, args.loss, args.at_rest, hops, jitter_s)
    summary["policy"] = policy
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    written = [out / "summary.json"]
    if not args.no_figures:
        from ground.sim.figures import write_figures

        written += write_figures(runs, sc.goals, sc.dim, sc.snapshot_t_s, out,
                                 min_separation_m=sc.safety.min_separation_m,
                                 contact_m=2 * sc.safety.vehicle_radius_m)
    if not args.quiet:
        hop = (f"field per-hop latency (measured at N = {FIELD.size_for(sc.n_agents)})"
               if hops is FIELD else (
            f"per-hop latency {args.latency}" if hops is not None else ""))
        extra = " + ".join(x for x in (hop, f"{delay_s * 1e3:g} ms" if delay_s else "",
                                       f"U(0, {args.jitter_ms:g}) ms" if jitter_s else "")
                           if x) or "no delay"
        how = (f", protocol assignment ({extra}, loss {args.loss:g})"
               if args.assignment == "protocol" else "")
        print(f"{sc.name}: seed {summary['seed']}, policy {policy}, criterion {criterion}, "
              f"{sc.n_agents} agents{how}")
        print(f"{'run':<18}{'swaps':>6}{'V(' + format(sc.snapshot_t_s, 'g') + ' s)':>12}"
              f"{'int sum|d|^2':>14}{'max|d| end':>12}{'closest m':>11}{'filter':>8}"
              f"{'wall s':>8}")
        notes = []
        for name, run in runs.items():
            d = summary[name]
            closest = d["min_separation_m"]
            flag = "" if closest is None or closest >= sc.safety.min_separation_m else " !"
            if closest is None and d["min_separation_note"] not in notes:
                notes.append(d["min_separation_note"])
            filt = (f"{run.safety.get('interventions', 0)}x" if run.safety.get("enabled")
                    else "off")
            cell = f"{closest:>9.3g}" if closest is not None else f"{'-':>9}"
            print(f"{name:<18}{d['n_swaps']:>6}{d['V_at_snapshot']:>12.4g}"
                  f"{d['integral_sum_delta_sq']:>14.4g}{d['final']['max_delta_norm']:>12.3g}"
                  f"{cell}{flag:<2}{filt:>8}{run.wall_s:>8.1f}")
        print(f"closest: the smallest distance between two followers (min_separation_m "
              f"{sc.safety.min_separation_m:g}; ! = below"
              + "".join(f"; - = {n}" for n in notes) + "); filter: interventions")
        if link is not None:
            for name, run in runs.items():
                el = run.est_link or {}
                hz = el.get("horizon_ms")
                print(f"{name}: estimate link {link.delay_s * 1e3:g} ms +- "
                      f"{link.jitter_s * 1e3:g} ms, loss {link.loss:g}, stale "
                      f"{link.stale_s * 1e3:g} ms, horizon "
                      f"{'inf' if hz is None else format(hz, 'g')} ms: {el.get('lost', 0)} "
                      f"samples lost, {el.get('stale_uses', 0)} neighbour-steps stale; "
                      f"estimation error max {max(run.est_err):.3g} m, at the end "
                      f"{run.est_err[-1]:.3g} m")
        print("wrote " + ", ".join(str(p) for p in written))
    return 0
