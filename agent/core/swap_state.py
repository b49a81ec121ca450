"""What one agent of the two-phase swap protocol keeps between inputs, and the steps both of
its sides take (swap_protocol.py has the protocol; its theory of operation heads that module).

:class:`SwapState` holds the agent's claim (in the slot view it shares with its follower),
its phase, the transaction it leads (``_coord``, an ``InitiatorTxn``) or is locked in
(``_prep``, a ``ParticipantTxn``; both records are in swap_types.py), the initiator's decision
log and retransmission outbox, the participant's memory of every initiator's last sequence
number and of its in-doubt timeouts, and the MOVE bookkeeping. The initiator side
(swap_initiator.py) and the participant side (swap_participant.py) are its subclasses;
``SwapAgent`` (swap_protocol.py) joins the two with the public inputs and the dispatch table.
Every phase change goes through :meth:`SwapState._goto`, which checks swap_types.TRANSITIONS.
"""

from __future__ import annotations

from agent.core.slots import SlotView
from agent.core.swap_messages import Decision, Prepare, TxnId
from agent.core.swap_types import (
    TRANSITIONS,
    IllegalTransition,
    InitiatorTxn,
    LocalView,
    MoveDoubt,
    OfferedClaims,
    Outbox,
    ParticipantTxn,
    Phase,
    SwapConfig,
)

__all__ = ["SwapState"]


class SwapState:
    """The state of agent ``me``'s protocol machine; the arguments are those of
    ``swap_protocol.SwapAgent``, which documents them."""

    def __init__(self, me: int, slot: int, config: SwapConfig, epoch: int = 0, *,
                 slots: SlotView | None = None, seq0: int = 0) -> None:
        if not (0 <= me < config.n and 0 <= slot < config.n):
            raise ValueError(f"agent {me} / slot {slot} outside 0..{config.n - 1}")
        if slots is None:
            slots = SlotView(config.graph, {me: (slot, epoch)}, me)
        elif slots.me != me or (slots.slot, slots.epoch) != (slot, epoch) \
                or slots.n != config.n:
            raise ValueError(f"agent {me + 1}: the slot view given is not this agent's "
                             f"(slot {slot + 1}, epoch {epoch}): {slots!r}")
        self.me, self.cfg, self.tm = me, config, config.timers
        self.slots = slots
        self.phase = Phase.IDLE
        self._seq = seq0  # the first transaction gets seq0 + 1
        self._coord: InitiatorTxn | None = None
        self._prep: ParticipantTxn | None = None
        self._outbox: dict[TxnId, Outbox] = {}
        self._commit_log: dict[TxnId, Decision] = {}  # committed, partner not known to apply
        self._unapplied: dict[TxnId, set[int]] = {}  # of a logged commit: partners to apply
        self._seen: dict[int, tuple[int, str]] = {}  # initiator -> (last seq, outcome)
        self._timed_out: dict[TxnId, Prepare] = {}  # in-doubt timeouts (for late commits)
        self._conflicts: set[tuple[int, int]] = set()  # (agent, epoch) already reported
        self._move_doubt: dict[int, MoveDoubt] = {}  # slot -> a move into it, outcome unknown
        self._avoid: dict[int, float] = {}  # slot -> until: a member found it held
        self._vacant_since: dict[int, float] = {}  # slot -> first instant seen vacant
        self._beaten_since: dict[int, float] = {}  # agent -> first instant seen beaten
        self._last_absent: frozenset[int] = frozenset()
        self._heard_at: dict[int, float] = {}  # agent -> its last broadcast's arrival
        self._returning: dict[int, float] = {}  # marked absent, heard again: agent -> until
        self._offered = OfferedClaims(self.tm)  # of my aborted swaps: claims I must not reach
        self._out_reported = False  # no_vacant_slot reported for the current loss of my slot
        self.available = True
        self._view: LocalView | None = None
        self.counters: dict[str, int] = {}

    @property
    def slot(self) -> int:
        """This agent's slot (its claim in ``slots``)."""
        return self.slots.slot

    @slot.setter
    def slot(self, value: int) -> None:
        self.slots.move(value, self.slots.epoch)

    @property
    def epoch(self) -> int:
        """The epoch of this agent's claim."""
        return self.slots.epoch

    @epoch.setter
    def epoch(self, value: int) -> None:
        self.slots.move(self.slots.slot, value)

    # ------------------------------------------------------------------ shared steps

    def _goto(self, new: Phase) -> None:
        if (self.phase, new) not in TRANSITIONS:
            raise IllegalTransition(f"agent {self.me + 1}: {self.phase.value} -> {new.value} "
                                    "is not in the transition table")
        self.phase = new

    def _set_view(self, view: LocalView) -> None:
        if view.agent != self.me:
            raise ValueError(f"view of agent {view.agent + 1} given to agent {self.me + 1}")
        self._view = view

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    def _claim(self) -> tuple[int, int]:
        return self.slot, self.epoch

    def _merge(self, agent: int, slot: int, epoch: int) -> None:
        self.slots.learn(agent, slot, epoch)

    def _reserved(self, slot: int, epoch: int) -> bool:
        """Whether my claim (slot, epoch) would be an aborted swap's commit evidence."""
        return self._offered.reserved(slot, epoch, self.epoch)
