"""agent/mission_clock.py (when the leader's mission clock starts, what it publishes) and
agent/runtime/leader.py's zenoh lifetime, without zenoh."""

from __future__ import annotations

import numpy as np
import pytest

from agent.core.leader import LeaderTrajectory
from agent.mission_clock import MissionClock, leader_sample
from agent.runtime.leader import _LeaderIO
from gscommon.keys import Keys
from tests.runtime.fake_zenoh import FakeSession as _Session


def test_ready_waits_for_every_follower():
    c = MissionClock("ready", 3)
    c.token(1, True)
    c.token(2, True)
    assert not c.poll(1.0) and c.mission_t_s(1.0) is None
    c.token(4, True)  # not one of ours
    c.token(3, True)
    c.token(2, False)
    assert not c.poll(2.0)
    c.token(2, True)
    assert c.poll(3.0) and c.mission_t_s(4.5) == 1.5
    assert not c.poll(4.0)  # announced once
    c.token(1, False)
    assert c.mission_t_s(5.0) == 2.0  # a follower leaving later does not stop the clock


def test_start_command_none_and_duration():
    c = MissionClock("start", 5)
    c.command("pause", 1.0)
    assert not c.poll(1.0)
    c.command("start", 2.0)
    c.command("start", 3.0)  # the first one counts
    assert c.poll(2.5) and c.start_s == 2.0
    assert not c.finished(11.9, 10.0) and c.finished(12.0, 10.0) and not c.finished(99, None)
    n = MissionClock("none", 5)
    assert n.poll(7.0) and n.start_s == 7.0
    with pytest.raises(ValueError, match="wait"):
        MissionClock("later", 1)


def test_leader_sample_before_and_after_the_start():
    traj = LeaderTrajectory(np.array([1.0, 2.0]), np.array([0.5, 0.0]), np.zeros(2),
                            np.zeros(2), np.zeros(2))
    s = leader_sample(traj, 2, None, 42)
    assert (s.t_us, s.stamp_us, s.running, s.p, s.v) == (0, 42, False, (1.0, 2.0), (0.0, 0.0))
    s = leader_sample(traj, 2, 2.0, 43)
    assert s.running and s.t_us == 2_000_000 and s.p == pytest.approx((2.0, 2.0))
    assert s.v == pytest.approx((0.5, 0.0))


def test_a_declaration_failing_half_way_closes_the_leaders_session():
    full = _Session()
    with _LeaderIO(full, Keys("t"), "ready"):
        n = len(full.entities)
    assert n == 5 and full.closed and all(e.undeclared for e in full.entities)
    for k in range(n):
        ses = _Session(fail_at=k)
        with pytest.raises(RuntimeError):
            _LeaderIO(ses, Keys("t"), "ready")
        assert ses.closed and all(e.undeclared for e in ses.entities)


def test_the_auction_gate_waits_for_one_common_digest():
    c = MissionClock("ready", 3, auction_gate=True, auction_timeout_s=5.0)
    for a in (1, 2, 3):
        c.token(a, True)
    assert not c.poll(1.0)  # every vehicle ready, no digest yet
    c.digest(1, "a" * 16)
    c.digest(2, "a" * 16)
    c.digest(3, "")  # still running its auction
    assert not c.poll(2.0)
    c.digest(3, "b" * 16)  # another result: keeps the clock waiting
    assert not c.poll(3.0)
    c.digest(3, "a" * 16)
    c.digest(9, "c" * 16)  # not one of ours
    assert c.poll(3.5) and c.start_s == 3.5
    s = c.auction_summary()
    assert s == {"auction": "agreed", "auction_digest": "a" * 16,
                 "auction_followers_done": 3, "auction_wait_s": 2.5}


def test_the_auction_gate_times_out_and_says_so():
    c = MissionClock("ready", 2, auction_gate=True, auction_timeout_s=5.0)
    c.token(1, True)
    c.digest(1, "a" * 16)
    assert not c.poll(0.0)
    c.token(2, True)  # the bound counts from every token up
    assert not c.poll(1.0) and not c.poll(5.9)
    c.token(2, False)
    assert not c.poll(6.5)
    c.token(2, True)  # a token went: counted again from here
    assert not c.poll(7.0) and not c.poll(11.9)
    assert c.poll(12.0)
    assert c.auction_summary()["auction"] == "timeout"
    assert c.auction_summary()["auction_followers_done"] == 1
    s = MissionClock("start", 2, auction_gate=True)
    s.command("start", 1.0)
    assert s.poll(1.0) and s.auction == "overridden"
    assert MissionClock("ready", 2).auction_summary() == {}
    with pytest.raises(ValueError, match="auction_timeout_s"):
        MissionClock("ready", 2, auction_timeout_s=-1.0)


def test_the_leader_reads_each_followers_digest_from_its_own_key_only():
    from agent.core.auction_wire import AuctionMsg, encode_auction

    with _LeaderIO(_Session(), Keys("t"), "ready", auction=(3, 2)) as io:
        c = MissionClock("ready", 3, auction_gate=True)
        msg = AuctionMsg(1, 0, (0.0,) * 3, (-1,) * 3, (0.0, 0.0), digest="d" * 16)
        io.auction_rx.append(("gs/t/auction/2", encode_auction(msg)))
        io.auction_rx.append(("gs/t/auction/3", encode_auction(msg)))  # names agent 2
        io.auction_rx.append(("gs/t/auction/1", b"\xc1not msgpack"))
        io.feed(c, 0.0)
        assert c.digests == {2: "d" * 16} and io.auction_bad == 2
