"""The in-memory link: deterministic per seed, and it really loses, copies and reorders."""

from __future__ import annotations

import pytest

from ground.sim.memlink import LinkModel, MemLink


def _run(seed: int, model: LinkModel, n: int = 2000) -> list[tuple[float, int]]:
    link: MemLink[int] = MemLink(model, seed)
    for k in range(n):
        link.send(k * 0.001, 0, 1, k)
    return [(d.t_s, d.payload) for d in link.pop_due(1e9)]


def test_same_seed_same_schedule_other_seed_other():
    m = LinkModel(0.005, 0.02, 0.2, 0.1)
    assert _run(1, m) == _run(1, m)
    assert _run(1, m) != _run(2, m)


def test_loss_duplication_reordering_rates():
    got = _run(3, LinkModel(0.005, 0.02, 0.25, 0.1))
    payloads = [p for _, p in got]
    assert 0.2 < 1 - len(set(payloads)) / 2000 < 0.3  # ~25 % lost
    assert 0.05 < (len(payloads) - len(set(payloads))) / len(set(payloads)) < 0.15
    assert payloads != sorted(payloads)  # jitter > spacing: reordered
    assert all(t1 <= t2 for (t1, _), (t2, _) in zip(got, got[1:], strict=False))


def test_zero_model_is_a_perfect_fifo():
    got = _run(0, LinkModel())
    assert [p for _, p in got] == list(range(2000))


def test_consecutive_drop_cap():
    link: MemLink[int] = MemLink(LinkModel(loss=0.95, max_consecutive_drops=3), 0)
    for k in range(1000):
        link.send(float(k), 0, 1, k)
    got = [d.payload for d in link.pop_due(1e9)]
    gaps = [b - a for a, b in zip(got, got[1:], strict=False)]
    assert max(gaps) <= 4 and len(got) >= 250


def test_crash_stops_sending_and_receiving_but_wire_keeps_what_was_sent():
    link: MemLink[str] = MemLink(LinkModel(delay_s=1.0), 0)
    link.send(0.0, 0, 1, "before")
    link.send(0.0, 1, 0, "to the dead")
    link.crash(0)
    link.send(0.5, 0, 1, "after")
    assert not link.is_alive(0) and link.crashed == {0}
    assert [d.payload for d in link.pop_due(2.0)] == ["before"]
    assert link.stats["to_crashed"] == 1 and link.in_flight() == 0


def test_a_restarted_endpoint_sends_and_receives_again():
    link: MemLink[str] = MemLink(LinkModel(delay_s=1.0), 0)
    link.crash(0)
    link.send(0.0, 0, 1, "dead")
    link.restart(0)
    link.send(0.1, 0, 1, "back")
    link.send(0.1, 1, 0, "to the new process")
    assert sorted(d.payload for d in link.pop_due(2.0)) == ["back", "to the new process"]


def test_a_cut_link_loses_what_is_sent_and_what_is_due_until_healed():
    link: MemLink[str] = MemLink(LinkModel(delay_s=1.0), 0)
    link.send(0.0, 0, 1, "in flight")
    link.send(0.0, 1, 2, "other side")
    link.cut({(0, 1), (1, 0)})
    link.send(0.5, 0, 1, "sent over the cut")
    link.send(0.5, 1, 0, "back over the cut")
    assert [d.payload for d in link.pop_due(1.2)] == ["other side"]
    link.cut(())  # healed
    link.send(1.5, 0, 1, "after")
    assert [d.payload for d in link.pop_due(3.0)] == ["after"]
    assert link.stats["cut"] == 3


def test_pending_and_take_for_adversaries():
    link: MemLink[int] = MemLink(LinkModel(delay_s=1.0), 0)
    for k in range(3):
        link.send(0.1 * k, 0, 1, k)
    assert [d.payload for d in link.pending()] == [0, 1, 2]
    assert link.take(1).payload == 1
    assert [d.payload for d in link.pop_due(5.0)] == [0, 2]


@pytest.mark.parametrize("kw", [{"delay_s": -1.0}, {"loss": 1.5}, {"duplicate": float("nan")},
                                {"max_consecutive_drops": -1}])
def test_bad_models_rejected(kw):
    with pytest.raises(ValueError):
        LinkModel(**kw)
