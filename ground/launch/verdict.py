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
* ``degraded: ...`` -- exit 3: the mission ran, but a vehicle failed safe, a follower was
  out of the formation (its telemetry's ``slot_state`` ``beaten`` or ``out``, or no leader
  path) at the end or for longer than ``TRANSIENT_S``, was held (a ground ``hold``/``land``)
  at the end, a follower's telemetry stopped for longer than ``FlightLog.stale_s`` while its
  process lived (a lost agent: SIGSTOP, a partition), the followers' control loops ran below
  ``LOOP_RATE_SHARE`` x their rate (the slowest agent's median), or the plant's physics ran
  slower than ``1 - DEGRADED_SKIP_SHARE`` x real time over its life (start-up included: a
  plant behind at the start lags the whole mission; a plant restarted by hand: since its
  first report, :class:`PlantHealth`);
* ``stopped: <reason>`` (Ctrl-C, SIGTERM) or ``ok`` -- exit 0.

(Exit 2 stays the bad scenario or option, before anything starts.) The plant's figures
come from its ``plant/stats`` key (gscommon/plant_stats.py), read through the up's
SwarmWatch; the in-flight problems from the followers' telemetry (``Telemetry.vehicle``)
and events (``failsafe``), also read there.
"""

from __future__ import annotations

import dataclasses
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
           "EXIT_SWARM_FAILSAFE", "HELD_SPEED_M_S", "LOOP_RATE_SHARE", "PLANT_CLOCK_SLACK_S",
           "PLANT_RESTART_S", "TRANSIENT_S", "Episode", "FlightLog", "HoldCheck",
           "PlantHealth", "Verdict", "exit_status", "hold_check", "judge", "plant_timing",
           "print_summary", "run_result", "since"]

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


PLANT_CLOCK_SLACK_S = 2.0  # the plant's clock may start before up notes its start time


PLANT_RESTART_S = 0.5  # a report this much younger than the one before: a new plant


class PlantHealth:
    """The plant's newest statistics and the warnings ``up`` relays live from them.

    What ``up`` shows is what the newest believable report says (:attr:`behind`): a forged
    report (decoded and checked by the SwarmWatch, gscommon/plant_stats.py ``implausible``)
    is overwritten by the plant's next one a second later instead of latching a warning for
    the rest of the run. A report whose plant clock is ahead of the plant process' age as
    ``up`` knows it (``plant_age_s``) cannot be the plant's and is dropped (:attr:`dropped`).

    A report whose plant clock is younger than the one before (by more than
    :data:`PLANT_RESTART_S`) comes from a new plant process (restarted by hand): it
    counts in :attr:`restarts`, and the figures (:attr:`latest`, :attr:`behind`) are from
    then on that plant's own since its first report -- a restarted plant starts by
    jumping its physics to the mission clock (its ``skipped`` is the mission time at its
    start), which is a catch-up, not an overload."""

    def __init__(self) -> None:
        self.raw: PlantStats | None = None  # the newest believable report as sent
        self.warnings = 0
        self.dropped = 0
        self.restarts = 0
        self._base: PlantStats | None = None  # a restarted plant's first report
        self._last_seen: PlantStats | None = None

    @property
    def latest(self) -> PlantStats | None:
        """The newest report, judged from the plant's start (a restarted plant's: from its
        first report)."""
        if self.raw is None or self._base is None:
            return self.raw
        return since(self._base, self.raw)

    @property
    def behind(self) -> bool:
        """The newest report says the physics fell behind the wall clock."""
        latest = self.latest
        return latest is not None and latest.overruns > 0

    def update(self, stats: PlantStats | None,
               plant_age_s: float | None = None) -> str | None:
        """Take the newest sample (None: none yet); the warning to relay, if any."""
        if stats is None or stats is self._last_seen:
            return None
        self._last_seen = stats
        if plant_age_s is not None and stats.wall_s > plant_age_s + PLANT_CLOCK_SLACK_S:
            self.dropped += 1
            return None
        old_latest = self.latest
        if self.raw is not None and stats.wall_s < self.raw.wall_s - PLANT_RESTART_S:
            self.restarts += 1
            self._base = stats
            old_latest = None
        old = old_latest.overruns if old_latest is not None else 0
        self.raw = stats
        latest = self.latest
        assert latest is not None
        if not _warn_at(old, latest.overruns):
            return None
        self.warnings += 1
        return (f"the plant's physics fell behind the wall clock ({latest.overruns} times, "
                f"{latest.skipped_s:.3f} s of simulated time skipped so far): the machine is "
                f"overloaded, vehicles lag the mission clock")


def since(base: PlantStats, now: PlantStats) -> PlantStats:
    """The plant's figures between two of its reports (``base`` first): wall time, physics
    steps, real-time factor (simulated / wall), overruns and time skipped in that span."""
    wall = max(0.0, now.wall_s - base.wall_s)
    simulated = now.real_time_factor * now.wall_s - base.real_time_factor * base.wall_s
    return dataclasses.replace(
        now, wall_s=wall, steps=max(0, now.steps - base.steps),
        real_time_factor=simulated / wall if wall > 0 else 1.0,
        overruns=max(0, now.overruns - base.overruns),
        skipped_s=max(0.0, now.skipped_s - base.skipped_s))


def plant_timing(stats: PlantStats | None, restarts: int = 0) -> dict[str, float] | None:
    """``up.json``'s ``plant``: real-time factor, physics time skipped [s], overruns (of
    the plant last started: :class:`PlantHealth`), and how often it was restarted."""
    if stats is None:
        return None
    return {"real_time_factor": stats.real_time_factor, "skipped_s": stats.skipped_s,
            "overruns": stats.overruns, "restarts": restarts}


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
        note = run.get("min_separation_note")
        return f", closest pair - ({note})" if isinstance(note, str) else ""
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


TRANSIENT_S = 1.0  # out of the formation and back within this: a transient, not a finding
MAX_LISTED = 5  # more transients than this are counted, not listed
LOOP_RATE_SHARE = 0.9  # a control loop below this share of its rate is starved (bench_secure)
# below this share the run is degraded; between it and LOOP_RATE_SHARE it is a note: a
# shared 2-core machine running a swarm's processes dips under 90 Hz often (CI at load 6),
# and the flight still tells the controller's performance; at half the rate it does not
LOOP_RATE_DEGRADED = 0.5


@dataclass(frozen=True)
class Episode:
    """One span of a follower in a state: ``what`` from mission time ``t0`` to ``t1`` (None:
    still in it when last seen)."""

    agent: int
    what: str
    t0: float | None
    t1: float | None = None

    @property
    def length_s(self) -> float | None:
        if self.t0 is None or self.t1 is None:
            return None
        return self.t1 - self.t0

    def span(self) -> str:
        if self.t0 is None or self.t1 is None:
            return _at(self.t0)
        return f" t = {self.t0:.2f}-{self.t1:.2f} s"


@dataclass
class FlightLog:
    """What went wrong while the mission ran, from what ``up``'s watch saw (pure; time is
    passed in: ``now_s`` monotonic, ``t`` the mission clock).

    Per follower the first of each: a vehicle failsafe (its telemetry's vehicle state in
    :data:`FAILSAFE_STATES`, or a ``failsafe`` event), leaving the formation (slot state
    ``beaten``/``out``, or holding a slot without a leader path), a hold by the ground
    (``hold``/``land``), a loss (no new telemetry for ``stale_s`` while its process lives), and the
    children that died. Each state is also kept as an :class:`Episode` that ends when the
    telemetry leaves it: the status line shows the states in effect (and those that ended
    as ended), and the verdict judges the end state -- a follower out of the formation and
    back within :data:`TRANSIENT_S` is a transient, a ground hold resumed before the end a
    note (:meth:`notes`). The followers' control loop rates (``Telemetry.loop_hz``) are
    kept per agent: the slowest agent's median below :data:`LOOP_RATE_DEGRADED` x ``rate_hz``
    is a finding, below :data:`LOOP_RATE_SHARE` x ``rate_hz`` a note. A
    dead follower whose telemetry comes back (restarted by hand) is noted in ``revived``.
    Only call :meth:`observe` while the mission runs (the stop holds every vehicle on
    purpose)."""

    n_agents: int
    stale_s: float = 3.0  # as the vehicles' link timeout; the monitor's stale is 2 s
    rate_hz: float = 100.0  # the followers' control rate (the scenario's control.rate_hz)
    failsafes: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    holds: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    # out of the formation: lost its slot (beaten), no vacant slot (out), no leader path
    formation: dict[int, tuple[str, float | None]] = field(default_factory=dict)
    lost: dict[int, tuple[float, float | None]] = field(default_factory=dict)  # -> (s, t)
    deaths: dict[str, tuple[int, float | None]] = field(default_factory=dict)  # -> (rc, t)
    revived: dict[str, float | None] = field(default_factory=dict)  # name -> mission t
    # every episode, per kind ("failsafe", "out", "held"), in the order they began
    episodes: dict[str, list[Episode]] = field(default_factory=dict)
    loop_hz: dict[int, list[float]] = field(default_factory=dict)
    # agent -> (its newest telemetry's t_us, received [now_s], received [mission t])
    _last: dict[int, tuple[int, float, float | None]] = field(default_factory=dict)
    _gone_since: dict[int, tuple[float, float | None]] = field(default_factory=dict)
    _open: dict[tuple[str, int], int] = field(default_factory=dict)  # -> index in episodes
    _dead_tus: dict[int, int | None] = field(default_factory=dict)

    def on_death(self, name: str, rc: int, t: float | None) -> None:
        """A child died (the first death counts; said again at the end, it changes nothing:
        a child restarted by hand stays :attr:`revived`)."""
        self.deaths.setdefault(name, (rc, t))

    def on_revived(self, name: str, t: float | None) -> None:
        """A dead child seen alive again (restarted outside ``up``)."""
        if name in self.deaths:
            self.revived.setdefault(name, t)

    def observe(self, now_s: float, t: float | None, telemetry: Mapping[int, Telemetry],
                events: Sequence[Event] = (), dead: Collection[int] = ()) -> None:
        """The newest telemetry per agent and the events since the last call; ``dead``:
        followers whose process died (a death, not a loss). A dead follower's telemetry
        that moves on after its death is a restart (:attr:`revived`) and is taken again."""
        for ev in events:
            if ev.kind == EventKind.FAILSAFE and 0 < ev.agent <= self.n_agents:
                self.failsafes.setdefault(ev.agent, (str(ev.data.get("what", "failsafe"))[:40],
                                                     t))
        for i in range(1, self.n_agents + 1):
            tel = telemetry.get(i)
            is_dead = i in dead and f"agent{i}" not in self.revived
            if is_dead:
                last = self._last.get(i)
                was = self._dead_tus.setdefault(i, last[0] if last is not None else None)
                if tel is not None and was is not None and tel.t_us != was:
                    self.on_revived(f"agent{i}", t)
                    is_dead = f"agent{i}" not in self.revived
            if tel is not None and not is_dead:
                self._telemetry(i, tel, now_s, t)
            self._check_lost(i, now_s, t, is_dead)

    def _telemetry(self, i: int, tel: Telemetry, now_s: float, t: float | None) -> None:
        last = self._last.get(i)
        if last is None or last[0] != tel.t_us:
            self._last[i] = (tel.t_us, now_s, t)
            if t is not None and tel.loop_hz > 0 and math.isfinite(tel.loop_hz):
                self.loop_hz.setdefault(i, []).append(float(tel.loop_hz))
        state = parse_vehicle(tel.vehicle).state
        failsafe = held = out = None
        if state in FAILSAFE_STATES:
            failsafe = str(state)
            self.failsafes.setdefault(i, (failsafe, t))
        elif state in HELD_STATES:
            held = str(state)
            self.holds.setdefault(i, (held, t))
        elif state is _V.TAKEN_OVER:  # not a failsafe: a ground station or RC took it
            rep = parse_vehicle(tel.vehicle)
            held = (f"taken over by a ground station: mode "
                    f"{px4_mode_name(rep.main_mode, rep.sub_mode)}")
            self.holds.setdefault(i, (held, t))
        if tel.slot_state in ("beaten", "out"):
            out = tel.slot_state
        elif not tel.leader_path and tel.slot_state == "held" and not self.held_now():
            # while the ground holds a follower, a leader path lost is what the hold did (a
            # held agent leaves the others' views), not a second finding
            out = "no_leader_path"
        elif tel.slot_state != "held" and ("out", i) in self._open:
            out = self.episodes["out"][self._open[("out", i)]].what  # re-claiming: still out
        if out is not None:
            self.formation.setdefault(i, (out, t))
        for kind, what in (("failsafe", failsafe), ("held", held), ("out", out)):
            self._episode(kind, i, what, t)

    def _episode(self, kind: str, i: int, what: str | None, t: float | None) -> None:
        key = (kind, i)
        eps = self.episodes.setdefault(kind, [])
        if key in self._open:
            k = self._open[key]
            if what is None:  # the state ended
                del self._open[key]
                eps[k] = dataclasses.replace(eps[k], t1=t)
            return
        if what is not None:
            self._open[key] = len(eps)
            eps.append(Episode(i, what, t))

    def held_now(self) -> list[int]:
        return sorted(i for k, i in self._open if k == "held")

    def now(self, kind: str) -> list[int]:
        """The followers in that state when last seen (``failsafe``, ``out``, ``held``,
        ``lost``)."""
        if kind == "lost":
            return sorted(self._gone_since)
        return sorted(i for k, i in self._open if k == kind)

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
        """What is wrong now, for ``up``'s status line: ``  FAILSAFE 2,3  LOST 4``, and what
        was and ended: ``  (ended: held 1,2; out 4)`` ("" while nothing happened)."""
        ever = {"FAILSAFE": set(self.failsafes), "OUT": set(self.formation),
                "HELD": set(self.holds), "LOST": set(self.lost)}
        now = {"FAILSAFE": set(self.now("failsafe")), "OUT": set(self.now("out")),
               "HELD": set(self.now("held")), "LOST": set(self.now("lost"))}
        cur = "".join(f"  {w} {_ids(sorted(now[w]))}" for w in ever if now[w])
        ended = [(w.lower(), sorted(ever[w] - now[w])) for w in ever if ever[w] - now[w]]
        return cur + (f"  (ended: {'; '.join(f'{w} {_ids(ids)}' for w, ids in ended)})"
                      if ended else "")

    @property
    def swarm_wide(self) -> bool:
        """Every follower's vehicle failed safe (the formation did not fly to the end)."""
        return self.n_agents > 0 and all(i in self.failsafes
                                         for i in range(1, self.n_agents + 1))

    def _ended(self, kind: str) -> list[Episode]:
        return [e for e in self.episodes.get(kind, []) if e.t1 is not None]

    def _transient(self, e: Episode) -> bool:
        n = e.length_s
        return n is not None and n <= TRANSIENT_S

    def loop_rates(self) -> tuple[float, int, float] | None:
        """(median over every agent's samples, the slowest agent, its median) [Hz], or
        None without samples."""
        med = {i: _median(v) for i, v in self.loop_hz.items() if v}
        if not med:
            return None
        worst = min(med, key=lambda i: (med[i], i))
        return _median([x for v in self.loop_hz.values() for x in v]), worst, med[worst]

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
        # out of the formation at the end, or for longer than a transient before it
        form = [e for e in self.episodes.get("out", []) if not self._transient(e)]
        if form:
            out.append("degraded: out of formation: " + "; ".join(
                f"agent {e.agent} {e.what}{e.span()}"
                + (f" ({e.length_s:.2f} s, then back in formation)" if e.t1 is not None
                   else "") for e in sorted(form, key=lambda e: e.agent)))
        held = [e for e in self.episodes.get("held", []) if e.t1 is None]
        if held:
            out.append("degraded: held by the ground: " + "; ".join(
                f"agent {e.agent} {e.what}{_at(e.t0)}"
                for e in sorted(held, key=lambda e: e.agent)))
        if self.lost:
            out.append("degraded: lost agent: " + "; ".join(
                f"agent {i} silent for {s:.1f} s{_at(t).replace(' at', ' from')}"
                for i, (s, t) in sorted(self.lost.items())))
        slow = self._slow_loops(LOOP_RATE_DEGRADED)
        if slow:
            out.append(f"degraded: {slow} and the figures do not show the controller's "
                       f"performance")
        return out

    def _slow_loops(self, share: float) -> str | None:
        """What the followers' loop rates say when the slowest agent's median is below
        ``share`` of the control rate, else None."""
        rates = self.loop_rates()
        if rates is None or rates[2] >= share * self.rate_hz:
            return None
        med, worst, worst_hz = rates
        return (f"the followers' control loops ran below their {self.rate_hz:g} Hz rate "
                f"(median {med:.0f} Hz, slowest agent {worst} at a median {worst_hz:.0f} "
                f"Hz): the machine was overloaded")

    def notes(self) -> list[str]:
        """What happened and ended without degrading the run: transients out of the
        formation, ground holds resumed before the end, children restarted outside up."""
        out: list[str] = []
        tr = [e for e in self._ended("out") if self._transient(e)]
        if len(tr) > MAX_LISTED:  # a resume re-claims every slot: count, name the longest
            e = max(tr, key=lambda e: e.length_s or 0.0)
            out.append(f"transient: {len(tr)} times out of the formation and back within "
                       f"{TRANSIENT_S:g} s (agents {_ids(sorted({x.agent for x in tr}))}; "
                       f"longest: agent {e.agent} {e.what}{_at(e.t0)}, {e.length_s:.2f} s)")
        elif tr:
            out.append("transient: " + "; ".join(
                f"agent {e.agent} {e.what}{_at(e.t0)}, back in formation "
                f"{e.length_s:.2f} s later" for e in tr))
        res = self._ended("held")
        if res:
            out.append("held by the ground, resumed: " + "; ".join(
                f"agent {e.agent} {e.what}{e.span()}" for e in res))
        if self._slow_loops(LOOP_RATE_DEGRADED) is None:
            slow = self._slow_loops(LOOP_RATE_SHARE)
            if slow:
                out.append(f"slow: {slow}, less than {LOOP_RATE_DEGRADED:g} of it would "
                           f"degrade the run")
        if self.revived:
            out.append("restarted outside up: " + "; ".join(
                f"{n} (alive again{_at(t)})" for n, t in sorted(self.revived.items())))
        return out


