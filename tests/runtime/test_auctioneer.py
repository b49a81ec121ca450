"""agent/runtime/auctioneer.py without zenoh: the followers' mission-start auction over an
in-memory bus, applied to their slot views; what a bad or forged sample does."""

from __future__ import annotations

import dataclasses
import random
from collections import deque
from typing import Any

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from agent.core.auction_wire import decode_auction, encode_auction
from agent.core.leader import LeaderTrajectory
from agent.follower import FollowerCore
from agent.runtime.auctioneer import Auctioneer
from gscommon.kinds import EventKind
from gscommon.scenario import load_scenario
from gscommon.wire import LeaderState
from tests.conftest import SCENARIOS

KEY = "gs/t/auction/{}"


class _Sample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key

        class _P:
            def to_bytes(self) -> bytes:
                return payload

        self.payload = _P()


class _Swarm:
    """n followers of pentagon.toml with policy auction; every put goes to every other
    follower's inbox (receivers apply the range rule)."""

    def __init__(self, loss: float = 0.0, seed: int = 0) -> None:
        self.loss, self.rng = loss, random.Random(seed)
        sc = load_scenario(SCENARIOS / "pentagon.toml")
        a = dataclasses.replace(sc.assignment, policy="auction", criterion="cost_to_go")
        self.sc = dataclasses.replace(sc, assignment=a)
        n = self.sc.n_agents
        self.t = 0.0
        self.events: list[tuple[int, str, dict[str, Any]]] = []
        self.inbox: list[deque[_Sample]] = [deque() for _ in range(n)]
        self.cores = [FollowerCore(self.sc, i + 1, 0.01) for i in range(n)]
        self.auc = [Auctioneer(c, self._put(i), self._emit(i), clock=lambda: self.t)
                    for i, c in enumerate(self.cores)]
        self.p, _ = self.sc.initial_state(self.sc.seed)
        for i in range(n):
            self._hear_leader(i)

    def _hear_leader(self, i: int) -> None:
        p0 = LeaderTrajectory.from_config(self.sc.leader).state(0.0)[0]
        z = (0.0,) * self.sc.dim
        self.cores[i].on_leader(LeaderState(0, 0, False, tuple(p0), z, z), 0)

    def restart(self, i: int) -> None:
        """Follower i + 1's process starts again: a new core and auctioneer, an empty
        inbox (what was queued for the old process is gone)."""
        self.cores[i] = FollowerCore(self.sc, i + 1, 0.01)
        self.auc[i] = Auctioneer(self.cores[i], self._put(i), self._emit(i),
                                 clock=lambda: self.t)
        self.inbox[i].clear()
        self._hear_leader(i)

    def _put(self, i: int) -> Any:
        def put(payload: bytes) -> None:
            self.puts += 1
            self.put_bytes += len(payload)
            for j, box in enumerate(self.inbox):
                if j != i and self.rng.random() >= self.loss:
                    box.append(_Sample(KEY.format(i + 1), payload))
        return put

    puts = put_bytes = 0

    def _emit(self, i: int) -> Any:
        def emit(kind: str, **data: Any) -> None:
            self.events.append((i + 1, kind, data))
        return emit

    class _Box:
        def __init__(self, q: deque[_Sample]) -> None:
            self.q = q

        def try_recv(self) -> _Sample | None:
            return self.q.popleft() if self.q else None

    def step(self, ready: list[bool] | None = None) -> None:
        self.t += 0.01
        for i, a in enumerate(self.auc):
            a.drain(self._Box(self.inbox[i]))
            a.tick(self.p[i], (0.0,) * self.sc.dim, True if ready is None else ready[i])


def test_every_follower_applies_the_optimum_with_a_commits_epochs():
    sw = _Swarm()
    for _ in range(50):
        sw.step()
    assert all(a.state == "applied" for a in sw.auc)
    n = sw.sc.n_agents
    claims = [c.slots.claims() for c in sw.cores]
    assert all(cl == claims[0] for cl in claims)  # one picture everywhere
    slot_of = np.array([claims[0][a][0] for a in range(n)])
    # at rest, estimate at the leader: the criterion is the squared distance
    p0 = LeaderTrajectory.from_config(sw.sc.leader).state(0.0)[0]
    cost = np.sum((sw.p[:, None] - p0 - sw.sc.goals[None]) ** 2, axis=-1)
    r, c = linear_sum_assignment(cost)
    assert cost[np.arange(n), slot_of].sum() == pytest.approx(cost[r, c].sum())
    moved = [a for a in range(n) if slot_of[a] != a]
    assert moved and all(claims[0][a][1] == 1 for a in moved)
    assert all(claims[0][a] == (a, 0) for a in range(n) if a not in moved)
    done = [d for _, k, d in sw.events if k == EventKind.AUCTION_DONE]
    assert len(done) == n and len({d["digest"] for d in done}) == 1
    # the mission clock runs: every one is over, nothing more goes out
    z = (0.0,) * sw.sc.dim
    for core in sw.cores:
        core.on_leader(LeaderState(10_000, 1, True, z, z, z), 1)
    sw.step()
    assert all(a.finished for a in sw.auc)
    sent = [a.sent for a in sw.auc]
    sw.t += 1.0
    sw.step()
    assert [a.sent for a in sw.auc] == sent


