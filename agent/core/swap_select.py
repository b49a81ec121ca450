"""Algorithm 1 Steps 1-3 on one agent's local view: which swap, if any, it should initiate;
and which MOVE into a vacant slot (:func:`select_move`, docs/swap-protocol.md "Faults").

The idealised assignment (``select_swaps`` in assignment.py) sees every agent. An agent in the
field sees itself and the agents it hears. :func:`select_partner` runs the same greedy --
pairs in communication range that improve by more than the minimum gain (e_cur - e_new >
min_gain e_cur, assignment.improves) ordered by gain (ties by index), Assumption 6,
participant sets disjoint, at most ``max_swaps`` -- over that local set only, using the
heard sets and locks the broadcasts carry. Agents that hear the same neighbourhood compute
the same selection, so only one of them (the pair's lower index) initiates and concurrent
prepares over overlapping neighbourhoods are rare; they stay safe anyway (locks refuse).
With everybody in range and no locks, the selection equals ``select_swaps`` on the same data.
An agent whose slot is beaten (another present agent's claim wins it) is in no pair.

A move is chosen from the agent's slot view (every claim known, presence included): a slot
with no present holder is vacant; an agent moves into one when that gives more agents a
leader path (:func:`leader_reach`), or, leader paths unchanged, when it lowers its own cost
(:func:`agent_costs`, Algorithm 1's criterion for one agent) by more than the margin; an agent
whose slot is beaten must move (to the cheapest vacant slot). Per vacant slot only the best
candidate among the idle agents it hears initiates (more leader paths, then the lower cost
at that slot, then the lower index): agents that hear the same agents agree on who it is.
Agents whose pictures differ may not (a stale claim can keep the best one from initiating),
so while a slot stays vacant the next candidates take their turns, one patience apart; the
members' locks keep racing moves safe.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from agent.core.assignment import improves, pair_scores
from agent.core.control import error_surfaces
from agent.core.lyapunov import cost_to_go
from agent.core.scalar import backstepping, lyapunov_v
from agent.core.slots import SlotGraph, SlotView
from agent.core.swap_messages import Broadcast, Member
from agent.core.swap_types import LocalView, SwapConfig

__all__ = ["Candidate", "MovePick", "Pick", "agent_costs", "leader_reach", "may_initiate",
           "overdue", "select_move", "select_partner"]


@dataclass(frozen=True)
class Pick:
    """The swap to initiate: partner index, the members with their claims, and the scores."""

    partner: int
    members: tuple[Member, ...]
    e_cur: float
    e_new: float


def select_partner(me: int, view: LocalView, fresh: list[Broadcast], slots: SlotView,
                   cfg: SwapConfig) -> Pick | None:
    """The pair this agent should initiate at an assignment instant, or None.

    ``fresh``: the broadcasts it currently hears (not stale); ``slots``: the claims (newest
    known) of ``me`` and of the agents of ``fresh`` only. Pairs need both agents to hear
    each other; the agent's own pair also needs a holder for every slot adjacent to the two
    slots (the participants it must lock).
    """
    if not fresh:
        return None
    heard = {me: frozenset(b.agent for b in fresh)} | {b.agent: b.heard for b in fresh}
    locked = {b.agent for b in fresh if b.lock is not None}
    # an agent that lost its slot, or is marked absent (it cannot fly), is in no pair
    locked |= {a for a in heard if slots.beaten_by(a) is not None or not slots.present(a)}
    ranked = _ranked_pairs(me, view, fresh, slots, heard, cfg)
    if ranked is None:
        return None
    pa, order, e_cur, e_new = ranked
    adj = cfg.slot_adjacency.astype(bool)
    used: set[int] = set()
    chosen = 0
    for k in order:
        if chosen >= cfg.max_swaps:
            break
        a, c = int(pa[k, 0]), int(pa[k, 1])
        na, nc = slots.neighbours(a), slots.neighbours(c)
        parts = {a, c} | na | nc
        if parts & (used | locked):
            continue
        if not (na - {c} <= heard[c] and nc - {a} <= heard[a]):  # Assumption 6
            continue
        if me in (a, c):
            sa, sc = slots.slot_of(a), slots.slot_of(c)
            affected = set(np.flatnonzero(adj[sa] | adj[sc]).tolist()) - {sa, sc}
            if affected & slots.vacant():
                continue
        chosen += 1
        used |= parts
        if me in (a, c):
            if me != a:
                return None  # the lower index of the pair initiates
            members = tuple(Member(m, slots.slot_of(m), slots.epoch_of(m))
                            for m in sorted(parts - {a, c}))
            return Pick(c, members, float(e_cur[k]), float(e_new[k]))
    return None


def _ranked_pairs(me: int, view: LocalView, fresh: list[Broadcast], slots: SlotView,
                  heard: dict[int, frozenset[int]], cfg: SwapConfig,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The pairs (m, 2) of agents that hear each other, the indices of those that improve
    (e_cur - e_new > min_gain e_cur) by decreasing gain (ties by index), and e_cur, e_new
    (m,); None without a pair."""
    ids = [me] + [b.agent for b in fresh]
    row = {a: k for k, a in enumerate(ids)}
    order_ids = sorted(ids)
    pairs = [(a, c) for i, a in enumerate(order_ids) for c in order_ids[i + 1:]
             if c in heard[a] and a in heard[c]]
    if not pairs:
        return None
    pa = np.asarray(pairs, dtype=np.intp)
    rows = np.asarray([[row[a], row[c]] for a, c in pairs], dtype=np.intp)
    p = np.vstack([view.p] + [b.p for b in fresh])
    v = np.vstack([view.v] + [b.v for b in fresh])
    est = np.stack([view.est] + [b.est for b in fresh])
    goals = cfg.goals[[slots.slot_of(a) for a in ids]]
    e_cur, e_new = pair_scores(p, v, est, goals, rows, cfg.k1, cfg.k2, cfg.criterion)
    gain = e_cur - e_new
    better = np.flatnonzero(improves(e_cur, e_new, cfg.min_gain))
    order = better[np.lexsort((pa[better, 1], pa[better, 0], -gain[better]))]
    return pa, order, e_cur, e_new


