"""The per-agent mission-start auction (agent/core/auction_agent.py): agents exchanging
messages through an in-memory network that delays, duplicates and reorders them all end on
the same assignment, within the eps bound of the optimum; malformed messages are refused."""

from __future__ import annotations

import dataclasses
import math
import random

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import minimum_spanning_tree

from agent.core.auction import apply_cycles
from agent.core.auction_agent import AuctionAgent, claims_digest
from agent.core.auction_wire import AuctionMsg, Record, decode_auction, encode_auction
from agent.core.slots import SlotGraph, SlotView
from gscommon.wire import WireError


def _ring(n: int) -> SlotGraph:
    adj = np.zeros((n, n), dtype=np.int8)
    for k in range(n - 1):
        adj[k, k + 1] = adj[k + 1, k] = 1
    lead = np.zeros(n, dtype=bool)
    lead[0] = True
    return SlotGraph(adj, lead)


def _connected_range(p: np.ndarray) -> float:
    """A range just above the longest edge of the positions' minimum spanning tree: the
    communication graph is connected, usually not complete."""
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    mst = minimum_spanning_tree(d + 1e-9).toarray()
    return float(mst.max()) * 1.001 + 1e-6


def _run(cost: np.ndarray, p: np.ndarray, rng: random.Random, dup: float = 0.2,
         wire: bool = True) -> tuple[list[AuctionAgent], float, int]:
    """Every agent starts at a random moment; each change is broadcast to every other agent
    (receivers drop the out-of-range ones) through a pool delivered in random order, some
    messages twice. Returns the agents, the range and the messages delivered."""
    n, d = p.shape
    graph = _ring(n)
    rng_m = _connected_range(p)
    agents = [AuctionAgent(i, graph, rng_m) for i in range(n)]
    pool: list[tuple[int, object]] = []
    not_started = list(range(n))
    rng.shuffle(not_started)

    def emit(a: AuctionAgent) -> None:
        msg = a.outgoing()
        if msg is None:
            return
        payload: object = encode_auction(msg) if wire else msg
        for j in range(n):
            if j != a.me:
                pool.append((j, payload))
                if rng.random() < dup:
                    pool.append((j, payload))

    delivered = 0
    while pool or not_started:
        if not_started and (not pool or rng.random() < 0.1):
            i = not_started.pop()
            agents[i].start(cost[i], p[i], i, 0)
            emit(agents[i])
            continue
        j, payload = pool.pop(rng.randrange(len(pool)))
        msg = decode_auction(payload, n, d) if isinstance(payload, bytes) else payload
        assert isinstance(msg, AuctionMsg)
        agents[j].on_message(msg)
        delivered += 1
        emit(agents[j])
        assert delivered < 200_000, "the auction did not settle"
    return agents, rng_m, delivered


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 8), seed=st.integers(0, 2**31 - 1),
       scale=st.sampled_from([1e-3, 1.0, 50.0]), dup=st.sampled_from([0.0, 0.3]))
def test_every_agent_ends_on_the_same_near_optimal_assignment(n, seed, scale, dup):
    rs = np.random.default_rng(seed)
    cost = rs.uniform(0, scale, (n, n))
    if seed % 3 == 0:  # ties and repeated rows, where auctions are most likely to stall
        cost = np.round(cost / scale * 3) * scale
    p = rs.uniform(-10, 10, (n, 2))
    agents, rng_m, _ = _run(cost, p, random.Random(seed), dup)
    assert all(a.done for a in agents)
    outs = [a.outcome for a in agents]
    assert outs[0] is not None
    assert len({o.digest for o in outs if o}) == 1
    assert len({o.h for o in outs if o}) == 1
    assert all(o is not None and o.claims == outs[0].claims for o in outs)
    # the auction's own assignment (everyone's copy) is within sum eps_i of the optimum
    bidder = agents[0].bidder
    slot_of = np.empty(n, dtype=np.intp)
    slot_of[bidder] = np.arange(n)
    rows, cols = linear_sum_assignment(cost)
    opt = float(cost[rows, cols].sum())
    got = float(cost[np.arange(n), slot_of].sum())
    bound = sum(a.eps_final for a in agents)
    assert got <= opt + bound + 1e-9 * max(1.0, abs(opt))
    # and the claims are what apply_cycles makes of it on the whole matrix
    ref = apply_cycles(SlotView.initial(_ring(n)), slot_of, cost, p, rng_m)
    want = {a: (a, 0) for a in range(n)}
    for cyc in ref.applied:
        for a in cyc:
            want[a] = (int(slot_of[a]), 1)
    assert outs[0].claims == want
    assert outs[0].digest == claims_digest(want)


