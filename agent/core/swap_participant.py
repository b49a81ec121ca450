"""The participants' side of the two-phase swap protocol: steps 2 and 4 of swap_protocol.py.

A partner (it changes slot) or member (a neighbour whose control neighbours change) answers a
PREPARE once per transaction: per initiator the last sequence number seen and its outcome are
kept (``_seen``), so a duplicate gets the same answer and a late one never re-locks. The vote
itself is swap_vote.py; YES locks the agent (PREPARED). A member's lock expires after
``lock_ttl_s``: its slot never changes. A partner is in doubt and resolves only on evidence:
the decision, the initiator's answer to its QUERY (every ``query_period_s``), the
initiator's broadcast claim (b, E_T) -- in a cycle, another mover's new claim at E_T -- or,
after hearing nothing from the initiator for ``in_doubt_timeout_s``, it presumes a crash,
aborts and fences its claim to E_T + 1; a commit shown after that is applied late, at
E_T + 2, while the fenced claim still stands (:meth:`ParticipantSide._late_commit`).
A decision for a transaction this agent is not locked in still teaches the new claims.
Agents heard again while still marked absent (``returning``, a healed partition) count in
the vote. The handlers are entries of swap_protocol.DISPATCH.
"""

from __future__ import annotations

from dataclasses import replace

from agent.core.swap_messages import Ack, Broadcast, Decision, Prepare, Query, TxnId, Vote
from agent.core.swap_state import SwapState
from agent.core.swap_types import (
    Action,
    Event,
    IllegalTransition,
    MoveDoubt,
    ParticipantTxn,
    Phase,
    Send,
    SlotChange,
)
from agent.core.swap_vote import evaluate_prepare

__all__ = ["ParticipantSide"]


