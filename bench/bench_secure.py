"""Example 1 secured vs ``--insecure``, in one go: the same exchanges, the same figures of merit.

    .venv/bin/python bench/bench_secure.py [--duration 15] [--repeat 3] [--keep DIR]

Flies ``goalswap up scenarios/pentagon.toml --headless --duration D`` 2 x --repeat times,
secure (the default: TLS + mutual TLS, user/password, the router's access rules, signed
MAVLink) and ``--insecure`` interleaved (S I S I S I), so that the machine's load drift hits
both alike; every run has its own router port, vehicle UDP ports, swarm name and run
directory. Per run it prints, from that run's ``up.json``, ``summary.json`` and
``recording.mcap`` (ground/recording/reader.py):

* the verdict, the swaps (count and the pairs, in order), ∫V dt and ∫Σ‖δ‖² dt;
* per agent the median over the mission (its first 2 s left out: the swaps and the start)
  of its telemetry's ``cpu_pct`` (% of one core, the agent's own process), and the medians
  over agents of the estimate latency p50/p99 (``lat_p50_ms``/``lat_p99_ms``: a neighbour's
  publish -> this agent's receive) and of the control-loop rate;
* the 1-minute load average before and after the run (2 cores here: figures taken with a
  load above 2 are noisy; compare ratios within one go, not absolute values across goes).

A run whose agents' loop rate median is below 90 Hz (of 100) was starved by other load on
the machine: it is printed and marked, and left out of the medians. Then the medians over
the runs of each variant, the ratios secure / insecure of those medians, the median of the
paired ratios (each secure run over the insecure run right after it), and which exchanges
and final assignments the runs of each variant made (the exchanges' order depends on which
agent's message comes first, secure or not; the final assignment should not). No
assertion on timing: it prints.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ground.launch.processes import free_tcp_port, udp_range_free
from ground.recording.reader import load_recording

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios/pentagon.toml"
N = 5
SETTLE_S = 2.0  # mission seconds left out of the CPU/latency medians (start, swaps)
STARVED_HZ = 90.0  # a run whose agents' loop median is below this measured the machine


@dataclass
class Run:
    label: str  # "secure" | "insecure"
    result: str = "?"
    wall_s: float = 0.0
    load: tuple[float, float] = (0.0, 0.0)  # 1-min load average before, after
    pairs: list[str] = field(default_factory=list)  # "1-4", ... in time order
    final_slots: list[int] = field(default_factory=list)  # agent i's slot at the end
    fig: dict[str, float] = field(default_factory=dict)  # figures of merit (medians)
    cpu_by_agent: dict[int, float] = field(default_factory=dict)


def _udp_offset(used: set[int]) -> int:
    """A free vehicle port offset none of this go's runs had (GCS ports included)."""
    for attempt in range(400):
        off = 20000 + (os.getpid() * 37 + attempt * 211) % 20000
        if off not in used and 18570 + off + N < 65000 and udp_range_free(off, N, gcs=True):
            used.add(off)
            return off
    raise RuntimeError("no free UDP port range for the vehicles")


def fly(label: str, duration_s: float, run_dir: Path, used: set[int]) -> Run:
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "ground.cli", "up", str(SCENARIO), "--headless",
           "--duration", f"{duration_s:g}", "--out", str(run_dir), "--router-port", str(port),
           "--port-offset", str(_udp_offset(used)), "--swarm", f"bsec{port}", "--no-figures"]
    if label == "insecure":
        cmd.append("--insecure")
    run = Run(label)
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=err, text=True)
        samples = _sample_children(proc, duration_s + 180)
        err.seek(0)
        stderr = err.read()
    run.wall_s = time.monotonic() - t0
    run.load = (load0, os.getloadavg()[0])
    try:
        meta = json.loads((run_dir / "up.json").read_text())
        run.result = str(meta.get("result"))
        summary = json.loads((run_dir / "summary.json").read_text())["field"]
    except (OSError, ValueError, KeyError) as exc:
        run.result = f"no up.json/summary.json ({exc}); exit {proc.returncode}: " + \
            (stderr.strip().splitlines() or ["-"])[-1]
        return run
    run.pairs = ["-".join(str(a) for a in sorted(s["agents"])) for s in summary["swaps"]]
    run.final_slots = [int(x) for x in summary["final"]["slot_of_agent"]]
    run.fig.update(swaps=float(summary["n_swaps"]), int_v=summary["integral_V"],
                   int_dsq=summary["integral_sum_delta_sq"],
                   final_d=summary["final"]["max_delta_norm"])
    window = _telemetry(run, run_dir / "recording.mcap")
    if window is not None:
        _process_cpu(run, samples, *window)
    return run