def test_a_cycle_the_identity_misses_is_applied_with_a_commit_s_epoch():
    # three agents 1 m apart, each nearest to the next one's goal: one 3-cycle
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(0.75)]])
    cost = np.array([[5.0, 0.0, 5.0], [5.0, 5.0, 0.0], [0.0, 5.0, 5.0]])
    agents, _, _ = _run(cost, p, random.Random(1), wire=True)
    out = agents[2].outcome
    assert out is not None and out.applied and sorted(out.applied[0]) == [0, 1, 2]
    assert out.claims == {0: (1, 1), 1: (2, 1), 2: (0, 1)}
    assert out.cost_after == 0.0 and out.cost_before == 15.0


def test_no_agent_finishes_while_a_neighbour_never_starts():
    n = 4
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    cost = np.random.default_rng(3).uniform(0, 1, (n, n))
    graph = _ring(n)
    agents = [AuctionAgent(i, graph, 1.5) for i in range(n)]
    for a in agents[:3]:
        a.start(cost[a.me], p[a.me], a.me, 0)
    for _ in range(50):
        for a in agents[:3]:
            m = a.message()
            for b in agents:
                if b is not a:
                    b.on_message(m)
    assert not any(a.done for a in agents[:3])


def test_a_far_sender_is_not_used():
    graph = _ring(2)
    a = AuctionAgent(0, graph, 1.0)
    a.start([0.0, 1.0], (0.0, 0.0), 0, 0)
    far = AuctionMsg(1, a.phase, (9.0, 9.0), (1, 1), (5.0, 0.0))
    assert not a.on_message(far)
    assert a.ignored == 1 and a.price.max() < 9.0


def _good(n: int = 3, d: int = 2) -> list:
    m = AuctionMsg(1, 0, (0.5,) * n, (0, 1, 2), (1.0,) * d, "0123456789abcdef",
                   (Record(1, 1, 0, (1.0,) * d, 0.1, 0.2),), "")
    body: list = msgpack.unpackb(encode_auction(m))
    return body


@pytest.mark.parametrize("mutate, what", [
    (lambda b: b.__setitem__(2, 3), "sender"),
    (lambda b: b.__setitem__(2, True), "sender"),
    (lambda b: b.__setitem__(4, [0.5, 0.5]), "prices"),
    (lambda b: b.__setitem__(4, [0.5, math.nan, 0.5]), "prices"),
    (lambda b: b.__setitem__(4, [0.5, math.inf, 0.5]), "prices"),
    (lambda b: b.__setitem__(5, [0, 1, 7]), "bidder"),
    (lambda b: b.__setitem__(6, [1.0]), "position"),
    (lambda b: b.__setitem__(7, "xyz"), "state digest"),
    (lambda b: b.__setitem__(7, ""), "records without"),
    (lambda b: b.__setitem__(8, [[1, 1, 0, [1.0, 1.0], 0.1]]), "record"),
    (lambda b: b.__setitem__(8, [[1, 1, 0, [1.0, 1.0], 0.1, 0.2]] * 2), "twice"),
    (lambda b: b.__setitem__(8, [[1, 1, -1, [1.0, 1.0], 0.1, 0.2]]), "epoch"),
    (lambda b: b.__setitem__(0, 99), "version"),
    (lambda b: b.__setitem__(3, "x"), "phase"),
    (lambda b: b.pop(), "11 fields"),
    (lambda b: b.__setitem__(10, [0, 2]), "prices"),  # a delta of 2 goals, 3 prices
    (lambda b: b.__setitem__(10, [2, 1, 0]), "increasing"),
    (lambda b: b.__setitem__(10, [0, 1, 3]), "goal"),
    (lambda b: b.__setitem__(10, "all"), "goals"),
])
def test_malformed_messages_raise_one_wire_error_naming_the_field(mutate, what):
    body = _good()
    assert decode_auction(msgpack.packb(body), 3, 2).src == 1
    mutate(body)
    with pytest.raises(WireError, match=what):
        decode_auction(msgpack.packb(body), 3, 2)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_but_wire_error(buf):
    try:
        decode_auction(buf, 4, 3)
    except WireError:
        pass


def test_round_trip_keeps_exact_prices():
    m = AuctionMsg(0, 2, (0.1 + 0.2, 1e-300, -3.5), (2, -1, 0), (0.0, 1.0, 2.0))
    assert decode_auction(encode_auction(m), 3, 3) == m
    delta = AuctionMsg(0, 2, (0.1 + 0.2,), (2,), (0.0, 1.0, 2.0), goals=(1,))
    assert decode_auction(encode_auction(delta), 3, 3) == delta and not delta.full


def _complete_run(n: int, seed: int) -> tuple[list[AuctionAgent], int]:
    """n agents all within range, every change broadcast to all (no loss): the messages
    each sent."""
    rs = np.random.default_rng(seed)
    cost = rs.uniform(0, 10, (n, n))
    p = rs.uniform(-1, 1, (n, 2))
    agents, _, _ = _run(cost, p, random.Random(seed), dup=0.0)
    return agents, max(a.bids for a in agents)


