"""The monitor's zenoh side on an in-process loopback router: hostile payloads are counted
(never raised), liveliness joins/leaves reach the state, ``run_monitor`` prints plain blocks
and JSON lines and stops on request, ``--once`` exits 1 with a reason when nothing arrives."""

from __future__ import annotations

import io
import json
import time

import pytest

from agent.runtime.zsession import open_session
from ground.launch.processes import free_tcp_port, wait_for
from ground.monitor.cli import main, run_monitor
from ground.monitor.state import MonitorState
from ground.monitor.watch import SwarmWatch
from gscommon.keys import Keys
from gscommon.plant_stats import PlantStats, encode_plant_stats
from gscommon.truth import TruthSample, encode_truth
from gscommon.wire import Event, LeaderState, Telemetry, encode

pytestmark = pytest.mark.integration


@pytest.fixture()
def net():
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = open_session("router", connect=[], listen=[ep])
    pub = open_session("client", [ep])
    mon = open_session("client", [ep])
    yield ep, Keys(f"mz{port}"), pub, mon
    mon.close()
    pub.close()
    router.close()


def tel(agent: int) -> Telemetry:
    return Telemetry(agent, 0, agent - 1, 0, 0.1, 0.1, 0.01, -1.0, (), 100.0, 0.5, 1.0, 50.0,
                     "offboard armed=True mode=6.0", True, 1.0, 2.0, 10.0)


def test_hostile_payloads_are_counted_and_liveliness_tracked(net, pentagon):
    ep, keys, pub, mon = net
    state = MonitorState("x", pentagon)
    watch = SwarmWatch(mon, keys, state=state, history=False)
    try:
        token = pub.liveliness().declare_token(keys.alive(2))
        wait_for(lambda: (watch.drain() or True) and state.snapshot()["alive"] == 1, 5,
                 "the alive token")
        junk = [(keys.telemetry(1), b"\xc1garbage"), (keys.truth(1), b"\x93\x01\x02\x03"),
                (keys.events(1), encode(tel(1))), (keys.leader(), b""),
                (keys.cmd(), b"\x95\x01\xa1Cz"), (keys.est("0_0", 1), b"\xff" * 40),
                (keys.ack(1), encode(Event(1, 0, "x", {})))]
        for k, b in junk:
            pub.put(k, b)
        pub.put(keys.telemetry(2), encode(tel(2)))
        pub.put(keys.truth(2), encode_truth(TruthSample(2, 0.0, (0.0, 0.0, 0.0),
                                                        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                        True, "OFFBOARD")))
        pub.put(keys.leader(), encode(LeaderState(1_000_000, 0, True, (0.0, 0.0), (0.0, 0.0),
                                                  (0.0, 0.0))))
        wait_for(lambda: (watch.drain() or True) and
                 state.snapshot()["malformed"]["total"] >= len(junk) and
                 state.snapshot()["seen"] == 1 and
                 state.snapshot()["agents"][1]["delta_m"] is not None, 5,
                 "the junk, one good telemetry, its truth and the leader")
        s = state.snapshot()
        assert s["malformed"]["by_source"] == {"telemetry": 1, "truth": 1, "events": 1,
                                               "leader": 1, "cmd": 1, "estimates": 1,
                                               "acks": 1}
        assert watch.bad == len(junk)
        a2 = s["agents"][1]
        assert a2["slot"] == 2 and a2["alive"] and isinstance(a2["delta_m"], float)
        token.undeclare()
        wait_for(lambda: (watch.drain() or True) and
                 state.snapshot()["agents"][1]["status"] == "left", 5, "the token to go")
        assert [e["kind"] for e in state.snapshot()["events"]
                if e["agent"] == 2] == ["joined", "left"]
    finally:
        watch.close()


def test_run_monitor_plain_and_json_lines_stop_on_request(net, pentagon):
    ep, keys, pub, mon = net
    p = pub.declare_publisher(keys.telemetry(1))
    for mode in ("plain", "json"):
        out = io.StringIO()
        t_end = time.monotonic() + 1.2

        def stop(t_end: float = t_end) -> bool:
            p.put(encode(tel(1)))
            return time.monotonic() > t_end
        snap = run_monitor(mon, keys, pentagon, stop, plain=True, interval_s=0.3,
                           status_line=lambda: "up: all children running",
                           json_lines=mode == "json", out=out)
        assert snap["seen"] == 1 and snap["agents"][0]["slot"] == 1
        text = out.getvalue()
        assert "\x1b" not in text
        if mode == "plain":
            blocks = [b for b in text.split("\n\n") if b.strip()]
            assert len(blocks) >= 2
            assert "up: all children running" in blocks[-1]
            assert "offboard*" in blocks[-1]
        else:
            lines = [json.loads(ln) for ln in text.splitlines()]
            assert len(lines) >= 2 and lines[-1]["schema"] == "goalswap.monitor/1"
    p.undeclare()


