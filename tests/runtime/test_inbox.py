"""agent/runtime/inbox.py: the follower's rings drained and decoded, with what the network
may send — garbage, the wrong kind, messages for someone else — counted, never raised."""

from __future__ import annotations

from collections import Counter, deque
from types import SimpleNamespace

from agent.follower import NeighbourSample
from agent.leader_watch import LeaderWatch
from agent.runtime.inbox import Inbox
from gscommon.keys import Keys
from gscommon.wire import Command, Estimate, Event, LeaderState, Swap, Telemetry, encode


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
                cells=SimpleNamespace(subs={}), keys=Keys("t"))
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


def _tel(agent: int) -> bytes:
    return encode(Telemetry(agent, 1, agent - 1, 0, 0.0, 0.0, 0.0, -1.0, (), 100.0, 0.1, 0.2,
                            1.0, "OFFBOARD armed", True))


def test_a_message_speaking_for_another_agent_is_dropped_counted_and_reported_once():
    """Sender binding (gscommon/binding.py): the key names the sender; a payload that
    names another is dropped, counted in the faults, and reported at most once per key per
    second; the genuine ones on the same rings pass."""
    c: Counter[str] = Counter()
    faults: Counter[str] = Counter()
    reports: list[tuple[str, str]] = []
    t = [100.0]
    forged_est = [("gs/t/est/0_0/4", _est(2, 7)) for _ in range(3)]
    io = _io(cells=SimpleNamespace(subs={(0, 0): _Ring(("gs/t/est/0_0/3", _est(3)),
                                                        *forged_est)}),
             ctl_subs={4: _Ring(("gs/t/ctl/4", _est(5, 8)), ("gs/t/ctl/4", _est(4, 9)))},
             swap_sub=_Ring(("gs/t/swap/1/2", encode(Swap(2, 1, {}))),
                            ("gs/t/swap/1/2", encode(Swap(3, 1, {}))),  # 3 speaking as 2
                            ("gs/t/swap/1/3", encode(Swap(3, 2, {})))),  # not for us
             tel_sub=_Ring(("gs/t/telemetry/2", _tel(2)), ("gs/t/telemetry/2", _tel(5))),
             leader_ev_sub=_Ring(("gs/t/events/leader",
                                  encode(Event(3, 1_000_000, "mission_start", {})))))
    inbox = Inbox(io, 1, c, faults=faults, report=lambda k, w: reports.append((k, w)),  # type: ignore[arg-type]
                  clock_s=lambda: t[0])
    got = [(e.agent, e.t_us) for e in inbox.estimates(1_000, {}, 10)]
    assert got == [(3, 5), (4, 9)]
    assert [(m.src, m.dst) for m in inbox.swaps()] == [(2, 1)]
    assert [m.agent for m in inbox.telemetry()] == [2]
    w = LeaderWatch(1.0)
    inbox.feed_leader_watch(w, None, 0.0)
    assert w.epoch_us is None  # a follower's "mission_start" on events/leader: not believed
    assert faults == Counter(sender_mismatch=8)
    # one report per key per second: est/0_0/4 three times -> once
    assert [k for k, _ in reports] == ["gs/t/est/0_0/4", "gs/t/ctl/4", "gs/t/swap/1/2",
                                       "gs/t/swap/1/3", "gs/t/telemetry/2",
                                       "gs/t/events/leader"]
    assert "claims agent 2 on the key of agent 4" in reports[0][1]
    io.cells.subs[(0, 0)] = _Ring(*forged_est)
    list(inbox.estimates(2_000, {}, 10))
    assert len(reports) == 6  # same key within the second: counted, not reported
    t[0] += 1.0
    io.cells.subs[(0, 0)] = _Ring(*forged_est)
    list(inbox.estimates(3_000, {}, 10))
    assert len(reports) == 7 and faults["sender_mismatch"] == 14


def test_a_command_stamped_in_the_future_is_dropped():
    """A command's seq is the ground's wall clock (us): one from beyond COMMAND_AHEAD_US in
    our future is not acted on (it would poison the repeat rule of agent/hold.py)."""
    from gscommon.binding import COMMAND_AHEAD_US
    now = 1_700_000_000_000_000
    faults: Counter[str] = Counter()
    io = _io(cmd_sub=_Ring(("gs/t/cmd", encode(Command("land", now + COMMAND_AHEAD_US + 1))),
                           ("gs/t/cmd", encode(Command("hold", now + COMMAND_AHEAD_US))),
                           ("gs/t/cmd", encode(Command("pause", now - 5_000_000)))))
    got = [m.cmd for m in Inbox(io, 1, Counter(), faults=faults).commands(now)]  # type: ignore[arg-type]
    assert got == ["hold", "pause"] and faults == Counter(future=1)
