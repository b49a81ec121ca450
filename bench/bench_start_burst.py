"""The CPU burst around mission start, per process, from the kernel's schedstat.

    .venv/bin/python bench/bench_start_burst.py [SCENARIO] [--repeat 3] [--duration 1.5]
                                                [--period-ms 10] [--bin-ms 250]

Each run is ``goalswap up SCENARIO --headless --no-figures --duration D`` (default
scenarios/pentagon.toml, D = 1.5 s of mission time). Beside it this script samples
``/proc/<pid>/task/*/schedstat`` (on-CPU ns, run-queue wait ns) of every thread of every
process of the run every ``--period-ms``; after the run it reads the mission start (the
wall clock at mission t = 0, from the leader's samples in the run's recording) and prints,
in bins of ``--bin-ms`` from 1 s before to 1 s after the start:

* ``all``: CPU of every thread of the run's processes, % of one core (200 % = both cores of
  this machine);
* ``agent``: CPU per follower process, median and max over followers, and the medians of
  its main thread's (our tick, the event loop) and its other threads' (zenoh's);
* ``wait``: run-queue wait per follower (time its threads were runnable but not running,
  summed over threads), ms in the bin, median and max;
* the CPU of each other process of the run (router, plant, leader, recorder, up).

and, from each follower's ``agent_stop`` counters, the zenoh declarations it made before
the mission and from the start to the end of the run (``decl_*``/``undecl_*`` counters of
agent/runtime/endpoints.py, ``_pre``/``_run``) and the exchanges committed (time, pair).
With ``--repeat K`` the last block gives the medians over the runs. The sampler's own CPU
is printed too (it shares the 2 cores with the swarm).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ground.recording.reader import load_recording
from gscommon.kinds import EventKind
from gscommon.wire import Event

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class _Proc:
    name: str  # "agent3", "leader", "plant", "router", "recorder", "up", ...
    fds: dict[int, int] = field(default_factory=dict)  # tid -> open schedstat fd
    kinds: dict[int, str] = field(default_factory=dict)  # tid -> "main", "tx", "rx", ...
    gone_ns: list[int] = field(default_factory=lambda: [0, 0])  # exited threads' cpu, wait


def _thread_kind(pid: int, tid: int) -> str:
    """"main" for the process's own thread, else its name without a ``-<n>`` suffix
    (zenoh's runtime threads are ``tx-0``, ``rx-1``, ``app-0``, ``net-0``, ``acc-0``)."""
    if tid == pid:
        return "main"
    try:
        comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
    except OSError:
        return "?"
    head, _, tail = comm.rpartition("-")
    return head if head and tail.isdigit() else comm


@dataclass
class Samples:
    """Per process name: a list of (wall s, cpu ns, wait ns, main thread's cpu ns) summed
    over its threads (threads that exited keep their last values: the sums never go
    back)."""

    series: dict[str, list[tuple[float, int, int, int]]] = field(
        default_factory=lambda: defaultdict(list))
    sampler_cpu_s: float = 0.0
    wall_s: float = 0.0


def _name(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    args = [a.decode(errors="replace") for a in argv if a]
    if "ground.cli" not in args:
        return "up" if any(a.endswith("goalswap") for a in args[:2]) else None
    sub = args[args.index("ground.cli") + 1] if args.index("ground.cli") + 1 < len(args) else ""
    if sub == "agent" and "--id" in args:
        return f"agent{args[args.index('--id') + 1]}"
    return sub or None


def _children(root: int) -> set[int]:
    """``root`` and its descendants (by the ppid field of /proc/<pid>/stat)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            parent[int(d)] = int(stat.rpartition(")")[2].split()[1])
    out, todo = {root}, [root]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in out:
                out.add(c)
                todo.append(c)
    return out


class Sampler(threading.Thread):
    """Reads every thread's schedstat every ``period_s`` (re-scanning the process tree and
    its threads every ``rescan_s``) until :meth:`stop`."""

    def __init__(self, root_pid: int, period_s: float, rescan_s: float = 0.2) -> None:
        super().__init__(daemon=True)
        self.root, self.period_s, self.rescan_s = root_pid, period_s, rescan_s
        self.procs: dict[int, _Proc] = {}
        self.last: dict[tuple[int, int], tuple[int, int]] = {}  # (pid, tid) -> cpu, wait
        self.out = Samples()
        self._halt = threading.Event()

    def stop(self) -> Samples:
        self._halt.set()
        self.join()
        return self.out

    def _rescan(self) -> None:
        for pid in _children(self.root):
            pr = self.procs.get(pid)
            if pr is None:
                if (name := _name(pid)) is None:
                    continue
                pr = self.procs[pid] = _Proc(name)
            try:
                tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
            except OSError:
                continue
            for tid in tids:
                if tid not in pr.fds:
                    try:
                        pr.fds[tid] = os.open(f"/proc/{pid}/task/{tid}/schedstat", os.O_RDONLY)
                        pr.kinds[tid] = _thread_kind(pid, tid)
                    except OSError:
                        pass

    def _sample(self, now: float) -> None:
        per: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])
        for pid, pr in self.procs.items():
            for tid, fd in list(pr.fds.items()):
                try:
                    f = os.pread(fd, 64, 0).split()
                    cw = (int(f[0]), int(f[1]))
                    self.last[(pid, tid)] = cw
                except (OSError, IndexError, ValueError):  # the thread is gone: keep its
                    os.close(fd)  # last totals, so the sums never go back
                    del pr.fds[tid]
                    last = self.last.pop((pid, tid), (0, 0))
                    pr.gone_ns[0] += last[0]
                    pr.gone_ns[1] += last[1]
                    continue
                acc = per[pr.name]
                acc[0] += cw[0]
                acc[1] += cw[1]
                if tid == pid:
                    acc[2] += cw[0]
                if pr.name.startswith("agent"):  # per thread kind: "agent3:tx"
                    per[f"{pr.name}:{pr.kinds.get(tid, '?')}"][0] += cw[0]
            per[pr.name][0] += pr.gone_ns[0]
            per[pr.name][1] += pr.gone_ns[1]
        for name, (cpu, wait, main) in per.items():
            self.out.series[name].append((now, cpu, wait, main))

    def run(self) -> None:
        t_cpu, t0 = time.thread_time(), time.time()
        next_scan = 0.0
        nxt = time.monotonic()
        while not self._halt.is_set():
            m = time.monotonic()
            if m >= next_scan:
                self._rescan()
                next_scan = m + self.rescan_s
            self._sample(time.time())
            nxt += self.period_s
            time.sleep(max(0.0, nxt - time.monotonic()))
        for pr in self.procs.values():
            for fd in pr.fds.values():
                os.close(fd)
        self.out.sampler_cpu_s = time.thread_time() - t_cpu
        self.out.wall_s = time.time() - t0


def _at(series: list[tuple[float, int, int, int]], t: float) -> tuple[int, int, int] | None:
    """Cumulative (cpu, wait, main thread's cpu) ns at wall time ``t`` (the last sample at
    or before it)."""
    best = None
    for s in series:
        if s[0] > t:
            break
        best = (s[1], s[2], s[3])
    return best


def bins(samples: Samples, t0_wall: float, bin_s: float,
         span_s: float = 1.0) -> list[dict[str, float]]:
    """Per bin [a, b) relative to the mission start ``t0_wall``: all %, agent % (median,
    max; its main thread's and its other — zenoh — threads' medians), run-queue wait ms per
    agent (median, max), and the CPU % of each other process (``p_<name>``)."""
    out = []
    n = round(2 * span_s / bin_s)
    for k in range(n):
        a, b = t0_wall - span_s + k * bin_s, t0_wall - span_s + (k + 1) * bin_s
        tot, ag_cpu, ag_wait, ag_main = 0.0, [], [], []
        other: dict[str, float] = {}
        kinds: dict[str, list[float]] = defaultdict(list)
        for name, ser in samples.series.items():
            x, y = _at(ser, a), _at(ser, b)
            if x is None or y is None:
                continue
            cpu = (y[0] - x[0]) / 1e9 / bin_s * 100.0
            if ":" in name:
                kinds[f"t_{name.partition(':')[2]}"].append(cpu)
                continue
            tot += cpu
            if name.startswith("agent"):
                ag_cpu.append(cpu)
                ag_wait.append((y[1] - x[1]) / 1e6)
                ag_main.append((y[2] - x[2]) / 1e9 / bin_s * 100.0)
            else:
                other[f"p_{name}"] = cpu

        out.append({"from_s": a - t0_wall, "all": tot,
                    "agent_main": statistics.median(ag_main) if ag_main else float("nan"),
                    "agent_zenoh": (statistics.median(c - m for c, m in zip(ag_cpu, ag_main,
                                                                           strict=True))
                                    if ag_cpu else float("nan")),
                    **other, **{k: statistics.median(v) for k, v in kinds.items()},
                    "agent_med": statistics.median(ag_cpu) if ag_cpu else float("nan"),
                    "agent_max": max(ag_cpu, default=float("nan")),
                    "wait_med": statistics.median(ag_wait) if ag_wait else float("nan"),
                    "wait_max": max(ag_wait, default=float("nan"))})
    return out


def _declarations(rec_events: list[tuple[int, Event]]) -> dict[str, list[int]]:
    """Per ``decl_*``/``undecl_*``/``leader_*`` counter: its value in each follower's
    agent_stop (a follower that never counted one has 0)."""
    stops = [ev.data.get("counters") or {} for _, ev in rec_events
             if ev.kind == EventKind.AGENT_STOP]
    keys = {k for c in stops for k in c if k.startswith(("decl_", "undecl_", "leader_"))}
    return {k: [int(c.get(k, 0)) for c in stops] for k in sorted(keys)}


def _swaps(rec_events: list[tuple[int, Event]]) -> list[str]:
    """The committed exchanges, ``a<->b@t`` (mission time of the initiator's record)."""
    seen: dict[object, str] = {}
    for _, ev in rec_events:
        if ev.kind == EventKind.SWAP and (txn := ev.data.get("txn")) not in seen:
            a, b = ev.data.get("agents", ("?", "?"))
            seen[txn] = f"{a}<->{b}@{ev.data.get('t', float('nan')):.3f}s"
    return list(seen.values())


@dataclass
class RunResult:
    bins: list[dict[str, float]]
    decl: dict[str, list[int]]
    swaps: list[str]
    sampler_pct: float


def one_run(scenario: str, duration_s: float, period_s: float, bin_s: float,
            tmp: Path, run: int) -> RunResult:
    out_dir = tmp / f"run{run}"
    cmd = [str(ROOT / ".venv/bin/goalswap"), "up", scenario, "--headless", "--no-figures",
           "--duration", f"{duration_s:g}", "--out", str(out_dir)]
    with open(tmp / f"up{run}.log", "wb") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        sampler = Sampler(p.pid, period_s)
        sampler.start()
        try:
            rc = p.wait(timeout=180)
        finally:
            samples = sampler.stop()
            if p.poll() is None:
                p.kill()
    rec = load_recording(out_dir / "recording.mcap")
    ld = rec.leader
    if rc != 0 or ld is None or not ld.running.any():
        raise SystemExit(f"run {run}: goalswap up exited {rc} without a running mission; "
                         f"see {tmp / f'up{run}.log'}")
    on = ld.running
    t0_wall = float(statistics.median((ld.stamp_s[on] - ld.t_s[on]).tolist()))
    return RunResult(bins(samples, t0_wall, bin_s), _declarations(rec.events),
                     _swaps(rec.events),
                     100.0 * samples.sampler_cpu_s / max(samples.wall_s, 1e-9))


def _print_bins(rows: list[dict[str, float]], bin_s: float) -> None:
    procs = sorted(k for k in rows[0] if k.startswith("p_"))
    print(f"  {'bin [s]':>14} {'all %':>6} {'agent % med/max':>15} {'main/other':>11} "
          f"{'rq wait ms':>13} " + " ".join(f"{k[2:]:>8}" for k in procs))
    for r in rows:
        print(f"  {r['from_s']:+6.2f}..{r['from_s'] + bin_s:+6.2f} {r['all']:6.1f} "
              f"{r['agent_med']:7.1f}/{r['agent_max']:<7.1f} "
              f"{r['agent_main']:5.1f}/{r['agent_zenoh']:<5.1f} "
              f"{r['wait_med']:6.0f}/{r['wait_max']:<6.0f} "
              + " ".join(f"{r.get(k, float('nan')):8.1f}" for k in procs))
    kinds = sorted(k for k in rows[0] if k.startswith("t_") and k != "t_main")
    print(f"  {'agent threads':>14} (median over followers, % of a core) "
          + " ".join(f"{k[2:]:>7}" for k in kinds))
    for r in rows:
        print(f"  {r['from_s']:+6.2f}..{r['from_s'] + bin_s:+6.2f} {'':37}"
              + " ".join(f"{r.get(k, float('nan')):7.2f}" for k in kinds))


def _summary(rows: list[dict[str, float]], bin_s: float) -> str:
    before = [r for r in rows if r["from_s"] + bin_s <= -0.5 + 1e-9]
    burst = [r for r in rows if -1e-9 <= r["from_s"] < 0.5 - 1e-9]
    return (f"all {statistics.median(r['all'] for r in before):.0f} % before (-1..-0.5 s) vs "
            f"{max(r['all'] for r in burst):.0f} % peak in 0..0.5 s; agent peak "
            f"{max(r['agent_max'] for r in burst):.1f} %; rq wait peak "
            f"{max(r['wait_max'] for r in burst):.0f} ms per {bin_s * 1e3:.0f} ms bin")


def _decl_line(decl: dict[str, list[int]]) -> str:
    return ", ".join(f"{k}={statistics.median(v):g}" for k, v in sorted(decl.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/pentagon.toml")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=1.5, help="mission seconds per run")
    ap.add_argument("--period-ms", type=float, default=10.0)
    ap.add_argument("--bin-ms", type=float, default=250.0)
    args = ap.parse_args(argv)
    bin_s = args.bin_ms / 1e3
    runs: list[RunResult] = []
    with tempfile.TemporaryDirectory(prefix="burst") as td:
        for k in range(args.repeat):
            r = one_run(args.scenario, args.duration, args.period_ms / 1e3, bin_s, Path(td), k)
            runs.append(r)
            print(f"run {k + 1}: sampler {r.sampler_pct:.1f} % of a core; exchanges "
                  f"{' '.join(r.swaps) or '-'}")
            _print_bins(r.bins, bin_s)
            print("  " + _summary(r.bins, bin_s))
            print("  declarations, median over followers: " + _decl_line(r.decl))
            sys.stdout.flush()
    if len(runs) > 1:
        med = [{key: statistics.median(r.bins[i].get(key, float("nan")) for r in runs)
                for key in runs[0].bins[0]} for i in range(len(runs[0].bins))]
        print(f"median of {len(runs)} runs:")
        _print_bins(med, bin_s)
        print("  " + _summary(med, bin_s))
        pooled: dict[str, list[int]] = defaultdict(list)
        for r in runs:
            for key, v in r.decl.items():
                pooled[key].extend(v)
        print("  declarations, median over followers and runs: " + _decl_line(pooled))
    return 0


if __name__ == "__main__":
    sys.exit(main())
