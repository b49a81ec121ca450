"""How well the field flies compared with the protocol simulation from the same start.

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_fidelity.py \
        [--scenario scenarios/pentagon.toml] [--duration 8] [--runs 5] [--min-gain G] \
        [--policy auction|paper|scenario] [--keep]

Flies ``goalswap up SCENARIO --headless --duration D --compare-sim --no-figures`` --runs
times (Example 1: pentagon, 8 s; Example 2: ``--scenario scenarios/sphere14.toml
--duration 20``) and prints per run, then the medians: the field / protocol-sim ratios of
∫Σ‖δ‖² dt and ∫V dt (``goalswap plot --compare-sim``'s, ground/recording/fidelity.py),
whether the field made the same exchanges as the sim (pairs and order), and the swap-backs
of each. ``--min-gain G`` flies a copy of the scenario with ``[assignment] min_gain = G``
(the copy, the sim from the field's start and the agents all use it). ``--policy``
(default ``auction``, the project's default policy) flies a copy with ``[assignment] policy``
set and the policy's own defaults for criterion, period_s and max_swaps_per_instant
(``scenario``: the file as it is; pentagon.toml keeps ``paper`` for the paper's figures);
with ``auction`` the field runs the mission-start auction and the sim it is compared with
does too, and the run line adds what the auction cost (median per follower: messages sent,
seconds from its freeze to its result; the time the leader's gate waited after every
vehicle was ready; cycles applied). A run whose ``goalswap up`` fails or writes no
comparison is reported and left out of the medians.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ground.recording.fidelity import compare_text

ROOT = Path(__file__).resolve().parents[1]


def with_min_gain(toml: str, min_gain: float) -> str:
    """``toml`` with ``[assignment] min_gain = min_gain`` (replacing one already there)."""
    lines = toml.splitlines()
    out: list[str] = []
    table = ""
    for line in lines:
        head = re.match(r"\s*\[([^\]]+)\]", line)
        if head:
            table = head.group(1).strip()
        if table == "assignment" and re.match(r"\s*min_gain\s*=", line):
            continue
        out.append(line)
        if head and table == "assignment":
            out.append(f"min_gain = {min_gain!r}")
    if not any(re.match(r"\s*\[assignment\]", x) for x in lines):
        raise SystemExit("bench_fidelity: the scenario has no [assignment] table")
    return "\n".join(out) + "\n"


POLICY_KEYS = ("policy", "criterion", "period_s", "max_swaps_per_instant")


def with_policy(toml: str, policy: str) -> str:
    """``toml`` with ``[assignment] policy = policy`` and the lines that policy gives a
    default to (criterion, period_s, max_swaps_per_instant) left out."""
    out: list[str] = []
    table = ""
    for line in toml.splitlines():
        head = re.match(r"\s*\[([^\]]+)\]", line)
        if head:
            table = head.group(1).strip()
        key = re.match(r"\s*(\w+)\s*=", line)
        if table == "assignment" and key and key.group(1) in POLICY_KEYS:
            continue
        out.append(line)
        if head and table == "assignment":
            out.append(f'policy = "{policy}"')
    if "[assignment]" not in toml:
        raise SystemExit("bench_fidelity: the scenario has no [assignment] table")
    return "\n".join(out) + "\n"


def fly(scenario: Path, duration: float, run_dir: Path
        ) -> tuple[int, dict[str, Any] | None, float, dict[str, Any] | None]:
    """One ``goalswap up`` run: its exit status, summary.json's compare_sim, wall time and
    the field's mission-start auction (ground/recording/field_run.py ``field_auction``)."""
    cmd = [sys.executable, "-m", "ground.cli", "up", str(scenario), "--headless",
           "--duration", f"{duration:g}", "--compare-sim", "--no-figures",
           "--out", str(run_dir)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    (run_dir / "up.stdout").write_text(proc.stdout + proc.stderr)
    summary = run_dir / "summary.json"
    cmp = auction = None
    if summary.is_file():
        js = json.loads(summary.read_text())
        cmp = js.get("compare_sim")
        auction = js.get("field", {}).get("mission_start_auction")
    return proc.returncode, cmp, wall, auction


def _auction_text(auc: dict[str, Any] | None, cmp: dict[str, Any], a_sent: list[float],
                  a_dur: list[float], a_wait: list[float]) -> str:
    """The run line's auction part; the figures appended to the lists for the medians."""
    if auc is None:
        return ""
    for xs, key in ((a_sent, "sent_median"), (a_dur, "duration_s_median"), (a_wait, "wait_s")):
        if isinstance(auc.get(key), int | float):
            xs.append(float(auc[key]))
    return (f"; auction {auc.get('auction')}: {auc.get('done')} done, "
            f"{auc.get('cycles_applied', 0)} cycles, sent/agent "
            f"{auc.get('sent_median', 'n/a')}, freeze->result "
            f"{auc.get('duration_s_median', 'n/a')} s, gate wait {auc.get('wait_s')} s, "
            f"sim ran it {cmp.get('mission_start_auction')}")


def _median(xs: list[float]) -> str:
    return f"{statistics.median(xs):.3g}" if xs else "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_fidelity", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios/pentagon.toml")
    ap.add_argument("--duration", type=float, default=8.0, help="mission seconds per run")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--min-gain", type=float, default=None,
                    help="fly a copy of the scenario with [assignment] min_gain = this")
    ap.add_argument("--policy", choices=("auction", "paper", "scenario"), default="auction",
                    help="fly the scenario with this [assignment] policy (default auction, "
                         "the default policy; scenario: as the file says)")
    ap.add_argument("--keep", action="store_true", help="keep the run directories")
    args = ap.parse_args(argv)
    base = Path(tempfile.mkdtemp(prefix="goalswap-fidelity-"))
    scenario = args.scenario.resolve()
    toml = args.scenario.read_text()
    if args.policy != "scenario":
        toml = with_policy(toml, args.policy)
    if args.min_gain is not None:
        toml = with_min_gain(toml, args.min_gain)
    if args.policy != "scenario" or args.min_gain is not None:
        scenario = base / scenario.name
        scenario.write_text(toml)
    print(f"{args.scenario.name}: {args.runs} runs of {args.duration:g} s, policy "
          f"{args.policy}"
          + (f", min_gain {args.min_gain:g}" if args.min_gain is not None else "")
          + f" (run dirs under {base})", flush=True)
    r_d: list[float] = []
    r_v: list[float] = []
    same = backs_field = backs_sim = ok = 0
    a_sent: list[float] = []
    a_dur: list[float] = []
    a_wait: list[float] = []
    for k in range(args.runs):
        run_dir = base / f"run{k + 1}"
        rc, cmp, wall, auc = fly(scenario, args.duration, run_dir)
        if cmp is None or "field_exchanges" not in cmp:
            print(f"run {k + 1}: goalswap up exit {rc}, no comparison "
                  f"(see {run_dir / 'up.stdout'})", flush=True)
            continue
        ok += 1
        d, v = (cmp["integral_sum_delta_sq_ratio_field_over_sim"],
                cmp["integral_V_ratio_field_over_sim"])
        if d is not None:
            r_d.append(d)
        if v is not None:
            r_v.append(v)
        same += bool(cmp["same_exchanges"])
        backs_field += len(cmp["field_swap_backs"])
        backs_sim += len(cmp["sim_swap_backs"])
        back_t = " ".join(f"{'-'.join(map(str, b['agents']))} after {b['after_s']:.2f} s"
                          for b in cmp["field_swap_backs"])
        auc_t = _auction_text(auc, cmp, a_sent, a_dur, a_wait)
        print(f"run {k + 1} (exit {rc}, {wall:.0f} s): {compare_text(cmp)}"
              + (f" [{back_t}]" if back_t else "") + auc_t, flush=True)
    print(f"median of {ok}: field/sim int sum|d|^2 = {_median(r_d)}, int V = {_median(r_v)}; "
          f"same exchanges in {same} of {ok}; swap-backs field {backs_field}, sim {backs_sim}")
    if a_sent or a_wait:
        print(f"auction medians: messages sent per follower {_median(a_sent)}, freeze->result "
              f"{_median(a_dur)} s, gate wait after every vehicle ready {_median(a_wait)} s")
    if not args.keep:
        import shutil

        shutil.rmtree(base, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
