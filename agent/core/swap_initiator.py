"""The initiator's side of the two-phase swap protocol: steps 1, 3 and 5 of swap_protocol.py.

At an assignment instant an idle, available agent tries a MOVE into a vacant slot first
(when its slot is beaten or one is vacant; swap_select.select_move), else the pair of
Algorithm 1 it initiates (swap_select.select_partner), else a k-party cycle
(swap_cycles.select_cycle). It locks itself (INITIATING) and sends PREPARE to every
participant, again every ``retransmit_s`` to those that have not voted. YES from every
participant is the commit point: it takes its new claim at E_T, logs the decision until
every partner has applied it (``_commit_log``, ``_unapplied``), sends COMMIT and waits
(AWAIT_ACK) for each partner's ACK or its new claim in a broadcast. A NO or the vote timeout
aborts (presumed abort: a QUERY for a transaction not in the log is answered ABORT), and the
aborted swap's claims stay reserved (swap_types.OfferedClaims) so that no later claim of
this agent reads as its commit. Decisions are retransmitted from the outbox to each locked
participant until it acknowledges or its deadline passes (a member's lock TTL, a partner's
ack timeout). A MOVE commits without doubt: nobody else changes slot. The handlers are
entries of swap_protocol.DISPATCH.
"""

from __future__ import annotations

import numpy as np

from agent.core.assignment import SwapRecord
from agent.core.swap_cycles import select_cycle
from agent.core.swap_messages import Ack, Broadcast, Decision, Prepare, Query, TxnId, Vote
from agent.core.swap_select import overdue, select_move, select_partner
from agent.core.swap_state import SwapState
from agent.core.swap_types import (
    Action,
    Committed,
    Event,
    InitiatorTxn,
    LocalView,
    Moved,
    Outbox,
    Phase,
    Send,
    SlotChange,
)
from agent.core.swap_vote import fresh_broadcasts, local_picture

__all__ = ["InitiatorSide"]


