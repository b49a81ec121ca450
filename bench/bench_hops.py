"""The swap protocol's per-hop latency in the field: send -> handling by the receiver.

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_hops.py \\
        [--scenario scenarios/pentagon.toml --duration 8] [--runs 3] [--write FILE] [--print]
    .venv/bin/python bench/bench_hops.py --from RUN_DIR [RUN_DIR ...]   # recorded runs

Runs ``goalswap up SCENARIO --headless --duration D`` --runs times (or reads the given run
directories), pools the per-hop latencies every follower measured (agent/runtime/hops.py:
the send stamp rides as the zenoh attachment; each agent's ``agent_stop`` event carries its
samples) and prints, per message kind (prepare, vote, decision = COMMIT/ABORT, ack, query)
and pooled, the count and p50 / p90 / p99 / max in ms: all of them, then by the mission
time of the send in the --phases windows (the start burst, when Example 1's exchanges
happen, and after), which the model keeps as phases.
``--write FILE`` writes the simulator's latency
model (ground/sim/latency.py; ``goalswap sim --latency FILE``); ``--print`` prints it in
the form of latency.py's FIELD_HOPS. Several --scenario options pool their runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from ground.recording.plot import find_recording  # noqa: E402
from ground.recording.reader import load_recording  # noqa: E402
from ground.sim.latency import HOP_KINDS, HopLatency  # noqa: E402
from gscommon.kinds import EventKind  # noqa: E402


def _pct(xs: list[float], q: float) -> float:
    ys = sorted(xs)
    pos = q / 100 * (len(ys) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(ys) - 1)
    return ys[lo] + (ys[hi] - ys[lo]) * (pos - lo)


Hop = tuple[float, float]  # (latency ms, mission time of the send s)


def hops_of_run(run_dir: Path) -> tuple[dict[str, list[Hop]], dict[str, int]]:
    """(samples per kind, counters) pooled over the followers of one recorded run; the
    send's wall time is put on the mission clock by the leader's stamps (as
    ground/recording/field_run.py does)."""
    rec = load_recording(find_recording(run_dir))
    ld = rec.leader
    offset = (float(np.median(ld.stamp_s[ld.running] - ld.t_s[ld.running]))
              if ld is not None and ld.running.any() else float("nan"))
    out: dict[str, list[Hop]] = defaultdict(list)
    counters: dict[str, int] = defaultdict(int)
    stops = 0
    for _, ev in rec.events:
        if ev.kind != EventKind.AGENT_STOP:
            continue
        stops += 1
        hops = ev.data.get("swap_hops")
        if not isinstance(hops, dict):
            counters["agents_without_hops"] += 1
            continue
        for kind, xs in hops.get("samples", {}).items():
            out[kind].extend((float(lat), float(sent) - offset) for lat, sent in xs)
        for kind, n in hops.get("counts", {}).items():
            counters[f"handled_{kind}"] += int(n)
        counters["unstamped"] += int(hops.get("unstamped", 0))
        counters["bad"] += int(hops.get("bad", 0))
    counters["agent_stop_events"] = stops
    return dict(out), dict(counters)


def _fly(scenario: str, duration: float, out: Path) -> None:
    cmd = [str(Path(sys.executable).parent / "goalswap"), "up", scenario, "--headless",
           "--duration", f"{duration:g}", "--no-figures", "--out", str(out)]
    rc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL).returncode
    if rc != 0:  # a degraded run still holds its hops; say so and read them
        up = out / "up.json"
        why = json.loads(up.read_text()).get("result", "") if up.is_file() else ""
        print(f"{out.name}: goalswap up exited {rc}: {why[:160]}", flush=True)


def _table(title: str, samples: dict[str, list[float]]) -> None:
    print(title)
    print(f"  {'hop':<10}{'n':>6}{'p50 ms':>9}{'p90 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    pool = [x for xs in samples.values() for x in xs]
    for kind in (*HOP_KINDS, "all"):
        xs = pool if kind == "all" else samples.get(kind, [])
        if not xs:
            continue
        print(f"  {kind:<10}{len(xs):>6}{_pct(xs, 50):>9.2f}{_pct(xs, 90):>9.2f}"
              f"{_pct(xs, 99):>9.2f}{max(xs):>9.2f}")


def _window(pooled: dict[str, list[Hop]], lo: float, hi: float) -> dict[str, list[float]]:
    return {k: [lat for lat, t in v if lo <= t < hi] for k, v in pooled.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenario to fly (repeatable; default scenarios/pentagon.toml)")
    ap.add_argument("--duration", type=float, action="append", default=None,
                    help="mission seconds per --scenario, in order (default 8)")
    ap.add_argument("--runs", type=int, default=3, help="runs per scenario (default 3)")
    ap.add_argument("--from", dest="from_dirs", nargs="+", type=Path, default=None,
                    help="read these recorded run directories instead of flying")
    ap.add_argument("--keep", type=Path, default=None, help="keep the runs under this folder")
    ap.add_argument("--write", type=Path, default=None, help="write the sim's model (JSON)")
    ap.add_argument("--print", dest="print_model", action="store_true",
                    help="print the model as ground/sim/latency.py's FIELD_HOPS")
    ap.add_argument("--source", default="", help="what to put in the model's source")
    ap.add_argument("--phases", type=float, nargs="*", default=[0.15, 0.25],
                    help="mission times [s] that split the model into phases (default 0.15 "
                         "0.25: the start burst; none = one pooled model)")
    args = ap.parse_args(argv)

    dirs: list[Path] = list(args.from_dirs or [])
    if not dirs:
        scenarios = args.scenario or ["scenarios/pentagon.toml"]
        durations = args.duration or [8.0] * len(scenarios)
        if len(durations) != len(scenarios):
            ap.error("give one --duration per --scenario")
        base = args.keep or Path(tempfile.mkdtemp(prefix="bench_hops_"))
        for sc, dur in zip(scenarios, durations, strict=True):
            for k in range(args.runs):
                out = base / f"{Path(sc).stem}-{k + 1}"
                _fly(sc, dur, out)
                dirs.append(out)
                samples, counters = hops_of_run(out)
                lats = [lat for xs in samples.values() for lat, _ in xs]
                med = statistics.median(lats) if lats else -1.0
                print(f"{out.name}: {len(lats)} hops, median {med:.2f} ms, {counters}",
                      flush=True)
    pooled: dict[str, list[Hop]] = defaultdict(list)
    for d in dirs:
        samples, counters = hops_of_run(d)
        if args.from_dirs:
            print(f"{d}: {sum(len(x) for x in samples.values())} hops, {counters}")
        for kind, xs in samples.items():
            pooled[kind].extend(xs)
    if not any(pooled.values()):
        print("no hop samples: do the agents stamp their swap messages (agent/runtime/hops.py)?")
        return 1
    inf = float("inf")
    _table(f"per-hop latency, send -> handled, {len(dirs)} runs, all:", _window(pooled, -inf,
                                                                                  inf))
    bounds = [-inf, *sorted(args.phases), inf]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        _table(f"  sent at mission time [{lo:g}, {hi:g}) s:", _window(pooled, lo, hi))
    timed = {k: [(lat * 1e-3, t) for lat, t in v] for k, v in pooled.items()}
    model = HopLatency.of_timed(timed, args.phases,
                                args.source or f"bench/bench_hops.py, {len(dirs)} runs")
    if args.write:
        args.write.write_text(json.dumps(model.to_dict(), indent=1))
        print(f"wrote {args.write}")
    if args.print_model:
        print(json.dumps(model.to_dict(), indent=4))
    return 0


if __name__ == "__main__":
    sys.exit(main())
