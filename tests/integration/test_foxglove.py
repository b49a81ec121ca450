"""The live Foxglove view of a real ``goalswap up`` (Example 1, secured as by default), seen
by a WebSocket client speaking the SDK server's subprotocol ``foxglove.sdk.v1``: the
channels are advertised, the scene's vehicles are where the plant's ground truth put them,
the swaps arrive as log lines; and the run's recording carries the same Foxglove channels,
decoded with the schemas it embeds (the SDK's). The run is the session's one ``goalswap up``
of Example 1 that test_up's main-job checks read too (tests/integration/example1_up.py)."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from ground.recording.reader import load_recording
from tests.ground.test_foxglove_scene import proto_class
from tests.integration.example1_up import SUBPROTOCOL, Example1Up

pytestmark = pytest.mark.integration


def test_a_client_sees_the_swarm_live_and_the_recording_replays_it(example1_up: Example1Up):
    # the session's one `goalswap up` of Example 1 (8 s, --compare-sim), watched from start
    # to end by a client on its Foxglove port: tests/integration/example1_up.py
    proc = example1_up.proc
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert example1_up.subprotocol == SUBPROTOCOL
    channels, got = example1_up.channels, example1_up.got
    run = example1_up.run_dir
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
