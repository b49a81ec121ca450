"""``goalswap plot RUN_DIR|FILE.mcap``: a field recording as ``summary.json`` and the same
figures as ``goalswap sim`` (swaps.png, formation.png, lyapunov.png, formation_error.png,
separation.png: the closest pair over time against ``[safety] min_separation_m``).

RUN_DIR is a directory holding ``recording.mcap`` (what ``goalswap up --out RUN_DIR``
writes). The scenario comes from ``--scenario`` or, by default, the copy ``goalswap record
--scenario`` stored in the file. ``--compare-sim`` also runs the lockstep simulator with the
distributed swap protocol (``goalswap sim --assignment protocol``) from the field's own
initial state at mission time 0, at the field's control period, for the field's duration,
draws both on the same V(t) and formation-error figures, and puts the field / sim ratios of
∫Σ‖δ‖² and ∫V, both runs' exchanges and their swap-backs in ``summary.json``'s
``compare_sim`` (:mod:`ground.recording.fidelity`).

Python API (``goalswap up`` calls it in-process): :func:`plot_recording`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from ground.recording.contacts import contacts_from_summary
from ground.recording.fidelity import compare_runs, compare_text
from ground.recording.field_run import (
    FieldData,
    assignment_on,
    field_auction,
    field_contacts,
    field_data,
    field_run,
)
from ground.recording.reader import Recording, RecordingError, load_recording
from ground.sim.engine import RunResult
from gscommon.errors import make_output_dir
from gscommon.scenario import Scenario, load_scenario, parse_scenario
from gscommon.validate import OneLineParser, number

__all__ = ["RECORDING_NAME", "SIM_RUN", "find_recording", "main", "plot_recording",
           "recording_scenario"]

RECORDING_NAME = "recording.mcap"
SIM_RUN = "sim_protocol"  # name of the --compare-sim run in summary.json and the figures


def find_recording(path: str | os.PathLike[str]) -> Path:
    """RUN_DIR -> RUN_DIR/recording.mcap; a file is returned as is (checked to exist)."""
    p = Path(path)
    if p.is_dir():
        f = p / RECORDING_NAME
        if not f.is_file():
            found = sorted(x.name for x in p.glob("*.mcap"))
            hint = f" (found {', '.join(found)}: pass the file)" if found else ""
            raise RecordingError(f"{p}: no {RECORDING_NAME} in this run directory{hint}")
        return f
    if not p.exists():
        raise RecordingError(f"{p}: no such file or run directory")
    return p


def recording_scenario(rec: Recording, scenario_path: str | os.PathLike[str] | None) -> Scenario:
    if scenario_path is not None:
        return load_scenario(Path(scenario_path))
    if rec.scenario_toml is None:
        raise RecordingError(f"{rec.path}: the recording holds no scenario (record with "
                             "--scenario, or pass --scenario FILE)")
    return parse_scenario(rec.scenario_toml, source=f"{rec.path}:scenario.toml")


def _sim_from_field(sc: Scenario, fd: FieldData, assignment_on: bool,
                    mission_start: bool) -> RunResult:
    """The lockstep simulator with the swap protocol from the field's state at t = 0 (the
    vehicles at rest where they held), doing what the field agents did: the auction
    policy's t = 0 auction when the field's ran and was applied (``mission_start``,
    :func:`ground.recording.field_run.field_auction`), so the comparison measures the
    runtime, not the policy. The sim's auction then starts from the identity on the field's
    t = 0 positions, as the field's did from the positions its vehicles held."""
    import numpy as np

    from ground.sim.cli import run_scenario

    t0 = np.array([0.0])
    p, v = fd.positions(t0)[:, 0], fd.velocities(t0)[:, 0]
    ini = dataclasses.replace(sc.initial, positions=p, velocities=v)
    sc0 = dataclasses.replace(sc, initial=ini)
    name = "with_ga" if assignment_on else "without_ga"
    phys = sc.plant.physics_dt_s
    dt = max(phys, round(fd.control_dt_s / phys) * phys)  # the sim steps whole physics steps
    duration = max(dt, round(fd.t_end_s / dt) * dt)
    runs = run_scenario(sc0, [name], sc.assignment.criterion, None, duration, dt,
                        assignment="protocol", mission_start=mission_start)
    res = runs[name]
    res.name = SIM_RUN
    return res


