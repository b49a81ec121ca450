"""The floor under swap commit latency: the swap transaction's messages through a real
router between N real processes that do nothing else an agent does not have to.

    .venv/bin/python bench/bench_swap_floor.py [--n 5 14] [--window 10] [--repeat 2]
                                               [--voters all partner] [--gap 0.2]
                                               [--no-router-boost]

What runs (every process in a session of its own, as ``start_swarm`` starts them, the
router at nice -10 for its autogroup as ``goalswap up`` runs it):

* a router (``goalswap router``) and a "leader" publishing a LeaderState-sized sample on
  ``leader/state`` at 100 Hz;
* N floor agents, each a 100 Hz ``loop.call_at`` tick with a zenoh client session opened by
  ``agent/runtime/zsession.py``, holding the streams a follower holds at that N: its own
  ``ctl/<id>`` every tick (express, DROP) and a beacon every 5th tick on the range-filtered
  ``est/<cell>/<id>`` (``agent/runtime/cells.py``, the same 3^d block subscriptions), an
  ``encode_estimate`` payload of the real size each tick; the ``ctl/<j>`` of its control
  neighbours (the slot graph's, agent i in slot i), ``leader/state`` when its slot is
  leader-linked; every sample polled and its payload copied out (``to_bytes``), nothing
  decoded (eq. (2) and (5)-(7) are the control work left out);
* the swap transaction's message pattern with the agents' keys and QoS
  (``swap/<dest>/<src>``, INTERACTIVE_HIGH, BLOCK; acks DROP), the real messages
  (agent/core/swap_messages.py through gscommon/wire.py) with the send stamp as the
  attachment (agent/runtime/hops.py), received by the agents' callback hand-over
  (``endpoints.Arrivals``: zenoh's thread appends, ``call_soon_threadsafe`` wakes the
  loop) and answered from the loop at once: PREPARE -> every voter, each votes YES, the
  initiator's last vote -> COMMIT to every voter, each applies and acks. No state machine
  and no vote evaluation: what is left is the protocol's I/O.

Every ``--gap`` seconds one transaction starts (a seeded random pair a, b; all processes
derive the same schedule). ``--voters all``: the partner and the members, the holders of
the slots adjacent to either (``N_bar_a u N_bar_b - {a, b}``, as the real PREPARE's); at N
= 14 on the generated grid that is 4-8 voters. ``--voters partner``: the partner only
(what a protocol without members would cost); ``--voters all-sorted``: every voter, sent
to in agent order (the partner's COMMIT among the members' instead of first). Reported per
N and variant, pooled over the repeats: commit latency (initiation -> the partner applied
the COMMIT, as bench/bench_agent.py measures it) p50 / p90 / p99, initiation -> the
initiator's commit point, hop latency p50 per message kind (send stamp -> handled) with
the zenoh thread -> handled part, CPU per floor agent (its process_time over the window,
medians), the bare 100 Hz loop (bench/baseline_loop.py) beside it in the same window, and
the run-queue wait (/proc schedstat: runnable, not running) of the agents and the router.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# everything a floor agent uses is imported before its window: a first import inside a
# transaction cost its initiator's tick 90-125 ms here (measured), as it would any agent
from agent.core.swap_messages import (  # noqa: E402
    Ack,
    Decision,
    Member,
    Prepare,
    ProtocolError,
    TxnId,
    Vote,
    message_from_dict,
)
from agent.runtime.cells import CellSubscriptions  # noqa: E402
from agent.runtime.endpoints import Arrivals  # noqa: E402
from agent.runtime.hops import HopStats, read_stamp, send_stamp  # noqa: E402
from agent.runtime.zsession import open_session  # noqa: E402
from gscommon.ids import AgentId, SlotIndex  # noqa: E402
from gscommon.keys import CellGrid, Keys  # noqa: E402
from gscommon.wire import (  # noqa: E402
    LeaderState,
    Swap,
    WireError,
    decode,
    encode,
    encode_estimate,
)

RATE_HZ = 100.0
BEACON_EVERY = 5  # 20 Hz beacons at 100 Hz (--beacon-hz 20)
WARMUP_S = 2.0  # of ticking before the window (declarations settle)
TXN_TIMEOUT_S = 1.0  # a transaction not committed by then counts as lost


def _now_us() -> int:
    return time.time_ns() // 1000


# --lowlatency: zenoh's low-latency unicast transport (no TX queue or batching; it needs QoS
# off, so priorities go, and every session of the swarm, the router's too, must agree)
LOWLATENCY = os.environ.get("GOALSWAP_FLOOR_LOWLATENCY") == "1"


def _open(mode: str, endpoint: str) -> zenoh.Session:
    """A session as agent/runtime/zsession.py opens it (client of ``endpoint``, or a router
    listening there), with the low-latency transport when ``LOWLATENCY``."""
    if not LOWLATENCY:
        if mode == "router":
            return open_session("router", (), [endpoint], lease_ms=2000)
        return open_session("client", [endpoint], lease_ms=2000)
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([] if mode == "router" else [endpoint]))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint] if mode == "router" else []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", "2000")
    conf.insert_json5("transport/unicast/lowlatency", "true")
    conf.insert_json5("transport/unicast/qos/enabled", "false")
    return zenoh.open(conf)


def run_router(endpoint: str) -> None:
    """``--_router`` (with --lowlatency): a router session until SIGTERM."""
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = _open("router", endpoint)
    while not stop.wait(0.2):
        pass
    session.close()


def _slot_graph(scenario: str) -> tuple[int, dict[int, set[int]], set[int], float, Any]:
    """(n, neighbours per agent id, leader-linked ids, R [m], goals (n, d)) of a scenario,
    agent i holding slot i (ids 1-based)."""
    from gscommon.scenario import load_scenario

    sc = load_scenario(scenario)
    n = len(sc.goals)
    nbrs: dict[int, set[int]] = {i: set() for i in range(1, n + 1)}
    for a, b in sc.edges:
        nbrs[a].add(b)
        nbrs[b].add(a)
    return n, nbrs, set(sc.leader_linked), sc.assignment.comm_range_m, sc.goals


def schedule(n: int, seed: int, t_first_s: float, gap_s: float,
             count: int) -> list[tuple[float, int, int]]:
    """(start wall time [s], initiator id, partner id) of every transaction: the same list
    in every process for the same arguments."""
    rng = random.Random(seed)
    out = []
    for k in range(count):
        a, b = rng.sample(range(1, n + 1), 2)
        out.append((t_first_s + k * gap_s, a, b))
    return out


def voters_of(a: int, b: int, nbrs: dict[int, set[int]], mode: str) -> list[int]:
    """Who votes on a PREPARE of a <-> b, in the order they are sent to: the partner, and
    with ``all`` then the members (the holders of the slots adjacent to either), as
    agent/runtime/swapper.py sends them; ``all-sorted``: the same voters in agent order (the
    state machine's own order, what the adapter sent before it put movers first)."""
    members = sorted((nbrs[a] | nbrs[b]) - {a, b})
    if mode == "partner":
        return [b]
    if mode == "all-sorted":
        return sorted([b, *members])
    return [b, *members]


# --------------------------------------------------------------------- the floor agent
class FloorAgent:
    """One floor agent (``--_agent``): the streams and the swap messages, nothing else."""

    def __init__(self, endpoint: str, swarm: str, scenario: str, me: int, t0_s: float,
                 window_s: float, voters_mode: str, gap_s: float, seed: int) -> None:
        n, self.nbrs, leader_linked, comm_r, goals = _slot_graph(scenario)
        self.me, self.voters_mode = me, voters_mode
        dim = goals.shape[1]
        keys = Keys(swarm)
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        s = self.session = _open("client", endpoint)
        self.ctl_pub = s.declare_publisher(keys.ctl(me), congestion_control=drop, express=True)
        self.polled = [s.declare_subscriber(keys.ctl(j), zenoh.handlers.RingChannel(8))
                       for j in sorted(self.nbrs[me])]
        if me in leader_linked:
            self.polled.append(s.declare_subscriber(keys.leader(),
                                                    zenoh.handlers.RingChannel(4)))
        self.cells = CellSubscriptions(s, keys, CellGrid(comm_r, dim), me)
        self.p = tuple(float(x) for x in goals[me - 1])
        self.cells.update(self.p)
        self.inbox = Arrivals(256)
        self.swap_sub = s.declare_subscriber(keys.swap_inbox(me), self.inbox.on_sample)
        self.pubs = {(j, rel): s.declare_publisher(
            keys.swap(j, me), congestion_control=block if rel else drop,
            priority=zenoh.Priority.INTERACTIVE_HIGH)
            for j in range(1, n + 1) if j != me for rel in (True, False)}
        self.t_first = t0_s + WARMUP_S + 0.05
        self.t_end = self.t_first + window_s
        self.mine = [(t, b) for t, a, b in schedule(n, seed, self.t_first, gap_s,
                                                     int(window_s / gap_s)) if a == me]
        self.hops = HopStats()
        self.init_us: dict[str, int] = {}
        self.commit_us: dict[str, int] = {}
        self.applied_us: dict[str, int] = {}
        self.n_voters: dict[str, int] = {}
        self.waiting: dict[Any, tuple[int, set[int], list[int]]] = {}  # txn -> partner, ...
        self.seq = self.sent = self.k = 0
        self.late_ms: list[float] = []
        self.zero = (0.0,) * dim
        self.est = (0.0,) * (3 * dim)
        self.hears = tuple(AgentId(j) for j in range(1, n + 1) if j != me)
        self.cpu: list[tuple[float, float]] = []  # (process_time, monotonic) at start, end

    def send(self, dest: int, msg: Any, reliable: bool = True) -> None:
        body = encode(Swap(AgentId(self.me), AgentId(dest), msg.to_dict()))
        self.pubs[(dest, reliable)].put(body, attachment=send_stamp(_now_us()))
        self.sent += 1

    def initiate(self, b: int) -> None:
        me = self.me
        self.seq += 1
        txn = TxnId(me - 1, self.seq)
        voters = voters_of(me, b, self.nbrs, self.voters_mode)
        members = tuple(Member(m - 1, m - 1, 0) for m in voters if m != b)
        t = _now_us()
        prep = Prepare(txn, t * 1e-6, b - 1, me - 1, 0, b - 1, 0, members, self.p, self.zero,
                       self.est, tuple(j - 1 for j in self.hears), 1.0, 0.5)
        self.init_us[str(txn)] = t
        self.n_voters[str(txn)] = len(voters)
        self.waiting[txn] = (b, set(voters), voters)
        for d in voters:
            self.send(d, prep)

    def on_arrival(self) -> None:
        """The swap inbox woke the loop: every message handled now, answers sent now."""
        me = self.me
        while (smp := self.inbox.try_recv()) is not None:
            now = _now_us()
            try:
                sw = decode(smp.payload.to_bytes())
                if not isinstance(sw, Swap):
                    continue
                pm = message_from_dict(sw.body)
            except (WireError, ProtocolError):  # nothing from a socket ends the process
                continue
            self.hops.record(sw.body.get("kind"), read_stamp(smp.attachment), now,
                             self.inbox.last_arrival_us)
            if isinstance(pm, Prepare):
                self.send(pm.src + 1, Vote(pm.txn, me - 1, True, "ok", claim=(me - 1, 0)))
            elif isinstance(pm, Vote) and pm.txn in self.waiting:
                b, left, voters = self.waiting[pm.txn]
                left.discard(pm.src + 1)
                if not left:  # the commit point: COMMIT to every voter
                    del self.waiting[pm.txn]
                    self.commit_us[str(pm.txn)] = _now_us()
                    dec = Decision(pm.txn, True, b - 1, me - 1, b - 1, 1)
                    for d in voters:
                        self.send(d, dec)
            elif isinstance(pm, Decision):
                if pm.partner == me - 1:
                    self.applied_us[str(pm.txn)] = now
                self.send(pm.src + 1, Ack(pm.txn, me - 1), reliable=False)

    def tick(self, wall: float) -> None:
        """One 100 Hz tick: poll every stream, start what the schedule says, publish."""
        for sub in self.polled:
            while (smp := sub.try_recv()) is not None:
                smp.payload.to_bytes()
        for smp in self.cells.poll():
            smp.payload.to_bytes()
        while self.mine and wall >= self.mine[0][0]:
            self.initiate(self.mine.pop(0)[1])
        payload = encode_estimate(AgentId(self.me), SlotIndex(self.me - 1), 0,
                                  _now_us() + int(1e6 / RATE_HZ), self.p, self.zero,
                                  self.est, self.hears, None, self.zero)
        self.ctl_pub.put(payload)
        self.k += 1
        if self.k % BEACON_EVERY == 0:
            self.cells.publish(self.p, payload)

    async def run(self) -> None:
        ev = asyncio.get_running_loop()
        done: asyncio.Future[None] = ev.create_future()
        self.inbox.wake_with(ev, self.on_arrival)
        period = 1.0 / RATE_HZ
        off = time.monotonic() - time.time()  # the loop's clock is monotonic, the plan wall
        t_next = time.monotonic()

        def tick() -> None:
            nonlocal t_next
            now = time.monotonic()
            wall = now - off
            if self.t_first <= wall and len(self.cpu) == 0:
                self.cpu.append((time.process_time(), now))
            if len(self.cpu) == 1:
                self.late_ms.append((now - t_next) * 1e3)
            self.tick(wall)
            if wall >= self.t_end and len(self.cpu) == 1:
                self.cpu.append((time.process_time(), now))
            if wall >= self.t_end + TXN_TIMEOUT_S:
                done.set_result(None)
                return
            t_next += period
            if t_next < now - 10 * period:  # far behind: skip ahead, as agent/runtime/ticker
                t_next = now
            ev.call_at(t_next, tick)

        ev.call_at(t_next, tick)
        await done

    def result(self) -> dict[str, Any]:
        (c0, w0), (c1, w1) = self.cpu
        late = sorted(self.late_ms)
        return {"agent": self.me, "cpu_pct": 100.0 * (c1 - c0) / max(1e-3, w1 - w0),
                "sent": self.sent, "init_us": self.init_us, "commit_us": self.commit_us,
                "applied_us": self.applied_us, "voters": self.n_voters,
                "hops": self.hops.as_dict(),
                "late_p50_ms": late[len(late) // 2] if late else -1.0,
                "late_p99_ms": late[int(0.99 * len(late))] if late else -1.0}

    def close(self) -> None:
        self.swap_sub.undeclare()
        self.cells.close()
        self.session.close()


def run_agent(*args: Any) -> None:
    agent = FloorAgent(*args)
    try:
        asyncio.run(agent.run())
        print(json.dumps(agent.result()), flush=True)
    finally:
        agent.close()


def run_leader(endpoint: str, swarm: str, seconds: float) -> None:
    """``--_leader``: a LeaderState-sized sample on ``leader/state`` at 100 Hz."""
    session = _open("client", endpoint)
    pub = session.declare_publisher(Keys(swarm).leader(),
                                    congestion_control=zenoh.CongestionControl.DROP,
                                    express=True)
    sys.path.insert(0, str(ROOT / "bench"))
    from baseline_loop import loop_call_at

    t0 = time.time()

    def work() -> None:
        now = time.time()
        pub.put(encode(LeaderState(int((now - t0) * 1e6), int(now * 1e6), True,
                                   (0.1, 0.2, 0.0), (0.01, 0.0, 0.0), (0.0, 0.0, 0.0))))

    asyncio.run(loop_call_at(seconds, RATE_HZ, work))
    session.close()


# --------------------------------------------------------------------- the parent
def _sched(procs: dict[str, subprocess.Popen[Any]]) -> tuple[float, dict[str, int]]:
    """(monotonic s, run-queue wait ns per process summed over its threads)."""
    out: dict[str, int] = {}
    for name, pr in procs.items():
        wait = 0
        with contextlib.suppress(OSError):
            for task in Path(f"/proc/{pr.pid}/task").iterdir():
                with contextlib.suppress(OSError, ValueError):
                    wait += int((task / "schedstat").read_text().split()[1])
        out[name] = wait
    return time.monotonic(), out


def _stop(procs: Sequence[subprocess.Popen[Any]]) -> None:
    for pr in procs:
        if pr.poll() is None:
            pr.terminate()
    for pr in procs:
        try:
            pr.wait(5)
        except subprocess.TimeoutExpired:
            pr.kill()
            pr.wait(5)


def one_run(n: int, scenario: str, window_s: float, voters: str, gap_s: float, seed: int,
            boost: bool) -> dict[str, Any]:
    """One swarm of ``n`` floor agents: their JSON lines, the baseline's CPU, the waits."""
    from ground.launch.processes import free_tcp_port, raise_priority

    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    swarm = f"floor{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    me = [sys.executable, str(Path(__file__).resolve())]

    def spawn(args: list[str], out: bool) -> subprocess.Popen[str]:
        return subprocess.Popen(args, cwd=ROOT, env=env, text=True, start_new_session=True,
                                stdout=subprocess.PIPE if out else subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL if not out else None)

    lowlat = os.environ.get("GOALSWAP_FLOOR_LOWLATENCY") == "1"
    router = spawn([*me, "--_router", endpoint] if lowlat else
                   [sys.executable, "-m", "ground.cli", "router", "--listen", endpoint], False)
    if boost and not raise_priority(router.pid):
        print("  (the router's priority could not be raised: not root / CAP_SYS_NICE)")
    procs: dict[str, subprocess.Popen[str]] = {"router": router}
    try:
        time.sleep(1.0)
        t0 = time.time() + 3.0 + 0.3 * n  # every agent declared and ticking before WARMUP
        total = t0 - time.time() + WARMUP_S + window_s + TXN_TIMEOUT_S + 2
        procs["leader"] = spawn([*me, "--_leader", endpoint, swarm, f"{total:.1f}"], False)
        for i in range(1, n + 1):
            procs[f"agent{i}"] = spawn([*me, "--_agent", endpoint, swarm, scenario, str(i),
                                        f"{t0:.6f}", str(window_s), voters, str(gap_s),
                                        str(seed)], True)
        time.sleep(max(0.0, t0 + WARMUP_S + 0.05 - time.time()))
        s0 = _sched(procs)
        # (with --lowlatency the bare loop has no session: a default one cannot join)
        base = spawn([sys.executable, str(ROOT / "bench/baseline_loop.py"),
                      *(() if lowlat else ("--zenoh", endpoint)),
                      "--seconds", f"{window_s:.1f}"], True)
        out_base, _ = base.communicate(timeout=window_s + 30)
        s1 = _sched(procs)
        m = re.search(r"([\d.]+) % of one core", out_base)
        lines = []
        for i in range(1, n + 1):
            out, _ = procs[f"agent{i}"].communicate(timeout=window_s + 60)
            last = [ln for ln in out.strip().splitlines() if ln.startswith("{")]
            if last:
                lines.append(json.loads(last[-1]))
        dt = max(1e-3, s1[0] - s0[0])
        waits = {k: (s1[1].get(k, 0) - s0[1].get(k, 0)) / 1e6 / dt for k in s1[1]}
        return {"agents": lines, "base": float(m.group(1)) if m else -1.0, "waits": waits}
    finally:
        _stop(list(procs.values()))


def _q(xs: Sequence[float]) -> str:
    if not xs:
        return "-"
    s = sorted(xs)
    p50, p90, p99 = (s[min(len(s) - 1, int(f * len(s)))] for f in (0.5, 0.9, 0.99))
    return f"p50 {p50:.2f} p90 {p90:.2f} p99 {p99:.2f} max {s[-1]:.2f}"


def report(n: int, voters: str, runs: list[dict[str, Any]], scheduled: int) -> None:
    commit: list[float] = []
    vote: list[float] = []
    nv: list[int] = []
    hops: dict[str, list[float]] = defaultdict(list)
    wake: dict[str, list[float]] = defaultdict(list)
    cpu_runs, base_runs, ratio_runs, wait_a, wait_r, late99 = [], [], [], [], [], []
    for r in runs:
        ags = r["agents"]
        init = {t: us for a in ags for t, us in a["init_us"].items()}
        com = {t: us for a in ags for t, us in a["commit_us"].items()}
        app = {t: us for a in ags for t, us in a["applied_us"].items()}
        for a in ags:
            nv.extend(a["voters"].values())
            for kind, xs in a["hops"]["samples"].items():
                hops[kind].extend(x[0] for x in xs)
            for kind, ws in a["hops"]["wake_ms"].items():
                wake[kind].extend(ws)
        commit.extend((app[t] - init[t]) / 1e3 for t in app if t in init)
        vote.extend((com[t] - init[t]) / 1e3 for t in com if t in init)
        cpu = statistics.median(a["cpu_pct"] for a in ags)
        cpu_runs.append(cpu)
        base_runs.append(r["base"])
        ratio_runs.append(cpu / r["base"] if r["base"] > 0 else -1)
        late99.append(statistics.median(a["late_p99_ms"] for a in ags))
        wait_a.append(statistics.median(w for k, w in r["waits"].items()
                                        if k.startswith("agent")))
        wait_r.append(r["waits"].get("router", -1))
    med = statistics.median
    print(f"N={n:>3} voters={voters:7s} runs={len(runs)}  committed {len(commit)} of "
          f"{scheduled}  voters/txn mean {statistics.mean(nv) if nv else 0:.1f}\n"
          f"      commit (init -> partner applied) {_q(commit)} ms\n"
          f"      init -> initiator's commit point {_q(vote)} ms\n"
          + "".join(f"      hop {k:8s} {_q(v)} ms (zenoh thread -> handled p50 "
                    f"{med(wake[k]) if wake[k] else -1:.2f})\n"
                    for k, v in sorted(hops.items()))
          + f"      cpu/agent {med(cpu_runs):.2f} % (runs: "
          f"{', '.join(f'{c:.2f}' for c in cpu_runs)})  bare loop {med(base_runs):.2f} %  "
          f"ratio {med(ratio_runs):.2f}  tick late p99 {med(late99):.2f} ms\n"
          f"      run-queue wait ms/s: agents median {med(wait_a):.0f}, router "
          f"{med(wait_r):.0f}", flush=True)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--_agent"]:
        e, sw, sc, i, t0, w, v, g, s = argv[1:10]
        run_agent(e, sw, sc, int(i), float(t0), float(w), v, float(g), int(s))
        return
    if argv[:1] == ["--_router"]:
        run_router(argv[1])
        return
    if argv[:1] == ["--_leader"]:
        run_leader(argv[1], argv[2], float(argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5, 14])
    ap.add_argument("--window", type=float, default=10.0, help="seconds measured per run")
    ap.add_argument("--repeat", type=int, default=2, help="runs per N and variant "
                    "(variants interleaved)")
    ap.add_argument("--voters", nargs="+", choices=("all", "all-sorted", "partner"),
                    default=["all", "partner"])
    ap.add_argument("--gap", type=float, default=0.2,
                    help="seconds between transaction starts (one at a time)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lowlatency", action="store_true",
                    help="every session (router, agents, leader; not the bare loop) on zenoh's "
                         "low-latency transport with QoS off (an experiment: the swarm's "
                         "sessions do not use it)")
    ap.add_argument("--no-router-boost", action="store_true",
                    help="the router at nice 0 (goalswap up runs it at -10)")
    a = ap.parse_args(argv)
    if a.lowlatency:  # the children read it
        os.environ["GOALSWAP_FLOOR_LOWLATENCY"] = "1"
    if a.gap <= 0 or a.window < a.gap:
        ap.error(f"--gap {a.gap} / --window {a.window}: need 0 < gap <= window")
    sys.path.insert(0, str(ROOT))
    from bench.bench_agent import _scenario_for

    with tempfile.TemporaryDirectory() as tmp:
        for n in a.n:
            scenario = _scenario_for(n, Path(tmp))
            runs: dict[str, list[dict[str, Any]]] = {v: [] for v in a.voters}
            for _ in range(a.repeat):
                for v in a.voters:
                    runs[v].append(one_run(n, scenario, a.window, v, a.gap, a.seed,
                                           not a.no_router_boost))
            for v in a.voters:
                report(n, v, runs[v], int(a.window / a.gap) * a.repeat)


if __name__ == "__main__":
    main()
