"""A longer soak of the fault campaign: ``--n`` faults drawn at random (seeded) from the
campaign's cases (ground/faults/cases.py; the network partition too when run as root),
each on a fresh swarm, with the impairment seeds drawn as well; per-case figures as they
come and a summary table per kind of fault at the end.

    .venv/bin/python bench/fault_soak.py --n 100 [--seed 1] [--out runs/soak]
    python3 dev.py faults --soak 100

A benchmark, not a test: it exits 1 when any case failed, but the figures depend on the
machine's load (each case is ~20-40 s of wall time on 2 cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import random
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from ground.faults.cases import CASES
from ground.faults.harness import CaseResult, CaseSpec, run_case
from ground.faults.netns import netns_unavailable, run_partition_case

ROOT = Path(__file__).resolve().parents[1]
PENTAGON = str(ROOT / "scenarios" / "pentagon.toml")


def _reseeded(spec: CaseSpec, rng: random.Random) -> CaseSpec:
    """An impairment case with a fresh seed (the other cases have nothing random)."""
    args = tuple(a.replace("seed=7", f"seed={rng.randrange(1 << 30)}")
                 for a in spec.agent_args)
    return dataclasses.replace(spec, agent_args=args)


def _fmt(xs: list[float], how: str) -> str:
    if not xs:
        return "-"
    val = {"mean": statistics.fmean(xs), "max": max(xs), "min": min(xs)}[how]
    return f"{val:.2f}"


def summary(results: list[CaseResult]) -> str:
    rows: dict[str, list[CaseResult]] = defaultdict(list)
    for r in results:
        rows[r.spec.name].append(r)
    head = (f"{'case':<20} {'runs':>4} {'pass':>4} {'detect s':>9} {'safe s':>7} "
            f"{'reconv s':>8} {'min dist m':>10} {'slot viol':>9}")
    lines = [head, "-" * len(head)]
    for name, rs in rows.items():
        fs = [r.verdict.figures for r in rs if r.verdict is not None]
        det = [f.detection_s for f in fs if f.detection_s is not None]
        rec = [f.reconverge_s for f in fs if f.reconverge_s is not None]
        never = sum(1 for f in fs if f.reconverge_s is None)
        lines.append(
            f"{name:<20} {len(rs):>4} {sum(r.ok for r in rs):>4} {_fmt(det, 'mean'):>9} "
            f"{_fmt([f.safe_s for f in fs], 'max'):>7} "
            f"{_fmt(rec, 'mean') + ('*' if never else ''):>8} "
            f"{_fmt([f.min_distance_m for f in fs], 'min'):>10} "
            f"{sum(f.slot_violations for f in fs):>9}")
    lines.append("detect: mean; safe: max; reconv: mean of the runs that reconverged (* = some "
                 "never did); min dist: min over runs; slot viol: total samples")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10, help="number of faults (10)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="keep the run directories here")
    ap.add_argument("--only", nargs="*", default=None, help="draw from these cases only")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"--n: expected at least 1, found {args.n}")
    names = list(args.only or CASES)
    unknown = [n for n in names if n not in CASES and n != "partition"]
    if unknown:
        ap.error(f"--only: unknown cases {unknown}; expected some of {list(CASES)} or partition")
    why = netns_unavailable() if args.only is None or "partition" in names else "not asked"
    if not why and "partition" not in names:
        names.append("partition")
    rng = random.Random(args.seed)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="goalswap-soak-"))
    print(f"soak: {args.n} faults from {names} (seed {args.seed}); runs in {out}"
          + (f"; partition skipped: {why}" if why and "partition" not in names else ""),
          flush=True)
    results = []
    t0 = time.monotonic()
    for k in range(args.n):
        name = rng.choice(names)
        work = out / f"{k:03d}"
        if name == "partition":
            r = run_partition_case(work, PENTAGON)
        else:
            r = run_case(_reseeded(CASES[name], rng), work, PENTAGON)
        results.append(r)
        print(f"[{k + 1}/{args.n}] {name}: {r.line()}", flush=True)
    print(f"\n{summary(results)}\n{sum(r.ok for r in results)}/{len(results)} passed in "
          f"{time.monotonic() - t0:.0f} s", flush=True)
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
