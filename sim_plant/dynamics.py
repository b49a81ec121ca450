"""Vehicle dynamics, pure and vectorised over vehicles (paper frame: x north, y west, z up).

* :func:`double_integrator_step` — eq. (1), exact under a zero-order-held input.
* :class:`Quadrotor` — the simplified quadrotor of eq. (18) (Table 1 parameters) driven by
  the attitude sliding-mode controller of Example 2, with phi_d, theta_d and U_z computed from
  the virtual translational input u = (u_x, u_y, u_z) as in the paper (eqs. (20), (21)), yaw_d = 0.

Equation numbers follow the paper's LaTeX source as typeset (docs/paper-notes.md, "Equation
numbers"; the published version numbers differently, and there this model is eq. 12).

Choices where the paper is silent (all overridable in a scenario's ``[plant.quadrotor]``):

* ``boundary_layer`` (default 0.05 rad/s): sign(s) is replaced by sat(s / boundary_layer).
  With sign() the torque flips between +-k every physics step (chattering, the classic SMC
  problem, Slotine & Li ch. 7.2); a thin boundary layer keeps the tracking within
  ~boundary_layer / lambda rad and removes the chatter. ``boundary_layer = 0`` gives sign().
* The SMC needs d(phi_d)/dt and d2(phi_d)/dt2 (its feed-forward terms). The commanded
  angles from eq. (20) are piecewise constant between control updates, so they pass through a
  critically damped second-order command filter (``ref_omega`` = 30 rad/s) whose output,
  rate and acceleration are the SMC's phi_d, dphi_d, ddphi_d. Why not zero feed-forward:
  with the -lambda (dphi - dphi_d) term and dphi_d = 0 the vehicle could only rotate at
  k / lambda = 0.05 rad/s — the -lambda dphi damping beats the switching gain k = 5.
* ``max_tilt_rad`` (default 0.7 rad ~ 40 deg) clamps phi_d and theta_d; thrust is never
  negative (u_z + g is floored at 5 % of g).
* Ground contact at z = 0: a vehicle on the ground cannot sink, and does not slide while the
  thrust does not lift it.
* Integration: semi-implicit Euler at ``dt`` (default 1 ms; the SMC with lambda = 100 needs
  lambda * dt << 2, here 0.1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

__all__ = ["Quadrotor", "QuadrotorParams", "QuadrotorState", "double_integrator_step"]


def double_integrator_step(p: np.ndarray, v: np.ndarray, u: np.ndarray,
                           dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1) over ``dt_s`` with ``u`` held: p (n, d) [m], v (n, d) [m/s], u (n, d) [m/s^2]."""
    return p + v * dt_s + 0.5 * u * dt_s * dt_s, v + u * dt_s


@dataclass(frozen=True)
class QuadrotorParams:
    """Table 1 of the paper plus the Example 2 SMC gains and the choices documented above."""

    g: float = 9.81  # [m/s^2]
    mass: float = 0.486  # [kg]
    ixx: float = 3.827e-3  # [kg m^2]
    iyy: float = 3.827e-3
    izz: float = 7.6566e-3
    arm: float = 0.1  # d [m]
    k_smc: float = 5.0  # k_phi = k_theta = k_psi
    lambda_smc: float = 100.0  # lambda_phi = lambda_theta = lambda_psi
    boundary_layer: float = 0.05  # [rad/s]; 0 selects sign()
    max_tilt_rad: float = 0.7
    ref_omega: float = 30.0  # [rad/s] command filter of the desired attitude

    @classmethod
    def from_mapping(cls, values: Mapping[str, float]) -> QuadrotorParams:
        """Defaults overridden by ``values`` (a scenario's ``[plant.quadrotor]`` table)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown quadrotor parameter {unknown[0]!r}; "
                             f"expected one of {', '.join(sorted(known))}")
        return replace(cls(), **{k: float(v) for k, v in values.items()})

    @property
    def a(self) -> np.ndarray:
        """(a1, a2, a3) of eq. (18)."""
        return np.array([(self.iyy - self.izz) / self.ixx, (self.izz - self.ixx) / self.iyy,
                         (self.ixx - self.iyy) / self.izz])

    @property
    def b(self) -> np.ndarray:
        """(b1, b2, b3) of eq. (18)."""
        return np.array([self.arm / self.ixx, self.arm / self.iyy, 1.0 / self.izz])


@dataclass
class QuadrotorState:
    """Mutable state of n vehicles. Arrays (n, 3): pos [m], vel [m/s], att = (phi, theta, psi)
    [rad] (FLU body in the NWU world), rates = time derivatives of att [rad/s], and the
    command filter's desired attitude ``att_ref`` [rad] and its rate ``att_ref_rate``."""

    pos: np.ndarray
    vel: np.ndarray
    att: np.ndarray
    rates: np.ndarray
    att_ref: np.ndarray | None = None
    att_ref_rate: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.att_ref is None:
            self.att_ref = self.att.copy()
        if self.att_ref_rate is None:
            self.att_ref_rate = np.zeros_like(self.att)

    @classmethod
    def at_rest(cls, pos: np.ndarray, vel: np.ndarray | None = None) -> QuadrotorState:
        pos = np.array(pos, dtype=float).reshape(-1, 3)
        n = pos.shape[0]
        vel = np.zeros((n, 3)) if vel is None else np.array(vel, dtype=float).reshape(n, 3)
        return cls(pos=pos, vel=vel, att=np.zeros((n, 3)), rates=np.zeros((n, 3)))

    def copy(self) -> QuadrotorState:
        assert self.att_ref is not None and self.att_ref_rate is not None
        return QuadrotorState(self.pos.copy(), self.vel.copy(), self.att.copy(),
                              self.rates.copy(), self.att_ref.copy(), self.att_ref_rate.copy())