@dataclass(frozen=True)
class MovePick:
    """The move to initiate: into the vacant ``slot`` (``epoch_v``: the highest epoch known
    on it), the members to lock with their claims, why, and the mover's cost at its current
    goal and at the new one."""

    slot: int
    epoch_v: int
    members: tuple[Member, ...]
    reason: str  # conflict | leader | cost
    cost_old: float
    cost_new: float


def agent_costs(p: np.ndarray, v: np.ndarray, est: np.ndarray, goals: np.ndarray, k1: float,
                k2: float, criterion: str = "paper") -> np.ndarray:
    """One agent's cost at each of ``goals`` (m, d) -> (m,): Algorithm 1's criterion for one
    agent (``paper``: |e1|^2 + |e2|^2 of eqs. (5)-(6); ``cost_to_go``: J = 1/2 e'Pe).
    p, v (d,) [m, m/s]; est (3, d) its leader estimate."""
    m = goals.shape[0]
    e1, e2 = error_surfaces(np.broadcast_to(p, (m, p.shape[0])),
                            np.broadcast_to(v, (m, v.shape[0])),
                            np.broadcast_to(est, (m, *est.shape)), goals, k1)
    if criterion == "paper":
        out: np.ndarray = np.sum(e1 * e1, axis=-1) + np.sum(e2 * e2, axis=-1)
        return out
    return np.asarray(cost_to_go(e1, e2, k1, k2), dtype=float)


def leader_reach(graph: SlotGraph, held: Collection[int]) -> int:
    """How many of the ``held`` slots are connected, through held slots, to a held
    leader-linked slot: the number of holders with a leader path (``SlotView.leader_path``)."""
    hs = set(held)
    todo = [k for k in hs if graph.leader_linked(k)]
    seen = set(todo)
    while todo:
        k = todo.pop()
        for j in graph.neighbours(k):
            if j in hs and j not in seen:
                seen.add(j)
                todo.append(j)
    return len(seen)