def plot_recording(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                   scenario_path: str | os.PathLike[str] | None = None,
                   compare_sim: bool = False, figures: bool = True,
                   dt_s: float = 0.01) -> dict[str, Any]:
    """Write ``summary.json`` (schema goalswap.summary/1, run "field") and the figures for the
    recording at ``path`` (a RUN_DIR or an .mcap file) into ``out_dir`` (default: the
    recording's directory). Returns the summary. Raises RecordingError / ScenarioError
    (both GoalswapError) with a one-line reason for bad input."""
    from ground.sim.cli import summary_dict

    t_start = time.perf_counter()
    mcap_path = find_recording(path)
    rec = load_recording(mcap_path)
    sc = recording_scenario(rec, scenario_path)
    fd = field_data(rec, sc)
    if compare_sim and fd.late:
        raise RecordingError(f"{mcap_path}: --compare-sim needs the field's state at t = 0, "
                             f"and this recording starts at t = {fd.t_start_s:.2f} s of the "
                             "mission (the recorder joined late)")
    field = field_run(rec, sc, dt_s, "field", fd)
    runs: dict[str, RunResult] = {"field": field}
    on = assignment_on(rec, sc)
    auction = field_auction(rec)
    ran_auction = auction is not None and auction.get("auction") == "agreed"
    if compare_sim:
        runs[SIM_RUN] = _sim_from_field(sc, fd, on, ran_auction)
    control_dt = fd.control_dt_s
    summary = summary_dict(sc, runs, sc.assignment.criterion, None, control_dt,
                           "protocol" if compare_sim else "ideal")
    summary["mode"] = "field"
    summary["assignment"] = "protocol" if on else "off"
    if compare_sim:
        summary["compare_sim"] = {"run": SIM_RUN, "initial_state": "field at t = 0",
                                  "mission_start_auction": ran_auction,
                                  **compare_runs(summary["field"], summary[SIM_RUN])}
    else:
        summary.pop("link", None)
    contacts = field_contacts(rec, fd.offset_s)
    summary["field"]["contacts"] = contacts
    if auction is not None:
        summary["field"]["mission_start_auction"] = auction
    summary["field"]["n_contacts"] = len(contacts_from_summary(summary))
    summary["field"]["wall_s"] = time.perf_counter() - t_start
    t0 = field.t[0] if field.t else 0.0
    summary["field"]["integral_span_s"] = [t0, fd.t_end_s]
    summary["recording"] = {
        "path": str(mcap_path), "swarm": rec.swarm, "truncated": rec.truncated,
        "metadata": rec.metadata, "counts": dict(sorted(rec.counts.items())),
        "mission_s": fd.t_end_s, "starts_at_mission_s": fd.t_start_s, "grid_dt_s": dt_s,
        "delta_from": fd.delta_source,
    }
    if fd.late:
        note = (f"recording starts at t = {fd.t_start_s:.2f} s of the mission (the recorder "
                f"joined late): the series, swaps and integrals cover t = {t0:.2f}-"
                f"{fd.t_end_s:.2f} s only; exchanges before it are not in it")
        summary["recording"]["note"] = note
        if sc.snapshot_t_s < fd.t_start_s:  # not recorded: no value, and why
            summary["field"]["V_at_snapshot"] = None
            summary["field"]["V_at_snapshot_note"] = (
                f"t = {sc.snapshot_t_s:g} s is before the recording starts "
                f"(t = {fd.t_start_s:.2f} s)")
    out = make_output_dir(out_dir if out_dir is not None else mcap_path.parent, "--out")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if figures:
        from ground.sim.figures import write_figures

        write_figures(runs, sc.goals, sc.dim, sc.snapshot_t_s, out, swap_run="field",
                      min_separation_m=sc.safety.min_separation_m,
                      contact_m=2.0 * sc.safety.vehicle_radius_m)
    return summary


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="goalswap plot",
        description="Turn a field recording (RUN_DIR holding recording.mcap, or a .mcap file) "
                    "into summary.json and the same figures as goalswap sim.")
    ap.add_argument("run", help="RUN_DIR (holding recording.mcap) or a .mcap file")
    ap.add_argument("--out", default=None,
                    help="output folder (default: the run directory / the file's folder)")
    ap.add_argument("--scenario", default=None,
                    help="scenario TOML (default: the one stored in the recording)")
    ap.add_argument("--compare-sim", action="store_true",
                    help="also simulate the scenario with the swap protocol from the field's "
                         "initial state and draw both on the same figures")
    ap.add_argument("--dt", type=number(1e-4, 10.0, unit="s", what="a step"), default=0.01,
                    help="resampling step of the series [s] (default 0.01)")
    ap.add_argument("--no-figures", action="store_true", help="write summary.json only")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    s = plot_recording(args.run, args.out, args.scenario, args.compare_sim,
                       not args.no_figures, args.dt)
    if not args.quiet:
        f = s["field"]
        rec = s["recording"]
        t0 = rec["starts_at_mission_s"]
        v0 = f"V(0) {f['series']['V'][0]:.4g}" if not t0 else (
            f"V(t = {f['series']['t'][0]:.2f} s) {f['series']['V'][0]:.4g}")
        span = (f"int V over t = {f['integral_span_s'][0]:.2f}-{f['integral_span_s'][1]:.2f} s"
                if t0 else "int V")
        print(f"{s['scenario']['name']}: field run {rec['mission_s']:.1f} s, "
              f"{s['scenario']['n_agents']} agents, {f['n_swaps']} swaps, "
              f"{v0} -> V(end) {f['final']['V']:.4g}, "
              f"{span} {f['integral_V']:.4g}, max|d| end {f['final']['max_delta_norm']:.3g} m"
              + (" (truncated recording)" if rec["truncated"] else ""))
        if "note" in rec:
            print(f"note: {rec['note']}")
        if f.get("min_separation_m") is not None:
            pair = "-".join(str(x) for x in f["min_separation_pair"])
            print(f"closest pair {pair}: {f['min_separation_m']:.3g} m at "
                  f"t = {f['min_separation_t_s']:.2f} s; {f['n_contacts']} contacts; "
                  f"{f['safety']['interventions']} safety interventions")
        else:
            print(f"closest pair -: {f.get('min_separation_note', 'no pair of followers')}; "
                  f"{f['n_contacts']} contacts")
        if args.compare_sim:
            sim = s[SIM_RUN]
            print(f"sim (protocol): {sim['n_swaps']} swaps, int V {sim['integral_V']:.4g}, "
                  f"int sum|d|^2 {sim['integral_sum_delta_sq']:.4g}; "
                  + compare_text(s["compare_sim"]))
        out = Path(args.out) if args.out else find_recording(args.run).parent
        print(f"wrote {out / 'summary.json'} and figures in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
