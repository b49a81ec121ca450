"""``goalswap command``: the pure ack tally, and the whole exchange against fake agents on a
loopback zenoh router (in-process sessions)."""

from __future__ import annotations

import threading

import pytest

from agent.runtime.zsession import open_session
from ground.command import (
    AckTally,
    CommandError,
    main,
    membership_settled,
    new_seq,
    send_command,
)
from ground.launch.processes import free_tcp_port
from gscommon.keys import Keys
from gscommon.wire import Command, CommandAck, Event, LeaderState, decode, encode


def tally(cmd: str = "pause", expected=(1, 2, 3), target: int = 0, **kw) -> AckTally:
    return AckTally(cmd, 7, frozenset(expected), target, **kw)


def test_all_accepted_is_ok():
    t = tally()
    for a in (1, 2, 3):
        assert not t.done()
        t.on_ack(CommandAck(a, "pause", 7, True))
    assert t.done() and t.ok()
    assert t.report() == ["pause #7 to every agent: 3/3 accepted", "  agent 1: accepted",
                          "  agent 2: accepted", "  agent 3: accepted"]


def test_what_the_vehicles_did_is_reported_per_agent():
    """After a plant restart every vehicle is disarmed: resume fails on each (exit 1), it
    does not say '5/5 accepted'."""
    t = tally("resume", expected=(1, 2, 3))
    t.on_ack(CommandAck(1, "resume", 7, True, "offboard (re-armed)"))
    t.on_ack(CommandAck(2, "resume", 7, False, "failed: disarmed (resume --arm arms it and "
                                               "re-enters offboard)"))
    t.on_ack(CommandAck(3, "resume", 7, False, "the leader is gone"))
    assert t.done() and not t.ok()
    assert t.report() == [
        "resume #7 to every agent: 1/3 accepted, 1 failed, 1 refused",
        "  agent 1: accepted (offboard (re-armed))",
        "  agent 2: FAILED: disarmed (resume --arm arms it and re-enters offboard)",
        "  agent 3: REFUSED (the leader is gone)"]


def test_refused_silent_and_left_are_reported():
    t = tally(expected=(1, 2, 3, 4))
    t.on_ack(CommandAck(1, "pause", 7, True))
    t.on_ack(CommandAck(2, "pause", 7, False, "holding"))
    t.on_ack(CommandAck(2, "pause", 7, True))  # a repeat's second answer does not flip it
    t.on_left(4)
    t.on_left(1)  # answered before leaving: stays accepted
    assert t.pending == {3} and not t.done() and not t.ok()
    assert t.report() == [
        "pause #7 to every agent: 1/4 accepted, 1 refused, 1 no answer, 1 left",
        "  agent 1: accepted", "  agent 2: REFUSED (holding)", "  agent 3: no answer",
        "  agent 4: left the swarm before answering"]


def test_other_seqs_commands_and_latecomers_do_not_count():
    t = tally(expected=(1,))
    t.on_ack(CommandAck(1, "pause", 6, True))
    t.on_ack(CommandAck(1, "resume", 7, True))
    t.on_ack(CommandAck(9, "pause", 7, True))
    assert t.foreign == 2 and t.unexpected == {9: True} and t.pending == {1}
    assert "  agent 9: accepted (joined after the command was sent)" in t.report()


def test_nobody_alive_is_a_failure_except_for_the_leaders_start():
    t = tally(expected=())
    assert t.done() and not t.ok()
    assert "no agent alive" in t.report()[1]
    s = tally("start", expected=(), leader_was_running=False)
    assert not s.done()
    s.on_leader(False, mission_start=True)
    assert s.done() and s.ok()
    assert s.report()[-1] == "  leader: mission clock started (mission_start event)"


def test_start_needs_the_leader_running():
    t = tally("start", expected=(1,), leader_was_running=None)
    t.on_ack(CommandAck(1, "start", 7, True, "start is the leader's"))
    assert not t.done() and not t.ok()
    assert t.report()[-1] == "  leader: not heard (no leader/state) - mission not started"
    t.on_leader(True)
    assert t.ok()
    was = tally("start", expected=(), leader_was_running=True)
    was.on_leader(True)
    assert was.ok() and was.report()[-1] == "  leader: mission clock was already running"


def test_new_seq_is_wall_clock_microseconds():
    assert new_seq(1_700_000_000_123_456_789) == 1_700_000_000_123_456
    assert new_seq() > 1_700_000_000_000_000


