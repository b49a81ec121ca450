"""The live Foxglove view of a real ``goalswap up`` (Example 1, secured as by default), seen
by a WebSocket client speaking the SDK server's subprotocol ``foxglove.sdk.v1``: the
channels are advertised, the scene's vehicles are where the plant's ground truth put them,
the swaps arrive as log lines; and the run's recording carries the same Foxglove channels,
decoded with the schemas it embeds (the SDK's)."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websockets
from mcap.reader import make_reader

from ground.launch.processes import free_tcp_port, free_udp_offset
from ground.recording.reader import load_recording
from tests.conftest import SCENARIOS
from tests.ground.test_foxglove_scene import proto_class

pytestmark = pytest.mark.integration

SUBPROTOCOL = "foxglove.sdk.v1"
WANTED = ("/scene", "/metrics", "/log", "/tf", "/agent/1/telemetry")


class _Lines:
    """A child's combined output, read on a thread (the test polls it)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        assert proc.stdout is not None
        self._t = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._t.start()

    def _read(self, f: Any) -> None:
        for line in f:
            self.lines.append(line)

    def find(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if needle in line:
                    return line
            time.sleep(0.05)
        raise AssertionError(f"no {needle!r} in {''.join(self.lines)[-2000:]}")


async def _connect(url: str, until: float) -> Any:
    """A client of the server at ``url``, retried until it is up (or ``until``)."""
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2)
        except (OSError, websockets.InvalidHandshake, TimeoutError):
            if time.monotonic() > until:
                raise
            await asyncio.sleep(0.1)


def _subscriptions(d: dict[str, Any], channels: dict[str, dict[str, Any]],
                   by_sub: dict[int, str]) -> list[dict[str, int]]:
    """Note an advertisement's channels; the subscriptions to ask for (WANTED ones)."""
    subs = []
    for c in d["channels"]:
        channels[c["topic"]] = c
        if c["topic"] in WANTED:
            sid = len(by_sub) + 1
            by_sub[sid] = c["topic"]
            subs.append({"id": sid, "channelId": c["id"]})
    return subs


async def _watch(url: str, until: float) -> tuple[dict[str, dict[str, Any]],
                                                  dict[str, list[tuple[int, bytes]]]]:
    """Connect, subscribe to WANTED and collect message data until the server goes away
    or ``until`` (monotonic)."""
    ws = await _connect(url, until)
    assert ws.subprotocol == SUBPROTOCOL
    channels: dict[str, dict[str, Any]] = {}
    by_sub: dict[int, str] = {}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in WANTED}
    try:
        while time.monotonic() < until:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise" and (subs := _subscriptions(d, channels, by_sub)):
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif m[0] == 1:  # message data: opcode, subscription id u32, log time u64, data
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                got[by_sub[sid]].append((log_time, m[13:]))
    except websockets.ConnectionClosed:
        pass
    finally:
        await ws.close()
    return channels, got


