"""The auction policy through the two-phase swap protocol in the lockstep simulator
(``goalswap sim --assignment protocol --policy auction``): the mission-start assignment is
the protocol agents' initial slot view, and the online exchanges keep it."""

from __future__ import annotations

from ground.sim.cli import run_scenario


def test_auction_through_the_protocol_matches_the_ideal_run_and_hungarian(pentagon):
    for seed in (0, 2):
        runs = run_scenario(pentagon, ["hungarian"], None, seed, 2.0, 1e-3)
        proto = run_scenario(pentagon, ["with_ga"], None, seed, 2.0, 1e-3,
                             assignment="protocol", policy="auction")["with_ga"]
        ideal = run_scenario(pentagon, ["with_ga"], None, seed, 2.0, 1e-3,
                             policy="auction")["with_ga"]
        assert proto.policy == "auction" and proto.mission_start is not None
        assert proto.final_slot_of == ideal.final_slot_of
        assert sorted(proto.final_slot_of) == list(range(5))
        hung = runs["hungarian"].integral_sum_delta_sq
        assert proto.integral_sum_delta_sq <= 1.05 * hung
        assert proto.assigner_stats is not None