def test_the_mission_starting_first_abandons_the_auction_and_keeps_the_claims():
    sw = _Swarm()
    ready = [True] * (sw.sc.n_agents - 1) + [False]  # the last vehicle never gets ready
    for _ in range(30):
        sw.step(ready)
    assert not any(a.agent.done for a in sw.auc)
    z = (0.0,) * sw.sc.dim
    for core in sw.cores:
        core.on_leader(LeaderState(10_000, 1, True, z, z, z), 1)
    sw.step(ready)
    assert [a.state for a in sw.auc] == ["abandoned"] * (sw.sc.n_agents - 1) + ["skipped"]
    assert all(c.slot == c.agent_id - 1 and c.epoch == 0 for c in sw.cores)
    out = [d["outcome"] for _, k, d in sw.events if k == EventKind.AUCTION_DONE]
    assert out == ["abandoned"] * (sw.sc.n_agents - 1)


def test_bad_and_forged_samples_are_counted_and_dropped():
    sw = _Swarm()
    sw.step()
    a = sw.auc[0]
    good = encode_auction(sw.auc[1].agent.message())
    a.on_sample(KEY.format(2), b"\x93garbage")
    a.on_sample(KEY.format(3), good)  # agent 2's message on agent 3's key
    a.on_sample(KEY.format(2), good[:-3])
    assert a.bad == 2 and a.forged == 1
    assert sw.cores[0].faults["sender_mismatch"] == 1
    faults = [d["what"] for i, k, d in sw.events if i == 1 and k == EventKind.FAULT]
    assert faults == ["bad auction message", "sender mismatch"]  # one per key per second
    before = a.agent.received
    a.on_sample(KEY.format(2), good)
    assert a.agent.received == before + 1
    assert decode_auction(good, sw.sc.n_agents, sw.sc.dim).src == 1


def test_deltas_are_small_and_few_when_nothing_is_lost():
    """Without loss no whole copy is needed before the result: what goes out are the
    bids and records, each message a few entries (agent/core/auction_agent.py "Deltas")."""
    sw = _Swarm()
    steps = 0
    while not all(a.state == "applied" for a in sw.auc):
        sw.step()
        steps += 1
        assert steps < 100, [a.state for a in sw.auc]
    n = sw.sc.n_agents
    assert sw.t < 1.0  # no resend was needed (RESEND_S = 1 s)
    for a in sw.auc:
        assert a.full_sent == 0 and a.help_sent == 0
        assert a.entries_sent <= a.agent.bids + n  # bids, the odd floor or answer
        assert a.sent <= a.agent.bids + 3


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_lost_deltas_are_repaired_by_the_slow_whole_copies(seed):
    """30 % of deliveries lost: the whole copy every RESEND_S repairs what the deltas
    missed, and every follower applies one result."""
    sw = _Swarm(loss=0.3, seed=seed)
    while not all(a.state == "applied" for a in sw.auc):
        sw.step()
        assert sw.t < 30.0, [a.state for a in sw.auc]
    done = [d for _, k, d in sw.events if k == EventKind.AUCTION_DONE]
    assert len({d["digest"] for d in done}) == 1
    claims = [c.slots.claims() for c in sw.cores]
    assert all(cl == claims[0] for cl in claims)


def test_a_follower_restarted_after_the_others_finished_catches_up():
    """Follower 3 restarts once the others applied the result: its first message shows it
    behind, a done neighbour answers with its whole copy, and it applies the same claims
    (no slot claimed twice)."""
    sw = _Swarm()
    while not all(a.state == "applied" for a in sw.auc):
        sw.step()
    sw.restart(2)
    for _ in range(30):
        sw.step()
    assert all(a.state == "applied" for a in sw.auc)
    assert sw.auc[2].agent.caught_up
    claims = [c.slots.claims() for c in sw.cores]
    assert all(cl == claims[0] for cl in claims)
    assert sorted(s for s, _ in claims[0].values()) == list(range(sw.sc.n_agents))
    assert sum(a.help_sent for a in sw.auc) >= 1
