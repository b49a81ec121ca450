"""agent/runtime/hops.py and the inbox's use of it: a swap message's send stamp (the zenoh
attachment) and the time the inbox hands it on give the hop's latency, per kind; what a
socket may put in the attachment is counted, never raised."""

from __future__ import annotations

import time
from collections import Counter, deque
from types import SimpleNamespace

from agent.runtime.hops import KEEP_PER_KIND, HopStats, read_stamp, send_stamp
from agent.runtime.inbox import Inbox
from gscommon.keys import Keys
from gscommon.wire import Swap, encode


class _Bytes:
    def __init__(self, b: bytes) -> None:
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class _Ring:
    def __init__(self, *items: tuple[bytes, object]) -> None:
        self.q = deque(SimpleNamespace(key_expr="t/swap/1/2", payload=_Bytes(p), attachment=a)
                       for p, a in items)

    def try_recv(self) -> SimpleNamespace | None:
        return self.q.popleft() if self.q else None


def test_stamps_round_trip_and_garbage_reads_as_unstamped():
    assert read_stamp(_Bytes(send_stamp(1_766_000_000_123_456))) == 1_766_000_000_123_456
    assert read_stamp(send_stamp(-5)) == -5
    for junk in (None, _Bytes(b""), _Bytes(b"\x00" * 9), 7, "12345678", object()):
        assert read_stamp(junk) is None


def test_latencies_are_kept_per_kind_and_implausible_ones_counted():
    h = HopStats()
    h.record("vote", 1_000_000, 1_004_500)
    h.record("vote", 1_000_000, 999_500)  # clocks 0.5 ms apart: kept as 0
    h.record("vote", 1_000_000, 20_000_000)  # 19 s: not a latency
    h.record("nonsense", 1_000_000, 1_001_000)
    h.record(["prepare"], 1_000_000, 1_001_000)
    h.record("ack", None, 5)
    d = h.as_dict()
    assert d["counts"] == {"vote": 2} and d["bad"] == 3 and d["unstamped"] == 1
    assert d["samples"] == {"vote": [[4.5, 1.0], [0.0, 1.0]]}
    for _ in range(KEEP_PER_KIND + 10):
        h.record("ack", 0, 1000)
    assert h.counts["ack"] == KEEP_PER_KIND + 10 and len(h.samples_us["ack"]) == KEEP_PER_KIND


def test_the_inbox_measures_each_swap_message_when_it_hands_it_on():
    vote = encode(Swap(2, 1, {"kind": "vote"}))
    ring = _Ring((vote, _Bytes(send_stamp(10_000))), (vote, None), (b"\xc1", None),
                 (encode(Swap(2, 1, {"kind": "prepare"})), _Bytes(b"bad")),
                 (encode(Swap(2, 1, {"kind": "decision"})), _Bytes(send_stamp(12_000))))
    io = SimpleNamespace(membership=deque(), readiness=deque(), tel_sub=None,
                         leader_liv=deque(), leader_sub=None, ctl_subs={}, swap_sub=ring,
                         cmd_sub=_Ring(), cells=SimpleNamespace(subs={}), keys=Keys("t"))
    now = iter([13_000, 13_500, 14_000, 15_000])
    c: Counter[str] = Counter()
    inbox = Inbox(io, 1, c, wall_us=lambda: next(now))  # type: ignore[arg-type]
    assert [m.body["kind"] for m in inbox.swaps()] == ["vote", "vote", "prepare", "decision"]
    assert inbox.hops.samples_us == {"vote": [(3000, 10_000)], "decision": [(3000, 12_000)]}
    assert inbox.hops.unstamped == 2 and c == Counter(decode_error=1)


def test_a_hop_splits_at_the_zenoh_thread_into_transit_and_wake_up():
    """A vote sent at 10.000 ms, handed over by zenoh's thread at 13.0 ms and handled at
    14.5 ms: a 4.5 ms hop of which 1.5 ms waited for the event loop. An arrival stamp outside
    [sent, handled] (another clock) is not a wake-up: the hop is kept, its split is not."""
    h = HopStats()
    h.record("vote", 10_000, 14_500, arrived_us=13_000)
    h.record("vote", 10_000, 14_500, arrived_us=15_000)
    h.record("ack", 10_000, 12_000)
    d = h.as_dict()
    assert d["samples"]["vote"] == [[4.5, 0.01], [4.5, 0.01]]
    assert d["wake_ms"] == {"vote": [1.5]}


def test_the_callback_inbox_stamps_each_sample_when_zenoh_hands_it_over():
    from agent.runtime.endpoints import Arrivals
    arr = Arrivals(4)
    arr.on_sample("a")
    assert arr.last_arrival_us is None
    assert arr.try_recv() == "a" and arr.last_arrival_us is not None
    assert abs(arr.last_arrival_us - time.time_ns() // 1000) < 5_000_000