_State = tuple[np.ndarray, np.ndarray, np.ndarray]  # p, v (d,), est (3, d)


def select_move(me: int, view: LocalView, fresh: list[Broadcast], slots: SlotView,
                cfg: SwapConfig, blocked: Collection[int] = (),
                waited: Mapping[int, float] | None = None, patience: float = 0.0,
                long_beaten: Collection[int] = ()) -> MovePick | None:
    """The move this agent should initiate at an assignment instant, or None (module doc).

    ``slots``: its slot view (every agent's claim must be known, else None: an unknown claim
    could hold any slot); ``fresh``: the broadcasts it hears; ``blocked``: slots it must not
    target (a move into them may have committed unseen, or a member found them held);
    ``waited``: per vacant slot, how long [s] it has been vacant: the r-th best candidate
    tries a slot once it has waited r ``patience`` (the better ones evidently cannot take it:
    their pictures differ), so candidates take their turns instead of all at once. While
    another present
    agent's slot is beaten (a commit propagating, or a conflict being resolved) only beaten
    agents move, unless that agent is in ``long_beaten`` (beaten for longer than the
    patience: a stale claim of an agent out of range)."""
    n = cfg.n
    if not slots.knows_present_claims():
        return None  # a present agent whose claim is unknown could hold any slot
    vacant = sorted(k for k in slots.vacant() if k not in blocked)
    if not vacant:
        return None
    present = [a for a in range(n) if slots.present(a)]
    beaten = {a for a in present if slots.beaten_by(a) is not None}
    mine_beaten = me in beaten
    if not mine_beaten and beaten - set(long_beaten):
        return None
    # the candidates: me and the idle present agents I hear in the same class (beaten or not)
    states: dict[int, _State] = {me: (view.p, view.v, view.est)}
    states |= {b.agent: (b.p, b.v, b.est) for b in fresh if b.lock is None and b.agent != me
               and slots.present(b.agent) and (b.agent in beaten) == mine_beaten}
    keys, mine = _move_keys(me, states, vacant, slots, cfg, mine_beaten)
    for slot in sorted(mine, key=lambda k: keys[me][k]):
        rank = sum(kk[slot] < keys[me][slot] for kk in keys.values() if slot in kk)
        if rank and (waited is None or waited.get(slot, 0.0) < rank * patience):
            continue  # a better placed candidate initiates (its turn)
        members = _move_members(me, slot, slots, mine_beaten)
        reason, c_old, c_new = mine[slot]
        return MovePick(slot, slots.max_epoch(slot), members, reason, c_old, c_new)
    return None


def _move_keys(me: int, states: dict[int, _State], vacant: list[int], slots: SlotView,
               cfg: SwapConfig, beaten: bool,
               ) -> tuple[dict[int, dict[int, tuple[int, float, int]]],
                          dict[int, tuple[str, float, float]]]:
    """Per candidate, per vacant slot it would move to, its rank key (fewer leader paths
    gained last, then higher cost at the slot, then higher index); and my own reasons and
    costs (old, new) per such slot. ``beaten``: the candidates lost their slots (any vacant
    slot will do, cheapest first)."""
    held = set(slots.holders())
    reach0 = leader_reach(cfg.graph, held)
    goals = cfg.goals[vacant]
    keys: dict[int, dict[int, tuple[int, float, int]]] = {}
    mine: dict[int, tuple[str, float, float]] = {}
    for a, (p, v, est) in states.items():
        sa = slots.slot_of(a)
        try:
            costs = agent_costs(np.asarray(p), np.asarray(v), np.asarray(est),
                                np.vstack([cfg.goals[sa], goals]), cfg.k1, cfg.k2,
                                cfg.criterion)
        except ValueError:  # a broadcast of another dimension: not of this swarm
            continue
        left = {sa} if slots.holder(sa) == a else set()
        ka = keys[a] = {}
        for k, slot in enumerate(vacant):
            gain = leader_reach(cfg.graph, (held - left) | {slot}) - reach0
            c_old, c_new = float(costs[0]), float(costs[k + 1])
            if beaten:
                reason = "conflict"
            elif gain > 0:
                reason = "leader"
            elif gain == 0 and c_old - c_new > cfg.move_margin:
                reason = "cost"
            else:
                continue
            ka[slot] = (0 if beaten else -gain, c_new, a)
            if a == me:
                mine[slot] = (reason, c_old, c_new)
    return keys, mine


