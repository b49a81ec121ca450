"""Two-phase swap protocol (Algorithm 1 made distributed): one agent's pure state machine.

Theory of operation
-------------------
Each agent owns its slot claim (slot, epoch). Epochs are Lamport steps: a committed swap T
of alpha (slot a, epoch ea) and beta (slot b, epoch eb) gives alpha (b, E_T) and beta
(a, E_T) with E_T = max(ea, eb) + 1, so an agent's successive claims and a slot's
successive holders both carry strictly increasing epochs. Anyone reconciles occupancy from
estimate broadcasts: per agent keep the claim with the highest epoch; per slot the fresh
claimant with the highest epoch holds it.

1. At an assignment instant an idle agent runs Algorithm 1 on its latest broadcasts (the
   greedy of ``select_swaps`` on itself and the agents it hears, swap_select.py); for a
   selected pair the lower index initiates: it locks itself (INITIATING) and sends PREPARE
   to the partner beta and every m in N_bar_alpha u N_bar_beta - {alpha, beta}. Where no pair
   improves it may initiate a k-party cycle instead (swap_cycles.py): PREPARE then names
   every partner, each takes the next one's slot.
2. Every partner re-evaluates the criterion with its own fresh state and re-checks
   Assumption 6 and its claim; every m checks its claim and that it hears its new
   neighbours (swap_vote.py). YES locks it (PREPARED).
3. Commit point: alpha, holding YES from every participant, takes (b, E_T), E_T = one above
   every mover's epoch, logs the decision until every partner applied it, sends COMMIT and
   waits (AWAIT_ACK). Any NO or the vote timeout: ABORT to all (presumed abort).
4. The partners are in doubt; each resolves only on evidence: the decision, alpha's QUERY
   answer, alpha's broadcast (b, E_T) -- or in a cycle another partner's new claim at E_T --
   or, after hearing nothing from alpha for ``in_doubt_timeout_s``, presumes a crash and
   aborts, fencing its claim to E_T + 1 (2PC's blocking problem, settled by a
   failure-detection assumption). Members' locks expire: their slots never change.
5. MOVE into a vacant slot (no partner; "Faults" in the docs): the holders of the slots
   adjacent to a and to v vote; all YES (or none to ask) is the commit point. An
   unavailable agent never initiates and refuses every PREPARE.

The full rules, the safety claim and what is tested: docs/swap-protocol.md.

What every estimate broadcast must carry is ``Broadcast`` (swap_messages.py). The runtime
fills slot/epoch/lock from ``SwapAgent.slot``/``.epoch``/``.lock`` (or calls
:meth:`SwapAgent.broadcast`) and passes every broadcast it receives to :meth:`on_broadcast`.

Messages may be lost, duplicated, reordered: retransmission is driven by timers, every
handler is idempotent (per initiator the last sequence number seen and its outcome are
kept, so a late PREPARE never re-locks), and a decision never undoes an applied one.

Inputs: :meth:`on_instant`, :meth:`on_tick`, :meth:`on_message`, :meth:`on_broadcast`, all
taking the time ``t`` [s] of the agent's clock; outputs: lists of :class:`Send`,
:class:`SlotChange`, :class:`Committed` and :class:`Event`. The (phase, input) dispatch and
the allowed phase changes are the tables ``DISPATCH`` (at the end of this module) and
``TRANSITIONS`` (swap_types.py, with the phases and the per-transaction records); leaving them
raises :class:`IllegalTransition`. This module has the inputs, the queries and the dispatch;
the handlers live with their side, over the state of swap_state.py: the initiator's (steps 1,
3, 5) in swap_initiator.py, the participants' (steps 2, 4) in swap_participant.py, and
:class:`SwapAgent` joins the two. Step 2's vote is swap_vote.py. Indices are 0-based (agent
id = index + 1).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from agent.core.swap_initiator import InitiatorSide
from agent.core.swap_messages import (
    Ack,
    Broadcast,
    Decision,
    Message,
    Prepare,
    Query,
    TxnId,
    Vote,
    fits_swarm,
)
from agent.core.swap_participant import ParticipantSide
from agent.core.swap_types import (
    TRANSITIONS,
    Action,
    Committed,
    Event,
    IllegalTransition,
    LocalView,
    Moved,
    Phase,
    Send,
    SlotChange,
    SwapConfig,
    SwapTimers,
)
from agent.core.swap_vote import fresh_broadcasts, local_picture

# The types are re-exported: ``from agent.core.swap_protocol import ...`` is the public API.
__all__ = ["Action", "Broadcast", "Committed", "DISPATCH", "Event", "IllegalTransition",
           "LocalView", "Moved", "Phase", "Send", "SlotChange", "SwapAgent", "SwapConfig",
           "SwapTimers", "TRANSITIONS"]


# DISPATCH, (phase, input) -> handler, is at the end of the module: it names the methods.

_KIND = {Prepare: "prepare", Vote: "vote", Decision: "decision", Ack: "ack", Query: "query"}


class SwapAgent(InitiatorSide, ParticipantSide):
    """The protocol state machine of agent ``me`` (index), starting in ``slot`` at ``epoch``.

    Its claims live in ``slots`` (agent/core/slots.py): its own, which only this machine
    changes, and the newest it has learnt of the others (broadcasts, decisions). A follower
    passes its own slot view so that both read one picture; by default the machine starts
    one knowing only its own claim (it then never moves: a move needs every claim known).
    ``available`` False (its vehicle cannot fly): it initiates nothing and refuses every
    PREPARE. ``seq0``: a restarted agent's transactions must be numbered above its previous
    incarnation's, which the others remember (a lower one is refused as ``old``): e.g. the
    wall-clock milliseconds at start."""

    # ------------------------------------------------------------------ public inputs

    @property
    def lock(self) -> TxnId | None:
        """The transaction this agent is engaged in (broadcast as ``lock``), or None."""
        if self._coord is not None:
            return self._coord.prep.txn
        if self._prep is not None:
            return self._prep.prep.txn
        return None

    @property
    def has_timed_out(self) -> bool:
        """Whether an in-doubt timeout awaits a late commit (every broadcast of its
        initiator matters then)."""
        return bool(self._timed_out)

    def on_instant(self, t: float, view: LocalView) -> list[Action]:
        """An assignment instant t_k: maybe initiate a swap (Algorithm 1 Step 1)."""
        self._set_view(view)
        return self._dispatch("instant", t, None)

    def on_tick(self, t: float, view: LocalView | None = None) -> list[Action]:
        """Timers: retransmission, vote timeout, lock expiry, in-doubt resolution."""
        if view is not None:
            self._set_view(view)
        out = self._dispatch("tick", t, None)
        return out + self._tick_outbox(t) if self._outbox else out

    def on_message(self, t: float, msg: Message, view: LocalView | None = None) -> list[Action]:
        """A protocol message addressed to this agent (any order, any number of copies)."""
        if view is not None:
            self._set_view(view)
        src = msg.src
        if not 0 <= src < self.cfg.n or src == self.me:
            self._count("ignored_src")
            return []
        if isinstance(msg, Prepare | Decision) and not fits_swarm(msg, self.cfg.n):
            self._count("ignored_range")  # an agent or slot of another swarm
            return []
        p = self._prep
        if p is not None and p.partner and src == p.prep.txn.initiator:
            p.last_heard = t
        return self._dispatch(_KIND[type(msg)], t, msg)

    def on_broadcast(self, t: float, b: Broadcast) -> list[Action]:
        """An estimate broadcast from another agent: reconcile claims, resolve doubt."""
        if not 0 <= b.agent < self.cfg.n or b.agent == self.me or not 0 <= b.slot < self.cfg.n:
            self._count("ignored_broadcast")
            return []
        self._merge(b.agent, b.slot, b.epoch)
        self.heard(t, b.agent)
        if self._move_doubt:  # the mover's claim after its PREPARE tells how its move ended
            for k, d in list(self._move_doubt.items()):
                if d.prep.src == b.agent and self.tm.sent_after(b.t_s, d.prep.t_s):
                    del self._move_doubt[k]
        self._offered.heard(b)
        out = self._dispatch("broadcast", t, b)
        if self._timed_out:  # an initiator given up on shows it committed after all
            for txn, pr in list(self._timed_out.items()):
                if pr.src == b.agent and (b.slot, b.epoch) == (pr.slot_b, pr.new_epoch):
                    out += self._timed_out_commit(t, txn) or []
        if (self.phase is Phase.IDLE and b.slot == self.slot and b.lock is None
                and b.epoch >= self.epoch and (b.agent, b.epoch) not in self._conflicts
                and self.available and self.slots.present(b.agent)):
            # Two settled agents claim one slot: only after the failure-detection assumption
            # was violated (a partition), a restart or a forgery (docs/swap-protocol.md,
            # "Faults"); the loser moves at its next instant. Report it once per claim.
            self._conflicts.add((b.agent, b.epoch))
            out.append(Event(t, "conflict", None, f"agent {b.agent + 1} also claims slot "
                             f"{b.slot + 1} (epoch {b.epoch}, mine {self.epoch})"))
        return out

    def forget(self, agent: int) -> None:
        """``agent``'s process is gone (its liveliness token went): forget its claim
        (``SlotView.forget``) and its last transaction number, so that a restarted process,
        whose numbering starts again, is not refused as ``old``. A PREPARE still in flight
        from the old process is refused anyway: by then it is older than the vote timeout
        (``late``), a restart takes seconds."""
        if agent == self.me:
            return
        self._seen.pop(agent, None)
        self.slots.forget(agent)

    def heard(self, t: float, agent: int) -> None:
        """A broadcast of ``agent`` arrived (``on_broadcast`` calls it; a runtime that feeds
        only some broadcasts to the machine calls it for the others). One that the view
        marks absent and that was silent for longer than ``stale_after_s`` (or never heard
        before) is *returning* (a healed partition: its broadcasts come back before its
        liveliness marks do) for ``in_doubt_timeout_s``, or until it is marked present;
        one that never went silent (a vehicle that cannot fly keeps broadcasting) is not.
        Its claim then counts in the votes (``swap_vote.superseded_member``;
        docs/swap-protocol.md "Partitions and Assumption 6")."""
        if not 0 <= agent < self.cfg.n or agent == self.me:
            return
        prev = self._heard_at.get(agent)
        self._heard_at[agent] = t
        if not self.slots.present(agent) and (prev is None
                                              or t - prev > self.tm.stale_after_s):
            self._returning[agent] = t + self.tm.in_doubt_timeout_s

    # ------------------------------------------------------------------ public queries

    def broadcast(self, t: float, view: LocalView) -> Broadcast:
        """This agent's estimate broadcast (the fields the protocol needs)."""
        heard = frozenset(b.agent for b in fresh_broadcasts(t, view, self.me, self.cfg))
        return Broadcast(self.me, t, self.slot, self.epoch, self.lock, view.p, view.v,
                         view.est, heard)

    def may_move(self) -> bool:
        """Whether an assignment instant may start a MOVE (or report ``no_vacant_slot``): an
        idle, available machine whose slot view knows every present claim and has a vacant slot or
        beats this agent's own claim. Cheap (the view caches its holders)."""
        s = self.slots
        if not self.available or self.phase is not Phase.IDLE:
            return False
        return s.beaten_by() is not None or (s.knows_present_claims() and bool(s.vacant()))

    def claim_of(self, agent: int) -> tuple[int, int] | None:
        """The newest (slot, epoch) known for ``agent`` (its own for this agent)."""
        return self.slots.claim(agent)

    def occupancy(self, t: float, view: LocalView) -> dict[int, int]:
        """slot -> agent among this agent and the fresh agents of ``view`` (highest epoch)."""
        return local_picture(t, view, self.slots, self.cfg).holders()

    def check_invariants(self) -> None:
        """Raise AssertionError when the internal state is inconsistent (used by tests)."""
        ph = self.phase
        assert (ph is Phase.IDLE) == (self._coord is None and self._prep is None), ph
        assert (ph in (Phase.INITIATING, Phase.AWAIT_ACK)) == (self._coord is not None), ph
        assert (ph is Phase.PREPARED) == (self._prep is not None), ph
        if self._coord is not None:
            pr = self._coord.prep
            assert pr.txn.initiator == self.me
            assert (pr.txn in self._commit_log) == (ph is Phase.AWAIT_ACK), ph
            if ph is Phase.AWAIT_ACK:
                assert (self.slot, self.epoch) == (pr.slot_b, pr.new_epoch)
            else:
                assert (self.slot, self.epoch) == (pr.slot_a, pr.epoch_a)
        if self._prep is not None:
            assert self._prep.vote.yes and self.me in self._prep.prep.participants()
        assert all(txn.initiator == self.me for txn in self._commit_log)
        assert 0 <= self.slot < self.cfg.n and self.epoch >= 0

    # ------------------------------------------------------------------ machinery

    def _dispatch(self, event: str, t: float, arg: object) -> list[Action]:
        return DISPATCH[(self.phase, event)](self, t, arg)

    def _nothing(self, t: float, arg: object) -> list[Action]:
        return []


