"""Inputs, outputs, configuration and state of the swap-protocol state machine
(swap_protocol.py).

Inputs, outputs and configuration are frozen dataclasses; the phases, the table of allowed
phase changes and the per-transaction records are the machine's state. Indices are 0-based
(agent id = index + 1).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from agent.core.assignment import CRITERIA, SwapRecord
from agent.core.slots import SlotGraph
from agent.core.swap_messages import (
    MAX_CYCLE_LEN,
    Broadcast,
    Decision,
    Message,
    Prepare,
    TxnId,
    Vote,
)
from gscommon.scenario import Scenario

__all__ = ["DEFAULT_MOVE_MARGIN", "TRANSITIONS", "Action", "Committed", "Event",
           "IllegalTransition", "InitiatorTxn", "LocalView", "MoveDoubt", "Moved",
           "OfferedClaims", "Outbox", "ParticipantTxn", "Phase", "Send", "SlotChange",
           "SwapConfig", "SwapTimers", "beats"]


def beats(agent: int, epoch: int, other: int, other_epoch: int) -> bool:
    """Whether ``agent``'s claim at ``epoch`` wins a slot over ``other``'s at
    ``other_epoch``: the total order of claims, the higher epoch, then the lower index
    (``SlotView.holders``; docs/swap-protocol.md "Faults")."""
    return (epoch, -agent) > (other_epoch, -other)

# A move for cost alone must lower the mover's own cost (Algorithm 1's criterion for one
# agent at a goal) by more than this: with the "paper" criterion, |e1|^2 + |e2|^2 of an agent
# at rest relative to the leader is (1 + k1^2) |goal error|^2, so 0.2 is a goal 0.4 m nearer
# at k1 = 0.5 -- well below the goal spacing of the scenarios (1.2-2 m: a vacant goal next to
# an agent's own is never a gain) and well above the cost jitter of a settled agent's
# estimate (< 0.01), so two vacant goals at about the same cost do not make agents hop
# (docs/swap-protocol.md, "Faults").
DEFAULT_MOVE_MARGIN = 0.2


@dataclass(frozen=True)
class SwapTimers:
    """Timer defaults for a 100 Hz field runtime with ms-scale zenoh latency [s]."""

    retransmit_s: float = 0.02  # PREPARE / decision retransmission period
    vote_timeout_s: float = 0.1  # initiator aborts without all votes; max PREPARE age
    lock_ttl_s: float = 0.3  # a member's lock (must exceed vote_timeout_s)
    query_period_s: float = 0.05  # in-doubt partner's QUERY period
    in_doubt_timeout_s: float = 1.0  # partner presumes the initiator crashed after this silence
    ack_timeout_s: float = 1.5  # initiator's AWAIT_ACK (must exceed in_doubt_timeout_s)
    stale_after_s: float = 0.05  # broadcasts older than this are not used
    # how far a broadcast's stamp may lead its publication: the field's estimates carry the
    # validity time of their estimate, up to 1.5 control periods ahead of the tick that sent
    # them (agent/follower.py). "Sent after t" is a stamp above t + this: measured, the
    # previous tick's estimate of an initiator, stamped 10 ms ahead and overtaken by its
    # PREPARE, read as "it aborted" while it committed (docs/swap-protocol.md, "Faults")
    stamp_lead_s: float = 0.02

    def sent_after(self, stamp_s: float, t_s: float) -> bool:
        """Whether a broadcast stamped ``stamp_s`` was surely published after ``t_s``."""
        return stamp_s > t_s + self.stamp_lead_s

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            val = getattr(self, name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                raise ValueError(f"SwapTimers.{name}: expected a positive number, found {val!r}")
        if self.lock_ttl_s <= self.vote_timeout_s:
            raise ValueError("SwapTimers: lock_ttl_s must exceed vote_timeout_s (members must "
                             "still be locked at the commit point)")
        if self.ack_timeout_s <= self.in_doubt_timeout_s:
            raise ValueError("SwapTimers: ack_timeout_s must exceed in_doubt_timeout_s")


@dataclass(frozen=True, eq=False)
class SwapConfig:
    """What every agent knows from the scenario. goals (n, d) [m] by slot; slot_adjacency
    (n, n) 0/1 symmetric; gains k1, k2 of eq. (6)-(7); Algorithm 1's criterion;
    leader_slots (n,) bool, b of each slot (None: no slot is leader-linked; the protocol
    itself never reads them, the slot views it shares with a follower do)."""

    goals: np.ndarray
    slot_adjacency: np.ndarray
    k1: float
    k2: float
    criterion: str = "paper"
    max_swaps: int = 1
    timers: SwapTimers = field(default_factory=SwapTimers)
    leader_slots: np.ndarray | None = None
    move_margin: float = DEFAULT_MOVE_MARGIN  # a move for cost alone must gain more than this
    min_gain: float = 0.0  # a swap must gain more than min_gain e_cur (assignment.improves)
    max_cycle_len: int = 2  # longest exchange initiated (2: pairs; swap_cycles.py for k >= 3)
    graph: SlotGraph = field(init=False, repr=False)  # of slot_adjacency and leader_slots

    @classmethod
    def of(cls, scenario: Scenario, criterion: str | None = None,
           timers: SwapTimers | None = None,
           move_margin: float = DEFAULT_MOVE_MARGIN) -> SwapConfig:
        """The scenario's (``criterion`` default: the scenario's)."""
        a, c = scenario.assignment, scenario.control
        return cls(scenario.goals, scenario.slot_adjacency(), c.k1, c.k2,
                   a.criterion if criterion is None else criterion, a.max_swaps_per_instant,
                   timers or SwapTimers(), scenario.leader_mask(), move_margin, a.min_gain,
                   a.max_cycle_len)

    def __post_init__(self) -> None:
        n = self.goals.shape[0]
        if self.goals.ndim != 2 or self.slot_adjacency.shape != (n, n):
            raise ValueError(f"SwapConfig: expected goals (n, d) and slot_adjacency (n, n), "
                             f"found {self.goals.shape} and {self.slot_adjacency.shape}")
        if self.criterion not in CRITERIA:
            raise ValueError(f"SwapConfig: unknown criterion {self.criterion!r}")
        if not (math.isfinite(self.move_margin) and self.move_margin >= 0):
            raise ValueError(f"SwapConfig.move_margin: expected a number >= 0, found "
                             f"{self.move_margin!r}")
        if not (math.isfinite(self.min_gain) and 0 <= self.min_gain < 1):
            raise ValueError(f"SwapConfig.min_gain: expected a number in [0, 1), found "
                             f"{self.min_gain!r}")
        if not (isinstance(self.max_cycle_len, int) and 2 <= self.max_cycle_len <= MAX_CYCLE_LEN):
            raise ValueError(f"SwapConfig.max_cycle_len: expected an integer in 2..{MAX_CYCLE_LEN},"
                             f" found {self.max_cycle_len!r}")
        object.__setattr__(self, "_goal_rows",
                           tuple(tuple(float(x) for x in g) for g in self.goals))
        object.__setattr__(self, "_adjacent", self.slot_adjacency.astype(bool))
        lead = np.zeros(n, dtype=bool) if self.leader_slots is None else self.leader_slots
        object.__setattr__(self, "graph", SlotGraph(self.slot_adjacency, lead))

    @property
    def n(self) -> int:
        return int(self.goals.shape[0])

    @property
    def goal_rows(self) -> tuple[tuple[float, ...], ...]:
        """``goals`` as tuples of floats (scalar code reads them without numpy)."""
        rows: tuple[tuple[float, ...], ...] = self.__dict__["_goal_rows"]
        return rows

    @property
    def adjacent(self) -> np.ndarray:
        """``slot_adjacency`` as bool (n, n), computed once (what the votes index)."""
        adj: np.ndarray = self.__dict__["_adjacent"]
        return adj


@dataclass(frozen=True, eq=False)
class LocalView:
    """An agent's own state (p, v (d,), est (3, d)) and the newest broadcast of every agent
    it hears. The runtime builds it; the state machine owns the agent's slot and epoch."""

    agent: int
    p: np.ndarray
    v: np.ndarray
    est: np.ndarray
    neighbours: tuple[Broadcast, ...]


