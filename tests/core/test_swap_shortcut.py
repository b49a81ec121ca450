"""swap_select.may_initiate: False only where select_partner returns None."""

from __future__ import annotations

import numpy as np
import pytest

from agent.core.slots import SlotView
from agent.core.swap_messages import Broadcast
from agent.core.swap_select import Candidate, may_initiate, select_partner
from agent.core.swap_types import LocalView, SwapConfig


def _config(sc, criterion="paper", min_gain=0.0):
    return SwapConfig(sc.goals, sc.slot_adjacency(), sc.control.k1, sc.control.k2, criterion,
                      min_gain=min_gain)


@pytest.mark.parametrize("min_gain", [0.0, 0.015, 0.3])
@pytest.mark.parametrize("scenario", ["pentagon", "sphere14"])
def test_no_means_select_partner_finds_nothing(scenario, min_gain, request):
    sc = request.getfixturevalue(scenario)
    cfg = _config(sc, min_gain=min_gain)
    n, d = sc.n_agents, sc.dim
    rng = np.random.default_rng(4)
    counts = {"no": 0, "pick": 0}
    for trial in range(600):
        me = int(rng.integers(n))
        slots = rng.permutation(n)
        spread = [0.0, 0.05, 0.5, 3.0][trial % 4]  # settled formations down to chaos
        at = slots if trial % 2 else rng.permutation(n)  # at their goals, or mixed up
        p = sc.goals[at] + rng.normal(size=(n, d)) * spread
        v = rng.normal(size=(n, d)) * spread
        est = rng.normal(size=(n, 3, d)) * spread * 0.1
        hears = [frozenset(j for j in range(n) if j != i and rng.random() < 0.8)
                 for i in range(n)]
        fresh = [Broadcast(j, 0.0, int(slots[j]), 0, None, p[j], v[j], est[j], hears[j])
                 for j in sorted(hears[me])]
        view = LocalView(me, p[me], v[me], est[me], tuple(fresh))
        claims = {me: (int(slots[me]), 0)} | {b.agent: (b.slot, 0) for b in fresh}
        pick = select_partner(me, view, fresh, SlotView(cfg.graph, claims, me), cfg)
        partners = [Candidate(b.agent, b.slot, b.p.tolist(), b.v.tolist(),
                              b.est.ravel().tolist()) for b in fresh if me in b.heard]
        ok = may_initiate(Candidate(me, int(slots[me]), p[me].tolist(), v[me].tolist(),
                                    est[me].ravel().tolist()), partners, cfg)
        if not ok:
            assert pick is None
            counts["no"] += 1
        counts["pick"] += pick is not None
    assert counts["no"] > 100 and counts["pick"] >= 5, counts


def test_other_criteria_are_not_short_cut(pentagon):
    cfg = _config(pentagon, "cost_to_go")
    me = Candidate(0, 0, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6)
    assert may_initiate(me, [], cfg)
