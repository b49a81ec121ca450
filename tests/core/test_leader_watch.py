"""agent/leader_watch.py: when a follower holds for its leader (pure decisions)."""

from __future__ import annotations

from agent.leader_watch import LeaderWatch

EPOCH = 1_000_000_000  # the leader's wall time at our mission's t = 0 (us)


def _running(epoch: int = EPOCH) -> LeaderWatch:
    w = LeaderWatch()
    w.observe(False, 0)  # samples before the start do not fix the epoch
    assert not w.has_run
    w.observe(True, epoch)
    return w


def test_our_own_start_announcement_read_late_is_not_a_restart():
    w = _running()
    w.mission_start(EPOCH - 3_000)  # stamped just before our first running sample
    for k in range(100):  # the leader's wall clock drifting against its monotonic one
        w.observe(True, EPOCH + 20_000 * k)
    assert w.poll(5.0) is None and not w.restarted


def test_a_second_mission_start_is_a_restart_that_resume_cannot_undo():
    w = _running()
    w.token(True, 0.0)
    w.token(False, 10.0)
    w.token(True, 10.4)  # a new leader process, back within the loss timeout
    assert w.poll(10.5) is None
    w.mission_start(EPOCH + 12_000_000)  # its clock started 12 s after ours
    assert w.poll(10.7) == "leader_restarted"
    kinds = [k for k, _ in w.take_events()]
    assert kinds == ["leader_gone", "leader_back", "failsafe"]
    assert w.poll(11.0) is None  # latched: once
    assert "restart the followers" in w.refuse_resume()
    assert w.fired == "leader_restarted"


def test_a_leader_linked_follower_sees_the_restart_in_the_samples():
    # its 100 Hz stream brings the new leader's samples before the 5 Hz watch reads the
    # new mission_start: first not running, then a clock that started later
    w = _running()
    w.observe(False, EPOCH + 30_000_000)
    assert w.poll(1.0) == "leader_restarted"
    w = _running()
    w.observe(True, EPOCH + 30_000_000)
    assert w.poll(1.0) == "leader_restarted"


def test_a_mission_end_holds_and_is_not_a_fault():
    w = _running()
    w.mission_end()
    w.token(False, 30.0)  # the leader then exits: its token goes
    assert w.poll(30.1) == "mission_end"
    assert [k for k, _ in w.take_events()] == ["leader_gone", "mission_end"]
    assert w.poll(35.0) is None  # no leader_lost on top
    assert w.refuse_resume() == "the leader ended the mission"


def test_nothing_before_the_mission_and_resume_without_a_failsafe_is_free():
    w = LeaderWatch(loss_s=0.5)
    w.token(False, 0.0)
    w.mission_end()
    w.mission_start(EPOCH + 9_000_000)
    w.observe(False, 0)
    assert w.poll(60.0) is None and w.take_events() == []
    assert w.refuse_resume() == ""  # nothing fired: resume is the ground's business
