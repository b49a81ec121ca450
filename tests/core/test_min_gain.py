"""``[assignment] min_gain``: one rule (e_cur - e_new > min_gain e_cur) in the idealised
assignment, the field agent's selection, its may_initiate short cut and the partner's vote.

Two slots on one edge (slot 0 leader-linked), goals 2 m apart; agents 0 and 1 at rest, each
nearer the other's goal, so the exchange pays with a known relative gain g."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.core.assignment import evaluate_pair, improves, select_swaps
from agent.core.slots import SlotGraph, SlotView
from agent.core.swap_messages import Broadcast, Prepare, TxnId
from agent.core.swap_select import Candidate, may_initiate, select_partner
from agent.core.swap_types import LocalView, SwapConfig
from agent.core.swap_vote import evaluate_prepare
from gscommon.scenario import ScenarioError, parse_scenario

GOALS = np.array([[1.0, 0.0], [-1.0, 0.0]])
EDGE = np.array([[0, 1], [1, 0]], dtype=np.int8)
LEAD = np.array([True, False])
P = np.array([[-0.2, 0.1], [0.5, -0.3]])  # agent 0 nearer goal 1, agent 1 nearer goal 0
ZERO_V, ZERO_EST = np.zeros((2, 2)), np.zeros((2, 3, 2))
T = 1.0


def _gain() -> float:
    e_cur, e_new = evaluate_pair(P, ZERO_V, ZERO_EST, GOALS[0], GOALS[1], 0.5, 1.0)
    assert e_cur > e_new > 0
    return 1.0 - e_new / e_cur


G = _gain()


def _cfg(min_gain: float) -> SwapConfig:
    return SwapConfig(GOALS, EDGE, k1=0.5, k2=1.0, leader_slots=LEAD, min_gain=min_gain)


def _bcast(j: int) -> Broadcast:
    return Broadcast(j, T, j, 0, None, P[j], ZERO_V[j], ZERO_EST[j], frozenset({1 - j}))


def _view(i: int) -> LocalView:
    return LocalView(i, P[i], ZERO_V[i], ZERO_EST[i], (_bcast(1 - i),))


def _ideal(min_gain: float) -> bool:
    table = SlotView.initial(SlotGraph(EDGE, LEAD))
    _, recs = select_swaps(T, P, ZERO_V, ZERO_EST, table, GOALS, 0.5, 1.0, 5.0,
                           min_gain=min_gain)
    return bool(recs)


def _field_pick(min_gain: float) -> bool:
    cfg = _cfg(min_gain)
    slots = SlotView(cfg.graph, {0: (0, 0), 1: (1, 0)}, 0)
    return select_partner(0, _view(0), [_bcast(1)], slots, cfg) is not None


def _quick(min_gain: float) -> bool:
    me, other = (Candidate(j, j, P[j].tolist(), [0.0, 0.0], [0.0] * 6) for j in (0, 1))
    return may_initiate(me, [other], _cfg(min_gain))


def _vote_yes(min_gain: float) -> tuple[bool, str]:
    cfg = _cfg(min_gain)
    pr = Prepare(TxnId(0, 1), T, 1, 0, 0, 1, 0, (), tuple(map(float, P[0])), (0.0, 0.0),
                 (0.0,) * 6, (1,), 0.0, 0.0)
    vote = evaluate_prepare(T, pr, SlotView(cfg.graph, {1: (1, 0)}, 1), _view(1), cfg)
    return vote.yes, vote.reason


def test_an_exchange_gaining_more_than_min_gain_is_made_on_every_path():
    below = G - 0.01
    assert 0 < below and _ideal(below) and _field_pick(below) and _quick(below)
    assert _vote_yes(below) == (True, "ok")
    # the paper's rule (min_gain 0) is the default and makes it too
    assert _ideal(0.0) and _field_pick(0.0) and _vote_yes(0.0)[0]


def test_an_exchange_gaining_less_is_made_on_no_path_and_the_partner_says_why():
    above = G + 0.01
    assert not _ideal(above) and not _field_pick(above) and not _quick(above)
    assert _vote_yes(above) == (False, "criterion")


def test_improves_is_relative_to_e_cur():
    np.testing.assert_array_equal(improves(np.array([1.0, 10.0]), np.array([0.85, 8.5]), 0.1),
                                  [True, True])
    np.testing.assert_array_equal(improves(np.array([1.0, 10.0]), np.array([0.95, 9.5]), 0.1),
                                  [False, False])
    assert not improves(1.0, 1.0, 0.0) and improves(1.0, 0.999, 0.0)


def test_swap_config_refuses_a_min_gain_outside_0_1():
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="min_gain"):
            _cfg(bad)


def test_scenario_min_gain_is_read_and_checked(pentagon):
    text = Path(pentagon.source).read_text()
    sc = parse_scenario(text.replace("[assignment]\n", "[assignment]\nmin_gain = 0.05\n"))
    assert sc.assignment.min_gain == 0.05
    assert SwapConfig.of(sc).min_gain == 0.05
    assert pentagon.assignment.min_gain == parse_scenario(text).assignment.min_gain
    with pytest.raises(ScenarioError, match=r"assignment.*min_gain.*0\.9"):
        parse_scenario(text.replace("[assignment]\n", "[assignment]\nmin_gain = 1.5\n"))
