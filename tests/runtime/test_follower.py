"""agent.follower.FollowerCore: the field agent's per-tick logic, with fake messages/clock."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt
import pytest

from agent.core import LeaderTrajectory
from agent.follower import FollowerCore
from gscommon.wire import Estimate, LeaderState

US = 1_000_000


def _leader(sc, t_s: float, stamp_us: int, running: bool = True) -> LeaderState:
    p, v, u = LeaderTrajectory.from_config(sc.leader).state(t_s)
    return LeaderState(int(t_s * US), stamp_us, running, tuple(p), tuple(v), tuple(u))


def _est(agent, slot, t_us, p=(0.0, 0.0), epoch=0, est=(0.0,) * 6):
    return Estimate(agent, slot, epoch, t_us, p, (0.0, 0.0), est)


def test_neighbours_follow_the_slot_graph_and_epochs(pentagon):
    core = FollowerCore(pentagon, 1, 0.01)  # slot 1 in the ring 1-2-3-4-5-1
    assert core.neighbours() == (2, 5)
    assert core.leader_linked
    # agent 3 announces it now holds slot 2 (index 1) with a higher epoch
    assert core.on_estimate(_est(3, 1, 10, epoch=4), 10)
    assert core.neighbours() == (3, 5)
    # an older epoch does not overwrite
    assert core.on_estimate(_est(2, 1, 11, epoch=2), 11)
    assert core.neighbours() == (3, 5)
    # agent 3 left slot 3 for slot 2: slot 3 is vacant until its new holder is heard of
    assert core.slots.vacant() == {2}


def test_the_follower_and_its_swap_machine_read_one_slot_view(pentagon):
    from agent.core.swap_messages import Decision, TxnId
    from agent.runtime.swapper import SwapAdapter
    from gscommon.wire import Swap

    core = FollowerCore(pentagon, 3, 0.01)  # slot 3: neighbours 2 and 4
    sent = []
    ad = SwapAdapter(core, lambda *a: sent.append(a), lambda *a, **k: None)
    assert ad.sm.slots is core.slots and core.neighbours() == (2, 4)
    # agent 3 is a member of 1 <-> 2 (slots 1, 2): the COMMIT it receives makes 1 its
    # neighbour at once, before any broadcast of 1 or 2 says so
    dec = Decision(TxnId(0, 1), True, 1, 0, 1, 1)
    ad.on_swap(1.0, Swap(1, 3, dec.to_dict()), ad.view(1.0, (0.0, 0.0), (0.0, 0.0)))
    assert core.neighbours() == (1, 4) and sent  # and it acknowledged
    # the machine's own slot change is the core's (and so every broadcast's)
    ad.sm.slot, ad.sm.epoch = 0, 2
    assert (core.slot, core.epoch) == (0, 2) and core.estimate_fields(0, (0, 0), (0, 0))[1:3] \
        == (0, 2)


def test_bad_samples_are_counted_and_dropped(pentagon):
    core = FollowerCore(pentagon, 1, 0.01)
    assert not core.on_estimate(_est(9, 0, 1), 1)  # unknown agent
    assert not core.on_estimate(_est(1, 0, 1), 1)  # our own id from elsewhere
    assert not core.on_estimate(_est(2, 1, 1, p=(5.0, 0.0)), 1)  # beyond R = 2
    assert core.on_estimate(_est(2, 1, 5), 5)
    assert not core.on_estimate(_est(2, 1, 4), 6)  # reordered (older than the kept one)
    assert dict(core.faults) == {"unknown_agent": 1, "duplicate_id": 1, "out_of_range": 1,
                                 "reordered": 1}


def test_no_control_before_the_mission_runs(pentagon):
    core = FollowerCore(pentagon, 1, 0.01)
    r = core.tick(0, np.array([0.3, 0.1]), np.zeros(2))
    assert not r.running and np.all(r.u == 0)
    core.on_leader(_leader(pentagon, 0.0, 0, running=False), 0)
    assert not core.tick(0, np.zeros(2), np.zeros(2)).running
    assert core.est is None


def test_tick_uses_fresh_neighbours_and_the_leader_only(pentagon):
    core = FollowerCore(pentagon, 1, 0.01, stale_s=0.05)
    now = 10 * US
    core.on_leader(_leader(pentagon, 1.0, now - 2000), now - 1000)
    core.on_estimate(_est(2, 1, now - 5000), now)  # fresh
    core.on_estimate(_est(5, 4, now - 80_000), now)  # stale (80 ms)
    r = core.tick(now, np.array([0.2, 0.0]), np.zeros(2))
    assert r.running and r.leader_used
    assert r.neighbours_used == (2,)
    # agent 3 is not a control neighbour of slot 1: never used even if fresh
    core.on_estimate(_est(3, 2, now), now)
    r = core.tick(now + 10_000, np.array([0.2, 0.0]), np.zeros(2))
    assert 3 not in r.neighbours_used


def test_a_lone_leader_linked_agent_tracks_the_leader_and_its_goal(pentagon):
    """With every neighbour silent, eq. (2) reduces to the leader term: the estimate
    converges to p0 and the controller drives p to p0 + G_1 (double integrator by hand)."""
    core = FollowerCore(pentagon, 1, 0.01)
    traj = LeaderTrajectory.from_config(pentagon.leader)
    p, v = np.array([-0.5, 0.5]), np.zeros(2)
    for k in range(1500):
        t = k * 0.01
        now = int(t * US)
        core.on_leader(_leader(pentagon, t, now), now)
        r = core.tick(now, p, v)
        p, v = p + v * 0.01 + 0.5 * r.u * 1e-4, v + r.u * 0.01
    p0 = traj.state(15.0)[0]
    npt.assert_allclose(core.est[0], p0, atol=0.02)
    npt.assert_allclose(p, p0 + pentagon.goals[0], atol=0.05)


def test_five_cores_over_the_wire_keep_the_estimate_locked(pentagon):
    """Five FollowerCores exchanging encoded estimates with one tick of delay (the field's
    situation): the estimation error must settle at the lockstep level (< 1 cm), not drift.
    A one-tick mis-stamp of the broadcast (estimate of t + h stamped t) made it grow here."""
    from gscommon.wire import decode, encode

    traj = LeaderTrajectory.from_config(pentagon.leader)
    cores = [FollowerCore(pentagon, i + 1, 0.01) for i in range(5)]
    p, v = pentagon.initial_state()
    inbox = []
    errs = []
    for k in range(800):
        now = k * 10_000
        t = k * 0.01
        for c in cores:
            c.on_leader(decode(encode(_leader(pentagon, t, now))), now)
            for m in inbox:
                c.on_estimate(m, now)
        inbox = []
        for i, c in enumerate(cores):
            r = c.tick(now + 500, p[i], v[i])
            inbox.append(decode(encode(c.estimate_message(now + 500, p[i], v[i]))))
            p[i], v[i] = p[i] + v[i] * 0.01 + 0.5 * r.u * 1e-4, v[i] + r.u * 0.01
        p0 = traj.state(t + 0.01)[0]
        errs.append(max(float(np.linalg.norm(c.est[0] - p0)) for c in cores))
    assert max(errs[400:]) < 0.01, max(errs[400:])



def test_a_starved_agent_integrates_the_time_it_lost(pentagon):
    """Agents descheduled for 0.12-0.2 s every ~0.5 s (what a starved 2-core machine does to
    the field's processes; the tick then skips ahead): eq. (2) is integrated over the time
    that passed, so the estimate stays locked to the leader and the formation converges.
    Stepping one period per tick lost the stalled time: here the estimate then fell behind
    the moving leader by up to 0.15-0.21 m (4 seeds; now 0.05-0.07 m, a sleeping agent's
    own estimate included) and the formation error stayed at 0.05-0.06 m (now < 0.013 m);
    in field runs under load, 0.3-0.55 m."""
    from gscommon.wire import decode, encode

    rng = np.random.default_rng(7)
    traj = LeaderTrajectory.from_config(pentagon.leader)
    cores = [FollowerCore(pentagon, i + 1, 0.01) for i in range(5)]
    p, v = pentagon.initial_state()
    u = np.zeros_like(p)
    asleep_until = [0] * 5
    inbox: list[Estimate] = []
    errs, deltas = [], []
    for k in range(1000):
        now = k * 10_000
        t = k * 0.01
        out = []
        for i, c in enumerate(cores):
            if k >= asleep_until[i] and k > 20 and rng.random() < 0.02:
                asleep_until[i] = k + int(rng.integers(12, 21))
            if k < asleep_until[i]:
                continue  # descheduled: no tick, the vehicle flies the last setpoint
            c.on_leader(decode(encode(_leader(pentagon, t, now))), now)
            for m in inbox:
                c.on_estimate(m, now)
            u[i] = c.tick(now + 500, p[i], v[i]).u
            out.append(decode(encode(c.estimate_message(now + 500, p[i], v[i]))))
        inbox = out
        p, v = p + v * 0.01 + 0.5 * u * 1e-4, v + u * 0.01
        s0 = traj.state(t + 0.01)
        errs.append(max(float(np.linalg.norm(c.est[0] - s0[0])) for c in cores))
        goals = np.array([pentagon.goals[c.slot] for c in cores])
        deltas.append(float(np.max(np.linalg.norm(p - s0[0] - goals, axis=1))))
    assert sum(c.faults["estimator_gap"] for c in cores) == 0
    assert max(errs[500:]) < 0.1, max(errs[500:])
    assert max(deltas[800:]) < 0.03, max(deltas[800:])

def _reference_tick(core, est, now_us, p, v):
    """The tick written with the vectorised numpy core (drive_from_samples, step_one,
    backstepping): what FollowerCore's float path must reproduce."""
    from agent.core.control import backstepping
    from agent.core.estimator import LeaderEstimator, drive_from_samples

    sc, d, h, ld = core.scenario, core.scenario.dim, core.control_dt_s, core.leader
    samples = []
    for agent in core.neighbours():
        smp = core.latest.get(agent)
        if smp is None:
            continue
        age = (now_us - smp.msg.t_us) * 1e-6
        if age > core.stale_s or age < -2.0 * h:
            continue
        samples.append((smp.est(d), age))
    leader = None
    if core.leader_linked:
        age = max(0.0, (now_us - ld.stamp_us) * 1e-6)
        if age <= core.stale_s:
            leader = (np.array((ld.p, ld.v, ld.u)), age)
    traj = core._trajectory  # the mission plan: a sample older than the horizon uses it
    tm = ld.t_us * 1e-6 + (now_us + core._h_us // 2 - ld.stamp_us) * 1e-6  # mid-step
    deg, drive = drive_from_samples(h, samples, leader, d,
                                    plan_delta=lambda e: traj.stacked(tm) - traj.stacked(tm - e))
    out = backstepping(p[None], v[None], est[None], sc.goals[core.slot][None],
                       sc.control.k1, sc.control.k2)
    return out.u[0], LeaderEstimator(sc.control.gamma, h).step_one(est, deg, drive)


def test_float_tick_equals_the_numpy_core(pentagon):
    """Random neighbour samples (fresh, stale, ahead), leader on and off: u and the new
    estimate agree with the numpy formulation to 1e-12."""
    rng = np.random.default_rng(11)
    for agent in (1, 2, 3):  # slot 1 is leader-linked in the pentagon, others not
        core = FollowerCore(pentagon, agent, 0.01, stale_s=0.05, safety=False,
                            estimate_failsafe=False)  # random samples: no failsafe re-init
        for k in range(200):
            now = 10 * US + k * 10_000
            core.on_leader(_leader(pentagon, 1.0 + k * 0.01, now - int(rng.integers(0, 70_000))),
                           now)
            for j in core.neighbours():
                if rng.random() < 0.7:
                    core.on_estimate(_est(j, j - 1, now - int(rng.integers(-15_000, 70_000)),
                                          p=tuple(rng.normal(size=2) * 0.3),
                                          est=tuple(rng.normal(size=6))), now)
            p, v = rng.normal(size=2), rng.normal(size=2)
            before = None if core.est is None else core.est.copy()
            r = core.tick(now, p, v)
            assert r.running
            if before is None:
                continue
            u, est = _reference_tick(core, before, now, p, v)
            npt.assert_allclose(r.u, u, rtol=1e-12, atol=1e-12)
            npt.assert_allclose(core.est, est, rtol=1e-12, atol=1e-12)


def test_broadcast_before_the_mission_carries_the_initial_estimate(sphere14):
    """Example 2 starts every estimate at the leader's t = 0 state (estimator_init = leader).
    Before the mission clock runs an agent has not stepped its estimator, but neighbours
    already read its broadcasts: they must carry that initial estimate, not zeros, or the
    first ticks of every neighbour's eq. (2) are dragged 32 m towards the origin."""
    core = FollowerCore(sphere14, 3, 0.01)
    x0 = np.asarray(LeaderTrajectory.from_config(sphere14.leader).stacked(0.0)).ravel()
    before = core.estimate_message(5 * US, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    npt.assert_allclose(before.est, x0)
    assert np.linalg.norm(x0[:3]) > 30.0  # the leader starts 31.6 m from the origin
    # and the estimator starts from the same state when the clock runs
    core.on_leader(_leader(sphere14, 0.0, 6 * US), 6 * US)
    core.tick(6 * US, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert core.est is not None
    npt.assert_allclose(core.est[0], x0[:3], atol=0.2)  # one 10 ms step of motion


def test_a_neighbour_in_the_way_filters_the_command(pentagon):
    """Agent 1 flies towards its goal straight through agent 3's position: the field core
    runs its eq. (7) command through the safety filter with agent 3's broadcast (propagated
    by its age), says so, and keeps the barrier; with the filter off u is the paper's."""
    from agent.core.safety import SafetyParams, constraint

    now = 10 * US
    p, v = np.array([0.0, 0.0]), np.array([1.5, 0.0])
    ahead = (0.45, 0.0)  # agent 3, hovering, right in front
    out = {}
    for safety in (False, True):
        core = FollowerCore(pentagon, 1, 0.01, safety=safety)
        core.on_leader(_leader(pentagon, 1.0, now), now)
        core.on_estimate(Estimate(3, 2, 0, now - 20_000, ahead, (0.0, 0.0), (0.0,) * 6), now)
        core.tick(now - 10_000, p, v)  # the estimator's first step
        out[safety] = core.tick(now, p, v)
    plain, filtered = out[False], out[True]
    assert not plain.safety_active and plain.closest_m == np.inf
    assert filtered.safety_active and filtered.closest_agent == 3
    assert filtered.closest_m == pytest.approx(0.45)  # a hovering neighbour: no propagation
    prm = SafetyParams.from_scenario(pentagon)
    n, c, _ = constraint(tuple(p - np.array(ahead)), tuple(v), prm)
    assert -np.dot(n, plain.u) > c  # the paper's command would break the barrier
    assert -np.dot(n, filtered.u) <= c + 1e-9
    assert filtered.correction_m_s2 == pytest.approx(np.linalg.norm(filtered.u - plain.u))


def test_the_filter_propagates_a_moving_neighbour_holds_a_silent_one_drops_a_lost_one(
        pentagon):
    now = 10 * US
    core = FollowerCore(pentagon, 1, 0.01)
    core.on_leader(_leader(pentagon, 1.0, now), now)
    # agent 2 was at x = 1 m moving -1 m/s, 90 ms before (stamped one period later)
    core.on_estimate(Estimate(2, 1, 0, now - 80_000, (1.0, 0.0), (-1.0, 0.0), (0.0,) * 6), now)
    # agent 4 went silent 2 s ago at 0.5 m, flying at 1 m/s: held 0.25 s along, at rest
    core.on_estimate(Estimate(4, 3, 0, now - 2_000_000, (0.0, 0.5), (0.0, 1.0), (0.0,) * 6),
                     now)
    # agent 5's last word is 6 s old: where its vehicle is, is unknown; not used
    core.on_estimate(Estimate(5, 4, 0, now - 6_000_000, (0.1, 0.0), (0.0, 0.0), (0.0,) * 6),
                     now)
    r = core.tick(now, np.zeros(2), np.zeros(2))
    assert r.closest_agent == 4
    assert r.closest_m == pytest.approx(0.75, abs=1e-9)
    core.latest.pop(4)
    r = core.tick(now, np.zeros(2), np.zeros(2))
    assert r.closest_agent == 2
    assert r.closest_m == pytest.approx(1.0 - 0.09, abs=1e-9)


def test_a_non_finite_neighbour_is_refused(pentagon):
    core = FollowerCore(pentagon, 1, 0.01)
    nan = float("nan")
    assert not core.on_estimate(Estimate(2, 1, 0, 10 * US, (0.1, 0.0), (nan, 0.0),
                                         (0.0,) * 6), 10 * US)
    assert core.faults["non_finite"] == 1 and 2 not in core.latest


def test_a_neighbour_that_left_the_range_is_no_obstacle(pentagon):
    """A neighbour's broadcasts now come from beyond R (dropped): its last sample from within
    R must not stay behind as an obstacle the filter holds (a ghost that pushed a field
    follower of the 12-crossing 13 m out)."""
    now = 10 * US
    core = FollowerCore(pentagon, 1, 0.01)
    core.on_leader(_leader(pentagon, 1.0, now), now)
    core.on_estimate(Estimate(2, 1, 0, now - 500_000, (0.5, 0.0), (0.0, 0.0), (0.0,) * 6), now)
    assert core.tick(now, np.zeros(2), np.zeros(2)).closest_agent == 2  # held: still there
    far = pentagon.assignment.comm_range_m + 1.0
    assert not core.on_estimate(Estimate(2, 1, 0, now - 100_000, (far, 0.0), (0.0, 0.0),
                                         (0.0,) * 6), now)
    r = core.tick(now, np.zeros(2), np.zeros(2))
    assert r.closest_agent == 0 and r.closest_m == np.inf
    # back within R: an obstacle again
    core.on_estimate(Estimate(2, 1, 0, now - 10_000, (0.6, 0.0), (0.0, 0.0), (0.0,) * 6), now)
    assert core.tick(now, np.zeros(2), np.zeros(2)).closest_agent == 2
