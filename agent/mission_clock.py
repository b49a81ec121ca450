"""When the leader's mission clock starts and what the leader publishes (pure; time
passed in, agent/runtime/leader.py moves the bytes).

``wait``: ``ready`` / ``alive`` start the clock once every follower 1..N holds its
``ready/<id>`` (vehicle in OFFBOARD) / ``alive/<id>`` liveliness token; ``start`` on a
ground ``start`` command (accepted in every mode); ``none`` at once. Before the start the
leader publishes its t = 0 position at rest with ``running = false``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agent.core.leader import LeaderTrajectory
from gscommon.wire import LeaderState

__all__ = ["WAITS", "MissionClock", "leader_sample"]

WAITS = ("ready", "alive", "start", "none")


@dataclass
class MissionClock:
    wait: str
    n_agents: int
    present: set[int] = field(default_factory=set)  # followers whose token is up
    start_s: float | None = None  # the caller's monotonic clock at mission t = 0
    announced: bool = False

    def __post_init__(self) -> None:
        if self.wait not in WAITS:
            raise ValueError(f"wait {self.wait!r}: expected one of {', '.join(WAITS)}")

    def token(self, agent: int, up: bool) -> None:
        (self.present.add if up else self.present.discard)(agent)

    def command(self, cmd: str, t_s: float) -> None:
        if cmd == "start" and self.start_s is None:
            self.start_s = t_s

    def poll(self, t_s: float) -> bool:
        """Start the clock if its condition holds; True exactly once, when the start is
        to be announced (``mission_start``)."""
        if self.start_s is None and (
                self.wait == "none" or self.wait in ("alive", "ready")
                and self.present >= set(range(1, self.n_agents + 1))):
            self.start_s = t_s
        if self.start_s is not None and not self.announced:
            self.announced = True
            return True
        return False

    def mission_t_s(self, t_s: float) -> float | None:
        return None if self.start_s is None else t_s - self.start_s

    def finished(self, t_s: float, duration_s: float | None) -> bool:
        """``--duration`` of mission time reached."""
        mt = self.mission_t_s(t_s)
        return duration_s is not None and mt is not None and mt >= duration_s


def leader_sample(traj: LeaderTrajectory, dim: int, mission_t_s: float | None,
                  stamp_us: int) -> LeaderState:
    """The ``leader/state`` sample: the trajectory at ``mission_t_s`` (exact derivatives),
    or its t = 0 position at rest, not running, before the start."""
    if mission_t_s is None:
        p, _, _ = traj.state(0.0)
        zero = (0.0,) * dim
        return LeaderState(0, stamp_us, False, tuple(p), zero, zero)
    p, v, u = traj.state(mission_t_s)
    return LeaderState(int(mission_t_s * 1e6), stamp_us, True, tuple(p), tuple(v), tuple(u))
