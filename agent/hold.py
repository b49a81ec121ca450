"""What holds the follower's vehicle and why, as a pure decision: the ground's commands
(``pause``, ``resume``, ``hold``, ``land``, ``rtl``, ``start``) and the leader watch's
failsafe holds.

Events in, with the time passed in: :meth:`HoldControl.on_command` (a ground command, with
the offboard supervisor's state and the vehicle's last heartbeat),
:meth:`HoldControl.on_leader_decision` (what agent/leader_watch.py decided),
:meth:`HoldControl.retry` and :meth:`HoldControl.settle` (the telemetry loop, ~10 Hz).
Actions out: the acknowledgement (now, or from ``settle`` once the vehicle did it), the
MAVLink command (``hold``/``land``) to send the vehicle, whether to re-engage OFFBOARD (and
re-arm first), and :meth:`HoldControl.vehicle_state`, the state telemetry reports.

Rules. The ack of ``resume``, ``hold``, ``land`` and ``rtl`` says what the *vehicle* did,
from its heartbeat, not that the agent accepted: ``resume`` is answered ``ok`` (detail
``offboard``) once the vehicle is armed in OFFBOARD, ``hold``/``land``/``rtl`` once a
heartbeat shows the mode asked for (AUTO.LOITER / AUTO.LAND / AUTO.RTL; a land or return
that ended disarmed on the ground counts); a heartbeat in another mode (the one from before
the command) answers nothing; ``failed: ...`` (not ok) when it is not there within
``settle_s``. Before take-off (the vehicle never was in OFFBOARD) ``hold``, ``land`` and
``rtl`` keep it on the ground: the start-up stops (agent/offboard.py ``hold_on_ground``: no
arming, an armed vehicle is disarmed), the answer says so at once and telemetry reports
``ground_hold``; ``resume`` lets the start-up go on. After take-off, a vehicle that is
disarmed (landed) is sent nothing: ``hold``/``land`` answer that it is on the ground,
``rtl`` is denied (nothing to return; ``resume --arm`` flies it again). A ``resume`` on a disarmed
vehicle answers ``failed: disarmed`` at once and changes nothing, unless the command carries
``arm`` (``goalswap command resume --arm``): then the agent arms it and re-enters OFFBOARD
and the answer follows what happened. That is PX4/MAVSDK practice: a vehicle that came back
disarmed (a restarted autopilot or plant, an auto-disarm) is armed only when a ground
station asks for it explicitly; a companion computer never re-arms on its own. A ``resume``
with no link to the vehicle fails at once (``failed: no vehicle link``).
A ground station that missed an ack repeats the command with the same sequence number: it
is not acted on twice, and answered with the first answer (or not yet, while the vehicle's
outcome is pending). ``resume`` is refused
while the leader watch says re-engaging would fly without (or against) a reference. A hold
the vehicle has not followed yet (still in OFFBOARD) is re-sent every ``retry_s``, at most
``max_retries`` times: ACKs can be lost, the heartbeat shows what the vehicle does. A hold
in place (ground or failsafe) is not replaced by a later failsafe; a mission end always
holds, whatever ``--leader-loss-action`` says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from agent.offboard import (
    PX4_MAIN_AUTO,
    PX4_SUB_LAND,
    PX4_SUB_LOITER,
    PX4_SUB_RTL,
    OffboardState,
    VehicleStatus,
)
from gscommon.kinds import HoldCommand, HoldReason, VehicleState

__all__ = ["Answer", "CommandOutcome", "Hold", "HoldControl"]

_NO_LINK = frozenset({OffboardState.WAIT_HEARTBEAT, OffboardState.LINK_LOST,
                      OffboardState.STOPPING, OffboardState.STOPPED})
# the start-up's own states (it goes on by itself), and where a vehicle that never was in
# OFFBOARD can be (a failed arming, a link lost before take-off)
_STARTUP = frozenset({OffboardState.WAIT_HEARTBEAT, OffboardState.STREAMING,
                      OffboardState.ARMING, OffboardState.REQUEST_OFFBOARD})
_BEFORE_TAKEOFF = _STARTUP | {OffboardState.FAILED, OffboardState.LINK_LOST}
_HOLDS = ("hold", "land", "rtl")
_WANTED_SUB = {"hold": PX4_SUB_LOITER, "land": PX4_SUB_LAND, "rtl": PX4_SUB_RTL}
_VERB = {"hold": "holding", "land": "landing", "rtl": "returning"}


@dataclass(frozen=True)
class Hold:
    cmd: HoldCommand
    reason: HoldReason


@dataclass(frozen=True)
class CommandOutcome:
    """What to do about one ground command: ack it with (``ok``, ``detail``) now, unless
    ``wait`` (:meth:`HoldControl.settle` answers once the vehicle did it); unless it is a
    ``repeat`` log it, ``send`` the vehicle a hold/land/rtl, ``resume`` OFFBOARD (``arm``:
    arm the vehicle first), ``ground``: stop the start-up before take-off
    (OffboardSupervisor.hold_on_ground)."""

    ok: bool = True
    detail: str = ""
    repeat: bool = False
    send: HoldCommand | None = None
    resume: bool = False
    arm: bool = False
    wait: bool = False
    ground: bool = False


@dataclass(frozen=True)
class Answer:
    """A command's acknowledgement: ``ok`` and what the vehicle did (``detail``)."""

    cmd: str
    seq: int
    ok: bool
    detail: str