class InitiatorSide(SwapState):
    """The handlers of a transaction this agent leads (phases INITIATING and AWAIT_ACK) and
    of the decisions it logged and retransmits."""

    def _initiate(self, t: float, _: object) -> list[Action]:
        view = self._view
        assert view is not None
        if not self.available:
            return []
        fresh = fresh_broadcasts(t, view, self.me, self.cfg)
        moved = self._initiate_move(t, view, fresh)
        if moved is not None:
            return moved
        pic = local_picture(t, view, self.slots, self.cfg)
        pick = select_partner(self.me, view, fresh, pic, self.cfg)
        if pick is None:  # no pair of mine: a k-party cycle where no pair improves
            cyc = select_cycle(self.me, view, fresh, pic, self.cfg)
            if cyc is None:
                return []
            partner, members, e_cur, e_new = cyc.partner, cyc.members, cyc.e_cur, cyc.e_new
            cycle = cyc.cycle
        else:
            partner, members, e_cur, e_new = pick.partner, pick.members, pick.e_cur, pick.e_new
            cycle = ()
        ps, pe = pic.slot_of(partner), pic.epoch_of(partner)
        if self._reserved(ps, max(self.epoch, pe, *(m.epoch for m in cycle)) + 1):
            return []  # that claim would read as an aborted swap's commit: not this one
        self._seq += 1
        txn = TxnId(self.me, self._seq)
        heard = tuple(sorted(b.agent for b in fresh))
        prep = Prepare(txn, t, partner, self.slot, self.epoch, ps, pe, members,
                       tuple(map(float, view.p)), tuple(map(float, view.v)),
                       tuple(map(float, np.ravel(view.est))), heard, e_cur, e_new, cycle)
        self._coord = InitiatorTxn(prep, t + self.tm.vote_timeout_s, t + self.tm.retransmit_s)
        self._goto(Phase.INITIATING)
        who = ", ".join(str(a + 1) for a in (partner, *(m.agent for m in cycle)))
        out: list[Action] = [Event(t, "initiate", txn,
                                   f"{'cycle ' if cycle else ''}with {who}")]
        return out + [Send(d, prep) for d in sorted(prep.participants())]

    def _initiate_move(self, t: float, view: LocalView,
                       fresh: list[Broadcast]) -> list[Action] | None:
        """A MOVE at an instant (step 5 of the swap_protocol.py doc); None when there is
        nothing to move for and a swap may be tried. An agent whose slot is beaten never
        swaps: it moves, waits for a vacant slot it is the best candidate for, or stays out
        (``no_vacant_slot``, reported once per loss)."""
        slots = self.slots
        winner = slots.beaten_by()
        vacant = slots.vacant()
        if winner is None:
            self._out_reported = False
            if not vacant:
                self._vacant_since.clear()
                return None  # the common case: every slot held, mine included
        for k in [k for k, d in self._move_doubt.items() if t >= d.until]:
            del self._move_doubt[k]
        for k in [k for k, until in self._avoid.items() if t >= until]:
            del self._avoid[k]
        patience = self.tm.in_doubt_timeout_s
        if slots.absent != self._last_absent:  # presence changed: turns start again
            self._last_absent = slots.absent
            self._vacant_since.clear()
            self._beaten_since.clear()
        beaten = {a for a in range(self.cfg.n) if a != self.me and slots.present(a)
                  and slots.claim(a) is not None and slots.beaten_by(a) is not None}
        overdue(self._vacant_since, vacant, t, patience)
        waited = {k: t - t0 for k, t0 in self._vacant_since.items()}
        # the losers of conflicts go first; a loser that cannot hear anyone's claims (stale
        # for longer) stops blocking the others
        long_beaten = overdue(self._beaten_since, beaten, t, 3 * patience)
        pick = select_move(self.me, view, fresh, slots, self.cfg,
                           self._move_doubt.keys() | self._avoid.keys(), waited, patience,
                           long_beaten)
        if pick is None:
            if winner is None:
                return None
            known = slots.knows_present_claims()  # else an unknown claim may hold any slot
            if not (known and slots.vacant()) and not self._out_reported:
                self._out_reported = True
                return [Event(t, "no_vacant_slot", None,
                              f"slot {self.slot + 1} is held by agent {winner + 1} (epoch "
                              f"{slots.epoch_of(winner)}, mine {self.epoch}); no slot is "
                              "vacant")]
            return []
        epoch_v = max(self.epoch, pick.epoch_v)
        while self._reserved(pick.slot, epoch_v + 1):
            epoch_v += 1
        self._seq += 1
        txn = TxnId(self.me, self._seq)
        heard = tuple(sorted(b.agent for b in fresh))
        prep = Prepare(txn, t, None, self.slot, self.epoch, pick.slot, epoch_v,
                       pick.members, tuple(map(float, view.p)), tuple(map(float, view.v)),
                       tuple(map(float, np.ravel(view.est))), heard, pick.cost_old,
                       pick.cost_new)
        self._coord = InitiatorTxn(prep, t + self.tm.vote_timeout_s, t + self.tm.retransmit_s,
                                   reason=pick.reason)
        self._goto(Phase.INITIATING)
        out: list[Action] = [Event(t, "initiate", txn,
                                   f"move to slot {pick.slot + 1} ({pick.reason})")]
        if not prep.members:
            return out + self._commit(t)
        return out + [Send(d, prep) for d in sorted(prep.participants())]

    def _vote(self, t: float, msg: Vote) -> list[Action]:
        c = self._coord
        assert c is not None
        if msg.txn != c.prep.txn or msg.src not in c.prep.participants() or msg.src in c.votes:
            return []
        c.votes[msg.src] = msg
        if msg.claim is not None and 0 <= msg.claim[0] < self.cfg.n:
            self._merge(msg.src, *msg.claim)  # the voter's own claim: newer than my picture?
        if msg.holder is not None and msg.reason in ("occupied", "stale"):
            self._merge(*msg.holder)  # who holds a slot I named: perhaps one I cannot hear
        if not msg.yes and c.prep.partner is None and msg.reason in ("occupied", "assumption6"):
            # held after all, or a new neighbour that does not hear me: try the other
            # vacant slots first
            self._avoid[c.prep.slot_b] = t + self.tm.in_doubt_timeout_s
        if not msg.yes:
            return self._abort(t, f"agent {msg.src + 1} refused: {msg.reason}")
        if len(c.votes) == len(c.prep.participants()):
            return self._commit(t)
        return []

    def _commit(self, t: float) -> list[Action]:
        c = self._coord
        assert c is not None
        pr = c.prep
        if pr.partner is None:
            return self._commit_move(t, c)
        e_t, old = pr.new_epoch, self.slot
        self.slot, self.epoch = pr.slot_b, e_t
        moves = pr.moves()
        for a, _, to in moves[1:]:
            self._merge(a, to, e_t)
        dec = Decision(pr.txn, True, pr.partner, pr.slot_a, pr.slot_b, e_t, pr.cycle)
        self._commit_log[pr.txn] = dec
        self._unapplied[pr.txn] = set(pr.partners())
        dl = {m.agent: t + self.tm.lock_ttl_s for m in pr.members}
        dl |= {a: t + self.tm.ack_timeout_s for a in pr.partners()}
        self._outbox[pr.txn] = Outbox(dec, dl, t + self.tm.retransmit_s)
        c.deadline = t + self.tm.ack_timeout_s
        self._goto(Phase.AWAIT_ACK)
        pv = c.votes[pr.partner]  # a cycle's: the partner's re-evaluation of the whole cycle
        rec = SwapRecord(t, tuple(a for a, _, _ in moves), tuple(fr for _, fr, _ in moves),
                         pv.e_cur, pv.e_new, self.cfg.criterion)
        out: list[Action] = [SlotChange(t, pr.txn, old, self.slot, e_t), Committed(pr.txn, rec)]
        return out + [Send(d, dec) for d in sorted(dl)]

    def _commit_move(self, t: float, c: InitiatorTxn) -> list[Action]:
        """The commit point of a MOVE: take (v, E), tell the members (retransmitted until
        ``lock_ttl_s``), back to IDLE -- nobody else changes slot, so nobody is in doubt."""
        pr = c.prep
        e, old = pr.new_epoch, self.slot
        self.slot, self.epoch = pr.slot_b, e
        dec = Decision(pr.txn, True, None, pr.slot_a, pr.slot_b, e)
        dl = {m.agent: t + self.tm.lock_ttl_s for m in pr.members}
        if dl:
            self._outbox[pr.txn] = Outbox(dec, dl, t + self.tm.retransmit_s)
        self._coord = None
        self._goto(Phase.IDLE)
        self._out_reported = False
        out: list[Action] = [Moved(t, pr.txn, old, self.slot, e, c.reason, pr.e_cur, pr.e_new),
                             SlotChange(t, pr.txn, old, self.slot, e)]
        return out + [Send(d, dec) for d in sorted(dl)]

    def _abort(self, t: float, reason: str) -> list[Action]:
        c = self._coord
        assert c is not None
        pr = c.prep
        if pr.partner is not None:
            self._offered.add(pr, t)
        dec = Decision(pr.txn, False, pr.partner, pr.slot_a, pr.slot_b, 0)
        locked = [a for a in sorted(pr.participants())
                  if a not in c.votes or c.votes[a].yes]
        if locked:
            self._outbox[pr.txn] = Outbox(dec, {a: t + self.tm.lock_ttl_s for a in locked},
                                           t + self.tm.retransmit_s)
        self._coord = None
        self._goto(Phase.IDLE)
        out: list[Action] = [Event(t, "abort", pr.txn, reason)]
        return out + [Send(a, dec) for a in locked]

    def _tick_initiating(self, t: float, _: object) -> list[Action]:
        c = self._coord
        assert c is not None
        if t >= c.deadline:
            return self._abort(t, "vote timeout")
        if t >= c.next_retx:
            c.next_retx = t + self.tm.retransmit_s
            return [Send(a, c.prep) for a in sorted(c.prep.participants() - set(c.votes))]
        return []

    def _tick_await(self, t: float, _: object) -> list[Action]:
        c = self._coord
        assert c is not None
        if t >= c.deadline:
            self._coord = None
            self._goto(Phase.IDLE)
            silent = sorted(self._unapplied.get(c.prep.txn, ()))
            who = ", ".join(str(a + 1) for a in silent)
            return [Event(t, "ack_timeout", c.prep.txn,
                          f"partner{'s' if len(silent) > 1 else ''} {who} silent")]
        return []

    def _bcast_await(self, t: float, b: Broadcast) -> list[Action]:
        c = self._coord
        assert c is not None
        pr = c.prep
        for a, _, to in pr.moves()[1:]:
            if b.agent == a and (b.slot, b.epoch) == (to, pr.new_epoch):
                return self._partner_applied(t, a)
        return []

    def _ack_await(self, t: float, msg: Ack) -> list[Action]:
        c = self._coord
        assert c is not None
        if msg.txn == c.prep.txn and msg.src in c.prep.partners():
            return self._partner_applied(t, msg.src)
        return self._ack_outbox(t, msg)

    def _partner_applied(self, t: float, partner: int) -> list[Action]:
        """``partner`` applied the commit being awaited; IDLE once every partner has."""
        c = self._coord
        assert c is not None
        txn = c.prep.txn
        self._applied_by(txn, partner)
        ob = self._outbox.get(txn)
        if ob is not None:
            ob.deadline.pop(partner, None)
        if txn in self._commit_log:
            return []  # a cycle partner has not applied yet
        self._coord = None
        self._goto(Phase.IDLE)
        return []

    def _applied_by(self, txn: TxnId, partner: int) -> None:
        """The commit log keeps ``txn`` until every partner has applied it."""
        left = self._unapplied.get(txn)
        if left is None:
            return
        left.discard(partner)
        if not left:
            del self._unapplied[txn]
            self._commit_log.pop(txn, None)

    def _ack_outbox(self, t: float, msg: Ack) -> list[Action]:
        ob = self._outbox.get(msg.txn)
        if ob is not None:
            ob.deadline.pop(msg.src, None)
        self._applied_by(msg.txn, msg.src)
        return []

    def _query(self, t: float, msg: Query) -> list[Action]:
        if msg.txn.initiator != self.me:
            return []
        if self._coord is not None and self._coord.prep.txn == msg.txn \
                and self.phase is Phase.INITIATING:
            return []  # still collecting votes: answer when decided
        dec = self._commit_log.get(msg.txn)
        if dec is None:  # presumed abort: every commit stays logged until its partner applied
            dec = Decision(msg.txn, False, msg.src, 0, 0, 0)
        return [Send(msg.src, dec)]

    def _tick_outbox(self, t: float) -> list[Action]:
        out: list[Action] = []
        for txn in list(self._outbox):
            ob = self._outbox[txn]
            for a in [a for a, dl in ob.deadline.items() if t >= dl]:
                del ob.deadline[a]
            if not ob.deadline:
                del self._outbox[txn]
            elif t >= ob.next_retx:
                ob.next_retx = t + self.tm.retransmit_s
                out += [Send(a, ob.decision) for a in sorted(ob.deadline)]
        return out
