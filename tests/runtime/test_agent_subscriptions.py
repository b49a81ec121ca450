"""agent.runtime.main.Agent's subscription decisions with a fake zenoh session and clock:
the leader stream only for a leader-linked slot once the mission runs (after lingering);
ctl/<id> for the control neighbours, a former one's lingering; what is declared before the
mission so that its first exchanges declare nothing."""

from __future__ import annotations

import argparse

import pytest

from agent.hold import Hold
from agent.offboard import OffboardState, VehicleStatus
from agent.runtime.endpoints import AgentEndpoints
from agent.runtime.main import Agent
from gscommon.kinds import HoldCommand, HoldReason
from gscommon.wire import LeaderState
from tests.runtime.fake_zenoh import FakeSession as _Session


def _args(**kw: object) -> argparse.Namespace:
    base = dict(rate_hz=None, stale_ms=50.0, on_exit="hold", swarm="t", beacon_hz=20.0,
                no_ga=False, no_safety=False, leader_loss_s=1.0, leader_loss_action="hold",
                mode="client")
    base.update(kw)
    return argparse.Namespace(**base)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _agent(sc, agent_id: int, clock: _Clock | None = None,
           **kw: object) -> tuple[Agent, _Session]:
    ag = Agent(sc, agent_id, _args(**kw))
    ses = _Session()
    ag.attach(AgentEndpoints(ses, ag.keys, agent_id, ag.grid, ag.counters,
                             clock=clock if clock is not None else _Clock()))
    ses.log.clear()
    for j in range(1, sc.n_agents + 1):  # every follower's alive and ready tokens are up
        for kind in ("alive", "ready"):
            if (change := ag.presence.token(kind, j, True)) is not None:
                ag.core.slots.set_present(j - 1, change[1])
    return ag, ses


def test_nobody_is_a_control_neighbour_before_its_tokens_come(pentagon):
    ag = Agent(pentagon, 1, _args())
    assert ag.core.neighbours() == ()  # no alive/ready token seen yet
    assert ag.presence.token("alive", 2, True) is None
    assert ag.presence.token("ready", 2, True) == (2, True)
    ag.core.slots.set_present(1, True)
    assert ag.core.neighbours() == (2,)


def test_a_declaration_failing_half_way_leaves_nothing_declared_and_the_session_closed(
        pentagon):
    ag = Agent(pentagon, 1, _args())
    full = _Session()
    with AgentEndpoints(full, ag.keys, 1, ag.grid):
        n = len(full.entities)
    assert n >= 10 and full.closed and all(e.undeclared for e in full.entities)
    for k in range(n):
        ses = _Session(fail_at=k)
        with pytest.raises(RuntimeError, match="failed"):
            AgentEndpoints(ses, ag.keys, 1, ag.grid)
        assert ses.closed, k
        assert len(ses.entities) == k and all(e.undeclared for e in ses.entities), k


def test_closing_undeclares_what_was_declared_while_flying(pentagon):
    ag, ses = _agent(pentagon, 1)
    with ag.io:
        ag.io.follow_neighbours((2, 5))
        ag.io.swap_pub(3, True)
        ag.io.set_ready(True)
    assert ses.closed and all(e.undeclared for e in ses.entities)


