"""What a ``goalswap up`` run comes to (pure: no processes, no zenoh): its one-line result,
its exit status, what went wrong in flight (:class:`FlightLog`), whether the followers really
hold after the leader died (:func:`hold_check`), the plant's health and the field summary.

The result is, by precedence (a result that a higher one replaces is kept after it in
parentheses), with the exit status of each:

* ``collision: ...`` (two vehicles touched) -- exit 1;
* ``failed: ...`` -- exit 1: it could not start, the mission did not run, an internal
  error, a child died (``failed: agent3 died (exit -9) at t = 4.20 s``), a child had to be
  killed at the stop, a port stayed bound;
* ``degraded: swarm-wide failsafe: ...`` -- exit 4: every follower's vehicle failed safe
  (left OFFBOARD by itself, lost its link, or held on the leader-loss failsafe): the
  formation did not fly to the end;
* ``degraded: ...`` -- exit 3: the mission ran, but a vehicle failed safe, a follower left
  the formation (its telemetry's ``slot_state`` ``beaten`` or ``out``, or no leader path),
  was held (a ground ``hold``/``land``), a follower's telemetry stopped for longer than
  ``FlightLog.stale_s`` while its process lived (a lost agent: SIGSTOP, a partition), or the
  plant's physics ran slower than ``1 - DEGRADED_SKIP_SHARE`` x real time over its life
  (start-up included: a plant behind at the start lags the whole mission);
* ``stopped: <reason>`` (Ctrl-C, SIGTERM) or ``ok`` -- exit 0.

(Exit 2 stays the bad scenario or option, before anything starts.) The plant's figures
come from its ``plant/stats`` key (gscommon/plant_stats.py), read through the up's
SwarmWatch; the in-flight problems from the followers' telemetry (``Telemetry.vehicle``)
and events (``failsafe``), also read there.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ground.recording.fidelity import compare_text
from gscommon.kinds import EventKind, VehicleState, parse_vehicle, px4_mode_name
from gscommon.plant_stats import PlantStats
from gscommon.truth import TruthSample
from gscommon.wire import Event, Telemetry

__all__ = ["DEGRADED_SKIP_SHARE", "EXIT_DEGRADED", "EXIT_FAILED", "EXIT_OK",
           "EXIT_SWARM_FAILSAFE", "HELD_SPEED_M_S", "FlightLog", "HoldCheck", "PlantHealth",
           "Verdict", "exit_status", "hold_check", "judge", "plant_timing", "print_summary",
           "run_result"]

EXIT_OK = 0
EXIT_FAILED = 1  # also a collision
EXIT_DEGRADED = 3
EXIT_SWARM_FAILSAFE = 4
SWARM_FAILSAFE = "degraded: swarm-wide failsafe"
DEGRADED_SKIP_SHARE = 0.02


def _warn_at(old: int, new: int) -> bool:
    """True when the overrun count passed 1, 10, 100 or a multiple of 1000 going from
    ``old`` to ``new`` (the plant's own log warns at the same counts)."""
    return any(old < t <= new for t in (1, 10, 100)) or new // 1000 > old // 1000


class PlantHealth:
    """The plant's newest statistics and the warnings ``up`` relays live from them."""

    def __init__(self) -> None:
        self.latest: PlantStats | None = None
        self.warnings = 0

    def update(self, stats: PlantStats | None) -> str | None:
        """Take the newest sample (None: none yet); the warning to relay, if any."""
        if stats is None or stats is self.latest:
            return None
        old = self.latest.overruns if self.latest is not None else 0
        self.latest = stats
        if not _warn_at(old, stats.overruns):
            return None
        self.warnings += 1
        return (f"the plant's physics fell behind the wall clock ({stats.overruns} times, "
                f"{stats.skipped_s:.3f} s of simulated time skipped so far): the machine is "
                f"overloaded, vehicles lag the mission clock")


def plant_timing(stats: PlantStats | None) -> dict[str, float] | None:
    """``up.json``'s ``plant``: real-time factor, physics time skipped [s], overruns."""
    if stats is None:
        return None
    return {"real_time_factor": stats.real_time_factor, "skipped_s": stats.skipped_s,
            "overruns": stats.overruns}


def run_result(result: str, plant: dict[str, float] | None, collision: str | None) -> str:
    """The final result from the flight's own (``ok``, ``stopped: ...``, ``failed: ...``),
    the plant's timing and the collision line only (:func:`judge` with nothing else)."""
    return judge(result, True, plant=plant, collision=collision).result


def exit_status(result: str, mission_started: bool = True) -> int:
    """The exit status of a result (the module docstring): 0 ``ok``/``stopped``, 1
    ``failed``/``collision`` (and any run whose mission did not start), 3 ``degraded``, 4
    ``degraded: swarm-wide failsafe``."""
    if not mission_started or result.startswith(("failed", "collision")):
        return EXIT_FAILED
    if result.startswith(SWARM_FAILSAFE):
        return EXIT_SWARM_FAILSAFE
    if result.startswith("degraded"):
        return EXIT_DEGRADED
    return EXIT_OK


def print_summary(summary: dict[str, Any]) -> None:
    """One line on the field run of a ``summary.json`` (nothing without one), and one on how
    it compares with the protocol simulation when the summary has ``compare_sim``."""
    run = summary.get("field")
    if not isinstance(run, dict):
        return
    final = run.get("final", {})
    print(f"field run: {run.get('n_swaps', 0)} swaps, int V dt = {run.get('integral_V', 0):.4g}"
          f", int sum|d|^2 dt = {run.get('integral_sum_delta_sq', 0):.4g}, max|d| at "
          f"t = {final.get('t', 0):.2f} s: {final.get('max_delta_norm', 0):.3g} m"
          + _closest_text(run), flush=True)
    cmp = summary.get("compare_sim")
    if isinstance(cmp, dict) and "field_exchanges" in cmp:
        print(f"compare-sim: {compare_text(cmp)}", flush=True)


def _closest_text(run: dict[str, Any]) -> str:
    sep, pair = run.get("min_separation_m"), run.get("min_separation_pair") or []
    if not isinstance(sep, int | float):
        return ""
    return f", closest pair {'-'.join(map(str, pair))} {sep:.3g} m"


_V = VehicleState
# the vehicle left the formation by itself or on the leader-loss failsafe
FAILSAFE_STATES = frozenset({_V.LOST_OFFBOARD, _V.LINK_LOST, _V.FAILED, _V.HOLD_LEADER_LOST,
                             _V.LAND_LEADER_LOST, _V.HOLD_LEADER_RESTARTED,
                             _V.LAND_LEADER_RESTARTED})
# held by a ground command (offboard_*_pending says a hold is asked, not whose: not here)
HELD_STATES = frozenset({_V.HOLD_COMMANDED, _V.LAND_COMMANDED, _V.RTL_COMMANDED})


def _at(t: float | None) -> str:
    return f" at t = {t:.2f} s" if t is not None and math.isfinite(t) else ""


@dataclass
class FlightLog:
    """What went wrong while the mission ran, from what ``up``'s watch saw (pure; time is
    passed in: ``now_s`` monotonic, ``t`` the mission clock).

    Per follower the first of each: a vehicle failsafe (its telemetry's vehicle state in
    :data:`FAILSAFE_STATES`, or a ``failsafe`` event), leaving the formation (slot state
    ``beaten``/``out``, or holding a slot without a leader path), a hold by the ground
    (``hold``/``land``), a loss (no new telemetry for ``stale_s`` while its process lives), and the
    children that died. Only call :meth:`observe` while the mission runs (the stop holds
    every vehicle on purpose)."""

    n_agents: int
    stale_s: float = 3.0  # as the vehicles' link timeout; the monitor's stale is 2 s
    failsafes: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    holds: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    # out of the formation: lost its slot (beaten), no vacant slot (out), no leader path
    formation: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    lost: dict[int, tuple[float, float | None]] = field(default_factory=dict)  # -> (s, t)
    deaths: dict[str, tuple[int, float | None]] = field(default_factory=dict)  # -> (rc, t)
    # agent -> (its newest telemetry's t_us, received [now_s], received [mission t])
    _last: dict[int, tuple[int, float, float | None]] = field(default_factory=dict)
    _gone_since: dict[int, tuple[float, float | None]] = field(default_factory=dict)

    def on_death(self, name: str, rc: int, t: float | None) -> None:
        self.deaths.setdefault(name, (rc, t))

    def observe(self, now_s: float, t: float | None, telemetry: Mapping[int, Telemetry],
                events: Sequence[Event] = (), dead: Collection[int] = ()) -> None:
        """The newest telemetry per agent and the events since the last call; ``dead``:
        followers whose process died (a death, not a loss)."""
        for ev in events:
            if ev.kind == EventKind.FAILSAFE and 0 < ev.agent <= self.n_agents:
                self.failsafes.setdefault(ev.agent, (str(ev.data.get("what", "failsafe"))[:40],
                                                     t))
        for i in range(1, self.n_agents + 1):
            tel = telemetry.get(i)
            if tel is not None:
                self._telemetry(i, tel, now_s, t)
            self._check_lost(i, now_s, t, i in dead)

    def _telemetry(self, i: int, tel: Telemetry, now_s: float, t: float | None) -> None:
        last = self._last.get(i)
        if last is None or last[0] != tel.t_us:
            self._last[i] = (tel.t_us, now_s, t)
        state = parse_vehicle(tel.vehicle).state
        if state in FAILSAFE_STATES:
            self.failsafes.setdefault(i, (str(state), t))
        elif state in HELD_STATES:
            self.holds.setdefault(i, (str(state), t))
        elif state is _V.TAKEN_OVER:  # not a failsafe: a ground station or RC took it
            rep = parse_vehicle(tel.vehicle)
            self.holds.setdefault(i, (f"taken over by a ground station: mode "
                                      f"{px4_mode_name(rep.main_mode, rep.sub_mode)}", t))
        if tel.slot_state in ("beaten", "out"):
            self.formation.setdefault(i, (tel.slot_state, t))
        elif not tel.leader_path and tel.slot_state == "held" and not self.holds:
            # once the ground holds a follower, a leader path lost is what the hold did (a
            # held agent leaves the others' views), not a second finding
            self.formation.setdefault(i, ("no_leader_path", t))

    def _check_lost(self, i: int, now_s: float, t: float | None, dead: bool) -> None:
        last = self._last.get(i)
        if last is None or dead:
            self._gone_since.pop(i, None)
            return
        quiet = now_s - last[1]
        if quiet <= self.stale_s:
            if i in self._gone_since:  # back: keep the longest silence
                since, t0 = self._gone_since.pop(i)
                self._lost(i, now_s - since, t0)
            return
        if i not in self._gone_since:
            self._gone_since[i] = (last[1], last[2])
        since, t0 = self._gone_since[i]
        self._lost(i, now_s - since, t0)

    def _lost(self, i: int, silent_s: float, t0: float | None) -> None:
        old = self.lost.get(i)
        if old is None or silent_s > old[0]:
            self.lost[i] = (silent_s, old[1] if old is not None else t0)

    def flags(self) -> str:
        """What went wrong so far, for ``up``'s status line: ``  FAILSAFE 2,3  LOST 4``
        ("" while nothing did)."""
        parts = [(w, d) for w, d in (("FAILSAFE", self.failsafes), ("OUT", self.formation),
                                     ("HELD", self.holds), ("LOST", self.lost)) if d]
        return "".join(f"  {w} {','.join(map(str, sorted(d)))}" for w, d in parts)

    @property
    def swarm_wide(self) -> bool:
        """Every follower's vehicle failed safe (the formation did not fly to the end)."""
        return self.n_agents > 0 and all(i in self.failsafes
                                         for i in range(1, self.n_agents + 1))

    def problems(self) -> list[str]:
        """The degraded findings, worst first (empty: nothing went wrong in flight)."""
        out: list[str] = []
        fs = self.failsafes
        if self.swarm_wide:
            whats = sorted({w for w, _ in fs.values()})
            first = min((t for _, t in fs.values() if t is not None), default=None)
            out.append(f"{SWARM_FAILSAFE}: every follower's vehicle failed safe "
                       f"({', '.join(whats)}) from{_at(first)[3:] or ' an unknown time'}")
        elif fs:
            out.append("degraded: vehicle failsafe: " + "; ".join(
                f"agent {i} {w}{_at(t)}" for i, (w, t) in sorted(fs.items())))
        if self.formation:
            out.append("degraded: out of formation: " + "; ".join(
                f"agent {i} {w}{_at(t)}" for i, (w, t) in sorted(self.formation.items())))
        if self.holds:
            out.append("degraded: held by the ground: " + "; ".join(
                f"agent {i} {w}{_at(t)}" for i, (w, t) in sorted(self.holds.items())))
        if self.lost:
            out.append("degraded: lost agent: " + "; ".join(
                f"agent {i} silent for {s:.1f} s{_at(t).replace(' at', ' from')}"
                for i, (s, t) in sorted(self.lost.items())))
        return out


HELD_SPEED_M_S = 0.1  # a follower "holds" when its vehicle is this slow (ground truth)


@dataclass(frozen=True)
class HoldCheck:
    """Whether the followers really hold, and what was seen (one line)."""

    held: tuple[int, ...]
    not_held: tuple[int, ...]
    text: str

    @property
    def all_held(self) -> bool:
        return not self.not_held and bool(self.held)


def hold_check(ids: Sequence[int], telemetry: Mapping[int, Telemetry],
               truth: Mapping[int, TruthSample], dead: Collection[int] = ()) -> HoldCheck:
    """After the leader died: each live follower holds when its telemetry says it is out of
    OFFBOARD on a hold (``hold_*``/``land_*``) and, where the plant publishes ground truth,
    its vehicle moves slower than :data:`HELD_SPEED_M_S`. ``dead``: followers whose process
    died (not checked)."""
    held: list[int] = []
    not_held: list[int] = []
    seen: list[str] = []
    for i in ids:
        if i in dead:
            continue
        tel = telemetry.get(i)
        rep = parse_vehicle(tel.vehicle) if tel is not None else None
        state = str(rep.state) if rep is not None else "no telemetry"
        holds = rep is not None and rep.hold_reason is not None
        tr = truth.get(i)
        speed = math.sqrt(sum(v * v for v in tr.vel_m_s)) if tr is not None else None
        if speed is not None:
            holds = holds and speed < HELD_SPEED_M_S
        (held if holds else not_held).append(i)
        seen.append(f"{i} {state}" + (f" {speed:.2f} m/s" if speed is not None else ""))
    src = "telemetry and truth" if any(i in truth for i in ids) else "telemetry"
    if not held and not not_held:
        text = "no live follower to check"
    elif not not_held:
        text = f"followers {_ids(held)} hold"
    else:
        text = f"followers {_ids(not_held)} do NOT hold"
    return HoldCheck(tuple(held), tuple(not_held),
                     f"{text} (from {src}: {', '.join(seen)})" if seen else text)


def _ids(ids: Sequence[int]) -> str:
    return ",".join(map(str, ids))


@dataclass(frozen=True)
class Verdict:
    """``up``'s one-line result (``up.json``'s ``result``) and its exit status."""

    result: str
    exit_code: int


def judge(flown: str, mission_started: bool, log: FlightLog | None = None,
          unclean: Mapping[str, int | None] | None = None,
          still_bound: Sequence[int] = (), plant: dict[str, float] | None = None,
          collision: str | None = None) -> Verdict:
    """The run's verdict from the flight's own result (``ok``, ``stopped: ...``, ``failed:
    ...``), what went wrong in flight, the stop (children that had to be killed or exited
    badly, ports left bound), the plant's timing and the collision line (precedence and
    exit codes: the module docstring)."""
    failed: list[str] = [flown] if flown.startswith("failed") else []
    if not mission_started and not failed:
        failed.append("failed: the mission did not run")
    for name, (rc, t) in sorted((log.deaths if log is not None else {}).items()):
        if not (failed and f"{name} died" in flown):  # the start's failure said it already
            failed.append(f"failed: {name} died (exit {rc}){_at(t)}")
    if unclean:
        failed.append("failed: children did not exit cleanly at the stop (None = had to be "
                      "killed): " + ", ".join(f"{n} {c}" for n, c in sorted(unclean.items())))
    if still_bound:
        failed.append(f"failed: ports still bound after the stop: {list(still_bound)}")
    degraded = log.problems() if log is not None else []
    if plant is not None and plant["real_time_factor"] < 1.0 - DEGRADED_SKIP_SHARE:
        degraded.append(_plant_text(plant))
    parts = ([collision] if collision is not None else []) + failed + degraded
    if flown != "ok" and flown not in parts:
        parts.append(flown)  # stopped: <reason>
    result = "ok"
    for part in reversed(parts):
        result = part + (f" ({result})" if result != "ok" else "")
    return Verdict(result, exit_status(result, mission_started))


def _plant_text(plant: dict[str, float]) -> str:
    return (f"degraded: the plant's physics ran at {plant['real_time_factor']:.2f}x "
            f"real time ({plant['skipped_s']:.1f} s skipped): the machine was "
            f"overloaded, vehicles lagged the mission clock and the figures do not show "
            f"the controller's performance")
