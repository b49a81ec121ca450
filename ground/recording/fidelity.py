"""How closely a field run followed the lockstep protocol simulation from the same initial
state (``goalswap plot --compare-sim``, ``goalswap up --compare-sim``,
bench/bench_fidelity.py): the field / sim ratios of ∫Σ‖δ‖² dt and ∫V dt, the exchanges of
each (pairs in order) and the swap-backs.

A *swap-back* is an exchange of the same pair as an earlier one with no exchange involving
either agent in between: it restores both agents' slots, undoing the earlier exchange
(docs/swap-protocol.md "Minimum gain"). Pure functions of summary dicts (the ``swaps`` lists
of ``RunResult.summary()``: dicts with ``t`` [s] and ``agents`` [i, j], 1-based).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["SwapBack", "compare_runs", "compare_text", "exchanges", "swap_backs"]

SwapBack = dict[str, Any]  # {"agents": [i, j], "t": undo time [s], "after_s": gap [s]}


def exchanges(swaps: Sequence[Mapping[str, Any]]) -> list[list[int]]:
    """The pairs of ``swaps`` in time order, each sorted ([[1, 2], [3, 5], ...])."""
    ordered = sorted(swaps, key=lambda s: float(s["t"]))
    return [sorted(int(a) for a in s["agents"]) for s in ordered]


def swap_backs(swaps: Sequence[Mapping[str, Any]]) -> list[SwapBack]:
    """The exchanges that undo an earlier one (module doc), in time order."""
    ordered = sorted(swaps, key=lambda s: float(s["t"]))
    out: list[SwapBack] = []
    for k, s in enumerate(ordered):
        pair = frozenset(int(a) for a in s["agents"])
        for j in range(k - 1, -1, -1):
            earlier = frozenset(int(a) for a in ordered[j]["agents"])
            if earlier == pair:
                t, t0 = float(s["t"]), float(ordered[j]["t"])
                out.append({"agents": sorted(pair), "t": t, "after_s": t - t0})
                break
            if earlier & pair:
                break
    return out


def _ratio(num: float, den: float) -> float | None:
    return num / den if den > 0 and math.isfinite(num) and math.isfinite(den) else None


def compare_runs(field: Mapping[str, Any], sim: Mapping[str, Any]) -> dict[str, Any]:
    """Field vs sim from two run summaries (``RunResult.summary()``): the ratios
    field / sim of ∫Σ‖δ‖² dt and ∫V dt (None when the sim's is 0), both runs' exchanges,
    whether they are the same pairs in the same order, and each run's swap-backs."""
    fx, sx = exchanges(field["swaps"]), exchanges(sim["swaps"])
    return {
        "integral_sum_delta_sq_ratio_field_over_sim":
            _ratio(float(field["integral_sum_delta_sq"]), float(sim["integral_sum_delta_sq"])),
        "integral_V_ratio_field_over_sim":
            _ratio(float(field["integral_V"]), float(sim["integral_V"])),
        "field_exchanges": fx,
        "sim_exchanges": sx,
        "same_exchanges": fx == sx,
        "field_swap_backs": swap_backs(field["swaps"]),
        "sim_swap_backs": swap_backs(sim["swaps"]),
    }


def compare_text(cmp: Mapping[str, Any]) -> str:
    """One line: the two ratios, the exchanges and the swap-backs of a :func:`compare_runs`."""
    def num(x: object) -> str:
        return f"{x:.3g}" if isinstance(x, int | float) else "n/a"

    def pairs(xs: Sequence[Sequence[int]]) -> str:
        return " ".join(f"{a}-{b}" for a, b in xs) or "none"

    fb, sb = len(cmp["field_swap_backs"]), len(cmp["sim_swap_backs"])
    same = "same" if cmp["same_exchanges"] else "different"
    return (f"field/sim int sum|d|^2 = {num(cmp['integral_sum_delta_sq_ratio_field_over_sim'])}"
            f", int V = {num(cmp['integral_V_ratio_field_over_sim'])}; exchanges {same} "
            f"(field {pairs(cmp['field_exchanges'])}; sim {pairs(cmp['sim_exchanges'])}); "
            f"swap-backs field {fb}, sim {sb}")