def _leader(running: bool) -> LeaderState:
    return LeaderState(1000 if running else 0, 5, running, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def _leader_log(ses: _Session) -> list[str]:
    return [e for e in ses.log if "leader/state" in e]


def test_only_a_leader_linked_slot_keeps_the_leader_stream(pentagon):
    clock = _Clock()
    ag, ses = _agent(pentagon, 2, clock)  # slot 2: not leader-linked in the pentagon
    ag._follow_streams()
    assert _leader_log(ses) == []  # no sample yet: keep listening
    ag.core.on_leader(_leader(False), 0)
    ag._follow_streams()
    assert _leader_log(ses) == []  # not running yet: the start must be seen
    ag.core.on_leader(_leader(True), 0)
    ag._follow_streams()
    clock.t += ag.io.leader_linger_s - 0.01
    ag._follow_streams()
    assert _leader_log(ses) == []  # lingers through the mission-start burst
    clock.t += 0.01
    ag._follow_streams()
    assert _leader_log(ses) == ["-gs/t/leader/state"] and ag.io.leader_sub is None
    ag.core.slots.move(0, 1)  # a swap into the leader-linked slot 1
    ag._follow_streams()
    assert _leader_log(ses)[-1] == "+gs/t/leader/state" and ag.io.leader_sub is not None
    ag._follow_streams()
    assert len(_leader_log(ses)) == 2
    assert ag.counters["leader_unsubscribe"] == ag.counters["leader_subscribe"] == 1


def test_a_leader_linked_agent_keeps_listening(pentagon):
    ag, ses = _agent(pentagon, 1)
    ag.core.on_leader(_leader(True), 0)
    ag._follow_streams()
    assert _leader_log(ses) == [] and ag.io.leader_sub is not None


def test_ctl_subscriptions_follow_the_control_neighbours(pentagon):
    clock = _Clock()
    ag, ses = _agent(pentagon, 1, clock)  # ring 1-2-3-4-5-1: neighbours 2 and 5
    ag._follow_streams()
    assert sorted(ses.log) == ["+gs/t/ctl/2", "+gs/t/ctl/5"]
    ses.log.clear()
    ag._follow_streams()
    assert ses.log == []
    ag.core.slots.move(2, 1)  # now in slot 3: neighbours are the occupants of slots 2 and 4
    ag._follow_streams()
    assert ses.log == ["+gs/t/ctl/4"]  # 5 lingers (not read, not followed)
    assert sorted(ag.io.ctl_subs) == [2, 4] and list(ag.io.ctl_lingering) == [5]
    clock.t += 1.0
    ag.core.slots.move(0, 2)  # back in slot 1 (a swap-back): 5 is revived, 4 lingers
    ag._follow_streams()
    assert ses.log == ["+gs/t/ctl/4"] and sorted(ag.io.ctl_subs) == [2, 5]
    clock.t += ag.io.ctl_linger_s - 0.01
    ag._follow_streams()
    assert ses.log == ["+gs/t/ctl/4"]
    clock.t += 0.01
    ag._follow_streams()
    assert ses.log == ["+gs/t/ctl/4", "-gs/t/ctl/4"]  # lingered long enough
    assert ag.counters["decl_ctl_pre"] == 3 and ag.counters["revive_ctl_pre"] == 1


def test_swap_publishers_exist_before_the_first_swap(pentagon):
    """Both swap/<id> publishers of a neighbour — BLOCK for the protocol, DROP for the
    acks — are declared when the neighbour is first heard, not at the first PREPARE or
    ack."""
    import zenoh

    from gscommon.wire import Estimate

    ag, ses = _agent(pentagon, 1)
    est = Estimate(3, 2, 0, 1_000, (0.1, 0.0), (0.0, 0.0), (0.0,) * 6)
    ag._on_estimate(est, 1_000)
    assert ses.log == [f"pub gs/t/swap/3/1 {zenoh.CongestionControl.BLOCK}",
                       f"pub gs/t/swap/3/1 {zenoh.CongestionControl.DROP}"]
    ag._on_estimate(est, 2_000)
    assert len(ses.log) == 2  # once
    ag._send_swap(3, est, reliable=True)  # (any message: the publisher is what is checked)
    ag._send_swap(3, est, reliable=False)
    assert ses.log[2:] == ["put gs/t/swap/3/1"] * 2
    assert ag.counters["decl_swap_pub_pre"] == 2


def test_a_repeated_command_is_acked_again_but_not_acted_on_twice(pentagon):
    from gscommon.wire import Command, CommandAck, decode

    ag, ses = _agent(pentagon, 1)
    sent: list[bytes] = []
    ag.io.ack_pub = type("P", (), {"put": lambda self, b: sent.append(b)})()  # type: ignore
    events: list[str] = []
    ag._event = lambda kind, **data: events.append(kind)  # type: ignore[method-assign]
    ag._on_command(Command("pause", 7))
    assert not ag.assignment_on and events == ["command"]
    ag.hold.assignment_on = True  # (as if resumed by other means): a repeat must not pause
    ag._on_command(Command("pause", 7))
    assert ag.assignment_on and events == ["command"]
    acks = [decode(b) for b in sent]
    assert [(a.cmd, a.seq, a.ok) for a in acks] == [("pause", 7, True)] * 2
    assert all(isinstance(a, CommandAck) for a in acks) and acks[1] == acks[0]
    ag._on_command(Command("pause", 8))  # a new command acts again
    assert not ag.assignment_on and events == ["command", "command"]


class _Link:
    def __init__(self) -> None:
        self.sent: list[str] = []

    def send_command(self, cmd: str) -> None:
        self.sent.append(cmd)


class _AckPub:
    def __init__(self) -> None:
        self.acks: list[tuple[str, bool, str]] = []

    def put(self, payload: bytes) -> None:
        from gscommon.wire import decode

        ack = decode(payload)
        self.acks.append((ack.cmd, ack.ok, ack.detail))  # type: ignore[union-attr]


def _failsafe_agent(sc, action: str = "hold") -> tuple[Agent, _Link, list[tuple[str, dict]]]:
    ag, _ = _agent(sc, 2)
    ag.hold.leader_loss_action = action
    link = _Link()
    ag.link = link  # type: ignore[assignment]
    ag.io.ack_pub = _AckPub()
    events: list[tuple[str, dict]] = []
    ag._event = lambda kind, **data: events.append((kind, data))  # type: ignore[method-assign]
    return ag, link, events


def test_leader_loss_mid_mission_holds_after_the_timeout(pentagon):
    ag, link, events = _failsafe_agent(pentagon)
    ag.core.on_leader(_leader(True), 0)
    ag.io.leader_liv.extend([True, False])  # history PUT, then the token disappears
    ag._watch_leader(10.0)
    assert [k for k, _ in events] == ["leader_gone"] and link.sent == []
    ag._watch_leader(10.9)
    assert link.sent == [] and not ag.holding  # within --leader-loss-s: keep flying
    ag._watch_leader(11.05)
    assert link.sent == ["hold"] and ag.holding
    assert ag.hold.hold == Hold(HoldCommand.HOLD, HoldReason.LEADER_LOST)
    assert events[-1] == ("failsafe", {"what": "leader_lost", "after_s": 1.05})
    ag._watch_leader(12.0)
    assert link.sent == ["hold"]  # once: the telemetry loop re-sends while OFFBOARD
    # a resume while the leader is still gone is refused (it would re-engage OFFBOARD and
    # the failsafe would take it out again: the vehicle flapping between modes)
    ag._on_command(_cmd("resume", 7))
    assert ag.holding and ag.io.ack_pub.acks[-1][1:] == (False, "the leader is gone "
                                                          "(no leader/alive token)")
    ag._watch_leader(12.2)
    assert link.sent == ["hold"]
    ag.io.leader_liv.append(True)  # the leader is back (same clock): resume re-engages
    ag._watch_leader(13.0)
    ag.sup.state, ag.sup.status = OffboardState.LOST_OFFBOARD, VehicleStatus(True, 4, 3)
    n_acks = len(ag.io.ack_pub.acks)
    ag._on_command(_cmd("resume", 8))
    assert not ag.holding and ag.hold.hold is None
    assert ag.sup.state is OffboardState.REQUEST_OFFBOARD
    assert len(ag.io.ack_pub.acks) == n_acks  # answered when the vehicle is in OFFBOARD
    ag.sup.heartbeat(13.1, VehicleStatus(True, 6, 0))
    ag._settle_command(13.1)
    assert ag.io.ack_pub.acks[-1] == ("resume", True, "offboard")
    ag._watch_leader(13.2)
    assert link.sent == ["hold"] and not ag.holding


def test_leader_back_within_the_timeout_or_loss_before_the_mission_does_nothing(pentagon):
    ag, link, events = _failsafe_agent(pentagon, "land")
    ag.io.leader_liv.append(False)  # not running yet: a leader that is not up is normal
    ag._watch_leader(0.0)
    ag._watch_leader(5.0)
    assert link.sent == [] and events == []
    ag.io.leader_liv.append(True)
    ag.core.on_leader(LeaderState(1000, 5, False, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), 0)
    ag.io.leader_liv.append(False)  # a leader sample, but not running: still before
    ag._watch_leader(6.0)
    ag._watch_leader(8.0)
    assert link.sent == []
    ag.io.leader_liv.append(True)
    ag.core.on_leader(_leader(True), 0)
    ag.io.leader_liv.append(False)
    ag._watch_leader(9.0)
    ag.io.leader_liv.append(True)  # a router hiccup: back after 0.5 s
    ag._watch_leader(9.5)
    ag._watch_leader(12.0)
    assert link.sent == [] and [k for k, _ in events] == ["leader_gone", "leader_back"]
    ag.hold.leader_loss_action = "none"
    ag.io.leader_liv.append(False)
    ag._watch_leader(13.0)
    ag._watch_leader(20.0)
    assert link.sent == [] and not ag.holding


def test_the_failsafe_commands_the_configured_action(pentagon):
    ag, link, _ = _failsafe_agent(pentagon, "land")
    ag.core.on_leader(_leader(True), 0)
    ag.io.leader_liv.append(False)
    ag._watch_leader(1.0)
    ag._watch_leader(2.5)
    # (what telemetry shows, hold_leader_lost, is asserted on a live swarm in
    # tests/integration/test_field_swarm.py)
    assert link.sent == ["land"]
    assert ag.hold.hold == Hold(HoldCommand.LAND, HoldReason.LEADER_LOST)


def _cmd(name: str, seq: int):
    from gscommon.wire import Command

    return Command(name, seq, 0)


def test_without_lingering_a_former_neighbour_goes_at_the_next_tick(pentagon):
    ag = Agent(pentagon, 1, _args())
    ses = _Session()
    ag.attach(AgentEndpoints(ses, ag.keys, 1, ag.grid, ag.counters, clock=_Clock(),
                             ctl_linger_s=0.0, leader_linger_s=0.0))
    ag.io.follow_neighbours((2, 5))
    ses.log.clear()
    ag.io.follow_neighbours((2, 4))
    ag.io.follow_neighbours((2, 4))
    assert ses.log == ["+gs/t/ctl/4", "-gs/t/ctl/5"] and not ag.io.ctl_lingering
    ag.io.follow_leader(False)
    assert ag.io.leader_sub is None and ses.log[-1] == "-gs/t/leader/state"
