"""What zenoh alone costs an agent process at the issue's message rates, without any of our
code: the floor under bench_agent.py's per-agent CPU.

A real router (``goalswap router``) and one source process publishing S streams of a
120-byte payload at 100 Hz (express, DROP: as agents publish ``ctl/<id>``) run beside
probe processes, all in the same window. Every probe is a bare 100 Hz ``loop.call_at``
tick (how the agent ticks) with a client session; a probe differs only in what its tick
does:

* ``bare``   nothing (bench/baseline_loop.py's call_at style);
* ``rx<k>``  polls k RingChannel subscribers (k of the source's streams, k x 100 samples/s),
  ``payload.to_bytes()`` of each sample and nothing else;
* ``tx1``    one ``Publisher.put`` of a 120-byte payload per tick (the source subscribes to
  it: a put that matches no subscriber is never sent).

Each probe's CPU is its own ``process_time`` (every thread, zenoh's included). The
per-stream receive and send costs are the slopes against ``bare``; the floor for an agent
that receives r streams and sends s is bare + r x rx + s x tx.

    .venv/bin/python bench/bench_zenoh_floor.py [--window 10] [--repeat 3] [--rx 1 3 5]

At N = 14 an agent receives ~505 samples/s (bench_agent.py: 3.1 control neighbours' ctl at
100 Hz, ~8.5 other beacons at 20 Hz, the leader for leader-linked slots) and sends ~1.3 per
tick (ctl every tick, a beacon at 20 Hz, telemetry at 10 Hz): r = 5.05, s = 1.3.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from baseline_loop import loop_call_at  # noqa: E402 - the same tick as the baseline

RATE_HZ = 100.0
PAYLOAD = bytes(120)
AGENT_RX_STREAMS = 5.05  # samples per tick at N = 14 (bench_agent.py: rx 505/s)
AGENT_TX_STREAMS = 1.3
TARGET_PCT = 5.0


def _session(endpoint: str):  # noqa: ANN202 - zenoh.Session, imported lazily
    from agent.runtime.zsession import open_session

    return open_session("client", [endpoint])


async def _ticks(seconds: float, work: Callable[[], None]) -> float:
    return await loop_call_at(seconds, RATE_HZ, work)


def run_source(endpoint: str, streams: int, seconds: float, spread: bool) -> None:
    """S streams at 100 Hz: put together in one tick, or (``spread``) each on its own timer
    at phase i/S of the period, as S agents ticking independently publish."""
    import zenoh

    s = _session(endpoint)
    pubs = [s.declare_publisher(f"floor/s{i}", congestion_control=zenoh.CongestionControl.DROP,
                                express=True) for i in range(streams)]
    # the tx1 probe's stream needs a subscriber, or zenoh drops its puts at the writer and
    # the send cost reads low (a put with no match is not sent)
    sink = s.declare_subscriber("floor/probe", zenoh.handlers.RingChannel(256))

    async def together() -> None:
        def work() -> None:
            for p in pubs:
                p.put(PAYLOAD)
            while sink.try_recv() is not None:
                pass

        await _ticks(seconds, work)

    async def spread_out() -> None:
        ev = asyncio.get_running_loop()
        period = 1.0 / RATE_HZ
        t0 = time.monotonic()

        def timer(pub, t: float) -> None:  # noqa: ANN001
            pub.put(PAYLOAD)
            while sink.try_recv() is not None:
                pass
            if t - t0 < seconds:
                ev.call_at(t + period, timer, pub, t + period)

        for i, p in enumerate(pubs):
            ev.call_at(t0 + i * period / len(pubs), timer, p, t0 + i * period / len(pubs))
        await asyncio.sleep(seconds + 0.1)

    asyncio.run(spread_out() if spread else together())
    s.close()


def run_probe(endpoint: str, kind: str, seconds: float, warmup: float) -> None:
    import zenoh

    s = _session(endpoint)
    got = 0
    if kind.startswith("rx"):
        subs = [s.declare_subscriber(f"floor/s{i}", zenoh.handlers.RingChannel(16))
                for i in range(int(kind[2:]))]

        def work() -> None:
            nonlocal got
            for sub in subs:
                while (smp := sub.try_recv()) is not None:
                    smp.payload.to_bytes()
                    got += 1
    elif kind == "tx1":
        pub = s.declare_publisher("floor/probe", congestion_control=zenoh.CongestionControl.DROP,
                                  express=True)

        def work() -> None:
            pub.put(PAYLOAD)
    else:
        def work() -> None:
            return None

    asyncio.run(_ticks(warmup, work))
    got = 0
    pct = asyncio.run(_ticks(seconds, work))
    print(json.dumps({"kind": kind, "cpu_pct": pct, "rx_per_s": got / seconds}), flush=True)
    s.close()


def one_round(kinds: list[str], n_streams: int, window: float,
              spread: bool) -> dict[str, dict[str, float]]:
    from ground.launch.processes import free_tcp_port

    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    me = [sys.executable, str(Path(__file__).resolve())]
    router = subprocess.Popen([sys.executable, "-m", "ground.cli", "router", "--listen", endpoint],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    procs: list[subprocess.Popen[str]] = []
    try:
        time.sleep(1.5)
        warm = 2.0
        procs.append(subprocess.Popen([*me, "--_source", endpoint, str(n_streams),
                                       str(window + warm + 4), "1" if spread else "0"],
                                      env=env, text=True))
        time.sleep(0.5)
        probes = [subprocess.Popen([*me, "--_probe", endpoint, k, str(window), str(warm)],
                                   env=env, stdout=subprocess.PIPE, text=True) for k in kinds]
        procs += probes
        out: dict[str, dict[str, float]] = {}
        for p in probes:
            line = p.communicate(timeout=window + warm + 30)[0].strip().splitlines()[-1]
            d = json.loads(line)
            out[d["kind"]] = d
        return out
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        router.terminate()
        router.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--window", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rx", type=int, nargs="+", default=[1, 3, 5])
    ap.add_argument("--together", action="store_true",
                    help="the source puts its streams back to back in one tick (arrivals "
                         "coalesce) instead of at spread phases as independent agents do")
    ap.add_argument("--_source", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--_probe", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._source:
        run_source(a._source[0], int(a._source[1]), float(a._source[2]), a._source[3] == "1")
        return
    if a._probe:
        run_probe(a._probe[0], a._probe[1], float(a._probe[2]), float(a._probe[3]))
        return
    kinds = ["bare", *(f"rx{k}" for k in a.rx), "tx1"]
    rounds = [one_round(kinds, max(a.rx), a.window, not a.together) for _ in range(a.repeat)]
    med = {k: statistics.median(r[k]["cpu_pct"] for r in rounds) for k in kinds}
    for k in kinds:
        rx = statistics.median(r[k]["rx_per_s"] for r in rounds)
        runs = ", ".join(f"{r[k]['cpu_pct']:.2f}" for r in rounds)
        print(f"{k:5s} cpu {med[k]:5.2f} %  (runs: {runs})  rx {rx:6.1f}/s")
    kmax = max(a.rx)
    per_rx = (med[f"rx{kmax}"] - med["bare"]) / kmax
    per_tx = med["tx1"] - med["bare"]
    floor = med["bare"] + AGENT_RX_STREAMS * per_rx + AGENT_TX_STREAMS * per_tx
    print(f"per 100 Hz stream: receive {per_rx:.2f} %, send {per_tx:.2f} % "
          f"(slope over rx{kmax}; medians of {a.repeat})")
    print(f"floor for an N=14 agent (bare + {AGENT_RX_STREAMS} rx + {AGENT_TX_STREAMS} tx): "
          f"{floor:.2f} % of a core, target {TARGET_PCT:.1f} %")


if __name__ == "__main__":
    main()
