"""agent.runtime.main.Agent's subscription decisions with a fake zenoh session: the leader
stream only for a leader-linked slot once the mission runs; ctl/<id> exactly for the
control neighbours."""

from __future__ import annotations

import argparse

from agent.runtime.main import Agent
from gscommon.wire import LeaderState


class _Sub:
    def __init__(self, log: list[str], key: str) -> None:
        self.log, self.key = log, key

    def undeclare(self) -> None:
        self.log.append(f"-{self.key}")


class _Session:
    def __init__(self) -> None:
        self.log: list[str] = []

    def declare_subscriber(self, key: str, handler: object) -> _Sub:
        self.log.append(f"+{key}")
        return _Sub(self.log, key)


def _agent(sc, agent_id: int) -> tuple[Agent, _Session]:
    args = argparse.Namespace(rate_hz=None, stale_ms=50.0, on_exit="hold", swarm="t",
                              beacon_hz=20.0, no_ga=False)
    ag = Agent(sc, agent_id, args)
    ses = _Session()
    ag.session = ses  # type: ignore[assignment]
    ag.leader_sub = ses.declare_subscriber(ag.keys.leader(), None)
    ses.log.clear()
    return ag, ses


def _leader(running: bool) -> LeaderState:
    return LeaderState(1000 if running else 0, 5, running, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def test_only_a_leader_linked_slot_keeps_the_leader_stream(pentagon):
    ag, ses = _agent(pentagon, 2)  # slot 2: not leader-linked in the pentagon
    ag._follow_leader()
    assert ses.log == []  # no sample yet: keep listening
    ag.core.on_leader(_leader(False), 0)
    ag._follow_leader()
    assert ses.log == []  # not running yet: the start must be seen
    ag.core.on_leader(_leader(True), 0)
    ag._follow_leader()
    assert ses.log == ["-gs/t/leader/state"] and ag.leader_sub is None
    ag.core.set_slot(0, 1)  # a swap into the leader-linked slot 1
    ag._follow_leader()
    assert ses.log[-1] == "+gs/t/leader/state" and ag.leader_sub is not None
    ag._follow_leader()
    assert len(ses.log) == 2


def test_a_leader_linked_agent_keeps_listening(pentagon):
    ag, ses = _agent(pentagon, 1)
    ag.core.on_leader(_leader(True), 0)
    ag._follow_leader()
    assert ses.log == [] and ag.leader_sub is not None


def test_ctl_subscriptions_follow_the_control_neighbours(pentagon):
    ag, ses = _agent(pentagon, 1)  # ring 1-2-3-4-5-1: neighbours 2 and 5
    ag._follow_neighbours()
    assert sorted(ses.log) == ["+gs/t/ctl/2", "+gs/t/ctl/5"]
    ses.log.clear()
    ag._follow_neighbours()
    assert ses.log == []
    ag.core.set_slot(2, 1)  # now in slot 3: neighbours are the occupants of slots 2 and 4
    ag._follow_neighbours()
    assert ses.log == ["+gs/t/ctl/4", "-gs/t/ctl/5"]  # new before old
