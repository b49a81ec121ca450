"""Algorithm 1 (distributed goal assignment) in the slot view of the control graph.

Slots, their holders, control neighbours and leader links are the slot view
(agent/core/slots.py): agent i starts in slot i, and exchanging the slots of alpha and beta
is the rule of eq. (12) for every neighbour set and the goals. Because the slot graph never
changes, the spanning-tree property (Assumption 4) is kept by every swap; Assumption 6
ensures the new control edges are communication edges. Here the view is the true
assignment of the idealised setting (every claim known, a permutation).

Indices in this module are 0-based array indices (agent id = index + 1).

Criteria (Step 3 / Step 4 of Algorithm 1):
* ``paper``: e_cur = sum_j |e_alpha,j|^2 + |e_beta,j|^2 under the current goals, e_new the
  same under the exchanged goals (with zeta recomputed, eq. (6)); swap when e_cur > e_new.
* ``cost_to_go``: the same comparison on the remaining cost J = 1/2 e'Pe (see lyapunov.py).

Minimum gain (``[assignment] min_gain``, docs/swap-protocol.md "Minimum gain"): the
comparison is e_cur - e_new > min_gain e_cur (:func:`improves`), so an exchange must lower
the pair's criterion by more than that fraction of it; with 0 it is the paper's
e_cur > e_new. The idealised path here, the field agent's selection and the votes
(swap_select.py, swap_vote.py) all apply this one rule, so an exchange the next instants'
noise would undo is not made in the simulator either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from agent.core.control import error_surfaces, lyapunov_v
from agent.core.lyapunov import cost_to_go
from agent.core.slots import SlotView
from gscommon.scenario import CRITERIA, SCHEDULES, AssignmentConfig

__all__ = ["CRITERIA", "InstantSchedule", "SwapRecord", "assumption6", "comm_adjacency",
           "candidate_pairs", "evaluate_pair", "improves", "pair_scores", "select_swaps",
           "swap_participants"]


@dataclass
class InstantSchedule:
    """The assignment instants t_k, k = 0, 1, ..., those with t_k > 0 (with start_s = 0 the
    first is the first gap), on a clock that advances in steps: the field agent's mission
    clock at its control rate, the lockstep simulator's s dt. One call of :meth:`crossed`
    per step; Algorithm 1 runs at the first step at or after each t_k (once when a step
    passes several).

    ``schedule`` (``[assignment] schedule``, docs/paper-notes.md "Dense early, sparse
    later"): ``"even"`` (the paper's) t_k = start_s + k period_s; ``"geometric"`` the gap
    after t_k is min(period_s growth^k, period_max_s), so t_k = start_s + period_s
    (growth^k - 1) / (growth - 1) until the gap reaches period_max_s, then evenly spaced
    by it: dense while the errors are large, sparse once little is left to exchange."""

    start_s: float
    period_s: float
    last: int = -1  # index of the newest instant crossed
    schedule: str = "even"
    growth: float = 1.0
    period_max_s: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and math.isfinite(self.period_s)
                and self.period_s > 0):
            raise ValueError(f"InstantSchedule: expected a finite start and a positive period, "
                             f"found {self.start_s}, {self.period_s}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"InstantSchedule: unknown schedule {self.schedule!r}; expected "
                             f"one of {', '.join(SCHEDULES)}")
        if self.schedule == "geometric" and not (
                math.isfinite(self.growth) and self.growth >= 1.0
                and self.period_max_s >= self.period_s):
            raise ValueError(f"InstantSchedule: a geometric schedule needs growth >= 1 and "
                             f"period_max_s >= period_s, found growth {self.growth}, "
                             f"period_max_s {self.period_max_s}, period_s {self.period_s}")
        self._geometric = self.schedule == "geometric" and self.growth > 1.0
        if self._geometric:
            g, p0 = self.growth, self.period_s
            # the first k whose gap period_s g^k reaches period_max_s, and t_k - start there
            ratio = self.period_max_s / p0
            self._k_cap = math.ceil(math.log(ratio) / math.log(g) - 1e-12) if ratio > 1 else 0
            self._s_cap = self._offset(self._k_cap)

    @classmethod
    def of(cls, a: AssignmentConfig) -> InstantSchedule:
        """The schedule of a scenario's ``[assignment]``."""
        return cls(a.start_s, a.period_s, schedule=a.schedule, growth=a.growth,
                   period_max_s=a.period_max_s)

    def _offset(self, k: int) -> float:
        """t_k - start_s of the geometric schedule."""
        g, p0 = self.growth, self.period_s
        if k <= getattr(self, "_k_cap", k):
            return p0 * (g ** k - 1.0) / (g - 1.0)
        return self._s_cap + (k - self._k_cap) * self.period_max_s

    def time_of(self, k: int) -> float:
        """t_k [s]."""
        if not self._geometric:
            return self.start_s + k * self.period_s
        return self.start_s + self._offset(k)

    def _k_at(self, x: float) -> int:
        """The largest k with t_k - start_s <= x (up to rounding), geometric schedule."""
        if x < 0:
            return -1 if x < -1e-9 * self.period_s else 0
        if x >= self._s_cap:
            k = self._k_cap + math.floor((x - self._s_cap) / self.period_max_s + 1e-9)
        else:
            g = self.growth
            k = math.floor(math.log(1.0 + x * (g - 1.0) / self.period_s) / math.log(g))
        tol = 1e-9 * self.period_s
        while self._offset(k + 1) <= x + tol:
            k += 1
        while k > 0 and self._offset(k) > x + tol:
            k -= 1
        return k

    def index(self, t_s: float) -> int:
        """k of the newest instant at or before ``t_s`` (-1 before the first). A clock that
        lands on t_k up to rounding (1e-9 of a period) counts as on it."""
        if not self._geometric:
            k = math.floor((t_s - self.start_s) / self.period_s + 1e-9)
            first = 0 if self.start_s > 0 else math.floor(-self.start_s / self.period_s) + 1
            return k if k >= first else -1
        k = self._k_at(t_s - self.start_s)
        first = 0 if self.start_s > 0 else self._k_at(-self.start_s) + 1
        return k if k >= first else -1

    def crossed(self, t_s: float) -> bool:
        """Whether the step to ``t_s`` reached a new instant."""
        k = self.index(t_s)
        if k > self.last:
            self.last = k
            return True
        return False


@dataclass(frozen=True)
class SwapRecord:
    """One executed exchange: tau_g and what was compared. Agents/slots are 0-based indices.
    A pair, or a k-party cycle (docs/swap-protocol.md "k-party cycles"): agents[i] takes the
    slot agents[i + 1] held (the last one agents[0]'s); e_cur/e_new sum over the agents."""

    t_s: float
    agents: tuple[int, ...]
    slots_before: tuple[int, ...]
    e_cur: float
    e_new: float
    criterion: str

    def as_dict(self) -> dict[str, object]:
        """User-facing form: agent and slot ids are 1-based like the paper."""
        before = [s + 1 for s in self.slots_before]
        return {"t": round(self.t_s, 9), "agents": [a + 1 for a in self.agents],
                "slots_before": before, "slots_after": before[1:] + before[:1],
                "e_cur": self.e_cur, "e_new": self.e_new, "criterion": self.criterion}


def comm_adjacency(p: np.ndarray, comm_range_m: float) -> np.ndarray:
    """(n, n) bool communication graph G: |p_i - p_j| <= R, i != j (Assumption 2)."""
    diff = p[:, None, :] - p[None, :, :]
    d2 = np.einsum("ijk,ijk->ij", diff, diff)
    adj = d2 <= comm_range_m * comm_range_m
    np.fill_diagonal(adj, False)
    return adj


def assumption6(table: SlotView, comm: np.ndarray, a: int, b: int) -> bool:
    """Assumption 6: N_bar_a - {b} subset N_b and N_bar_b - {a} subset N_a; and a, b talk."""
    if not comm[a, b]:
        return False
    na = table.neighbours(a) - {b}
    nb = table.neighbours(b) - {a}
    return all(comm[b, m] for m in na) and all(comm[a, m] for m in nb)


def evaluate_pair(p: np.ndarray, v: np.ndarray, est: np.ndarray, goal_a: np.ndarray,
                  goal_b: np.ndarray, k1: float, k2: float,
                  criterion: str = "paper") -> tuple[float, float]:
    """(e_cur, e_new) of Algorithm 1 Step 3 for the pair (rows 0 and 1 of p, v, est).

    p, v (2, d); est (2, 3, d) the two agents' own leader estimates; goal_a/goal_b (d,) the
    current goals of the first and second agent. ``criterion`` selects the measure.
    """
    cur = np.stack([goal_a, goal_b])
    new = np.stack([goal_b, goal_a])
    e1c, e2c = error_surfaces(p, v, est, cur, k1)
    e1n, e2n = error_surfaces(p, v, est, new, k1)
    if criterion == "paper":
        return 2.0 * lyapunov_v(e1c, e2c), 2.0 * lyapunov_v(e1n, e2n)
    if criterion == "cost_to_go":
        return (float(np.sum(cost_to_go(e1c, e2c, k1, k2))),
                float(np.sum(cost_to_go(e1n, e2n, k1, k2))))
    raise ValueError(f"unknown criterion {criterion!r}; expected one of {', '.join(CRITERIA)}")


def improves(e_cur: np.ndarray | float, e_new: np.ndarray | float,
             min_gain: float = 0.0) -> np.ndarray:
    """Algorithm 1's swap condition with a minimum gain: e_cur - e_new > min_gain e_cur
    (elementwise; bool array, 0-d for scalars). min_gain = 0 is the paper's e_cur > e_new."""
    cur = np.asarray(e_cur, dtype=float)
    out: np.ndarray = (cur - np.asarray(e_new, dtype=float)) > min_gain * cur
    return out


def swap_participants(table: SlotView, a: int, b: int) -> frozenset[int]:
    """alpha, beta and every m whose control neighbours change (N_bar_alpha u N_bar_beta)."""
    return frozenset({a, b}) | table.neighbours(a) | table.neighbours(b)


def candidate_pairs(p: np.ndarray, comm_range_m: float) -> np.ndarray:
    """(m, 2) int pairs (a < b) of agents within communication range, via a k-d tree."""
    tree = cKDTree(p)
    pairs = tree.query_pairs(comm_range_m, output_type="ndarray")
    return np.asarray(pairs, dtype=np.intp).reshape(-1, 2)


def pair_scores(p: np.ndarray, v: np.ndarray, est: np.ndarray, agent_goals: np.ndarray,
                pairs: np.ndarray, k1: float, k2: float,
                criterion: str = "paper") -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`evaluate_pair` over ``pairs`` (m, 2): returns e_cur (m,), e_new (m,).

    p, v, agent_goals (n, d); est (n, 3, d).
    """
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; expected one of {', '.join(CRITERIA)}")
    a, b = pairs[:, 0], pairs[:, 1]
    out = []
    for ga, gb in ((agent_goals[a], agent_goals[b]), (agent_goals[b], agent_goals[a])):
        e1a, e2a = error_surfaces(p[a], v[a], est[a], ga, k1)
        e1b, e2b = error_surfaces(p[b], v[b], est[b], gb, k1)
        if criterion == "paper":
            # 2 (V_a + V_b) of eq. (8) (lyapunov_v_i) written out: this summation order is
            # the one every recorded e_cur/e_new was computed with
            val = (np.sum(e1a**2, -1) + np.sum(e2a**2, -1) + np.sum(e1b**2, -1)
                   + np.sum(e2b**2, -1))
        else:
            val = cost_to_go(e1a, e2a, k1, k2) + cost_to_go(e1b, e2b, k1, k2)
        out.append(val)
    return out[0], out[1]


def select_swaps(t_s: float, p: np.ndarray, v: np.ndarray, est: np.ndarray,
                 table: SlotView, goals: np.ndarray, k1: float, k2: float,
                 comm_range_m: float, criterion: str = "paper", max_swaps: int = 1,
                 min_gain: float = 0.0) -> tuple[SlotView, list[SwapRecord]]:
    """The idealised assignment instant t_k: atomic swaps on the states at t_k^-.

    Every pair (alpha, beta) in communication range with e_cur - e_new > min_gain e_cur
    (:func:`improves`) that satisfies Assumption 6 is a candidate; the one with the largest
    improvement is executed, then further ones whose participant sets (alpha, beta and their
    control neighbours) are disjoint from all executed ones — what the distributed
    protocol's locks allow — up to ``max_swaps``. Disjoint participant sets leave a later
    pair's goals and neighbour sets untouched by earlier swaps, so its scores stay valid.
    p, v (n, d); est (n, 3, d); goals (n, d) indexed by slot; ``table`` the assignment (every
    agent's claim known). Returns the new table (``table`` itself is not changed) and the
    records (empty when nothing improves).
    """
    pairs = candidate_pairs(p, comm_range_m)
    if pairs.shape[0] == 0:
        return table, []
    slot_of0 = table.slot_array()
    e_cur, e_new = pair_scores(p, v, est, goals[slot_of0], pairs, k1, k2, criterion)
    gain = e_cur - e_new
    better = np.flatnonzero(improves(e_cur, e_new, min_gain))
    order = better[np.lexsort((pairs[better, 1], pairs[better, 0], -gain[better]))]
    r2 = comm_range_m * comm_range_m
    records: list[SwapRecord] = []
    locked: set[int] = set()
    n = table.n
    for idx in order:
        if len(records) >= max_swaps or len(locked) >= n:
            break
        a, b = int(pairs[idx, 0]), int(pairs[idx, 1])
        if a in locked or b in locked:
            continue
        na, nb = table.neighbours(a), table.neighbours(b)
        parts = frozenset({a, b}) | na | nb
        if parts & locked:
            continue
        # Assumption 6: N_bar_a - {b} within range of b, N_bar_b - {a} within range of a.
        ia = np.fromiter(na - {b}, dtype=np.intp)
        ib = np.fromiter(nb - {a}, dtype=np.intp)
        if (np.any(np.sum((p[ia] - p[b]) ** 2, axis=1) > r2) or
                np.any(np.sum((p[ib] - p[a]) ** 2, axis=1) > r2)):
            continue
        records.append(SwapRecord(t_s, (a, b), (int(slot_of0[a]), int(slot_of0[b])),
                                  float(e_cur[idx]), float(e_new[idx]), criterion))
        locked |= parts
        table = table.swapped(a, b)
    return table, records
