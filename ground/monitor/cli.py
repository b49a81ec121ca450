"""``goalswap monitor``: a live terminal view of a swarm (or one snapshot with ``--once``).

Per agent: slot (1-based), vehicle/link state, assignment on/off, collision filter active
(``safe``: "on" while it changes the command), control neighbours, ‖e₁‖, ‖δ‖ (ground truth,
with ``--scenario``), estimator error, loop rate, tick lateness and estimate latency p50/p99,
CPU. Swarm-wide: the closest pair now (``closest 3-4 0.52 m``, from ground truth when the
plant publishes it, else from the estimates; flagged ``BELOW min_separation`` against the
scenario, and the plant's contacts), V = Σ V_i and Σ‖δ‖² with a trend, swaps, alive count,
mission time and the leader, malformed payloads, and a scrolling event log (swaps with
e_cur -> e_new, joins/leaves, faults, failsafes, safety filter engaged/released, contacts,
commands and their acks).

Output: a rich live view on a terminal; ``--plain`` (or a stdout that is not a terminal) a
text block every ``--interval`` without cursor control; ``--json`` the snapshot as JSON
(schema ``goalswap.monitor/1``, see ``ground/monitor/state.py``) — one object with
``--once``, one line per interval otherwise. ``--once`` collects for ``--collect`` seconds
(or until every scenario follower is seen) and exits 0 if anything of the swarm arrived,
1 (with a one-line reason on stderr) if nothing did.

The I/O here only moves samples (``ground/monitor/watch.py``) into :class:`MonitorState` and prints
its snapshots; ``goalswap up`` embeds :func:`run_monitor` in its own process.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import zenoh
from rich.console import Console
from rich.live import Live

from agent.runtime.zsession import DEFAULT_ROUTER, open_session
from ground.monitor.render import insecure_banner, render_plain, render_rich
from ground.monitor.state import SCHEMA, MonitorState
from ground.monitor.watch import SwarmWatch
from gscommon.errors import GoalswapError
from gscommon.keys import Keys
from gscommon.scenario import Scenario, load_scenario
from gscommon.secure import MONITOR, add_secure_argument, resolve_secure
from gscommon.validate import OneLineParser, key_segment, number

__all__ = ["SCHEMA", "MonitorState", "main", "run_monitor", "snapshot_once"]

_POLL_S = 0.05


class MonitorArgsError(GoalswapError):
    pass


def _ascii_only(stream: TextIO) -> bool:
    enc = (getattr(stream, "encoding", None) or "").lower().replace("-", "")
    return enc not in ("utf8", "utf16", "utf32")


def run_monitor(session: zenoh.Session, keys: Keys, scenario: Scenario | None,
                stop: Callable[[], bool], plain: bool = False, interval_s: float = 1.0,
                status_line: Callable[[], str] | None = None, json_lines: bool = False,
                out: TextIO | None = None,
                insecure_endpoint: str | None = None) -> dict[str, Any]:
    """Watch the swarm on ``session`` until ``stop()`` is true; return the last snapshot.

    ``plain``: a text block every ``interval_s`` (no cursor control); otherwise a rich live
    view redrawn every ``interval_s`` (at most 4 Hz). ``json_lines``: one JSON snapshot per
    interval instead. ``status_line()`` (e.g. ``goalswap up``'s process summary) is shown
    under the header. ``stop`` is polled every 50 ms; the subscribers are undeclared on
    return (the session stays open: it is the caller's). ``insecure_endpoint``: the swarm
    runs without authentication there; a red banner says that anyone who reaches it can
    command the swarm."""
    banner = insecure_banner(insecure_endpoint) if insecure_endpoint else None
    out = out if out is not None else sys.stdout
    swarm = keys.root.split("/", 1)[1]
    state = MonitorState(swarm, scenario)
    watch = SwarmWatch(session, keys, state=state, history=False)
    ascii_only = _ascii_only(out)
    period = max(0.05, interval_s)

    def status() -> str | None:
        return status_line() if status_line is not None else None

    try:
        if plain or json_lines:
            t_next = time.monotonic() + period
            shown = 0  # plain: each event line once
            while not stop():
                watch.drain()
                if time.monotonic() >= t_next:
                    t_next += period
                    snap = state.snapshot()
                    if json_lines:
                        out.write(json.dumps(snap, allow_nan=False) + "\n")
                    else:
                        out.write(render_plain(snap, status_line=status(),
                                               ascii_only=ascii_only, max_events=20,
                                               after_seq=shown, banner=banner) + "\n\n")
                        if snap["events"]:
                            shown = snap["events"][-1]["seq"]
                    out.flush()
                time.sleep(_POLL_S)
        else:
            console = Console(file=out)
            with Live(render_rich(state.snapshot(), status_line=status(), banner=banner),
                      console=console,
                      auto_refresh=False, transient=False) as live:
                t_next = time.monotonic()
                while not stop():
                    watch.drain()
                    if time.monotonic() >= t_next:
                        t_next = time.monotonic() + min(period, 1.0)
                        live.update(render_rich(state.snapshot(), status_line=status(),
                                                banner=banner), refresh=True)
                    time.sleep(_POLL_S)
        watch.drain()
        return state.snapshot()
    finally:
        watch.close()


def snapshot_once(session: zenoh.Session, keys: Keys, scenario: Scenario | None,
                  collect_s: float = 1.5) -> MonitorState:
    """Collect for ``collect_s`` (or until every scenario follower is seen, at least 0.3 s
    so liveliness history and a few telemetry samples arrive) and return the state."""
    swarm = keys.root.split("/", 1)[1]
    state = MonitorState(swarm, scenario)
    watch = SwarmWatch(session, keys, state=state, history=False)
    t0 = time.monotonic()
    try:
        while True:
            watch.drain()
            el = time.monotonic() - t0
            if el >= collect_s or (el >= 0.3 and state.complete()):
                break
            time.sleep(_POLL_S)
        return state
    finally:
        watch.close()


def _nothing_reason(swarm: str, endpoints: list[str], collect_s: float) -> str:
    return (f"nothing from swarm {swarm!r} via {', '.join(endpoints)} in {collect_s:g} s "
            "(no telemetry, leader state, ground truth, events or liveliness; is the swarm "
            "name right and is it running?)")


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="goalswap monitor", description=__doc__.split("\n")[0])
    ap.add_argument("--swarm", default="default", type=key_segment,
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--scenario", default=None,
                    help="scenario file: expected followers and the goal offsets for |δ|")
    ap.add_argument("--once", action="store_true", help="print one snapshot and exit")
    ap.add_argument("--json", action="store_true",
                    help=f"JSON snapshots (schema {SCHEMA}); JSON lines without --once")
    ap.add_argument("--plain", action="store_true",
                    help="plain text blocks, no cursor control (default if not a terminal)")
    ap.add_argument("--interval", type=number(0.05, 3600.0, unit="s"), default=1.0,
                    help="refresh period [s] (0.05..3600)")
    ap.add_argument("--collect", type=number(0.05, 3600.0, unit="s"), default=1.5,
                    help="--once: collect at most this long [s] (default 1.5; 0.05..3600)")
    add_secure_argument(ap, MONITOR)
    args = ap.parse_args(argv)
    resolve_secure(ap, args, MONITOR, insecure_default=DEFAULT_ROUTER)
    keys = _keys(args.swarm)
    sc = load_scenario(args.scenario) if args.scenario else None
    endpoints = args.zenoh
    session = open_session(args.mode, connect=endpoints, creds=args.creds)
    try:
        if args.once:
            state = snapshot_once(session, keys, sc, args.collect)
            snap = state.snapshot()
            if args.json:
                print(json.dumps(snap, allow_nan=False, indent=1))
            else:
                print(render_plain(snap, max_events=20, ascii_only=_ascii_only(sys.stdout),
                                   banner=None if args.creds else insecure_banner(
                                       ", ".join(endpoints))))
            if not state.seen_anything:
                print(f"goalswap monitor: {_nothing_reason(args.swarm, endpoints, args.collect)}",
                      file=sys.stderr)
                return 1
            return 0
        stopping = False

        def on_signal(signum: int, frame: Any) -> None:
            nonlocal stopping
            stopping = True
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        plain = args.plain or not sys.stdout.isatty()
        run_monitor(session, keys, sc, lambda: stopping, plain=plain, interval_s=args.interval,
                    json_lines=args.json,
                    insecure_endpoint=None if args.creds else ", ".join(endpoints))
        return 0
    finally:
        session.close()


def _keys(swarm: str) -> Keys:
    try:
        return Keys(swarm)
    except ValueError as exc:
        raise MonitorArgsError(str(exc)) from None
