"""ground/recording/fidelity.py: field vs protocol-sim ratios, exchanges and swap-backs."""

from __future__ import annotations

import pytest

from ground.recording.fidelity import compare_runs, compare_text, exchanges, swap_backs


def _sw(t: float, a: int, b: int) -> dict[str, object]:
    return {"t": t, "agents": [a, b]}


def test_an_exchange_of_the_same_pair_with_nothing_between_is_a_swap_back():
    swaps = [_sw(0.07, 2, 1), _sw(0.12, 3, 5), _sw(0.18, 1, 2)]
    assert swap_backs(swaps) == [{"agents": [1, 2], "t": 0.18,
                                  "after_s": pytest.approx(0.11)}]
    # in between, 2 exchanged with 4: the second 1-2 does not restore the first's slots
    assert swap_backs([_sw(0.07, 1, 2), _sw(0.12, 2, 4), _sw(0.18, 1, 2)]) == []
    # order is by time, whatever the list's
    assert exchanges([_sw(0.2, 5, 3), _sw(0.1, 2, 1)]) == [[1, 2], [3, 5]]
    assert swap_backs([_sw(0.3, 2, 1), _sw(0.1, 1, 2)])[0]["t"] == 0.3


def _run(int_d: float, int_v: float, swaps: list[dict[str, object]]) -> dict[str, object]:
    return {"integral_sum_delta_sq": int_d, "integral_V": int_v, "swaps": swaps}


def test_compare_runs_gives_the_ratios_and_says_whether_the_exchanges_match():
    field = _run(3.0, 2.2, [_sw(0.08, 1, 2), _sw(0.2, 1, 2)])
    sim = _run(2.0, 2.0, [_sw(0.07, 2, 1)])
    c = compare_runs(field, sim)
    assert c["integral_sum_delta_sq_ratio_field_over_sim"] == pytest.approx(1.5)
    assert c["integral_V_ratio_field_over_sim"] == pytest.approx(1.1)
    assert (c["field_exchanges"], c["sim_exchanges"]) == ([[1, 2], [1, 2]], [[1, 2]])
    assert not c["same_exchanges"] and len(c["field_swap_backs"]) == 1
    assert c["sim_swap_backs"] == []
    assert compare_text(c) == ("field/sim int sum|d|^2 = 1.5, int V = 1.1; exchanges "
                               "different (field 1-2 1-2; sim 1-2); swap-backs field 1, sim 0")
    same = compare_runs(_run(1.0, 1.0, []), _run(0.0, 0.0, []))
    assert same["same_exchanges"] and same["integral_V_ratio_field_over_sim"] is None
    assert "int V = n/a" in compare_text(same) and "field none; sim none" in compare_text(same)
