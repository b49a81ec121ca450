"""Property-based tests of the swap protocol through the in-memory link.

Two drivers, both checking the always-invariants after every delivery and every timer pass
(tests/protocol/protocol_harness.py: slot changes only through a commit every participant
voted YES for, the partner never before the commit point, every participant still locked at
the commit point, no abort of a committed transaction, epochs increasing, two live agents
share a slot only as a committed-but-not-yet-learnt pair) and the settle invariants after
draining (nobody locked, live slots distinct, vacant slots = crashed agents, every live
agent's occupancy picture right):

* a seeded random swarm (hypothesis draws size, graph, positions, loss, duplication, delay,
  jitter, crashes at times and crashes right after an agent's k-th protocol send; the
  survivors mark a crashed agent absent after a detection delay, and its slot is vacant);
* the same with restarts (a crashed agent comes back as a new agent that joins), vehicles
  that cannot fly any more, and a partition that heals, checking the slot safety invariant
  after settling (docs/swap-protocol.md, "Faults"); and scripted cases: the leader-linked
  slot refilled, a partition healed with moves on both sides, a restart into its old slot;
* a hypothesis ``RuleBasedStateMachine`` in which the network is the adversary: it picks
  which message is delivered, dropped or duplicated next, and when time advances.
"""

from __future__ import annotations

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from protocol_harness import FAST_TIMERS, Params, Swarm

from agent.core.swap_protocol import Phase


@st.composite
def params(draw: st.DrawFn) -> Params:
    n = draw(st.integers(3, 7))
    crashes = draw(st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, n - 1)),
                            max_size=2))
    mid = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(1, 30)), max_size=2))
    return Params(
        n=n, seed=draw(st.integers(0, 2**31 - 1)),
        loss=draw(st.sampled_from([0.0, 0.1, 0.3, 0.6])),
        duplicate=draw(st.sampled_from([0.0, 0.2, 0.5])),
        delay_s=draw(st.sampled_from([0.0, 0.002, 0.01, 0.03])),
        jitter_s=draw(st.sampled_from([0.0, 0.01, 0.05])),
        bcast_loss=draw(st.sampled_from([0.0, 0.2, 0.5])),
        crash_at=tuple(crashes), crash_after_sends=tuple(mid), active_s=0.8)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params())
def test_random_swarms_keep_every_invariant(prm: Params) -> None:
    sw = Swarm(prm, FAST_TIMERS)
    sw.run()  # raises InvariantError on the first violation


@st.composite
def fault_params(draw: st.DrawFn) -> Params:
    n = draw(st.integers(3, 7))
    crashes = draw(st.lists(st.tuples(st.floats(0.0, 0.6), st.integers(0, n - 1)),
                            max_size=2, unique_by=lambda c: c[1]))
    restarts = tuple((t + draw(st.floats(0.1, 0.3)), a) for t, a in crashes
                     if draw(st.booleans()))
    parts: tuple[tuple[float, float, tuple[int, ...]], ...] = ()
    if draw(st.booleans()):
        t0 = draw(st.floats(0.0, 0.5))
        side = draw(st.sets(st.integers(0, n - 1), min_size=1, max_size=n - 1))
        parts = ((t0, t0 + draw(st.floats(0.1, 0.5)), tuple(sorted(side))),)
    unavailable = tuple(draw(st.lists(st.tuples(st.floats(0.0, 0.8), st.integers(0, n - 1)),
                                      max_size=1)))
    return Params(
        n=n, seed=draw(st.integers(0, 2**31 - 1)),
        loss=draw(st.sampled_from([0.0, 0.1, 0.3])),
        duplicate=draw(st.sampled_from([0.0, 0.2])),
        delay_s=draw(st.sampled_from([0.0, 0.002, 0.01])),
        jitter_s=draw(st.sampled_from([0.0, 0.01])),
        bcast_loss=draw(st.sampled_from([0.0, 0.2])),
        crash_at=tuple(crashes), restarts=restarts, partitions=parts,
        unavailable=unavailable, active_s=0.8)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fault_params())