def _move_members(me: int, slot: int, slots: SlotView, beaten: bool) -> tuple[Member, ...]:
    """The present holders of the slots adjacent to ``slot`` (they get me as a neighbour:
    each checks it hears me) and, unless my own slot is beaten, those of my slot's
    neighbours (they lose me: they must learn it even if out of my range). A holder I do not
    hear is asked all the same: its claim may be stale, and its vote (which carries its
    claim) corrects my picture."""
    g = slots.graph
    h = slots.holders()
    out: set[int] = set()
    out |= {h[k] for k in g.neighbours(slot) if k in h and h[k] != me}
    if not beaten:
        out |= {h[k] for k in g.neighbours(slots.slot) if k in h and h[k] != me}
    return tuple(Member(j, slots.slot_of(j), slots.epoch_of(j)) for j in sorted(out))


class Candidate(NamedTuple):
    """What :func:`may_initiate` needs of one heard agent: its index, the slot of its newest
    claim, p, v (d,) and its estimate flattened (3 d), as plain floats."""

    agent: int
    slot: int
    p: Sequence[float]
    v: Sequence[float]
    est: Sequence[float]


def _v_sum(p: Sequence[float], v: Sequence[float], est: Sequence[float],
           goal: Sequence[float], k1: float) -> float:
    """|e1|^2 + |e2|^2 = 2 V_i (eqs. (5)-(6), (8)), the terms of the "paper" criterion (the
    field agent's own float path, agent/core/scalar.py; k2 only enters u, not used here)."""
    _, e1, e2 = backstepping(p, v, est, goal, k1, 0.0, len(p))
    return 2.0 * lyapunov_v(e1, e2)


def may_initiate(me: Candidate, partners: Iterable[Candidate], cfg: SwapConfig) -> bool:
    """False only when :func:`select_partner` must return None: the greedy returns a pick
    only for a pair of its own in which it is the lower index and whose gain e_cur - e_new
    exceeds min_gain e_cur (Algorithm 1 Step 2), so if no such pair exists there is nothing to
    initiate. ``partners``: the agents it hears that hear it (the pairs
    :func:`select_partner` forms with it); those of lower index are skipped. Plain floats, so the
    field agent can ask at every assignment instant without building a view; a pair whose
    gain is within 1e-9 (relative) of zero counts as possibly improving (rounding here and
    in ``pair_scores`` may differ). Only the "paper" criterion without cycles is short-cut."""
    if cfg.criterion != "paper" or cfg.max_cycle_len > 2:  # (a cycle needs no pair of mine)
        return True
    goals, k1, keep = cfg.goal_rows, float(cfg.k1), 1.0 - cfg.min_gain
    ga = goals[me.slot]
    own = _v_sum(me.p, me.v, me.est, ga, k1)
    for c in partners:
        if c.agent < me.agent:  # the pair's lower index initiates: not this agent
            continue
        gc = goals[c.slot]
        e_cur = own + _v_sum(c.p, c.v, c.est, gc, k1)
        e_new = _v_sum(me.p, me.v, me.est, gc, k1) + _v_sum(c.p, c.v, c.est, ga, k1)
        # e_cur - e_new > min_gain e_cur  <=>  keep e_cur - e_new > 0
        if keep * e_cur - e_new > -1e-9 * (e_cur + e_new):
            return True
    return False


def overdue(since: dict[int, float], now_set: Collection[int], t: float,
            patience: float) -> list[int]:
    """Track since when each key of ``now_set`` has been in it (``since``, updated in place)
    and return those in it for at least ``patience``."""
    for k in [k for k in since if k not in now_set]:
        del since[k]
    for k in now_set:
        since.setdefault(k, t)
    return [k for k, t0 in since.items() if t - t0 >= patience]
