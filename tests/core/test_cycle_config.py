"""``[assignment] max_cycle_len``: read per policy, checked with a clear error, and what
every path (SwapConfig, the simulators) runs (docs/swap-protocol.md, "k-party cycles")."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from agent.core.swap_types import SwapConfig
from gscommon.scenario import ScenarioError, cycle_len_of, parse_scenario


def _with(text: str, extra: str) -> str:
    return text.replace("[assignment]\n", f"[assignment]\n{extra}\n")


def test_the_paper_policy_keeps_pairs_and_auction_gets_cycles(pentagon):
    text = Path(pentagon.source).read_text()
    assert pentagon.assignment.policy == "paper" and pentagon.assignment.max_cycle_len == 2
    assert SwapConfig.of(pentagon).max_cycle_len == 2
    auction = parse_scenario(text.replace('policy = "paper"', 'policy = "auction"'))
    assert auction.assignment.max_cycle_len == 5 and SwapConfig.of(auction).max_cycle_len == 5
    # a run of the other policy (goalswap sim --compare) gets that policy's default
    assert cycle_len_of(pentagon.assignment, "auction") == 5
    assert cycle_len_of(auction.assignment, "paper") == 2
    three = parse_scenario(_with(text.replace('policy = "paper"', 'policy = "auction"'),
                                 "max_cycle_len = 3"))
    assert three.assignment.max_cycle_len == 3 and cycle_len_of(three.assignment, "auction") == 3


@pytest.mark.parametrize(("text_of", "match"), [
    (lambda t: _with(t, "max_cycle_len = 3"), r"max_cycle_len.*paper policy exchanges pairs"),
    (lambda t: _with(t.replace('policy = "paper"', 'policy = "auction"'), "max_cycle_len = 9"),
     r"assignment.*max_cycle_len.*8"),
    (lambda t: _with(t.replace('policy = "paper"', 'policy = "auction"'), "max_cycle_len = 1"),
     r"assignment.*max_cycle_len.*2"),
    (lambda t: _with(t.replace('policy = "paper"', 'policy = "auction"'),
                     'max_cycle_len = "4"'), r"assignment.*max_cycle_len"),
])
def test_a_bad_max_cycle_len_is_refused_naming_the_key(pentagon, text_of, match):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(text_of(Path(pentagon.source).read_text()))


def test_swap_config_refuses_an_out_of_range_cycle_length(pentagon):
    cfg = SwapConfig.of(pentagon)
    for bad in (1, 9):
        with pytest.raises(ValueError, match="max_cycle_len"):
            dataclasses.replace(cfg, max_cycle_len=bad)
