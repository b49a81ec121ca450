"""The plant's statistics (``plant/stats``): pure codec, the server's figures, and a real
router session on loopback."""

from __future__ import annotations

import math
import time

import msgpack
import pytest
from conftest import PlantFactory
from plant_scenarios import quad_scenario

from gscommon.plant_stats import (
    PlantStats,
    PlantStatsDecodeError,
    decode_plant_stats,
    encode_plant_stats,
    implausible,
)
from gscommon.wire import WireError

SAMPLE = PlantStats(12.0, 11_800, 0.9833, 3, 0.2, 1)


def test_literal_bytes_and_round_trip() -> None:
    buf = encode_plant_stats(PlantStats(1.0, 1000, 1.0, 0, 0.0, 0))
    assert msgpack.unpackb(buf) == {"v": 1, "t": 1.0, "steps": 1000, "rtf": 1.0, "overruns": 0,
                                    "skipped": 0.0, "contacts": 0}
    assert decode_plant_stats(encode_plant_stats(SAMPLE)) == SAMPLE


_GOOD = {"v": 1, "t": 1.0, "steps": 10, "rtf": 1.0, "overruns": 0, "skipped": 0.0,
         "contacts": 0}


@pytest.mark.parametrize(("payload", "words"), [
    (b"", "not msgpack"), (b"\xc1", "not msgpack"), (msgpack.packb([1, 2]), "expected a map"),
    (msgpack.packb({**_GOOD, "v": 2}), "schema version 2"),
    (msgpack.packb({**_GOOD, "rtf": float("nan")}), "'rtf'"),
    (msgpack.packb({**_GOOD, "t": -1.0}), "'t'"),
    (msgpack.packb({**_GOOD, "steps": 1.5}), "'steps'"),
    (msgpack.packb({**_GOOD, "overruns": -1}), "'overruns'"),
    (msgpack.packb({**_GOOD, "contacts": True}), "'contacts'"),
    (msgpack.packb({k: v for k, v in _GOOD.items() if k != "skipped"}), "'skipped'"),
])
def test_decoder_rejects(payload: bytes, words: str) -> None:
    with pytest.raises(PlantStatsDecodeError, match=words):
        decode_plant_stats(payload)


def test_encoder_refuses_non_finite() -> None:
    with pytest.raises(WireError, match="real_time_factor"):
        encode_plant_stats(PlantStats(0.0, 0, math.inf, 0, 0.0, 0))


def test_server_statistics_are_the_loop_counters(make_plant: PlantFactory) -> None:
    """Real-time factor = steps x dt / wall time; skipped time = skipped steps x dt."""
    srv = make_plant(quad_scenario(1))
    srv.stop()
    srv.stats.clear()
    srv.stats.update(steps=900, overruns=2, skipped_steps=50, contacts=1)
    st = srv.statistics(1.0)
    assert st == PlantStats(1.0, 900, pytest.approx(900 * srv.dt_s), 2,
                            pytest.approx(50 * srv.dt_s), 1)
    assert srv.statistics(0.0).real_time_factor > 0  # no division by zero at start-up
    assert implausible(st) is None


@pytest.mark.parametrize(("stats", "words"), [
    # a fuzzed copy of a real report: overruns changed, nothing skipped (the new user's
    # "PLANT BEHIND (73 overruns)" for the rest of the run)
    (PlantStats(12.0, 12_000, 1.0, 73, 0.0, 0), "73 overruns with 0 s of physics skipped"),
    (PlantStats(12.0, 11_000, 0.9, 0, 0.5, 0), "0 overruns with 0.5 s"),
    (PlantStats(12.0, 5, 0.0004, 6, 1.0, 0), "6 overruns in 5 steps"),
    (PlantStats(12.0, 12_000, 1.0, 1, 0.2, 0), "exceed the plant's 12 s of wall time"),
    (PlantStats(1.0, 1000, 5.0, 0, 0.0, 0), "5 s simulated"),
])
def test_implausible_reports_say_why(stats: PlantStats, words: str) -> None:
    assert words in (implausible(stats) or "")


def test_a_behind_plants_report_is_plausible() -> None:
    assert implausible(SAMPLE) is None
    assert implausible(PlantStats(0.0, 0, 0.0, 0, 0.0, 0)) is None


@pytest.mark.integration
def test_stats_published_on_zenoh_about_once_a_second_and_at_the_end(
        make_plant: PlantFactory) -> None:
    zenoh = pytest.importorskip("zenoh")
    from ground.launch.processes import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as router:
        sub = router.declare_subscriber("gs/statswarm/plant/stats",
                                        zenoh.handlers.RingChannel(64))
        srv = make_plant(quad_scenario(1), truth_swarm="statswarm",
                         truth_connect=(endpoint,))
        assert srv.truth is not None
        seen: list[PlantStats] = []
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and len(seen) < 2:
            s = sub.try_recv()
            if s is None:
                time.sleep(0.01)
                continue
            seen.append(decode_plant_stats(s.payload.to_bytes()))
        assert len(seen) == 2, seen
        assert 0.5 < seen[1].wall_s - seen[0].wall_s < 1.5
        assert seen[1].steps > seen[0].steps > 0 and seen[1].real_time_factor > 0.5
        assert [implausible(x) for x in seen] == [None, None]  # the reader keeps real ones
        srv.stop()  # the last sample, on the way out
        deadline = time.monotonic() + 3.0
        last = None
        while time.monotonic() < deadline and (last is None or last.wall_s <= seen[1].wall_s):
            s = sub.try_recv()
            if s is None:
                time.sleep(0.01)
                continue
            last = decode_plant_stats(s.payload.to_bytes())
        assert last is not None and last.steps >= seen[1].steps
        assert implausible(last) is None
        sub.undeclare()