class ParticipantSide(SwapState):
    """The handlers of a PREPARE addressed to this agent and of the transaction it is locked
    in (phase PREPARED), and the in-doubt records that outlive it."""

    def _prepare_idle(self, t: float, pr: Prepare) -> list[Action]:
        if self.me not in pr.participants():
            return []
        known = self._known(pr)
        if known is not None:
            return known
        if not self.available:
            return self._refuse(pr, "unavailable")
        doubt = self._move_doubt.get(pr.slot_b) if pr.partner is None else None
        if doubt is not None and doubt.prep.txn != pr.txn and t < doubt.until:
            return self._refuse(pr, "busy")  # an earlier move into that slot may have committed
        if self.me in pr.partners() and self._reserved(
                next(to for a, _, to in pr.moves() if a == self.me), pr.new_epoch):
            return self._refuse(pr, "stale")  # my new claim would read as an aborted commit
        back = self._returning_now(t) if self._returning else frozenset()
        vote = replace(evaluate_prepare(t, pr, self.slots, self._view, self.cfg, back),
                       claim=self._claim())
        self._seen[pr.txn.initiator] = (pr.txn.seq, "prepared" if vote.yes else "refused")
        if vote.yes:
            partner = self.me in pr.partners()
            self._prep = ParticipantTxn(pr, partner, vote, t + self.tm.lock_ttl_s, t,
                               t + self.tm.vote_timeout_s)
            self._goto(Phase.PREPARED)
        return [Send(pr.src, vote)]

    def _prepare_busy(self, t: float, pr: Prepare) -> list[Action]:
        if self.me not in pr.participants():
            return []
        p = self._prep
        if p is not None and p.prep.txn == pr.txn:
            return [Send(pr.src, p.vote)]  # duplicate: same answer
        known = self._known(pr)
        if known is not None:
            return known
        return self._refuse(pr, "busy" if self.available else "unavailable")

    def _refuse(self, pr: Prepare, reason: str) -> list[Action]:
        """Vote NO on a new PREPARE and remember it (a duplicate gets ``old``, never a lock)."""
        self._seen[pr.txn.initiator] = (pr.txn.seq, "refused")
        return [Send(pr.src, Vote(pr.txn, self.me, False, reason, claim=self._claim()))]

    def _known(self, pr: Prepare) -> list[Action] | None:
        """Answer for a PREPARE of a transaction already seen (None for a new one)."""
        seen = self._seen.get(pr.txn.initiator)
        if seen is None or pr.txn.seq > seen[0]:
            return None
        if pr.txn.seq < seen[0]:
            return []  # the initiator has long moved on
        return [Send(pr.src, Vote(pr.txn, self.me, False, "old", claim=self._claim()))]

    def _decision_prepared(self, t: float, msg: Decision) -> list[Action]:
        p = self._prep
        assert p is not None
        if msg.txn != p.prep.txn:
            return self._decision_other(t, msg)
        return self._finish(t, msg.commit, "message")

    def _finish(self, t: float, commit: bool, how: str) -> list[Action]:
        """Apply the outcome of the PREPARED transaction and unlock."""
        p = self._prep
        if p is None:
            raise IllegalTransition(f"agent {self.me + 1}: finish outside PREPARED")
        pr = p.prep
        out: list[Action] = []
        e_t = pr.new_epoch
        if commit:
            for a, _, to in pr.moves():
                if a != self.me:
                    self._merge(a, to, e_t)
                else:
                    old, self.slot, self.epoch = self.slot, to, e_t
                    out.append(SlotChange(t, pr.txn, old, self.slot, e_t))
        elif how == "expiry" and pr.partner is None:
            # the mover may have committed (its decisions lost): until it is heard again, no
            # other move into that slot gets this member's YES
            self._move_doubt[pr.slot_b] = MoveDoubt(pr, t + self.tm.in_doubt_timeout_s)
        outcome = "commit" if commit else ("timeout" if how == "timeout" else "abort")
        self._seen[pr.txn.initiator] = (pr.txn.seq, outcome)
        if how == "timeout":
            # Fence: a member may have learnt the commit (claim (a, E_T) for this agent);
            # staying in b with an epoch above E_T makes this agent's own claim win again.
            self.epoch = e_t + 1
            self._timed_out[pr.txn] = pr
        self._prep = None
        self._goto(Phase.IDLE)
        role = "partner" if p.partner else "member"
        out.append(Event(t, "applied", pr.txn, f"{role} {outcome} via {how}"))
        if how in ("message", "broadcast"):
            out.append(Send(pr.src, Ack(pr.txn, self.me), reliable=False))
        return out

    def _decision_other(self, t: float, msg: Decision) -> list[Action]:
        """A decision for a transaction this agent is not locked in: record it (it may beat
        its PREPARE), learn the new claims, acknowledge, and repair an in-doubt timeout."""
        ini, seq = msg.txn.initiator, msg.txn.seq
        if msg.commit:
            for a, _, to in msg.moves():
                if a != self.me:
                    self._merge(a, to, msg.epoch)
        doubt = self._move_doubt.get(msg.slot_b)
        if doubt is not None and doubt.prep.txn == msg.txn:
            del self._move_doubt[msg.slot_b]
        seen = self._seen.get(ini)
        if seen is None or seq > seen[0]:
            self._seen[ini] = (seq, "commit" if msg.commit else "abort")
        ack: list[Action] = [Send(ini, Ack(msg.txn, self.me), reliable=False)]
        if msg.txn not in self._timed_out:
            return ack
        if not msg.commit:
            del self._timed_out[msg.txn]
            return ack
        res = self._timed_out_commit(t, msg.txn)
        return [] if res is None else res + ack  # None: no ack, the initiator retransmits

    def _timed_out_commit(self, t: float, txn: TxnId) -> list[Action] | None:
        """The initiator of ``txn`` committed although this agent's in-doubt timer gave up
        on it. None while this agent is busy (try again on the next evidence)."""
        pr = self._timed_out[txn]
        if (self.slot, self.epoch) != (pr.slot_b, pr.new_epoch + 1) or pr.cycle:
            # (a cycle partner's new slot is vacant only if its successor applied: no late
            # commit; the conflict move repairs, docs/swap-protocol.md "k-party cycles")
            del self._timed_out[txn]
            return [Event(t, "conflict", txn, "initiator committed after this agent's "
                          "in-doubt timeout, and this agent has moved on or is in a cycle")]
        if self.phase is not Phase.IDLE:
            return None
        return self._late_commit(t, pr)

    def _late_commit(self, t: float, pr: Prepare) -> list[Action]:
        """The initiator committed a transaction this agent had given up on (the initiator
        was alive but silent for in_doubt_timeout_s). This agent still holds exactly its
        fenced claim (b, E_T + 1), so slot a is vacant (alpha left it, nobody else can enter
        it without a swap with its holder): apply the commit late, at epoch E_T + 2."""
        del self._timed_out[pr.txn]
        old, self.slot, self.epoch = self.slot, pr.slot_a, pr.new_epoch + 2
        self._seen[pr.txn.initiator] = (pr.txn.seq, "commit")
        return [SlotChange(t, pr.txn, old, self.slot, self.epoch),
                Event(t, "late_commit", pr.txn, "initiator was alive after the timeout")]

    def _bcast_prepared(self, t: float, b: Broadcast) -> list[Action]:
        p = self._prep
        assert p is not None
        pr = p.prep
        if b.agent != pr.src:
            if pr.cycle and any((b.agent, b.slot, b.epoch) == (a, to, pr.new_epoch)
                                for a, _, to in pr.moves()):
                return self._finish(t, True, "broadcast")  # a cycle mover applied T
            return []
        if (b.slot, b.epoch) == (pr.slot_b, pr.new_epoch):
            return self._finish(t, True, "broadcast")  # alpha holds b at E_T: committed
        if (b.lock != pr.txn and (b.slot, b.epoch) == (pr.slot_a, pr.epoch_a)
                and self.tm.sent_after(b.t_s, pr.t_s)):
            return self._finish(t, False, "broadcast")  # alpha left T unchanged: aborted
        return []

    def _tick_prepared(self, t: float, _: object) -> list[Action]:
        p = self._prep
        assert p is not None
        if not p.partner:
            if t >= p.expires:
                out = self._finish(t, False, "expiry")
                return [Event(t, "lock_expired", p.prep.txn), *out]
            return []
        if t - p.last_heard >= self.tm.in_doubt_timeout_s:
            out = self._finish(t, False, "timeout")
            return [Event(t, "in_doubt_timeout", p.prep.txn,
                          f"nothing from {p.prep.src + 1} for {self.tm.in_doubt_timeout_s} s"),
                    *out]
        if t >= p.next_query:
            p.next_query = t + self.tm.query_period_s
            return [Send(p.prep.src, Query(p.prep.txn, self.me))]
        return []

    def _returning_now(self, t: float) -> frozenset[int]:
        """The returning agents at ``t`` (``heard``); the others are dropped."""
        for a, until in list(self._returning.items()):
            if t >= until or self.slots.present(a):
                del self._returning[a]
        return frozenset(self._returning)