def test_on_a_complete_graph_an_agent_sends_its_bids_and_records_not_every_change():
    """Deltas without relays (module doc): everyone hears every bidder, so a change merged
    from a neighbour is never sent on; messages carry few entries, not the whole copy."""
    n = 12
    rs = np.random.default_rng(4)
    cost = rs.uniform(0, 10, (n, n))
    p = rs.uniform(-1, 1, (n, 2))
    graph = _ring(n)
    agents = [AuctionAgent(i, graph, 100.0) for i in range(n)]
    pool: list[tuple[int, AuctionMsg]] = []
    sent = [0] * n
    entries = [0] * n
    rng = random.Random(4)

    def emit(a: AuctionAgent) -> None:
        m = a.outgoing()
        if m is not None:
            sent[a.me] += 1
            entries[a.me] += len(m.price)
            pool.extend((j, m) for j in range(n) if j != a.me)

    for a in agents:
        a.start(cost[a.me], p[a.me], a.me, 0)
        emit(a)
    while pool:
        j, m = pool.pop(rng.randrange(len(pool)))
        agents[j].on_message(m)
        emit(agents[j])
    assert all(a.done for a in agents)
    assert len({a.outcome.digest for a in agents if a.outcome}) == 1
    for a in agents:
        # each send carries a bid (one entry) or a record / the digest (no entry)
        assert entries[a.me] <= a.bids < n * n
        assert sent[a.me] <= a.bids + 3, (sent[a.me], a.bids)


def test_a_restarted_agent_catches_up_from_a_done_neighbours_whole_message():
    """Agent 3 restarts after the others are done: what the others send it now is their
    whole copy (it is behind), from which it computes the same result."""
    n = 5
    rs = np.random.default_rng(2)
    cost = rs.uniform(0, 10, (n, n))
    p = rs.uniform(-1, 1, (n, 2))
    agents, _, _ = _run(cost, p, random.Random(2), dup=0.0)
    assert all(a.done for a in agents)
    fresh = AuctionAgent(2, agents[0].graph, agents[0].comm_range_m)
    fresh.start(cost[2], p[2], 2, 0)
    m = fresh.outgoing()
    assert m is not None and not fresh.done
    helper = next(a for a in agents if a.me != 2 and a._in_range(tuple(p[2])))
    helper.on_message(m)
    assert helper.behind == {2}
    whole = helper.message()
    assert whole.full and helper.behind == set()
    assert fresh.on_message(decode_auction(encode_auction(whole), n, 2))
    assert fresh.done and fresh.caught_up
    assert fresh.outcome is not None and helper.outcome is not None
    assert fresh.outcome.claims == helper.outcome.claims


def test_a_whole_message_that_does_not_bind_its_claims_is_not_adopted():
    n = 4
    rs = np.random.default_rng(5)
    cost = rs.uniform(0, 10, (n, n))
    p = rs.uniform(-1, 1, (n, 2))
    agents, _, _ = _run(cost, p, random.Random(5), dup=0.0)
    fresh = AuctionAgent(1, agents[0].graph, agents[0].comm_range_m)
    fresh.start(cost[1], p[1], 1, 0)
    whole = next(a for a in agents if a.me != 1 and fresh._in_range(a._p)).message()
    for bad in (dataclasses.replace(whole, digest="0" * 16),
                dataclasses.replace(whole, h="0" * 16),
                dataclasses.replace(whole, records=whole.records[:-1])):
        fresh.on_message(bad)
        assert not fresh.caught_up


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 9), seed=st.integers(0, 2**31 - 1),
       loss=st.sampled_from([0.1, 0.4]))
def test_lost_deltas_and_a_slow_whole_copy_still_end_on_one_result(n, seed, loss):
    """Deliveries lost at random; every agent sends its whole copy (message()) whenever
    nothing is in flight (the runtime's slow RESEND_S timer) and answers senders seen
    behind once done: every agent ends done, on one digest."""
    rs = np.random.default_rng(seed)
    cost = rs.uniform(0, 10, (n, n))
    p = rs.uniform(-10, 10, (n, 2))
    graph = _ring(n)
    rng_m = _connected_range(p)
    agents = [AuctionAgent(i, graph, rng_m) for i in range(n)]
    rng = random.Random(seed)
    pool: list[tuple[int, AuctionMsg]] = []

    def send(a: AuctionAgent, m: AuctionMsg | None) -> None:
        if m is not None:
            pool.extend((j, m) for j in range(n) if j != a.me and rng.random() >= loss)

    for a in agents:
        a.start(cost[a.me], p[a.me], a.me, 0)
        send(a, a.outgoing())
    steps = 0
    while not all(a.done for a in agents):
        steps += 1
        assert steps < 50_000, "the auction did not settle"
        if not pool:  # the slow timer: nothing left in flight
            for a in agents:
                send(a, a.message())
        if pool:
            j, m = pool.pop(rng.randrange(len(pool)))
            agents[j].on_message(m)
            if agents[j].behind:
                send(agents[j], agents[j].message())
            send(agents[j], agents[j].outgoing())
    assert len({a.outcome.digest for a in agents if a.outcome}) == 1
