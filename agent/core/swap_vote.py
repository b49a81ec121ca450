"""A participant's vote on a PREPARE (step 2 of the two-phase swap protocol, swap_protocol.py).

Pure functions of the PREPARE, the voter's slot view (``SlotView``: its own claim and the
newest claims it has learnt of the others), its ``LocalView`` and the ``SwapConfig``; the
time ``t`` [s] is the voter's clock. ``SwapAgent`` calls :func:`evaluate_prepare`, then locks
and records as the vote says. :func:`fresh_broadcasts` and :func:`local_picture` are also
what the initiator reasons on when it picks a partner, so both sides see the same claims.

A vote refuses with one of ``swap_messages.VOTE_REASONS``: ``no_view`` (no local view yet),
``late`` (the PREPARE is older than the vote timeout), ``stale`` (the voter's claim is not
the one named, or the PREPARE does not fit its picture), ``assumption6`` (a new neighbour
is not heard), ``criterion`` (the partner finds the exchange does not gain more than the
minimum gain: e_cur - e_new <= min_gain e_cur, assignment.improves), ``occupied`` (a MOVE's
target slot has a present holder in the voter's view); YES is ``ok``. (``busy``, ``old`` and
``unavailable`` are the state machine's.)
"""

from __future__ import annotations

import numpy as np

from agent.core.assignment import evaluate_pair, improves
from agent.core.slots import SlotView
from agent.core.swap_cycles import cycle_vote
from agent.core.swap_messages import Broadcast, Member, Prepare, Vote
from agent.core.swap_types import LocalView, SwapConfig, beats

__all__ = ["evaluate_prepare", "fresh_broadcasts", "local_picture", "member_check",
           "move_member_check", "partner_check", "superseded_member"]


def fresh_broadcasts(t: float, view: LocalView, me: int, cfg: SwapConfig) -> list[Broadcast]:
    """The broadcasts of ``view`` from other agents, with valid ids and slots, at most
    ``stale_after_s`` old at ``t``."""
    lim, n = cfg.timers.stale_after_s, cfg.n
    return [b for b in view.neighbours if 0 <= b.agent < n and b.agent != me
            and 0 <= b.slot < n and t - b.t_s <= lim]


def local_picture(t: float, view: LocalView, slots: SlotView, cfg: SwapConfig) -> SlotView:
    """The slot view of the agent ``slots.me`` and the agents it hears fresh only (for each,
    the newer of its broadcast claim and what ``slots`` knows; those ``slots`` marks absent
    stay absent): what Algorithm 1 and the votes reason on."""
    me = _voter(slots)
    claims = {me: (slots.slot, slots.epoch)}
    for b in fresh_broadcasts(t, view, me, cfg):
        c = slots.claim(b.agent)
        claims[b.agent] = (b.slot, b.epoch) if c is None or b.epoch > c[1] else c
    pic = SlotView(cfg.graph, claims, me)
    for a in slots.absent:  # heard but marked absent (a vehicle that cannot fly) holds nothing
        pic.set_present(a, False)
    return pic


def evaluate_prepare(t: float, pr: Prepare, slots: SlotView, view: LocalView | None,
                     cfg: SwapConfig, returning: frozenset[int] = frozenset()) -> Vote:
    """The vote of the participant ``slots.me`` on ``pr``: the partner re-evaluates
    e_cur - e_new > min_gain e_cur with its own state and alpha's state in the PREPARE, after
    :func:`partner_check`; a member votes :func:`member_check`; before any of it, every
    participant refuses a PREPARE naming a beaten member (:func:`superseded_member`, with
    the claims of the ``returning`` agents: heard again while still marked absent)."""
    me = _voter(slots)
    if view is None:
        return Vote(pr.txn, me, False, "no_view")
    if t - pr.t_s > cfg.timers.vote_timeout_s:
        return Vote(pr.txn, me, False, "late")
    newer = superseded_member(pr, slots, returning)
    if newer is not None:
        return Vote(pr.txn, me, False, "stale", holder=newer)
    if pr.cycle:  # a k-party cycle (swap_cycles.py)
        heard = fresh_broadcasts(t, view, me, cfg)
        return Vote(pr.txn, me, *cycle_vote(t, pr, slots, view, heard,
                                            local_picture(t, view, slots, cfg), cfg))
    fresh = {b.agent for b in fresh_broadcasts(t, view, me, cfg)}
    if pr.partner is None:
        yes, why = move_member_check(pr, slots, fresh, cfg)
        h = slots.holder(pr.slot_b) if why == "occupied" else None
        held = None if h is None else (h, pr.slot_b, slots.epoch_of(h))
        return Vote(pr.txn, me, yes, why, holder=held)
    if me != pr.partner:
        return Vote(pr.txn, me, *member_check(pr, slots, fresh, cfg))
    reason = partner_check(t, pr, slots, view, fresh, cfg)
    if reason is not None:
        return Vote(pr.txn, me, False, reason)
    d = view.p.shape[0]
    try:
        p = np.stack([np.asarray(pr.p), view.p])
        v = np.stack([np.asarray(pr.v), view.v])
        est = np.stack([np.asarray(pr.est).reshape(3, d), view.est])
        e_cur, e_new = evaluate_pair(p, v, est, cfg.goals[pr.slot_a], cfg.goals[pr.slot_b],
                                     cfg.k1, cfg.k2, cfg.criterion)
    except ValueError:  # dimension mismatch: not a PREPARE for this swarm
        return Vote(pr.txn, me, False, "stale")
    if not improves(e_cur, e_new, cfg.min_gain):
        return Vote(pr.txn, me, False, "criterion", e_cur, e_new)
    return Vote(pr.txn, me, True, "ok", e_cur, e_new)


