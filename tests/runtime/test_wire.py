"""gscommon.wire: literal bytes, round trips, and a fuzz loop whose only outcomes are
'decoded' or WireError."""

from __future__ import annotations

import copy
import dataclasses
import math
import random

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gscommon.wire import (
    VERSIONS,
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Swap,
    Telemetry,
    WireError,
    decode,
    encode,
)
from tests.conftest import examples

SAMPLES = [
    Estimate(3, 2, 7, 1_700_000_000_000_000, (1.5, -2.0), (0.25, 0.0),
             (1.0, 2.0, 0.5, 0.25, 0.0, -0.125), (1, 2, 4), (3, 9)),
    Estimate(14, 13, 0, 5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), tuple(float(i) for i in range(9))),
    LeaderState(2_500_000, 123, True, (0.5, 0.25), (0.25, 0.125), (0.0, -0.0625)),
    Swap(1, 2, {"kind": "prepare", "txn": 5, "slots": [0, 1]}),
    Telemetry(4, 10, 3, 1, 0.5, 0.25, 0.15625, -1.0, (3, 5), 100.0, 0.5, 2.5, 400.0,
              "offboard armed=True mode=6.0", True),
    Event(2, 99, "swap", {"agents": [2, 5], "e_cur": 1.5, "e_new": 0.5}),
    Command("hold", 3, 0),
    CommandAck(5, "hold", 3, True, ""),
    Command("resume", 4, 2, arm=True),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    assert decode(encode(msg)) == msg


def test_literal_bytes_of_a_2d_estimate():
    """Version 3, agent id 1, slot id 1 (the message's 0-based slot index 0), epoch 0, no
    commanded acceleration known (empty u), no hop count to the leader (-1)."""
    msg = Estimate(1, 0, 0, 1, (1.0, 2.0), (0.0, 0.5), (0.0,) * 6)
    buf = encode(msg)
    assert buf == (b"\x9d\x03\xa1E\x01\x01\x00\x01\x92\xca?\x80\x00\x00\xca@\x00\x00\x00"
                   b"\x92\xca\x00\x00\x00\x00\xca?\x00\x00\x00\x96" + b"\xca\x00\x00\x00\x00" * 6
                   + b"\x90\xc0\x90\xff")
    assert len(buf) <= 65
    assert decode(buf) == msg


def test_estimate_v3_carries_the_commanded_acceleration():
    msg = Estimate(1, 0, 0, 1, (1.0, 2.0), (0.0, 0.5), (0.0,) * 6, u=(-1.5, 2.0))
    buf = encode(msg)
    assert buf.endswith(b"\x92\xca\xbf\xc0\x00\x00\xca@\x00\x00\x00\xff")
    assert decode(buf) == msg and len(buf) <= 75
    body = [1, 1, 0, 1, [1.0, 2.0], [0.0, 0.5], [0.0] * 6, [], None]
    with pytest.raises(WireError, match="Estimate.u"):
        decode(msgpack.packb([3, "E", *body, [1.0]]))  # neither empty nor d numbers
    with pytest.raises(WireError, match="Estimate.u"):
        decode(msgpack.packb([3, "E", *body, [1.0, float("nan")]]))
    with pytest.raises(WireError, match="Estimate: schema version 2, expected 3"):
        decode(msgpack.packb([2, "E", *body]))


def test_an_estimate_appends_its_hop_count_and_one_without_it_still_decodes():
    """hops is a trailing field, as MAVLink 2 appends extensions (gscommon/wire.py): the
    12-field form of before decodes with hops -1 on the fast and the general path; a hop
    count that is not an integer >= -1 is refused, naming the field."""
    msg = Estimate(1, 0, 0, 1, (1.0, 2.0), (0.0, 0.5), (0.0,) * 6, u=(0.5, 0.0), hops=2)
    assert msgpack.unpackb(encode(msg))[12] == 2 and decode(encode(msg)) == msg
    body = [3, "E", 1, 1, 0, 1, [1.0, 2.0], [0.0, 0.5], [0.0] * 6, [], None, [0.5, 0.0]]
    assert decode(msgpack.packb(body)) == dataclasses.replace(msg, hops=-1)
    assert decode(msgpack.packb(body, use_single_float=True)).hops == -1
    for bad in (-2, 1.5, "1", None):
        with pytest.raises(WireError, match="Estimate.hops"):
            decode(msgpack.packb([*body, bad]))
    with pytest.raises(WireError, match="expected 12 or 13 fields"):
        decode(msgpack.packb([*body, 1, 2]))