class Quadrotor:
    """Eq. (18) + attitude SMC for n vehicles; :meth:`step` advances one physics step."""

    def __init__(self, params: QuadrotorParams | None = None) -> None:
        self.params = params or QuadrotorParams()
        self._a = self.params.a
        self._b = self.params.b

    def attitude_command(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Desired attitude (n, 3) [rad] (yaw_d = 0) and thrust U_z (n,) [N] from the virtual
        translational input u (n, 3) [m/s^2] (eqs. (20), (21))."""
        prm = self.params
        u = np.asarray(u, dtype=float)
        uz_g = np.maximum(u[:, 2] + prm.g, 0.05 * prm.g)
        psi_d = 0.0
        c, s = math.cos(psi_d), math.sin(psi_d)
        theta_d = np.arctan((c * u[:, 0] + s * u[:, 1]) / uz_g)
        theta_d = np.clip(theta_d, -prm.max_tilt_rad, prm.max_tilt_rad)
        phi_d = np.arctan(np.cos(theta_d) * (s * u[:, 0] - c * u[:, 1]) / uz_g)
        phi_d = np.clip(phi_d, -prm.max_tilt_rad, prm.max_tilt_rad)
        thrust = prm.mass * np.sqrt(u[:, 0] ** 2 + u[:, 1] ** 2 + uz_g ** 2)
        att_d = np.stack([phi_d, theta_d, np.full_like(phi_d, psi_d)], axis=1)
        return att_d, thrust

    def smc_torques(self, state: QuadrotorState, ref: np.ndarray, ref_rate: np.ndarray,
                    ref_acc: np.ndarray) -> np.ndarray:
        """U_phi, U_theta, U_psi (n, 3) of the Example 2 sliding-mode controller:

            U = (1/b) (-a (cross rates) - k sat(s / boundary_layer) - lambda (rate - ref_rate)
                       + ref_acc),   s = (rate - ref_rate) + lambda (att - ref)
        """
        prm = self.params
        r = state.rates
        cross = np.stack([r[:, 1] * r[:, 2], r[:, 0] * r[:, 2], r[:, 0] * r[:, 1]], axis=1)
        rate_err = r - ref_rate
        s = rate_err + prm.lambda_smc * (state.att - ref)
        if prm.boundary_layer > 0:
            sw = np.clip(s / prm.boundary_layer, -1.0, 1.0)
        else:
            sw = np.sign(s)
        return (-self._a * cross - prm.k_smc * sw - prm.lambda_smc * rate_err + ref_acc) / self._b

    def step(self, state: QuadrotorState, u: np.ndarray, dt_s: float,
             armed: np.ndarray | None = None) -> QuadrotorState:
        """Advance ``state`` in place by ``dt_s`` under the virtual input u (n, 3) [m/s^2].

        ``armed`` (n,) bool: disarmed vehicles produce no thrust and no torque.
        Returns ``state`` for chaining.
        """
        prm = self.params
        att_cmd, thrust = self.attitude_command(u)
        assert state.att_ref is not None and state.att_ref_rate is not None
        w = prm.ref_omega
        ref_acc = w * w * (att_cmd - state.att_ref) - 2.0 * w * state.att_ref_rate
        torque = self.smc_torques(state, state.att_ref, state.att_ref_rate, ref_acc)
        state.att_ref_rate += ref_acc * dt_s
        state.att_ref += state.att_ref_rate * dt_s
        if armed is not None:
            armed = np.asarray(armed, dtype=bool)
            thrust = np.where(armed, thrust, 0.0)
            torque = np.where(armed[:, None], torque, 0.0)
        r = state.rates
        cross = np.stack([r[:, 1] * r[:, 2], r[:, 0] * r[:, 2], r[:, 0] * r[:, 1]], axis=1)
        ang_acc = self._a * cross + self._b * torque
        phi, theta, psi = state.att[:, 0], state.att[:, 1], state.att[:, 2]
        cphi, sphi, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        cpsi, spsi = np.cos(psi), np.sin(psi)
        f = thrust / prm.mass
        acc = np.stack([(cphi * sth * cpsi + sphi * spsi) * f,
                        (cphi * sth * spsi - sphi * cpsi) * f,
                        -prm.g + cphi * cth * f], axis=1)
        state.rates += ang_acc * dt_s
        state.att += state.rates * dt_s
        state.vel += acc * dt_s
        state.pos += state.vel * dt_s
        self._ground_contact(state, acc)
        return state

    @staticmethod
    def _ground_contact(state: QuadrotorState, acc: np.ndarray) -> None:
        below = state.pos[:, 2] <= 0.0
        if not np.any(below):
            return
        state.pos[below, 2] = 0.0
        sinking = below & (state.vel[:, 2] < 0.0)
        state.vel[sinking, 2] = 0.0
        resting = below & (acc[:, 2] <= 0.0)
        state.vel[resting] = 0.0
        # On the ground the airframe cannot rotate freely beyond what thrust allows.
        state.rates[resting] = 0.0