@dataclass(frozen=True)
class _Pending:
    cmd: str
    seq: int
    until_s: float
    arm: bool


@dataclass
class HoldControl:
    assignment_enabled: bool  # the scenario's [assignment] enabled and not --no-ga
    leader_loss_action: str = "hold"  # --leader-loss-action: hold | land | none
    retry_s: float = 1.0
    max_retries: int = 5
    settle_s: float = 3.0  # a resume/hold/land the vehicle has not followed by then: failed
    hold: Hold | None = None
    retries: int = 0
    assignment_on: bool = field(init=False)
    _sent_s: float = 0.0
    _last_cmd: tuple[int, str] = (-1, "")
    _last_answer: Answer | None = None
    _pending: _Pending | None = None
    on_ground: bool = False  # a ground hold before take-off is in place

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

    def on_command(self, cmd: str, seq: int, t: float, refuse_resume: Callable[[], str],
                   state: OffboardState, status: VehicleStatus | None,
                   arm: bool = False, flew: bool = True) -> CommandOutcome:
        """A ground command, with the supervisor's ``state`` and the vehicle's last
        heartbeat (``status``, None before the first); ``refuse_resume``
        (LeaderWatch.refuse_resume) is asked only for a new ``resume``: why it must not
        re-engage now, "" if it may. ``arm``: the command's re-arm flag (``resume``);
        ``flew``: the vehicle has been in OFFBOARD (OffboardSupervisor.flew)."""
        if (seq, cmd) == self._last_cmd:
            pend = self._pending
            if pend is not None and (pend.seq, pend.cmd) == (seq, cmd):
                return CommandOutcome(repeat=True, wait=True)  # the vehicle's answer is due
            last = self._last_answer
            if last is not None and (last.seq, last.cmd) == (seq, cmd):
                return CommandOutcome(last.ok, last.detail, repeat=True)
            return CommandOutcome(repeat=True, detail="repeat")
        self._last_cmd = (seq, cmd)
        out = self._decide(cmd, seq, t, refuse_resume, state, status, arm, flew)
        if out.wait:
            self._pending = _Pending(cmd, seq, t + self.settle_s, out.arm)
        else:
            self._answered(Answer(cmd, seq, out.ok, out.detail))
        return out

    def _answered(self, answer: Answer) -> Answer:
        self._last_answer, self._pending = answer, None
        return answer

    def _decide(self, cmd: str, seq: int, t: float, refuse_resume: Callable[[], str],
                state: OffboardState, status: VehicleStatus | None,
                arm: bool, flew: bool) -> CommandOutcome:
        before_takeoff = not flew and state in _BEFORE_TAKEOFF
        if cmd == "pause":
            self.assignment_on = False
        elif cmd == "resume":
            return self._resume(refuse_resume, state, status, arm, before_takeoff)
        elif cmd in _HOLDS:
            return self._hold(cmd, t, state, status, before_takeoff)
        elif cmd == "start":
            return CommandOutcome(detail="start is the leader's")
        return CommandOutcome()

    def _resume(self, refuse_resume: Callable[[], str], state: OffboardState,
                status: VehicleStatus | None, arm: bool,
                before_takeoff: bool) -> CommandOutcome:
        """``resume``: re-engage OFFBOARD, or (before take-off) let the start-up go on."""
        if why := refuse_resume():
            return CommandOutcome(ok=False, detail=why)
        if self.on_ground or (before_takeoff and state in _STARTUP):
            held, self.on_ground, self.hold = self.on_ground, False, None
            self.assignment_on = self.assignment_enabled
            return CommandOutcome(resume=held, detail=(
                ("ground hold released: " if held else "nothing held: ")
                + f"start-up under way ({state.value}, not taken off yet)"))
        if state in _NO_LINK or status is None:
            return CommandOutcome(ok=False, detail=f"failed: no vehicle link ({state.value})")
        if not status.armed and not arm:
            return CommandOutcome(ok=False, detail="failed: disarmed (resume --arm arms "
                                                   "it and re-enters offboard)")
        self.assignment_on = self.assignment_enabled
        self.hold = None
        if state is OffboardState.OFFBOARD and status.armed:
            return CommandOutcome(detail="offboard", resume=True)
        return CommandOutcome(resume=True, arm=not status.armed, wait=True)

    def _hold(self, cmd: str, t: float, state: OffboardState, status: VehicleStatus | None,
              before_takeoff: bool) -> CommandOutcome:
        """``hold``/``land``/``rtl``: keep a vehicle that has not taken off on the ground;
        nothing to a landed, disarmed one; else send it and wait for the mode."""
        if before_takeoff:
            self._start(HoldCommand(cmd), HoldReason.COMMANDED, t)
            self.on_ground = True
            where = ("disarmed" if status is not None and not status.armed else
                     "armed: disarming" if status is not None else "no heartbeat yet")
            return CommandOutcome(ground=True, detail=(
                f"held on the ground: not taken off ({state.value}, {where}); start-up "
                "stopped, `resume` continues it"))
        if status is not None and not status.armed:
            self._start(HoldCommand(cmd), HoldReason.COMMANDED, t)
            if cmd == "rtl":
                return CommandOutcome(ok=False, detail=(
                    "denied: disarmed on the ground (resume --arm flies it again)"))
            return CommandOutcome(detail=f"on the ground, disarmed ({_mode_name(status)})")
        send = self._start(HoldCommand(cmd), HoldReason.COMMANDED, t)
        if (status is not None and _reached(cmd, status)
                and state is not OffboardState.OFFBOARD):
            return CommandOutcome(send=send, detail=_mode_text(status, cmd))
        return CommandOutcome(send=send, wait=True)

    def settle(self, t: float, state: OffboardState,
               status: VehicleStatus | None) -> Answer | None:
        """The answer of a command waiting for the vehicle, once it is known: what the
        heartbeat shows, or ``failed: ...`` after ``settle_s`` (None: still waiting, or
        nothing waits)."""
        p = self._pending
        if p is None:
            return None
        armed = status is not None and status.armed
        if p.cmd == "resume":
            if state is OffboardState.OFFBOARD and armed:
                return self._answered(Answer(p.cmd, p.seq, True,
                                             "offboard (re-armed)" if p.arm else "offboard"))
            if not armed and not p.arm and status is not None:
                return self._answered(Answer(p.cmd, p.seq, False, "failed: disarmed"))
            if state is OffboardState.FAILED:
                return self._answered(Answer(p.cmd, p.seq, False, "failed: the vehicle did "
                                             "not " + ("arm or " if p.arm else "")
                                             + "enter offboard"))
        elif (status is not None and _reached(p.cmd, status)
              and state is not OffboardState.OFFBOARD):
            return self._answered(Answer(p.cmd, p.seq, True, _mode_text(status, p.cmd)))
        if t < p.until_s:
            return None
        want = "in offboard" if p.cmd == "resume" else _VERB[p.cmd]
        mode = (f", mode {status.main_mode}.{status.sub_mode}, armed={status.armed}"
                if status is not None else ", no heartbeat")
        return self._answered(Answer(p.cmd, p.seq, False, f"failed: not {want} after "
                                     f"{self.settle_s:g} s ({state.value}{mode})"))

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

    def vehicle_state(self, state: OffboardState, taken_over: bool = False) -> VehicleState:
        """What telemetry reports: a vehicle out of OFFBOARD because we asked
        (``<cmd>_<reason>``, not the failsafe ``lost_offboard``), one we asked that has not
        switched yet (``offboard_<cmd>_pending``), one held on the ground before take-off
        (``ground_hold``), one a ground station or RC took out of OFFBOARD while our
        setpoints flowed (``taken_over``: OffboardSupervisor.taken_over), else the
        supervisor's state."""
        if self.on_ground:
            return VehicleState.GROUND_HOLD
        h = self.hold
        if h is not None and state is OffboardState.LOST_OFFBOARD:
            return VehicleState.held(h.cmd, h.reason)
        if h is not None and state is OffboardState.OFFBOARD:
            return VehicleState.pending(h.cmd)
        if h is None and taken_over and state is OffboardState.LOST_OFFBOARD:
            return VehicleState.TAKEN_OVER
        return VehicleState(state.value)


