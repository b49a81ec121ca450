"""agent.runtime.swapper.SwapAdapter: the instant short cut and the rate-limited feed agree
with the state machine run on full views."""

from __future__ import annotations

import copy

import numpy as np

from agent.core.swap_protocol import Event, Send
from agent.core.swap_types import SwapTimers
from agent.follower import FollowerCore
from agent.runtime.swapper import SwapAdapter
from gscommon.wire import Estimate

US = 1_000_000


def _adapter(sc, agent_id: int, feed_period_s: float = 1.0) -> SwapAdapter:
    core = FollowerCore(sc, agent_id, 0.01)
    core.est = np.zeros((3, sc.dim))
    return SwapAdapter(core, lambda *a: None, lambda *a, **k: None,
                       SwapTimers(stale_after_s=0.125), feed_period_s=feed_period_s)


def test_no_from_may_initiate_means_the_instant_would_not_initiate(pentagon):
    rng = np.random.default_rng(8)
    n, d = pentagon.n_agents, pentagon.dim
    seen = {"no": 0, "initiated": 0, "moves": 0}
    for trial in range(300):
        me = int(rng.integers(1, n + 1))
        ad = _adapter(pentagon, me)
        now = 10 * US
        spread = [0.05, 0.5, 2.0][trial % 3]
        for j in range(1, n + 1):
            if j == me or rng.random() < 0.2:
                continue
            hears = tuple(a for a in range(1, n + 1) if a != j and rng.random() < 0.8)
            pos = tuple(float(x) for x in pentagon.goals[int(rng.integers(n))] * 0.3
                        + rng.normal(size=d) * spread * 0.1)
            msg = Estimate(j, j - 1, 0, now - int(rng.integers(0, 200_000)), pos,
                           tuple(float(x) for x in rng.normal(size=d) * spread * 0.1),
                           tuple(float(x) for x in rng.normal(size=3 * d) * spread * 0.05),
                           hears)
            if ad.core.on_estimate(msg, now):
                ad.on_estimate(now * 1e-6, msg)
        if trial % 4 == 3:  # an agent gone (liveliness): its slot is vacant, a move may follow
            gone = int(rng.choice([j for j in range(n) if j != me - 1]))
            ad.core.slots.set_present(gone, False)
        p = tuple(float(x) for x in rng.normal(size=d) * spread)
        v = tuple(float(x) for x in rng.normal(size=d) * spread * 0.1)
        t = now * 1e-6
        quick = ad.may_initiate(t, p, v)
        sm = copy.deepcopy(ad.sm)
        acts = sm.on_instant(t, ad.view(t, p, v))
        initiated = any(isinstance(a, Send | Event) for a in acts)
        assert quick or not initiated, trial
        seen["no"] += not quick
        seen["initiated"] += initiated
        seen["moves"] += any(isinstance(a, Event) and a.detail.startswith("move") for a in acts)
    assert seen["no"] > 30 and seen["initiated"] > 5 and seen["moves"] > 3, seen


def test_the_feed_reaches_the_machine_on_claim_changes_and_once_per_period(pentagon):
    ad = _adapter(pentagon, 1, feed_period_s=1.0)
    calls = []
    real = ad.sm.on_broadcast

    def spy(t, b):
        calls.append((t, b.agent, b.slot, b.epoch))
        return real(t, b)

    ad.sm.on_broadcast = spy  # type: ignore[method-assign]

    def est(t_s: float, epoch: int = 0, slot: int = 1) -> None:
        msg = Estimate(2, slot, epoch, int(t_s * US), (0.1, 0.0), (0.0, 0.0), (0.0,) * 6, (1,))
        ad.on_estimate(t_s, msg)

    for k in range(100):  # 1 s of control-rate copies of one claim
        est(10.0 + k * 0.01)
    assert len(calls) == 1
    est(11.005)  # a second later: the safety period
    assert len(calls) == 2
    est(11.015, epoch=3, slot=2)  # a new claim: at once
    assert calls[-1][2:] == (2, 3) and len(calls) == 3
    ad.core.slots.move(3, 1)  # our own claim changed (a swap): the next copy goes through
    est(11.025, epoch=3, slot=2)
    assert len(calls) == 4


def test_a_joining_agent_keeps_estimates_for_its_view_but_reports_no_conflict(pentagon):
    """Restarted agent 3 hears agent 2 claim its start slot 3 at epoch 3: while it joins
    (feed=False) that is no conflict (it holds nothing yet); the estimate still
    counts for its next view."""
    events: list[str] = []
    core = FollowerCore(pentagon, 3, 0.01)
    core.est = np.zeros((3, pentagon.dim))
    ad = SwapAdapter(core, lambda *a: None, lambda kind, **k: events.append(kind),
                     SwapTimers(stale_after_s=0.125), feed_period_s=1.0)
    now = 10 * US
    msg = Estimate(2, 2, 3, now, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6, (3,))
    assert core.on_estimate(msg, now)
    ad.on_estimate(now * 1e-6, msg, feed=False)
    assert events == [] and [b.agent for b in ad.view(now * 1e-6, (0.0, 0.0),
                                                       (0.0, 0.0)).neighbours] == [1]
    ad.on_estimate(now * 1e-6, Estimate(2, 2, 3, now + 1, (0.0, 0.0), (0.0, 0.0),
                                        (0.0,) * 6, (3,)))
    assert events == ["swap_conflict"]


def _prepare_from_1(t_s: float, to: int = 2):
    from agent.core.swap_messages import Prepare, TxnId
    return Prepare(TxnId(0, 7), t_s, to - 1, 0, 0, to - 1, 0, (), (0.0, 0.0), (0.0, 0.0),
                   (0.0,) * 6, (to - 1,), 1.0, 0.5)


def test_a_future_stamped_prepare_or_one_speaking_for_another_agent_is_dropped(pentagon):
    """Issue 11: a PREPARE stamped beyond two control periods + 20 ms in our future never
    reaches the machine (it would pass the vote's age check for as long as the forger
    likes): counted ``future``; a protocol message whose own sender is not the Swap's
    (bound to the key by the inbox) is counted ``sender_mismatch`` and reported once per
    second. A PREPARE stamped now reaches the machine (it is answered)."""
    from gscommon.wire import Swap
    sent: list[tuple[int, object]] = []
    events: list[tuple[str, dict]] = []
    core = FollowerCore(pentagon, 2, 0.01)
    core.est = np.zeros((3, pentagon.dim))
    ad = SwapAdapter(core, lambda d, m, r: sent.append((d, m)),
                     lambda kind, **k: events.append((kind, k)), SwapTimers())
    t = 100.0
    view = ad.view(t, (0.0, 0.0), (0.0, 0.0))
    future = _prepare_from_1(t + 0.041)  # 2 x 10 ms + 20 ms is the limit
    ad.on_swap(t, Swap(1, 2, future.to_dict()), view)
    assert sent == [] and core.faults == {"future": 1}
    ad.on_swap(t, Swap(3, 2, _prepare_from_1(t).to_dict()), view)  # 3 speaking for 1
    ad.on_swap(t + 0.5, Swap(3, 2, _prepare_from_1(t).to_dict()), view)
    assert sent == [] and core.faults["sender_mismatch"] == 2
    assert [k for k, _ in events] == ["fault"] and events[0][1]["what"] == "sender mismatch"
    ad.on_swap(t, Swap(1, 2, _prepare_from_1(t + 0.039).to_dict()), view)
    assert [d for d, _ in sent] == [1]  # answered (a vote to 1)
