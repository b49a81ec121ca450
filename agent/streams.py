"""Which zenoh streams the follower keeps, and how often it beacons, as pure decisions
(agent/runtime/endpoints.py declares and undeclares what these return).

* The leader's 100 Hz ``leader/state``: only a leader-linked slot (b_i = 1) needs it once
  the mission runs. The others need only its clock, which runs at wall rate from the first
  running sample on (FollowerCore extrapolates ``mission_t_s``), and a 100 Hz stream costs
  a zenoh wake-up per sample. Before a running sample is seen everyone listens (the start
  must be seen). A swap into a leader-linked slot subscribes again; until its first samples
  arrive eq. (2) runs without the leader term, as for a lost sample.
  The subscription lingers ``LEADER_LINGER_S`` after it stops being wanted (see below).
* ``ctl/<id>`` (every tick): the current control neighbours, declared before any former
  one is let go, so none is missed during a swap. A former neighbour's subscription
  lingers ``CTL_LINGER_S`` (revived, not re-declared, if it becomes a neighbour again):
  its ring is not read (the samples are dropped by the ring, the tick never sees them) and
  its beacons are not taken for duplicates.
* Why linger: every (un)declaration is processed by the router and by every session whose
  keys match it; lingering makes a swap-back, or an exchange back into a former
  neighbourhood, declare nothing. At mission start it removes the leader stream's
  undeclaration by every non-leader-linked agent at t = 0 and the ``ctl/<id>`` ones of the
  first exchanges; measured, those were not the cause of the mission-start CPU burst (BLAS
  worker threads were): docs/architecture-notes.md, "Why the field's first exchanges came
  late".
* A control neighbour's beacon on ``est/<cell>/<id>`` repeats the ``ctl/<id>`` sample of the
  same tick: skipped by its key's sender id — but only while ``ctl/<id>`` delivers (a new
  subscription still propagating, or samples dropped under congestion: then the beacon
  bridges the gap).
* The ``ready/<id>`` liveliness token (the leader starts the mission when every follower
  holds one) exists while the vehicle is in OFFBOARD; it goes when the vehicle leaves
  OFFBOARD on its own, loses its link or fails to engage.
"""

from __future__ import annotations

from collections.abc import Container, Iterable, Mapping
from dataclasses import dataclass

from agent.offboard import OffboardState

__all__ = ["CTL_LINGER_S", "LEADER_LINGER_S", "CtlChanges", "beacon_every",
           "beacon_is_duplicate", "ctl_changes", "leader_unsubscribe_due", "position_rate_hz",
           "ready_token_wanted", "wants_leader_stream"]

# How long a subscription no longer wanted is kept (docs/architecture-notes.md, "Why the
# field's first exchanges came late", measured with bench/bench_start_burst.py). Longer
# than the first exchanges of Example 1 (all within 0.5 s), so none of them costs an
# undeclaration; short enough that a lingering 100 Hz stream (~0.64 % of a core to receive,
# bench/bench_zenoh_floor.py; measured: an agent's zenoh rx 1.3 -> 1.9 % while it lingers)
# costs little. 0 turns lingering off (undeclared at the next tick, after the new one).
CTL_LINGER_S = 2.0
LEADER_LINGER_S = 2.0

_DROP_READY = frozenset({OffboardState.LOST_OFFBOARD, OffboardState.LINK_LOST,
                         OffboardState.FAILED})


def wants_leader_stream(seen: bool, running: bool, leader_linked: bool) -> bool:
    """Listen to ``leader/state``: no sample ``seen`` yet, not ``running`` yet, or our slot
    is leader-linked."""
    return not seen or not running or leader_linked


@dataclass(frozen=True)
class CtlChanges:
    """What to do with the ``ctl/<id>`` subscriptions, in this order: ``declare`` (new
    neighbours), ``revive`` (lingering ones that are neighbours again), ``retire`` (former
    neighbours: start lingering), ``expire`` (lingered long enough: undeclare). Each
    ascending."""

    declare: tuple[int, ...] = ()
    revive: tuple[int, ...] = ()
    retire: tuple[int, ...] = ()
    expire: tuple[int, ...] = ()


def ctl_changes(want: Iterable[int], active: Iterable[int], lingering: Mapping[int, float],
                t_s: float, linger_s: float = CTL_LINGER_S) -> CtlChanges:
    """``want``: the control neighbours now; ``active``: the ``ctl/<id>`` subscriptions in
    use; ``lingering``: former ones and when each stopped being wanted [s, same clock as
    ``t_s``]."""
    w, a = set(want), set(active)
    expire = sorted(j for j, since in lingering.items()
                    if j not in w and t_s - since >= linger_s)
    return CtlChanges(tuple(sorted(w - a - lingering.keys())),
                      tuple(sorted(w & lingering.keys())), tuple(sorted(a - w)), tuple(expire))


def leader_unsubscribe_due(unwanted_since_s: float | None, t_s: float,
                           linger_s: float = LEADER_LINGER_S) -> bool:
    """Whether to undeclare the ``leader/state`` subscription, unwanted since
    ``unwanted_since_s`` (None: it is wanted)."""
    return unwanted_since_s is not None and t_s - unwanted_since_s >= linger_s


def beacon_is_duplicate(sender: int | None, ctl_following: Container[int],
                        last_rx_us: int | None, now_us: int, period_us: int) -> bool:
    """True if a beacon from ``sender`` repeats what its ``ctl/<id>`` already delivers: we
    follow its control stream and received from it within two control periods."""
    return (sender is not None and sender in ctl_following and last_rx_us is not None
            and now_us - last_rx_us <= 2 * period_us)


def ready_token_wanted(state: OffboardState, have: bool) -> bool:
    """Whether the ``ready/<id>`` token should exist after the supervisor entered
    ``state`` (``have``: it exists now)."""
    if state is OffboardState.OFFBOARD:
        return True
    if state in _DROP_READY:
        return False
    return have


def position_rate_hz(control_rate_hz: float) -> float:
    """LOCAL_POSITION_NED rate to ask the vehicle for: at least the control rate (PX4's
    onboard default, ~30 Hz, is too slow for a 100 Hz loop), never under 50 Hz."""
    return max(control_rate_hz, 50.0)


def beacon_every(control_rate_hz: float, beacon_hz: float) -> int:
    """Publish the range-filtered beacon every this many control ticks (at least every
    tick)."""
    return max(1, round(control_rate_hz / beacon_hz))
