"""How long a follower's ``alive/<id>`` token outlives its process, as a restarted follower's
duplicate-id check sees it (agent/runtime/duplicate.py, docs/deployment.md "Duplicate ids").

    flock /tmp/goalswap-heavy.lock .venv/bin/python bench/bench_token_gone.py [--repeat 5]

A router and ``goalswap agent pentagon --id 3`` (no plant: its token is declared before its
vehicle answers) on loopback. Per repeat and per way of dying: wait for the token, then

* ``kill9``: SIGKILL the agent; its TCP connection closes with the process;
* ``stop``: SIGSTOP it (a hung process, or a host that went away): its session's lease
  (agent/runtime/main.py ``LEASE_MS``) has to run out;

and time from the signal to the token's DELETE at a liveliness subscriber. Then, for the
kill -9 case, ``restart``: the time a new ``goalswap agent --id 3`` started right after
the kill takes from its start to its ``agent_start`` event, and whether it had to wait for
the token (its log's "is held; waiting" line). Prints each figure and the medians.
"""

from __future__ import annotations

import argparse
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agent.runtime.zsession import open_session  # noqa: E402
from ground.launch.processes import Procs, free_tcp_port, free_udp_offset, wait_for  # noqa: E402
from gscommon.keys import Keys  # noqa: E402

SC = str(ROOT / "scenarios" / "pentagon.toml")


def one(procs: Procs, session: object, keys: Keys, ep: str, port: int, way: str,
        n: int) -> tuple[float, float | None, bool]:
    """(signal -> DELETE [s], restart -> agent_start [s] or None, the restart waited)."""
    gone = threading.Event()
    up = threading.Event()

    def on_token(s: object) -> None:
        import zenoh

        (up if s.kind == zenoh.SampleKind.PUT else gone).set()  # type: ignore[attr-defined]

    sub = session.liveliness().declare_subscriber(  # type: ignore[attr-defined]
        keys.alive(3), on_token, history=True)
    name = f"{way}{n}"
    procs.start(name, "agent", SC, "--id", "3", "--swarm", keys.root.split("/")[1],
                "--zenoh", ep, "--mavlink", f"udpin:127.0.0.1:{port}")
    if not up.wait(30):
        raise RuntimeError(f"{name}: no token within 30 s")
    time.sleep(0.5)
    p = procs.procs[name]
    t0 = time.monotonic()
    p.send_signal(signal.SIGKILL if way == "kill9" else signal.SIGSTOP)
    restart_s, waited = None, False
    if way == "kill9":
        p.wait(5)
        t1 = time.monotonic()
        r = f"re{name}"
        procs.start(r, "agent", SC, "--id", "3", "--swarm", keys.root.split("/")[1],
                    "--zenoh", ep, "--mavlink", f"udpin:127.0.0.1:{port + 1}")
        if not gone.wait(15):
            raise RuntimeError(f"{name}: the token stayed 15 s after the kill")
        dt = time.monotonic() - t0
        wait_for(lambda: "agent_start" in procs.log(r) or procs.procs[r].poll() is not None,
                 30, "the restarted agent", poll_s=0.02)
        restart_s = time.monotonic() - t1
        waited = "is held; waiting" in procs.log(r)
        if procs.procs[r].poll() is not None:
            raise RuntimeError(f"the restarted agent exited: {procs.tail(r)}")
        procs.stop(timeout_s=5.0, only=[r])
    else:
        if not gone.wait(15):
            raise RuntimeError(f"{name}: the token stayed 15 s after SIGSTOP")
        dt = time.monotonic() - t0
        p.send_signal(signal.SIGKILL)
        p.wait(5)
    sub.undeclare()
    return dt, restart_s, waited


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    keys = Keys(f"tok{port}")
    off = free_udp_offset(5)
    with tempfile.TemporaryDirectory() as tmp:
        procs = Procs(Path(tmp))
        session = None
        try:
            procs.start("router", "router", "--listen", ep)
            wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
            session = open_session("client", [ep])
            figs: dict[str, list[float]] = {"kill9": [], "stop": [], "restart": []}
            waits = 0
            for n in range(args.repeat):
                for way in ("kill9", "stop"):
                    dt, rs, waited = one(procs, session, keys, ep, 14540 + off + 2, way, n)
                    figs[way].append(dt)
                    if rs is not None:
                        figs["restart"].append(rs)
                        waits += waited
                    print(f"repeat {n} {way}: token gone {dt * 1e3:.0f} ms after the signal"
                          + (f"; restarted agent started in {rs:.2f} s"
                             f"{' (waited for the token)' if waited else ''}"
                             if rs is not None else ""), flush=True)
            print(f"median over {args.repeat}: kill -9 -> token gone "
                  f"{statistics.median(figs['kill9']) * 1e3:.0f} ms (max "
                  f"{max(figs['kill9']) * 1e3:.0f}); SIGSTOP -> gone "
                  f"{statistics.median(figs['stop']) * 1e3:.0f} ms (max "
                  f"{max(figs['stop']) * 1e3:.0f}); restart -> agent_start "
                  f"{statistics.median(figs['restart']):.2f} s; restarts that waited for the "
                  f"token: {waits}/{args.repeat}")
        finally:
            if session is not None:
                session.close()  # type: ignore[attr-defined]
            procs.stop(timeout_s=8.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
