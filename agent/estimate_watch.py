"""The estimate failsafe as a pure decision: a follower whose leader estimate (eq. (2)) has
become implausible stops chasing it — it brakes to rest in OFFBOARD, as it does without a
leader path (agent/placement.py) — and re-joins by itself once fresh samples agree again.

Why (issue 12): in Example 2 field runs an estimate-latency episode left the followers that
are not leader-linked with few or no fresh neighbour samples; their estimates drifted, the
vehicles followed them beyond the communication range R, and range filtering then kept them
cut off for good (the formation ended hundreds of metres away while every tool said ``ok``).
PX4 does the same with a position estimate that fails its consistency checks (EKF innovation
test ratios): it does not fly on it, it falls back to a hold, and recovers when the checks
pass again.

Inputs, once per control tick (FollowerCore.tick feeds them, time passed in):

* ``fed``: eq. (2) used at least one fresh sample this tick (a control neighbour's or the
  leader's). Not fed for ``starve_s`` (1 s, as the leader-loss failsafe's ``--leader-loss-s``
  and PX4's COM_OF_LOSS_T; by then the estimate has extrapolated its own v_hat, u_hat for
  twice the estimator's 0.5 s catch-up limit) -> hold, why ``starved``;
* ``disagreement_m``: |p_hat_i - mean of the fresh samples' p_hat| (each propagated to
  mid-step). Above ``max_disagreement_m`` (default R / 2: two estimates of the one leader
  that far apart cannot both place the formation within R of each other) for ``confirm_s``
  (0.3 s, as the leader-path rule's debounce) -> hold, why ``implausible``.

While holding, the estimator keeps running eq. (2) on whatever arrives (and, in the core,
on control neighbours' samples from beyond R: see FollowerCore). The first fed tick after a
hold re-initialises the estimate from the fresh samples' mean (``take_reinit``): it is the
best the agent knows, and eq. (2) converges from there instead of from a drifted state.
Fed, with the disagreement below half the bound, for ``rejoin_s`` (0.5 s) -> re-join.
Events: ``estimate_hold`` (why, after_s: how long unfed or implausible) and
``estimate_rejoin`` (held_s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gscommon.kinds import EventKind

__all__ = ["EstimateWatch"]


@dataclass
class EstimateWatch:
    max_disagreement_m: float
    starve_s: float = 1.0
    confirm_s: float = 0.3
    rejoin_s: float = 0.5
    holding: bool = False
    why: str = ""
    events: list[tuple[EventKind, dict[str, Any]]] = field(default_factory=list)
    _fed_t: float | None = None  # the last fed tick
    _bad_since: float | None = None  # implausible since
    _good_since: float | None = None  # while holding: fed and consistent since
    _held_at: float = 0.0
    _reinit: bool = False

    def __post_init__(self) -> None:
        if not self.max_disagreement_m > 0:
            raise ValueError(f"max_disagreement_m must be positive, found "
                             f"{self.max_disagreement_m}")

    @property
    def flies(self) -> bool:
        """Whether the follower may fly its goal on its estimate."""
        return not self.holding

    def update(self, t_s: float, fed: bool, disagreement_m: float) -> None:
        """One tick's verdict on the estimate (``disagreement_m`` is ignored when not fed)."""
        if self._fed_t is None:
            self._fed_t = t_s  # the estimator's start counts as fed
        if fed:
            self._fed_t = t_s
        if self.holding:
            self._while_holding(t_s, fed, disagreement_m)
            return
        if not fed:
            self._bad_since = None
            if t_s - self._fed_t >= self.starve_s:
                self._hold(t_s, "starved", t_s - self._fed_t)
            return
        if disagreement_m > self.max_disagreement_m:
            if self._bad_since is None:
                self._bad_since = t_s
            if t_s - self._bad_since >= self.confirm_s:
                self._hold(t_s, "implausible", t_s - self._bad_since,
                           disagreement_m=round(disagreement_m, 2))
        else:
            self._bad_since = None

    def _hold(self, t_s: float, why: str, after_s: float, **extra: Any) -> None:
        self.holding, self.why, self._held_at = True, why, t_s
        self._bad_since = self._good_since = None
        self._reinit = True
        self.events.append((EventKind.ESTIMATE_HOLD,
                            {"why": why, "after_s": round(after_s, 2), **extra}))

    def _while_holding(self, t_s: float, fed: bool, disagreement_m: float) -> None:
        if not fed or disagreement_m > 0.5 * self.max_disagreement_m:
            self._good_since = None
            return
        if self._good_since is None:
            self._good_since = t_s
        if t_s - self._good_since >= self.rejoin_s:
            self.holding, self.why = False, ""
            self._good_since = None
            self.events.append((EventKind.ESTIMATE_REJOIN,
                                {"held_s": round(t_s - self._held_at, 2)}))

    def take_reinit(self) -> bool:
        """True once after a hold began: re-initialise the estimate from the next fed
        tick's fresh samples (the core asks on fed ticks only)."""
        out, self._reinit = self._reinit, False
        return out

    def take_events(self) -> list[tuple[EventKind, dict[str, Any]]]:
        out, self.events = self.events, []
        return out
