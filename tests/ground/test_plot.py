"""Field recording -> RunResult -> summary.json + figures, on synthetic MCAP files whose V
and formation error are known in closed form."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.core.leader import LeaderTrajectory
from ground.recording.field_run import _edges, closest_pairs, field_data, field_run
from ground.recording.plot import main as plot_main
from ground.recording.plot import plot_recording
from ground.recording.reader import RecordingError, load_recording
from ground.recording.record import McapSink
from gscommon.scenario import load_scenario
from gscommon.truth import TruthSample, encode_truth
from gscommon.wire import Estimate, Event, LeaderState, Telemetry, encode
from tests.conftest import SCENARIOS

SWARM = "syn"
ROOT = f"gs/{SWARM}"
OFFSET_S = 1_700_000_000.0  # wall clock at mission t = 0
PLANT_START_S = OFFSET_S - 5.0  # the plant started 5 s before the mission
H = 0.01  # the agents' control period
A = np.array([[0.3, 0.0], [0.0, -0.2], [0.1, 0.1], [-0.2, 0.05], [0.0, 0.4]])  # (n, d)


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))


def synthetic(tmp_path, sc, duration_s=2.0, truth=True, scenario=True, swap_at=None,
              drop_every=0, name="recording.mcap", events=(), start_s=None):
    """A recording of a swarm whose agent i sits at p0 + G_i + A_i exp(-t) with perfect
    leader estimates: e1 = A_i e^-t, e2 = (k1 - 1) A_i e^-t, so
    V = 1/2 sum |A_i|^2 e^-2t (1 + (k1 - 1)^2) and sum |delta|^2 = sum |A_i|^2 e^-2t."""
    traj = LeaderTrajectory.from_config(sc.leader)
    path = tmp_path / name
    items: list[tuple[float, str, bytes]] = []  # (rx wall s, key, payload)
    n_ticks = int(round(duration_s / H))
    for k in range(-20, n_ticks + 1):  # 0.2 s before the mission
        t = k * H
        running = t >= 0
        p0, v0, u0 = traj.state(max(t, 0.0))
        items.append((OFFSET_S + t + 0.0005, f"{ROOT}/leader/state",
                      encode(LeaderState(_us(max(t, 0.0)), _us(OFFSET_S + t), running,
                                         tuple(p0), tuple(v0) if running else (0.0, 0.0),
                                         tuple(u0) if running else (0.0, 0.0)))))
        for i in range(sc.n_agents):
            if drop_every and i == 1 and k % drop_every == 0:
                continue
            ti = t + 0.001 * i  # agents tick with their own phase
            decay = np.exp(-max(ti, 0.0))
            slot = i
            if swap_at is not None and ti >= swap_at and i in (0, 1):
                slot = 1 - i
            p = traj.state(ti)[0] + sc.goals[i] + A[i] * decay
            v = traj.state(ti)[1] - A[i] * decay
            x_next = traj.stacked(ti + H)  # the estimate after the tick, valid at ti + H
            est = tuple(x_next.ravel()) if running else (0.0,) * 6
            stamp = OFFSET_S + ti + (H if running else 0.0)
            payload = encode(Estimate(i + 1, slot, 0, _us(stamp), tuple(p), tuple(v), est))
            items.append((OFFSET_S + ti + 0.0008, f"{ROOT}/ctl/{i + 1}", payload))
            if k % 5 == 0:
                items.append((OFFSET_S + ti + 0.0009, f"{ROOT}/est/0_0/{i + 1}", payload))
            if truth and k % 5 == 0:
                lat = 0.0 if k == 0 else 0.001 + 0.002 * ((k * 7 + i) % 3) / 2
                tp = ti - (PLANT_START_S - OFFSET_S)
                items.append((OFFSET_S + ti + lat, f"{ROOT}/truth/{i + 1}",
                              encode_truth(TruthSample(i + 1, tp, (p[0], p[1], 10.0),
                                                       (v[0], v[1], 0.0), (0.0, 0.0, 0.0),
                                                       True, "OFFBOARD"))))
            if k % 10 == 0:
                items.append((OFFSET_S + ti + 0.001, f"{ROOT}/telemetry/{i + 1}",
                              encode(Telemetry(i + 1, _us(OFFSET_S + ti), slot, 0, 0.1, 0.1,
                                               0.01, -1.0, (), 100.0, 0.1, 1.0, 50.0,
                                               "offboard", True))))
    if swap_at is not None:
        items.append((OFFSET_S + swap_at + 0.002, f"{ROOT}/events/1",
                      encode(Event(1, _us(OFFSET_S + swap_at), "swap",
                                   {"t": swap_at, "agents": [1, 2], "slots_before": [1, 2],
                                    "slots_after": [2, 1], "e_cur": 1.0, "e_new": 0.5,
                                    "criterion": "paper", "txn": "1:1"}))))
        items.append((OFFSET_S + swap_at + 0.003, f"{ROOT}/events/2",
                      encode(Event(1, _us(OFFSET_S + swap_at), "swap",  # a duplicate report
                                   {"t": swap_at, "agents": [1, 2], "slots_before": [1, 2],
                                    "txn": "1:1"}))))
    for t, key, ev in events:  # (mission time of receipt, key, Event)
        items.append((OFFSET_S + t, f"{ROOT}/{key}", encode(ev)))
    items.append((OFFSET_S + 0.5, f"{ROOT}/ctl/3", b"\xc1junk"))
    if start_s is not None:  # the recorder joined at mission time start_s
        items = [x for x in items if x[0] >= OFFSET_S + start_s]
    items.sort(key=lambda x: x[0])
    with open(path, "wb") as f:
        sink = McapSink(f, SWARM, {"swarm": SWARM},
                        (SCENARIOS / "pentagon.toml").read_text() if scenario else None,
                        start_ns=int(items[0][0] * 1e9))
        for rx, key, payload in items:
            sink.write_sample(key, payload, int(round(rx * 1e9)))
        sink.close(int(items[-1][0] * 1e9))
    return path


def closed_form(sc, t):
    a2 = float(np.sum(A * A))
    k1 = sc.control.k1
    return 0.5 * a2 * np.exp(-2 * t) * (1 + (k1 - 1) ** 2), a2 * np.exp(-2 * t)


@pytest.fixture()
def pent():
    return load_scenario(SCENARIOS / "pentagon.toml")


def test_v_and_formation_error_match_the_closed_form(tmp_path, pent):
    rec = load_recording(synthetic(tmp_path, pent))
    assert rec.counts["raw"] == 1
    res = field_run(rec, pent)
    t = np.asarray(res.t)
    assert res.name == "field" and t[0] == 0.0
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)
    assert t[-1] == pytest.approx(2.0 - H, abs=0.011)  # the leader's last mission sample
    v_exact, dsq_exact = closed_form(pent, t)
    sel = t >= 0.03  # the first tick controls with the scenario's initial (zero) estimate
    # agents tick up to 4 ms off the grid: linear interpolation of e^-2t over 10 ms
    np.testing.assert_allclose(np.asarray(res.v)[sel], v_exact[sel], rtol=2e-4, atol=1e-6)
    # truth at 20 Hz, interpolated: error <= (0.05 s)^2/8 * |d2/dt2| ~ 3e-4 relative
    np.testing.assert_allclose(np.asarray(res.sum_delta_sq)[sel], dsq_exact[sel], rtol=3e-3,
                               atol=1e-6)
    np.testing.assert_allclose(res.est_err[5:], 0.0, atol=2e-4)  # perfect estimates
    assert res.integral_v == pytest.approx(float(np.sum(v_exact[1:]) * 0.01), rel=5e-3)
    np.testing.assert_allclose(res.final_delta, np.linalg.norm(A, axis=1) * np.exp(-t[-1]),
                               rtol=3e-3)
    assert res.final_slot_of == [0, 1, 2, 3, 4]
    assert res.swaps == []
    snaps = [s for s in res.snapshots if s.label == "snapshot"]
    assert len(snaps) == 1 and snaps[0].t_s == pent.snapshot_t_s
    assert snaps[0].positions.shape == (5, 2)


def test_without_truth_delta_comes_from_the_estimates_and_lost_samples_are_bridged(tmp_path,
                                                                                     pent):
    rec = load_recording(synthetic(tmp_path, pent, truth=False, drop_every=3))
    fd = field_data(rec, pent)
    assert fd.delta_source == "estimates"
    res = field_run(rec, pent, fd=fd)
    t = np.asarray(res.t)
    v_exact, dsq_exact = closed_form(pent, t)
    sel = t >= 0.05
    np.testing.assert_allclose(np.asarray(res.v)[sel], v_exact[sel], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(np.asarray(res.sum_delta_sq)[sel], dsq_exact[sel], rtol=1e-3,
                               atol=1e-6)


def test_a_swap_gives_v_before_after_and_snapshots_with_mapped_edges(tmp_path, pent):
    rec = load_recording(synthetic(tmp_path, pent, swap_at=0.5))
    res = field_run(rec, pent)
    assert len(res.swaps) == 1  # the duplicate report of txn 1:1 is dropped
    sw = res.swaps[0]
    assert sw["t"] == 0.5 and sw["agents"] == [1, 2] and sw["slots_after"] == [2, 1]
    v_exact, _ = closed_form(pent, np.array([0.5]))
    assert sw["V_before"] == pytest.approx(float(v_exact[0]), rel=1e-3)
    # with exchanged goals agents 1 and 2 are |G1 - G2| farther from their goals
    assert sw["V_after"] > sw["V_before"] + 0.5
    bef, aft = res.snapshots[0], res.snapshots[1]
    assert (bef.label, aft.label) == ("before", "after")
    assert bef.slot_of.tolist() == [0, 1, 2, 3, 4] and aft.slot_of.tolist() == [1, 0, 2, 3, 4]
    assert bef.highlight == (0, 1)
    assert set(bef.edges) == {(0, 1), (1, 2), (2, 3), (3, 4), (0, 4)}
    # after the swap agent 1 holds slot 2 (neighbours slots 1, 3: agents 2 and 3)
    assert set(aft.edges) == {(0, 1), (0, 2), (2, 3), (3, 4), (1, 4)}
    assert res.final_slot_of == [1, 0, 2, 3, 4]


def test_edges_are_the_slot_graph_through_slot_of():
    ring = np.zeros((4, 4), dtype=bool)
    for a, b in [(0, 1), (1, 2), (2, 3), (3, 0)]:
        ring[a, b] = ring[b, a] = True
    assert set(_edges(ring, np.array([0, 1, 2, 3]))) == {(0, 1), (1, 2), (2, 3), (0, 3)}
    assert set(_edges(ring, np.array([2, 1, 0, 3]))) == {(0, 1), (1, 2), (0, 3), (2, 3)}
    assert set(_edges(ring, np.array([1, 0, 2, 3]))) == {(0, 1), (0, 2), (2, 3), (1, 3)}


def test_plot_writes_the_sim_summary_schema_and_figures(tmp_path, pent):
    synthetic(tmp_path, pent, swap_at=0.5)
    assert plot_main([str(tmp_path), "--quiet"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["schema"] == "goalswap.summary/1" and s["mode"] == "field"
    assert s["scenario"]["name"] == "pentagon" and s["assignment"] == "protocol"
    f = s["field"]
    assert f["n_swaps"] == 1 and len(f["series"]["t"]) == len(f["series"]["V"])
    assert f["final"]["slot_of_agent"] == [2, 1, 3, 4, 5]
    assert s["recording"]["delta_from"] == "truth" and s["recording"]["counts"]["raw"] == 1
    for name in ("swaps.png", "formation.png", "lyapunov.png", "formation_error.png",
                 "separation.png"):
        assert (tmp_path / name).stat().st_size > 5000, name


def test_plot_compare_sim_overlays_the_protocol_simulation(tmp_path, pent):
    path = synthetic(tmp_path, pent, duration_s=0.6, name="x.mcap")
    out = tmp_path / "out"
    s = plot_recording(path, out, compare_sim=True)
    assert set(s) >= {"field", "sim_protocol", "compare_sim"}
    assert s["sim_protocol"]["series"]["t"][-1] == pytest.approx(s["field"]["series"]["t"][-1],
                                                                 abs=0.02)
    assert s["compare_sim"]["integral_V_ratio_field_over_sim"] > 0
    assert (out / "lyapunov.png").is_file() and (out / "formation.png").is_file()


def test_the_field_summary_names_the_scenarios_policy(tmp_path, pent):
    """A field run of an auction scenario is not reported as the paper's policy."""
    path = synthetic(tmp_path, pent, duration_s=0.3)
    toml = (SCENARIOS / "pentagon.toml").read_text()
    assert 'policy = "paper"' in toml
    auction = tmp_path / "auction.toml"
    auction.write_text(toml.replace('policy = "paper"', 'policy = "auction"'))
    s = plot_recording(path, tmp_path / "a", scenario_path=auction, figures=False)
    assert s["field"]["policy"] == "auction"
    assert plot_recording(path, tmp_path / "p", figures=False)["field"]["policy"] == "paper"


