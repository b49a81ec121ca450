"""The one-click Foxglove layout for the swarm view (``docs/foxglove-layout.json``), built
with the Foxglove SDK's layout types so it stays a layout Foxglove reads.

Left: the 3-D panel on ``/scene``, fixed frame ``world``, the camera following the
``leader`` frame (``/tf``) at an angle from above: the formation stays in view as the leader
flies, at whatever altitude the vehicles hover. Right, top to bottom: V(t) and Σ‖δ‖² from
``/metrics``; the log (``/log``, the swaps and warnings); agent 1's telemetry as raw
messages (pick another agent's topic in the panel). Regenerate the file with
``python -m ground.foxglove.layout > docs/foxglove-layout.json`` (a test checks it is).
"""

from __future__ import annotations

import json
import sys

import foxglove.layouts as fl

from ground.foxglove.scene import FRAME_LEADER, FRAME_WORLD, LOG, METRICS, SCENE, agent_topic

__all__ = ["layout", "layout_json"]


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(title="swarm (following the leader)", config=fl.ThreeDeeConfig(
        follow_tf=FRAME_LEADER, fixed_frame=FRAME_WORLD, follow_mode="follow-position",
        camera_state=fl.ThreeDeeCameraState(distance=6.0, perspective=True, phi=50.0,
                                            theta_offset=0.0, target=(0.0, 0.0, 0.0)),
        topics={SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings()}))
    v = fl.PlotPanel(title="V(t) = sum V_i (eq. 8)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{METRICS}.V", label="V")], show_legend=True))
    d = fl.PlotPanel(title="sum |delta_i|^2 [m^2]", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{METRICS}.sum_delta_sq", label="sum |delta|^2")],
        show_legend=True))
    log = fl.LogPanel(title="swaps and warnings", config=fl.LogConfig(topic_to_render=LOG))
    tel = fl.RawMessagesPanel(title="telemetry", config=fl.RawMessagesConfig(
        topic_path=agent_topic(1, "telemetry")))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=v), fl.SplitItem(content=d), fl.SplitItem(content=log),
        fl.SplitItem(content=tel)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(proportion=1, content=right)]))


def layout_json() -> str:
    """The layout file's text (indented, newline-terminated)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())