Samples = dict[int, tuple[str, list[tuple[float, int]]]]  # pid -> name, [(wall s, ticks)]


def _child_name(argv: list[str]) -> str:
    """``python -m ground.cli ROLE ...`` -> "router", "recorder", "agent3", ..."""
    if "ground.cli" not in argv or argv.index("ground.cli") + 1 >= len(argv):
        return ""
    role = argv[argv.index("ground.cli") + 1]
    if role == "agent" and "--id" in argv[:-1]:
        return "agent" + argv[argv.index("--id") + 1]
    return {"record": "recorder"}.get(role, role)


def _sample_children(proc: subprocess.Popen[str], timeout_s: float) -> Samples:
    """Until ``proc`` exits: every 0.25 s each child's CPU ticks (utime + stime, /proc)."""
    out: Samples = {}
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None:
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            break
        now = time.time()
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
                if int(stat[1]) != proc.pid:  # field 4: ppid
                    continue
                ticks = int(stat[11]) + int(stat[12])  # fields 14, 15: utime, stime
                if int(d.name) not in out:
                    argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")
                    out[int(d.name)] = (_child_name(argv), [])
            except (OSError, IndexError, ValueError):
                continue
            out[int(d.name)][1].append((now, ticks))
        time.sleep(0.25)
    return out


def _process_cpu(run: Run, samples: Samples, t_from: float, t_to: float) -> None:
    """CPU % of one core of the router, plant, recorder and leader over the mission window
    (wall clock, s): the first and the last /proc sample inside it."""
    hz = os.sysconf("SC_CLK_TCK")
    for name, pts in samples.values():
        inside = [(t, k) for t, k in pts if t_from <= t <= t_to]
        if name in ("router", "plant", "recorder", "leader") and len(inside) >= 2:
            (ta, ka), (tb, kb) = inside[0], inside[-1]
            if tb - ta > 1.0:
                run.fig[f"cpu_{name}"] = (kb - ka) / hz / (tb - ta) * 100


