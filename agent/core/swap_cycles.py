"""k-party cycle exchanges (k = 3..``SwapConfig.max_cycle_len``) where no pair improves:
which cycle an agent initiates, and how a participant votes on one (docs/swap-protocol.md,
"k-party cycles"). Pure functions, like swap_select.py and swap_vote.py.

Selection (:func:`select_cycle`). The per-agent cost of either criterion is separable in
(agent, goal) (agent/core/auction.py ``assignment_costs``), so the best exchange among a set
of agents is a linear assignment problem on their current slots. An agent solves it
(``scipy.optimize.linear_sum_assignment``) on its local view -- itself and the agents it
hears fresh that hear it, idle, present and not beaten. The cycles of the optimal
permutation of length 3..K come first; the agents of its longer cycles (at most
``FALLBACK_MAX`` of them, by index) are searched for the best 3-cycles (every ordered triple,
vectorised). Taken best gain first, participant sets disjoint, a cycle is proposed when

* its length is 3..K (a 2-cycle is a pair: swap_select.py's greedy handles pairs; a longer
  one is not proposed whole -- K bounds how many agents one transaction keeps in doubt),
* it gains more than the minimum gain, sum e_cur - sum e_new > min_gain sum e_cur
  (assignment.improves: the same hysteresis as a pair; cost-to-go never rises by a commit),
* its agents all hear each other (every partner re-evaluates the cycle with fresh states),
* every control edge it creates joins agents that hear each other (Assumption 6, from the
  heard sets the broadcasts carry) and every slot adjacent to a moved one has a known
  holder (they are the members to lock),
* no improving pair touches its participants (pairs first: a pair that would be initiated
  at this instant would lock them), and
* this agent is the cycle's lowest index (as pairs use me < beta): agents that hear the
  same neighbourhood compute the same permutation and the same selection (orders by gain
  and agent index), so one initiates each, and none overlap.

Vote (:func:`cycle_vote`): every participant checks its claim is the one named and that
it hears every agent that becomes its control neighbour; a partner (an agent that changes
slot) also checks alpha's member list misses no holder it knows and re-evaluates the
cycle's gain with its own fresh state, alpha's state in the PREPARE and the fresh
broadcasts of the other partners (refusing ``criterion`` when it does not gain more than
the minimum gain).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from agent.core.assignment import SwapRecord, comm_adjacency, improves
from agent.core.auction import assignment_costs
from agent.core.slots import SlotView
from agent.core.swap_messages import Broadcast, Member, Prepare, TxnId
from agent.core.swap_types import LocalView, SwapConfig, beats

__all__ = ["CyclePick", "cycle_vote", "ideal_cycles", "select_cycle"]


@dataclass(frozen=True)
class CyclePick:
    """The cycle to initiate: alpha (this agent) takes the slot of ``partner``, the partner
    that of ``cycle[0]``, ..., the last of ``cycle`` alpha's; the members (holders of the
    slots adjacent to a moved one) with their claims; the sums of the cycle agents' costs
    before and after."""

    partner: int
    cycle: tuple[Member, ...]
    members: tuple[Member, ...]
    e_cur: float
    e_new: float


def select_cycle(me: int, view: LocalView, fresh: list[Broadcast], pic: SlotView,
                 cfg: SwapConfig) -> CyclePick | None:
    """The cycle this agent should initiate at an assignment instant, or None (module doc).
    ``fresh``: the broadcasts it hears; ``pic``: its picture of itself and those agents
    (``local_picture``)."""
    if cfg.max_cycle_len < 3 or pic.beaten_by(me) is not None:
        return None
    d = view.p.shape[0]
    cands = [b for b in fresh if b.lock is None and me in b.heard and b.p.shape == (d,)
             and pic.present(b.agent) and pic.beaten_by(b.agent) is None]
    if len(cands) < 2:
        return None
    if len(cands) > VIEW_MAX - 1:  # the nearest: one LAP per agent per instant stays cheap
        dist = [float(np.sum((b.p - view.p) ** 2)) for b in cands]
        cands = [cands[k] for k in sorted(range(len(cands)), key=lambda k: (dist[k],
                                                                             cands[k].agent))]
        cands = sorted(cands[:VIEW_MAX - 1], key=lambda b: b.agent)
    ids = [me] + [b.agent for b in cands]
    heard = {me: frozenset(b.agent for b in fresh)} | {b.agent: b.heard for b in cands}
    p = np.vstack([view.p] + [b.p for b in cands])
    v = np.vstack([view.v] + [b.v for b in cands])
    est = np.stack([view.est] + [b.est for b in cands])
    slots = [pic.slot_of(a) for a in ids]
    cost = assignment_costs(p, v, est, cfg.goals[slots], cfg.k1, cfg.k2, cfg.criterion)
    ctx = _Ctx(me, ids, slots, cost, heard, pic, cfg)
    _, perm = linear_sum_assignment(cost)  # row i takes the slot of candidate perm[i]
    cycles = _perm_cycles(perm)
    # the view's optimal permutation first (its cycles are disjoint), then the best 3-cycles
    # among the agents of its cycles that are too long; disjoint, best gain first
    # (orders by gain and agent index, not by row: agents that share a view agree)
    short = sorted((c for c in cycles if 3 <= len(c) <= cfg.max_cycle_len),
                   key=lambda c: (-ctx.gain(c), sorted(ids[k] for k in c)))
    long_ = sorted((k for c in cycles if len(c) > cfg.max_cycle_len for k in c),
                   key=lambda k: ids[k])
    used: set[int] = set()
    for tried, cyc in enumerate([*short, *_three_cycles(ctx, long_[:FALLBACK_MAX])]):
        if tried >= MAX_TRIED:
            break
        agents = [ids[k] for k in cyc]
        if used & set(agents):
            continue
        pick = ctx.pick(cyc)
        if pick is None:
            continue
        used |= {*agents, *(m.agent for m in pick.members)}
        if me in agents:
            return pick if min(agents) == me else None  # the cycle's lowest index initiates
    return None


# An agent's LAP looks at most at this many agents (itself and the nearest it hears): the
# optimum's cycles of length <= K are local, and a view of 1,000 would cost a 1000 x 1000
# LAP per agent per instant.
VIEW_MAX = 48
# Candidate cycles examined per selection, best first (each costs the member and range
# checks; the rest wait for a later instant).
MAX_TRIED = 32
# The 3-cycle fallback looks at most at this many agents of the view's too-long cycles (its
# cost grows with their cube; agents of one neighbourhood compute the same set).
FALLBACK_MAX = 24


def _perm_cycles(perm: np.ndarray) -> list[list[int]]:
    """The cycles of length >= 2 of ``perm`` (row i takes the slot of row perm[i]), each
    starting at its lowest row, in order of that row."""
    seen: set[int] = set()
    out = []
    for i in range(perm.size):
        if i in seen or int(perm[i]) == i:
            continue
        cyc = [i]
        seen.add(i)
        while int(perm[cyc[-1]]) != i:
            cyc.append(int(perm[cyc[-1]]))
            seen.add(cyc[-1])
        out.append(cyc)
    return out


def _three_cycles(ctx: _Ctx, rows: list[int]) -> list[list[int]]:
    """The 3-cycles [i, j, k] among ``rows`` (i takes j's slot, j k's, k i's) that gain more
    than the minimum gain, i the lowest agent index, by decreasing gain (ties by rows)."""
    if len(rows) < 3:
        return []
    r = np.asarray(rows)
    c = ctx.cost[np.ix_(r, r)]
    dg = np.diag(c)
    cur = dg[:, None, None] + dg[None, :, None] + dg[None, None, :]
    new = c[:, :, None] + c[None, :, :] + c.T[:, None, :]  # c[i, j] + c[j, k] + c[k, i]
    idx = np.asarray([ctx.ids[k] for k in rows])
    ok = (idx[:, None, None] < idx[None, :, None]) & (idx[:, None, None] < idx[None, None, :])
    ok &= idx[None, :, None] != idx[None, None, :]
    ok &= improves(cur, new, ctx.cfg.min_gain)
    i, j, k = np.nonzero(ok)
    gain = (cur - new)[i, j, k]
    order = np.lexsort((idx[k], idx[j], idx[i], -gain))[:MAX_TRIED]
    return [[rows[int(i[o])], rows[int(j[o])], rows[int(k[o])]] for o in order]


@dataclass
class _Ctx:
    """One agent's view for the selection: rows = candidates (row 0 = me)."""

    me: int
    ids: list[int]
    slots: list[int]
    cost: np.ndarray
    heard: dict[int, frozenset[int]]
    pic: SlotView
    cfg: SwapConfig
    pairs: np.ndarray = field(init=False)  # _improving_pairs

    def __post_init__(self) -> None:
        self.pairs = _improving_pairs(self.cost, self.ids, self.heard, self.cfg.min_gain)

    def gain(self, cyc: list[int]) -> float:
        """Sum e_cur - sum e_new of the cycle of rows ``cyc``."""
        c = self.cost
        return float(sum(c[k, k] - c[k, cyc[(m + 1) % len(cyc)]] for m, k in enumerate(cyc)))

    def pick(self, cyc: list[int]) -> CyclePick | None:
        """The cycle of rows ``cyc`` (each takes the next one's slot) as a pick, rotated to
        start at its lowest agent index; None unless it passes every rule (module doc)."""
        ids, cost, pic, cfg, heard = self.ids, self.cost, self.pic, self.cfg, self.heard
        low = min(range(len(cyc)), key=lambda m: ids[cyc[m]])
        cyc = cyc[low:] + cyc[:low]
        nxt = {cyc[m]: cyc[(m + 1) % len(cyc)] for m in range(len(cyc))}
        agents = [ids[k] for k in cyc]
        e_cur = float(sum(cost[k, k] for k in cyc))
        e_new = float(sum(cost[k, nxt[k]] for k in cyc))
        if not improves(e_cur, e_new, cfg.min_gain):
            return None
        if any(a not in heard[c] for a in agents for c in agents if a != c):
            return None  # every partner must hear the others to re-evaluate the cycle
        if self.pairs[cyc].any():  # pairs first (select_partner picks them); members below
            return None
        target = {ids[k]: self.slots[nxt[k]] for k in cyc}
        members = _members(agents, target, pic, cfg, heard)
        if members is None:
            return None
        parts = [k for k, a in enumerate(ids) if a in agents or a in members]
        if self.pairs[parts].any():  # pairs first: select_partner picks them
            return None
        cycle = tuple(Member(a, pic.slot_of(a), pic.epoch_of(a)) for a in agents[2:])
        return CyclePick(agents[1], cycle, tuple(Member(m, pic.slot_of(m), pic.epoch_of(m))
                                                 for m in sorted(members)), e_cur, e_new)


def _members(agents: list[int], target: dict[int, int], pic: SlotView, cfg: SwapConfig,
             heard: dict[int, frozenset[int]]) -> set[int] | None:
    """The holders of the slots adjacent to a moved slot (they lock and vote), or None when
    one of those slots has no known holder or a mover would not hear a new neighbour."""
    adj = cfg.adjacent
    moved = {pic.slot_of(a) for a in agents}
    holders = pic.holders()
    after = {k: a for k, a in holders.items() if k not in moved} | {s: a for a, s in
                                                                     target.items()}
    members: set[int] = set()
    for s in moved:
        for k in map(int, np.flatnonzero(adj[s])):
            if k in moved:
                continue
            if k not in holders:
                return None  # an unknown holder could not be locked
            members.add(holders[k])
    for a in agents:  # Assumption 6: a mover hears every new control neighbour
        for k in map(int, np.flatnonzero(adj[target[a]])):
            nb = after.get(k)
            if nb is not None and nb != a and nb not in heard[a]:
                return None
    return members


def _improving_pairs(cost: np.ndarray, ids: list[int], heard: dict[int, frozenset[int]],
                     min_gain: float) -> np.ndarray:
    """(m, m) bool: rows i, j hear each other and exchanging them gains more than the
    minimum gain (what swap_select.select_partner would pick)."""
    diag = np.diag(cost)
    cur = diag[:, None] + diag[None, :]
    out = improves(cur, cost + cost.T, min_gain)
    talk = np.array([[a != c and c in heard[a] and a in heard[c] for c in ids] for a in ids])
    return np.asarray(out & talk)


def cycle_vote(t: float, pr: Prepare, slots: SlotView, view: LocalView,
               fresh: list[Broadcast], pic: SlotView, cfg: SwapConfig,
               ) -> tuple[bool, str, float, float]:
    """A participant's vote on the cycle ``pr`` (module doc): (yes, reason, e_cur, e_new),
    the sums a partner re-evaluated (0.0 from members). ``slots``: the voter's slot view;
    ``fresh``: the broadcasts it hears; ``pic``: its picture (``local_picture``)."""
    me = slots.me
    assert me is not None
    moves = pr.moves()
    target = {a: to for a, _, to in moves}
    named = {m.agent: (m.slot, m.epoch) for m in (*pr.members, *pr.cycle)}
    if pr.partner is not None:
        named[pr.partner] = (pr.slot_b, pr.epoch_b)
    if (slots.slot, slots.epoch) != named[me]:
        return False, "stale", 0.0, 0.0
    heard = {b.agent for b in fresh}
    adj = cfg.adjacent
    moved = {fr for _, fr, _ in moves}
    after = {s: m.agent for m in pr.members for s in [m.slot]} | {to: a for a, _, to in moves}
    mine = target.get(me, slots.slot)
    if me not in target and not any(adj[slots.slot, s] for s in moved):
        return False, "stale", 0.0, 0.0  # a member next to no moved slot
    for k in map(int, np.flatnonzero(adj[mine])):
        nb = after.get(k)
        # a mover hears every new neighbour; a member the movers that become its neighbours
        if nb is not None and nb != me and (me in target or nb in target) and nb not in heard:
            return False, "assumption6", 0.0, 0.0
    if me not in target:
        return True, "ok", 0.0, 0.0
    if slots.beaten_by() is not None:
        return False, "stale", 0.0, 0.0
    occ = pic.holders()  # alpha's member list must not miss a holder this agent knows
    listed = {m.slot: m for m in pr.members}
    for s in (slots.slot, mine):
        for k in map(int, np.flatnonzero(adj[s])):
            if k in moved or k not in occ or occ[k] in target:
                continue
            m = listed.get(k)
            if m is None or (m.agent != occ[k]
                             and beats(occ[k], pic.epoch_of(occ[k]), m.agent, m.epoch)):
                return False, "stale", 0.0, 0.0
    return _regain(pr, me, view, fresh, moves, cfg)


def _regain(pr: Prepare, me: int, view: LocalView, fresh: list[Broadcast],
            moves: tuple[tuple[int, int, int], ...], cfg: SwapConfig,
            ) -> tuple[bool, str, float, float]:
    """A partner's re-evaluation of the cycle's gain: its own state, alpha's in ``pr``, the
    other partners' fresh broadcasts (one it does not hear: ``assumption6``)."""
    d = view.p.shape[0]
    by_agent = {b.agent: b for b in fresh}
    rows_p, rows_v, rows_e = [], [], []
    for a, _, _ in moves:
        if a == me:
            rows_p.append(view.p)
            rows_v.append(view.v)
            rows_e.append(view.est)
        elif a == pr.src:
            if len(pr.p) != d:
                return False, "stale", 0.0, 0.0
            rows_p.append(np.asarray(pr.p))
            rows_v.append(np.asarray(pr.v))
            rows_e.append(np.asarray(pr.est).reshape(3, d))
        else:
            b = by_agent.get(a)
            if b is None or b.p.shape != (d,):
                return False, "assumption6", 0.0, 0.0
            rows_p.append(b.p)
            rows_v.append(b.v)
            rows_e.append(b.est)
    goals = cfg.goals[[fr for _, fr, _ in moves] + [to for _, _, to in moves]]
    cost = assignment_costs(np.vstack(rows_p), np.vstack(rows_v), np.stack(rows_e),
                            goals[: len(moves)], cfg.k1, cfg.k2, cfg.criterion)
    new = assignment_costs(np.vstack(rows_p), np.vstack(rows_v), np.stack(rows_e),
                           goals[len(moves):], cfg.k1, cfg.k2, cfg.criterion)
    e_cur = float(np.trace(cost))
    e_new = float(np.trace(new))
    if not improves(e_cur, e_new, cfg.min_gain):
        return False, "criterion", e_cur, e_new
    return True, "ok", e_cur, e_new


def ideal_cycles(t_s: float, p: np.ndarray, v: np.ndarray, est: np.ndarray, table: SlotView,
                 cfg: SwapConfig, comm_range_m: float, busy: set[int],
                 ) -> tuple[SlotView, list[SwapRecord]]:
    """The idealised assigner's cycles at an instant (ground/sim/engine.py): what every
    agent's :func:`select_cycle` proposes when each hears exactly the agents within
    ``comm_range_m`` and every exchange commits atomically, in index order, participant
    sets disjoint from each other and from ``busy`` (this instant's pairs' participants).
    p, v (n, d), est (n, 3, d); ``table`` the assignment (not changed). Returns the new table
    and one record per cycle."""
    if cfg.max_cycle_len < 3:
        return table, []
    n = table.n
    comm = comm_adjacency(p, comm_range_m)
    nbrs = [tuple(int(j) for j in np.flatnonzero(comm[i])) for i in range(n)]
    slot_of = table.slot_array()
    records: list[SwapRecord] = []
    used = set(busy)
    busy_txn = TxnId(0, 1)  # any lock: a busy agent is no candidate
    for me in range(n):
        if me in used or len(nbrs[me]) < 2:
            continue
        fresh = [Broadcast(j, t_s, int(slot_of[j]), 0, busy_txn if j in used else None, p[j],
                           v[j], est[j], frozenset(nbrs[j])) for j in nbrs[me]]
        pic = SlotView(cfg.graph, {a: (int(slot_of[a]), 0) for a in (me, *nbrs[me])}, me)
        pick = select_cycle(me, LocalView(me, p[me], v[me], est[me], tuple(fresh)), fresh,
                            pic, cfg)
        if pick is None:
            continue
        agents = (me, pick.partner, *(m.agent for m in pick.cycle))
        parts = {*agents, *(m.agent for m in pick.members)}
        if parts & used:
            continue
        used |= parts
        before = tuple(int(slot_of[a]) for a in agents)
        for k, a in enumerate(agents):
            slot_of[a] = before[(k + 1) % len(agents)]
        records.append(SwapRecord(t_s, agents, before, pick.e_cur, pick.e_new, cfg.criterion))
    if not records:
        return table, []
    return SlotView.of_slots(table.graph, slot_of), records