def test_every_id_on_the_wire_is_1_based():
    """Agent 3 in slot index 2 (slot id 3), hearing 1, 2, 4, locked in agent 3's txn 9; its
    telemetry says the same slot id; a swap from 1 to 2; the ack of agent 5."""
    est = msgpack.unpackb(encode(SAMPLES[0]))
    assert est[:5] == [3, "E", 3, 3, 7] and est[9] == [1, 2, 4] and est[10] == [3, 9]
    tel = msgpack.unpackb(encode(SAMPLES[4]))
    assert tel[:6] == [3, "T", 4, 10, 4, 1] and tel[10] == [3, 5]
    assert msgpack.unpackb(encode(SAMPLES[3]))[:4] == [1, "S", 1, 2]
    assert msgpack.unpackb(encode(SAMPLES[7]))[:3] == [1, "A", 5]
    assert decode(encode(SAMPLES[0])).slot == 2 and decode(encode(SAMPLES[4])).slot == 3


def test_literal_bytes_of_a_telemetry():
    msg = Telemetry(2, 0, 0, 0, 0.0, 0.0, 0.0, -1.0, (1,), 100.0, 0.0, 0.0, 0.0, "x", True)
    buf = encode(msg)
    assert buf[:8] == b"\xdc\x00\x18\x03\xa1T\x02\x00" and buf[8:10] == b"\x01\x00"
    assert buf[-6:] == b"\xa4held\xc3"  # slot_state "held", leader_path true
    assert decode(buf) == msg


def test_telemetry_v3_says_whether_the_agent_holds_its_slot_and_reaches_the_leader():
    body = [4, 10, 3, 1, *[0.0] * 4, [], *[0.0] * 4, "x", True, 0.0, 0.0, 0.0, False, 0.0]
    tel = decode(msgpack.packb([3, "T", *body, "beaten", False]))
    assert (tel.slot_state, tel.leader_path) == ("beaten", False)
    with pytest.raises(WireError, match="Telemetry.slot_state"):
        decode(msgpack.packb([3, "T", *body, "mine", True]))
    with pytest.raises(WireError, match="Telemetry.leader_path"):
        decode(msgpack.packb([3, "T", *body, "held", 1]))
    with pytest.raises(WireError, match="Telemetry: schema version 2, expected 3"):
        decode(msgpack.packb([2, "T", *body]))


@pytest.mark.parametrize(("kind", "body"), [
    ("E", [3, 3, 7, 5, [0.0, 1.0], [0.0, 1.0], [0.0] * 6, [], None, []]),
    ("T", [4, 10, 3, 1, *[0.0] * 4, [], *[0.0] * 4, "x", True, 0.0, 0.0, 0.0, False, 0.0,
           "held", True]),
])
def test_version_1_estimates_and_telemetry_are_refused(kind, body):
    """Version 1 carried the 0-based slot index: a process of that version is refused
    (counted as a decode error), not misread one slot off."""
    v = VERSIONS[kind]
    assert v >= 2
    name = {"E": "Estimate", "T": "Telemetry"}[kind]
    with pytest.raises(WireError, match=f"{name}: schema version 1, expected {v}"):
        decode(msgpack.packb([1, kind, *body]))
    # the same fields at the current version: slot id 3 is the index 2
    assert decode(msgpack.packb([v, kind, *body])).slot == 2


def test_3d_estimate_is_compact():
    assert len(encode(SAMPLES[1])) < 120


