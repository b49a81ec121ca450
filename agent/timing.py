"""The follower's and the leader's timing rules (pure): the fixed-rate tick schedule and
the swap protocol's timers in the field.

The field's timers are longer than :class:`~agent.core.swap_types.SwapTimers`' defaults:
broadcasts reach the protocol at the beacon rate, not the control rate, and on a loaded
machine an event loop stalls for 100-200 ms around the mission start, when Example 1's
first exchange pays. Swap messages are handled on arrival (agent/runtime/main.py), so a
hop no longer waits for a tick, but a stalled process cannot handle anything: the vote
timeout still covers that stall, and the lock TTL adds to it a bound on the decision's
hop. Each value with the measurement behind it: docs/swap-protocol.md, "Timers". Only a
failing transaction waits that long.
"""

from __future__ import annotations

from dataclasses import dataclass

from agent.core.swap_types import SwapTimers

__all__ = ["FIELD_DECISION_HOP_S", "FIELD_LOCK_TTL_S", "FIELD_RETRANSMIT_MAX_S",
           "FIELD_STALE_BEACONS", "FIELD_VOTE_TIMEOUT_S", "Pacer", "field_swap_timers"]

# PREPARE out and every vote back, from the instant's stamp, in the mission-start burst:
# measured on arrival at most 98 ms at N = 5 (Example 1) and 214 ms at N = 14 (grid)
FIELD_VOTE_TIMEOUT_S = 0.25
# the decision's hop after the vote timeout: measured on arrival at most 29 ms at N = 5 and
# 114 ms at N = 14 (COMMIT -> partner applied); kept at 0.35 s (lock TTL 0.6 s, as before
# on-arrival handling): the fault campaign's settle time and CLAIM_RESTORE_S are built on
# 0.6 s, and a shorter TTL would only free a crashed initiator's members sooner
FIELD_DECISION_HOP_S = 0.35
FIELD_LOCK_TTL_S = FIELD_VOTE_TIMEOUT_S + FIELD_DECISION_HOP_S
# timer-driven repeats (PREPARE, decision, QUERY) back off from retransmit_s (20 ms) by
# doubling up to this (agent/runtime/swapper.py Backoff): at N = 14 on 2 cores hops took
# 100 ms-1.5 s once the machine saturated, and a 20 ms period then multiplied every slow
# transaction's traffic ~10-fold (an aborted one: ~500 messages); 160 ms keeps a repeat
# well inside the in-doubt timeout (1 s) and within the vote timeout (250 ms)
FIELD_RETRANSMIT_MAX_S = 0.16
FIELD_STALE_BEACONS = 5.0  # a neighbour's beacon older than this many periods is not used


def field_swap_timers(control_rate_hz: float, beacon_every: int) -> SwapTimers:
    """The protocol's timers for a beacon every ``beacon_every`` control ticks: staleness
    ``FIELD_STALE_BEACONS`` beacon periods (0.25 s at 20 Hz, never under 50 ms), votes
    ``FIELD_VOTE_TIMEOUT_S``, locks ``FIELD_LOCK_TTL_S``."""
    return SwapTimers(stale_after_s=max(0.05, FIELD_STALE_BEACONS * beacon_every
                                        / control_rate_hz),
                      vote_timeout_s=FIELD_VOTE_TIMEOUT_S, lock_ttl_s=FIELD_LOCK_TTL_S)


@dataclass
class Pacer:
    """Deadlines t0 + k h [s, the caller's monotonic clock]. After falling more than
    ``max_behind`` periods behind (a suspended process, a long stall) it re-phases to now
    instead of bursting through the missed ticks."""

    period_s: float
    next_s: float
    max_behind: int = 10
    rephased: int = 0

    def late_s(self, now_s: float) -> float:
        """How late a tick served at ``now_s`` is (>= 0)."""
        return max(0.0, now_s - self.next_s)

    def advance(self, now_s: float) -> float:
        """The deadline after the one just served (``now_s``: the clock after serving)."""
        self.next_s += self.period_s
        if self.next_s < now_s - self.max_behind * self.period_s:
            self.rephased += 1
            self.next_s = now_s
        return self.next_s