def test_bad_input_gets_one_line_errors(tmp_path, pent):
    with pytest.raises(RecordingError, match="no recording.mcap"):
        plot_recording(tmp_path)
    with pytest.raises(RecordingError, match="no such file"):
        plot_recording(tmp_path / "x.mcap")
    path = synthetic(tmp_path, pent, scenario=False, duration_s=0.3)
    with pytest.raises(RecordingError, match="holds no scenario"):
        plot_recording(path)
    sphere = str(SCENARIOS / "sphere14.toml")
    with pytest.raises(RecordingError, match="wrong scenario"):
        plot_recording(path, scenario_path=sphere)
    empty = tmp_path / "empty" / "recording.mcap"
    empty.parent.mkdir()
    with open(empty, "wb") as f:
        McapSink(f, SWARM, {}).close(0)
    with pytest.raises(RecordingError, match="no leader state"):
        plot_recording(empty.parent, scenario_path=SCENARIOS / "pentagon.toml")


def test_end_of_flight_ignores_the_shutdown_stagger_but_not_an_early_death():
    from ground.recording.field_run import _end_of_flight

    assert _end_of_flight([30.0, 30.2, 30.4, 30.1]) == 30.0
    assert _end_of_flight([12.0, 30.2, 30.4, 30.1]) == 30.1  # agent 1 died at 12 s


