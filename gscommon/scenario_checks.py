"""Checks of a scenario beyond its syntax: can its vehicles follow its leader at all (a
refusal at load, gscommon/scenario.py), and do its control edges start within the
communication range (a warning: the run may still converge once they close in).

Leader (Assumption 1, the trajectory of gscommon/scenario.py ``LeaderConfig``): per axis
``v_k(t) = rate_k + amp_k omega_k cos(omega_k t + phase_k)`` and
``a_k(t) = -amp_k omega_k^2 sin(omega_k t + phase_k)``, sampled over the mission. A vehicle
of the model accelerates at most ``a_max`` (the double integrator's ``[plant]
max_accel_m_s2``; the quadrotor's lateral limit ``min(max_accel_m_s2, g tan(max_tilt_rad))``,
``SafetyConfig.lateral_limit_m_s2``). Refused, because no run of such a scenario means
anything (a new user's ``rate = [1e6, 0]`` gave V(1 s) = 2e13):

* a leader acceleration above ``a_max`` (no vehicle of the model can fly the trajectory);
* a leader speed above ``v0 + a_max x duration_s`` (``v0``: the fastest initial speed the
  scenario allows): no vehicle reaches that speed within the whole mission.

Pure: numbers in, findings out."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gscommon.scenario import InitialConfig, LeaderConfig, PlantConfig, Scenario

__all__ = ["LeaderPeaks", "leader_peaks", "leader_problem", "out_of_range_edges",
           "range_warning"]

SAMPLES_PER_PERIOD = 64
MIN_SAMPLES, MAX_SAMPLES = 2001, 200_001


class LeaderPeaks:
    """The leader's largest speed [m/s] and acceleration [m/s^2] over the mission, and when."""

    def __init__(self, speed: float, speed_t: float, accel: float, accel_t: float) -> None:
        self.speed, self.speed_t, self.accel, self.accel_t = speed, speed_t, accel, accel_t


def leader_peaks(leader: LeaderConfig, duration_s: float) -> LeaderPeaks:
    """Peaks of |v(t)| and |a(t)| over [0, duration_s], sampled (at least
    ``SAMPLES_PER_PERIOD`` per period of the fastest axis, within the sample bounds)."""
    w = np.abs(np.asarray(leader.omega, dtype=float))
    periods = duration_s * float(w.max(initial=0.0)) / (2.0 * math.pi)
    n = int(min(MAX_SAMPLES, max(MIN_SAMPLES, math.ceil(periods * SAMPLES_PER_PERIOD))))
    t = np.linspace(0.0, duration_s, n)[:, None]
    arg = leader.omega * t + leader.phase
    amp = np.asarray(leader.amplitude, dtype=float)
    speed = np.linalg.norm(leader.rate + amp * leader.omega * np.cos(arg), axis=1)
    accel = np.linalg.norm(amp * leader.omega ** 2 * np.sin(arg), axis=1)
    iv, ia = int(np.argmax(speed)), int(np.argmax(accel))
    return LeaderPeaks(float(speed[iv]), float(t[iv, 0]), float(accel[ia]), float(t[ia, 0]))


def _max_initial_speed(initial: InitialConfig) -> float:
    if initial.velocities is not None:
        return float(np.linalg.norm(initial.velocities, axis=1).max(initial=0.0))
    if initial.velocity_low is not None and initial.velocity_high is not None:
        corner = np.maximum(np.abs(initial.velocity_low), np.abs(initial.velocity_high))
        return float(np.linalg.norm(corner))
    return 0.0


def leader_problem(leader: LeaderConfig, plant: PlantConfig, accel_limit_m_s2: float,
                   initial: InitialConfig, duration_s: float) -> tuple[str, str] | None:
    """(key, message) when no vehicle of ``plant``'s model, accelerating at most
    ``accel_limit_m_s2``, can follow ``leader`` (the module docstring); else None."""
    lim = accel_limit_m_s2
    what = ("[plant] max_accel_m_s2" if plant.model == "double_integrator" or
            lim >= plant.max_accel_m_s2 else
            "the quadrotor's lateral limit min([plant] max_accel_m_s2, g tan(max_tilt_rad))")
    pk = leader_peaks(leader, duration_s)
    if pk.accel > lim * (1 + 1e-9):
        return ("leader.amplitude",
                f"the leader accelerates at up to {pk.accel:.4g} m/s^2 (amplitude x omega^2, "
                f"at t = {pk.accel_t:.3g} s): expected at most the vehicles' "
                f"{lim:.4g} m/s^2 ({what}); no vehicle of the {plant.model} model can fly it")
    v0 = _max_initial_speed(initial)
    reach = v0 + lim * duration_s
    if pk.speed > reach * (1 + 1e-9):
        rate_speed = float(np.linalg.norm(leader.rate))
        key = "leader.rate" if rate_speed > reach else "leader.amplitude"
        return (key,
                f"the leader flies at up to {pk.speed:.4g} m/s (at t = {pk.speed_t:.3g} s): "
                f"expected at most {reach:.4g} m/s, what a vehicle starting at "
                f"{v0:.3g} m/s reaches in the mission's {duration_s:g} s at {lim:.4g} m/s^2 "
                f"({what}); the followers could never catch it")
    return None


def out_of_range_edges(sc: Scenario, seed: int | None = None) -> list[tuple[int, int, float]]:
    """The control edges (1-based slot pairs, length [m]) longer than R at t = 0 for the
    draw of ``seed`` (default: the scenario's): edges the paper's Assumption 6 presumes are
    communication edges, which the followers cannot use until they close in."""
    p, _ = sc.initial_state(sc.seed if seed is None else seed)
    out = []
    for a, b in sc.edges:
        dist = float(np.linalg.norm(p[a - 1] - p[b - 1]))
        if dist > sc.assignment.comm_range_m:
            out.append((a, b, dist))
    return out


def range_warning(sc: Scenario, seed: int | None = None, shown: int = 20) -> str | None:
    """``N of M control edges start longer than comm_range_m = R (seed s): a-b (d m), ...``
    for the initial draw of ``seed``, or None when every edge starts within range."""
    far = out_of_range_edges(sc, seed)
    if not far:
        return None
    text = ", ".join(f"{a}-{b} ({d:.2f} m)" for a, b, d in far[:shown])
    more = f" and {len(far) - shown} more" if len(far) > shown else ""
    s = sc.seed if seed is None else seed
    r = sc.assignment.comm_range_m
    # below the separation the filter keeps them apart: they never come within range
    until = (f"ever: comm_range_m is below [safety] min_separation_m = "
             f"{sc.safety.min_separation_m:g}, closer than which the vehicles never come"
             if r < sc.safety.min_separation_m else "until they close in")
    return (f"{len(far)} of {len(sc.edges)} control edges start longer than comm_range_m = "
            f"{r:g} ([assignment], seed {s}): {text}{more}; those followers do not hear each "
            f"other {until}")
