"""Eq. (18) quadrotor with the Example 2 attitude SMC (sim_plant.dynamics)."""

from __future__ import annotations

import numpy as np
import numpy.testing as npt

from sim_plant.dynamics import Quadrotor, QuadrotorParams, QuadrotorState


def test_hover_equilibrium_holds_and_thrust_is_mg():
    q = Quadrotor()
    st = QuadrotorState.at_rest([[0.0, 0.0, 10.0], [5.0, -3.0, 2.0]])
    _, thrust = q.attitude_command(np.zeros((2, 3)))
    npt.assert_allclose(thrust, q.params.mass * q.params.g)
    for _ in range(3000):
        q.step(st, np.zeros((2, 3)), 0.001)
    npt.assert_allclose(st.pos, [[0, 0, 10], [5, -3, 2]], atol=1e-9)
    npt.assert_allclose(st.att, 0.0, atol=1e-12)


def test_smc_tracks_a_step_in_desired_attitude():
    q = Quadrotor()
    st = QuadrotorState.at_rest([[0.0, 0.0, 20.0]])
    u = np.array([[2.0, -1.0, 0.0]])  # north and east: pitch forward, roll right (y is west)
    att_cmd, _ = q.attitude_command(u)
    errs = []
    for _ in range(1000):
        q.step(st, u, 0.001)
        errs.append(np.abs(st.att - att_cmd).max())
    errs_a = np.asarray(errs)
    # positive pitch (FLU) tips the thrust north; positive roll tips it east (-y), right wing down
    assert att_cmd[0, 1] > 0.1 and att_cmd[0, 0] > 0.05
    # settles within 0.3 s (command filter 30 rad/s + SMC lambda 100) and stays there
    assert errs_a[300:].max() < 2e-3
    # the attitude error stays bounded during the transient (no overshoot past the command)
    assert np.all(np.abs(st.att) <= np.abs(att_cmd) + 1e-3)


def test_constant_acceleration_setpoint_is_tracked_with_bounded_attitude_error():
    q = Quadrotor()
    st = QuadrotorState.at_rest([[0.0, 0.0, 20.0]])
    u = np.array([[1.0, 0.5, 0.3]])
    v0 = st.vel.copy()
    worst = 0.0
    for k in range(3000):
        q.step(st, u, 0.001)
        if k > 300:
            att_cmd, _ = q.attitude_command(u)
            worst = max(worst, float(np.abs(st.att - att_cmd).max()))
    acc = (st.vel - v0) / 3.0
    npt.assert_allclose(acc, u, rtol=0.03, atol=0.02)
    assert worst < 1e-3


def test_sign_smc_chatters_and_the_boundary_layer_does_not():
    def rate_flips(bl: float) -> int:
        q = Quadrotor(QuadrotorParams(boundary_layer=bl))
        st = QuadrotorState.at_rest([[0.0, 0.0, 20.0]])
        u = np.array([[1.0, 0.0, 0.0]])
        torques = []
        for _ in range(800):
            assert st.att_ref is not None and st.att_ref_rate is not None
            torques.append(q.smc_torques(st, st.att_ref, st.att_ref_rate,
                                         np.zeros((1, 3)))[0, 1])
            q.step(st, u, 0.001)
        d = np.diff(np.sign(np.diff(torques[400:])))
        return int(np.count_nonzero(d))

    assert rate_flips(0.0) > 100
    assert rate_flips(0.05) < 10


def test_ground_contact_and_disarmed_vehicle():
    q = Quadrotor()
    st = QuadrotorState.at_rest([[0.0, 0.0, 0.0]])
    for _ in range(500):
        q.step(st, np.array([[0.0, 0.0, -5.0]]), 0.001)  # commanded down while on the ground
    assert st.pos[0, 2] == 0.0 and st.vel[0, 2] == 0.0
    for _ in range(500):
        q.step(st, np.array([[0.0, 0.0, 3.0]]), 0.001, armed=np.array([False]))
    assert st.pos[0, 2] == 0.0  # no thrust when disarmed
    for _ in range(500):
        q.step(st, np.array([[0.0, 0.0, 3.0]]), 0.001, armed=np.array([True]))
    assert st.pos[0, 2] > 0.3
