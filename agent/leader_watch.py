"""The leader-loss failsafe as a pure decision, the way PX4 treats the loss of its offboard
reference (COM_OF_LOSS_T, then an action): the formation's reference is the leader, so a
follower must not fly on along its own dead-reckoned estimate of it for long.

Inputs (agent/runtime/inbox.py feeds them from the follower's telemetry loop at ~5 Hz,
nothing per control tick):

* the leader's liveliness token ``leader/alive``: PUT (up) / DELETE (gone). It goes when the
  leader process ends or dies at once, when it hangs or the network cuts it off once zenoh's
  lease expires (the leader's session announces a short lease, agent/runtime/leader.py);
* the leader's ``mission_start`` event: a second one while our mission runs means a new
  leader process started a new mission clock at t = 0. Followers not linked to the leader
  extrapolate the old clock, the linked ones would follow the new one: the swarm would split,
  so this is a failsafe too, and one ``resume`` cannot undo (restart the followers);
* the leader's ``mission_end`` event (it reached ``--duration`` or was stopped in order);
* the newest leader sample: the first running one fixes our mission's epoch (the leader's
  wall time at t = 0); a later one that is not running, or whose epoch jumped by over 1 s,
  is a restarted leader too (what a leader-linked follower, which keeps the 100 Hz stream,
  sees first).

Decisions, each while the mission runs: the token gone for ``loss_s`` -> fail safe
(``leader_lost``); a restart seen -> fail safe at once (``leader_restarted``); the mission
ended -> hold (``mission_end``, not a fault). Once only, until a ``resume`` that
``refuse_resume`` lets through (the token back; never after a restart or an end). A token
that is back within ``loss_s`` (a router hiccup) changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gscommon.kinds import EventKind, HoldReason

__all__ = ["LeaderWatch"]

RESTART_MARGIN_US = 1_000_000


@dataclass
class LeaderWatch:
    loss_s: float = 1.0
    gone_at: float | None = None  # when the token went (None: present or never seen gone)
    epoch_us: int | None = None  # the leader's wall time at our mission's t = 0, once seen
    restarted: bool = False
    ended: bool = False
    fired: HoldReason | None = None  # latched until a resume lets it go
    events: list[tuple[EventKind, dict[str, Any]]] = field(default_factory=list)
    _told: bool = False  # a leader_gone event went out for the current absence

    @property
    def has_run(self) -> bool:
        """Our mission has started (a running leader sample was seen, ever)."""
        return self.epoch_us is not None

    def observe(self, running: bool, epoch_us: int) -> None:
        """The newest leader sample: the first running one fixes our epoch. After that, a
        sample that is not running, or runs on a clock that started over 1 s away from
        ours, comes from a restarted leader — what a leader-linked follower (which keeps
        the 100 Hz stream) sees first."""
        if self.epoch_us is None:
            if running:
                self.epoch_us = epoch_us
            return
        if not running or abs(epoch_us - self.epoch_us) > RESTART_MARGIN_US:
            self.restarted = True
        else:  # follow the slow drift of the leader's wall clock against its monotonic one
            self.epoch_us = epoch_us

    def token(self, up: bool, t: float) -> None:
        if up:
            if self.gone_at is not None and self._told:
                self.events.append((EventKind.LEADER_BACK, {"after_s": round(t - self.gone_at, 2)}))
            self.gone_at, self._told = None, False
        elif self.gone_at is None:
            self.gone_at = t
            self._told = self.has_run  # before the mission an absent leader is normal
            if self._told:
                self.events.append((EventKind.LEADER_GONE, {}))

    def mission_start(self, stamp_us: int) -> None:
        """The leader announced a mission start at ``stamp_us`` (its wall clock). The
        announcement of our own start is stamped just before its first running sample and
        read up to ~0.2 s later: only one stamped over 1 s after our epoch is a restart."""
        if self.epoch_us is not None and stamp_us > self.epoch_us + RESTART_MARGIN_US:
            self.restarted = True

    def mission_end(self) -> None:
        if self.has_run:
            self.ended = True

    def poll(self, t: float) -> HoldReason | None:
        """What to hold for now (leader_lost, leader_restarted, mission_end), or None."""
        if self.fired is not None or not self.has_run:
            return None
        if self.ended:
            self.fired = HoldReason.MISSION_END
            self.events.append((EventKind.MISSION_END, {}))
            return self.fired
        if self.restarted:
            self.fired = HoldReason.LEADER_RESTARTED
        elif self.gone_at is not None and t - self.gone_at >= self.loss_s:
            self.fired = HoldReason.LEADER_LOST
        else:
            return None
        after = 0.0 if self.gone_at is None else round(t - self.gone_at, 2)
        self.events.append((EventKind.FAILSAFE, {"what": str(self.fired), "after_s": after}))
        return self.fired

    def refuse_resume(self) -> str:
        """Why a ground ``resume`` must not re-engage now ("" = it may; then the latch is
        cleared). Only a fired failsafe refuses: a resume before or without one is the
        ground's business."""
        if self.fired is None:
            return ""
        if self.ended:
            return "the leader ended the mission"
        if self.restarted:
            return "the leader restarted its mission clock: restart the followers"
        if self.gone_at is not None:
            return "the leader is gone (no leader/alive token)"
        self.fired = None
        return ""

    def take_events(self) -> list[tuple[EventKind, dict[str, Any]]]:
        out, self.events = self.events, []
        return out
