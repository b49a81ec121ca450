"""k-party cycles through the protocol inside the lockstep simulator (``goalswap sim
--assignment protocol --policy auction``, online part only): Example 1 seed 1 commits a
5-cycle at its second instant, and flies a lower ∫Σ|δ|² than with pairs alone."""

from __future__ import annotations

from ground.sim.cli import field_timers, run_scenario
from ground.sim.engine import LockstepSim, SimConfig
from ground.sim.latency import FIELD_HOPS
from ground.sim.protocol_assigner import ProtocolAssigner


def _run(sc, k: int):
    asg = ProtocolAssigner(sc, "cost_to_go", 1e-3, 0.0, 0.0, seed=1, hops=FIELD_HOPS,
                           timers=field_timers(sc), max_swaps=2, max_cycle_len=k)
    cfg = SimConfig(seed=1, control_dt_s=1e-3, duration_s=4.0, policy="auction",
                    criterion="cost_to_go", mission_start=False)
    return LockstepSim(sc, cfg, "with_ga", asg).run(), asg


def test_example1_commits_a_five_cycle_and_gains_over_pairs(pentagon):
    cyc, asg = _run(pentagon, 5)
    pairs, asg2 = _run(pentagon, 2)
    k = [s for s in cyc.swaps if len(s["agents"]) > 2]
    assert len(k) == 1 and len(k[0]["agents"]) == 5 and k[0]["e_cur"] > k[0]["e_new"]
    assert asg.stats()["cycles"] == 1 and asg2.stats()["cycles"] == 0
    assert sorted(cyc.final_slot_of) == list(range(5))
    assert cyc.integral_sum_delta_sq < pairs.integral_sum_delta_sq
    # the same through `goalswap sim`'s own path (the policy's max_cycle_len, 5)
    sim = run_scenario(pentagon, ["with_ga"], None, 1, 4.0, 1e-3, assignment="protocol",
                       policy="auction", mission_start=False)["with_ga"]
    assert [len(s["agents"]) for s in sim.swaps] == [len(s["agents"]) for s in cyc.swaps]