def _telemetry(run: Run, mcap: Path) -> tuple[float, float] | None:
    """Per agent medians of its telemetry over the mission (after SETTLE_S); the medians
    over agents into ``run.fig``. Returns that window (wall clock, s)."""
    rec = load_recording(mcap)
    if rec.leader is None or not rec.leader.running.any():
        run.result += " (no running leader in the recording)"
        return None
    rx_run = rec.leader.rx_ns[rec.leader.running]
    t_from, t_to = int(rx_run[0] + SETTLE_S * 1e9), int(rx_run[-1])
    by_agent: dict[int, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for rx, t in rec.telemetry:
        if t_from <= rx <= t_to:
            s = by_agent[t.agent]
            s["cpu"].append(t.cpu_pct)
            s["hz"].append(t.loop_hz)
            if t.lat_p50_ms >= 0:
                s["lat50"].append(t.lat_p50_ms)
                s["lat99"].append(t.lat_p99_ms)
    per_agent = {a: {k: statistics.median(v) for k, v in s.items() if v}
                 for a, s in sorted(by_agent.items())}
    run.cpu_by_agent = {a: m["cpu"] for a, m in per_agent.items() if "cpu" in m}
    for k in ("cpu", "hz", "lat50", "lat99"):
        vals = [m[k] for m in per_agent.values() if k in m]
        if vals:
            run.fig[k] = statistics.median(vals)
    n_est = sum(int(((e.rx_ns >= t_from) & (e.rx_ns <= t_to)).sum())
                for e in rec.estimates.values())
    run.fig["est_rx"] = n_est / max(1e-9, (t_to - t_from) / 1e9)
    return t_from / 1e9, t_to / 1e9


def _figs(f: dict[str, float]) -> str:
    def g(k: str, fmt: str) -> str:
        return format(f[k], fmt) if k in f else "-"
    return (f"swaps {g('swaps', '.0f')}  intV {g('int_v', '.4f')}  "
            f"intSumD2 {g('int_dsq', '.4f')}  cpu/agent {g('cpu', '5.2f')} %  "
            f"lat p50/p99 {g('lat50', '5.2f')}/{g('lat99', '5.2f')} ms  "
            f"loop {g('hz', '5.1f')} Hz\n      "
            f"recorded estimates {g('est_rx', '4.0f')}/s  cpu router {g('cpu_router', '5.1f')} %"
            f"  plant {g('cpu_plant', '5.1f')} %  recorder {g('cpu_recorder', '5.1f')} %  "
            f"leader {g('cpu_leader', '5.1f')} %")


def _print_run(k: int, run: Run) -> None:
    cpus = " ".join(f"{a}:{c:.1f}" for a, c in run.cpu_by_agent.items()) or "-"
    print(f"run {k} {run.label:8s} {run.result}  wall {run.wall_s:4.1f} s  "
          f"load {run.load[0]:.2f}->{run.load[1]:.2f}\n"
          f"      {_figs(run.fig)}\n"
          f"      pairs {' '.join(run.pairs) or '-'}  final slots of agents 1..{N} "
          f"{run.final_slots or '-'}  cpu % by agent {cpus}", flush=True)


RATIOS = {"cpu": "cpu/agent", "lat50": "lat p50", "lat99": "lat p99", "hz": "loop",
          "est_rx": "recorded est/s", "cpu_router": "router cpu", "cpu_plant": "plant cpu",
          "int_v": "intV", "int_dsq": "intSumD2", "swaps": "swaps"}


def _ratios(r: dict[str, float]) -> str:
    return "  ".join(f"{name} {r[k]:.3f}" for k, name in RATIOS.items() if k in r)


def _medians(runs: list[Run]) -> dict[str, float]:
    keys = sorted(set().union(*(r.fig for r in runs))) if runs else []
    return {k: statistics.median(r.fig[k] for r in runs if k in r.fig) for k in keys}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=15.0, help="mission seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each variant")
    ap.add_argument("--keep", metavar="DIR", default=None,
                    help="keep the run directories in DIR (default: a temporary directory)")
    args = ap.parse_args()
    used: set[int] = set()
    pairs: list[tuple[Run, Run]] = []  # (secure, the insecure run right after it)
    runs: dict[str, list[Run]] = {"secure": [], "insecure": []}
    starved = {"secure": 0, "insecure": 0}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        k = 0
        for _ in range(args.repeat):
            pair: list[Run] = []
            for label in ("secure", "insecure"):
                k += 1
                run = fly(label, args.duration, base / f"{k}-{label}", used)
                _print_run(k, run)
                pair.append(run)
                if run.result != "ok":
                    print("      (not ok: left out of the medians)", flush=True)
                    continue
                if run.fig.get("hz", 0.0) < STARVED_HZ:
                    print(f"      (starved: loop below {STARVED_HZ:g} Hz, the machine's other "
                          f"load took the cores; left out of the medians)", flush=True)
                    starved[label] += 1
                    continue
                runs[label].append(run)
            if all(r in runs[r.label] for r in pair):
                pairs.append((pair[0], pair[1]))
    med = {label: _medians(rs) for label, rs in runs.items()}
    for label, rs in runs.items():
        loads = [x for r in rs for x in r.load]
        print(f"median {label:8s} ({len(rs)} ok runs, {starved[label]} starved, "
              f"load {min(loads, default=0):.2f}..{max(loads, default=0):.2f})  "
              f"{_figs(med[label])}", flush=True)
    s, i = med["secure"], med["insecure"]
    ratio = {k: s[k] / i[k] for k in s if k in i and i[k]}
    print("ratio secure/insecure of the medians  " + _ratios(ratio), flush=True)
    # each secure run against the insecure run right after it: a load that drifts during
    # the go then biases every pair the same small way instead of the medians' order
    paired = {k: statistics.median(a.fig[k] / b.fig[k] for a, b in pairs)
              for k in RATIOS if all(k in a.fig and b.fig.get(k) for a, b in pairs)}
    if pairs:
        print(f"median of the {len(pairs)} paired ratios (run 2k-1 / run 2k)  " +
              _ratios(paired), flush=True)
    for what, of in (("exchanges", lambda r: " ".join(r.pairs)),
                     ("final slots", lambda r: str(r.final_slots))):
        by = {label: sorted({of(r) for r in rs}) for label, rs in runs.items()}
        print(f"{what} of the ok runs: " + "; ".join(f"{label} {v}" for label, v in by.items()),
              flush=True)


if __name__ == "__main__":
    main()
