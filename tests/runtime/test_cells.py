"""Range-filtering cells (gscommon.keys.CellGrid, agent/runtime/cells.py): every agent
within R is in the subscribed block whatever the path; take-off and the first seconds of
Examples 1 and 2 re-centre nothing; moving from cell to cell inside the block declares
nothing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.runtime.cells import CellSubscriptions
from gscommon.keys import CellGrid, Keys
from gscommon.scenario import Scenario
from tests.conftest import examples
from tests.runtime.fake_zenoh import FakeSession


@settings(max_examples=examples(200), deadline=None)
@given(dim=st.sampled_from([2, 3]), eta=st.floats(0.05, 1.0),
       r=st.floats(0.5, 50.0), seed=st.integers(0, 2**32 - 1))
def test_every_agent_within_range_publishes_inside_the_block(dim, eta, r, seed):
    grid = CellGrid(r, dim, eta)
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3 * r, 3 * r, dim)
    home = grid.cell_of(p)
    block = set(grid.block(home))
    for _ in range(300):  # a random walk with steps up to 0.3 R, re-centred as the agent is
        p = p + rng.uniform(-0.3 * r, 0.3 * r, dim)
        if grid.needs_recentre(home, p):
            home = grid.cell_of(p)
            block = set(grid.block(home))
        d = rng.normal(size=dim)
        q = p + d / np.linalg.norm(d) * r * rng.uniform(0.0, 1.0) ** (1 / dim)
        q_edge = p + d / np.linalg.norm(d) * r  # exactly at R
        assert grid.cell_of(q) in block and grid.cell_of(q_edge) in block


def _leader_p(sc: Scenario, t_s: float) -> np.ndarray:
    ld = sc.leader
    return ld.offset + ld.rate * t_s + ld.amplitude * np.sin(ld.omega * t_s + ld.phase)


def _recentres(sc: Scenario, eta: float, horizon_s: float) -> int:
    """Re-centres of every agent flying from its initial position towards any goal (any
    slot: exchanges) around the moving leader, straight, over ``horizon_s``."""
    grid = CellGrid(sc.assignment.comm_range_m, sc.dim, eta)
    p0, _ = sc.initial_state()
    n = 0
    for i in range(sc.n_agents):
        for k in range(sc.n_agents):
            home = grid.cell_of(p0[i])
            for t in np.linspace(0.0, horizon_s, 41):
                s = min(1.0, t / (0.5 * horizon_s))  # there by half the horizon
                p = p0[i] + s * (sc.goals[k] + _leader_p(sc, t) - p0[i])
                if grid.needs_recentre(home, p):
                    home, n = grid.cell_of(p), n + 1
    return n


@pytest.mark.parametrize(("name", "horizon_s"), [("pentagon", 4.0), ("sphere14", 20.0)])
def test_take_off_and_the_first_metres_re_centre_no_cell(name, horizon_s, request):
    """Example 1's first 4 s (the leader 0.8 m on, every exchange long done: the first
    re-centre comes when it is ~1 m on) and Example 2's take-off from the ground to 35 m
    and whole 20 s."""
    sc = request.getfixturevalue(name)
    assert _recentres(sc, 1.0, horizon_s) == 0  # the default hysteresis: margin R
    assert _recentres(sc, 0.25, horizon_s) > 0  # the former margin 0.25 R did


def test_a_block_declares_its_publishers_and_moving_inside_it_declares_nothing():
    ses = FakeSession()
    counts: list[str] = []
    cells = CellSubscriptions(ses, Keys("t"), CellGrid(2.0, 2), 3,  # type: ignore[arg-type]
                              count=counts.append)
    assert cells.update((0.1, 0.1))
    assert sorted(c for c in counts) == ["decl_cell_pub"] * 9 + ["decl_cell_sub"] * 9
    ses.log.clear()
    for p in [(-0.1, 0.1), (-0.1, -0.1), (0.1, -1.9), (3.9, 3.9), (-1.9, -1.9)]:
        assert not cells.update(p)  # within the margin (R) of home cell (0, 0)
        cells.publish(p, b"x")
    assert all(e.startswith("put gs/t/est/") for e in ses.log)
    assert ses.log[1] == "put gs/t/est/-1_-1/3"
    ses.log.clear()
    assert cells.update((6.1, 0.0))  # 2.1 m past the home cell's edge: re-centre on (1, 0)
    first_undeclared = next(i for i, e in enumerate(ses.log) if e.startswith("-"))
    assert all(e.startswith(("+", "pub")) for e in ses.log[:first_undeclared])
    assert all(e.startswith("-") or "pub" in e for e in ses.log[first_undeclared:])
    assert len([e for e in ses.log if e.startswith("+")]) == 3  # the column x = 2 is new
    cells.close()
    assert all(e.undeclared for e in ses.entities)
