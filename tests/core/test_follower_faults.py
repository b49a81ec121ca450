"""The follower core against bad timing inputs and mid-mission starts (issue 10)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agent.follower import FollowerCore
from gscommon.scenario import load_scenario
from gscommon.wire import Estimate, LeaderState

ROOT = Path(__file__).resolve().parents[2]


def _core() -> FollowerCore:
    sc = load_scenario(ROOT / "scenarios" / "pentagon.toml")
    return FollowerCore(sc, 1, 0.01)


def _est(agent: int, t_us: int) -> Estimate:
    return Estimate(agent, agent - 1, 0, t_us, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6)


def test_one_future_stamped_estimate_does_not_lock_out_the_real_ones():
    """A sample stamped 10 s ahead (a skewed host or a forgery) is dropped as ``future``
    before the reordering check, so the sender's later real samples are still used."""
    core = _core()
    now = 1_000_000_000
    assert not core.on_estimate(_est(2, now + 10_000_000), now)
    assert core.faults["future"] == 1
    assert core.on_estimate(_est(2, now + 10_000), now)  # one period ahead: a normal stamp
    assert core.on_estimate(_est(2, now + 20_000), now + 10_000)
    assert core.faults["reordered"] == 0
    assert not core.on_estimate(_est(2, now + 15_000), now + 10_000)  # a real reorder
    assert core.faults["reordered"] == 1