@pytest.mark.parametrize(("buf", "words"), [
    (b"", "not msgpack"),
    (b"\xc1", "not msgpack"),
    (msgpack.packb({"a": 1}), "expected \\[schema"),
    (msgpack.packb([1, "E"]), "Estimate: schema version 1, expected 3"),
    (msgpack.packb([2, "L"]), "LeaderState: schema version 2, expected 1"),
    (msgpack.packb([1, "Z", 1]), "unknown kind"),
    (msgpack.packb([1, ["E"], 1]), "unknown kind"),
    (msgpack.packb([1, "L", 0, 0, True, [0.0, 0.0], [0.0, 0.0]]), "expected 8 fields"),
    (msgpack.packb([1, "L", 0, 0, True, [0.0, float("nan")], [0.0, 0.0], [0.0, 0.0]]),
     "finite"),
    (msgpack.packb([1, "L", 0, 0, True, [0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0]]),
     "LeaderState.v"),
    (msgpack.packb([3, "E", 0, 1, 0, 0, [0.0, 0.0], [0.0, 0.0], [0.0] * 6, [], None, []]),
     "Estimate.agent"),
    (msgpack.packb([3, "E", 1, 1, 0, 0, [0.0, 1.0], [0.0, 1.0], [0.0] * 5, [], None, []]),
     "Estimate.est"),
    (msgpack.packb([3, "E", 1, 0, 0, 0, [0.0, 1.0], [0.0, 1.0], [0.0] * 6, [], None, []]),
     "Estimate.slot"),
    (msgpack.packb([3, "T", 1, 0, 0, 0, *[0.0] * 4, [], *[0.0] * 4, "x", True, 0.0, 0.0, 0.0,
                    False, 0.0, "held", True]), "Telemetry.slot"),
    (msgpack.packb([3, "T", 1, 0, 1, 0, *[0.0] * 4, [], *[0.0] * 4, "x", True, 0.0, 0.0,
                    0.0]), "expected 24 fields"),
    (msgpack.packb([2, "C", "selfdestruct", 1, 0, False]), "Command.cmd"),
    (msgpack.packb([2, "C", "resume", 1, 0, 1]), "Command.arm"),
    (msgpack.packb([1, "C", "resume", 1, 0]), "version"),  # before --arm: refused, not misread
    (msgpack.packb([1, "S", 1, 2, ["not", "a", "map"]]), "Swap.body"),
    (b"\x00" * 70000, "exceeds"),
])
def test_bad_payloads_raise_wire_error(buf, words):
    with pytest.raises(WireError, match=words):
        decode(buf)


def test_encode_refuses_non_finite():
    with pytest.raises(WireError, match="NaN"):
        encode(LeaderState(0, 0, True, (math.nan, 0.0), (0.0, 0.0), (0.0, 0.0)))


def test_fuzz_mutations_only_decode_or_raise_wire_error():
    rng = random.Random(1)
    seeds = [encode(m) for m in SAMPLES]
    outcomes = {"ok": 0, "err": 0}
    for _ in range(20000):
        buf = bytearray(rng.choice(seeds))
        for _ in range(rng.randint(1, 4)):
            op = rng.random()
            if op < 0.4 and buf:
                buf[rng.randrange(len(buf))] = rng.randrange(256)
            elif op < 0.7 and buf:
                del buf[rng.randrange(len(buf)):]
            else:
                buf.insert(rng.randrange(len(buf) + 1), rng.randrange(256))
        try:
            decode(bytes(buf))
            outcomes["ok"] += 1
        except WireError:
            outcomes["err"] += 1
    assert outcomes["ok"] > 100 and outcomes["err"] > 1000


@settings(max_examples=examples(300), deadline=None)
@given(st.sampled_from("ELSTVCAZ"), st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=5)
                    | st.binary(max_size=5),
                    lambda ch: st.lists(ch, max_size=12)
                    | st.dictionaries(st.text(max_size=3), ch, max_size=4), max_leaves=30))
def test_arbitrary_msgpack_structures(kind, obj):
    v = VERSIONS.get(kind, 1)
    buf = msgpack.packb([v, kind, obj] if not isinstance(obj, list) else [v, kind, *obj])
    try:
        decode(buf)
    except WireError:
        pass


def _general_or_error(buf):
    from gscommon.wire import _decode_general

    try:
        return _decode_general(buf)
    except WireError:
        return WireError


def _decoded_or_error(buf):
    try:
        return decode(buf)
    except WireError:
        return WireError


def _same(a, b):
    """Equal messages with equal field types (the fast path must not let an int or a list
    through where the general path gives a float or a tuple)."""
    if a is WireError or b is WireError:
        return a is b
    return a == b and [type(x) for x in vars(a).values()] == [type(x) for x in vars(b).values()]