def test_membership_settles_when_quiet_matched_and_someone_to_ask():
    # t0 = 10: the exchange started; the last token change at 10.2
    assert not membership_settled(10.4, 10.0, 10.2, True, 0, {1, 2})  # 0.2 s quiet
    assert membership_settled(10.5, 10.0, 10.2, True, 0, {1, 2})  # 0.3 s quiet
    assert not membership_settled(10.2, 10.0, 9.0, True, 0, {1})  # quiet, but only 0.2 s in
    assert not membership_settled(11.0, 10.0, 10.2, False, 0, {1})  # no subscriber on cmd
    assert not membership_settled(11.0, 10.0, 10.2, True, 0, set())  # nobody to ask
    assert membership_settled(11.0, 10.0, 10.0, True, 3, set())  # --target needs no view


# ---------------------------------------------------------------------- over zenoh


class FakeAgents:
    """Agents 1-4 on one client session: 1 accepts, 2 refuses, 3 never answers, 4 misses
    every broadcast and answers only a command addressed to it (a lost first delivery)."""

    def __init__(self, endpoint: str, keys: Keys) -> None:
        import zenoh

        self.s = open_session("client", [endpoint])
        self.tokens = [self.s.liveliness().declare_token(keys.alive(i)) for i in (1, 2, 3, 4)]
        self.sub = self.s.declare_subscriber(keys.cmd(), zenoh.handlers.RingChannel(64))
        self.pubs = {i: self.s.declare_publisher(keys.ack(i)) for i in (1, 2, 4)}
        self.leader = self.s.declare_publisher(keys.leader())
        self.ev = self.s.declare_publisher(keys.events("leader"))
        self.seen: list[Command] = []
        self.stop = threading.Event()
        self.started = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.stop.wait(0.01):
            self.leader.put(encode(LeaderState(0, 0, self.started, (0.0, 0.0), (0.0, 0.0),
                                               (0.0, 0.0))))
            while (smp := self.sub.try_recv()) is not None:
                c = decode(smp.payload.to_bytes())
                assert isinstance(c, Command)
                self.seen.append(c)
                if c.cmd == "start" and not self.started:
                    self.started = True
                    self.ev.put(encode(Event(0, 0, "mission_start", {"followers_ready": 4})))
                if c.target in (0, 1):
                    self.pubs[1].put(encode(CommandAck(1, c.cmd, c.seq, True)))
                if c.target in (0, 2):
                    self.pubs[2].put(encode(CommandAck(2, c.cmd, c.seq, False, "no vehicle")))
                if c.target == 4:
                    self.pubs[4].put(encode(CommandAck(4, c.cmd, c.seq, True)))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        for e in (*self.tokens, self.sub, *self.pubs.values(), self.leader, self.ev):
            e.undeclare()
        self.s.close()


@pytest.mark.integration
def test_send_command_against_fake_agents_on_a_router(capsys):
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    keys = Keys(f"cmd{port}")
    router = open_session("router", connect=[], listen=[ep])
    agents = FakeAgents(ep, keys)
    ground = open_session("client", [ep])
    try:
        t = send_command(ground, keys, "pause", timeout_s=2.0, retry_s=0.4)
        assert t.expected == {1, 2, 3, 4}
        assert t.accepted == {1: "", 4: ""} and t.refused == {2: "no vehicle"}
        assert t.pending == {3} and not t.ok()
        # the repeats went to the silent ones only, with the same seq
        repeats = [c for c in agents.seen if c.target != 0]
        assert repeats and {c.target for c in repeats} <= {3, 4}
        assert {c.seq for c in agents.seen} == {t.seq}
        t2 = send_command(ground, keys, "start", target=1, timeout_s=2.0)
        assert t2.ok() and t2.leader_started and t2.expected == {1}
        assert main(["start", "--swarm", keys.root.split("/")[1], "--zenoh", ep,
                     "--target", "1", "--timeout", "2"]) == 0
        assert "leader: mission clock was already running" in capsys.readouterr().out
        assert main(["resume", "--swarm", keys.root.split("/")[1], "--zenoh", ep,
                     "--timeout", "1.5", "--retry", "0.3"]) == 1
        out = capsys.readouterr().out
        assert "agent 2: REFUSED (no vehicle)" in out and "agent 3: no answer" in out
        with pytest.raises(CommandError, match="nobody subscribes"):
            send_command(ground, Keys("nobody"), "hold", timeout_s=0.5)
    finally:
        ground.close()
        agents.close()
        router.close()


@pytest.mark.parametrize("argv", [["hold", "--timeout", "inf"], ["hold", "--retry", "nan"],
                                  ["hold", "--target", "-1"], ["hold", "--swarm", "a/b"],
                                  ["resume", "--timeout", "0"]])
def test_bad_options_are_one_line_errors_before_any_session(argv, capsys):
    from ground.command import main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("goalswap command: error: argument --"), err


@pytest.mark.parametrize("argv", [["--interval", "inf"], ["--collect", "0"],
                                  ["--swarm", "x y"]])
def test_monitor_bad_options_are_one_line_errors(argv, capsys):
    from ground.monitor.cli import main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "goalswap monitor: error: argument --" in err[0], err
