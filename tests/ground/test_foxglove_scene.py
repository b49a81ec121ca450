"""The Foxglove scene builder (pure): what the 3-D panel, the plots and the log show for a
given swarm state, decoded with the schemas the messages carry (protobuf descriptors from
the Foxglove SDK), as Foxglove decodes them."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import example, given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from ground.foxglove.scene import CHANNELS, FoxOut, SceneBuilder, arrow_quaternion
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample
from gscommon.wire import Estimate, Event, LeaderState, Telemetry

S = 1_000_000_000
T0 = 1_800_000_000 * S  # a wall clock in ns
Z = 10.0  # the vehicles' hover altitude (2-D scenario)


def proto_class(schema_name: str, data: bytes) -> Any:
    """The message class of ``schema_name`` from a protobuf FileDescriptorSet (what an MCAP
    schema record / a Foxglove advertisement carries)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode(out: FoxOut) -> Any:
    ch = out.channel
    if ch.message_encoding == "json":
        return json.loads(out.data)
    return proto_class(ch.schema_name, ch.schema_data).FromString(out.data)


def by_topic(outs: list[FoxOut]) -> dict[str, list[Any]]:
    got: dict[str, list[Any]] = {}
    for o in outs:
        got.setdefault(o.channel.topic, []).append(decode(o))
    return got