def test_the_fast_paths_decide_as_the_general_decoder():
    """Mutated estimates and leader states (floats, ints, bools, lengths, ids at their
    limits): the fast paths accept exactly what the general decoder accepts, with the same
    message."""
    rng = random.Random(5)
    seeds = [encode(m) for m in SAMPLES[:3]]
    vals = [0, 1, -1, 2**63, 2**63 + 1, 1_000_000, 1_000_001, True, 0.5, math.inf, math.nan,
            None, "x", [], [1], [1, 2], [0.5, 0.25], [0.5, 0.25, 0.125]]
    n_ok = 0
    for _ in range(4000):
        body = msgpack.unpackb(rng.choice(seeds))
        for _ in range(rng.randint(1, 2)):
            i = rng.randrange(2, len(body))
            if isinstance(body[i], list) and body[i] and rng.random() < 0.6:
                body[i][rng.randrange(len(body[i]))] = copy.deepcopy(rng.choice(vals))
            else:
                body[i] = copy.deepcopy(rng.choice(vals))
        buf = msgpack.packb(body, use_single_float=rng.random() < 0.5)
        got, want = _decoded_or_error(buf), _general_or_error(buf)
        assert _same(got, want), (body, got, want)
        n_ok += got is not WireError
    assert n_ok > 100
    for m in SAMPLES[:3]:
        assert _same(decode(encode(m)), _general_or_error(encode(m)))


def test_the_fast_paths_take_the_common_messages():
    """The well-formed estimate (with and without its commanded acceleration u) and leader
    state go through the fast paths: a schema change that leaves a fast path behind (the
    estimate gained ``u`` in v3 and every estimate fell back to the general decoder) fails
    here, not only in a benchmark."""
    from gscommon.wire import _fast_estimate, _fast_leader

    est = [m for m in SAMPLES if isinstance(m, Estimate)]
    assert est
    for m in est:
        for u in ((), tuple(0.5 for _ in m.p)):
            mu = Estimate(m.agent, m.slot, m.epoch, m.t_us, m.p, m.v, m.est, m.hears, m.lock, u)
            fast = _fast_estimate(encode(mu))
            assert fast is not None and _same(fast, decode(encode(mu)))
    lead = [m for m in SAMPLES if isinstance(m, LeaderState)]
    assert lead and all(_fast_leader(encode(m)) is not None for m in lead)


@pytest.mark.parametrize("msg", SAMPLES[:2], ids=("2d", "3d"))
def test_encode_estimate_is_encode_of_the_message(msg):
    from gscommon.wire import encode_estimate

    assert encode_estimate(*vars(msg).values()) == encode(msg)
    with pytest.raises(WireError, match="NaN"):
        encode_estimate(1, 0, 0, 0, (math.nan, 0.0), (0.0, 0.0), (0.0,) * 6)
    # ints where floats go: converted as encode() converts them
    assert (encode_estimate(1, 0, 0, 0, (1, 0.0), (0.0, 0.0), (0.0,) * 6)
            == encode(Estimate(1, 0, 0, 0, (1, 0.0), (0.0, 0.0), (0.0,) * 6)))


def test_deeply_nested_free_form_maps_are_refused():
    """~1000 levels of nesting fit in 3 kB of msgpack; formatting such a value later (repr,
    json) hits Python's recursion limit inside an agent's loop or the recorder. The codec
    refuses it; a real Swap body or event payload still decodes."""
    import msgpack

    deep: dict = {}
    cur = deep
    for _ in range(1010):
        cur["k"] = {}
        cur = cur["k"]
    for body in ([1, "S", 1, 2, {"kind": deep}], [1, "V", 1, 0, "x", deep],
                 [1, "V", 1, 0, "x", {"a": [[[[[[[1]]]]]]]}],
                 [1, "V", 1, 0, "x", {"a": list(range(5000))}]):
        with pytest.raises(WireError):
            decode(msgpack.packb(body))
    ev = Event(1, 5, "agent_stop", {"faults": {"reordered": 3}, "counters": {"swap_tx": 2},
                                    "agents": [1, 4]})
    assert decode(encode(ev)) == ev
