"""k-party cycle exchanges through the swap protocol (docs/swap-protocol.md, "k-party
cycles"): the codec's cycle field, the selection on one agent's view, a constructed swarm in
which no pair improves but a 3-cycle does, and random swarms with cycles enabled under loss,
duplication, reordering and crashes (the harness checks every invariant after every step,
Assumption 6 and a positive gain at every commit)."""

from __future__ import annotations

import dataclasses
import itertools

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from protocol_harness import FAST_TIMERS, Params, Swarm
from scipy.optimize import linear_sum_assignment
from test_swap_properties import fault_params, params

from agent.core.auction import assignment_costs, permutation_cycles
from agent.core.slots import SlotView
from agent.core.swap_cycles import ideal_cycles, select_cycle
from agent.core.swap_messages import (
    Decision,
    Member,
    Prepare,
    ProtocolError,
    TxnId,
    message_from_dict,
)
from agent.core.swap_vote import fresh_broadcasts, local_picture

EST = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
# alpha (agent 1) holds slot 1 and takes slot 2 of agent 2, which takes slot 3 of agent 3,
# which takes slot 1 (ids 1-based on the wire, 0-based here)
CYCLE = Prepare(TxnId(0, 4), 2.0, 1, 0, 2, 1, 4, (Member(4, 4, 1),), (0.5, -1.0), (0.0, 0.25),
                EST, (1, 2, 4), 3.0, 1.0, (Member(2, 2, 6),))


def test_a_cycle_prepare_round_trips_and_names_every_move():
    d = CYCLE.to_dict()
    assert d["cycle"] == [[3, 3, 6]]
    back = message_from_dict(msgpack.unpackb(msgpack.packb(d)))
    assert back == CYCLE
    assert back.moves() == ((0, 0, 1), (1, 1, 2), (2, 2, 0))
    assert back.partners() == {1, 2} and back.participants() == {1, 2, 4}
    assert back.new_epoch == 7  # one above every mover's epoch (agent 3's 6)
    dec = Decision(TxnId(0, 4), True, 1, 0, 1, 7, CYCLE.cycle)
    assert message_from_dict(dec.to_dict()) == dec and dec.moves() == CYCLE.moves()


def test_a_pair_keeps_the_wire_form_of_before_cycles():
    pair = Prepare(TxnId(0, 3), 1.25, 1, 0, 2, 1, 4, (), (0.5, -1.0), (0.0, 0.25), EST, (1,),
                   2.0, 1.5)
    assert "cycle" not in pair.to_dict()
    assert "cycle" not in Decision(TxnId(0, 3), True, 1, 0, 1, 5).to_dict()
    assert pair.moves() == ((0, 0, 1), (1, 1, 0))  # a pair is the 2-cycle


@pytest.mark.parametrize(("cycle", "partner", "why"), [
    ([], 2, "at least one"),  # a pair has no cycle key at all
    ([[3, 3, 6]], None, "move"),
    ([[3, 2, 6]], 2, "distinct"),  # slot 2 is slot_b
    ([[3, 3, 6], [6, 3, 0]], 2, "distinct"),
    ([[2, 3, 6]], 2, "distinct agents"),  # the partner again
    ([[5, 6, 0]], 2, "distinct agents"),  # a member (a decision names none: fine there)
    ([[k, k, 0] for k in range(6, 13)], 2, "at most 8"),
    ([[3, 3, -1]], 2, "epoch"),
    ([[3, 3]], 2, "agent id, slot id, epoch"),
    ("3", 2, "agent, slot, epoch"),
])
def test_malformed_cycles_raise_protocol_error(cycle, partner, why):
    d = CYCLE.to_dict() | {"cycle": cycle, "partner": partner}
    with pytest.raises(ProtocolError, match=why) as exc:
        message_from_dict(d)
    assert exc.value.key in ("cycle", "members")
    if cycle != [[5, 6, 0]]:
        dec = Decision(TxnId(0, 4), True, 1, 0, 1, 7, CYCLE.cycle).to_dict()
        with pytest.raises(ProtocolError):
            message_from_dict(dec | {"cycle": cycle, "partner": partner})


# Three agents at rest near the goals of the next agent round (slots on a unit circle at 0,
# 120 and 240 degrees): no pair improves, the 3-cycle 1 -> slot 2, 2 -> 3, 3 -> 1 gains 80 %.
THREE = np.array([[0.2, 1.1], [-0.6, -0.2], [1.0, -0.3]])


def _three(loss: float = 0.0, duplicate: float = 0.0, delay_s: float = 0.002,
           max_cycle_len: int = 3, seed: int = 0) -> Swarm:
    sw = Swarm(Params(n=3, seed=seed, loss=loss, duplicate=duplicate, delay_s=delay_s,
                      jitter_s=delay_s, walk=0.0, comm_range_m=10.0, active_s=1.0,
                      second_leader_slot=False, max_cycle_len=max_cycle_len), FAST_TIMERS)
    sw.p[:] = THREE
    sw.v[:] = 0.0
    sw.est[:] = 0.0
    return sw


