"""The estimate failsafe: agent/estimate_watch.py (pure, fake clock) and its use by
FollowerCore (holding, re-initialising, re-joining through samples from beyond R)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.core import LeaderTrajectory
from agent.estimate_watch import EstimateWatch
from agent.follower import FollowerCore
from gscommon.kinds import EventKind
from gscommon.wire import Estimate, LeaderState

US = 1_000_000
H = 0.01


def _ticks(w: EstimateWatch, t0: float, t1: float, fed: bool, dis: float = 0.0) -> float:
    t = t0
    while t < t1 - 1e-9:
        w.update(t, fed, dis)
        t += H
    return t


def test_starved_for_a_second_holds_and_fresh_consistent_samples_rejoin():
    w = EstimateWatch(1.0)
    _ticks(w, 0.0, 2.0, True, 0.05)
    assert w.flies and not w.take_events()
    _ticks(w, 2.0, 2.99, False)  # 0.99 s without a fresh sample: still flying
    assert w.flies
    _ticks(w, 2.99, 3.02, False)
    assert not w.flies and w.why == "starved"
    [(kind, data)] = w.take_events()
    assert kind is EventKind.ESTIMATE_HOLD and data["why"] == "starved"
    assert data["after_s"] == pytest.approx(1.0, abs=0.02)
    assert w.take_reinit() and not w.take_reinit()  # once per hold
    t = _ticks(w, 3.02, 3.5, True, 0.05)  # fed again, consistent, for less than 0.5 s
    assert not w.flies
    _ticks(w, t, 3.6, True, 0.05)
    assert w.flies
    [(kind, data)] = w.take_events()
    assert kind is EventKind.ESTIMATE_REJOIN and data["held_s"] == pytest.approx(0.53, abs=0.02)


def test_implausible_only_when_it_lasts_and_rejoin_needs_half_the_bound():
    w = EstimateWatch(1.0)
    t = _ticks(w, 0.0, 0.25, True, 3.0)  # a 0.25 s spike: no hold
    t = _ticks(w, t, 0.5, True, 0.1)
    assert w.flies
    t = _ticks(w, t, 0.79, True, 3.0)
    assert w.flies  # 0.3 s not yet complete
    t = _ticks(w, t, 0.83, True, 3.0)
    assert not w.flies and w.why == "implausible"
    assert w.take_events()[0][1]["disagreement_m"] == 3.0
    t = _ticks(w, t, 2.0, True, 0.7)  # below the bound but not below half of it
    assert not w.flies
    t = _ticks(w, t, 2.4, True, 0.3)
    t = _ticks(w, t, 2.45, False)  # a gap restarts the re-join clock
    t = _ticks(w, t, 2.9, True, 0.3)
    assert not w.flies
    _ticks(w, t, 3.0, True, 0.3)
    assert w.flies


def test_a_bad_bound_is_refused():
    with pytest.raises(ValueError, match="max_disagreement_m"):
        EstimateWatch(0.0)


# ------------------------------------------------------------------ FollowerCore
def _plan(sc, t_s: float) -> tuple[float, ...]:
    return tuple(LeaderTrajectory.from_config(sc.leader).stacked(t_s).ravel())


def _fly(core, sc, t0: float, t1: float, at=(0.0, 0.0), offset=0.0) -> None:
    """Ticks from t0 to t1: neighbours 2 and 4 broadcast (from position ``at``) the plan's
    leader state plus ``offset`` metres in x, stamped one period ahead as the field does."""
    t = t0
    while t < t1 - 1e-9:
        now = int(round(t * US))
        for j in (2, 4):
            est = list(_plan(sc, t + H))
            est[0] += offset
            core.on_estimate(Estimate(j, j - 1, 0, now + int(H * US), at, (0.0, 0.0),
                                      tuple(est)), now)
        core.tick(now, (0.0, 0.0), (0.0, 0.0))
        t += H


def _core(pentagon) -> FollowerCore:
    core = FollowerCore(pentagon, 3, H, safety=False)  # slot 3: neighbours 2, 4; b_3 = 0
    p, v, u = LeaderTrajectory.from_config(pentagon.leader).state(0.0)
    core.on_leader(LeaderState(0, 0, True, tuple(p), tuple(v), tuple(u)), 0)
    core.est = np.array(_plan(pentagon, 0.0)).reshape(3, 2)
    return core


def test_a_follower_whose_neighbours_left_its_range_holds_and_rejoins_through_them(pentagon):
    """Neighbours beyond R (2 m) are dropped: eq. (2) starves, the follower holds after 1 s;
    held, it uses their samples anyway, re-initialises from them and re-joins 0.5 s later
    with an estimate on the leader's."""
    core = _core(pentagon)
    _fly(core, pentagon, 0.0, 0.5)
    assert core.watch.flies and core.faults["out_of_range"] == 0
    # the last sample from within R is used until it is 50 ms old, at 0.55 s
    _fly(core, pentagon, 0.5, 1.53, at=(5.0, 0.0))
    assert core.watch.flies and core.faults["out_of_range"] > 0
    _fly(core, pentagon, 1.53, 1.57, at=(5.0, 0.0))
    assert not core.watch.flies
    assert [k for k, _ in core.watch.take_events()] == [EventKind.ESTIMATE_HOLD]
    _fly(core, pentagon, 1.57, 2.1, at=(5.0, 0.0))
    assert core.faults["estimate_reinit"] == 1
    assert core.watch.flies
    assert [k for k, _ in core.watch.take_events()] == [EventKind.ESTIMATE_REJOIN]
    err = np.linalg.norm(core.est[0] - np.array(_plan(pentagon, 2.1 + H)[:2]))
    assert err < 0.01, err
    assert core.hears(int(2.1 * US)) == ()  # range still rules what the protocol may assume


def test_an_estimate_far_from_every_neighbour_s_holds_and_is_reinitialised(pentagon):
    core = _core(pentagon)
    _fly(core, pentagon, 0.0, 0.3)
    _fly(core, pentagon, 0.3, 0.7, offset=3.0)  # both neighbours say: 3 m further on x
    assert not core.watch.flies and core.watch.why == "implausible"
    _fly(core, pentagon, 0.7, 1.3, offset=3.0)
    assert core.watch.flies and core.faults["estimate_reinit"] == 1
    err = np.linalg.norm(core.est[0] - np.array(_plan(pentagon, 1.3 + H)[:2]) - [3.0, 0.0])
    assert err < 0.01, err
