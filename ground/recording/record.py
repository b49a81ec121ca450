"""``goalswap record --out FILE.mcap``: every key of a swarm into an MCAP file.

Theory of operation: one zenoh subscriber on ``gs/<swarm>/**`` and one liveliness
subscriber (history on) hand samples over through RingChannels — nothing runs in zenoh's
callbacks. The main thread polls both every ``poll_s`` (10 ms: a sample's ``log_time``, the
wall clock when it is taken off the ring, is at most that late), converts each payload with
:func:`ground.recording.schemas.convert` and appends it to :class:`McapSink`, which finalises an
MCAP chunk every ``flush_s`` (0.1 s) so a killed recorder loses at most that much. SIGINT,
SIGTERM or the end of ``--duration`` finish the file (summary and indexes written) and exit 0,
printing one line with the message count per kind.

Layout of the file (docs/recording.md): one channel per key (topic = key, ``json``
messages, one ``jsonschema`` schema per kind), ``publish_time`` the payload's wall-clock
stamp where it has one; undecodable payloads verbatim on ``_raw/<key>`` channels
(``application/octet-stream``, no schema); metadata ``goalswap`` (swarm, version, start
time, zenoh endpoints, scenario name) and, with ``--scenario``, the TOML as the attachment
``scenario.toml``; at the end the metadata ``goalswap.counts``. Next to them the Foxglove
channels of the live view (``/scene``, ``/tf``, ``/metrics``, ``/log``, ``/agent/<id>/...``;
docs/foxglove.md), built from the same samples by the same
:class:`ground.foxglove.scene.SceneBuilder` at the recorder's receive times, so the file
replays in Foxglove's 3-D panel as it flew.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import os
import signal
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable
from contextlib import ExitStack
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from ground.foxglove.scene import FoxChannel, FoxOut, SceneBuilder
from ground.recording.schemas import (
    LIVELINESS,
    RAW_ENCODING,
    RAW_PREFIX,
    Converted,
    convert,
    liveliness_json,
    schema_bytes,
)
from gscommon.binding import sender_mismatch
from gscommon.errors import GoalswapError
from gscommon.keys import Keys, agent_of_key
from gscommon.scenario import Scenario
from gscommon.secure import RECORDER, RoleCreds, add_secure_argument, resolve_secure
from gscommon.validate import OneLineParser, duration_s, key_segment

__all__ = ["McapSink", "RecordError", "goalswap_version", "main", "record", "run_metadata"]

PROFILE = "goalswap"
SCENARIO_ATTACHMENT = "scenario.toml"
META_NAME = "goalswap"
COUNTS_NAME = "goalswap.counts"
_MAX_PER_PASS = 20_000  # samples taken off the ring per poll before flushing/stop checks


class RecordError(GoalswapError):
    """A recording that cannot be made as asked (bad output path, bad option)."""


def goalswap_version() -> str:
    try:
        return importlib.metadata.version("goalswap")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class McapSink:
    """Writes zenoh samples into an MCAP stream. Times are passed in (ns since the epoch).

    ``counts`` holds messages per kind (``raw`` for undecodable payloads)."""

    def __init__(self, stream: IO[bytes], swarm: str, metadata: dict[str, str],
                 scenario_toml: str | None = None, start_ns: int = 0,
                 chunk_size: int = 1 << 20, scene: SceneBuilder | None = None) -> None:
        self.root = Keys(swarm).root
        self._est_prefix = self.root + "/est/"  # the beacons the live view draws
        self.writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library=f"goalswap {goalswap_version()}")
        self.counts: Counter[str] = Counter()
        self.raw_reasons: Counter[str] = Counter()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._raw: dict[str, int] = {}
        self._kinds: dict[str, str] = {}  # topic -> kind of its channel
        self.scene = scene  # the Foxglove channels' builder (None: raw channels only)
        self.foxglove = 0  # messages written on the Foxglove channels
        self._fox: dict[str, int] = {}  # Foxglove topic -> channel id
        self.writer.add_metadata(META_NAME, metadata)
        if scenario_toml is not None:
            self.writer.add_attachment(start_ns, start_ns, SCENARIO_ATTACHMENT,
                                       "application/toml", scenario_toml.encode())
        self._closed = False

    def _schema(self, kind: str) -> int:
        sid = self._schemas.get(kind)
        if sid is None:
            sid = self.writer.register_schema(f"goalswap.{kind}", SchemaEncoding.JSONSchema,
                                              schema_bytes(kind))
            self._schemas[kind] = sid
        return sid

    def _channel(self, topic: str, kind: str) -> int:
        cid = self._channels.get((topic, kind))
        if cid is None:
            cid = self.writer.register_channel(topic, MessageEncoding.JSON, self._schema(kind),
                                               {"kind": kind})
            self._channels[(topic, kind)] = cid
        return cid

    def write_sample(self, key: str, payload: bytes, rx_ns: int) -> str:
        """Record one sample; returns its kind (``raw`` if it did not decode)."""
        out = convert(key, payload, self.root)
        if isinstance(out, Converted):
            # a key keeps the kind of its first message: a valid message of another kind
            # later (possible only on keys outside the table) goes to the raw channel
            if self._kinds.setdefault(key, out.kind) == out.kind:
                cid = self._channel(key, out.kind)
                pub = out.publish_time_ns if out.publish_time_ns is not None else rx_ns
                self.writer.add_message(cid, rx_ns, out.data, pub)
                self.counts[out.kind] += 1
                self._to_scene(key, out, rx_ns)
                return out.kind
            reason = f"a {out.kind} on a channel of {self._kinds[key]}"
        else:
            reason = out.reason
        rid = self._raw.get(key)
        if rid is None:
            rid = self.writer.register_channel(RAW_PREFIX + key, RAW_ENCODING, 0,
                                               {"key": key, "first_error": reason})
            self._raw[key] = rid
        self.writer.add_message(rid, rx_ns, bytes(payload), rx_ns)
        self.counts["raw"] += 1
        self.raw_reasons[reason.split(":")[0][:60]] += 1
        return "raw"

    def write_liveliness(self, key: str, alive: bool, rx_ns: int) -> None:
        cid = self._channel(key, LIVELINESS)
        self.writer.add_message(cid, rx_ns, liveliness_json(key, alive), rx_ns)
        self.counts[LIVELINESS] += 1
        if (self.scene is not None and key.startswith(self.root + "/alive/")
                and (agent := agent_of_key(key)) is not None):
            self.scene.on_liveliness(agent, alive)

    def _to_scene(self, key: str, out: Converted, rx_ns: int) -> None:
        """Hand a decoded sample to the scene builder as the live view would get it (the
        estimate beacons, not the 100 Hz ``ctl`` copies; a sample whose sender is not its
        key's is not believed) and write what it returns, and a frame when one is due."""
        sc = self.scene
        if sc is None or out.msg is None or out.kind in ("Swap", "Command", "CommandAck",
                                                          "PlantStats"):
            return
        if out.kind == "Estimate" and not key.startswith(self._est_prefix):
            return
        if sender_mismatch(self.root, key, out.msg) is not None:
            return
        self._write_fox(sc.take(out.msg, rx_ns, out.data))
        if sc.due(rx_ns):
            self._write_fox(sc.frame(rx_ns))

    def _fox_channel(self, ch: FoxChannel) -> int:
        cid = self._fox.get(ch.topic)
        if cid is None:
            sid = self._schemas.get(ch.schema_name)
            if sid is None:
                sid = self._schemas[ch.schema_name] = self.writer.register_schema(
                    ch.schema_name, ch.schema_encoding, ch.schema_data)
            cid = self._fox[ch.topic] = self.writer.register_channel(
                ch.topic, ch.message_encoding, sid, {"source": "goalswap foxglove"})
        return cid

    def _write_fox(self, outs: list[FoxOut]) -> None:
        for o in outs:
            self.writer.add_message(self._fox_channel(o.channel), o.log_time_ns, o.data,
                                    o.log_time_ns)
        self.foxglove += len(outs)

    def flush(self) -> None:
        self.writer.flush()

    def close(self, end_ns: int) -> None:
        """Finish the file: counts as metadata, then the summary and indexes."""
        if self._closed:
            return
        self._closed = True
        meta = {k: str(v) for k, v in sorted(self.counts.items())}
        meta["end_ns"] = str(end_ns)
        meta["foxglove"] = str(self.foxglove)
        for reason, n in self.raw_reasons.most_common(10):
            meta[f"raw: {reason}"] = str(n)
        self.writer.add_metadata(COUNTS_NAME, meta)
        self.writer.finish()

    def summary_line(self) -> str:
        total = sum(self.counts.values())
        parts = ", ".join(f"{k} {n}" for k, n in sorted(self.counts.items()))
        fox = f", {self.foxglove} on the Foxglove channels" if self.scene is not None else ""
        return f"{total} messages ({parts or 'none'}){fox}"


# --------------------------------------------------------------------------- the process


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="goalswap record",
                       description="Record every key of a swarm into an MCAP file (JSON "
                                   "messages with JSON schemas: Foxglove, mcap CLI). Stops "
                                   "on SIGINT/SIGTERM or --duration.")
    ap.add_argument("--out", required=True, help="output file, e.g. run/recording.mcap")
    ap.add_argument("--swarm", type=key_segment, default="default",
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help="zenoh endpoint to connect to (repeatable; default "
                         "tcp/127.0.0.1:7447)")
    ap.add_argument("--mode", choices=("client", "peer"), default="client",
                    help="zenoh mode (default client of a router)")
    ap.add_argument("--scenario", default=None,
                    help="scenario TOML to store in the recording (goalswap plot uses it)")
    ap.add_argument("--duration", type=duration_s(), default=None,
                    help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    ap.add_argument("--quiet", action="store_true", help="no line at start")
    add_secure_argument(ap, RECORDER)
    return ap


def _check_out(path: Path) -> None:
    """Refuse an ``--out`` that cannot be written before anything is created or connected:
    a directory, or a path under a file or an unwritable directory (the nearest existing
    ancestor is checked; the missing ones are made only once the session is up)."""
    if path.is_dir():
        raise RecordError(f"--out {path}: is a directory, expected a file name like "
                          f"{path / 'recording.mcap'}")
    anc = path.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise RecordError(f"--out {path}: {anc} is not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise RecordError(f"--out {path}: cannot write: {anc} is not writable")


def _open_out(path: Path) -> IO[bytes]:
    """The output file, with the missing directories above it; whatever it made is removed
    again if the file cannot be opened."""
    made: list[Path] = []
    d = path.parent
    while not d.exists() and d != d.parent:
        made.append(d)
        d = d.parent
    try:
        for m in reversed(made):
            m.mkdir()
        return open(path, "wb")  # noqa: SIM115 - closed by record()
    except OSError as exc:
        for m in made:  # deepest first; a directory someone else filled meanwhile stays
            with contextlib.suppress(OSError):
                m.rmdir()
        raise RecordError(f"--out {path}: cannot write: {exc.strerror or exc}") from None


def record(out: str | Path, swarm: str = "default", connect: tuple[str, ...] | None = None,
           mode: str = "client", scenario_path: str | None = None,
           duration_s: float | None = None, poll_s: float = 0.01, flush_s: float = 0.1,
           should_stop: Callable[[], bool] = lambda: False,
           on_start: Callable[[str], None] | None = None,
           creds: RoleCreds | None = None) -> McapSink:
    """Record until ``should_stop()`` or ``duration_s``; returns the (closed) sink.

    Options, the output path and the scenario are checked first; the output file (and any
    missing directory above it) is created only once the zenoh session is open, so a run
    that cannot reach zenoh leaves nothing behind."""
    from agent.runtime.zsession import DEFAULT_ROUTER

    if duration_s is not None and not duration_s > 0:
        raise RecordError(f"--duration must be positive, found {duration_s}")
    try:
        keys = Keys(swarm)
    except ValueError as exc:
        raise RecordError(f"--swarm: {exc}") from None
    sc_name, toml_text, sc = _read_scenario(scenario_path)
    endpoints = tuple(connect) if connect else (DEFAULT_ROUTER,)
    path = Path(out)
    _check_out(path)
    session = _open_session(mode, endpoints, creds)
    try:
        stream = _open_out(path)
    except BaseException:
        session.close()
        raise
    start_ns = time.time_ns()
    meta = run_metadata(swarm, start_ns, mode, endpoints, sc_name, scenario_path,
                        socket.gethostname())
    sink = McapSink(stream, swarm, meta, toml_text, start_ns, scene=SceneBuilder(sc))
    failure: RecordError | None = None
    try:
        with ExitStack() as subs:
            data_sub, liv_sub = _subscribe(session, keys, subs)
            if on_start is not None:
                on_start(f"goalswap record: {keys.all()} -> {path}")
            _pump(sink, data_sub, liv_sub, duration_s, poll_s, flush_s, should_stop)
    except OSError as exc:  # disk full, file system gone: say so in one line
        failure = RecordError(f"{path}: writing failed: {exc.strerror or exc}")
    finally:
        try:
            sink.close(time.time_ns())
        except OSError as exc:
            failure = failure or RecordError(f"{path}: finishing failed: {exc.strerror or exc}")
        finally:
            with contextlib.suppress(OSError):
                stream.close()
            session.close()
    if failure is not None:
        raise failure
    return sink


def _open_session(mode: str, endpoints: tuple[str, ...], creds: RoleCreds | None) -> Any:
    """The zenoh session (before the output file exists: nothing to clean up on failure)."""
    from agent.runtime.zsession import open_session

    return open_session(mode, connect=endpoints, creds=creds)


def _read_scenario(scenario_path: str | None) -> tuple[str, str | None, Scenario | None]:
    """(scenario name, TOML text, scenario) to store, ("", None, None) without one; the file
    is validated first (a :class:`~gscommon.scenario.ScenarioError` names the key)."""
    if scenario_path is None:
        return "", None, None
    from gscommon.scenario import load_scenario

    sc = load_scenario(scenario_path)  # load checked it decodes
    return sc.name, Path(scenario_path).read_text(encoding="utf-8"), sc


def run_metadata(swarm: str, start_ns: int, mode: str, endpoints: tuple[str, ...],
                 scenario_name: str, scenario_path: str | None, host: str) -> dict[str, str]:
    """The ``goalswap`` metadata record of a recording (docs/recording.md)."""
    return {"swarm": swarm, "goalswap_version": goalswap_version(),
            "start_ns": str(start_ns),
            "start_utc": datetime.fromtimestamp(start_ns / 1e9, UTC).isoformat(),
            "zenoh_mode": mode, "zenoh_connect": ",".join(endpoints),
            "host": host, "scenario_name": scenario_name,
            "scenario_path": str(Path(scenario_path).resolve()) if scenario_path else ""}


def _subscribe(session: Any, keys: Keys, stack: ExitStack) -> tuple[Any, Any]:
    """(data, liveliness) RingChannel subscribers on every key of the swarm, undeclared when
    ``stack`` closes (an undeclare that fails is ignored: the session closes next)."""
    import zenoh

    def declared(entity: Any) -> Any:
        def undeclare() -> None:
            with contextlib.suppress(Exception):
                entity.undeclare()
        stack.callback(undeclare)
        return entity

    ring = zenoh.handlers.RingChannel
    data_sub = declared(session.declare_subscriber(keys.all(), ring(1 << 15)))
    liv_sub = declared(session.liveliness().declare_subscriber(keys.all(), ring(4096),
                                                              history=True))
    return data_sub, liv_sub


def _pump(sink: McapSink, data_sub: Any, liv_sub: Any, duration_s: float | None,
          poll_s: float, flush_s: float, should_stop: Callable[[], bool]) -> None:
    """Move samples from the rings into ``sink`` every ``poll_s`` and flush it every
    ``flush_s``, until ``should_stop()`` or ``duration_s``; what is on the rings when
    stopping is still written."""
    import zenoh

    put = zenoh.SampleKind.PUT
    t0 = time.monotonic()
    next_flush = t0 + flush_s
    while True:
        stopping = should_stop() or (duration_s is not None and
                                     time.monotonic() - t0 >= duration_s)
        # bounded per pass, so a flood cannot keep us from flushing or stopping
        for _ in range(_MAX_PER_PASS):
            if (smp := data_sub.try_recv()) is None:
                break
            sink.write_sample(str(smp.key_expr), smp.payload.to_bytes(), time.time_ns())
        while (smp := liv_sub.try_recv()) is not None:
            sink.write_liveliness(str(smp.key_expr), smp.kind == put, time.time_ns())
        if stopping:
            return
        now = time.monotonic()
        if now >= next_flush:
            sink.flush()
            next_flush = now + flush_s
        time.sleep(poll_s)


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    resolve_secure(ap, args, RECORDER)
    stop = False

    def on_signal(_sig: int, _frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        t0 = time.monotonic()
        sink = record(args.out, args.swarm, tuple(args.zenoh) if args.zenoh else None,
                      args.mode, args.scenario, args.duration, should_stop=lambda: stop,
                      on_start=None if args.quiet else
                      (lambda line: print(line, file=sys.stderr, flush=True)),
                      creds=args.creds)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    size = Path(args.out).stat().st_size
    print(f"goalswap record: {args.out}: {sink.summary_line()} in "
          f"{time.monotonic() - t0:.1f} s, {size / 1e6:.2f} MB", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
