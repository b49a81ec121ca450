"""When the leader's mission clock starts and what the leader publishes (pure; time
passed in, agent/runtime/leader.py moves the bytes).

``wait``: ``ready`` / ``alive`` start the clock once every follower 1..N holds its
``ready/<id>`` (vehicle in OFFBOARD) / ``alive/<id>`` liveliness token; ``start`` on a
ground ``start`` command (accepted in every mode); ``none`` at once. Before the start the
leader publishes its t = 0 position at rest with ``running = false``.

**The auction gate** (``auction`` True: the scenario's policy is ``auction``; docs/
swap-protocol.md, "The mission-start auction in the field"). With ``ready`` / ``alive`` the
clock also waits until every follower 1..N reports the same final digest of the
mission-start auction (:meth:`MissionClock.digest`, from its ``auction/<id>`` messages): a
follower with another digest, or none yet, keeps it waiting. Once every token is up it waits
at most ``auction_timeout_s``; then the mission starts anyway, on whatever claims the
followers hold (those that had not finished keep theirs: the online exchanges run), and
:attr:`MissionClock.auction` says so (``"timeout"``). A ground ``start`` starts it at once,
as always (``"overridden"`` unless the digests agreed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agent.core.leader import LeaderTrajectory
from gscommon.wire import LeaderState

__all__ = ["WAITS", "MissionClock", "leader_sample"]

WAITS = ("ready", "alive", "start", "none")
# the gate's default bound, from the moment every token is up: 3x the slowest auction
# measured (Example 1), and well inside PX4's auto-disarm of a vehicle armed on the ground
# without take-off (~10 s; the plant does the same), which a longer wait ran into
AUCTION_TIMEOUT_S = 3.0


@dataclass
class MissionClock:
    wait: str
    n_agents: int
    present: set[int] = field(default_factory=set)  # followers whose token is up
    start_s: float | None = None  # the caller's monotonic clock at mission t = 0
    announced: bool = False
    auction_gate: bool = False  # wait for the followers' auction digests (module doc)
    auction_timeout_s: float = AUCTION_TIMEOUT_S
    digests: dict[int, str] = field(default_factory=dict)  # follower -> its final digest
    auction: str | None = None  # at the start: agreed / timeout / overridden (None: no gate)
    _all_up_s: float | None = None  # since when every token is up

    def __post_init__(self) -> None:
        if self.wait not in WAITS:
            raise ValueError(f"wait {self.wait!r}: expected one of {', '.join(WAITS)}")
        if not self.auction_timeout_s >= 0:
            raise ValueError(f"auction_timeout_s {self.auction_timeout_s!r}: expected >= 0")

    def digest(self, agent: int, digest: str) -> None:
        """Follower ``agent`` reports its final auction digest ("" : not done)."""
        if 1 <= agent <= self.n_agents:
            self.digests[agent] = digest

    def agreed_digest(self) -> str | None:
        """The digest every follower 1..N reports, when they all report the same one."""
        got = {self.digests.get(a, "") for a in range(1, self.n_agents + 1)}
        if len(got) != 1:
            return None
        d = got.pop()
        return d or None

    def auction_summary(self) -> dict[str, object]:
        """For the ``mission_start`` event: the gate's outcome and the digests seen."""
        if not self.auction_gate:
            return {}
        agreed = self.agreed_digest()
        done = sum(1 for a in range(1, self.n_agents + 1) if self.digests.get(a))
        wait = (None if self.start_s is None or self._all_up_s is None
                else round(self.start_s - self._all_up_s, 3))
        return {"auction": self.auction, "auction_digest": agreed or "",
                "auction_followers_done": done, "auction_wait_s": wait}

    def token(self, agent: int, up: bool) -> None:
        (self.present.add if up else self.present.discard)(agent)

    def command(self, cmd: str, t_s: float) -> None:
        if cmd == "start" and self.start_s is None:
            self.start_s = t_s
            if self.auction_gate:
                self.auction = "agreed" if self.agreed_digest() else "overridden"

    def poll(self, t_s: float) -> bool:
        """Start the clock if its condition holds; True exactly once, when the start is
        to be announced (``mission_start``)."""
        if self.start_s is None and self.wait == "none":
            self.start_s = t_s
            if self.auction_gate:
                self.auction = "agreed" if self.agreed_digest() else "overridden"
        elif self.start_s is None and self.wait in ("alive", "ready"):
            if not self.present >= set(range(1, self.n_agents + 1)):
                self._all_up_s = None
            elif not self.auction_gate:
                self.start_s = t_s
            else:
                if self._all_up_s is None:
                    self._all_up_s = t_s
                if self.agreed_digest() is not None:
                    self.start_s, self.auction = t_s, "agreed"
                elif t_s - self._all_up_s >= self.auction_timeout_s:
                    self.start_s, self.auction = t_s, "timeout"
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
