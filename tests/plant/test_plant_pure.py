"""Pure tests of setpoint decoding, the telemetry scheduler, the controller and the world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sim_plant.control import PositionGains, position_control
from sim_plant.dynamics import QuadrotorParams
from sim_plant.errors import SetpointRejected
from sim_plant.px4 import Result
from sim_plant.setpoints import ACCEL_ONLY_MASK, Limits, setpoint_from_local_ned
from sim_plant.signing import key_from_bytes
from sim_plant.telemetry import MSG, StreamScheduler
from sim_plant.world import World

NAN = math.nan
Z3 = (0.0, 0.0, 0.0)


# ----------------------------------------------------------------- setpoints


def test_accel_only_setpoint_converts_ned_to_paper_frame() -> None:
    sp, clamped = setpoint_from_local_ned(ACCEL_ONLY_MASK, 1, (NAN, NAN, NAN), (NAN, NAN, NAN),
                                          (1.0, 2.0, -3.0), Limits())
    assert not clamped
    assert sp.acc == (1.0, -2.0, 3.0)  # east -> -y (west), down -> -z (up)
    assert all(math.isnan(x) for x in sp.pos + sp.vel)
    assert sp.kind == "acceleration"


def test_setpoint_clamped_to_max_accel() -> None:
    sp, clamped = setpoint_from_local_ned(ACCEL_ONLY_MASK, 1, Z3, Z3, (300.0, 0.0, 400.0),
                                          Limits(max_accel_m_s2=10.0))
    assert clamped
    assert_allclose(sp.acc, (6.0, 0.0, -8.0))


def test_position_setpoint_below_ground_and_far_away_clamped() -> None:
    sp, clamped = setpoint_from_local_ned(0x0DF8, 1, (1e6, 0.0, 5.0), Z3, Z3,
                                          Limits(max_distance_m=100.0))
    assert clamped
    assert sp.pos == (100.0, 0.0, 0.0)


@pytest.mark.parametrize("mask, frame, why", [
    (0x0C3F | 0x200, 1, "FORCE"),
    (0x0C3E, 1, "part of the position"),
    (0x0FFF, 1, "commands nothing"),
    (ACCEL_ONLY_MASK, 8, "coordinate_frame"),
])
def test_bad_setpoints_rejected(mask: int, frame: int, why: str) -> None:
    with pytest.raises(SetpointRejected, match=why):
        setpoint_from_local_ned(mask, frame, Z3, Z3, (1.0, 0.0, 0.0), Limits())


def test_nan_in_used_field_rejected_but_fine_in_ignored_field() -> None:
    with pytest.raises(SetpointRejected, match="non-finite"):
        setpoint_from_local_ned(ACCEL_ONLY_MASK, 1, Z3, Z3, (math.inf, 0.0, 0.0), Limits())
    sp, _ = setpoint_from_local_ned(0x0DC7, 1, (NAN, NAN, NAN), (1.0, 0.0, 0.0),
                                    (NAN, NAN, NAN), Limits())
    assert sp.vel == (1.0, 0.0, 0.0)


def test_planar_setpoint_drops_vertical_axis() -> None:
    sp, _ = setpoint_from_local_ned(ACCEL_ONLY_MASK, 1, Z3, Z3, (1.0, 1.0, -5.0), Limits(),
                                    planar=True)
    assert sp.acc == (1.0, -1.0, 0.0)


# ----------------------------------------------------------------- scheduler


def test_scheduler_rates_and_set_interval() -> None:
    s = StreamScheduler()
    s.add_link(0, "offboard", {MSG.HEARTBEAT: 1.0, MSG.LOCAL_POSITION_NED: 100.0}, 0.0)
    counts: dict[int, int] = {}
    t = 0.0
    while t < 1.0 - 1e-9:
        for _, _, mid in s.pop_due(t):
            counts[mid] = counts.get(mid, 0) + 1
        t += 0.001
    assert counts[MSG.HEARTBEAT] == 1
    assert 99 <= counts[MSG.LOCAL_POSITION_NED] <= 101
    assert s.set_interval(0, "offboard", MSG.LOCAL_POSITION_NED, -1, 1.0) is Result.ACCEPTED
    assert all(k[2] != MSG.LOCAL_POSITION_NED for k in s.pop_due(2.0))
    assert s.set_interval(0, "offboard", MSG.ATTITUDE, 20_000, 2.0) is Result.ACCEPTED
    assert s.interval_s(0, "offboard", MSG.ATTITUDE) == pytest.approx(0.02)
    assert s.set_interval(0, "offboard", MSG.LOCAL_POSITION_NED, 0, 2.0) is Result.ACCEPTED
    assert s.interval_s(0, "offboard", MSG.LOCAL_POSITION_NED) == pytest.approx(0.01)
    assert s.set_interval(0, "offboard", 9999, 1000, 2.0) is Result.FAILED
    assert s.set_interval(0, "offboard", NAN, 1000, 2.0) is Result.DENIED


def test_scheduler_does_not_burst_after_a_stall() -> None:
    s = StreamScheduler()
    s.add_link(0, "gcs", {MSG.LOCAL_POSITION_NED: 100.0}, 0.0)
    s.pop_due(0.0)
    assert len(s.pop_due(5.0)) == 1


# ----------------------------------------------------------------- controller


def test_position_controller_points_toward_setpoint_and_clamps() -> None:
    pos = np.zeros((2, 3))
    vel = np.zeros((2, 3))
    pos_sp = np.array([[10.0, 0.0, NAN], [NAN, NAN, NAN]])
    vel_sp = np.array([[NAN, NAN, -1.0], [NAN, NAN, NAN]])
    acc_sp = np.array([[NAN, NAN, NAN], [0.0, 3.0, 0.0]])
    u = position_control(pos, vel, pos_sp, vel_sp, acc_sp, PositionGains(), 100.0)
    assert u[0, 0] == pytest.approx(3.0 * 5.0)  # k_v * saturated speed 5 m/s
    assert u[0, 2] == pytest.approx(-3.0)
    assert_allclose(u[1], (0.0, 3.0, 0.0))
    u = position_control(pos, vel, pos_sp, vel_sp, acc_sp, PositionGains(), 4.0)
    assert np.linalg.norm(u[0]) == pytest.approx(4.0)


# ----------------------------------------------------------------- world / physics


def test_hover_thrust_equals_m_g() -> None:
    prm = QuadrotorParams()
    w = World("quadrotor", np.array([[0.0, 0.0, 5.0]]), prm)
    w.armed[:] = True
    for _ in range(500):
        w.step(np.zeros((1, 3)), 0.001)
    assert w.thrust_n()[0] == pytest.approx(prm.mass * prm.g, rel=1e-12)
    assert_allclose(w.state.pos[0], (0.0, 0.0, 5.0), atol=1e-9)
    assert_allclose(w.state.att[0], Z3, atol=1e-12)


def test_disarmed_vehicles_make_no_thrust_and_fall_to_the_ground() -> None:
    for model in ("quadrotor", "double_integrator"):
        w = World(model, np.array([[0.0, 0.0, 1.0]]), QuadrotorParams())
        for _ in range(1000):
            w.step(np.array([[0.0, 0.0, 20.0]]), 0.001)
        assert w.thrust_n()[0] == 0.0
        assert w.state.pos[0, 2] == 0.0 and bool(w.on_ground()[0]), model


def test_quadrotor_tracks_constant_acceleration_with_bounded_attitude_error() -> None:
    prm = QuadrotorParams()
    w = World("quadrotor", np.array([[0.0, 0.0, 50.0]]), prm)
    w.armed[:] = True
    u = np.array([[1.5, -1.0, 0.5]])
    att_d, _ = w.quad.attitude_command(u)
    dt = 0.001
    errs = []
    for k in range(3000):
        w.step(u, dt)
        if k * dt >= 0.5:
            errs.append(np.max(np.abs(w.state.att[0] - att_d[0])))
    assert max(errs) < 5e-3  # rad, after the 0.5 s transient
    v0 = w.state.vel[0].copy()
    for _ in range(1000):
        w.step(u, dt)
    assert_allclose((w.state.vel[0] - v0) / 1.0, u[0], atol=0.02)


def test_double_integrator_planar_keeps_altitude() -> None:
    w = World("double_integrator", np.array([[0.0, 0.0, 3.0]]), QuadrotorParams(),
              planar=True, hover_altitude_m=7.0)
    w.armed[:] = True
    for _ in range(1000):
        w.step(np.array([[1.0, 0.0, 9.0]]), 0.001)
    assert_allclose(w.state.pos[0], (0.5, 0.0, 7.0), atol=1e-9)
    # the attitude a quadrotor would need: north acceleration pitches FLU nose down (+theta)
    att, _ = w.attitude()
    assert att[0, 1] > 0.0


def test_signing_key_formats() -> None:
    assert key_from_bytes(b"ab" * 32) == bytes.fromhex("ab" * 32)
    raw = bytes(range(200, 232))
    assert key_from_bytes(raw) == raw
    assert len(key_from_bytes(b"my passphrase\n")) == 32


# ----------------------------------------------------------------- server set-up


def test_hosted_vehicle_ids_default_to_all_and_are_checked() -> None:
    from plant_scenarios import quad_scenario

    from sim_plant.errors import PlantConfigError
    from sim_plant.server import hosted_vehicle_ids

    sc = quad_scenario(3)
    assert hosted_vehicle_ids(sc, None) == (1, 2, 3)
    assert hosted_vehicle_ids(sc, (3, 1)) == (3, 1)
    with pytest.raises(PlantConfigError, match=r"--vehicles: id 4 is not in 1..3 "):
        hosted_vehicle_ids(sc, (1, 4))
    with pytest.raises(PlantConfigError, match="--vehicles: id 0"):
        hosted_vehicle_ids(sc, (0,))
    with pytest.raises(PlantConfigError, match="listed twice"):
        hosted_vehicle_ids(sc, (2, 2))


def test_physics_step_from_the_option_or_the_scenario() -> None:
    from plant_scenarios import quad_scenario

    from sim_plant.errors import PlantConfigError
    from sim_plant.server import physics_dt_s

    sc = quad_scenario(1)
    assert physics_dt_s(sc, None) == pytest.approx(sc.plant.physics_dt_s)
    assert physics_dt_s(sc, 500.0) == pytest.approx(0.002)
    with pytest.raises(PlantConfigError, match="--rate-hz: expected a positive rate"):
        physics_dt_s(sc, -5.0)


def test_initial_positions_of_the_hosted_vehicles() -> None:
    from plant_scenarios import di2_scenario

    from sim_plant.server import initial_positions

    sc = di2_scenario(3)
    p0, _ = sc.initial_state(None)
    pos = initial_positions(sc, (3, 1), None)
    assert pos.shape == (2, 3)
    assert_allclose(pos[:, :2], p0[[2, 0]])
    assert_allclose(pos[:, 2], 0.0)