def _xyz(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _rotate(q: Any, v: np.ndarray) -> np.ndarray:
    u = np.array([q.x, q.y, q.z])
    return v + 2 * np.cross(u, np.cross(u, v) + q.w * v)


def _tel(agent: int, slot: int, v_i: float = 0.1) -> Telemetry:
    return Telemetry(agent, T0 // 1000, slot, 0, 0.1, 0.1, v_i, -1.0, (), 100.0, 0.0, 0.0, 0.0,
                     "OFFBOARD armed", True)


def _truth(i: int, p: tuple[float, float, float]) -> TruthSample:
    return TruthSample(i, 1.0, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, "OFFBOARD")


def _leader(p: tuple[float, float] = (1.0, 2.0), v: tuple[float, float] = (0.0, 0.0)
            ) -> LeaderState:
    return LeaderState(3_000_000, T0 // 1000, True, p, v, (0.0, 0.0))


@pytest.fixture
def flying(pentagon: Scenario) -> SceneBuilder:
    """Pentagon, every agent in its own slot at its goal but agent 2 off by (0.3, 0.4)."""
    b = SceneBuilder(pentagon)
    b.take(_leader(), T0)
    for i in range(1, 6):
        g = np.array([1.0, 2.0]) + pentagon.goals[i - 1] + (np.array([0.3, 0.4]) if i == 2 else 0)
        b.take(_truth(i, (float(g[0]), float(g[1]), Z)), T0)
        b.take(_tel(i, i - 1, v_i=0.1 * i), T0)
    return b


def _entities(b: SceneBuilder, t_ns: int = T0) -> dict[str, Any]:
    scene = by_topic(b.frame(t_ns))["/scene"]
    assert len(scene) == 1
    return {e.id: e for e in scene[0].entities}


def test_vehicles_goals_and_assignment_arrows_where_the_swarm_is(flying, pentagon):
    ents = _entities(flying)
    for i in range(1, 6):
        v = ents[f"vehicle/{i}"]
        assert v.frame_id == "world"
        p = _xyz(v.spheres[0].pose.position)
        goal = np.r_[np.array([1.0, 2.0]) + pentagon.goals[i - 1], Z]
        assert_allclose(_xyz(ents[f"goal/{i}"].cubes[0].pose.position), goal)
        assert_allclose(v.spheres[0].size.x, 2 * pentagon.safety.vehicle_radius_m)
        assert v.texts[0].text == f"{i} s{i}"
        if i == 2:
            assert_allclose(p, goal + [0.3, 0.4, 0.0])
            a = ents["assignment/2"].arrows[0]
            assert_allclose(_xyz(a.pose.position), p)
            # the arrow points from the vehicle to its goal and ends there
            tip = p + (a.shaft_length + a.head_length) * _rotate(a.pose.orientation,
                                                               np.array([1.0, 0, 0]))
            assert_allclose(tip, goal, atol=1e-9)
        else:
            assert_allclose(p, goal)
            assert f"assignment/{i}" not in ents  # at its goal: nothing to point at


def test_control_graph_follows_the_slots_through_a_swap(flying, pentagon):
    def edges(b: SceneBuilder) -> tuple[set[frozenset[tuple[float, ...]]], list[Any]]:
        lines = _entities(b)["control_graph"].lines
        pts = [tuple(np.round(_xyz(p), 6)) for p in lines[0].points]
        return {frozenset(pts[k:k + 2]) for k in range(0, len(pts), 2)}, lines

    def at(i: int) -> tuple[float, ...]:
        return tuple(np.round(np.asarray(flying.agents[i].truth.pos_m), 6))

    ring, lines = edges(flying)
    assert ring == {frozenset((at(i), at(j))) for i, j in pentagon.edges}
    # the leader link goes from the leader to the holder of slot 1
    link = [tuple(np.round(_xyz(p), 6)) for p in lines[1].points]
    assert link == [(1.0, 2.0, Z), at(1)]
    # agents 1 and 3 exchange slots: the graph is the slots', so the edges move with them
    flying.take(_tel(1, 2), T0 + S // 10)
    flying.take(_tel(3, 0), T0 + S // 10)
    swapped, lines = edges(flying)
    slot_holder = {1: 3, 2: 2, 3: 1, 4: 4, 5: 5}
    assert swapped == {frozenset((at(slot_holder[i]), at(slot_holder[j])))
                       for i, j in pentagon.edges}
    assert [tuple(np.round(_xyz(p), 6)) for p in lines[1].points][1] == at(3)


def test_metrics_are_the_monitors_V_and_sum_of_delta_squared(flying):
    m = by_topic(flying.frame(T0))["/metrics"][0]
    assert m["V"] == pytest.approx(0.1 * (1 + 2 + 3 + 4 + 5))
    assert m["sum_delta_sq"] == pytest.approx(0.3**2 + 0.4**2)
    assert m["t_mission_s"] == pytest.approx(3.0)
    assert m["vehicles"] == 5 and m["swaps"] == 0
    # 3 s later telemetry and truth are stale: nothing counts, the vehicles turn grey
    late = T0 + 3 * S
    m = by_topic(flying.frame(late))["/metrics"][0]
    assert m["V"] is None and m["sum_delta_sq"] is None and m["vehicles"] == 0


def test_gone_vehicle_is_labelled_and_leaves_the_sums(flying):
    flying.on_liveliness(4, False)
    ents = _entities(flying)
    assert ents["vehicle/4"].texts[0].text.endswith("(gone)")
    assert ents["vehicle/4"].spheres[0].color.a < 1
    m = flying.metrics(T0)
    assert m["V"] == pytest.approx(0.1 * (1 + 2 + 3 + 5))


def test_leader_moves_with_its_state_and_tf_follows_it(pentagon):
    b = SceneBuilder(pentagon)
    b.take(_leader(p=(1.0, 2.0), v=(0.2, 0.0)), T0)
    b.take(_truth(1, (0.0, 0.0, Z)), T0)
    got = by_topic(b.frame(T0 + S // 2))
    leader = {e.id: e for e in got["/scene"][0].entities}["leader"]
    assert_allclose(_xyz(leader.spheres[0].pose.position), [1.1, 2.0, Z])
    tf = got["/tf"][0].transforms[0]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "leader")
    assert_allclose(_xyz(tf.translation), [1.1, 2.0, Z])
    assert tf.timestamp.seconds * S + tf.timestamp.nanos == T0 + S // 2


def test_estimate_spread_is_the_farthest_estimate(pentagon):
    b = SceneBuilder(pentagon)
    b.take(_leader(), T0)
    b.take(_truth(1, (0.0, 0.0, Z)), T0)
    for i, off in ((1, (0.1, 0.0)), (2, (0.0, -0.3))):
        est = (1.0 + off[0], 2.0 + off[1], 0.0, 0.0, 0.0, 0.0)
        b.take(Estimate(i, i - 1, 0, T0 // 1000, (0.0, 0.0), (0.0, 0.0), est), T0)
    spheres = {e.id: e for e in by_topic(b.frame(T0))["/scene"][0].entities}[
        "leader_estimates"].spheres
    centres = sorted(tuple(np.round(_xyz(s.pose.position), 6)) for s in spheres[:-1])
    assert centres == [(1.0, 1.7, Z), (1.1, 2.0, Z)]
    assert spheres[-1].size.x == pytest.approx(2 * 0.3)
    assert b.metrics(T0)["max_estimate_error_m"] == pytest.approx(0.3)


def test_swaps_are_log_lines_once_per_transaction_and_faults_are_warnings(flying):
    swap = Event(2, T0 // 1000, "swap", {"agents": [2, 3], "slots_before": [2, 3],
                                         "e_cur": 1.5, "e_new": 0.5, "txn": "2:7", "t": 1.2})
    outs = flying.take(swap, T0) + flying.take(swap, T0 + 1)
    got = by_topic(outs)
    assert [json.dumps(e["data"]["txn"]) for e in got["/agent/2/events"]] == ['"2:7"'] * 2
    logs = got["/log"]
    assert len(logs) == 2 and "swap agents 2<->3" in logs[0].message
    assert logs[0].name == "agent 2" and logs[0].level == 2  # INFO
    assert flying.swaps == 1
    fault = Event(3, T0 // 1000, "fault", {"what": "link lost"})
    assert by_topic(flying.take(fault, T0))["/log"][0].level == 3  # WARNING
    # the quiet kinds (every assignment instant) are not logged
    assert "/log" not in by_topic(flying.take(Event(3, T0 // 1000, "swap_initiate", {}), T0))


def test_telemetry_is_a_json_channel_per_agent_with_the_1_based_slot(flying):
    (o,) = flying.take(_tel(4, 1), T0)
    assert o.channel.topic == "/agent/4/telemetry"
    assert o.channel.schema_name == "goalswap.foxglove.Telemetry"
    assert json.loads(o.channel.schema_data)["properties"]["slot"]["minimum"] == 1
    assert json.loads(o.data)["slot"] == 2


def test_frames_come_at_the_period(pentagon):
    b = SceneBuilder(pentagon, period_s=0.1)
    assert b.due(T0)
    b.frame(T0)
    assert not b.due(T0 + S // 20) and b.due(T0 + S // 10)


def test_without_a_scenario_or_a_leader_only_what_is_known(pentagon):
    b = SceneBuilder(None)
    b.take(_truth(7, (1.0, 2.0, 3.0)), T0)
    got = by_topic(b.frame(T0))
    assert [e.id for e in got["/scene"][0].entities] == ["vehicle/7"]
    assert "/tf" not in got
    assert got["/metrics"][0]["sum_delta_sq"] is None


def test_the_channels_carry_the_sdks_schemas():
    from foxglove.messages import FrameTransforms, Log, SceneUpdate

    for topic, cls in (("/scene", SceneUpdate), ("/tf", FrameTransforms), ("/log", Log)):
        ch = CHANNELS[topic]
        assert (ch.schema_name, ch.schema_encoding, ch.message_encoding) == (
            cls.get_schema().name, "protobuf", "protobuf")
        assert ch.schema_data == bytes(cls.get_schema().data)


@given(st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3).filter(
    lambda d: math.dist(d, (0, 0, 0)) > 1e-3))
@example((-1.0, 0.0, 4.1016920203473655e-161))  # near -x, every part subnormal (found)
def test_arrow_quaternion_turns_x_onto_the_direction(d):
    x, y, z, w = arrow_quaternion(d)
    assert math.isclose(x * x + y * y + z * z + w * w, 1.0, rel_tol=1e-9)

    class Q:
        pass
    q = Q()
    q.x, q.y, q.z, q.w = x, y, z, w  # type: ignore[attr-defined]
    u = np.asarray(d) / np.linalg.norm(d)
    assert_allclose(_rotate(q, np.array([1.0, 0.0, 0.0])), u, atol=1e-9)


def test_arrow_quaternion_edge_cases():
    assert arrow_quaternion((-2.0, 0.0, 0.0)) == (0.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="non-zero direction"):
        arrow_quaternion((0.0, 0.0, 0.0))


_F = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)
_VEC = st.lists(_F, min_size=1, max_size=4).map(tuple)


@given(msgs=st.lists(st.one_of(
    st.builds(LeaderState, st.integers(0, 2**40), st.integers(0, 2**60), st.booleans(), _VEC,
              _VEC, _VEC),
    st.builds(TruthSample, st.integers(-3, 7), _F, st.tuples(_F, _F, _F),
              st.just((0.0, 0.0, 0.0)), st.just((0.0, 0.0, 0.0)), st.booleans(), st.text()),
    st.builds(Estimate, st.integers(-3, 7), st.integers(-2, 8), st.integers(0, 5),
              st.integers(0, 2**60), _VEC, _VEC, st.lists(_F, max_size=10).map(tuple)),
    st.builds(_tel, st.integers(-3, 7), st.integers(-2, 8), _F),
    st.builds(Event, st.integers(-3, 7), st.integers(0, 2**60),
              st.sampled_from(["swap", "fault", "contact", "x"]),
              st.dictionaries(st.text(max_size=8), st.one_of(_F, st.text(), st.none()),
                              max_size=4))), max_size=12),
       dt=st.integers(0, 3 * S))
def test_whatever_arrives_the_builder_draws_without_raising(pentagon, msgs, dt):
    b = SceneBuilder(pentagon)
    for m in msgs:
        b.take(m, T0)
    for o in b.frame(T0 + dt):
        decode(o)  # and it is valid protobuf / JSON


def test_telemetry_that_json_cannot_carry_is_kept_but_not_copied(flying):
    bad = _tel(3, 2, v_i=float("nan"))
    assert flying.take(bad, T0) == []
    assert flying.agents[3].tel is bad and flying.metrics(T0)["V"] == pytest.approx(1.2)