def _closest_exact(sc, t):
    """Closest pair distance of the synthetic swarm: p_i - p_j = G_i - G_j + (A_i - A_j) e^-t
    (the leader cancels), with the pair (1-based)."""
    best = np.full(len(t), np.inf)
    pair = np.zeros((len(t), 2), dtype=int)
    n = sc.n_agents
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(sc.goals[i] - sc.goals[j] + np.outer(np.exp(-t), A[i] - A[j]),
                               axis=1)
            better = d < best
            best[better] = d[better]
            pair[better] = (i + 1, j + 1)
    return best, pair


@pytest.mark.parametrize("truth", [True, False])
def test_min_distance_series_and_closest_pair_match_the_closed_form(tmp_path, pent, truth):
    rec = load_recording(synthetic(tmp_path, pent, truth=truth))
    res = field_run(rec, pent)
    t = np.asarray(res.t)
    exact, pair = _closest_exact(pent, t)
    assert len(res.min_distance) == len(t)
    sel = t >= 0.03
    np.testing.assert_allclose(np.asarray(res.min_distance)[sel], exact[sel], atol=2e-3)
    k = int(np.argmin(exact[sel])) + int(np.argmax(sel))
    assert res.min_separation_m == pytest.approx(float(exact.min()), abs=2e-3)
    assert res.min_separation_pair == tuple(pair[k])
    assert res.min_separation_t_s == pytest.approx(t[int(np.argmin(res.min_distance))])


