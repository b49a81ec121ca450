"""Contact between vehicles: the pure detector, a plant thread, and a real plant process
whose contact events arrive on zenoh."""

from __future__ import annotations

import itertools
import logging
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import PORTS, PlantFactory
from plant_client import Client, poll
from plant_scenarios import contact_scenario, contact_scenario_text

from gscommon.wire import Event, decode, encode
from sim_plant.contact import Contact, ContactDetector, contact_event

ROOT = Path(__file__).resolve().parents[2]
SET_MODE, ARM = 176, 400


def _two(d: float, x0: float = 0.0) -> np.ndarray:
    return np.array([[x0, 0.0, 0.0], [x0 + d, 0.0, 0.0]])


def test_start_hysteresis_and_end_with_duration_and_closest() -> None:
    det = ContactDetector((1, 2), radius_m=0.1)  # contact < 0.2 m, ends > 0.22 m
    assert det.update(_two(0.30), 0.0) == []
    (c,) = det.update(_two(0.15), 1.0)
    assert c == Contact((1, 2), "start", 1.0, pytest.approx(0.15), pytest.approx(0.15))
    assert det.update(_two(0.12), 1.5) == []  # still in contact: no second start
    assert det.update(_two(0.21), 2.0) == []  # apart by less than the hysteresis
    assert det.active == ((1, 2),)
    (e,) = det.update(_two(0.23), 3.0)
    assert (e.vehicles, e.phase, e.t_s) == ((1, 2), "end", 3.0)
    assert e.distance_m == pytest.approx(0.23)
    assert e.min_distance_m == pytest.approx(0.12) and e.duration_s == pytest.approx(2.0)
    assert det.active == () and det.count == 1
    assert det.update(_two(0.19), 4.0)[0].phase == "start"  # a new contact
    assert det.count == 2


def test_pairs_are_named_by_vehicle_id_lower_first_and_ends_come_first() -> None:
    det = ContactDetector((7, 3, 5), radius_m=0.5)  # rows: vehicle 7, 3, 5
    p = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [10.0, 0.0, 0.0]])
    assert [(c.vehicles, c.phase) for c in det.update(p, 0.0)] == [((3, 7), "start")]
    p[1] = [10.5, 0.0, 0.0]  # vehicle 3 jumps from 7 to 5
    assert [(c.vehicles, c.phase) for c in det.update(p, 0.1)] == [((3, 7), "end"),
                                                                    ((3, 5), "start")]