# partitions the search found (docs/swap-protocol.md, the `holder` of a refusal): a loser that
# tried the slot an agent it cannot hear had taken, for ever, while another stayed vacant;
# and a swap that made a member's slot, taken across the partition, a control neighbour's
@example(Params(n=6, seed=286068, delay_s=0.0, partitions=((0.0, 0.5, (0,)),), active_s=0.8))
@example(Params(n=6, seed=6, delay_s=0.0, bcast_loss=0.2, active_s=0.8,
                partitions=((0.5, 1.0, (0, 1, 2, 3, 5)),)))
# and a swap on one side next to a slot an agent cut off alone had moved into (the claims of
# a side cut off are not the other side's to check: "Partitions and Assumption 6")
@example(Params(n=7, seed=48778, delay_s=0.0, active_s=0.8,
                partitions=((0.5, 1.0, (0, 1, 2, 3, 5, 6)),)))
# the same healed at 0.58 s, just before that swap: agent 4 (index 3) hears agent 5 again
# before its liveliness mark is back and refuses the swap that names it in slot 1, which
# agent 5 took while cut off (the returning agents' claims in the votes)
@example(Params(n=7, seed=48778, delay_s=0.0, active_s=0.8,
                partitions=((0.5, 0.58, (0, 1, 2, 3, 5, 6)),)))
# two losers after a heal that can reach no vacant slot (the harness took a slot's first
# claimant, not its winner, for the neighbour a loser would need to hear), and a loser whose
# way into a vacant slot opened only when a held-back agent moved late (the repair went on
# too briefly after that move)
@example(Params(n=6, seed=6, delay_s=0.002, partitions=((0.12, 0.18, (0, 3)),), active_s=0.8))
@example(Params(n=6, seed=6, delay_s=0.0, partitions=((0.12, 0.37, (0, 3)),), active_s=0.8))
# a restarted agent that could not hear the agent that had taken its slot joined into it at
# that agent's epoch and won it by its lower index; the swap next to it named the other
@example(Params(n=5, seed=15082, delay_s=0.0, crash_at=((0.125, 1), (0.5, 0)),
                restarts=((0.375, 1),), active_s=0.8, walk=0.2))
# an initiator beaten across a partition by an agent it cannot hear swapped the slot it no
# longer held to a partner, which then lost it (a tie, the lower index) and stayed out
@example(Params(n=7, seed=5, loss=0.3, delay_s=0.01, bcast_loss=0.2, active_s=0.8,
                partitions=((0.4140625, 0.8203125, (0, 1, 6)),)))
def test_restarts_partitions_and_grounded_vehicles_keep_slot_safety(prm: Params) -> None:
    sw = Swarm(prm, FAST_TIMERS)
    sw.run()  # check_settled: no slot held twice, vacant slots = agents gone


def _slot_of(sw: Swarm, i: int) -> int:
    return sw.agents[i].slot


def test_the_leader_linked_slot_is_refilled_when_its_holder_dies() -> None:
    for seed in range(4):
        sw = Swarm(Params(n=6, seed=seed, comm_range_m=10.0, crash_holder_at=((0.1, 0),),
                          second_leader_slot=False, walk=0.0), FAST_TIMERS)
        sw.run()
        holders = {_slot_of(sw, i): i for i in sw.live()}
        assert 0 in holders, (seed, holders)  # slot 0 is leader-linked: refilled first
        assert all(sw.agents[i].slots.leader_path() for i in sw.live())
        assert any(m.reason == "leader" for m in sw.moves)


def test_a_partition_heals_without_a_slot_held_twice() -> None:
    moves_on_both_sides = 0
    for seed in range(4):
        sw = Swarm(Params(n=6, seed=seed, comm_range_m=10.0, walk=0.05,
                          second_leader_slot=False, partitions=((0.2, 0.6, (0, 1, 2)),)),
                   FAST_TIMERS)
        sw.run()  # no slot held twice after settling, none vacant
        assert sorted(_slot_of(sw, i) for i in range(6)) == list(range(6))
        sides = {m.txn.initiator < 3 for m in sw.moves}
        moves_on_both_sides += sides == {True, False}
        # side {3, 4, 5} refilled the leader-linked slot; after healing one of the two
        # claimants lost it and moved (a conflict move)
        assert any(m.reason == "conflict" for m in sw.moves)
    assert moves_on_both_sides >= 1


