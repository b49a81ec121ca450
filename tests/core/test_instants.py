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


def test_geometric_instants_are_dense_early_and_sparse_later():
    """schedule = "geometric": gaps period_s growth^k, capped at period_max_s; every
    instant fires once, at the first step at or after it, the field's ticks included."""
    sched = InstantSchedule(0.0, 0.01, schedule="geometric", growth=2.0, period_max_s=0.16)
    want = [0.01, 0.03, 0.07, 0.15, 0.31, 0.47, 0.63, 0.79, 0.95]  # gaps .01 .02 .04 .08 .16
    dt = 0.001
    got = [s * dt for s in range(1001) if sched.crossed(s * dt)]
    npt.assert_allclose(got, want, atol=1e-12)
    assert [sched.time_of(k) for k in range(1, 4)] == pytest.approx([0.01, 0.03, 0.07])
    rng = np.random.default_rng(4)
    ticks = np.cumsum(np.clip(rng.normal(0.01, 0.002, 120), 0.001, None))
    field = InstantSchedule(0.0, 0.01, schedule="geometric", growth=2.0, period_max_s=0.16)
    fired = [t for t in ticks[ticks <= 1.0] if field.crossed(float(t))]
    # a tick passes the early instants in bunches (one call each), later each on its own
    assert all(t >= w - 1e-9 for t, w in zip(fired[-4:], want[-4:], strict=True))
    assert field.last == len(want)


def test_geometric_with_start_and_growth_one():
    even = InstantSchedule(0.2, 0.05)
    flat = InstantSchedule(0.2, 0.05, schedule="geometric", growth=1.0, period_max_s=1.0)
    times = [s * 0.001 for s in range(1500)]
    assert [even.crossed(t) for t in times] == [flat.crossed(t) for t in times]
    late = InstantSchedule(0.5, 0.1, schedule="geometric", growth=3.0, period_max_s=0.5)
    assert late.index(0.49) == -1 and late.index(0.5) == 0 and late.index(0.6) == 1
    assert late.index(0.89) == 1 and late.index(0.9) == 2  # t_2 = 0.5 + 0.1 + 0.3
    assert late.index(0.9 + 0.5 * 3) == 5  # past the cap (gap 0.9 > 0.5: 0.5 from k = 2)


@pytest.mark.parametrize(("kw", "match"), [
    ({"schedule": "random"}, "unknown schedule"),
    ({"schedule": "geometric", "growth": 0.5, "period_max_s": 1.0}, "growth >= 1"),
    ({"schedule": "geometric", "growth": 2.0, "period_max_s": 0.01}, "period_max_s >="),
])
def test_bad_schedules_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        InstantSchedule(0.0, 0.05, **kw)


def _with_assignment_lines(extra: str):
    from pathlib import Path

    from gscommon.scenario import parse_scenario

    root = Path(__file__).resolve().parents[2]
    text = (root / "scenarios" / "pentagon.toml").read_text()
    return parse_scenario(text.replace("period_s = 0.05\n", "period_s = 0.05\n" + extra),
                          source="<test>")


def test_scenario_schedule_keys():
    from gscommon.scenario import GEOMETRIC_DEFAULTS, ScenarioError

    a = _with_assignment_lines("").assignment
    assert a.schedule == "even"  # the paper's, and what every shipped scenario keeps
    a = _with_assignment_lines('schedule = "geometric"\n').assignment
    assert (a.schedule, a.growth, a.period_max_s) == ("geometric", *GEOMETRIC_DEFAULTS)
    sched = InstantSchedule.of(_with_assignment_lines(
        'schedule = "geometric"\ngrowth = 2.0\nperiod_max_s = 0.2\n').assignment)
    assert [sched.time_of(k) for k in range(4)] == pytest.approx([0.0, 0.05, 0.15, 0.35])
    for extra, key, words in (
            ("growth = 2.0\n", "assignment.growth", 'only with schedule = "geometric"'),
            ('schedule = "fast"\n', "assignment.schedule", "geometric"),
            ('schedule = "geometric"\ngrowth = 0.9\n', "assignment.growth", "[1, 100]"),
            ('schedule = "geometric"\nperiod_max_s = 0.01\n', "assignment.period_max_s",
             "0.05")):
        with pytest.raises(ScenarioError) as exc:
            _with_assignment_lines(extra)
        assert key in str(exc.value) and words in str(exc.value)
