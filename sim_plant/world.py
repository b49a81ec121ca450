"""The simulated world: n vehicles of one model advanced together (pure, vectorised).

Wraps :mod:`sim_plant.dynamics` with what a flight controller adds around the model:
arming (a disarmed vehicle makes no thrust), the ground, a land detector and the attitude
reported for the double integrator. Paper frame (x north, y west, z up) throughout.

* ``quadrotor``: eq. (18) + attitude SMC of Example 2 via :class:`Quadrotor`; its own ground
  contact at z = 0.
* ``double_integrator`` in 3-D: eq. (1) with u the *net* acceleration, so a disarmed
  vehicle has u = (0, 0, -g) (no thrust, like the quadrotor) and rests on the ground at
  z = 0. Its reported attitude is the one a quadrotor would need for u (eqs. (20), (21)).
* ``double_integrator`` in 2-D (``planar``): the vertical axis is pinned at
  ``hover_altitude_m`` with vz = 0; a disarmed planar vehicle does not move.

Land detector: on the ground when z <= 0.05 m and |v| < 0.5 m/s (planar: decided by the
commander, see :mod:`sim_plant.commander`).
"""

from __future__ import annotations

import numpy as np

from sim_plant.dynamics import Quadrotor, QuadrotorParams, QuadrotorState, double_integrator_step

__all__ = ["World"]

_GROUND_Z_M = 0.05
_GROUND_SPEED_M_S = 0.5


class World:
    """n vehicles; ``state`` arrays are (n, 3) in the paper frame."""

    def __init__(self, model: str, pos0: np.ndarray, params: QuadrotorParams,
                 planar: bool = False, hover_altitude_m: float = 0.0) -> None:
        if model not in ("quadrotor", "double_integrator"):
            raise ValueError(f"expected model quadrotor or double_integrator, found {model!r}")
        pos0 = np.array(pos0, dtype=float)
        if pos0.ndim != 2 or pos0.shape[1] != 3:
            raise ValueError(f"expected pos0 of shape (n, 3), found {pos0.shape}")
        if model == "quadrotor" and planar:
            raise ValueError("the quadrotor model is 3-D only")
        self.model = model
        self.planar = planar
        self.hover_altitude_m = hover_altitude_m
        self.params = params
        self.quad = Quadrotor(params)
        if planar:
            pos0[:, 2] = hover_altitude_m
        else:
            pos0[:, 2] = np.maximum(pos0[:, 2], 0.0)
        self.state = QuadrotorState.at_rest(pos0)
        self.n = pos0.shape[0]
        self.armed = np.zeros(self.n, dtype=bool)
        self.u = np.zeros((self.n, 3))
        self.t_s = 0.0
        self._g_vec = np.array([0.0, 0.0, -params.g])

    def step(self, u: np.ndarray, dt_s: float) -> None:
        """Advance every vehicle by ``dt_s`` under virtual input u (n, 3) [m/s^2]."""
        st = self.state
        self.u = u
        if self.model == "quadrotor":
            self.quad.step(st, u, dt_s, armed=self.armed)
        elif self.planar:
            acc = np.where(self.armed[:, None], u, 0.0)
            acc[:, 2] = 0.0
            st.pos, st.vel = double_integrator_step(st.pos, st.vel, acc, dt_s)
            st.vel[~self.armed] = 0.0
            st.pos[:, 2] = self.hover_altitude_m
        else:
            acc = np.where(self.armed[:, None], u, self._g_vec)
            st.pos, st.vel = double_integrator_step(st.pos, st.vel, acc, dt_s)
            below = st.pos[:, 2] <= 0.0
            if np.any(below):
                st.pos[below, 2] = 0.0
                sinking = below & (st.vel[:, 2] < 0.0)
                st.vel[sinking, 2] = 0.0
                resting = below & (acc[:, 2] <= 0.0)
                st.vel[resting] = 0.0
        self.t_s += dt_s

    def thrust_n(self) -> np.ndarray:
        """(n,) total thrust U_z [N] commanded at the last step (0 when disarmed)."""
        _, thrust = self.quad.attitude_command(self.u)
        return np.where(self.armed, thrust, 0.0)

    def on_ground(self) -> np.ndarray:
        """(n,) bool land detector (meaningless for planar vehicles)."""
        st = self.state
        return (st.pos[:, 2] <= _GROUND_Z_M) & (np.linalg.norm(st.vel, axis=1) < _GROUND_SPEED_M_S)

    def attitude(self) -> tuple[np.ndarray, np.ndarray]:
        """(att (n, 3) [rad], rates (n, 3) [rad/s]) of the FLU body in the paper frame."""
        if self.model == "quadrotor":
            return self.state.att, self.state.rates
        att_d, _ = self.quad.attitude_command(self.u)
        att = np.where(self.armed[:, None], att_d, 0.0)
        return att, np.zeros_like(att)
