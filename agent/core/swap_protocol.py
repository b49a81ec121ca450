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
raises :class:`IllegalTransition`. Step 2's vote is swap_vote.py. Indices are 0-based (agent
id = index + 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from agent.core.assignment import SwapRecord
from agent.core.slots import SlotView
from agent.core.swap_cycles import select_cycle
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
from agent.core.swap_select import overdue, select_move, select_partner
from agent.core.swap_types import (
    TRANSITIONS,
    Action,
    Committed,
    Event,
    IllegalTransition,
    InitiatorTxn,
    LocalView,
    Moved,
    MoveDoubt,
    OfferedClaims,
    Outbox,
    ParticipantTxn,
    Phase,
    Send,
    SlotChange,
    SwapConfig,
    SwapTimers,
)
from agent.core.swap_vote import evaluate_prepare, fresh_broadcasts, local_picture

# The types are re-exported: ``from agent.core.swap_protocol import ...`` is the public API.
__all__ = ["Action", "Broadcast", "Committed", "DISPATCH", "Event", "IllegalTransition",
           "LocalView", "Moved", "Phase", "Send", "SlotChange", "SwapAgent", "SwapConfig",
           "SwapTimers", "TRANSITIONS"]


# DISPATCH, (phase, input) -> handler, is at the end of the module: it names the methods.

_KIND = {Prepare: "prepare", Vote: "vote", Decision: "decision", Ack: "ack", Query: "query"}


class SwapAgent:
    """The protocol state machine of agent ``me`` (index), starting in ``slot`` at ``epoch``.

    Its claims live in ``slots`` (agent/core/slots.py): its own, which only this machine
    changes, and the newest it has learnt of the others (broadcasts, decisions). A follower
    passes its own slot view so that both read one picture; by default the machine starts
    one knowing only its own claim (it then never moves: a move needs every claim known).
    ``available`` False (its vehicle cannot fly): it initiates nothing and refuses every
    PREPARE. ``seq0``: a restarted agent's transactions must be numbered above its previous
    incarnation's, which the others remember (a lower one is refused as ``old``): e.g. the
    wall-clock milliseconds at start."""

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

    def _returning_now(self, t: float) -> frozenset[int]:
        """The returning agents at ``t`` (``heard``); the others are dropped."""
        for a, until in list(self._returning.items()):
            if t >= until or self.slots.present(a):
                del self._returning[a]
        return frozenset(self._returning)

    def _nothing(self, t: float, arg: object) -> list[Action]:
        return []

    # ------------------------------------------------------------------ initiator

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
        """A MOVE at an instant (module doc, 5); None when there is nothing to move for and
        a swap may be tried. An agent whose slot is beaten never swaps: it moves, waits
        for a vacant slot it is the best candidate for, or stays out (``no_vacant_slot``,
        reported once per loss)."""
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

    def _reserved(self, slot: int, epoch: int) -> bool:
        """Whether my claim (slot, epoch) would be an aborted swap's commit evidence."""
        return self._offered.reserved(slot, epoch, self.epoch)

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

    # ------------------------------------------------------------------ participant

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