def _costs(sw: Swarm) -> np.ndarray:
    return assignment_costs(sw.p, sw.v, sw.est, sw.goals, 0.5, 1.0, "paper")


def test_the_constructed_costs_need_a_cycle():
    c = _costs(_three())
    for i, j in itertools.combinations(range(3), 2):  # no pair improves
        assert c[i, j] + c[j, i] > c[i, i] + c[j, j]
    assert c[0, 1] + c[1, 2] + c[2, 0] < 0.25 * np.trace(c)


def test_pairs_alone_stay_in_the_local_optimum():
    sw = _three(max_cycle_len=2)
    sw.run()
    assert [a.slot for a in sw.agents] == [0, 1, 2] and not sw.records


@pytest.mark.parametrize(("loss", "duplicate", "delay_s", "seed"), [
    (0.0, 0.0, 0.0, 0), (0.0, 0.0, 0.002, 1), (0.3, 0.3, 0.01, 2), (0.5, 0.5, 0.01, 3)])
def test_a_three_cycle_reaches_the_optimum_through_the_protocol(loss, duplicate, delay_s, seed):
    sw = _three(loss, duplicate, delay_s, seed=seed)
    sw.run()  # every invariant checked after every step, Assumption 6 at every commit
    assert [a.slot for a in sw.agents] == [1, 2, 0]
    assert sw.cycles == 1 and len(sw.records) == 1
    rec = sw.records[0].record
    assert rec.agents == (0, 1, 2) and rec.slots_before == (0, 1, 2)
    assert rec.e_cur > rec.e_new
    d = rec.as_dict()
    assert d["slots_after"] == [2, 3, 1]
    for i in range(3):  # every agent's own picture agrees
        assert sw.agents[i].occupancy(sw.t, sw.view(i)) == {1: 0, 2: 1, 0: 2}


def _selection(sw: Swarm, me: int):
    for _ in range(3 * sw.bcast_every):  # broadcasts carry whom each agent hears
        sw.step(instant=False)
    view = sw.view(me)
    ag = sw.agents[me]
    return select_cycle(me, view, fresh_broadcasts(sw.t, view, me, sw.cfg),
                        local_picture(sw.t, view, ag.slots, sw.cfg), sw.cfg)


def test_only_the_cycles_lowest_index_initiates_and_k_bounds_the_length():
    sw = _three()
    pick = _selection(sw, 0)
    assert pick is not None and pick.partner == 1 and [m.agent for m in pick.cycle] == [2]
    assert pick.members == () and pick.e_cur > pick.e_new
    assert _selection(sw, 1) is None and _selection(sw, 2) is None
    assert _selection(_three(max_cycle_len=2), 0) is None


def test_a_too_long_optimal_cycle_is_reached_through_a_three_cycle():
    """Four agents whose optimum is a 4-cycle, no improving pair, K = 3: the 3-cycle fallback
    (then what is left) still ends on the optimum."""
    sw = Swarm(Params(n=4, seed=1, walk=0.0, comm_range_m=10.0, active_s=1.0,
                      second_leader_slot=False, max_cycle_len=3), FAST_TIMERS)
    sw.p[:] = [[0.38, 0.6], [-0.81, 0.63], [0.08, -0.48], [0.35, -0.42]]
    sw.v[:] = 0.0
    sw.est[:] = 0.0
    c = _costs(sw)
    pairs = itertools.combinations(range(4), 2)
    assert all(c[i, j] + c[j, i] > c[i, i] + c[j, j] for i, j in pairs)
    rows, opt = linear_sum_assignment(c)
    assert len(permutation_cycles(np.arange(4), opt)[0]) == 4
    sw.run()
    final = np.array([a.slot for a in sw.agents])
    assert np.isclose(c[np.arange(4), final].sum(), c[rows, opt].sum())
    assert sw.cycles >= 1 and all(len(r.record.agents) <= 3 for r in sw.records)


def test_an_out_of_range_cycle_agent_is_not_proposed():
    sw = _three()
    sw.comm[0, 2] = sw.comm[2, 0] = False  # agent 3 no longer hears agent 1 and back
    sw.comm_lists = [[int(j) for j in np.flatnonzero(sw.comm[i])] for i in range(3)]
    assert _selection(sw, 0) is None
    sw.run()
    assert [a.slot for a in sw.agents] == [0, 1, 2]


