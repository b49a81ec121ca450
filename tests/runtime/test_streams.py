"""agent/streams.py, agent/timing.py and agent/loop_stats.py: the follower's pure stream,
timing and statistics rules."""

from __future__ import annotations

import numpy as np
import pytest

from agent.loop_stats import LoopStats, percentile
from agent.offboard import OffboardState
from agent.streams import (
    CtlChanges,
    beacon_every,
    beacon_is_duplicate,
    ctl_changes,
    leader_unsubscribe_due,
    position_rate_hz,
    ready_token_wanted,
    wants_leader_stream,
)
from agent.timing import Pacer, field_swap_timers

S = OffboardState


def test_only_a_leader_linked_slot_needs_the_running_leader():
    assert wants_leader_stream(False, False, False)  # nothing seen yet
    assert wants_leader_stream(True, False, False)  # the start must be seen
    assert not wants_leader_stream(True, True, False)
    assert wants_leader_stream(True, True, True)


def test_a_former_control_neighbour_lingers_and_comes_back_without_a_declaration():
    assert ctl_changes((4, 2), {2: None, 5: None}, {}, 10.0, 2.0) == CtlChanges(
        declare=(4,), retire=(5,))
    # 5 lingers since t = 10: it is a neighbour again at 11, revived (not declared)
    assert ctl_changes((2, 5), {2: None, 4: None}, {5: 10.0}, 11.0, 2.0) == CtlChanges(
        revive=(5,), retire=(4,))
    assert ctl_changes((2,), {2: None}, {5: 10.0}, 11.99, 2.0) == CtlChanges()
    assert ctl_changes((2,), {2: None}, {5: 10.0, 4: 11.0}, 12.0, 2.0) == CtlChanges(
        expire=(5,))
    assert ctl_changes((), (), {}, 0.0) == CtlChanges()


def test_the_leader_stream_lingers_once_unwanted():
    assert not leader_unsubscribe_due(None, 100.0, 2.0)  # wanted
    assert not leader_unsubscribe_due(5.0, 6.99, 2.0)
    assert leader_unsubscribe_due(5.0, 7.0, 2.0)


def test_a_beacon_is_skipped_only_while_ctl_delivers():
    assert beacon_is_duplicate(3, {3}, 1_000, 21_000, 10_000)
    assert not beacon_is_duplicate(3, {3}, 1_000, 21_001, 10_000)  # ctl/3 fell silent
    assert not beacon_is_duplicate(3, {4}, 1_000, 2_000, 10_000)  # not a control neighbour
    assert not beacon_is_duplicate(3, {3}, None, 2_000, 10_000)  # nothing from ctl/3 yet
    assert not beacon_is_duplicate(None, {3}, 1_000, 2_000, 10_000)  # unreadable key


def test_the_ready_token_follows_offboard():
    assert ready_token_wanted(S.OFFBOARD, False)
    for s in (S.LOST_OFFBOARD, S.LINK_LOST, S.FAILED):
        assert not ready_token_wanted(s, True)
    for s in (S.STREAMING, S.ARMING, S.REQUEST_OFFBOARD, S.STOPPING):
        assert ready_token_wanted(s, True) and not ready_token_wanted(s, False)


def test_rates():
    assert position_rate_hz(100.0) == 100.0 and position_rate_hz(20.0) == 50.0
    assert beacon_every(100.0, 20.0) == 5 and beacon_every(10.0, 20.0) == 1


def test_field_swap_timers():
    t = field_swap_timers(100.0, 5)
    assert t.stale_after_s == pytest.approx(0.25)
    assert (t.vote_timeout_s, t.lock_ttl_s) == (0.25, 0.6)
    assert field_swap_timers(100.0, 1).stale_after_s == 0.05  # never under 50 ms


def test_the_pacer_keeps_phase_and_rephases_after_a_long_stall():
    p = Pacer(0.01, 100.0)
    assert p.late_s(100.003) == pytest.approx(0.003) and p.late_s(99.0) == 0.0
    assert p.advance(100.004) == pytest.approx(100.01)  # on the grid, not now + h
    assert p.advance(100.05) == pytest.approx(100.02)  # behind by < 10 periods: catch up
    assert p.advance(100.5) == 100.5 and p.rephased == 1  # far behind: no burst


def test_percentile_is_numpys_linear():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 200):
        xs = sorted(rng.normal(size=n).tolist())
        for q in (0, 50, 99, 100):
            assert percentile(xs, q) == pytest.approx(float(np.percentile(xs, q)))


def test_loop_stats_report_rates_over_the_last_second():
    st = LoopStats(wall_s=0.0, cpu_s=0.0)
    r = st.report(0.1, 0.01)
    assert r.loop_hz == 0.0 and r.lat_p50_ms == -1.0  # nothing yet
    for k in range(200):  # 100 Hz for 2 s, an estimate every other tick, 3 ms late
        st.tick(3.0)
        if k % 2 == 0:
            st.estimate(7.0)
        if k % 10 == 9:
            r = st.report(0.1 + (k + 1) * 0.01, 0.0)
    assert r.loop_hz == pytest.approx(100.0, rel=0.02)
    assert r.rx_per_s == pytest.approx(50.0, rel=0.05)
    assert (r.late_p50_ms, r.lat_p99_ms) == (3.0, 7.0)
    assert r.cpu_pct == 0.0
