"""What holds the follower's vehicle and why, as a pure decision: the ground's commands
(``pause``, ``resume``, ``hold``, ``land``, ``start``) and the leader watch's failsafe holds.

Events in, with the time passed in: :meth:`HoldControl.on_command` (a ground command),
:meth:`HoldControl.on_leader_decision` (what agent/leader_watch.py decided) and
:meth:`HoldControl.retry` (the telemetry loop, ~10 Hz). Actions out: the acknowledgement,
the MAVLink command (``hold``/``land``) to send the vehicle, whether to re-engage OFFBOARD,
and :meth:`HoldControl.vehicle_state`, the state telemetry reports.

Rules. A ground station that missed an ack repeats the command with the same sequence
number: it is acked again (detail ``repeat``) and not acted on twice. ``resume`` is refused
while the leader watch says re-engaging would fly without (or against) a reference. A hold
the vehicle has not followed yet (still in OFFBOARD) is re-sent every ``retry_s``, at most
``max_retries`` times: ACKs can be lost, the heartbeat shows what the vehicle does. A hold
in place (ground or failsafe) is not replaced by a later failsafe; a mission end always
holds, whatever ``--leader-loss-action`` says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from agent.offboard import OffboardState
from gscommon.kinds import HoldCommand, HoldReason, VehicleState

__all__ = ["CommandOutcome", "Hold", "HoldControl"]


@dataclass(frozen=True)
class Hold:
    cmd: HoldCommand
    reason: HoldReason


@dataclass(frozen=True)
class CommandOutcome:
    """What to do about one ground command: ack it with (``ok``, ``detail``); unless it is
    a ``repeat`` log it, ``send`` the vehicle a hold/land, ``resume`` OFFBOARD."""

    ok: bool = True
    detail: str = ""
    repeat: bool = False
    send: HoldCommand | None = None
    resume: bool = False


@dataclass
class HoldControl:
    assignment_enabled: bool  # the scenario's [assignment] enabled and not --no-ga
    leader_loss_action: str = "hold"  # --leader-loss-action: hold | land | none
    retry_s: float = 1.0
    max_retries: int = 5
    hold: Hold | None = None
    retries: int = 0
    assignment_on: bool = field(init=False)
    _sent_s: float = 0.0
    _last_cmd: tuple[int, str] = (-1, "")

    def __post_init__(self) -> None:
        self.assignment_on = self.assignment_enabled

    @property
    def holding(self) -> bool:
        return self.hold is not None

    def flies_formation(self, offboard: bool) -> bool:
        """The formation's command reaches the vehicle: it is in OFFBOARD and nothing of
        ours holds it."""
        return offboard and self.hold is None

    def _start(self, cmd: HoldCommand, reason: HoldReason, t: float) -> HoldCommand:
        self.hold = Hold(cmd, reason)
        self._sent_s, self.retries = t, 0
        return cmd

    def on_command(self, cmd: str, seq: int, t: float,
                   refuse_resume: Callable[[], str]) -> CommandOutcome:
        """A ground command; ``refuse_resume`` (LeaderWatch.refuse_resume) is asked only for
        a new ``resume``: why it must not re-engage now, "" if it may."""
        if (seq, cmd) == self._last_cmd:
            return CommandOutcome(repeat=True, detail="repeat")
        self._last_cmd = (seq, cmd)
        if cmd == "pause":
            self.assignment_on = False
        elif cmd == "resume":
            if why := refuse_resume():
                return CommandOutcome(ok=False, detail=why)
            self.assignment_on = self.assignment_enabled
            self.hold = None
            return CommandOutcome(resume=True)
        elif cmd in ("hold", "land"):
            return CommandOutcome(send=self._start(HoldCommand(cmd), HoldReason.COMMANDED, t))
        elif cmd == "start":
            return CommandOutcome(detail="start is the leader's")
        return CommandOutcome()

    def on_leader_decision(self, what: HoldReason, t: float) -> HoldCommand | None:
        """The leader watch fired (leader lost or restarted, mission ended): the command to
        send the vehicle, or None (``--leader-loss-action none``, or a hold in place)."""
        if what is HoldReason.MISSION_END:
            action = HoldCommand.HOLD
        elif self.leader_loss_action == "none":
            return None
        else:
            action = HoldCommand(self.leader_loss_action)
        if self.holding:
            return None
        return self._start(action, what, t)

    def retry(self, t: float, state: OffboardState) -> HoldCommand | None:
        """The hold/land to send again now: the vehicle is still in OFFBOARD ``retry_s``
        after the last try (at most ``max_retries`` times)."""
        h = self.hold
        if (h is None or state is not OffboardState.OFFBOARD or t - self._sent_s < self.retry_s
                or self.retries >= self.max_retries):
            return None
        self.retries += 1
        self._sent_s = t
        return h.cmd

    def vehicle_state(self, state: OffboardState) -> VehicleState:
        """What telemetry reports: a vehicle out of OFFBOARD because we asked
        (``<cmd>_<reason>``, not the failsafe ``lost_offboard``), one we asked that has not
        switched yet (``offboard_<cmd>_pending``), else the supervisor's state."""
        h = self.hold
        if h is not None and state is OffboardState.LOST_OFFBOARD:
            return VehicleState.held(h.cmd, h.reason)
        if h is not None and state is OffboardState.OFFBOARD:
            return VehicleState.pending(h.cmd)
        return VehicleState(state.value)
