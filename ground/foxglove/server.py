"""``goalswap foxglove``: the swarm as a live Foxglove WebSocket (``ws://127.0.0.1:8765``).

Theory of operation: the monitor's zenoh subscriptions (:class:`ground.monitor.watch.SwarmWatch`,
with the same sender and clock checks) are drained every ``POLL_S`` on this thread; each
decoded message goes to the pure :class:`ground.foxglove.scene.SceneBuilder`, whose encoded
Foxglove messages are logged on the Foxglove SDK's channels, served by the SDK's WebSocket
server (subprotocol ``foxglove.sdk.v1``). The scene is drawn every ``--rate`` period only
while a client is subscribed to it; nothing here runs in a zenoh callback. Channels:
docs/foxglove.md. The port: ``--port`` (8765) unless taken, then the next free one of the
following ``PORT_TRIES``, said on stderr.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import foxglove

from ground.foxglove import DEFAULT_PORT, PORT_TRIES
from ground.foxglove.scene import CHANNELS, FoxChannel, FoxOut, SceneBuilder, agent_channel
from ground.monitor.state import MonitorState
from ground.monitor.watch import SwarmWatch
from gscommon.errors import GoalswapError
from gscommon.keys import Keys
from gscommon.scenario import Scenario, load_scenario
from gscommon.secure import MONITOR, add_secure_argument, resolve_secure
from gscommon.truth import TruthSample
from gscommon.validate import OneLineParser, duration_s, key_segment, number, port_number

__all__ = ["DEFAULT_PORT", "FoxgloveError", "LiveView", "main", "serve", "start_server"]

POLL_S = 0.02


class FoxgloveError(GoalswapError):
    """The Foxglove server could not start (no free port, bad option)."""


def start_server(host: str, port: int, context: foxglove.Context,
                 tries: int = PORT_TRIES) -> tuple[Any, int]:
    """The SDK's WebSocket server on ``host``: ``port`` or the next free of ``tries``;
    (server, port) — :class:`FoxgloveError` if none is free."""
    last = ""
    for p in range(port, min(port + tries, 65536)):
        try:
            srv = foxglove.start_server(name="goalswap", host=host, port=p, context=context)
            return srv, int(srv.port)
        except RuntimeError as exc:  # the SDK's FoxgloveError: port taken, bad host
            last = str(exc)
            if "in use" not in last:
                raise FoxgloveError(f"no Foxglove server on {host}:{p}: {last}") from None
    raise FoxgloveError(f"no Foxglove server on {host}:{port}..{p}: every port is taken "
                        f"({last})")


@dataclass
class _Sinks:
    """The SDK channels, one per topic, created when first needed."""

    context: foxglove.Context
    channels: dict[str, foxglove.Channel] = field(default_factory=dict)

    def channel(self, ch: FoxChannel) -> foxglove.Channel:
        c = self.channels.get(ch.topic)
        if c is None:
            c = self.channels[ch.topic] = foxglove.Channel(
                ch.topic, schema=ch.sdk_schema(), message_encoding=ch.message_encoding,
                context=self.context)
        return c

    def log(self, outs: list[FoxOut]) -> None:
        for o in outs:
            self.channel(o.channel).log(o.data, log_time=o.log_time_ns)

    def scene_watched(self) -> bool:
        return any(self.channel(CHANNELS[t]).has_sinks() for t in ("/scene", "/tf", "/metrics"))


class _FeedState(MonitorState):
    """What :class:`SwarmWatch` hands its state, handed to the scene builder instead (the
    monitor's own bookkeeping is not needed here)."""

    def __init__(self, swarm: str, builder: SceneBuilder, sinks: _Sinks,
                 wall_ns: Callable[[], int]) -> None:
        super().__init__(swarm)
        self.builder, self.sinks, self.wall_ns = builder, sinks, wall_ns
        self.bad = 0

    def ingest(self, msg: object) -> None:
        self.received += 1
        self.sinks.log(self.builder.take(msg, self.wall_ns()))

    def on_truth(self, s: TruthSample) -> None:
        self.ingest(s)

    def on_liveliness(self, token: str, agent_id: int, up: bool) -> None:
        if token == "alive":
            self.builder.on_liveliness(agent_id, up)

    def on_malformed(self, source: str, reason: str = "") -> None:
        self.bad += 1

    def tick(self) -> None:
        pass


@dataclass
class LiveView:
    """The live Foxglove view of one swarm on an open zenoh ``session``."""

    session: Any
    keys: Keys
    context: foxglove.Context
    scenario: Scenario | None = None
    period_s: float = 0.1
    wall_ns: Callable[[], int] = time.time_ns

    def __post_init__(self) -> None:
        self.builder = SceneBuilder(self.scenario, self.period_s)
        self.sinks = _Sinks(self.context)
        for ch in CHANNELS.values():  # advertised from the start
            self.sinks.channel(ch)
        for i in range(1, self.scenario.n_agents + 1 if self.scenario is not None else 1):
            for what in ("telemetry", "events"):
                self.sinks.channel(agent_channel(i, what))
        swarm = self.keys.root.split("/", 1)[1]
        self.state = _FeedState(swarm, self.builder, self.sinks, self.wall_ns)
        self.watch = SwarmWatch(self.session, self.keys, state=self.state, history=False)
        self.frame_errors = 0

    def step(self) -> None:
        """Take what arrived; draw the scene when due and somebody watches it. A frame that
        cannot be drawn is skipped and counted (said once on stderr): the view goes on."""
        self.watch.drain()
        now = self.wall_ns()
        if self.builder.due(now) and self.sinks.scene_watched():
            try:
                outs = self.builder.frame(now)
            except Exception as exc:  # noqa: BLE001 - a drawing bug must not stop the view
                self.frame_errors += 1
                if self.frame_errors == 1:
                    print(f"goalswap foxglove: a frame could not be drawn ({type(exc).__name__}:"
                          f" {exc}); skipping such frames", file=sys.stderr, flush=True)
                return
            self.sinks.log(outs)

    def close(self) -> None:
        self.watch.close()
        for c in self.sinks.channels.values():
            c.close()


def serve(session: Any, keys: Keys, scenario: Scenario | None, host: str, port: int,
          stop: Callable[[], bool], rate_hz: float = 10.0,
          on_url: Callable[[str], None] | None = None) -> int:
    """Serve the swarm until ``stop()``; returns the port served on."""
    ctx = foxglove.Context()
    srv, got = start_server(host, port, ctx)
    try:
        if on_url is not None:
            on_url(f"ws://{host}:{got}" + (f" (port {port} is taken)" if got != port else ""))
        view = LiveView(session, keys, ctx, scenario, 1.0 / rate_hz)
        try:
            while not stop():
                view.step()
                time.sleep(POLL_S)
        finally:
            view.close()
    finally:
        srv.stop()
    return got


def main(argv: list[str] | None = None) -> int:
    from agent.runtime.zsession import DEFAULT_ROUTER, open_session

    ap = OneLineParser(prog="goalswap foxglove",
                       description="Serve a swarm as a live Foxglove WebSocket view (3-D "
                                   "scene, V and sum |delta|^2, swaps as log lines; "
                                   "docs/foxglove.md). Stops on SIGINT/SIGTERM or --duration.")
    ap.add_argument("--swarm", default="default", type=key_segment,
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client")
    ap.add_argument("--scenario", default=None,
                    help="scenario file: goals, control graph, vehicle size (else vehicles, "
                         "leader and estimates only)")
    ap.add_argument("--host", default="127.0.0.1",
                    help="address the WebSocket listens on (default 127.0.0.1)")
    ap.add_argument("--port", type=port_number(), default=DEFAULT_PORT,
                    help=f"WebSocket port (default {DEFAULT_PORT}; the next free one if taken)")
    ap.add_argument("--rate", type=number(0.5, 50.0, unit="Hz"), default=10.0,
                    help="scene, transform and metrics rate [Hz] (default 10; 0.5..50)")
    ap.add_argument("--duration", type=duration_s(), default=None,
                    help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    add_secure_argument(ap, MONITOR)
    args = ap.parse_args(argv)
    resolve_secure(ap, args, MONITOR, insecure_default=DEFAULT_ROUTER)
    try:
        keys = Keys(args.swarm)
    except ValueError as exc:
        raise FoxgloveError(str(exc)) from None
    sc = load_scenario(args.scenario) if args.scenario else None
    stopping = False

    def on_signal(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    t_end = time.monotonic() + args.duration if args.duration else float("inf")
    session = open_session(args.mode, connect=args.zenoh, creds=args.creds)
    try:
        serve(session, keys, sc, args.host, args.port,
              lambda: stopping or time.monotonic() >= t_end, args.rate,
              on_url=lambda url: print(f"goalswap foxglove: serving swarm {args.swarm!r} on "
                                       f"{url}", file=sys.stderr, flush=True))
    finally:
        session.close()
    return 0