def test_once_with_nothing_arriving_exits_1_with_a_reason(net, capsys):
    ep, keys, pub, mon = net
    rc = main(["--once", "--json", "--swarm", "nobody", "--zenoh", ep, "--collect", "0.5"])
    cap = capsys.readouterr()
    assert rc == 1
    assert json.loads(cap.out)["seen"] == 0
    assert "nothing from swarm 'nobody'" in cap.err and len(cap.err.splitlines()) == 1


def test_run_monitor_rich_view_renders_and_stops(net, pentagon):
    ep, keys, pub, mon = net
    p = pub.declare_publisher(keys.telemetry(3))
    out = io.StringIO()
    t_end = time.monotonic() + 0.8

    def stop() -> bool:
        p.put(encode(tel(3)))
        return time.monotonic() > t_end
    snap = run_monitor(mon, keys, pentagon, stop, plain=False, interval_s=0.2,
                       status_line=lambda: "up: ok", out=out)
    p.undeclare()
    assert snap["agents"][2]["slot"] == 3
    text = out.getvalue()
    assert f"swarm {keys.root.split('/')[1]} (pentagon)" in text and "up: ok" in text
    assert "offboard*" in text


def test_once_json_has_the_closest_pair_safety_and_the_plants_contact(net, capsys):
    """Truth of two vehicles 0.01 m apart (in contact), agent 1's filter active and the
    plant's contact event on events/plant, through ``goalswap monitor --once --json``."""
    import dataclasses
    import threading

    from tests.conftest import SCENARIOS

    ep, keys, pub, mon = net
    done = threading.Event()

    def publish() -> None:
        contact = encode(Event(0, 1, "contact", {"vehicles": [1, 2], "distance_m": 0.01,
                                                 "phase": "start", "plant_t_s": 2.0}))
        while not done.is_set():
            for i, x in ((1, 0.0), (2, 0.01)):
                pub.put(keys.telemetry(i), encode(dataclasses.replace(
                    tel(i), safety_active=i == 1, closest_m=0.01)))
                pub.put(keys.truth(i), encode_truth(TruthSample(
                    i, 2.0, (x, 0.0, 10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True,
                    "OFFBOARD")))
            pub.put(keys.events("plant"), contact)  # the monitor may join late: repeat
            done.wait(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        rc = main(["--once", "--json", "--swarm", keys.root.split("/")[1], "--zenoh", ep,
                   "--collect", "1.5", "--scenario", str(SCENARIOS / "pentagon.toml")])
    finally:
        done.set()
        th.join(5)
    s = json.loads(capsys.readouterr().out)
    assert rc == 0
    c = s["closest"]
    assert c["pair"] == [1, 2] and c["source"] == "truth" and c["contact"] is True
    assert c["distance_m"] == pytest.approx(0.01) and c["below_min_separation"] is True
    rows = {a["id"]: a for a in s["agents"]}
    assert rows[1]["safety_active"] is True and rows[2]["safety_active"] is False
    assert rows[1]["closest_m"] == pytest.approx(0.01)
    assert s["contacts"]["seen"] >= 1 and s["contacts"]["active"] == [[1, 2]]
    assert any(e["kind"] == "contact" and e["agent"] is None and e["level"] == "warn"
               for e in s["events"])


def test_an_implausible_plant_report_is_counted_and_the_next_real_one_is_shown(net, pentagon):
    """A forged ``plant/stats`` (a real report with its overruns changed) is dropped and
    counted as malformed; the plant's next report is what the watch holds."""
    ep, keys, pub, mon = net
    state = MonitorState("x", pentagon)
    watch = SwarmWatch(mon, keys, state=state, history=False)
    try:
        real = PlantStats(5.0, 5000, 1.0, 0, 0.0, 0)

        def seen_real() -> bool:  # the watch's subscriber may not reach the router yet: repeat
            pub.put(keys.plant_stats(), encode_plant_stats(real))
            watch.drain()
            return watch.plant_stats == real

        wait_for(seen_real, 5, "the real report")
        pub.put(keys.plant_stats(), encode_plant_stats(PlantStats(5.5, 5500, 1.0, 73, 0.0, 0)))
        wait_for(lambda: (watch.drain() or True) and watch.bad == 1, 5, "the forgery")
        assert watch.plant_stats == real
        assert state.snapshot()["malformed"]["by_source"] == {"plant": 1}
        nxt = PlantStats(6.0, 6000, 1.0, 0, 0.0, 0)
        pub.put(keys.plant_stats(), encode_plant_stats(nxt))
        wait_for(lambda: (watch.drain() or True) and watch.plant_stats == nxt, 5,
                 "the next real report")
    finally:
        watch.close()