def test_closest_pairs_against_brute_force():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-1, 1, size=(7, 50, 3))
    d, i, j = closest_pairs(pos)
    for m in range(50):
        r = {(a, b): float(np.linalg.norm(pos[a, m] - pos[b, m]))
             for a in range(7) for b in range(a + 1, 7)}
        (a, b), best = min(r.items(), key=lambda kv: kv[1])
        assert d[m] == pytest.approx(best) and (i[m], j[m]) == (a, b)
    d1, i1, _ = closest_pairs(pos[:1])
    assert np.isinf(d1).all() and (i1 == -1).all()


def _contact(t_rel_s, phase, **extra):
    data = {"vehicles": [2, 4], "distance_m": 0.15 if phase == "start" else 0.25,
            "phase": phase, "plant_t_s": 5.0 + t_rel_s, "min_distance_m": 0.12, **extra}
    return Event(0, _us(OFFSET_S + t_rel_s), "contact", data)


def test_plot_summary_has_the_sims_separation_keys_contacts_and_safety(tmp_path, pent):
    evs = [
        (0.40, "events/plant", _contact(0.4, "start")),
        (0.41, "events/plant", _contact(0.4, "start")),  # a duplicate delivery
        (0.90, "events/plant", _contact(0.9, "end", duration_s=0.5)),
        (0.30, "events/3", Event(3, _us(OFFSET_S + 0.3), "safety_start",
                                 {"t_s": 0.3, "closest_m": 0.5})),
        (0.31, "events/3", Event(3, _us(OFFSET_S + 0.3), "safety_start",
                                 {"t_s": 0.3, "closest_m": 0.5})),  # duplicate
        (0.50, "events/3", Event(3, _us(OFFSET_S + 0.5), "safety_end",
                                 {"t_s": 0.5, "duration_s": 0.2, "closest_m": 0.45,
                                  "max_correction_m_s2": 1.5})),
        (0.60, "events/5", Event(5, _us(OFFSET_S + 0.6), "safety_start",
                                 {"t_s": 0.6, "closest_m": 0.5})),
        (0.70, "events/5", Event(5, _us(OFFSET_S + 0.7), "safety_end",
                                 {"t_s": 0.7, "duration_s": 0.1, "closest_m": 0.48,
                                  "max_correction_m_s2": 0.5})),
        (0.80, "events/3", Event(3, _us(OFFSET_S + 0.8), "safety_start",
                                 {"t_s": 0.8, "closest_m": 0.5})),  # open at the end
    ]
    synthetic(tmp_path, pent, events=evs)
    assert plot_main([str(tmp_path), "--quiet", "--no-figures"]) == 0
    f = json.loads((tmp_path / "summary.json").read_text())["field"]
    assert len(f["series"]["min_distance"]) == len(f["series"]["t"])
    assert f["min_separation_m"] == pytest.approx(min(f["series"]["min_distance"]))
    assert f["series"]["min_distance"][0] > 0 and len(f["min_separation_pair"]) == 2
    i = f["series"]["min_distance"].index(min(f["series"]["min_distance"]))
    assert f["min_separation_t_s"] == f["series"]["t"][i]
    assert [c["phase"] for c in f["contacts"]] == ["start", "end"]
    assert f["n_contacts"] == 1
    start = f["contacts"][0]
    assert start["vehicles"] == [2, 4] and start["distance_m"] == 0.15
    assert start["t_s"] == pytest.approx(0.4, abs=1e-6)  # mission time of the wall stamp
    assert f["contacts"][1]["duration_s"] == 0.5
    sf = f["safety"]
    assert sf["interventions"] == 3 and sf["agents_intervening"] == 2
    assert sf["active_agent_s"] == pytest.approx(0.3)
    assert sf["by_agent"] == {"3": 2, "5": 1}
    assert sf["enabled"] is True and sf["separation_m"] == pent.safety.min_separation_m