# The handlers are the unbound methods (``handler(agent, t, arg)``), so a typo is a name error
# at import and mypy checks every entry's signature.
Handler = Callable[[SwapAgent, float, Any], list[Action]]
_A = SwapAgent
_EVENTS = ("instant", "tick", "broadcast", "prepare", "vote", "decision", "ack", "query")
_P = Phase
DISPATCH: dict[tuple[Phase, str], Handler] = {
    (_P.IDLE, "instant"): _A._initiate,
    (_P.INITIATING, "instant"): _A._nothing, (_P.AWAIT_ACK, "instant"): _A._nothing,
    (_P.PREPARED, "instant"): _A._nothing,
    (_P.IDLE, "tick"): _A._nothing, (_P.INITIATING, "tick"): _A._tick_initiating,
    (_P.AWAIT_ACK, "tick"): _A._tick_await, (_P.PREPARED, "tick"): _A._tick_prepared,
    (_P.IDLE, "broadcast"): _A._nothing, (_P.INITIATING, "broadcast"): _A._nothing,
    (_P.AWAIT_ACK, "broadcast"): _A._bcast_await, (_P.PREPARED, "broadcast"): _A._bcast_prepared,
    (_P.IDLE, "prepare"): _A._prepare_idle, (_P.INITIATING, "prepare"): _A._prepare_busy,
    (_P.AWAIT_ACK, "prepare"): _A._prepare_busy, (_P.PREPARED, "prepare"): _A._prepare_busy,
    (_P.IDLE, "vote"): _A._nothing, (_P.INITIATING, "vote"): _A._vote,
    (_P.AWAIT_ACK, "vote"): _A._nothing, (_P.PREPARED, "vote"): _A._nothing,
    (_P.IDLE, "decision"): _A._decision_other, (_P.INITIATING, "decision"): _A._decision_other,
    (_P.AWAIT_ACK, "decision"): _A._decision_other,
    (_P.PREPARED, "decision"): _A._decision_prepared,
    (_P.IDLE, "ack"): _A._ack_outbox, (_P.INITIATING, "ack"): _A._ack_outbox,
    (_P.AWAIT_ACK, "ack"): _A._ack_await, (_P.PREPARED, "ack"): _A._ack_outbox,
    (_P.IDLE, "query"): _A._query, (_P.INITIATING, "query"): _A._query,
    (_P.AWAIT_ACK, "query"): _A._query, (_P.PREPARED, "query"): _A._query,
}
assert set(DISPATCH) == {(p, e) for p in Phase for e in _EVENTS}
