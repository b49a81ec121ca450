"""What a follower's collision filter is given (step 4 of ``FollowerCore.tick``, agent/
follower.py; the filter is agent/core/safety.py): the vehicles it hears, each where its
newest broadcast puts it now, and the vehicles of followers whose process went, where they
are predicted to fly. Pure and in plain floats, as the tick; docs/safety.md has the reasons
("What the field uses, and the margin"; "Dead vehicles").

Heard vehicles (:func:`heard_vehicles`): a broadcast's p, v were measured one control period
before its stamp; p is propagated at v by the sample's age for up to ``SAFETY_PROPAGATE_S``.
An older sample is held there at rest (a vehicle whose agent stopped sending, died or was
cut off, is most likely holding: PX4 holds on offboard loss), and one older than
``SAFETY_MAX_AGE_S`` is dropped (by then a vehicle that kept flying is anywhere).

Dead vehicles (:class:`ParkModel`, used by ``FollowerCore.park``): from the dead agent's last
sample, the motion of its vehicle until and after its flight controller detects the offboard
loss (``agent.core.lost_vehicle.LostVehicle``), along one or more paths: its broadcast
command, eq. (7)'s command for a slot our view learnt from a decision it had not broadcast,
and, for a sample older than two periods at the death, its own closed loop flown to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from agent.core import scalar
from agent.core.lost_vehicle import LostVehicle
from agent.core.safety import Obstacle
from gscommon.wire import Estimate, LeaderState

__all__ = ["PARK_DRIFT_S", "PARK_MAX_ACCEL", "SAFETY_MAX_AGE_S", "SAFETY_PROPAGATE_S",
           "ParkModel", "heard_vehicles", "parked_obstacles"]

# a neighbour's sample is propagated at its velocity for up to SAFETY_PROPAGATE_S; an older
# one is held there at rest, and dropped after SAFETY_MAX_AGE_S (module doc)
SAFETY_MAX_AGE_S = 5.0
SAFETY_PROPAGATE_S = 0.25
PARK_DRIFT_S = 1.0  # PX4's COM_OF_LOSS_T default: offboard loss detected after 1 s
PARK_MAX_ACCEL = 9.81 * math.tan(math.radians(30.0))  # a quadrotor tilted 30 deg [m/s^2]

Point = tuple[float, ...]


class _Sample(Protocol):
    msg: Estimate


def heard_vehicles(latest: Mapping[int, _Sample], beyond: Mapping[int, int], now_us: int,
                   h_us: int, dim: int, max_age_s: float = SAFETY_MAX_AGE_S,
                   propagate_s: float = SAFETY_PROPAGATE_S
                   ) -> tuple[list[Point], list[Point], list[int]]:
    """Positions (d,) [m], velocities (d,) [m/s] and agent ids of the vehicles heard at
    ``now_us`` [us], from each agent's newest sample in ``latest`` (module doc). ``beyond``:
    agent -> stamp of its newest sample from beyond R; a sample older than that is skipped
    (its agent has left our range, and its last sample within R must not hold a ghost
    there). ``h_us`` is the control period [us], ``dim`` d (2 or 3)."""
    ps: list[Point] = []
    vs: list[Point] = []
    ids: list[int] = []
    max_age_us = max_age_s * 1e6
    three = dim == 3
    zero_v = (0.0,) * dim
    for agent, smp in latest.items():
        msg = smp.msg
        if beyond and beyond.get(agent, -1) > msg.t_us:  # it has left our range
            continue
        age_us = now_us - msg.t_us + h_us  # an estimate is stamped one period after its p, v
        if age_us > max_age_us or age_us < -1e6:
            continue
        a = age_us * 1e-6
        q, w = msg.p, msg.v
        held = a > propagate_s
        a = 0.0 if a < 0.0 else (propagate_s if held else a)
        ps.append((q[0] + w[0] * a, q[1] + w[1] * a, q[2] + w[2] * a) if three
                  else (q[0] + w[0] * a, q[1] + w[1] * a))
        vs.append(zero_v if held else w)
        ids.append(agent)
    return ps, vs, ids


def parked_obstacles(parked: Mapping[int, Sequence[LostVehicle]], t_s: float
                     ) -> tuple[list[Obstacle], list[int]]:
    """The obstacles at ``t_s`` [s] of every path of the dead vehicles in ``parked`` (agent
    -> its paths, :meth:`ParkModel.paths`), and the agent id of each."""
    obs: list[Obstacle] = []
    ids: list[int] = []
    for agent, paths in parked.items():
        for lost in paths:
            for ob in lost.obstacles(t_s):
                obs.append(ob)
                ids.append(agent)
    return obs, ids


@dataclass(frozen=True)
class ParkModel:
    """How one follower predicts the vehicle of a follower whose process went (module doc).
    ``goals``: each slot's goal (d,) [m]; ``k1``, ``k2``: eq. (7)'s gains; ``h_us``: the
    control period [us]; ``plan``: the mission plan's leader [p0; v0; u0] (3 d) at a mission
    time [s] (``scalar.PlanState``); ``lag_s``: the scenario's ``response_lag_s``;
    ``converge_s``: how long after the mission start eq. (2)'s estimate is taken to be the
    plan (the follower's ``JOIN_LATE_S``); ``drift_s``: the flight controller's offboard-loss
    timeout; ``max_accel``: the cap on a dead vehicle's acceleration [m/s^2]."""

    goals: tuple[Point, ...]
    k1: float
    k2: float
    dim: int
    h_us: int
    plan: Callable[[float], list[float]]
    lag_s: float
    converge_s: float
    drift_s: float = PARK_DRIFT_S
    max_accel: float = PARK_MAX_ACCEL

    def paths(self, m: Estimate, lost_us: int, claim: tuple[int, int] | None,
              leader: LeaderState | None) -> tuple[LostVehicle, ...]:
        """The paths of the vehicle whose last sample is ``m`` and whose death was seen at
        ``lost_us`` [us]; ``claim``: the (slot, epoch) our view holds for it; ``leader``: the
        newest leader sample (its mission clock)."""
        paths = [self.drift(m, lost_us, m.u)]
        # a decision taught our view a slot it had not broadcast yet (a COMMIT in its last
        # tick; measured: killed on its commit, its vehicle flew eq. (7) to the new goal past
        # a neighbour at 0.11 m while the broadcast command pointed elsewhere): its eq. (7)
        # command for that slot, from its last p, v and leader estimate, is a second path
        if claim is not None and claim[0] != m.slot and len(m.est) == 3 * self.dim:
            u_new, _, _ = scalar.backstepping(m.p, m.v, m.est, self.goals[claim[0]],
                                              self.k1, self.k2, self.dim)
            paths.append(self.drift(m, lost_us, tuple(u_new)))
        if lost_us - m.t_us > 2 * self.h_us:  # it flew on after this sample (a beacon)
            for slot in {m.slot, claim[0] if claim is not None else m.slot}:
                paths.append(self.closed_loop(m, lost_us, slot, leader))
        return tuple(paths)

    def closed_loop(self, m: Estimate, lost_us: int, slot: int,
                    ld: LeaderState | None) -> LostVehicle:
        """The dead agent flown from its sample to ``lost_us`` as it would have flown itself:
        eq. (7) toward ``slot``'s goal every period from its p, v and leader estimate (the
        estimate propagated at its own v_hat, u_hat; zero command before the mission clock
        ran), its last command then held for COM_OF_LOSS_T. Measured: a neighbour that hears
        it only through its 20 Hz beacon held a sample from before the mission started, and
        the vehicle, accelerating meanwhile, stopped 0.18 m from where that sample puts it
        (a survivor came 0.173 m from it)."""
        d, h_us = self.dim, self.h_us
        h = h_us * 1e-6
        p, v = list(m.p), list(m.v)
        x = list(m.est) if len(m.est) == 3 * d else [0.0] * (3 * d)
        goal = self.goals[slot]
        t_us = m.t_us - h_us
        u = [0.0] * d
        while t_us < lost_us:
            tm_us = ld.t_us + (t_us - ld.stamp_us) if ld is not None else -1
            if tm_us >= 0:
                if tm_us < self.converge_s * 1e6:
                    # the first second: its estimate (eq. 2, gains ~100 /s) converges to the
                    # leader's from the initial one; the plan is that leader
                    x = self.plan(tm_us * 1e-6)
                u = list(scalar.backstepping(p, v, x, goal, self.k1, self.k2, d)[0])
                norm = math.sqrt(sum(a * a for a in u))
                if norm > self.max_accel:
                    u = [a * self.max_accel / norm for a in u]
                for k in range(d):
                    x[k] += x[d + k] * h + 0.5 * x[2 * d + k] * h * h
                    x[d + k] += x[2 * d + k] * h
            else:
                u = [0.0] * d
            for k in range(d):
                p[k] += v[k] * h + 0.5 * u[k] * h * h
                v[k] += u[k] * h
            t_us += h_us
        t_s = t_us * 1e-6
        return LostVehicle(tuple(p), tuple(v), tuple(u), t_s, t_s,
                           loss_timeout_s=self.drift_s, lag_s=self.lag_s)

    def drift(self, m: Estimate, lost_us: int, u: Sequence[float]) -> LostVehicle:
        """The dead vehicle's predicted motion: it flies its last (acceleration) setpoint
        until it detects the offboard loss (COM_OF_LOSS_T, 1 s after the last setpoint,
        which came between the sample's measurement and ``lost_us``), then brakes into a
        loiter at the position of the detection, overshooting it along its velocity
        (:class:`agent.core.lost_vehicle.LostVehicle`). The acceleration ``u`` is the one its last
        broadcast says it commanded (``Estimate.u``; none known: 0) or the one eq. (7) gives
        it for a slot our view learnt from a decision (:meth:`paths`), capped at the lateral
        limit of a quadrotor tilted 30 deg (5.7 m/s^2). Measured: p + v T alone was ~1 m
        short at mission start (a vehicle accelerating at ~2 m/s^2), and the velocity
        difference of the last two samples missed a command that changed in the last tick
        (a commit); a refill touched the vehicle in both cases; and a point at the detection
        position missed the braking overshoot (0.23 s x the speed: 0.35 m at 1.5 m/s, a
        refill touched it returning from there, 0.02 m)."""
        acc = list(u) if len(u) == len(m.p) else [0.0] * len(m.p)
        norm = math.sqrt(sum(a * a for a in acc))
        if norm > self.max_accel:
            acc = [a * self.max_accel / norm for a in acc]
        t0_s = (m.t_us - self.h_us) * 1e-6  # p, v were measured one period before the stamp
        return LostVehicle(tuple(m.p), tuple(m.v), tuple(acc), t0_s,
                           max(lost_us * 1e-6, t0_s), loss_timeout_s=self.drift_s,
                           lag_s=self.lag_s)
