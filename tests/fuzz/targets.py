"""The fuzz targets: every decoder that sees network input, through its public entry point.

A target's ``run(data)`` feeds one input and returns whether it *decoded* (was accepted as
a valid message by that receiver). The only allowed outcomes are: decoded; the one
documented error type (``allowed``); or counted and dropped by the receiver. Anything else
raised is a crash; a receiver's own last-resort catch firing (the plant's
``rx_handler_errors``) is reported as a crash too (:class:`Finding`).

Inputs: the first byte picks raw mode (even) or structured mode (odd); see tests/fuzz/gen.py.
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import msgpack

from tests.fuzz import seeds as S
from tests.fuzz.fakes import FuzzSession, Sample, concrete_key
from tests.fuzz.gen import MavFramer, Source, edited_msgpack

ROOT = Path(__file__).resolve().parents[2]


class Finding(Exception):
    """A receiver swallowed an internal error that its design says cannot happen."""


@dataclass
class Target:
    name: str
    what: str
    run: Callable[[bytes], bool]
    seeds: list[bytes]
    allowed: tuple[type[BaseException], ...] = ()
    max_len: int = 2048
    state: dict[str, Any] = field(default_factory=dict)


def _raw(seeds: list[bytes]) -> list[bytes]:
    return [b"\x00" + s for s in seeds] + [b"\x01" + bytes([i]) * 16 for i in range(8)]


# --------------------------------------------------------------------------- zenoh payloads

def wire_target() -> Target:
    from gscommon.wire import WireError, decode

    payloads = S.wire_payloads()

    def run(data: bytes) -> bool:
        buf = data[1:] if not data or data[0] % 2 == 0 else edited_msgpack(payloads,
                                                                             Source(data[1:]))
        decode(buf)
        return True

    return Target("wire", "gscommon.wire.decode, every message kind", run, _raw(payloads),
                  (WireError,))


def swap_target() -> Target:
    from agent.core.swap_messages import Broadcast, ProtocolError, message_from_dict

    dicts = [msgpack.packb(d) for d in S.swap_dicts()]

    def run(data: bytes) -> bool:
        if data and data[0] % 2:
            buf = edited_msgpack(dicts, Source(data[1:]))
        else:
            buf = data[1:]
        try:
            d = msgpack.unpackb(buf, raw=False, strict_map_key=False)
        except Exception:  # noqa: BLE001 - not msgpack: gscommon.wire refuses it first
            return False
        ok = False
        for fn in (message_from_dict, Broadcast.from_dict):
            try:
                fn(d)
                ok = True
            except ProtocolError:
                pass
        return ok

    return Target("swap_messages", "message_from_dict and Broadcast.from_dict", run,
                  _raw(dicts))


def truth_stats_target() -> Target:
    from gscommon.plant_stats import decode_plant_stats
    from gscommon.truth import decode_truth
    from gscommon.wire import WireError

    payloads = S.truth_payloads() + S.plant_stats_payloads()

    def run(data: bytes) -> bool:
        buf = data[1:] if not data or data[0] % 2 == 0 else edited_msgpack(payloads,
                                                                             Source(data[1:]))
        ok = False
        for fn in (decode_truth, decode_plant_stats):
            try:
                fn(buf)
                ok = True
            except WireError:  # TruthDecodeError, PlantStatsDecodeError
                pass
        return ok

    return Target("truth_stats", "gscommon.truth / plant_stats decoders (monitor, recorder)",
                  run, _raw(payloads))


def _key_tail(src: Source) -> str:
    return src.choice(("1", "2", "3", "5", "0", "1000001", "01", "-1", "x", "", "2/3", "1e3",
                       "\u0663", "99999999999999999999", "0_0_0"))


def _payload(src: Source, payloads: list[bytes]) -> bytes:
    k = src.below(4)
    if k == 0:
        return src.choice(payloads)
    if k == 1:
        return src.take(src.below(64))
    return edited_msgpack(payloads, src)


def _deliver(ses: FuzzSession, src: Source, payloads: list[bytes], rounds: int) -> None:
    """Up to ``rounds`` samples on declared subscribers (any key the pattern allows) and
    liveliness changes with any key string."""
    subs = ses.live_subs()
    for _ in range(1 + src.below(rounds)):
        if ses.liveliness_handlers and src.below(5) == 0:
            pattern, handler = src.choice(ses.liveliness_handlers)
            key = concrete_key(pattern, _key_tail(src)) if src.below(4) else src.take(20).decode(
                "latin-1")
            handler(Sample(key, b"", put=src.flag()))
        elif subs:
            sub = src.choice(subs)
            sub.q.append(Sample(concrete_key(sub.key, _key_tail(src)), _payload(src, payloads)))


def _agent_args() -> argparse.Namespace:
    return argparse.Namespace(rate_hz=None, stale_ms=50.0, on_exit="hold", swarm="t",
                              beacon_hz=20.0, no_ga=False, no_safety=False, leader_loss_s=1.0,
                              leader_loss_action="hold", mode="client")


def agent_target() -> Target:
    """The follower's whole receive path: samples on every key it subscribes (estimates in
    its cells, ctl/<j>, leader/state, events/leader, swap/<me>/<src>, cmd, telemetry/*) and
    liveliness changes, drained by the tick's poll into the follower core, the swap adapter
    and the command handler."""
    import logging

    from agent.runtime.endpoints import AgentEndpoints
    from agent.runtime.main import Agent
    from gscommon.scenario import load_scenario

    logging.getLogger("goalswap").setLevel(logging.CRITICAL)
    sc = load_scenario(ROOT / "scenarios" / "pentagon.toml")
    payloads = S.wire_payloads(me=1)
    st: dict[str, Any] = {}

    def fresh() -> None:
        ag = Agent(sc, 1, _agent_args())
        ses = FuzzSession()
        ag.attach(AgentEndpoints(ses, ag.keys, 1, ag.grid))
        ag.link = SimpleNamespace(send_command=lambda _name: None)  # type: ignore[assignment]
        ag.io.cells.update((0.0, 0.0, 0.0))
        ag.io.follow_telemetry(True)
        for j in range(1, sc.n_agents + 1):
            for kind in ("alive", "ready"):
                if (change := ag.presence.token(kind, j, True)) is not None:
                    ag.core.slots.set_present(j - 1, change[1])
        ag.io.follow_neighbours(tuple(range(2, sc.n_agents + 1)))
        st.update(agent=ag, ses=ses, n=0, now_us=1_000_000)

    fresh()

    def run(data: bytes) -> bool:
        if st["n"] >= 500:  # a fresh follower now and then: state stays bounded
            fresh()
        st["n"] += 1
        ag, ses = st["agent"], st["ses"]
        before = ag.counters["decode_error"]
        src = Source(data)
        _deliver(ses, src, payloads, 4)
        st["now_us"] += 10_000
        ag._poll(st["now_us"])
        return bool(ag.counters["decode_error"] == before)

    return Target("agent_rx", "the follower's receive path: inbox -> core, swapper, commands",
                  run, [bytes([i]) * 24 for i in range(16)])


def leader_target() -> Target:
    from agent.mission_clock import MissionClock
    from agent.runtime.leader import _LeaderIO
    from gscommon.keys import Keys

    payloads = S.wire_payloads()
    ses = FuzzSession()
    lio = _LeaderIO(ses, Keys("t"), "ready")
    clock = MissionClock("ready", 5)

    def run(data: bytes) -> bool:
        src = Source(data)
        _deliver(ses, src, payloads, 4)
        return lio.feed(clock, 1.0) == 0

    return Target("leader_rx", "the leader's receive path: cmd and the followers' tokens",
                  run, [bytes([i]) * 24 for i in range(16)])


def monitor_target() -> Target:
    """SwarmWatch + MonitorState: every subscribed key, liveliness, then the snapshot the
    live view renders."""
    from ground.monitor.state import MonitorState
    from ground.monitor.watch import SwarmWatch
    from gscommon.keys import Keys
    from gscommon.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "pentagon.toml")
    payloads = S.wire_payloads() + S.truth_payloads() + S.plant_stats_payloads()
    st: dict[str, Any] = {}

    def fresh() -> None:
        ses = FuzzSession()
        watch = SwarmWatch(ses, Keys("t"), state=MonitorState("t", sc), history=False)  # type: ignore[arg-type]
        st.update(ses=ses, watch=watch, n=0)

    fresh()

    def run(data: bytes) -> bool:
        if st["n"] >= 500:
            fresh()
        st["n"] += 1
        watch = st["watch"]
        bad = watch.bad
        src = Source(data)
        _deliver(st["ses"], src, payloads, 4)
        watch.drain()
        if st["n"] % 10 == 0:
            watch.state.snapshot()
        return bool(watch.bad == bad)

    return Target("monitor_rx", "ground monitor: SwarmWatch.drain + MonitorState.snapshot",
                  run, [bytes([i]) * 24 for i in range(16)])


def recorder_target() -> Target:
    from ground.recording.record import McapSink

    payloads = S.wire_payloads() + S.truth_payloads() + S.plant_stats_payloads()
    keys = ("leader/state", "est/0_0/2", "ctl/2", "swap/1/2", "swap/1", "telemetry/2",
            "events/2", "events/leader", "events/plant", "cmd", "ack/2", "truth/1",
            "plant/stats", "other/x", "est/0_0/x", "")
    sink = McapSink(io.BytesIO(), "t", {"run": "fuzz"})

    def run(data: bytes) -> bool:
        src = Source(data)
        key = "gs/t/" + src.choice(keys) if src.below(8) else src.take(12).decode("latin-1")
        kind = sink.write_sample(key, _payload(src, payloads), 1_000)
        if src.below(4) == 0:
            sink.write_liveliness("gs/t/alive/" + _key_tail(src), src.flag(), 2_000)
        return kind != "raw"

    return Target("recorder_write", "goalswap record: convert + McapSink.write_sample", run,
                  [bytes([i]) * 24 for i in range(16)])


def _mcap_seed() -> bytes:
    from ground.recording.record import McapSink

    buf = io.BytesIO()
    sink = McapSink(buf, "t", {"run": "fuzz"}, scenario_toml="name = 'x'\n", chunk_size=256)
    keys = {"Estimate": "est/0_0/{a}", "LeaderState": "leader/state",
            "Telemetry": "telemetry/{a}", "Event": "events/{a}", "Command": "cmd",
            "CommandAck": "ack/{a}", "Swap": "swap/{d}/{a}"}
    t = 1_000
    for rep in range(2):
        for m, p in list(zip(S.wire_messages(), S.wire_payloads(), strict=True))[::2]:
            agent = getattr(m, "agent", None) or getattr(m, "src", None) or "leader"
            t += 1000 + rep
            dest = getattr(m, "dst", 1)
            sink.write_sample("gs/t/" + keys[type(m).__name__].format(a=agent, d=dest), p, t)
        sink.write_sample("gs/t/truth/1", S.truth_payloads()[0], t + 5)
        sink.write_liveliness("gs/t/alive/2", True, t + 6)
    sink.close(t + 10)
    return buf.getvalue()


def mcap_reader_target() -> Target:
    """ground/recording/reader.load_recording on a fuzzed MCAP file."""
    from ground.recording.reader import RecordingError, load_recording

    seed = _mcap_seed()
    tmp = Path(tempfile.mkdtemp(prefix="gs-fuzz-", dir="/dev/shm" if os.path.isdir(
        "/dev/shm") else None)) / "run.mcap"

    def run(data: bytes) -> bool:
        if data and data[0] % 2:  # structured: the seed file with byte edits
            src = Source(data[1:])
            buf = bytearray(seed)
            for _ in range(1 + src.below(8)):
                i = src.below(len(buf))
                if src.below(4) == 0:
                    del buf[i:i + src.below(16)]
                else:
                    buf[i] = src.byte()
            body = bytes(buf)
        else:
            body = data[1:]
        tmp.write_bytes(body)
        load_recording(tmp)
        return True

    return Target("mcap_reader", "the recording reader on fuzzed MCAP files", run,
                  [b"\x00" + seed, b"\x01" + bytes(16)], (RecordingError,), max_len=len(seed) + 512)


def scenario_target() -> Target:
    from gscommon.scenario import ScenarioError, decode_utf8, parse_scenario

    texts = [p.read_bytes() for p in sorted((ROOT / "scenarios").glob("*.toml"))]
    values = ("0", "-1", "1e400", "nan", "inf", "-inf", "[]", "[[]]", "\"\"", "true",
              "99999999999999999999", "{}", "[1, 2", "1.5", "[nan, 0, 0]", "\"x\"")

    def run(data: bytes) -> bool:
        if data and data[0] % 2:  # structured: one real file, values replaced by edge cases
            src = Source(data[1:])
            lines = src.choice(texts).split(b"\n")
            for _ in range(1 + src.below(4)):
                i = src.below(len(lines))
                if b"=" in lines[i] and src.below(3):
                    k, _, _ = lines[i].partition(b"=")
                    lines[i] = k + b"= " + src.choice(values).encode()
                elif src.flag():
                    del lines[i]
                else:
                    lines.insert(i, src.take(src.below(24)))
            body = b"\n".join(lines)
        else:
            body = data[1:]
        parse_scenario(decode_utf8(body, "fuzz.toml"), source="fuzz.toml")
        return True

    return Target("scenario", "scenario TOML from arbitrary bytes (load_scenario's path)",
                  run, [b"\x00" + t for t in texts] + [b"\x01" + bytes([i]) * 8
                                                       for i in range(8)],
                  (ScenarioError,), max_len=8192)


# --------------------------------------------------------------------------- MAVLink

def _frames_by_id(frames: list[bytes]) -> dict[int, list[bytes]]:
    out: dict[int, list[bytes]] = {}
    for f in frames:
        msgid = int.from_bytes(f[7:10], "little")
        out.setdefault(msgid, []).append(f[10:10 + f[1]])
    return out


def _datagram(data: bytes, framer: MavFramer, by_id: dict[int, list[bytes]], sysid: int,
              compid: int) -> bytes:
    if not data or data[0] % 2 == 0:
        return data[1:]
    return framer.frame(Source(data[1:]), by_id, sysid, compid)


def mavcodec_target() -> Target:
    from agent.runtime import mavcodec

    frames = S.agent_inbound_frames()
    by_id, framer = _frames_by_id(frames), MavFramer(S.crc_extras())

    def run(data: bytes) -> bool:
        fr = mavcodec.split_frame(_datagram(data, framer, by_id, 1, 1))
        if fr is None or not fr.crc_ok:
            return False
        if fr.msgid == mavcodec.LOCAL_POSITION_NED_ID:
            mavcodec.decode_local_position_ned(fr.payload)
        elif fr.msgid == mavcodec.HEARTBEAT_ID:
            mavcodec.decode_heartbeat(fr.payload)
        return True

    return Target("mavcodec", "agent/runtime/mavcodec: split_frame + the decoders", run,
                  _raw(frames))


def vehicle_target() -> Target:
    """The agent's MAVLink receive path (VehicleLink._on_datagram: mavcodec fast path and
    the pymavlink fallback), with the vehicle's address and another local one."""
    from agent.runtime.vehicle import VehicleLink

    frames = S.agent_inbound_frames()
    by_id, framer = _frames_by_id(frames), MavFramer(S.crc_extras())
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1, clock=lambda: 1.0)
    link.open()  # a real socket (its sends go to the learned peer: nobody listens there)
    addrs = (("127.0.0.1", 14540), ("127.0.0.1", 40000))

    def run(data: bytes) -> bool:
        rx = link.state.rx_frames
        link._on_datagram(_datagram(data, framer, by_id, 1, 1),
                          addrs[1] if data[-1:] == b"\xff" else addrs[0])
        link.world_state()
        return bool(link.state.rx_frames > rx)

    return Target("vehicle_rx", "agent VehicleLink._on_datagram (fast path + pymavlink)", run,
                  _raw(frames))


def _plant_target(kind: str, key: bytes | None) -> Target:
    """One plant link over real UDP: datagrams sent from a local socket, read by
    Link.receive and dispatched to VehicleEndpoint.handle (the server's handler)."""
    import logging

    import numpy as np

    from sim_plant.commander import Commander, CommanderConfig
    from sim_plant.dynamics import QuadrotorParams
    from sim_plant.endpoint import VehicleEndpoint
    from sim_plant.link import Link
    from sim_plant.setpoints import Limits
    from sim_plant.telemetry import DEFAULT_RATES_HZ, StreamScheduler
    from sim_plant.world import World

    logging.getLogger("sim_plant").setLevel(logging.CRITICAL)
    counters: Counter[str] = Counter()
    link = Link(kind, 1, "127.0.0.1", 0, 9, counters, signing_key=key)
    port = link.sock.getsockname()[1]
    sched = StreamScheduler()
    sched.add_link(0, kind, DEFAULT_RATES_HZ[kind], 0.0)
    cmdr = Commander.create(CommanderConfig(), (0.0, 0.0, 0.0))
    ep = VehicleEndpoint(0, 1, World("quadrotor", np.zeros((1, 3)), QuadrotorParams()), cmdr,
                         sched, Limits(), {kind: link}, counters, 0.0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    tx.setblocking(False)
    frames = S.plant_inbound_frames()
    by_id, framer = _frames_by_id(frames), MavFramer(S.crc_extras(), key)
    t = [0.0]

    def run(data: bytes) -> bool:
        dgram = _datagram(data, framer, by_id, 255, 191)
        if not dgram:
            return False
        handled, errors = counters["rx_messages"], counters["rx_handler_errors"]
        tx.sendto(dgram[:65507], ("127.0.0.1", port))
        t[0] += 0.01
        before = counters["rx_datagrams"]
        for _ in range(100):  # loopback delivery is immediate; bounded anyway
            link.receive(t[0], ep.handle)
            if counters["rx_datagrams"] > before:
                break
        while True:  # acks and replies come back to tx: drop them
            try:
                tx.recv(65535)
            except BlockingIOError:
                break
        if counters["rx_handler_errors"] > errors:
            raise Finding(f"plant {kind} handler raised on {dgram.hex()}")
        return bool(counters["rx_messages"] > handled)

    signed = "signed" if key is not None else "unsigned"
    return Target(f"plant_{kind}_{signed}",
                  f"plant {kind} link ({signed}): Link.receive + VehicleEndpoint.handle, UDP",
                  run, _raw(frames), state={"counters": counters})


def all_targets() -> dict[str, Callable[[], Target]]:
    """Name -> factory (a factory builds the receiver; import costs stay per target)."""
    key = bytes(range(32))
    return {
        "wire": wire_target,
        "swap_messages": swap_target,
        "truth_stats": truth_stats_target,
        "agent_rx": agent_target,
        "leader_rx": leader_target,
        "monitor_rx": monitor_target,
        "recorder_write": recorder_target,
        "mcap_reader": mcap_reader_target,
        "scenario": scenario_target,
        "mavcodec": mavcodec_target,
        "vehicle_rx": vehicle_target,
        "plant_offboard_unsigned": lambda: _plant_target("offboard", None),
        "plant_gcs_unsigned": lambda: _plant_target("gcs", None),
        "plant_offboard_signed": lambda: _plant_target("offboard", key),
        "plant_gcs_signed": lambda: _plant_target("gcs", key),
    }
