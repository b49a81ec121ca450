"""Which zenoh streams the follower keeps, and how often it beacons, as pure decisions
(agent/runtime/endpoints.py declares and undeclares what these return).

* The leader's 100 Hz ``leader/state``: only a leader-linked slot (b_i = 1) needs it once
  the mission runs. The others need only its clock, which runs at wall rate from the first
  running sample on (FollowerCore extrapolates ``mission_t_s``), and a 100 Hz stream costs
  a zenoh wake-up per sample. Before a running sample is seen everyone listens (the start
  must be seen). A swap into a leader-linked slot subscribes again; until its first samples
  arrive eq. (2) runs without the leader term, as for a lost sample.
* ``ctl/<id>`` (every tick): exactly the current control neighbours; new ones are declared
  before old ones are undeclared, so none is missed during a swap.
* A control neighbour's beacon on ``est/<cell>/<id>`` repeats the ``ctl/<id>`` sample of the
  same tick: skipped by its key's sender id — but only while ``ctl/<id>`` delivers (a new
  subscription still propagating, or samples dropped under congestion: then the beacon
  bridges the gap).
* The ``ready/<id>`` liveliness token (the leader starts the mission when every follower
  holds one) exists while the vehicle is in OFFBOARD; it goes when the vehicle leaves
  OFFBOARD on its own, loses its link or fails to engage.
"""

from __future__ import annotations

from collections.abc import Container, Iterable

from agent.offboard import OffboardState

__all__ = ["beacon_every", "beacon_is_duplicate", "neighbour_changes", "position_rate_hz",
           "ready_token_wanted", "wants_leader_stream"]

_DROP_READY = frozenset({OffboardState.LOST_OFFBOARD, OffboardState.LINK_LOST,
                         OffboardState.FAILED})


def wants_leader_stream(seen: bool, running: bool, leader_linked: bool) -> bool:
    """Listen to ``leader/state``: no sample ``seen`` yet, not ``running`` yet, or our slot
    is leader-linked."""
    return not seen or not running or leader_linked


def neighbour_changes(want: Iterable[int], have: Iterable[int]) -> tuple[list[int], list[int]]:
    """(declare, undeclare): the ``ctl/<id>`` subscriptions to add and to drop, each
    ascending; declare the first list before undeclaring the second."""
    w, h = set(want), set(have)
    return sorted(w - h), sorted(h - w)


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
