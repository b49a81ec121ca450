"""Field runtime cost: real router + plant + leader + N agent processes on this machine.

    .venv/bin/python bench/bench_agent.py [--n 5 14 30] [--window 10] [--repeat 3]
                                          [--profile] [--router-boost-ab]

For each N (5 = scenarios/pentagon.toml; other N = a generated 2-D grid, double
integrators) it waits for the mission clock, lets it run, then reports over a --window
of mission time the medians across agents of: CPU per agent (% of one core, the agent's
own process_time), control-loop rate, tick lateness p50/p99, estimate latency
publish -> receive p50/p99, estimates received per second, and application payload bytes
per second each agent publishes (estimates + telemetry; zenoh framing not included).
After the runs of an N, a line pools every run's swap transactions: commit latency
(initiation -> the partner applied) p50/p90/p99/max, split at the initiator's commit
(PREPARE + votes | COMMIT), and the aborts by reason; a second line pools the per-hop
latencies every agent measured (send stamp -> handled, agent/runtime/hops.py, from the
agents' ``agent_stop`` events) per message kind, with the swap messages they sent and the
timer repeats their retransmission backoff held back (agent/runtime/swapper.py).
--cmd-rtt adds ground-command round trips in the window (cmd -> ack: how long an agent
takes to act on a message it was sent, once the start-up burst is over).

During the same window bench/baseline_loop.py (a bare asyncio 100 Hz loop with a zenoh
session on the swarm's router) runs beside the swarm, so the machine's load affects both
alike; each line shows its CPU and the ratio agent / baseline. With --repeat K every N
runs K times and a last line gives the medians over the runs. --profile sets
GOALSWAP_TICK_PROFILE in the agents and adds the medians of their per-phase tick CPU
(us per tick; agent/runtime/tickprof.py). Each run also prints the run-queue wait of the
agents, router, plant and leader (schedstat: time runnable but not running, ms per s) in
the mission's first 2 s and in the window. The router runs at nice -10 (its autogroup;
ground/launch/processes.py start_swarm, as goalswap up runs it); --router-boost-ab runs
each repeat with it at nice 0, then boosted; --boost PROC,... boosts other processes too.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh

from agent.runtime.zsession import open_session
from ground.launch.processes import (
    Procs,
    SwarmPorts,
    free_tcp_port,
    free_udp_offset,
    start_swarm,
    wait_for,
)
from ground.monitor.watch import SwarmWatch
from ground.scenario_gen import generate
from gscommon.keys import Keys
from gscommon.wire import Command, CommandAck, Event, WireError, decode, encode

ROOT = Path(__file__).resolve().parents[1]


def _baseline(endpoint: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, str(ROOT / "bench/baseline_loop.py"), "--zenoh",
                             endpoint, "--seconds", f"{seconds:.1f}"], stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)


def _profile(procs: Procs, n: int) -> dict[str, float]:
    """Medians over agents of the last tick profile each logged."""
    vals: dict[str, list[float]] = defaultdict(list)
    for i in range(1, n + 1):
        lines = [ln for ln in procs.log(f"agent{i}").splitlines() if "tick profile" in ln]
        if lines:
            for k, v in re.findall(r"([\w+]+)=([\d.]+)", lines[-1]):
                vals[k].append(float(v))
    return {k: statistics.median(v) for k, v in vals.items()}


def _sched(procs: Procs) -> tuple[float, dict[str, tuple[int, int]]]:
    """(monotonic s, per child process: on-CPU ns and run-queue wait ns summed over its
    threads, from /proc/<pid>/task/*/schedstat, the kernel's scheduler statistics, as
    bench/bench_start_burst.py samples them; threads gone since are not counted)."""
    out: dict[str, tuple[int, int]] = {}
    for name, p in procs.procs.items():
        cpu = wait = 0
        with contextlib.suppress(OSError):
            for task in Path(f"/proc/{p.pid}/task").iterdir():
                with contextlib.suppress(OSError, ValueError):
                    c, w, _ = (task / "schedstat").read_text().split()
                    cpu, wait = cpu + int(c), wait + int(w)
        out[name] = (cpu, wait)
    return time.monotonic(), out


def _wait_line(label: str, a: tuple[float, dict[str, tuple[int, int]]],
               b: tuple[float, dict[str, tuple[int, int]]]) -> str:
    """Run-queue wait between two :func:`_sched` samples, ms per s (1000 = one thread
    runnable but waiting all the time): the agents' median and max, router, plant, leader."""
    dt = max(1e-3, b[0] - a[0])

    def w(name: str) -> float:
        return (b[1].get(name, (0, 0))[1] - a[1].get(name, (0, 0))[1]) / 1e6 / dt
    agents = sorted(w(k) for k in b[1] if k.startswith("agent"))
    med = statistics.median(agents) if agents else -1.0
    return (f"{label} agents median {med:.0f} max {agents[-1] if agents else -1:.0f}, router "
            f"{w('router'):.0f}, plant {w('plant'):.0f}, leader {w('leader'):.0f}")


def _boost(procs: Procs, names: Iterable[str], nice: int = -10) -> None:
    """Raise the scheduling priority of the named children's autogroups (each child has a
    session of its own, and Linux shares CPU between session autogroups before nice
    values count; as ground/launch/up.py does for the plant). Needs root or
    CAP_SYS_NICE."""
    for name in names:
        p = procs.procs.get(name)
        if p is None:
            raise SystemExit(f"--boost: no process {name!r}; expected one of "
                             f"{', '.join(procs.procs)}")
        try:
            Path(f"/proc/{p.pid}/autogroup").write_text(f"{nice}\n")
        except OSError as exc:
            raise SystemExit(f"--boost {name}: cannot raise its autogroup's priority "
                             f"({exc}); needs root or CAP_SYS_NICE") from None


def bench(n: int, window_s: float, tmp: Path, run: int = 0,
          agent_args: tuple[str, ...] = (),
          swaps: SwapTimes | None = None, cmd_rtt: bool = False,
          boost: tuple[str, ...] = (), router_boost: bool = True) -> dict[str, float]:
    """Start a swarm of ``n``, measure ``window_s`` of its mission, print one line; returns
    the medians (keys as :func:`_line` reads them, ``prof_*`` with --profile); the run's
    swap transactions (and with ``cmd_rtt`` its command round trips) are added to
    ``swaps``."""
    scen = _scenario_for(n, tmp)
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(n), f"bench{port}")
    procs = Procs(tmp / f"logs{n}_{run}")
    t_start = time.monotonic()
    session = watch = None
    try:
        start_swarm(procs, scen, n, ports, agent_args=agent_args,
                    plant_args=["--hover-altitude-m", "10"], router_boost=router_boost)
        _boost(procs, boost)
        wait_for(lambda: "listening" in procs.log("router"), 20, "router")
        session = open_session("client", [ports.endpoint])
        watch = SwarmWatch(session, Keys(ports.swarm), count_bytes=True)
        wait_for(lambda: watch.mission_time_s() > 0, 60 + 8 * n, "mission start")
        s0 = _sched(procs)
        ready_s = time.monotonic() - t_start
        wait_for(lambda: watch.mission_time_s() > 2.0, 30, "2 s of mission")  # settle
        s1 = _sched(procs)
        watch.drain()
        watch.bytes_by_key.clear()  # (events are kept: swaps happen early in the mission)
        probe = _probe(ports.endpoint, ports.swarm, window_s) if cmd_rtt else None
        med = _measure(watch, ports.endpoint, window_s) | {"ready": ready_s}
        waits = (_wait_line("run-queue wait ms/s, mission 0-2 s:", s0, s1) + ";  "
                 + _wait_line("window:", s1, _sched(procs)))
        if swaps is not None:
            swaps.add(watch.events)
            if probe is not None:
                out, _ = probe.communicate(timeout=30)
                swaps.cmd_rtt.extend(json.loads(out.strip().splitlines()[-1]))
        print(_line(n, med) + f"  ready after {ready_s:4.1f} s  swaps {int(med['swaps'])}  "
              f"dead {sorted(procs.dead()) or '-'}\n      {waits}", flush=True)
    finally:
        agents = [f"agent{i}" for i in range(1, n + 1)]
        procs.stop(order=agents, only=agents)  # the router still up: their agent_stop events
        if watch is not None and swaps is not None:  # carry their hops and counters
            t_stop = time.monotonic()
            while time.monotonic() - t_stop < 5.0 and sum(
                    e.kind == "agent_stop" for e in watch.events) < n:  # queued in a busy router
                time.sleep(0.1)
                watch.drain()
            swaps.add_stops(watch.events)
        procs.stop()
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
    prof = _profile(procs, n)
    if prof:
        print("      tick profile (us/tick): " + " ".join(f"{k}={v:.0f}" for k, v in prof.items()
                                                        if k not in ("thread", "process")),
              flush=True)
        med.update({f"prof_{k}": v for k, v in prof.items()})
    return med


def _scenario_for(n: int, tmp: Path) -> str:
    """Example 1 for n = 5, else a generated 2-D grid of n (written into ``tmp``).

    The grid keeps the paper's policy, as pentagon.toml does: with the default ``auction``
    policy the followers' mission-start auction puts the grid on its optimum before t = 0
    and the online protocol has no exchange left to time (measured: 0 swaps at N = 14)."""
    if n == 5:
        return str(ROOT / "scenarios/pentagon.toml")
    scen = tmp / f"grid{n}.toml"
    text = generate("grid", n, 2, duration_s=600.0)
    if "\n[assignment]\n" not in text:
        raise RuntimeError("bench_agent: the generated grid has no [assignment] table")
    scen.write_text(text.replace("\n[assignment]\n", '\n[assignment]\npolicy = "paper"\n', 1))
    return str(scen)


def _probe(endpoint: str, swarm: str, seconds: float) -> subprocess.Popen[str]:
    """This script's --probe mode in its own process (the bench's own session receives
    every sample of the swarm: at N = 14 its acks queued behind them for seconds)."""
    return subprocess.Popen([sys.executable, __file__, "--probe", endpoint, swarm,
                             f"{seconds:.1f}"], stdout=subprocess.PIPE, text=True, cwd=ROOT)


def _run_probe(endpoint: str, swarm: str, seconds: float) -> None:
    """--probe: a command every ~0.24 s for ``seconds``; prints the round trips [ms] as
    JSON."""
    session = open_session("client", [endpoint])
    probe = CommandProbe(session, Keys(swarm))
    time.sleep(0.5)  # declarations propagate
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        time.sleep(0.25 - 0.0137 * (k % 2))  # not a multiple of the 10 ms tick
        probe.send()
        k += 1
    time.sleep(0.5)
    probe.close()
    print(json.dumps([round(x, 3) for x in probe.rtt_ms]), flush=True)
    session.close()


class CommandProbe:
    """Ground-command round trips [ms]: a ``pause`` (acked at once, acting on nothing the
    window measures once the mission's first exchanges are over) put on ``cmd`` with a
    fresh seq, to the ``ack/<id>`` of every agent, received by a callback here. Two hops,
    the same path as a swap message's: the time the agent takes to act on a message it
    was sent (at its next tick, or on arrival)."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self._pub = session.declare_publisher(keys.cmd(),
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        self._sub = session.declare_subscriber(keys.ack("*"), self._on_ack)
        self._sent: dict[int, float] = {}
        self.rtt_ms: list[float] = []

    def _on_ack(self, sample: zenoh.Sample) -> None:  # zenoh thread
        t = time.monotonic()
        with contextlib.suppress(WireError):
            ack = decode(sample.payload.to_bytes())
            if isinstance(ack, CommandAck) and (t0 := self._sent.get(ack.seq)) is not None:
                self.rtt_ms.append((t - t0) * 1000)

    def send(self) -> None:
        seq = time.time_ns() // 1000
        self._sent[seq] = time.monotonic()
        self._pub.put(encode(Command("pause", seq)))

    def close(self) -> None:
        self._sub.undeclare()
        self._pub.undeclare()


def _measure(watch: SwarmWatch, endpoint: str, window_s: float) -> dict[str, float]:
    """Medians over ``window_s`` of the agents' telemetry, with the baseline loop running
    beside them, their payload bytes and the swap latencies."""
    base = _baseline(endpoint, window_s)
    samples: dict[str, list[float]] = defaultdict(list)
    t0 = time.monotonic()
    while time.monotonic() - t0 < window_s:
        time.sleep(1.0)
        watch.drain()
        for t in watch.telemetry.values():
            samples["cpu"].append(t.cpu_pct)
            samples["hz"].append(t.loop_hz)
            samples["late50"].append(t.late_p50_ms)
            samples["late99"].append(t.late_p99_ms)
            if t.lat_p50_ms >= 0:
                samples["lat50"].append(t.lat_p50_ms)
                samples["lat99"].append(t.lat_p99_ms)
            samples["rx"].append(t.rx_per_s)
    wall = time.monotonic() - t0
    out, _ = base.communicate(timeout=30)
    m = re.search(r"([\d.]+) % of one core", out)
    base_pct = float(m.group(1)) if m else -1.0
    lat = _swap_latencies_ms(watch.events)
    med = {k: statistics.median(v) for k, v in samples.items() if v}
    med.update(base=base_pct, ratio=med.get("cpu", -1) / base_pct if base_pct > 0 else -1,
               tx=_tx_bytes_per_agent(watch.bytes_by_key) / wall / 1000, swaps=len(lat))
    if lat:
        med.update(swap50=lat[len(lat) // 2], swap99=lat[min(len(lat) - 1,
                                                             int(0.99 * len(lat)))])
    return med


def _tx_bytes_per_agent(bytes_by_key: dict[str, int]) -> float:
    """Median over agents of the payload bytes each published on est/ and telemetry/."""
    per_agent: dict[str, int] = defaultdict(int)
    for key, b in bytes_by_key.items():
        parts = key.split("/")
        if len(parts) >= 4 and parts[2] in ("est", "telemetry"):
            per_agent[parts[-1]] += b
    return statistics.median(per_agent.values()) if per_agent else 0.0


def _swap_latencies_ms(events: Iterable[Event]) -> list[float]:
    """Sorted swap latencies: the initiator's swap_initiate -> the last slot_change of that
    transaction."""
    t_init: dict[str, int] = {}
    t_done: dict[str, int] = {}
    for e in events:
        txn = e.data.get("txn")
        if not txn:
            continue
        if e.kind == "swap_initiate":
            t_init.setdefault(txn, e.t_us)
        elif e.kind == "slot_change":
            t_done[txn] = max(t_done.get(txn, 0), e.t_us)
    return sorted((t_done[x] - t_init[x]) / 1000 for x in t_done if x in t_init)


class SwapTimes:
    """Swap transactions pooled over runs [ms]: ``commit`` = initiation (the initiator's
    swap_initiate) -> the last slot_change of the transaction (the partner applied);
    ``vote`` = initiation -> the initiator's commit (its ``swap`` record: PREPARE out,
    every vote back); ``apply`` = that commit -> the last slot_change (COMMIT out). Aborts
    are counted by reason."""

    def __init__(self) -> None:
        self.commit: list[float] = []
        self.vote: list[float] = []
        self.apply: list[float] = []
        self.aborts: Counter[str] = Counter()
        self.cmd_rtt: list[float] = []
        self.hops: dict[str, list[float]] = defaultdict(list)  # kind -> ms (agent_stop)
        self.wake: dict[str, list[float]] = defaultdict(list)  # kind -> ms: zenoh -> handled
        self.sent: Counter[str] = Counter()  # swap_tx, swap_retx_held summed over agents
        self._stops: set[tuple[int, int]] = set()

    def add_stops(self, events: Iterable[Event]) -> None:
        """Pool the per-hop latencies (agent/runtime/hops.py) and the swap message counters
        of every ``agent_stop`` in ``events`` (each once)."""
        for e in events:
            if e.kind != "agent_stop" or (e.agent, e.t_us) in self._stops:
                continue
            self._stops.add((e.agent, e.t_us))
            hops = e.data.get("swap_hops") or {}
            for kind, xs in hops.get("samples", {}).items():
                self.hops[kind].extend(float(x[0]) for x in xs)
            for kind, ws in hops.get("wake_ms", {}).items():
                self.wake[kind].extend(float(w) for w in ws)
            counters = e.data.get("counters") or {}
            for k in ("swap_tx", "swap_retx_held"):
                self.sent[k] += int(counters.get(k, 0))

    def add(self, events: Iterable[Event]) -> None:
        t_init: dict[str, int] = {}
        t_commit: dict[str, int] = {}
        t_done: dict[str, int] = {}
        for e in events:
            txn = e.data.get("txn")
            if e.kind == "swap_abort":
                self.aborts[str(e.data.get("detail", ""))[:40]] += 1
            if not txn:
                continue
            if e.kind == "swap_initiate":
                t_init.setdefault(txn, e.t_us)
            elif e.kind == "swap":
                t_commit.setdefault(txn, e.t_us)
            elif e.kind == "slot_change":
                t_done[txn] = max(t_done.get(txn, 0), e.t_us)
        for x, done in t_done.items():
            if x in t_init:
                self.commit.append((done - t_init[x]) / 1000)
                if x in t_commit:
                    self.vote.append((t_commit[x] - t_init[x]) / 1000)
                    self.apply.append((done - t_commit[x]) / 1000)

    def line(self) -> str:
        def q(xs: list[float]) -> str:
            if not xs:
                return "-"
            s = sorted(xs)
            p50, p90, p99 = (s[min(len(s) - 1, int(f * len(s)))] for f in (0.5, 0.9, 0.99))
            return f"p50 {p50:.1f} p90 {p90:.1f} p99 {p99:.1f} max {s[-1]:.1f}"
        hops = "\n        ".join(f"{k} {q(v)} (of it zenoh -> handled {q(self.wake[k])})"
                                for k, v in sorted(self.hops.items()))
        return (f"      swaps pooled: n={len(self.commit)}  commit (init -> partner applied) "
                f"{q(self.commit)} ms;  init -> initiator commit {q(self.vote)};  "
                f"commit -> applied {q(self.apply)};  aborts {dict(self.aborts) or '-'}"
                + (f"\n      swap messages sent {self.sent['swap_tx']}, timer repeats held "
                   f"back {self.sent['swap_retx_held']}; hops (send -> handled, ms):"
                   f"\n        {hops}"
                   if self.hops else "")
                + (f"\n      command round trips (cmd -> ack): n={len(self.cmd_rtt)} "
                   f"{q(self.cmd_rtt)} ms" if self.cmd_rtt else ""))


def _line(n: int, med: dict[str, float]) -> str:
    return (f"N={n:>3}  cpu/agent {med.get('cpu', -1):5.2f} %  "
            f"baseline {med.get('base', -1):4.2f} %  ratio {med.get('ratio', -1):4.2f}  "
            f"loop {med.get('hz', 0):5.1f} Hz  "
            f"late p50/p99 {med.get('late50', -1):4.2f}/{med.get('late99', -1):5.2f} ms  "
            f"latency p50/p99 {med.get('lat50', -1):4.2f}/{med.get('lat99', -1):5.2f} ms  "
            f"rx {med.get('rx', 0):5.0f}/s  tx {med.get('tx', 0):5.1f} kB/s  "
            f"swap p50/p99 {med.get('swap50', -1):5.1f}/{med.get('swap99', -1):5.1f} ms")


def main() -> None:
    if sys.argv[1:2] == ["--probe"]:  # (internal) the command probe's own process
        _run_probe(sys.argv[2], sys.argv[3], float(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5, 14])
    ap.add_argument("--window", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=1, help="runs per N (medians reported)")
    ap.add_argument("--profile", action="store_true",
                    help="per-phase tick CPU of the agents (GOALSWAP_TICK_PROFILE)")
    ap.add_argument("--cmd-rtt", action="store_true",
                    help="in the window, a ground command every 0.25 s from a process of its "
                         "own: its round trip cmd -> every agent's ack (how fast an agent "
                         "acts on a message)")
    ap.add_argument("--boost", default="",
                    help="comma-separated processes (router, plant, leader, agentK) whose "
                         "autogroup runs at nice -10 (root / CAP_SYS_NICE)")
    ap.add_argument("--router-boost-ab", action="store_true",
                    help="each repeat twice, the router at nice 0 then at nice -10 (as "
                         "start_swarm and goalswap up run it), interleaved")
    ap.add_argument("--safety-ab", action="store_true",
                    help="each repeat twice, collision filter on then off (--no-safety), "
                         "interleaved so both see the same machine; both lines printed")
    args = ap.parse_args()
    boost = tuple(b for b in args.boost.split(",") if b)
    variants: list[tuple[str, tuple[str, ...], bool]] = (
        [("filter on", (), True), ("filter off", ("--no-safety",), True)] if args.safety_ab
        else [("router at nice 0", (), False), ("router boosted", (), True)]
        if args.router_boost_ab else [("", (), True)])
    if args.profile:
        os.environ["GOALSWAP_TICK_PROFILE"] = f"{max(2.0, args.window / 2):.1f}"
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            by_variant: dict[str, list[dict[str, float]]] = {v: [] for v, _, _ in variants}
            pooled = {v: SwapTimes() for v, _, _ in variants}
            for r in range(args.repeat):
                for label, extra, rb in variants:
                    if label:
                        print(f"[{label}]", flush=True)
                    try:
                        by_variant[label].append(bench(n, args.window, Path(tmp), r, extra,
                                                       pooled[label], args.cmd_rtt, boost,
                                                       rb))
                    except TimeoutError as exc:  # a swarm that did not start (busy machine)
                        print(f"N={n:>3}  run {r + 1}: {exc}", flush=True)
            for label, runs in by_variant.items():
                _report(n, runs, label)
                print(pooled[label].line(), flush=True)


def _report(n: int, runs: list[dict[str, float]], label: str) -> None:
    if not runs:
        return
    if label:
        print(f"[{label}]", flush=True)
    if len(runs) > 1:
        keys = set().union(*runs)
        med = {k: statistics.median(r[k] for r in runs if k in r) for k in keys}
        print(_line(n, med) + f"  (medians of {len(runs)} runs)", flush=True)
        prof = {k[5:]: v for k, v in sorted(med.items()) if k.startswith("prof_")}
        if prof:
            print("      tick profile medians (us/tick): " + " ".join(
                f"{k}={v:.0f}" for k, v in prof.items() if k not in ("thread",
                                                                     "process")),
                  flush=True)


if __name__ == "__main__":
    main()
