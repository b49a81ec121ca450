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


def _sending_adapter(sc, sent: list) -> SwapAdapter:
    core = FollowerCore(sc, 1, 0.01)
    core.est = np.zeros((3, sc.dim))
    return SwapAdapter(core, lambda d, m, r: sent.append((d, m.body["kind"])),
                       lambda *a, **k: None, SwapTimers(), retransmit_max_s=0.16)


def test_timer_retransmissions_back_off_but_first_sends_and_answers_never_wait(pentagon):
    """The machine re-offers an unacknowledged ABORT to two members every 20 ms for its
    0.6 s lock TTL (30 copies each): the field sends it after 0, 20, 60, 140, 300, 460 ms
    (gaps 20, 40, 80, 160, 160 ms: 6 copies each). A new message from the same tick goes
    out at once, and the same decision sent as an answer (to a QUERY) is never held."""
    from agent.core.swap_messages import Decision, TxnId
    sent: list[tuple[int, str]] = []
    ad = _sending_adapter(pentagon, sent)
    abort = Decision(TxnId(0, 3), False, 1, 0, 1, 0)
    t0 = 50.0
    ad._apply([Send(1, abort), Send(2, abort)], t0)  # the abort itself (from a vote)
    offers: list[float] = []

    def tick(t, view=None):
        offers.append(t)
        return [Send(1, abort), Send(2, abort)]

    ad.sm.on_tick = tick  # type: ignore[method-assign]
    times: list[float] = []
    for k in range(1, 31):  # the machine's retransmit_s = 20 ms, through the lock TTL
        n = len(sent)
        ad.on_tick(t0 + 0.02 * k, None, False)
        if len(sent) > n:
            times.append(round(0.02 * k, 3))
    assert len(offers) == 30
    assert times == [0.02, 0.06, 0.14, 0.3, 0.46]
    assert len(sent) == 2 * 6 and ad.backoff is not None and ad.backoff.held == 2 * 25
    new = Decision(TxnId(0, 4), False, 1, 0, 1, 0)
    ad.sm.on_tick = lambda t, view=None: [Send(1, abort), Send(1, new)]  # type: ignore
    n = len(sent)
    ad.on_tick(t0 + 0.61, None, False)  # 150 ms after the last copy: only the new one
    assert len(sent) == n + 1
    ad._apply([Send(1, abort)], t0 + 0.62)  # an answer (on_swap's path): at once
    assert len(sent) == n + 2


def test_without_backoff_every_offer_goes_out(pentagon):
    """retransmit_max_s None (the default, as the lockstep sim runs): the machine's timer
    alone paces the repeats."""
    from agent.core.swap_messages import Query, TxnId
    sent: list[tuple[int, str]] = []
    core = FollowerCore(pentagon, 1, 0.01)
    core.est = np.zeros((3, pentagon.dim))
    ad = SwapAdapter(core, lambda d, m, r: sent.append((d, m.body["kind"])),
                     lambda *a, **k: None, SwapTimers())
    ad.sm.on_tick = lambda t, view=None: [Send(2, Query(TxnId(2, 1), 0))]  # type: ignore
    for k in range(10):
        ad.on_tick(1.0 + 0.05 * k, None, False)
    assert ad.backoff is None and sent == [(3, "query")] * 10


def test_sends_go_out_before_the_events_that_report_them_but_after_the_initiation(pentagon):
    """A commit's decisions leave before its slot_change / swap events are logged and
    published; the swap_initiate event (the benches' start stamp) still comes first."""
    from agent.core.swap_messages import Query, TxnId
    from agent.core.swap_types import SlotChange
    order: list[str] = []
    core = FollowerCore(pentagon, 1, 0.01)
    ad = SwapAdapter(core, lambda d, m, r: order.append("send"),
                     lambda kind, **k: order.append(str(kind)), SwapTimers())
    txn = TxnId(0, 1)
    ad._apply([Event(1.0, "initiate", txn, "with 2"), SlotChange(1.0, txn, 0, 1, 1),
               Send(1, Query(txn, 0)), Event(1.0, "abort", txn, "x"),
               Send(2, Query(txn, 0))], 1.0)
    assert order == ["swap_initiate", "send", "send", "slot_change", "swap_abort"]


