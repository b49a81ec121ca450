"""Optional ground truth on zenoh: pure codec, and a real router session on loopback."""

from __future__ import annotations

import time

import msgpack
import pytest
from conftest import PlantFactory
from plant_scenarios import quad_scenario

from gscommon.truth import TruthDecodeError, TruthSample, decode_truth, encode_truth

SAMPLE = TruthSample(3, 1.5, (1.0, 2.0, 3.0), (0.0, 0.1, 0.0), (0.0, 0.05, 0.0), True,
                     "OFFBOARD")


def test_truth_roundtrip() -> None:
    assert decode_truth(encode_truth(SAMPLE)) == SAMPLE


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"v": 2}),
    msgpack.packb({"v": 1, "id": 0, "t": 0.0, "p": [0, 0, 0], "vel": [0, 0, 0],
                   "att": [0, 0, 0], "armed": False, "mode": "X"}),
    msgpack.packb({"v": 1, "id": 1, "t": 0.0, "p": [0, float("nan"), 0], "vel": [0, 0, 0],
                   "att": [0, 0, 0], "armed": False, "mode": "X"}),
])
def test_truth_decoder_rejects(payload: bytes) -> None:
    with pytest.raises(TruthDecodeError):
        decode_truth(payload)


def test_plant_runs_without_a_router(make_plant: PlantFactory) -> None:
    srv = make_plant(quad_scenario(1), truth_swarm="t", truth_connect=("tcp/127.0.0.1:27999",))
    assert srv.truth is None  # warned and disabled, plant serving
    assert srv._thread is not None and srv._thread.is_alive()


@pytest.mark.integration
def test_truth_published_on_zenoh(make_plant: PlantFactory) -> None:
    zenoh = pytest.importorskip("zenoh")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:27447"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as router:
        sub = router.declare_subscriber("gs/testswarm/truth/*", zenoh.handlers.RingChannel(64))
        srv = make_plant(quad_scenario(2), truth_swarm="testswarm",
                         truth_connect=("tcp/127.0.0.1:27447",))
        assert srv.truth is not None
        seen: dict[str, TruthSample] = {}
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and len(seen) < 2:
            s = sub.try_recv()
            if s is None:
                time.sleep(0.01)
                continue
            seen[str(s.key_expr)] = decode_truth(s.payload.to_bytes())
        assert set(seen) == {"gs/testswarm/truth/1", "gs/testswarm/truth/2"}
        assert seen["gs/testswarm/truth/2"].pos_m == pytest.approx((3.0, 1.0, 0.0))
        assert seen["gs/testswarm/truth/1"].mode == "AUTO.LOITER"
        srv.stop()
        sub.undeclare()
