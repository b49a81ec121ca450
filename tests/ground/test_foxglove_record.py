"""Recordings carry the live view's Foxglove channels next to the raw ones: written by the
recorder's sink from the samples it records, readable with the ``mcap`` reader and the SDK's
schemas, and invisible to everything that reads the raw channels (plot, fidelity, verdicts).
Also the server's port choice (a real socket on loopback)."""

from __future__ import annotations

import json
import socket

import foxglove
import numpy as np
import pytest
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from ground.foxglove.scene import SceneBuilder
from ground.foxglove.server import FoxgloveError, start_server
from ground.recording.reader import load_recording
from ground.recording.record import COUNTS_NAME, McapSink
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample, decode_truth, encode_truth
from gscommon.wire import Estimate, Event, LeaderState, Telemetry, encode
from tests.ground.test_foxglove_scene import proto_class

ROOT = "gs/t1"
T0 = 1_700_000_000 * 10**9
MS = 1_000_000


def _flight(sc: Scenario) -> list[tuple[str, bytes, int]]:
    """2 s of a pentagon flight as the recorder receives it: leader 50 Hz, truth and
    beacons 20 Hz, ctl 100 Hz, telemetry 10 Hz, one swap event."""
    out: list[tuple[str, bytes, int]] = []
    for k in range(200):  # 10 ms steps
        t = T0 + k * 10 * MS
        us = t // 1000
        p0 = (0.2 * k * 0.01, 0.0)
        if k % 2 == 0:
            out.append((f"{ROOT}/leader/state", encode(LeaderState(
                k * 10_000, us, True, p0, (0.2, 0.0), (0.0, 0.0))), t))
        for i in range(1, 6):
            g = np.array(p0) + sc.goals[i - 1]
            p = (float(g[0]) + 0.01 * i, float(g[1]))
            est = Estimate(i, i - 1, 0, us, p, (0.2, 0.0), (*p0, 0.2, 0.0, 0.0, 0.0))
            out.append((f"{ROOT}/ctl/{i}", encode(est), t))
            if k % 5 == 0:
                out.append((f"{ROOT}/est/0_0/{i}", encode(est), t + 1))
                out.append((f"{ROOT}/truth/{i}", encode_truth(TruthSample(
                    i, k * 0.01, (p[0], p[1], 10.0), (0.2, 0.0, 0.0), (0.0, 0.0, 0.0), True,
                    "OFFBOARD")), t + 2))
            if k % 10 == 0:
                out.append((f"{ROOT}/telemetry/{i}", encode(Telemetry(
                    i, us, i - 1, 0, 0.01 * i, 0.0, 0.00005 * i * i, -1.0, (), 100.0, 0.1,
                    0.5, 50.0, "OFFBOARD armed", True)), t + 3))
        if k == 50:
            out.append((f"{ROOT}/events/2", encode(Event(2, us, "swap", {
                "agents": [2, 3], "slots_before": [2, 3], "e_cur": 1.0, "e_new": 0.4,
                "txn": "2:1", "t": 0.5})), t + 4))
    return out


def _record(tmp_path, sc: Scenario, scene: bool, items, name: str = "rec.mcap"):
    path = tmp_path / name
    with open(path, "wb") as stream:
        sink = McapSink(stream, "t1", {"swarm": "t1"}, None, T0,
                        scene=SceneBuilder(sc) if scene else None)
        for key, payload, rx in items:
            sink.write_sample(key, payload, rx)
        sink.write_liveliness(f"{ROOT}/alive/3", True, T0)
        sink.close(T0 + 3 * 10**9)
    return path, sink