def test_a_restarted_agent_rejoins_in_its_previous_slot_when_vacant() -> None:
    # slot 3 is neither leader-linked nor cheaper for anyone else: nobody fills it meanwhile
    sw = Swarm(Params(n=5, seed=3, comm_range_m=10.0, walk=0.0, crash_at=((0.1, 3),),
                      restarts=((0.3, 3),)), FAST_TIMERS)
    sw.run()
    assert 3 not in sw.dead and sorted(_slot_of(sw, i) for i in range(5)) == list(range(5))
    assert sw.agents[3].slots.present(3) and sw.agents[0].slots.present(3)


def test_swaps_do_happen_and_settle_without_crashes() -> None:
    total = 0
    for seed in range(6):
        sw = Swarm(Params(n=6, seed=seed, loss=0.2, duplicate=0.2, jitter_s=0.01,
                          bcast_loss=0.2), FAST_TIMERS)
        sw.run()
        total += len(sw.records)
        assert sorted(a.slot for a in sw.agents) == list(range(6))
    assert total >= 10


class AdversarialNetwork(RuleBasedStateMachine):
    """The adversary owns the protocol link; broadcasts are delivered every tick (that is
    the failure-detection assumption: live agents keep hearing each other)."""

    def __init__(self) -> None:
        super().__init__()
        self.sw: Swarm | None = None

    @precondition(lambda self: self.sw is None)
    @rule(seed=st.integers(0, 10_000), n=st.integers(3, 6))
    def build(self, seed: int, n: int) -> None:
        self.sw = Swarm(Params(n=n, seed=seed, delay_s=10.0, walk=0.1), FAST_TIMERS)

    @precondition(lambda self: self.sw is not None)
    @rule(instant=st.booleans())
    def tick(self, instant: bool) -> None:
        assert self.sw is not None
        self.sw.step(instant)  # nothing is due: delay_s is huge, the adversary delivers

    @precondition(lambda self: self.sw is not None and self.sw.links.in_flight() > 0)
    @rule(k=st.integers(0, 10**6), dup=st.booleans())
    def deliver(self, k: int, dup: bool) -> None:
        sw = self.sw
        assert sw is not None
        pend = sw.links.pending()
        d = sw.links.take(k % len(pend))
        if dup:
            sw.links.send(sw.t, d.src, d.dst, d.payload)
        if d.dst not in sw.dead:
            sw.handle(d.dst, sw.agents[d.dst].on_message(sw.t, d.payload, sw.view(d.dst)))

    @precondition(lambda self: self.sw is not None and self.sw.links.in_flight() > 0)
    @rule(k=st.integers(0, 10**6))
    def drop(self, k: int) -> None:
        assert self.sw is not None
        self.sw.links.take(k % self.sw.links.in_flight())

    @precondition(lambda self: self.sw is not None and len(self.sw.dead) < 2)
    @rule(agent=st.integers(0, 6))
    def crash(self, agent: int) -> None:
        assert self.sw is not None
        self.sw.crash(agent % self.sw.n)

    @invariant()
    def always(self) -> None:
        if self.sw is not None:
            self.sw.check()

    def teardown(self) -> None:
        sw = self.sw
        if sw is None:
            return
        # settle: the adversary stops; what is on the wire arrives, timers run out
        sw.links.model = type(sw.links.model)(delay_s=0.002)
        for d in [sw.links.take(0) for _ in range(sw.links.in_flight())]:
            if d.dst not in sw.dead:
                sw.handle(d.dst, sw.agents[d.dst].on_message(sw.t, d.payload, sw.view(d.dst)))
        sw.settle()
        assert all(sw.agents[i].phase is Phase.IDLE for i in sw.live())


AdversarialNetwork.TestCase.settings = settings(
    max_examples=80, stateful_step_count=60, deadline=None,
    suppress_health_check=[HealthCheck.too_slow])
TestAdversarialNetwork = AdversarialNetwork.TestCase
