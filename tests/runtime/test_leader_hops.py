"""The leader path measured through the neighbours' estimates (FollowerCore.leader_hops,
Placement's ``hop_path``; docs/swap-protocol.md, "Partitions and the leader path"): a
follower whose slot view missed a far claim flies on its neighbours' hop counts instead of
holding where it is, and a count with no anchor under it dies out."""

from __future__ import annotations

from agent.follower import HOPS_FRESH_US, LEADER_HEARD_US, FollowerCore
from agent.placement import Placement
from gscommon.kinds import SlotState
from gscommon.wire import Estimate, LeaderState, decode, encode

US = 1_000_000


def _est(agent: int, slot: int, t_us: int, hops: int, epoch: int = 0) -> Estimate:
    return Estimate(agent, slot, epoch, t_us, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6, hops=hops)


def _leader(t_us: int) -> LeaderState:
    return LeaderState(t_us, t_us, True, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def test_the_leader_linked_holder_counts_0_while_it_hears_the_leader(pentagon):
    core = FollowerCore(pentagon, 1, 0.01)  # slot 1, leader-linked in the ring 1-2-3-4-5-1
    assert core.leader_hops(US) == -1  # nothing heard yet
    assert core.on_leader(_leader(US), US)
    assert core.leader_hops(US + LEADER_HEARD_US) == 0
    # the leader unheard: what its neighbours say, else nothing
    assert core.leader_hops(US + LEADER_HEARD_US + 1) == -1
    t = 2 * US
    assert core.on_estimate(_est(2, 1, t, 3), t)
    assert core.leader_hops(t) == 4
    assert core.estimate_fields(t, (0.0, 0.0), (0.0, 0.0))[-1] == 4  # what it broadcasts


def test_one_more_than_the_best_fresh_control_neighbour(pentagon):
    core = FollowerCore(pentagon, 3, 0.01)  # slot 3: control neighbours 2 and 4
    t = 5 * US
    assert core.on_estimate(_est(2, 1, t, 2), t)
    assert core.on_estimate(_est(4, 3, t, 1), t)
    assert core.on_estimate(_est(1, 0, t, 0), t)  # in range, but not a control neighbour
    assert core.leader_hops(t) == 2
    # agent 4's sample goes stale: agent 2's (sent later) is what is left
    t2 = t + HOPS_FRESH_US // 2
    assert core.on_estimate(_est(2, 1, t2, 2), t2)
    assert core.leader_hops(t + HOPS_FRESH_US + 1) == 3
    assert core.leader_hops(t2 + HOPS_FRESH_US + 1) == -1
    # a neighbour without a path counts nothing
    t3 = t2 + US
    assert core.on_estimate(_est(4, 3, t3, -1), t3)
    assert core.leader_hops(t3) == -1


def test_counts_with_no_anchor_under_them_die_out(pentagon):
    """Agents 2..5 keep broadcasting after the leader-linked holder went: each one's count
    climbs past the others' until it reaches n = 5 and turns into -1 (no path)."""
    cores = {a: FollowerCore(pentagon, a, 0.01) for a in (2, 3, 4, 5)}
    hops = {2: 1, 3: 2, 4: 2, 5: 1}  # what they had with agent 1 in slot 1
    t, rounds = 10 * US, 0
    while any(h >= 0 for h in hops.values()) and rounds < 12:
        rounds += 1
        t += 10_000
        msgs = [decode(encode(_est(a, a - 1, t, h))) for a, h in hops.items()]
        for a, core in cores.items():
            for m in msgs:
                if m.agent != a:
                    core.on_estimate(m, t)
        hops = {a: core.leader_hops(t) for a, core in cores.items()}
    assert all(h == -1 for h in hops.values()), hops
    assert rounds <= 5  # within n rounds of broadcasts


def test_a_view_that_missed_the_refill_of_the_leader_linked_slot_still_flies(pentagon):
    """The healed partition of the fault campaign (docs/faults.md): agent 1 left slot 1 for
    slot 2 (epoch 3) and agent 2 refilled slot 1 out of this agent's range, so agent 4's view
    (slot 4) shows slot 1 vacant and no leader path; agent 5, which hears agent 2, counts 1.
    Without its count agent 4 holds where it is while the formation flies off (the run left
    it 1.9 m from its goal, out of everyone's range); with it, it flies."""
    core = FollowerCore(pentagon, 4, 0.01)
    core.slots.learn(0, 1, 3)  # agent 1 in slot 2 at epoch 3: slot 1 vacant in this view
    assert 0 in core.slots.vacant() and not core.slots.leader_path()
    pl = Placement(join_s=0.0, state=SlotState.HELD)
    t = 20 * US

    def step(t_us: int) -> None:
        pl.update(t_us / US, core.slots, vehicle_ready=True, running=True,
                  in_transaction=False, hop_path=core.leader_hops(t_us) >= 0)

    for k in range(40):  # 0.4 s: past the path grace
        step(t + k * 10_000)
    assert not pl.flies  # nothing heard: the view's answer stands
    t += 400_000
    assert core.on_estimate(_est(5, 4, t, 1), t)
    step(t)
    assert pl.flies and core.leader_hops(t) == 2