def test_the_partner_gets_its_prepare_and_commit_before_the_members(pentagon):
    """The machine orders a step's sends by agent index; the partner's copy (the one commit
    latency waits for) goes first, the members' after in the machine's order, and every
    copy carries the same body."""
    from agent.core.swap_messages import Decision, Member, Prepare, TxnId
    sent: list[tuple[int, dict]] = []
    core = FollowerCore(pentagon, 2, 0.01)
    ad = SwapAdapter(core, lambda d, m, r: sent.append((d, m.body)), lambda *a, **k: None,
                     SwapTimers())
    txn = TxnId(1, 1)
    members = (Member(0, 0, 0), Member(2, 2, 0), Member(3, 3, 0))
    prep = Prepare(txn, 1.0, 4, 1, 0, 4, 0, members, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6,
                   (0, 2, 3, 4), 1.0, 0.5)
    ad._apply([Send(d, prep) for d in (0, 2, 3, 4)], 1.0)
    dec = Decision(txn, True, 4, 1, 4, 1)
    ad._apply([Send(d, dec) for d in (0, 2, 3, 4)], 1.1)
    assert [d for d, _ in sent] == [5, 1, 3, 4, 5, 1, 3, 4]
    assert all(b == prep.to_dict() for _, b in sent[:4])
    assert all(b == dec.to_dict() for _, b in sent[4:])


def test_only_a_prepare_builds_the_view_and_the_vote_is_the_same(pentagon):
    """A view converts every fresh neighbour's estimate: on_swap builds it (through the
    callable it is given) for a PREPARE only, and the vote is the one a ready-built view
    gives; a decision for a transaction this agent never saw builds none."""
    from agent.core.swap_messages import Decision, TxnId
    from gscommon.wire import Swap

    def run(lazy: bool) -> tuple[list, int]:
        sent: list = []
        built = [0]
        core = FollowerCore(pentagon, 2, 0.01)
        core.est = np.zeros((3, pentagon.dim))
        ad = SwapAdapter(core, lambda d, m, r: sent.append((d, m.body)), lambda *a, **k: None,
                         SwapTimers())

        def view():
            built[0] += 1
            return ad.view(100.0, (0.0, 0.0), (0.0, 0.0))
        dec = Decision(TxnId(3, 1), False, 1, 3, 1, 0)
        ad.on_swap(100.0, Swap(4, 2, dec.to_dict()), view if lazy else view())
        ad.on_swap(100.0, Swap(1, 2, _prepare_from_1(100.0).to_dict()),
                   view if lazy else view())
        return sent, built[0]
    lazy_sent, lazy_built = run(True)
    assert lazy_built == 1 and [b["kind"] for _, b in lazy_sent] == ["ack", "vote"]
    assert lazy_sent == run(False)[0]


def test_every_estimate_tells_the_machine_who_is_heard_fed_or_not(pentagon):
    """Agent 2's vehicle cannot fly (marked absent) but it keeps broadcasting, claiming slot
    3 above agent 3: the feed passes one copy a second, yet the machine hears every copy, so
    agent 2 never looks silent and holds nothing back; after a real silence (a partition)
    its next estimate makes it *returning*, and a PREPARE naming agent 3 in slot 3 is
    refused (docs/swap-protocol.md, "Partitions and Assumption 6")."""
    from agent.core.swap_messages import Member, Prepare, TxnId, Vote
    ad = _adapter(pentagon, 1, feed_period_s=1.0)

    def est(t_s: float) -> None:
        ad.on_estimate(t_s, Estimate(2, 2, 3, int(t_s * US), (0.1, 0.0), (0.0, 0.0),
                                     (0.0,) * 6, (1,)))

    est(9.995)
    ad.core.slots.set_present(1, False)  # its ready token went

    def holder(t_s: float, seq: int):
        pr = Prepare(TxnId(4, seq), t_s, 0, 4, 0, 0, 0, (Member(2, 2, 0),), (0.0, 0.0),
                     (0.0, 0.0), (0.0,) * 6, (0, 2), 1.0, 0.5)
        out = ad.sm.on_message(t_s, pr, ad.view(t_s, (0.0, 0.0), (0.0, 0.0)))
        return next(a.msg for a in out if isinstance(a, Send) and isinstance(a.msg, Vote)).holder

    for k in range(200):  # 2 s of 100 Hz copies of one claim, absent all along
        est(10.0 + k * 0.01)
    assert holder(11.995, 1) is None
    est(14.0)  # after 2 s of silence
    assert holder(14.005, 2) == (1, 2, 3)