def test_a_recording_replays_the_scene_with_the_sdks_schemas(tmp_path, pentagon):
    items = _flight(pentagon)
    path, sink = _record(tmp_path, pentagon, True, items)
    truth = {}  # vehicle -> [(rx, pos)]
    for key, payload, rx in items:
        if "/truth/" in key:
            s = decode_truth(payload)
            truth.setdefault(s.vehicle_id, []).append((rx, np.array(s.pos_m)))
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        chans = {c.topic: c for c in summary.channels.values()}
        for topic, cls in (("/scene", foxglove.messages.SceneUpdate),
                           ("/tf", foxglove.messages.FrameTransforms),
                           ("/log", foxglove.messages.Log)):
            s = schemas[chans[topic].schema_id]
            assert (s.name, s.encoding, chans[topic].message_encoding) == (
                cls.get_schema().name, "protobuf", "protobuf")
            assert s.data == bytes(cls.get_schema().data)
        assert {f"/agent/{i}/telemetry" for i in range(1, 6)} <= set(chans)
        assert "/agent/2/events" in chans and "/metrics" in chans
        scenes, logs, metrics, tfs = [], [], [], []
        for schema, ch, msg in r.iter_messages(topics=["/scene", "/log", "/metrics", "/tf"]):
            if ch.message_encoding == "json":
                metrics.append(json.loads(msg.data))
                continue
            decoded = proto_class(schema.name, schema.data).FromString(msg.data)
            {"/scene": scenes, "/log": logs, "/tf": tfs}[ch.topic].append((msg.log_time,
                                                                           decoded))
    # 10 Hz over the 2 s, at the recorder's receive times
    assert 18 <= len(scenes) <= 21 and len(tfs) == len(scenes) == len(metrics)
    for t, sc in scenes:
        for e in sc.entities:
            if e.id.startswith("vehicle/"):
                i = int(e.id.split("/")[1])
                # the newest truth sample of that vehicle when the frame was drawn
                rx, pos = max((x for x in truth[i] if x[0] <= t), key=lambda x: x[0])
                pp = e.spheres[0].pose.position
                assert_allclose([pp.x, pp.y, pp.z], pos)
    last = {e.id for e in scenes[-1][1].entities}
    assert {f"vehicle/{i}" for i in range(1, 6)} <= last
    assert {"control_graph", "leader", "leader_estimates"} <= last
    assert [m.message for _, m in logs] == [
        "swap agents 2<->3: slots 2,3 -> 3,2  e 1 -> 0.4  (t=0.50 s)"]
    assert metrics[-1]["swaps"] == 1
    assert metrics[-1]["V"] == pytest.approx(0.00005 * (1 + 4 + 9 + 16 + 25))
    assert metrics[-1]["sum_delta_sq"] == pytest.approx(0.0001 * (1 + 4 + 9 + 16 + 25),
                                                        rel=0.05)
    assert sink.foxglove > 0 and "on the Foxglove channels" in sink.summary_line()


def test_the_raw_channels_and_their_readers_do_not_change(tmp_path, pentagon):
    items = _flight(pentagon)
    with_fox, _ = _record(tmp_path, pentagon, True, items, "a.mcap")
    without, _ = _record(tmp_path, pentagon, False, items, "b.mcap")
    a, b = load_recording(with_fox), load_recording(without)
    assert a.telemetry == b.telemetry and a.events == b.events
    assert set(a.estimates) == set(b.estimates) == {1, 2, 3, 4, 5}
    for i in a.estimates:
        assert_allclose(a.estimates[i].p, b.estimates[i].p)
        assert_allclose(a.truth[i].pos_m, b.truth[i].pos_m)
    assert_allclose(a.leader.p, b.leader.p)
    fox = a.counts.pop("unknown")
    assert fox > 0 and "unknown" not in b.counts
    assert a.counts == b.counts
    assert a.metadata[COUNTS_NAME]["foxglove"] == str(fox)
    # the raw topics themselves: the same messages, byte for byte
    def raw(path):
        with open(path, "rb") as f:
            return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()
                    if c.topic.startswith(ROOT)]
    assert raw(with_fox) == raw(without)


def test_the_server_takes_the_next_port_when_its_own_is_taken():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        srv, port = start_server("127.0.0.1", taken, foxglove.Context(), tries=5)
        try:
            assert taken < port <= taken + 4
        finally:
            srv.stop()
        with pytest.raises(FoxgloveError, match=f"127.0.0.1:{taken}"):
            start_server("127.0.0.1", taken, foxglove.Context(), tries=1)