def _reached(cmd: str, status: VehicleStatus) -> bool:
    """The heartbeat shows what ``cmd`` (hold/land/rtl) asked for: its AUTO mode, or, for a
    land or a return, the vehicle landed and disarmed (the plant and PX4 then show
    AUTO.LOITER)."""
    if cmd in ("land", "rtl") and not status.armed:
        return True
    ok = {_WANTED_SUB[cmd]} | ({PX4_SUB_LAND} if cmd == "rtl" else set())  # RTL ends in LAND
    return status.main_mode == PX4_MAIN_AUTO and status.sub_mode in ok


_MODE_NAMES = {PX4_SUB_LOITER: "AUTO.LOITER", PX4_SUB_LAND: "AUTO.LAND", PX4_SUB_RTL: "AUTO.RTL"}


def _mode_name(status: VehicleStatus) -> str:
    if status.main_mode == PX4_MAIN_AUTO and status.sub_mode in _MODE_NAMES:
        return _MODE_NAMES[status.sub_mode]
    return f"mode {status.main_mode}.{status.sub_mode}"


def _mode_text(status: VehicleStatus, cmd: str) -> str:
    """What the vehicle does, from a heartbeat that shows it reached what ``cmd`` asked."""
    if not status.armed:
        return f"landed, disarmed ({_mode_name(status)})"
    if cmd == "rtl" and status.sub_mode == PX4_SUB_LAND:  # RTL lands once above home
        return "back above home, landing (AUTO.LAND)"
    verb = {PX4_SUB_LOITER: "holding", PX4_SUB_LAND: "landing", PX4_SUB_RTL: "returning"}
    return f"{verb.get(status.sub_mode, 'in')} ({_mode_name(status)})"
