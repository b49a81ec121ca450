"""Algorithm 1 Steps 1-3 on one agent's local view: which swap, if any, it should initiate.

The idealised assignment (``select_swaps`` in assignment.py) sees every agent. An agent in the
field sees itself and the agents it hears. :func:`select_partner` runs the same greedy --
pairs in communication range ordered by gain e_cur - e_new (ties by index), Assumption 6,
participant sets disjoint, at most ``max_swaps`` -- over that local set only, using the
heard sets and locks the broadcasts carry. Agents that hear the same neighbourhood compute
the same selection, so only one of them (the pair's lower index) initiates and concurrent
prepares over overlapping neighbourhoods are rare; they stay safe anyway (locks refuse).
With everybody in range and no locks, the selection equals ``select_swaps`` on the same data.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from agent.core.assignment import pair_scores
from agent.core.scalar import backstepping, lyapunov_v
from agent.core.slots import SlotView
from agent.core.swap_messages import Broadcast, Member
from agent.core.swap_types import LocalView, SwapConfig

__all__ = ["Candidate", "Pick", "may_initiate", "select_partner"]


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
    (e_cur > e_new) by decreasing gain (ties by index), and e_cur, e_new (m,); None
    without a pair."""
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
    better = np.flatnonzero(gain > 0)
    order = better[np.lexsort((pa[better, 1], pa[better, 0], -gain[better]))]
    return pa, order, e_cur, e_new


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
    is positive (Algorithm 1 Step 2), so if no such pair exists there is nothing to
    initiate. ``partners``: the agents it hears that hear it (the pairs
    :func:`select_partner` forms with it); those of lower index are skipped. Plain floats, so the
    field agent can ask at every assignment instant without building a view; a pair whose
    gain is within 1e-9 (relative) of zero counts as possibly improving (rounding here and
    in ``pair_scores`` may differ). Only the "paper" criterion is short-cut."""
    if cfg.criterion != "paper":
        return True
    goals, k1 = cfg.goal_rows, float(cfg.k1)
    ga = goals[me.slot]
    own = _v_sum(me.p, me.v, me.est, ga, k1)
    for c in partners:
        if c.agent < me.agent:  # the pair's lower index initiates: not this agent
            continue
        gc = goals[c.slot]
        e_cur = own + _v_sum(c.p, c.v, c.est, gc, k1)
        e_new = _v_sum(me.p, me.v, me.est, gc, k1) + _v_sum(c.p, c.v, c.est, ga, k1)
        if e_cur - e_new > -1e-9 * (e_cur + e_new):
            return True
    return False
