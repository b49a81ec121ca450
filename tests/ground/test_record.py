"""goalswap record: the pure JSON conversion and its schemas, the MCAP sink, the reader."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from ground.recording.reader import RecordingError, load_recording
from ground.recording.record import (
    COUNTS_NAME,
    META_NAME,
    SCENARIO_ATTACHMENT,
    McapSink,
    RecordError,
    run_metadata,
)
from ground.recording.record import main as record_main
from ground.recording.schemas import (
    KINDS,
    RAW_ENCODING,
    RAW_PREFIX,
    SCHEMAS,
    Converted,
    Undecodable,
    convert,
    expected_kind,
    message_from_json,
)
from gscommon.plant_stats import PlantStats, decode_plant_stats, encode_plant_stats
from gscommon.truth import TruthSample, decode_truth, encode_truth
from gscommon.wire import (
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Swap,
    Telemetry,
    decode,
    encode,
)

ROOT = "gs/t1"
T_US = 1_700_000_000_000_000

SAMPLES = {  # key -> message of the kind the key carries
    f"{ROOT}/ctl/3": Estimate(3, 2, 1, T_US, (0.5, -0.25), (0.125, 0.0), (0.0,) * 6, (1, 2),
                              (1, 7)),
    f"{ROOT}/est/0_-1/3": Estimate(3, 2, 1, T_US, (0.5, -0.25), (0.125, 0.0), (1.0,) * 6),
    f"{ROOT}/leader/state": LeaderState(1_500_000, T_US + 5, True, (0.25, 0.5), (0.2, 0.0),
                                        (0.0, -0.05)),
    f"{ROOT}/swap/2": Swap(1, 2, {"type": "prepare", "seq": 4, "slots": [1, 2]}),
    f"{ROOT}/telemetry/4": Telemetry(4, T_US, 3, 0, 0.1, 0.2, 0.025, -1.0, (3, 5), 100.0,
                                     0.2, 1.5, 40.0, "offboard", True, 1.0, 3.0, 12.5,
                                     True, 0.75),
    f"{ROOT}/events/1": Event(1, T_US, "swap", {"t": 0.15, "agents": [1, 2], "e_cur": 1.5}),
    f"{ROOT}/events/plant": Event(0, T_US, "contact", {"vehicles": [1, 2], "distance_m": 0.15,
                                                       "phase": "start", "plant_t_s": 3.5}),
    f"{ROOT}/cmd": Command("hold", 3, 0),
    f"{ROOT}/ack/5": CommandAck(5, "hold", 3, True, ""),
    f"{ROOT}/truth/2": TruthSample(2, 12.5, (1.0, 2.0, 10.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.1),
                                   True, "OFFBOARD"),
    f"{ROOT}/plant/stats": PlantStats(12.0, 11_990, 0.99917, 1, 0.01, 0),
}


def _payload(msg):
    if isinstance(msg, PlantStats):
        return encode_plant_stats(msg)
    return encode_truth(msg) if isinstance(msg, TruthSample) else encode(msg)


def _check(schema, value, where="$"):
    """A small JSON Schema checker for the subset our schemas use."""
    types = schema.get("type")
    if types is not None:
        types = types if isinstance(types, list) else [types]
        assert any(_is_type(t, value) for t in types), f"{where}: {value!r} is not {types}"
    if "enum" in schema:
        assert value in schema["enum"], where
    if "minimum" in schema:
        assert value >= schema["minimum"], where
    if isinstance(value, dict):
        for k in schema.get("required", ()):
            assert k in value, f"{where}: missing {k}"
        for k, sub in schema.get("properties", {}).items():
            if k in value:
                _check(sub, value[k], f"{where}.{k}")
    if isinstance(value, list) and "items" in schema:
        for i, x in enumerate(value):
            _check(schema["items"], x, f"{where}[{i}]")


def _is_type(json_type, value):
    """``value`` is of JSON Schema type ``json_type`` (a bool is neither integer nor number)."""
    if json_type == "integer":
        return type(value) is int
    if json_type == "number":
        return type(value) in (int, float)
    py = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    return isinstance(value, py[json_type]) and not (json_type != "boolean"
                                                     and type(value) is bool)


@pytest.mark.parametrize("key", sorted(SAMPLES))
def test_every_kind_converts_to_json_that_fits_its_schema_and_round_trips(key):
    msg = SAMPLES[key]
    out = convert(key, _payload(msg), ROOT)
    assert isinstance(out, Converted), out
    assert out.kind == expected_kind(key, ROOT)
    data = json.loads(out.data)
    _check(SCHEMAS[out.kind], data)
    assert set(data) == set(SCHEMAS[out.kind]["properties"])
    back = message_from_json(out.kind, out.data)
    # JSON carries exactly what the wire decodes to (float32 vectors widened to float64)
    wire = (decode_truth(_payload(msg)) if isinstance(msg, TruthSample) else
            decode_plant_stats(_payload(msg)) if isinstance(msg, PlantStats) else
            decode(_payload(msg)))
    assert back == wire


def test_literal_estimate_json_and_publish_time():
    """The slot index 2 of the message is the slot id 3 in the JSON, as on the wire."""
    out = convert(f"{ROOT}/ctl/3", encode(SAMPLES[f"{ROOT}/ctl/3"]), ROOT)
    assert isinstance(out, Converted)
    assert out.data == (b'{"agent":3,"slot":3,"epoch":1,"t_us":1700000000000000,'
                        b'"p":[0.5,-0.25],"v":[0.125,0.0],"est":[0.0,0.0,0.0,0.0,0.0,0.0],'
                        b'"hears":[1,2],"lock":[1,7],"u":[],"hops":-1}')
    assert out.publish_time_ns == T_US * 1000
    # a recording from before hops existed reads back with hops -1 (unknown)
    old = out.data.replace(b',"hops":-1', b"")
    assert message_from_json("Estimate", old) == message_from_json("Estimate", out.data)
    leader = convert(f"{ROOT}/leader/state", encode(SAMPLES[f"{ROOT}/leader/state"]), ROOT)
    assert isinstance(leader, Converted) and leader.publish_time_ns == (T_US + 5) * 1000
    cmd = convert(f"{ROOT}/cmd", encode(Command("land", 1)), ROOT)
    assert isinstance(cmd, Converted) and cmd.publish_time_ns is None  # no stamp: log_time


def test_key_table():
    assert expected_kind(f"{ROOT}/est/3_4_-1/12", ROOT) == "Estimate"
    assert expected_kind(f"{ROOT}/est/12", ROOT) is None
    assert expected_kind(f"{ROOT}/leader/state", ROOT) == "LeaderState"
    assert expected_kind(f"{ROOT}/truth/1", ROOT) == "Truth"
    assert expected_kind(f"{ROOT}/plant/stats", ROOT) == "PlantStats"
    assert expected_kind(f"{ROOT}/plant/other", ROOT) is None
    assert expected_kind(f"{ROOT}/something/else", ROOT) is None
    assert expected_kind("gs/other/ctl/1", ROOT) is None
    assert set(KINDS) == {"Estimate", "LeaderState", "Swap", "Telemetry", "Event", "Command",
                          "CommandAck", "Truth", "PlantStats"}


def test_wrong_kind_on_a_key_and_garbage_are_undecodable():
    est = encode(SAMPLES[f"{ROOT}/ctl/3"])
    out = convert(f"{ROOT}/leader/state", est, ROOT)
    assert isinstance(out, Undecodable) and "Estimate" in out.reason
    assert isinstance(convert(f"{ROOT}/truth/1", est, ROOT), Undecodable)
    assert isinstance(convert(f"{ROOT}/plant/stats", est, ROOT), Undecodable)
    assert isinstance(convert(f"{ROOT}/ctl/1", b"", ROOT), Undecodable)
    # valid msgpack, an Event whose data holds bytes: not JSON
    bad = encode(Event(1, 5, "fault", {"blob": b"\x00\x01"}))
    assert isinstance(convert(f"{ROOT}/events/1", bad, ROOT), Undecodable)
    # a key outside the table keeps whatever valid kind it carries
    ok = convert(f"{ROOT}/misc", est, ROOT)
    assert isinstance(ok, Converted) and ok.kind == "Estimate"


def test_fuzz_convert_never_raises():
    rng = np.random.default_rng(3)
    payloads = [_payload(m) for m in SAMPLES.values()]
    keys = sorted(SAMPLES) + [f"{ROOT}/x/y"]
    for k in range(3000):
        buf = bytearray(payloads[k % len(payloads)])
        for _ in range(int(rng.integers(1, 4))):
            if buf and rng.random() < 0.7:
                buf[int(rng.integers(0, len(buf)))] = int(rng.integers(0, 256))
            else:
                buf = buf[: int(rng.integers(0, len(buf) + 1))]
        out = convert(keys[k % len(keys)], bytes(buf), ROOT)
        assert isinstance(out, Converted | Undecodable)
        if isinstance(out, Converted):
            json.loads(out.data)


def _write(tmp_path, items, scenario_toml=None, close=True):
    path = tmp_path / "rec.mcap"
    stream = open(path, "wb")  # noqa: SIM115
    sink = McapSink(stream, "t1", {"swarm": "t1", "goalswap_version": "x"}, scenario_toml,
                    start_ns=T_US * 1000)
    for i, (key, payload) in enumerate(items):
        sink.write_sample(key, payload, T_US * 1000 + i * 1_000_000)
    sink.write_liveliness(f"{ROOT}/alive/3", True, T_US * 1000)
    if close:
        sink.close(T_US * 1000 + 10**9)
    else:
        sink.flush()
    stream.close()
    return path, sink


def test_sink_writes_channels_schemas_raw_and_metadata_that_the_mcap_reader_reads(tmp_path):
    items = [(k, _payload(m)) for k, m in SAMPLES.items()]
    items += [(f"{ROOT}/ctl/3", b"\x01garbage"), (f"{ROOT}/leader/state", b"")]
    path, sink = _write(tmp_path, items, scenario_toml='name = "x"\n')
    assert sink.counts["raw"] == 2 and sink.counts["Estimate"] == 2
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(items) + 1
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {f"goalswap.{k}" for k in KINDS} | {"goalswap.Liveliness"}
        assert all(s.encoding == "jsonschema" for s in schemas.values())
        for s in schemas.values():
            json.loads(s.data)
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(SAMPLES) <= set(topics)
        assert topics[f"{ROOT}/ctl/3"].message_encoding == "json"
        raw = topics[RAW_PREFIX + f"{ROOT}/ctl/3"]
        assert raw.message_encoding == RAW_ENCODING and raw.schema_id == 0
        payloads = {c.topic: m.data for _, c, m in r.iter_messages()
                    if c.topic.startswith(RAW_PREFIX)}
        assert payloads[RAW_PREFIX + f"{ROOT}/ctl/3"] == b"\x01garbage"  # kept verbatim
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta[META_NAME]["swarm"] == "t1"
        assert meta[COUNTS_NAME]["raw"] == "2"
        att = list(r.iter_attachments())
        assert [a.name for a in att] == [SCENARIO_ATTACHMENT]
        assert att[0].data == b'name = "x"\n'
        pub = [m.publish_time for _, c, m in r.iter_messages(topics=[f"{ROOT}/ctl/3"])]
        assert pub == [T_US * 1000]
    rec = load_recording(path)
    assert not rec.truncated
    assert rec.counts["raw"] == 2 and rec.counts["Liveliness"] == 1
    assert rec.scenario_toml == 'name = "x"\n' and rec.swarm == "t1"
    assert list(rec.estimates) == [3]
    assert len(rec.estimates[3].stamp_s) == 1  # the beacon repeats the ctl stamp: one sample
    assert rec.leader is not None and rec.leader.running.tolist() == [True]
    np.testing.assert_allclose(rec.leader.p, [[0.25, 0.5]])
    assert rec.truth[2].pos_m.shape == (1, 3)
    assert [e.kind for _, e in rec.events] == ["swap", "contact"]
    assert [s for _, s in rec.plant_stats] == [SAMPLES[f"{ROOT}/plant/stats"]]


def test_reader_keeps_what_a_killed_recorder_wrote(tmp_path):
    items = [(f"{ROOT}/leader/state", encode(SAMPLES[f"{ROOT}/leader/state"]))] * 5
    path, _ = _write(tmp_path, items, close=False)  # flushed chunks, no summary
    rec = load_recording(path)
    assert rec.truncated and rec.leader is not None and len(rec.leader.t_s) == 5


def test_reader_errors_name_the_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        load_recording(tmp_path / "nope.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap at all" * 10)
    with pytest.raises(RecordingError, match="bad.mcap: not an MCAP file"):
        load_recording(bad)
    with pytest.raises(RecordingError, match="directory"):
        load_recording(tmp_path)


def test_record_cli_rejects_bad_options_before_touching_the_network(tmp_path):
    with pytest.raises(RecordError, match="is a directory"):
        record_main(["--out", str(tmp_path), "--zenoh", "tcp/127.0.0.1:1"])
    for bad in (["--duration", "0"], ["--swarm", "a/b"]):  # argparse errors: exit 2
        with pytest.raises(SystemExit) as exc:
            record_main(["--out", str(tmp_path / "a.mcap"), *bad])
        assert exc.value.code == 2
    from gscommon.scenario import ScenarioError

    sc = tmp_path / "bad.toml"
    sc.write_text("name = 3\n")
    with pytest.raises(ScenarioError):
        record_main(["--out", str(tmp_path / "a.mcap"), "--scenario", str(sc)])
    assert not (tmp_path / "a.mcap").exists()


def test_an_out_path_under_a_file_is_refused_before_touching_the_network(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(RecordError, match=r"--out .*f/x/r.mcap: .*f is not a directory"):
        record_main(["--out", str(tmp_path / "f" / "x" / "r.mcap"), "--zenoh",
                     "tcp/127.0.0.1:1"])


def test_run_metadata_names_the_run():
    meta = run_metadata("t1", 1_700_000_000_500_000_000, "client",
                        ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"), "pentagon",
                        "scenarios/pentagon.toml", "gs-host")
    assert meta["start_ns"] == "1700000000500000000"
    assert meta["start_utc"] == "2023-11-14T22:13:20.500000+00:00"
    assert meta["zenoh_connect"] == "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447"
    assert meta["scenario_path"].endswith("/scenarios/pentagon.toml")
    assert meta["scenario_path"].startswith("/")  # resolved
    assert (meta["swarm"], meta["zenoh_mode"], meta["host"], meta["scenario_name"]) == (
        "t1", "client", "gs-host", "pentagon")
    assert all(isinstance(v, str) for v in meta.values())  # MCAP metadata is str -> str
    assert run_metadata("t1", 0, "peer", ("tcp/a:1",), "", None, "h")["scenario_path"] == ""


def test_json_has_no_nan():
    # the wire refuses NaN, so JSON never needs it; float32 values print in full precision
    out = convert(f"{ROOT}/ctl/1", encode(Estimate(1, 0, 0, 1, (0.1, 0.2), (0.0, 0.0),
                                                   (0.0,) * 6)), ROOT)
    assert isinstance(out, Converted)
    d = json.loads(out.data)
    assert all(math.isfinite(x) for x in d["p"]) and abs(d["p"][0] - 0.1) < 1e-7
    assert io.BytesIO(out.data).read().isascii()


def test_reader_counts_json_that_does_not_fit_its_kind(tmp_path):
    """A file from another writer with our schema names but bad values: counted, skipped."""
    from mcap.writer import Writer

    from ground.recording.schemas import schema_bytes

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("goalswap.Estimate", "jsonschema", schema_bytes("Estimate"))
        cid = w.register_channel(f"{ROOT}/ctl/3", "json", sid)
        forged = w.register_channel(f"{ROOT}/ctl/1", "json", sid)  # agent 3 on 1's key
        good = convert(f"{ROOT}/ctl/3", encode(SAMPLES[f"{ROOT}/ctl/3"]), ROOT)
        assert isinstance(good, Converted)
        d = json.loads(good.data)
        bad = [b"not json", b"[1, 2]", json.dumps({**d, "p": ["a", "b"]}).encode(),
               json.dumps({**d, "p": [1.0, 2.0, 3.0, 4.0]}).encode(),
               json.dumps({**d, "v": [1e400, 0.0]}).encode(),  # inf
               json.dumps({**d, "extra": 1}).encode(), json.dumps({"agent": 1}).encode(),
               json.dumps({**d, "agent": "3"}).encode()]
        for i, data in enumerate([good.data, *bad]):
            w.add_message(cid, i, data, i)
        w.add_message(forged, 99, good.data, 99)
        w.finish()
    rec = load_recording(path)
    assert rec.counts["Estimate"] == 1 and rec.counts["bad"] == len(bad)
    assert rec.counts["sender_mismatch"] == 1  # not believed (gscommon/binding.py)
    assert rec.estimates[3].p.shape == (1, 2)


@pytest.mark.parametrize("version", [None, 1, 2, 4])
def test_reader_refuses_an_estimate_schema_of_another_version(tmp_path, version):
    """Version 1 (schemas without a version: recordings made before slot ids became
    1-based) would be read one slot off: refused with an error naming both versions."""
    from mcap.writer import Writer

    schema = {k: v for k, v in SCHEMAS["Estimate"].items() if k != "version"}
    if version is not None:
        schema["version"] = version
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("goalswap.Estimate", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel(f"{ROOT}/ctl/1", "json", sid)
        good = convert(f"{ROOT}/ctl/3", encode(SAMPLES[f"{ROOT}/ctl/3"]), ROOT)
        assert isinstance(good, Converted)
        w.add_message(cid, 0, good.data, 0)
        w.finish()
    want = "version 1" if version is None else f"version {version}"
    with pytest.raises(RecordingError, match=f"old.mcap: goalswap.Estimate recorded at {want}, "
                                             "this goalswap reads version 3"):
        load_recording(path)
    if version in (None, 1):
        with pytest.raises(RecordingError, match="1-based slot id"):
            load_recording(path)


def test_a_json_slot_id_that_is_not_an_id_is_refused():
    """0 and negative slot ids do not survive the reader's re-validation (the wire codec),
    a slot id that is not an integer does not make a message."""
    from ground.recording.reader import _validated
    from gscommon.wire import WireError

    d = json.loads(convert(f"{ROOT}/ctl/3", encode(SAMPLES[f"{ROOT}/ctl/3"]), ROOT).data)
    for slot in (0, -1):
        with pytest.raises(WireError, match="Estimate.slot"):
            _validated(message_from_json("Estimate", json.dumps({**d, "slot": slot})))
    for slot in ("3", None, 1.0):
        with pytest.raises(TypeError, match="slot id"):
            message_from_json("Estimate", json.dumps({**d, "slot": slot}))


def test_the_reader_skips_samples_the_agents_would_not_have_used(tmp_path):
    """A new user's fuzzer on a live swarm put vehicles 99 and 2^63, a truth time of -9.2e18 s
    and a leader 2.25e15 m out into the recording; the field summary's int V dt came out
    1.8e49. Ten real samples of each series stay; every forged one is skipped and counted."""
    scen = 'name = "x"\n[slots]\ngoals = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]\n'
    items = []
    for i in range(10):
        t = T_US + i * 10_000
        items.append((f"{ROOT}/ctl/3", encode(Estimate(3, 2, 1, t, (0.5, -0.25), (0.125, 0.0),
                                                        (0.0,) * 6))))
        items.append((f"{ROOT}/leader/state", encode(LeaderState(1_500_000 + i, t, True,
                                                                 (0.25, 0.5), (0.2, 0.0),
                                                                 (0.0, -0.05)))))
        items.append((f"{ROOT}/truth/2", encode_truth(TruthSample(
            2, 12.5 + i * 0.01, (1.0, 2.0, 10.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.1), True,
            "OFFBOARD"))))
    forged = [
        (f"{ROOT}/truth/99", encode_truth(TruthSample(99, 12.6, (1.0, 2.0, 10.0), (0.0,) * 3,
                                                      (0.0,) * 3, True, "OFFBOARD"))),
        (f"{ROOT}/truth/2", encode_truth(TruthSample(2, -9.2e18, (1.0, 2.0, 10.0), (0.0,) * 3,
                                                     (0.0,) * 3, True, "OFFBOARD"))),
        (f"{ROOT}/leader/state", encode(LeaderState(1_600_000, T_US + 50_000, True,
                                                    (2.25e15, 0.5), (0.0, 0.0), (0.0, 0.0)))),
        (f"{ROOT}/ctl/3", encode(Estimate(3, 2, 1, 2**62, (0.5, -0.25), (0.0, 0.0),
                                          (0.0,) * 6))),
    ]
    path, _ = _write(tmp_path, items[:15] + forged + items[15:], scenario_toml=scen)
    rec = load_recording(path)
    assert rec.counts["implausible"] == len(forged)
    assert list(rec.truth) == [2] and len(rec.truth[2].t_plant_s) == 10
    assert rec.leader is not None and len(rec.leader.p) == 10
    assert np.all(np.abs(rec.leader.p) < 1.0)
    assert len(rec.estimates[3].stamp_s) == 10
