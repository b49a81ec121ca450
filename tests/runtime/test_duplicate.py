"""The duplicate-id check at a follower's start (agent/runtime/duplicate.py), on a fake
clock: nobody holds the id -> go at once; a token that goes within the wait (a killed or hung
predecessor's session ending) -> go; one still held after it -> refused, naming the key."""

from __future__ import annotations

import pytest

from agent.runtime.duplicate import (
    POLL_S,
    DuplicateAgent,
    DuplicateCheck,
    refuse_duplicate,
    wait_s_for,
)
from agent.runtime.main import LEASE_MS
from gscommon.errors import GoalswapError

KEY = "gs/default/alive/3"


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def _run(answers: list[list[str]], wait_s: float = 3.0) -> tuple[float, FakeClock, int]:
    clock, calls = FakeClock(), [0]

    def query() -> list[str]:
        calls[0] += 1
        return answers[min(calls[0] - 1, len(answers) - 1)]
    waited = refuse_duplicate(query, 3, wait_s, clock=clock, sleep=clock.sleep)
    return waited, clock, calls[0]


def test_nobody_holds_the_id_starts_at_once_with_one_query():
    waited, clock, n = _run([[]])
    assert waited == 0.0 and n == 1 and clock.slept == []


def test_a_predecessors_token_that_goes_within_the_wait_does_not_block_a_restart():
    waited, clock, n = _run([[KEY], [KEY], [KEY], []])
    assert n == 4 and waited == pytest.approx(3 * POLL_S)


def test_a_token_held_for_the_whole_wait_is_refused_naming_the_key():
    with pytest.raises(DuplicateAgent) as err:
        _run([[KEY]], wait_s=1.0)
    assert isinstance(err.value, GoalswapError)  # one line, exit 2 at the CLI
    assert str(err.value).startswith(f"agent 3 is already alive ({KEY}); refusing")
    assert err.value.waited_s == pytest.approx(1.0)


def test_the_wait_covers_the_agents_lease():
    # a hung predecessor's token goes one lease after its last message: never refused for it
    assert wait_s_for(LEASE_MS) > LEASE_MS / 1000.0
    check = DuplicateCheck(3, wait_s_for(LEASE_MS))
    assert check.step(0.0, [KEY]) == "wait"
    assert check.step(LEASE_MS / 1000.0, [KEY]) == "wait"
    assert check.step(LEASE_MS / 1000.0 + 0.1, []) == "go"
