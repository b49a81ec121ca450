"""docs/foxglove-layout.json is the layout the code builds, and every topic it shows is one
the view publishes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ground.foxglove.layout import layout_json
from ground.foxglove.scene import CHANNELS, FRAME_LEADER, FRAME_WORLD, agent_topic

DOC = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


def _walk(x: Any) -> list[dict[str, Any]]:
    if isinstance(x, dict):
        return [x] + [d for v in x.values() for d in _walk(v)]
    if isinstance(x, list):
        return [d for v in x for d in _walk(v)]
    return []


def test_the_docs_layout_is_the_generated_one():
    assert DOC.read_text() == layout_json(), (
        "regenerate: python -m ground.foxglove.layout > docs/foxglove-layout.json")


def test_the_layout_shows_only_published_topics_and_frames():
    doc = json.loads(DOC.read_text())
    panels = {p["panelType"]: p["config"] for p in _walk(doc) if p.get("type") == "panel"}
    assert set(panels) == {"ThreeDee", "Plot", "Log", "RawMessages"}
    topics = set(CHANNELS) | {agent_topic(1, "telemetry")}
    assert set(panels["ThreeDee"]["topics"]) <= topics
    assert (panels["ThreeDee"]["followTf"], panels["ThreeDee"]["fixedFrame"]) == (
        FRAME_LEADER, FRAME_WORLD)
    paths = [s["value"] for p in _walk(doc) if p.get("panelType") == "Plot"
             for s in p["config"]["paths"]]
    assert sorted(paths) == ["/metrics.V", "/metrics.sum_delta_sq"]
    assert panels["Log"]["topicToRender"] in topics
    assert panels["RawMessages"]["topicPath"] in topics