@dataclass(frozen=True)
class Send:
    """Send ``msg`` to agent ``dest``. ``reliable``: use the reliable (BLOCK) channel."""

    dest: int
    msg: Message
    reliable: bool = True


@dataclass(frozen=True)
class SlotChange:
    """This agent's own slot changed (goal and control neighbours follow)."""

    t_s: float
    txn: TxnId
    old_slot: int
    new_slot: int
    epoch: int


@dataclass(frozen=True)
class Committed:
    """The commit point of ``txn`` passed at this agent (its initiator): publish the swap."""

    txn: TxnId
    record: SwapRecord


@dataclass(frozen=True)
class Moved:
    """The commit point of the MOVE ``txn`` passed at its initiator, this agent: it left
    ``old_slot`` (now vacant) for the vacant ``new_slot`` at ``epoch``. ``reason``:
    ``conflict`` (its slot was beaten), ``leader`` (more agents get a leader path) or
    ``cost``; ``cost_old``/``cost_new`` its own cost at the two goals (its criterion)."""

    t_s: float
    txn: TxnId
    old_slot: int
    new_slot: int
    epoch: int
    reason: str
    cost_old: float
    cost_new: float

    def as_dict(self) -> dict[str, object]:
        """User-facing form (1-based slot ids), the data of a ``slot_move`` event."""
        return {"t": round(self.t_s, 9), "txn": str(self.txn), "old_slot": self.old_slot + 1,
                "new_slot": self.new_slot + 1, "epoch": self.epoch, "reason": self.reason,
                "cost_old": self.cost_old, "cost_new": self.cost_new}


