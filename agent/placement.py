"""Whether this follower holds a slot, and what it may fly: the join phase, a lost conflict,
no vacant slot, no path to the leader (issue 10; docs/swap-protocol.md, "Faults"). Pure: time
is an argument, the slot view (agent/core/slots.py) is the follower core's.

States (:class:`gscommon.kinds.SlotState`):

* ``joining`` — from process start until the vehicle is in OFFBOARD and then ``join_s`` more
  (a few beacon periods, while it learns the swarm's claims from estimates and telemetry).
  Then: if no mission is running and no claim above epoch 0 was heard, nothing has moved
  since the start and it keeps its initial claim (slot i at epoch 0); otherwise it is a
  restart mid-mission and takes :func:`~agent.core.slots.join_claim` (its previous slot is
  not remembered: the vacant slot nearest its vehicle, which a restarted vehicle still holds
  at, is that slot unless someone refilled it), at an epoch above every claim heard; never
  ``(i, 0)`` over a live claim.
* ``held`` — it holds its slot and flies to its goal.
* ``beaten`` — another present agent's claim wins its slot (higher epoch, then lower id: the
  same rule everywhere, :meth:`SlotView.beaten_by`), outside a swap transaction: it stops
  flying to that goal at once (brakes and holds) and the swap protocol moves it into a
  vacant slot, or it stays out.
* ``out`` — no slot was vacant when it joined: it holds, reports ``no_vacant_slot`` once, and
  tries again every ``retry_s``.

A follower flies the formation only while ``held`` *and* it has a leader path: its view
connects its slot through held slots to a leader-linked one (:meth:`SlotView.leader_path`),
or a control neighbour whose estimates it uses broadcasts a hop count to the leader
(``hop_path``: agent/follower.py ``leader_hops``; a view that missed a far claim sees a vacant
slot where a holder flies). Without either eq. (2) has no reference and the formation would
drift, so it holds until a vacancy repair restores it. The ``ready/<id>`` token (what makes
the other agents count this one as present) is held only while ``held`` or ``beaten``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from agent.core.slots import SlotView, join_claim
from gscommon.kinds import EventKind, SlotState

__all__ = ["Placement", "brake_accel"]

BRAKE_GAIN_PER_S = 1.5  # a = -k v: stops from 2 m/s within ~2 s, well inside the tilt limit


def brake_accel(v: tuple[float, ...]) -> tuple[float, ...]:
    """The acceleration that brings the vehicle to rest where it is (a hold in OFFBOARD)."""
    return tuple(-BRAKE_GAIN_PER_S * a for a in v)


@dataclass
class Placement:
    """The follower's slot state machine (module doc)."""

    join_s: float  # listening time after the vehicle is in OFFBOARD
    retry_s: float = 1.0  # out: try join_claim again this often
    path_grace_s: float = 0.3  # a leader path lost for less than this is not acted on
    state: SlotState = SlotState.JOINING
    leader_path: bool = True
    _listen_from: float | None = None
    _next_try: float = 0.0
    _beaten_on: int = -1  # the slot it was beaten on
    _no_path_since: float | None = None
    _path_key: tuple[int, int] = (0, -1)  # (view, version) _path was computed for
    _path: bool = True
    _events: list[tuple[EventKind, dict[str, Any]]] = field(default_factory=list)

    @property
    def flies(self) -> bool:
        """Whether the follower flies its goal (else it brakes and holds)."""
        return self.state is SlotState.HELD and self.leader_path

    @property
    def counts_as_present(self) -> bool:
        """Whether it should hold its ``ready/<id>`` token (module doc)."""
        return self.state in (SlotState.HELD, SlotState.BEATEN)

    @property
    def has_events(self) -> bool:
        return bool(self._events)

    def take_events(self) -> list[tuple[EventKind, dict[str, Any]]]:
        out, self._events = self._events, []
        return out

    def update(self, t: float, slots: SlotView, *, vehicle_ready: bool, running: bool,
               in_transaction: bool, cost: Callable[[int], float] | None = None,
               hop_path: bool = False) -> None:
        """Advance at time ``t`` [s]: ``vehicle_ready`` (the vehicle is in OFFBOARD),
        ``running`` (the mission clock runs), ``in_transaction`` (the swap protocol is
        inside a transaction: a partner's slot is briefly claimed by its initiator then),
        ``cost(slot)`` (what taking a slot costs, for the join), ``hop_path`` (the
        neighbours' hop counts give a leader path, module doc)."""
        st = self.state
        if st is SlotState.JOINING:
            self._join(t, slots, vehicle_ready, running, cost)
        elif st is SlotState.OUT:
            if t >= self._next_try:
                self._claim(t, slots, cost)
        elif st is SlotState.HELD:
            winner = None if in_transaction else slots.beaten_by()
            if winner is not None:
                self._beaten_on = slots.slot
                self._set(SlotState.BEATEN, slots, by=winner + 1)
        elif st is SlotState.BEATEN and slots.beaten_by() is None:
            self._set(SlotState.HELD, slots,
                      how="moved" if slots.slot != self._beaten_on else "winner gone")
        if self.state is not SlotState.JOINING and running:
            self._track_path(t, slots, hop_path)
        elif not running:  # before the mission the others' ready tokens come one by one
            self.leader_path, self._no_path_since = True, None

    def _track_path(self, t: float, slots: SlotView, hop_path: bool) -> None:
        key = (id(slots), slots.version)
        if key != self._path_key:  # every tick: search again only after a change
            self._path_key, self._path = key, slots.leader_path()
        path = self._path or hop_path
        since = self._no_path_since
        if path:
            since = None
        elif since is None:
            since = t
        self._no_path_since = since
        # a path lost for less than the grace is the commit transient of a swap with the
        # leader-linked slot's holder (in a member's view alpha's commit vacates slot a
        # until beta's claim arrives, ms later): not acted on
        lost = since is not None and t - since >= self.path_grace_s
        if path != self.leader_path and (path or lost):
            self.leader_path = path
            self._events.append((EventKind.LEADER_PATH, {"ok": path, "slot": slots.slot + 1}))

    def _join(self, t: float, slots: SlotView, vehicle_ready: bool, running: bool,
              cost: Callable[[int], float] | None) -> None:
        if not vehicle_ready:
            self._listen_from = None
            return
        if self._listen_from is None:
            self._listen_from = t
        if t - self._listen_from < self.join_s:
            return
        if not running and slots.max_epoch() == 0:
            self._set(SlotState.HELD, slots, how="initial")
        else:
            self._claim(t, slots, cost)

    def _claim(self, t: float, slots: SlotView, cost: Callable[[int], float] | None) -> None:
        claim = join_claim(slots, None, cost)
        if claim is None:
            self._next_try = t + self.retry_s
            if self.state is not SlotState.OUT:
                self._set(SlotState.OUT, slots)
                self._events.append((EventKind.NO_VACANT_SLOT, {}))
            return
        slots.move(*claim)
        self._set(SlotState.HELD, slots, how="join")

    def _set(self, new: SlotState, slots: SlotView, **data: Any) -> None:
        was, self.state = self.state, new
        self._events.append((EventKind.SLOT_STATE, {"state": new.value, "was": was.value,
                                                    "slot": slots.slot + 1,
                                                    "epoch": slots.epoch, **data}))