def test_a_client_sees_the_swarm_live_and_the_recording_replays_it(tmp_path):
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "ground.cli", "up", str(SCENARIOS / "pentagon.toml"),
           "--headless", "--duration", "6", "--no-figures", "--out", str(tmp_path / "run"),
           "--router-port", str(free_tcp_port()), "--port-offset",
           str(free_udp_offset(5, gcs=True)), "--swarm", f"fx{port}",
           "--foxglove-port", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = _Lines(proc)
    try:
        line = out.find("Foxglove: ws://127.0.0.1:", 30)
        url = line.split("Foxglove: ", 1)[1].split()[0]
        channels, got = asyncio.run(_watch(url, time.monotonic() + 90))
        assert proc.wait(60) == 0, "".join(out.lines)[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    run = tmp_path / "run"
    # every channel advertised (the scenario's agents' from the start, whether or not they
    # have sent anything), with the SDK's schemas for the scene, transforms and log
    assert {"/scene", "/tf", "/log", "/metrics", *(f"/agent/{i}/{what}" for i in range(1, 6)
                                                   for what in ("telemetry", "events"))
            } <= set(channels)
    for topic, name in (("/scene", "foxglove.SceneUpdate"), ("/tf", "foxglove.FrameTransforms"),
                        ("/log", "foxglove.Log")):
        c = channels[topic]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("protobuf", name,
                                                                         "protobuf")
    scene_cls = proto_class("foxglove.SceneUpdate",
                            base64.b64decode(channels["/scene"]["schema"]))
    log_cls = proto_class("foxglove.Log", base64.b64decode(channels["/log"]["schema"]))
    rec = load_recording(run / "recording.mcap")
    lo, hi, flown = _check_truth(rec, scene_cls, got["/scene"])
    # the whole scene in most frames (not every one: at the end the agents stop before the
    # plant, so the view has truth but no slot holders and draws no control graph)
    want = {"leader", "control_graph", "leader_estimates", *(f"goal/{i}" for i in range(1, 6))}
    whole = [want <= {e.id for e in scene_cls.FromString(f).entities} for f in flown]
    assert sum(whole) >= 0.5 * len(whole), (sum(whole), len(whole))
    assert whole[len(whole) // 2]
    # the swaps the run made, as log lines; V and sum |delta|^2 plottable
    summary = json.loads((run / "summary.json").read_text())
    swaps = [m for m in (log_cls.FromString(d).message for _, d in got["/log"])
             if m.startswith("swap ")]
    assert summary["field"]["n_swaps"] >= 1 and len(swaps) == summary["field"]["n_swaps"]
    metrics = [json.loads(d) for _, d in got["/metrics"]]
    flying = [m for (t, _), m in zip(got["/metrics"], metrics, strict=True)
              if m["t_mission_s"] is not None and lo <= t <= hi]
    assert len(flying) >= 40 and all(m["V"] is not None and m["V"] >= 0 for m in flying)
    assert flying[-1]["sum_delta_sq"] < 0.05  # converged, as the run's figures say
    assert got["/agent/1/telemetry"] and json.loads(got["/agent/1/telemetry"][-1][1])[
        "agent"] == 1
    _check_recording(run / "recording.mcap")


def _check_truth(rec: Any, scene_cls: Any, scenes: list[tuple[int, bytes]]
                 ) -> tuple[int, int, list[bytes]]:
    """Check the drawn vehicles against the recorded truth; (lo, hi) of the span both
    saw and the scenes drawn in it."""
    # the vehicles are where the plant's ground truth says (the recorder heard the same
    # samples): each drawn position is the newest truth sample the view had, so it is one
    # the recorder recorded within the truth's period (20 Hz) plus delivery jitter; one
    # dropped on the way to either subscriber would make it the previous one (< 5 cm at
    # Example 1's speeds). Only while the recorder ran: the view starts before it (right
    # after the router) and stops after it.
    n = exact = 0
    lo = max(int(tr.rx_ns[0]) for tr in rec.truth.values()) + 300_000_000
    hi = min(int(tr.rx_ns[-1]) for tr in rec.truth.values()) - 300_000_000
    for t_ns, data in scenes:
        if not lo <= t_ns <= hi:
            continue
        for e in scene_cls.FromString(data).entities:
            if not e.id.startswith("vehicle/"):
                continue
            tr = rec.truth[int(e.id.split("/")[1])]
            p = e.spheres[0].pose.position
            near = np.abs(tr.rx_ns - t_ns) <= 300_000_000
            assert near.any(), e.id
            d = np.linalg.norm(tr.pos_m[near] - [p.x, p.y, p.z], axis=1)
            assert d.min() < 0.05, (e.id, d.min())
            n += 1
            exact += bool(d.min() < 1e-9)
    assert n >= 5 * 40, n  # 5 vehicles, 10 Hz, more than 4 s of the run
    assert exact >= 0.9 * n, (exact, n)
    return lo, hi, [d for t, d in scenes if lo <= t <= hi]


def _check_recording(path: Path) -> None:
    """Every message on a Foxglove channel of the recording decodes with the schema the
    file embeds, which is the SDK's."""
    import foxglove

    sdk = {c.get_schema().name: bytes(c.get_schema().data) for c in (
        foxglove.messages.SceneUpdate, foxglove.messages.FrameTransforms,
        foxglove.messages.Log)}
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            if ch.topic.startswith("gs/") or ch.topic.startswith("_raw/"):
                continue
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            if ch.message_encoding == "protobuf":
                assert schema.data == sdk[schema.name]
                proto_class(schema.name, schema.data).FromString(msg.data)
            else:
                json.loads(msg.data)
    assert counts.get("/scene", 0) >= 40 and counts.get("/tf", 0) >= 40
    assert counts.get("/log", 0) >= 1 and counts.get("/agent/3/telemetry", 0) >= 40
