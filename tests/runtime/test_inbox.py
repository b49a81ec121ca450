"""agent/runtime/inbox.py: the follower's rings drained and decoded, with what the network
may send — garbage, the wrong kind, messages for someone else — counted, never raised."""

from __future__ import annotations

from collections import Counter, deque
from types import SimpleNamespace

from agent.follower import NeighbourSample
from agent.leader_watch import LeaderWatch
from agent.runtime.inbox import Inbox
from gscommon.wire import Command, Estimate, Event, LeaderState, Swap, encode


class _Ring:
    def __init__(self, *items: tuple[str, bytes]) -> None:
        self.q = deque(SimpleNamespace(key_expr=k, payload=SimpleNamespace(to_bytes=lambda b=b: b))
                       for k, b in items)

    def try_recv(self) -> SimpleNamespace | None:
        return self.q.popleft() if self.q else None


def _est(agent: int, t_us: int = 5) -> bytes:
    return encode(Estimate(agent, agent - 1, 0, t_us, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6))


def _io(**rings: _Ring) -> SimpleNamespace:
    base = dict(membership=deque(), readiness=deque(), tel_sub=None, leader_liv=deque(),
                leader_sub=None, ctl_subs={},
                leader_ev_sub=_Ring(), swap_sub=_Ring(), cmd_sub=_Ring(),
                cells=SimpleNamespace(subs={}))
    base.update(rings)
    return SimpleNamespace(**base)


def test_garbage_and_wrong_kinds_are_counted_and_dropped():
    c: Counter[str] = Counter()
    leader = LeaderState(1, 2, True, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    io = _io(leader_sub=_Ring(("k", b"\xc1garbage"), ("k", encode(leader)), ("k", _est(2))),
             swap_sub=_Ring(("k", encode(Swap(2, 1, {}))), ("k", encode(Swap(2, 3, {}))),
                            ("k", _est(2))),
             cmd_sub=_Ring(("k", encode(Command("hold", 1, 0))),
                           ("k", encode(Command("land", 2, 7))),
                           ("k", encode(Command("pause", 3, 1))), ("k", b"")))
    inbox = Inbox(io, 1, c)  # type: ignore[arg-type]
    assert list(inbox.leader_states()) == [leader]
    assert [s.dst for s in inbox.swaps()] == [1]  # ours only
    assert [m.cmd for m in inbox.commands()] == ["hold", "pause"]  # for all, or for us
    assert c == Counter(decode_error=2, wrong_kind=3)


def test_tokens_give_both_kinds_of_other_agents_in_order():
    io = _io(membership=deque([(2, True), (1, False), (3, False)]),
             readiness=deque([(3, True), (1, True), (2, False)]))
    assert list(Inbox(io, 1, Counter()).tokens()) == [  # type: ignore[arg-type]
        ("alive", 2, True), ("alive", 3, False), ("ready", 3, True), ("ready", 2, False)]


def test_a_control_neighbours_beacon_is_skipped_while_its_ctl_delivers():
    c: Counter[str] = Counter()
    beacons = _Ring(("gs/t/est/0_0/2", _est(2)), ("gs/t/est/0_0/3", _est(3)),
                    ("gs/t/est/0_0/4", _est(4)))
    io = _io(cells=SimpleNamespace(subs={(0, 0): beacons}),
             ctl_subs={2: _Ring(("gs/t/ctl/2", _est(2, 9))), 4: _Ring()})
    latest = {2: NeighbourSample(Estimate(2, 1, 0, 1, (0.0,) * 2, (0.0,) * 2, (0.0,) * 6), 990),
              4: NeighbourSample(Estimate(4, 3, 0, 1, (0.0,) * 2, (0.0,) * 2, (0.0,) * 6), 500)}
    got = [(e.agent, e.t_us) for e in Inbox(io, 1, c).estimates(1_000, latest, 10)]  # type: ignore[arg-type]
    # 2: ctl delivered 10 us ago, its beacon skipped; 3: not a control neighbour; 4: ctl silent
    assert got == [(3, 5), (4, 5), (2, 9)] and c == Counter(beacon_of_ctl_neighbour=1)


def test_the_leader_watch_gets_tokens_and_mission_events():
    io = _io(leader_liv=deque([True, False]),
             leader_ev_sub=_Ring(("k", encode(Event(0, 5_000_000, "mission_end", {}))),
                                 ("k", encode(Event(0, 1, "something_else", {})))))
    w = LeaderWatch(1.0)
    Inbox(io, 1, Counter()).feed_leader_watch(  # type: ignore[arg-type]
        w, LeaderState(1_000_000, 3_000_000, True, (0.0,), (0.0,), (0.0,)), 10.0)
    assert w.epoch_us == 2_000_000 and w.gone_at == 10.0 and w.ended
