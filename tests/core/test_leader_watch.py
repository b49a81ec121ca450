"""agent/leader_watch.py: when a follower holds for its leader (pure decisions)."""

from __future__ import annotations

from agent.leader_watch import LeaderWatch

EPOCH = 1_000_000_000  # the leader's wall time at our mission's t = 0 (us)


def test_our_own_start_announcement_read_late_is_not_a_restart():
    w = LeaderWatch()
    w.mission_start(EPOCH - 3_000, None)  # read before our first running sample
    w.mission_start(EPOCH - 3_000, EPOCH)  # ... or up to ~0.2 s after it
    assert w.poll(5.0, True) is None and not w.restarted


def test_a_second_mission_start_is_a_restart_that_resume_cannot_undo():
    w = LeaderWatch()
    w.token(True, 0.0, True)
    w.token(False, 10.0, True)
    w.token(True, 10.4, True)  # a new leader process, back within the loss timeout
    assert w.poll(10.5, True) is None
    w.mission_start(EPOCH + 12_000_000, EPOCH)  # its clock started 12 s after ours
    assert w.poll(10.7, True) == "leader_restarted"
    kinds = [k for k, _ in w.take_events()]
    assert kinds == ["leader_gone", "leader_back", "failsafe"]
    assert w.poll(11.0, True) is None  # latched: once
    assert "restart the followers" in w.refuse_resume()
    assert w.fired == "leader_restarted"


def test_a_mission_end_holds_and_is_not_a_fault():
    w = LeaderWatch()
    w.mission_end(True)
    w.token(False, 30.0, True)  # the leader then exits: its token goes
    assert w.poll(30.1, True) == "mission_end"
    assert [k for k, _ in w.take_events()] == ["leader_gone", "mission_end"]
    assert w.poll(35.0, True) is None  # no leader_lost on top
    assert w.refuse_resume() == "the leader ended the mission"


def test_nothing_before_the_mission_and_resume_without_a_failsafe_is_free():
    w = LeaderWatch(loss_s=0.5)
    w.token(False, 0.0, False)
    w.mission_end(False)
    w.mission_start(EPOCH + 9_000_000, None)
    assert w.poll(60.0, False) is None and w.take_events() == []
    assert w.refuse_resume() == ""  # nothing fired: resume is the ground's business
    # the leader never came up and our mission never ran: still nothing to hold for
    assert w.poll(61.0, False) is None