def test_threshold_is_exact_far_from_the_origin() -> None:
    # the Gram screen must not misclassify a pair 1 um either side of 2 r at 10 km
    det = ContactDetector((1, 2), radius_m=0.1)
    assert det.update(_two(0.200001, x0=1e4), 0.0) == []
    (c,) = det.update(_two(0.199999, x0=1e4), 0.1)
    assert c.phase == "start" and c.distance_m == pytest.approx(0.199999, abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_started_pairs_equal_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, r = 40, 0.1
    pos = rng.uniform(-0.5, 0.5, size=(n, 3)) + 50.0  # crowded: many pairs within 0.2 m
    det = ContactDetector(range(1, n + 1), r)
    got = {c.vehicles for c in det.update(pos, 0.0)}
    want = {(i + 1, j + 1) for i, j in itertools.combinations(range(n), 2)
            if math.dist(pos[i], pos[j]) < 2 * r}
    assert want and got == want
    assert set(det.active) == want


def test_one_vehicle_and_bad_shapes() -> None:
    assert ContactDetector((4,), 0.1).update(np.zeros((1, 3)), 0.0) == []
    with pytest.raises(ValueError, match=r"expected positions of shape \(2, d\)"):
        ContactDetector((1, 2), 0.1).update(np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError, match="positive vehicle radius"):
        ContactDetector((1, 2), 0.0)


def test_contact_event_on_the_wire() -> None:
    start = Contact((2, 5), "start", 12.5, 0.15, 0.15)
    ev = decode(encode(contact_event(start, 1_700_000_000_000_000)))
    assert ev == Event(0, 1_700_000_000_000_000, "contact",
                       {"vehicles": [2, 5], "distance_m": 0.15, "phase": "start",
                        "plant_t_s": 12.5, "min_distance_m": 0.15})
    end = contact_event(Contact((2, 5), "end", 13.0, 0.23, 0.11, 0.5), 1)
    assert end.data["phase"] == "end" and end.data["duration_s"] == 0.5


def _enter_offboard_accel(c: Client, vid: int, accel: tuple[float, float, float]) -> None:
    start = time.monotonic()
    c.stream_until(lambda: c.accel(*accel, target=vid), lambda: time.monotonic() - start > 1.2,
                   timeout_s=3.0)
    assert c.command(SET_MODE, 1, 6, 0, target=vid) == 0
    assert c.command(ARM, 1, target=vid) == 0


def test_plant_counts_and_logs_a_contact_until_the_pair_is_apart(
        make_plant: PlantFactory, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="sim_plant.server")
    srv = make_plant(contact_scenario(), hover_altitude_m=2.0, gcs_link=False)
    poll(lambda: srv.stats["contacts"] == 1, 3.0, "the contact of vehicles 1 and 2")
    assert srv.contacts.active == ((1, 2),)
    warn = [r for r in caplog.records if r.levelno == logging.WARNING and "CONTACT" in r.message]
    assert len(warn) == 1 and "vehicles 1 and 2" in warn[0].message
    c = Client(PORTS.offboard_remote + 1)  # vehicle 2 flies north, away from vehicle 1
    try:
        c.wait("HEARTBEAT", timeout_s=3.0)
        _enter_offboard_accel(c, 2, (2.0, 0.0, 0.0))
        c.stream_until(lambda: c.accel(2.0, 0.0, 0.0, target=2),
                       lambda: srv.contacts.active == (), timeout_s=5.0)
    finally:
        c.close()
    assert srv.stats["contacts"] == 1  # one contact, however long it lasted
    assert any("contact of vehicles 1 and 2 ended" in r.message for r in caplog.records)


@pytest.mark.integration
def test_real_plant_publishes_contact_start_and_end_on_zenoh(tmp_path: Path) -> None:
    zenoh = pytest.importorskip("zenoh")
    scen = tmp_path / "contact.toml"
    scen.write_text(contact_scenario_text())
    offset = 11500
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:27448"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as router:
        sub = router.declare_subscriber("gs/csw/events/*", zenoh.handlers.RingChannel(64))
        env = dict(os.environ, PYTHONPATH=str(ROOT), MAVLINK20="1")
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_plant", str(scen), "--port-offset", str(offset),
             "--no-gcs", "--hover-altitude-m", "2", "--truth", "csw", "--zenoh-connect",
             "tcp/127.0.0.1:27448"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        events: list[tuple[str, Event]] = []

        def seen(phase: str) -> bool:
            while (s := sub.try_recv()) is not None:
                ev = decode(s.payload.to_bytes())
                assert isinstance(ev, Event)
                events.append((str(s.key_expr), ev))
            if proc.poll() is not None:
                raise AssertionError(f"plant exited with {proc.returncode}: "
                                     f"{proc.communicate(timeout=5)[1]}")
            return any(e.data.get("phase") == phase for _, e in events)

        c = Client(14541 + offset)  # vehicle 2
        try:
            # the contact exists from the first physics step; the plant's zenoh session
            # needs the router up, which it is: the first event is the start
            poll(lambda: seen("start"), 15.0, "the contact start event", step_s=0.02)
            key, start = events[0]
            assert key == "gs/csw/events/plant" and start.agent == 0
            assert start.kind == "contact" and start.data["vehicles"] == [1, 2]
            assert start.data["distance_m"] == pytest.approx(0.15, abs=1e-6)
            assert start.data["phase"] == "start" and start.data["plant_t_s"] >= 0.0
            assert abs(start.t_us * 1e-6 - time.time()) < 30.0  # wall clock stamp
            c.wait("HEARTBEAT", timeout_s=5.0)
            _enter_offboard_accel(c, 2, (2.0, 0.0, 0.0))
            c.stream_until(lambda: c.accel(2.0, 0.0, 0.0, target=2), lambda: seen("end"),
                           timeout_s=10.0)
            end = next(e for _, e in events if e.data.get("phase") == "end")
            assert end.data["vehicles"] == [1, 2] and end.data["distance_m"] > 0.22
            assert end.data["duration_s"] > 1.0  # it lasted through the offboard entry
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
        finally:
            c.close()
            if proc.poll() is None:
                proc.kill()
            _, err = proc.communicate(timeout=5)
            sub.undeclare()
    assert proc.returncode == 0
    assert "WARNING" in err and "CONTACT: vehicles 1 and 2" in err
    assert ", 1 contacts" in err  # the exit statistics
    assert "Traceback" not in err