def superseded_member(pr: Prepare, slots: SlotView,
                      returning: frozenset[int] = frozenset()) -> tuple[int, int, int] | None:
    """A claim (agent, slot, epoch) in my view that beats one ``pr`` names for a member: the
    initiator would make the member's slot a control neighbour's while another agent holds
    it (a higher epoch, or the same and a lower index: ``beats``) -- after a partition or a
    restart, one the initiator may not hear (Assumption 6 is then not its to check). The
    movers of a swap or a cycle are checked alike: a beaten initiator that does not know it
    (it cannot hear the winner) would hand its partner a slot another agent holds.
    Besides the present holders, the claims of the ``returning`` agents count: marked
    absent, but heard again after a silence (a healed partition: the broadcasts are back
    before the liveliness marks, and once those follow, the returning claim wins the
    slot). None when every member named still holds its slot here."""
    named = list(pr.members)
    if pr.partner is not None:  # a swap or a cycle: its movers' slots change hands too
        named += [Member(pr.src, pr.slot_a, pr.epoch_a), Member(pr.partner, pr.slot_b,
                                                                  pr.epoch_b), *pr.cycle]
    for m in named:
        h = slots.holder(m.slot)
        if h is not None and h != m.agent and beats(h, slots.epoch_of(h), m.agent, m.epoch):
            return h, m.slot, slots.epoch_of(h)
        for a in sorted(returning):
            c = slots.claim(a)
            if c is not None and a != m.agent and c[0] == m.slot \
                    and beats(a, c[1], m.agent, m.epoch):
                return a, m.slot, c[1]
    return None


def member_check(pr: Prepare, slots: SlotView, fresh: set[int],
                 cfg: SwapConfig) -> tuple[bool, str]:
    """A member's vote (yes, reason): its claim is the one ``pr`` names, and it hears
    (``fresh``) the agent that becomes its neighbour (beta if it is adjacent to slot a,
    alpha if to slot b)."""
    me = _voter(slots)
    mine = next(m for m in pr.members if m.agent == me)
    if (slots.slot, slots.epoch) != (mine.slot, mine.epoch):
        return False, "stale"
    adj = cfg.adjacent
    near_a, near_b = adj[slots.slot, pr.slot_a], adj[slots.slot, pr.slot_b]
    if not (near_a or near_b):
        return False, "stale"
    if (near_a and pr.partner not in fresh) or (near_b and pr.src not in fresh):
        return False, "assumption6"
    return True, "ok"


def move_member_check(pr: Prepare, slots: SlotView, fresh: set[int],
                      cfg: SwapConfig) -> tuple[bool, str]:
    """A member's vote (yes, reason) on a MOVE of alpha from slot a into slot b: its claim is
    the one named, it is adjacent to a or b, b has no present holder in its view that it
    hears and alpha is not marked absent there (``occupied``/``stale`` otherwise), and it
    hears alpha when alpha becomes its neighbour (adjacent to b). A holder of b it does not
    hear is a stale claim (the holder of an adjacent slot is a control neighbour, heard by
    Assumption 6): it left b unseen, e.g. across a partition, and must not block the repair."""
    me = _voter(slots)
    mine = next(m for m in pr.members if m.agent == me)
    if (slots.slot, slots.epoch) != (mine.slot, mine.epoch):
        return False, "stale"
    adj = cfg.adjacent
    near_b = adj[slots.slot, pr.slot_b]
    if not (near_b or adj[slots.slot, pr.slot_a]) or not slots.present(pr.src):
        return False, "stale"
    h = slots.holder(pr.slot_b)
    if h is not None and h != pr.src and h in fresh:
        return False, "occupied"
    if near_b and pr.src not in fresh:
        return False, "assumption6"
    return True, "ok"


def partner_check(t: float, pr: Prepare, slots: SlotView, view: LocalView, fresh: set[int],
                  cfg: SwapConfig) -> str | None:
    """Why the partner must refuse before the criterion (None: it need not): its claim
    is not the one named, Assumption 6 fails (with its own heard set ``fresh`` and alpha's
    in ``pr``), or alpha's member list misses a holder this agent knows of."""
    adj = cfg.adjacent
    if (slots.slot, slots.epoch) != (pr.slot_b, pr.epoch_b) or slots.beaten_by() is not None:
        return "stale"  # not the claim named, or one that has lost its slot: no swap from it
    na = {m.agent for m in pr.members if adj[m.slot, pr.slot_a]}
    nb = {m.agent for m in pr.members if adj[m.slot, pr.slot_b]}
    if pr.src not in fresh or not na <= fresh or not nb <= set(pr.heard):
        return "assumption6"
    named = {m.slot: m for m in pr.members}
    pic = local_picture(t, view, slots, cfg)
    occ = pic.holders()
    for k in map(int, np.flatnonzero(adj[pr.slot_a] | adj[pr.slot_b])):
        if k in (pr.slot_a, pr.slot_b) or k not in occ or occ[k] in (pic.me, pr.src):
            continue
        m = named.get(k)
        holder = occ[k]
        if m is None or (m.agent != holder
                         and beats(holder, pic.epoch_of(holder), m.agent, m.epoch)):
            return "stale"  # the initiator's view misses a participant
    return None


def _voter(slots: SlotView) -> int:
    if slots.me is None:
        raise ValueError("expected the voter's slot view, found one that is nobody's")
    return slots.me