def _median(xs: Sequence[float]) -> float:
    s = sorted(xs)
    k = len(s) // 2
    return s[k] if len(s) % 2 else 0.5 * (s[k - 1] + s[k])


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
    # what happened and ended without changing the result (FlightLog.notes, ports held by
    # processes up did not start); up.json's "notes"
    notes: tuple[str, ...] = ()


def judge(flown: str, mission_started: bool, log: FlightLog | None = None,
          unclean: Mapping[str, int | None] | None = None,
          still_bound: Sequence[int] = (), plant: dict[str, float] | None = None,
          collision: str | None = None, foreign: Mapping[int, str] | None = None) -> Verdict:
    """The run's verdict from the flight's own result (``ok``, ``stopped: ...``, ``failed:
    ...``), what went wrong in flight, the stop (children that had to be killed or exited
    badly, ports left bound), the plant's timing and the collision line (precedence and
    exit codes: the module docstring). ``foreign``: ports still bound by processes ``up``
    did not start (port -> "pid P: cmdline"), a note, not a failure: up's own children
    are gone."""
    failed: list[str] = [flown] if flown.startswith("failed") else []
    if not mission_started and not failed:
        failed.append("failed: the mission did not run")
    for name, (rc, t) in sorted((log.deaths if log is not None else {}).items()):
        if not (failed and f"{name} died" in flown):  # the start's failure said it already
            again = ", restarted outside up" if log is not None and name in log.revived else ""
            failed.append(f"failed: {name} died (exit {rc}){_at(t)}{again}")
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
    notes = log.notes() if log is not None else []
    if foreign:
        notes.append("ports held by processes up did not start, left running (stop them "
                     "yourself): " + "; ".join(f"{p} ({w})" for p, w in sorted(foreign.items())))
    return Verdict(result, exit_status(result, mission_started), tuple(notes))


def _plant_text(plant: dict[str, float]) -> str:
    restarted = bool(plant.get("restarts"))
    who = "the restarted plant's" if restarted else "the plant's"
    why = (" (a plant started outside up runs without the priority up gives its own)"
           if restarted else "")
    return (f"degraded: {who} physics ran at {plant['real_time_factor']:.2f}x "
            f"real time ({plant['skipped_s']:.1f} s skipped): the machine was "
            f"overloaded{why}, vehicles lagged the mission clock and the figures do not show "
            f"the controller's performance")
