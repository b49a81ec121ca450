"""The dict (wire) form of swap messages and broadcasts: literal examples, round trips, and
a fuzz loop whose only allowed outcomes are "decoded" or ProtocolError."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.core.swap_messages import (
    Ack,
    Broadcast,
    Decision,
    Member,
    Prepare,
    ProtocolError,
    Query,
    TxnId,
    Vote,
    message_from_dict,
    message_to_dict,
)
from gscommon.errors import GoalswapError

PREP = Prepare(TxnId(0, 3), 1.25, 1, 0, 2, 1, 4, (Member(2, 2, 0), Member(4, 3, 1)),
               (0.5, -1.0), (0.0, 0.25), (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), (1, 2, 4), 2.0, 1.5)


def test_literal_prepare_uses_one_based_ids():
    d = PREP.to_dict()
    assert d == {"kind": "prepare", "txn": [1, 3], "t": 1.25, "partner": 2, "slot_a": 1,
                 "epoch_a": 2, "slot_b": 2, "epoch_b": 4, "members": [[3, 3, 0], [5, 4, 1]],
                 "p": [0.5, -1.0], "v": [0.0, 0.25], "est": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
                 "heard": [2, 3, 5], "e_cur": 2.0, "e_new": 1.5}
    assert Prepare.from_dict(d) == PREP
    assert PREP.new_epoch == 5 and PREP.participants() == {1, 2, 4}


MOVE = Prepare(TxnId(1, 2), 3.5, None, 1, 2, 0, 4, (Member(4, 4, 1),), (0.5, -1.0),
               (0.0, 0.25), (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), (0, 4), 1.5, 0.25)


def test_literal_move_has_a_null_partner():
    d = MOVE.to_dict()
    assert d == {"kind": "prepare", "txn": [2, 2], "t": 3.5, "partner": None, "slot_a": 2,
                 "epoch_a": 2, "slot_b": 1, "epoch_b": 4, "members": [[5, 5, 1]],
                 "p": [0.5, -1.0], "v": [0.0, 0.25], "est": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
                 "heard": [1, 5], "e_cur": 1.5, "e_new": 0.25}
    back = Prepare.from_dict(msgpack.unpackb(msgpack.packb(d)))
    assert back == MOVE and back.is_move and not PREP.is_move
    # alpha alone changes slot: only the members vote; its new epoch is above both it knows
    assert back.participants() == {4} and back.new_epoch == 5
    dec = Decision(TxnId(1, 2), True, None, 1, 0, 5)
    assert dec.to_dict()["partner"] is None
    assert message_from_dict(msgpack.unpackb(msgpack.packb(dec.to_dict()))) == dec
    # a move with no member at all is well formed (its commit needs no vote)
    d["members"] = []
    assert Prepare.from_dict(d).participants() == frozenset()


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.update(slot_b=2), "slot_b"),  # a move to the slot it leaves
    (lambda d: d.update(members=[[2, 5, 1]]), "members"),  # the initiator as a member
    (lambda d: d.update(partner="none"), "partner"),
])
def test_malformed_move_raises_protocol_error(mutate, key):
    d = MOVE.to_dict()
    mutate(d)
    with pytest.raises(ProtocolError) as exc:
        message_from_dict(d)
    assert exc.value.key == key


def test_literal_bytes_round_trip_through_msgpack():
    buf = msgpack.packb(Ack(TxnId(2, 9), 4).to_dict())
    assert buf == b"\x83\xa4kind\xa3ack\xa3txn\x92\x03\x09\xa3src\x05"
    assert message_from_dict(msgpack.unpackb(buf)) == Ack(TxnId(2, 9), 4)


@pytest.mark.parametrize("msg", [
    PREP, MOVE, Vote(TxnId(0, 3), 1, True, "ok", 2.0, 1.0), Vote(TxnId(0, 3), 2, False, "busy"),
    Vote(TxnId(1, 2), 4, False, "unavailable"), Vote(TxnId(1, 2), 4, False, "occupied"),
    Decision(TxnId(1, 2), True, None, 1, 0, 5), Decision(TxnId(1, 2), False, None, 1, 0, 0),
    Decision(TxnId(0, 3), True, 1, 0, 1, 5), Decision(TxnId(0, 3), False, 1, 0, 1, 0),
    Ack(TxnId(0, 3), 1), Query(TxnId(0, 3), 1)])
def test_round_trip_every_kind(msg):
    back = message_from_dict(msgpack.unpackb(msgpack.packb(message_to_dict(msg))))
    assert back == msg and type(back) is type(msg)


def test_broadcast_round_trip():
    b = Broadcast(3, 2.5, 1, 7, TxnId(0, 2), np.array([1.0, 2.0]), np.array([0.0, -1.0]),
                  np.arange(6.0).reshape(3, 2), frozenset({0, 2}))
    d = b.to_dict()
    assert d["agent"] == 4 and d["lock"] == [1, 2] and d["heard"] == [1, 3]
    back = Broadcast.from_dict(msgpack.unpackb(msgpack.packb(d)))
    assert (back.agent, back.slot, back.epoch, back.lock, back.heard) == (3, 1, 7, TxnId(0, 2),
                                                                        b.heard)
    np.testing.assert_array_equal(back.est, b.est)
    d["lock"] = None
    assert Broadcast.from_dict(d).lock is None


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.update(kind="hello"), "kind"),
    (lambda d: d.pop("epoch_a"), "epoch_a"),
    (lambda d: d.update(extra=1), "extra"),
    (lambda d: d.update(t=math.nan), "t"),
    (lambda d: d.update(e_new=math.inf), "e_new"),
    (lambda d: d.update(partner=True), "partner"),
    (lambda d: d.update(partner=0), "partner"),
    (lambda d: d.update(epoch_b=-1), "epoch_b"),
    (lambda d: d.update(txn=[1]), "txn"),
    (lambda d: d.update(p=[1.0]), "p"),
    (lambda d: d.update(v=[1.0, 2.0, 3.0]), "v"),
    (lambda d: d.update(est=[0.0] * 5), "est"),
    (lambda d: d.update(heard=[2, 2]), "heard"),
    (lambda d: d.update(members=[[2, 1, 0]]), "members"),  # the partner as a member
    (lambda d: d.update(members=[[3, 3]]), "members"),
])
def test_malformed_prepare_raises_protocol_error(mutate, key):
    d = PREP.to_dict()
    mutate(d)
    with pytest.raises(ProtocolError) as exc:
        message_from_dict(d)
    assert isinstance(exc.value, GoalswapError)
    assert exc.value.key == key


def test_wrong_class_and_non_maps():
    with pytest.raises(ProtocolError):
        Vote.from_dict(Ack(TxnId(0, 1), 1).to_dict())
    for junk in (None, 3, "prepare", [1, 2], b"x"):
        with pytest.raises(ProtocolError):
            message_from_dict(junk)
    with pytest.raises(ProtocolError):
        message_from_dict({"kind": "vote", "txn": [1, 1], "src": 2, "yes": 1, "reason": "ok",
                           "e_cur": 0.0, "e_new": 0.0, "claim": None})
    with pytest.raises(ProtocolError):
        message_from_dict({"kind": "vote", "txn": [1, 1], "src": 2, "yes": True,
                           "reason": "because", "e_cur": 0.0, "e_new": 0.0, "claim": None})
    for bad in ([0, 1], [1, -1], [1], [1, 2, 3], [1, True], "1,2"):
        with pytest.raises(ProtocolError) as exc:
            message_from_dict({"kind": "vote", "txn": [1, 1], "src": 2, "yes": True,
                               "reason": "ok", "e_cur": 0.0, "e_new": 0.0, "claim": bad})
        assert exc.value.key == "claim"


def test_a_vote_carries_the_voters_claim():
    v = Vote(TxnId(1, 2), 4, False, "stale", claim=(2, 7))
    d = v.to_dict()
    assert d["claim"] == [3, 7] and message_from_dict(d) == v
    assert Vote(TxnId(1, 2), 4, True, "ok").to_dict()["claim"] is None


def test_a_refusal_names_the_holder_it_saw_and_a_bad_one_is_refused_by_name():
    v = Vote(TxnId(1, 2), 4, False, "occupied", claim=(2, 7), holder=(5, 3, 9))
    d = v.to_dict()
    assert d["holder"] == [6, 4, 9] and message_from_dict(d) == v
    assert "holder" not in Vote(TxnId(1, 2), 4, False, "occupied").to_dict()  # optional
    for bad in ([6, 4], [0, 4, 9], [6, 4, -1], "x", [6, 4, 1.5]):
        with pytest.raises(ProtocolError) as exc:
            message_from_dict(d | {"holder": bad})
        assert exc.value.key == "holder"


_leaf = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**12), st.floats(),
                  st.text(max_size=5), st.binary(max_size=3))
_json = st.recursive(_leaf, lambda c: st.lists(c, max_size=4)
                     | st.dictionaries(st.text(max_size=8), c, max_size=5), max_leaves=20)
CYCLE = Prepare(TxnId(0, 4), 2.0, 1, 0, 2, 1, 4, (Member(4, 4, 1),), (0.5, -1.0), (0.0, 0.25),
                (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), (1, 2, 4), 3.0, 1.0, (Member(2, 2, 6),))
_samples = [message_to_dict(m) for m in (PREP, MOVE, Vote(TxnId(0, 3), 1, True, "ok", 2.0, 1.0),
                                         CYCLE, Decision(TxnId(0, 4), True, 1, 0, 1, 7,
                                                         (Member(2, 2, 6),)),
                                         Decision(TxnId(0, 3), True, 1, 0, 1, 5),
                                         Decision(TxnId(1, 2), True, None, 1, 0, 5),
                                         Ack(TxnId(0, 3), 1), Query(TxnId(0, 3), 1))]


@settings(max_examples=300, deadline=None)
@given(base=st.sampled_from(_samples), key=st.text(max_size=8) | st.sampled_from(
    sorted({k for s in _samples for k in s})), value=_json, drop=st.booleans())
def test_fuzz_only_decodes_or_raises_protocol_error(base, key, value, drop):
    d = dict(base)
    if drop:
        d.pop(key, None)
    else:
        d[key] = value
    try:
        msg = message_from_dict(d)
    except ProtocolError:
        return
    assert message_from_dict(message_to_dict(msg)) == msg


@settings(max_examples=200, deadline=None)
@given(_json)
def test_fuzz_arbitrary_values(value):
    for fn in (message_from_dict, Broadcast.from_dict):
        try:
            fn(value)
        except ProtocolError:
            pass
