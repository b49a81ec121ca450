"""The assignment-instant schedule (agent.core.assignment.InstantSchedule) the field agent and
the lockstep simulator share, and V of eq. (8) (agent.core.control)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from agent.core import scalar
from agent.core.assignment import InstantSchedule
from agent.core.control import lyapunov_v, lyapunov_v_i


def _fired(sched: InstantSchedule, times) -> list[tuple[int, float]]:
    return [(sched.last, t) for t in times if sched.crossed(t)]


@pytest.mark.parametrize(("start_s", "period_s"), [(0.0, 0.05), (0.2, 0.05), (0.03, 0.1),
                                                   (1.0, 0.15)])
def test_the_fields_instants_are_the_simulators(start_s, period_s):
    dt = 0.001
    sim = _fired(InstantSchedule(start_s, period_s), [s * dt for s in range(3001)])
    # the field: 100 Hz ticks on the mission clock, which FollowerCore extrapolates from the
    # leader's samples (wall-clock jitter of a few ms, never backwards)
    rng = np.random.default_rng(1)
    ticks = np.cumsum(np.clip(rng.normal(0.01, 0.002, 400), 0.001, None)) - 0.01
    field = _fired(InstantSchedule(start_s, period_s), ticks[ticks <= 3.0].tolist())
    first = start_s if start_s > 0 else period_s
    assert sim[0][1] == pytest.approx(first)
    assert [k for k, _ in sim] == list(range(sim[0][0], sim[0][0] + len(sim)))
    for k, t in sim + field:  # each at the first step at or after t_k = start + k period
        assert t >= start_s + k * period_s - 1e-9
    ks_field = {k for k, _ in field}
    assert ks_field <= {k for k, _ in sim} and min(ks_field) == sim[0][0]
    # a 10 ms tick passes at most one instant of these periods: the field misses none
    assert sorted(ks_field) == [k for k, _ in sim if start_s + k * period_s <= field[-1][1]]


def test_steps_that_land_on_the_instants_fire_there():
    """With start_s and period_s multiples of the step, the instants are exactly the steps
    s > 0 with s >= start_step and (s - start_step) % period_steps == 0."""
    dt = 0.001
    for start_s, period_s in ((0.0, 0.05), (0.2, 0.05), (0.5, 0.1), (0.0, 0.001)):
        sched = InstantSchedule(start_s, period_s)
        got = [s for s in range(2001) if sched.crossed(s * dt)]
        k0, p = round(start_s / dt), round(period_s / dt)
        assert got == [s for s in range(1, 2001) if s >= k0 and (s - k0) % p == 0]


def test_schedule_edges():
    sched = InstantSchedule(0.0, 0.5)
    assert sched.index(0.0) == -1 and sched.index(0.49) == -1 and sched.index(0.5) == 1
    assert sched.crossed(1.6) and sched.last == 3 and not sched.crossed(1.7)  # once per step
    assert InstantSchedule(-0.2, 0.5).index(0.3) == 1  # t_1 = 0.3 > 0 is the first
    with pytest.raises(ValueError):
        InstantSchedule(0.0, 0.0)


def test_v_of_eq8():
    e1 = np.array([[3.0, 4.0], [0.0, 1.0]])
    e2 = np.array([[0.0, 0.0], [2.0, 0.0]])
    npt.assert_array_equal(lyapunov_v_i(e1, e2), [12.5, 2.5])
    assert lyapunov_v(e1, e2) == 15.0
    # of one agent's norms |e1_i|, |e2_i| (what telemetry carries): V_i
    assert lyapunov_v(5.0, 0.0) == 12.5 and lyapunov_v(1.0, 2.0) == 2.5
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    npt.assert_allclose(lyapunov_v(a, b), lyapunov_v_i(a, b).sum(), rtol=1e-14)
    npt.assert_allclose(lyapunov_v_i(a, b), [lyapunov_v(float(np.linalg.norm(x)),
                                                        float(np.linalg.norm(y)))
                                             for x, y in zip(a, b, strict=True)], rtol=1e-14)
    # the float path of one agent (the field's, agent/core/scalar.py)
    for x, y in zip(a, b, strict=True):
        npt.assert_allclose(scalar.lyapunov_v(x.tolist(), y.tolist()), lyapunov_v(x, y),
                            rtol=1e-14)
