"""A dead follower's vehicle as the collision filter sees it (docs/safety.md, "Dead
vehicles"): where it is predicted to fly and brake from its last broadcast and what its
flight controller does on offboard loss, as obstacles for
:func:`agent.core.safety.filter_accel`.

Positions [m], velocities [m/s], accelerations [m/s^2]; times [s] on the follower's wall
clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

from agent.core.safety import Obstacle

__all__ = ["LostVehicle", "hold_reach_s", "hold_settle_s"]


def hold_reach_s(kp_1_s: float, kv_1_s: float) -> float:
    """How far past its hold point a vehicle entering a position hold at speed w travels,
    per unit of w [s]: the peak of x'' + kv x' + kv kp x = 0 from x = 0, x' = 1 (a cascaded
    P-P position loop, v_cmd = kp (p_sp - p), u = kv (v_cmd - v), below saturation; the
    plant's hold, docs/plant.md: kp 1, kv 3 -> 0.233 s)."""
    wn2 = kv_1_s * kp_1_s
    sig = 0.5 * kv_1_s
    disc = sig * sig - wn2
    if disc < -1e-12:  # underdamped
        wd = math.sqrt(-disc)
        t = math.atan2(wd, sig) / wd
        return math.exp(-sig * t) * math.sin(wd * t) / wd
    if disc <= 1e-12:  # critically damped
        return 1.0 / (sig * math.e)
    r1, r2 = -sig + math.sqrt(disc), -sig - math.sqrt(disc)
    t = math.log(r2 / r1) / (r1 - r2)
    return (math.exp(r1 * t) - math.exp(r2 * t)) / (r1 - r2)


def hold_settle_s(kp_1_s: float, kv_1_s: float) -> float:
    """When that overshoot has died down to 2 % (4 / the slowest decay rate) [s]: the
    plant's hold, 2.7 s."""
    sig = 0.5 * kv_1_s
    disc = sig * sig - kv_1_s * kp_1_s
    slow = sig if disc <= 0.0 else sig - math.sqrt(disc)
    return 4.0 / slow


@dataclass(frozen=True)
class LostVehicle:
    """Where the vehicle of a follower that died is, predicted from its last broadcast (p,
    v measured at ``t0_s``; ``u`` the acceleration it commanded) and what its flight
    controller does on offboard loss (the plant, PX4's stand-in here, docs/plant.md): it
    flies the last setpoint until no setpoint has come for COM_OF_LOSS_T
    (``loss_timeout_s``), then holds the position where it detected that (AUTO.LOITER),
    braking into it with its position loop, which overshoots by ``reach_s`` x its speed,
    comes back and has settled ``settle_s`` later. The setpoints stopped between ``t0_s``
    and ``lost_s`` (when its death was seen here); the loss is detected up to
    ``detect_jitter_s`` later (the commander's 50 Hz check). Times [s] on our wall clock.
    docs/safety.md, "Dead vehicles"."""

    p: tuple[float, ...]
    v: tuple[float, ...]
    u: tuple[float, ...]
    t0_s: float
    lost_s: float
    loss_timeout_s: float = 1.0  # PX4's COM_OF_LOSS_T default
    detect_jitter_s: float = 0.03
    reach_s: float = field(default_factory=lambda: hold_reach_s(1.0, 3.0))
    settle_s: float = field(default_factory=lambda: hold_settle_s(1.0, 3.0))
    # what the constant-u prediction misses: the vehicle realises a command ``lag_s`` late
    # (the scenario's response_lag_s: a velocity error up to |u| lag), and an acceleration
    # error of accel_err_frac |u| + accel_err_m_s2 (tracking, rounding of the setpoint)
    lag_s: float = 0.0
    accel_err_frac: float = 0.05
    accel_err_m_s2: float = 0.05

    def _state(self, tau: float) -> tuple[list[float], list[float]]:
        p, v, u = self.p, self.v, self.u
        return ([p[k] + v[k] * tau + 0.5 * u[k] * tau * tau for k in range(len(p))],
                [v[k] + u[k] * tau for k in range(len(p))])

    @cached_property
    def _u_norm(self) -> float:
        return math.sqrt(sum(a * a for a in self.u))

    def _radius(self, tau: float) -> tuple[float, float, float]:
        """The uncertainty radius at ``tau`` after t0 and its first two derivatives."""
        ev = self.lag_s * self._u_norm
        ea = self.accel_err_frac * self._u_norm + self.accel_err_m_s2
        return ev * tau + 0.5 * ea * tau * tau, ev + ea * tau, ea

    @cached_property
    def _times(self) -> tuple[float, float]:
        """The earliest and the latest time after t0 its loss can be detected."""
        t_min = max(0.0, self.loss_timeout_s - self.detect_jitter_s)
        t_max = max(self.lost_s - self.t0_s, 0.0) + self.loss_timeout_s + self.detect_jitter_s
        return t_min, t_max

    def _segment(self, reach: bool) -> Obstacle:
        t_min, t_max = self._times
        a, _ = self._state(t_min)
        b, vb = self._state(t_max)
        k = self.reach_s if reach else 0.0
        end = tuple(b[q] + k * vb[q] for q in range(len(b)))
        span = t_max - t_min  # the chord of the curved path between a and b is off by this
        return Obstacle(tuple(a), radius_m=self._radius(t_max)[0]
                        + self._u_norm * span * span / 8.0, end=end)

    @cached_property
    def stop(self) -> Obstacle:
        """Where it can be from the earliest detection until its hold has settled: the
        segment from there to where its hold's overshoot takes it from the latest
        detection, widened by the prediction's error then."""
        return self._segment(True)

    @cached_property
    def rest(self) -> Obstacle:
        """Where it holds once settled: the position of the detection, somewhere between
        the earliest and the latest detection's (a short segment), with the same radius."""
        return self._segment(False)

    def flying(self, t_s: float) -> Obstacle | None:
        """The vehicle while it still flies its last setpoint (None after the earliest
        detection): a moving point, its uncertainty growing with the time since t0."""
        tau = max(0.0, t_s - self.t0_s)
        if tau >= self._times[0]:
            return None
        p, v = self._state(tau)
        r, dr, ddr = self._radius(tau)
        return Obstacle(tuple(p), tuple(v), tuple(self.u), r, dr, ddr)

    def obstacles(self, t_s: float) -> list[Obstacle]:
        """What the collision filter keeps out of at ``t_s``: the flying vehicle (until the
        loss can have been detected) and, from the start, where it brakes to; after its
        hold has settled, the hold point, for good."""
        if t_s - self.t0_s >= self._times[1] + self.settle_s:
            return [self.rest]
        fly = self.flying(t_s)
        return [self.stop] if fly is None else [fly, self.stop]