def test_a_future_leader_sample_is_dropped_too():
    core = _core()
    now = 1_000_000_000
    ld = LeaderState(5_000_000, now + 60_000_000, True, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert not core.on_leader(ld, now) and core.faults["future"] == 1
    assert core.leader is None


def test_a_follower_started_mid_mission_estimates_from_the_leaders_newest_state():
    core = _core()
    now = 1_000_000_000
    ld = LeaderState(30_000_000, now, True, (4.0, 2.0), (1.0, 0.0), (0.0, 0.0))
    assert core.on_leader(ld, now)
    core.tick(now, (4.0, 2.0), (0.0, 0.0))
    est = core.est
    assert est is not None
    # x starts at the leader's (p, v, u), then one estimator step without neighbours
    assert abs(est[0][0] - 4.0) < 0.05 and abs(est[1][0] - 1.0) < 0.05
    fresh = _core()
    ld0 = LeaderState(0, now, True, (4.0, 2.0), (1.0, 0.0), (0.0, 0.0))
    fresh.on_leader(ld0, now)
    fresh.tick(now, (4.0, 2.0), (0.0, 0.0))
    assert fresh.est is not None and abs(fresh.est[0][0] - 4.0) > 0.5  # estimator_init


def test_a_dead_neighbours_vehicle_stays_an_obstacle_where_it_hovers():
    """Agent 2's process went while its vehicle hovered 0.3 m ahead of us: its samples are
    dropped (not a control neighbour any more) but the collision filter still brakes for
    it, until a new sample of it (a restart) says where it is."""
    import dataclasses
    core = _core()
    assert core.safety
    now = 1_000_000_000
    ld = LeaderState(0, now, True, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    core.on_leader(ld, now)
    me = tuple(float(x) for x in core.scenario.goals[0])
    ahead = (me[0] + 0.3, me[1])
    assert core.on_estimate(dataclasses.replace(_est(2, now), p=ahead), now)
    assert core.park(2, now) and 2 not in core.latest
    stop = core.parked[2][0].stop  # at rest: it stays where it hovers
    assert stop.p == ahead and stop.end == ahead
    res = core.tick(now + 10_000_000, me, (2.0, 0.0))  # flying at it at 2 m/s, 10 s later
    assert res.safety_active and res.closest_agent == 2 and res.u[0] < 0.0
    assert not core.park(2)
    back = dataclasses.replace(_est(2, now + 10_000_000), p=(me[0] + 1.0, me[1]))
    assert core.on_estimate(back, now + 10_000_000)
    assert core.parked == {}


def _stop_of(core: FollowerCore, agent: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    stop = core.parked[agent][0].stop
    assert stop.end is not None
    return stop.p, stop.end


def test_a_dead_vehicle_without_a_known_command_brakes_along_its_velocity():
    """A sender that broadcasts no ``u`` (another client), seen dead 10 ms after its last
    sample: it flies on at v until COM_OF_LOSS_T after its last setpoint (1 s, the
    commander's 50 Hz check and that 10 ms uncertain), then its hold's position loop
    (k_p 1, k_v 3) overshoots by 0.233 s x v: the stop segment covers all of it."""
    import dataclasses
    core = _core()
    now = 1_000_000_000
    me = tuple(float(x) for x in core.scenario.goals[0])
    x0 = me[0] + 0.51
    assert core.on_estimate(dataclasses.replace(_est(2, now), p=(x0, me[1]),
                                                v=(1.0, 0.0)), now)
    core.park(2, now + 10_000)
    (ax, ay), (bx, by) = _stop_of(core, 2)
    # p, v measured one period (10 ms) before the stamp
    assert abs(ax - (x0 + 0.97)) < 1e-6 and abs(ay - me[1]) < 1e-9  # the earliest detection
    assert abs(bx - (x0 + 1.0 + 0.01 + 0.03 + 0.01 + 0.2331)) < 1e-3 and abs(by - me[1]) < 1e-9


def test_the_commanded_acceleration_predicts_a_dead_vehicles_stop_better_than_its_velocity():
    """Its last broadcast says it commands (0, -3) m/s^2 (a commit just turned it), while its
    velocities still show (+2, 0) m/s^2: the commanded one is what its vehicle flies for
    COM_OF_LOSS_T, so it stops beyond p + v + u / 2; a command above the tilt limit is
    capped."""
    import dataclasses
    core = _core()
    now = 1_000_000_000
    me = tuple(float(x) for x in core.scenario.goals[0])
    first = dataclasses.replace(_est(2, now), p=(me[0] + 0.5, me[1]), v=(0.98, 0.0))
    second = dataclasses.replace(_est(2, now + 10_000), p=(me[0] + 0.51, me[1]), v=(1.0, 0.0),
                                 u=(0.0, -3.0))
    assert core.on_estimate(first, now) and core.on_estimate(second, now + 10_000)
    core.park(2, now + 10_000)
    lost = core.parked[2][0]
    (ax, ay), (bx, by) = _stop_of(core, 2)
    t_max = 0.01 + 1.0 + 0.03  # measured 10 ms before the stamp, the latest detection
    assert abs(bx - (me[0] + 0.51 + t_max + lost.reach_s)) < 1e-6
    assert abs(by - (me[1] - 1.5 * t_max * t_max - 3.0 * t_max * lost.reach_s)) < 1e-6
    assert ay < me[1] - 1.3  # the turn it commanded, not the straight line of its velocities
    third = dataclasses.replace(_est(3, now + 10_000), p=(me[0], me[1] + 0.5), v=(0.0, 0.0),
                                u=(0.0, 50.0))
    assert core.on_estimate(third, now + 10_000)
    core.park(3, now + 10_000)
    assert abs(core.parked[3][0].u[1] - core.PARK_MAX_ACCEL) < 1e-9


def _claiming(agent: int, slot: int, epoch: int, t_us: int) -> Estimate:
    return Estimate(agent, slot, epoch, t_us, (0.0, 0.0), (0.0, 0.0), (0.0,) * 6)


def test_a_claim_the_agent_itself_never_broadcasts_is_taken_back():
    """A forged COMMIT taught this view that agent 2 holds slot 5 at epoch 10 (an insider
    speaking for its partner, issue 11's attack replay). Agent 2 itself keeps broadcasting
    slot 3 at epoch 3: within the protocol's settle time the view keeps the decision's claim
    (a partner that missed its COMMIT adopts it that late), after CLAIM_RESTORE_S it takes
    the agent's own claim back - before, agent 5 stayed beaten for the rest of the run."""
    from agent.follower import CLAIM_RESTORE_S

    core = _core()
    now = 1_000_000_000
    assert core.on_estimate(_claiming(2, 2, 3, now), now)
    assert core.slots.claim(1) == (2, 3)
    assert core.slots.learn(1, 4, 10)  # the decision
    period = 10_000
    t = now
    while t - now < int((CLAIM_RESTORE_S - 0.1) * 1e6):
        t += period
        core.on_estimate(_claiming(2, 2, 3, t), t)
    assert core.slots.claim(1) == (4, 10) and core.faults["claim_restored"] == 0
    for _ in range(20):
        t += period
        core.on_estimate(_claiming(2, 2, 3, t), t)
    assert core.slots.claim(1) == (2, 3)
    assert core.faults["claim_restored"] == 1


def test_a_decision_the_agent_adopts_is_kept():
    """The legitimate order: the view learns agent 2's new claim from the COMMIT first, and
    agent 2's broadcasts say the same a few messages later (stale ones in flight before):
    nothing is restored."""
    core = _core()
    now = 1_000_000_000
    core.on_estimate(_claiming(2, 2, 3, now), now)
    core.slots.learn(1, 4, 4)  # the COMMIT
    t = now
    for k in range(400):
        t += 10_000
        core.on_estimate(_claiming(2, 2 if k < 5 else 4, 3 if k < 5 else 4, t), t)
    assert core.slots.claim(1) == (4, 4) and core.faults["claim_restored"] == 0


def test_a_commit_the_dead_agent_did_not_broadcast_gives_its_vehicle_a_second_path():
    """Our view learnt from the COMMIT that agent 2 moved to slot 5 (epoch 1), but its last
    broadcast still names slot 2 and the command for it: it may have flown eq. (7) to slot
    5's goal in its last tick. Both paths are kept: the broadcast command's and the one eq.
    (7) gives from its last p, v and leader estimate for slot 5 (here toward -y)."""
    import dataclasses
    core = _core()
    now = 1_000_000_000
    goals = core.scenario.goals
    p = tuple(float(x) for x in goals[1])  # on slot 2's goal, at rest, leader at 0
    last = dataclasses.replace(_est(2, now), p=p, u=(0.0, 0.0))
    assert core.on_estimate(last, now)
    core.slots.learn(1, 4, 1)  # the decision: agent 2 -> slot 5
    core.park(2, now + 10_000)
    same, moved = core.parked[2]
    assert same.u == (0.0, 0.0)
    # at rest with a zero estimate eq. (7) is u = -(1 + k1 k2) e1, e1 = p - goal (k1 0.5, k2 1)
    want = [-(p[k] - goals[4][k]) * (1.0 + 0.5) for k in range(2)]
    np.testing.assert_allclose(moved.u, want, atol=1e-9)
    assert moved.u[1] < -2.0
    # without a decision only the broadcast one
    core2 = _core()
    assert core2.on_estimate(last, now)
    core2.park(2, now + 10_000)
    assert len(core2.parked[2]) == 1


def test_a_dead_agent_heard_only_before_the_mission_start_is_flown_to_its_death():
    """We hold only its beacon from 15 ms before the mission clock started (u = 0, at rest);
    it died 120 ms into the mission, having flown eq. (7) from the start. Its vehicle, flown
    the same way (the leader's plan as its estimate, 100 Hz) until the death, then on its
    last command for COM_OF_LOSS_T (+10 ms), rests inside one of the obstacles kept for it;
    the beacon alone puts it 0.1 m+ away (at its start)."""
    from agent.core import scalar
    from agent.core.leader import LeaderTrajectory
    from agent.core.safety import _nearest_on
    core = _core()
    sc = core.scenario
    start_us = 1_000_000_000  # wall time of mission t = 0
    core.leader = LeaderState(0, start_us, True, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    p0 = (0.0, 0.63)
    beacon = Estimate(2, 0, 0, start_us - 15_000, p0, (0.0, 0.0), (0.0,) * 6, (), None,
                      (0.0, 0.0))
    assert core.on_estimate(beacon, start_us - 15_000)
    death_us = start_us + 120_000
    core.park(2, death_us)
    # the truth: eq. (7) to slot 1 at 100 Hz from t = 0 to the death, then held 1.01 s
    plan = LeaderTrajectory.from_config(sc.leader)
    p, v, u = np.array(p0), np.zeros(2), np.zeros(2)
    for k in range(12):
        x = np.asarray(plan.stacked(k * 0.01), dtype=float).ravel().tolist()
        u = np.array(scalar.backstepping(p.tolist(), v.tolist(), x, sc.goals[0].tolist(),
                                         0.5, 1.0, 2)[0])
        p, v = p + v * 0.01 + 0.5 * u * 1e-4, v + u * 0.01
    rest = p + v * 1.01 + 0.5 * u * 1.01 ** 2  # where the hold begins (the plant holds it)

    def excess(lost) -> float:
        q, _ = _nearest_on(lost.rest, tuple(rest))
        return math.dist(q, rest) - lost.rest.radius_m

    paths = core.parked[2]
    assert min(excess(lv) for lv in paths) <= 0.0
    assert excess(paths[0]) > 0.1  # the beacon's own prediction: at rest where it started
