"""gscommon/binding.py: a payload's claimed sender against its key, the future-stamp rule,
and the per-sender report gate (pure)."""

from __future__ import annotations

import pytest

from gscommon.binding import FaultGate, is_future, max_ahead_us, sender_mismatch
from gscommon.keys import Keys
from gscommon.wire import CommandAck, Estimate, Event, LeaderState, Swap, Telemetry

K = Keys("s")
R = K.root


def _est(agent: int) -> Estimate:
    return Estimate(agent, 0, 0, 1, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6)


def _tel(agent: int) -> Telemetry:
    return Telemetry(agent, 1, 0, 0, 0.0, 0.0, 0.0, -1.0, (), 1.0, 0.0, 0.0, 0.0, "", True)


@pytest.mark.parametrize(("key", "msg"), [
    (K.est("0_1", 4), _est(4)), (K.ctl(4), _est(4)), (K.telemetry(4), _tel(4)),
    (K.events(4), Event(4, 1, "fault")), (K.events("leader"), Event(0, 1, "mission_start")),
    (K.events("plant"), Event(0, 1, "contact")), (K.ack(4), CommandAck(4, "hold", 1, True)),
    (K.swap(2, 5), Swap(5, 2, {})),
    # keys that bind no sender: the access control binds them to one role
    (K.leader(), LeaderState(1, 1, True, (0.0,), (0.0,), (0.0,))), (K.cmd(), _est(9)),
])
def test_a_payload_from_the_sender_its_key_names_passes(key, msg):
    assert sender_mismatch(R, key, msg) is None


@pytest.mark.parametrize(("key", "msg", "says"), [
    (K.est("0_1", 4), _est(2), "estimate claims agent 2 on the key of agent 4"),
    (K.ctl(4), _est(5), "estimate claims agent 5 on the key of agent 4"),
    (K.telemetry(4), _tel(1), "telemetry claims agent 1 on the key of agent 4"),
    (K.events(4), Event(2, 1, "fault"), "event claims agent 2 on the key of agent 4"),
    (K.events(4), Event(0, 1, "mission_start"), "event claims agent 0 on the key of agent 4"),
    (K.events("leader"), Event(3, 1, "mission_start"), "expected 0 (leader)"),
    (K.events("plant"), Event(3, 1, "contact"), "expected 0 (plant)"),
    (K.ack(4), CommandAck(2, "land", 1, True), "ack claims agent 2 on the key of agent 4"),
    (K.swap(2, 5), Swap(3, 2, {}), "swap message 3->2 on swap/2/5, expected 5->2"),
    (K.swap(2, 5), Swap(5, 1, {}), "expected 5->2"),
    (f"{R}/swap/2", Swap(5, 2, {}), None),  # the old key: wrong shape, not bound (no sub)
    (f"{R}/swap/x/5", Swap(5, 2, {}), "naming no agents"),
    (f"{R}/ctl/abc", _est(5), "naming no agent"),
])
def test_a_payload_speaking_for_another_sender_is_named(key, msg, says):
    why = sender_mismatch(R, key, msg)
    if says is None:
        assert why is None
    else:
        assert why is not None and says in why


def test_another_swarms_keys_are_not_judged_here():
    assert sender_mismatch(R, Keys("other").ctl(4), _est(2)) is None


def test_the_future_rule_is_two_periods_and_20_ms():
    assert max_ahead_us(0.01) == 40_000 and max_ahead_us(0.05) == 120_000
    assert not is_future(1_040_000, 1_000_000, 40_000)
    assert is_future(1_040_001, 1_000_000, 40_000)
    assert not is_future(0, 1_000_000, 40_000)  # the past is the ordering rules' business


def test_the_gate_lets_one_report_per_sender_per_period_through():
    g = FaultGate(1.0, max_senders=3)
    assert [g.allow("a", t) for t in (0.0, 0.5, 0.99, 1.0, 1.5)] == [
        True, False, False, True, False]
    assert g.allow("b", 0.2) and g.allow("c", 0.2)
    assert g.allow("d", 0.3)  # the table was full: cleared, not grown
    assert g.allow("a", 1.6)  # forgotten with it: reported again (bounded, not exact)


@pytest.mark.parametrize("tail", ["\u00b2", "\u0663", "1\u00b9", "9" * 5000, "0", "1000001"])
def test_a_key_whose_last_segment_is_no_agent_id_is_named_not_raised(tail):
    """An estimate on ``est/<cell>/²`` (which an agent's ``est/<cell>/*`` subscription
    receives from anyone on an unsecured swarm) made sender_mismatch raise ValueError out of
    the follower's inbox: ``"²".isdigit()`` is True and ``int("²")`` raises, as does int() of
    a 5000-digit segment. Now it is a named mismatch, like any key naming no agent."""
    for key in (f"{R}/est/0_0/{tail}", f"{R}/ctl/{tail}", f"{R}/telemetry/{tail}"):
        msg = _tel(3) if "/telemetry/" in key else _est(3)
        why = sender_mismatch(R, key, msg)
        assert why is not None and "naming no agent" in why
    why = sender_mismatch(R, f"{R}/swap/{tail}/2", Swap(2, 1, {}))
    assert why is not None and "naming no agents" in why