@dataclass(frozen=True)
class Event:
    """Something worth logging: initiate, abort, applied, lock_expired, in_doubt_timeout,
    ack_timeout, late_commit, conflict, no_vacant_slot."""

    t_s: float
    kind: str
    txn: TxnId | None
    detail: str = ""


Action = Send | SlotChange | Committed | Moved | Event


# ---------------------------------------------------------------------- the machine's state


class IllegalTransition(RuntimeError):
    """The state machine was driven outside its transition table: a bug, not bad input (so
    not a :class:`~gscommon.errors.GoalswapError`: the CLI keeps its traceback)."""


class Phase(enum.Enum):
    IDLE = "idle"
    INITIATING = "initiating"  # coordinator: PREPARE sent, collecting votes
    AWAIT_ACK = "await_ack"  # coordinator: committed, waiting for the partner to apply
    PREPARED = "prepared"  # participant: voted YES, locked (the partner is in doubt)


TRANSITIONS: frozenset[tuple[Phase, Phase]] = frozenset({
    (Phase.IDLE, Phase.INITIATING),  # instant: initiate
    (Phase.INITIATING, Phase.IDLE),  # a NO vote or the vote timeout: abort
    (Phase.INITIATING, Phase.AWAIT_ACK),  # all YES: commit point
    (Phase.AWAIT_ACK, Phase.IDLE),  # partner applied (ack or broadcast) or ack timeout
    (Phase.IDLE, Phase.PREPARED),  # PREPARE accepted: voted YES
    (Phase.PREPARED, Phase.IDLE),  # decision/evidence applied, lock expiry, in-doubt timeout
})


@dataclass
class InitiatorTxn:
    """The initiator's transaction (INITIATING, AWAIT_ACK): its PREPARE, the votes so far,
    the vote (then ack) deadline and the next PREPARE retransmission."""

    prep: Prepare
    deadline: float
    next_retx: float
    votes: dict[int, Vote] = field(default_factory=dict)
    reason: str = ""  # a move's: conflict, leader or cost


@dataclass
class ParticipantTxn:
    """A participant's lock (PREPARED): the PREPARE it voted YES on and its timers."""

    prep: Prepare
    partner: bool  # role: partner (in doubt) or member
    vote: Vote
    expires: float  # member lock expiry
    last_heard: float  # partner: last time anything arrived from the initiator
    next_query: float


@dataclass
class MoveDoubt:
    """A member's lock on a MOVE into ``prep.slot_b`` expired without the outcome: until
    evidence from the mover arrives (a decision, a broadcast sent after the PREPARE) or
    ``until`` passes, the member refuses other moves into that slot (the mover may hold it)."""

    prep: Prepare
    until: float


@dataclass
class Outbox:
    """A decision being retransmitted until each recipient acknowledged or its deadline."""

    decision: Decision
    deadline: dict[int, float]  # recipient -> stop retransmitting
    next_retx: float


class OfferedClaims:
    """(slot b, E_T) of an initiator's aborted swaps: a partner in doubt takes the
    initiator's claim (b, E_T) for the commit, so the initiator must never reach it otherwise
    (a move, another swap). A pair's stays reserved until the initiator's epoch passes it; an
    aborted cycle's is released once every participant has broadcast after the abort without
    its lock (nobody can be in doubt on it then: docs/swap-protocol.md "k-party cycles")."""

    def __init__(self, timers: SwapTimers) -> None:
        self.timers = timers
        self.claims: set[tuple[int, int]] = set()
        self._wait: dict[tuple[int, int], tuple[TxnId, float, set[int]]] = {}

    def add(self, pr: Prepare, t: float) -> None:
        key = (pr.slot_b, pr.new_epoch)
        self.claims.add(key)
        if pr.cycle:
            self._wait[key] = (pr.txn, t, set(pr.participants()))

    def reserved(self, slot: int, epoch: int, my_epoch: int) -> bool:
        """Whether the claim (slot, epoch) is reserved; ``my_epoch``: the initiator's own."""
        if self.claims:
            for k in [k for k in self.claims if k[1] <= my_epoch]:
                self.claims.discard(k)  # its epochs only grow: never again reachable
                self._wait.pop(k, None)
        return (slot, epoch) in self.claims

    def heard(self, b: Broadcast) -> None:
        """A broadcast: the participants of an aborted cycle seen unlocked from it since."""
        for key, (txn, t_abort, left) in list(self._wait.items()):
            if b.agent in left and self.timers.sent_after(b.t_s, t_abort) and b.lock != txn:
                left.discard(b.agent)
                if not left:
                    del self._wait[key]
                    self.claims.discard(key)