def test_the_idealised_assigner_commits_the_same_cycle_atomically():
    sw = _three()
    table = SlotView.initial(sw.cfg.graph)
    new, recs = ideal_cycles(0.1, sw.p, sw.v, sw.est, table, sw.cfg, 10.0, set())
    assert list(new.slot_array()) == [1, 2, 0] and len(recs) == 1
    assert recs[0].agents == (0, 1, 2) and recs[0].e_cur > recs[0].e_new
    assert list(table.slot_array()) == [0, 1, 2]  # not changed
    # busy agents (this instant's pairs) take part in no cycle; out of range: none either
    assert ideal_cycles(0.1, sw.p, sw.v, sw.est, table, sw.cfg, 10.0, {2})[1] == []
    assert ideal_cycles(0.1, sw.p, sw.v, sw.est, table, sw.cfg, 0.5, set())[1] == []
    # the cycle reached, nothing improves any more (no swap-back)
    assert ideal_cycles(0.2, sw.p, sw.v, sw.est, new, sw.cfg, 10.0, set())[1] == []


@st.composite
def cycle_params(draw: st.DrawFn) -> Params:
    """test_swap_properties' faulty swarms, crashes within the 0.8 s active window, with
    cycles of up to 3..5 agents and a slower or faster random walk."""
    base = draw(params())
    return dataclasses.replace(
        base, crash_at=tuple((0.8 * t, i) for t, i in base.crash_at),
        max_cycle_len=draw(st.integers(3, 5)), walk=draw(st.sampled_from([0.05, 0.2])))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cycle_params())
def test_random_swarms_with_cycles_keep_every_invariant(prm: Params) -> None:
    Swarm(prm, FAST_TIMERS).run()  # raises InvariantError on the first violation


def test_random_swarms_do_commit_cycles():
    """The property test above exercises cycles: fault-free swarms of its kind commit some."""
    total = 0
    for seed in range(12):
        sw = Swarm(Params(n=6, seed=seed, active_s=0.8, max_cycle_len=4, walk=0.2),
                   FAST_TIMERS)
        sw.run()
        total += sw.cycles
    assert total > 0


_idx = st.integers(0, 5)  # a swarm of 3: indices 3..5 belong to no agent or slot
_member = st.builds(Member, _idx, _idx, st.integers(0, 3))


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(["prepare", "decision"]), partner=st.none() | _idx,
       slots=st.tuples(_idx, _idx), epochs=st.tuples(st.integers(0, 3), st.integers(0, 3)),
       members=st.lists(_member, max_size=3), cycle=st.lists(_member, max_size=3),
       commit=st.booleans(), who=st.integers(0, 2))
def test_arbitrary_cycle_messages_never_break_an_agent(kind, partner, slots, epochs, members,
                                                         cycle, commit, who):
    """Whatever decodes (ids and slots of another swarm included) is answered, ignored or
    counted: no exception, and the machine's own invariants hold."""
    sw = _three()
    for _ in range(3 * sw.bcast_every):
        sw.step(instant=False)
    if kind == "prepare":
        msg = Prepare(TxnId((who + 1) % 3, 1), sw.t, partner, slots[0], epochs[0], slots[1],
                      epochs[1], tuple(members), (0.2, 1.1), (0.0, 0.0), (0.0,) * 6, (0, 1, 2),
                      3.0, 1.0, tuple(cycle) if partner is not None else ())
    else:
        msg = Decision(TxnId((who + 1) % 3, 1), commit, partner, slots[0], slots[1], epochs[0],
                       tuple(cycle) if partner is not None else ())
    try:  # only what the codec lets through reaches an agent
        msg = message_from_dict(msg.to_dict())
    except ProtocolError:
        return
    sw.handle(who, sw.agents[who].on_message(sw.t, msg, sw.view(who)))  # checks invariants
    for _ in range(40):  # its timers, and the others' answers, resolve whatever it locked
        sw.step(instant=False)
    sw.check()


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prm=fault_params(), k=st.integers(3, 5), walk=st.sampled_from([0.05, 0.2]))
# agent 5, cut off alone, moves into slot 1 (held on the other side) while the other side
# makes slot 1's neighbour slot 7 agent 7's, out of agent 5's range: neither side can see
# the other's claim, so the harness leaves a cut-off agent out of the Assumption 6 check
# until the partition heals (docs/swap-protocol.md, "Partitions and Assumption 6")
@example(prm=Params(n=7, seed=48778, delay_s=0.0, active_s=0.8,
                    partitions=((0.5, 1.0, (0, 1, 2, 3, 5, 6)),)), k=3, walk=0.05)
def test_cycles_under_restarts_partitions_and_grounded_vehicles_keep_slot_safety(prm, k, walk):
    """The slot safety invariant after settling (docs/swap-protocol.md, "Faults") with
    cycles on: a partition may leave a cycle partner in doubt; the fence and the conflict
    move repair it."""
    Swarm(dataclasses.replace(prm, max_cycle_len=k, walk=walk), FAST_TIMERS).run()