def test_a_recording_that_starts_mid_mission_starts_where_its_data_does(tmp_path, pent,
                                                                        capsys):
    """`goalswap record` started 4.8 s into a mission: `goalswap plot` printed V(0) 3.061
    and int V 13.66, summary.json held V at 3.06 from t = 0 to 4.8 s (no data there) and
    V_at_snapshot (t = 1 s) 3.06, while the live V was 0.0007."""
    synthetic(tmp_path, pent, duration_s=6.0, start_s=4.8)
    assert plot_main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    s = json.loads((tmp_path / "summary.json").read_text())
    f, rec = s["field"], s["recording"]
    t = np.asarray(f["series"]["t"])
    assert rec["starts_at_mission_s"] == pytest.approx(4.8, abs=0.02)
    assert t[0] >= rec["starts_at_mission_s"] and t[0] < 4.85
    v_exact, _ = closed_form(pent, t)
    np.testing.assert_allclose(f["series"]["V"], v_exact, rtol=2e-3, atol=1e-7)
    # the integral covers the recorded span only, and says so
    assert f["integral_span_s"][0] == pytest.approx(t[0])
    assert f["integral_V"] == pytest.approx(float(np.sum(v_exact[1:]) * 0.01), rel=5e-3)
    assert pent.snapshot_t_s < 4.8
    assert f["V_at_snapshot"] is None and "before the recording starts" in \
        f["V_at_snapshot_note"]
    assert rec["note"].startswith("recording starts at t = 4.8")
    assert "V(t = 4.8" in out and "int V over t = 4.8" in out and "V(0)" not in out
    assert "note: recording starts at t = 4.8" in out
    with pytest.raises(RecordingError, match="starts at t = 4.8"):
        plot_recording(tmp_path, compare_sim=True, figures=False)
    # a recording from the start is unchanged: t = 0, no note
    synthetic(tmp_path, pent, duration_s=1.0, name="full.mcap")
    s = plot_recording(tmp_path / "full.mcap", tmp_path / "full", figures=False)
    assert s["field"]["series"]["t"][0] == 0.0 and "note" not in s["recording"]
    assert s["recording"]["starts_at_mission_s"] == 0.0
    assert s["field"]["V_at_snapshot"] is not None
