"""``goalswap up``: a whole local swarm in one command.

Starts, each as its own OS process with its own log in ``RUN_DIR/logs/``: the zenoh router,
the plant (every vehicle of the scenario on PX4 SITL ports, with ground truth), the recorder
(``RUN_DIR/recording.mcap``), the virtual leader and one ``goalswap agent`` per follower,
and (unless ``--no-foxglove``) ``goalswap foxglove``, the live 3-D view (docs/foxglove.md).
The leader starts the mission clock when every follower's vehicle is in OFFBOARD. The live
monitor runs in this process (``--headless``: a status line every few seconds instead).
At the end of ``--duration`` seconds of mission time, or on Ctrl-C / SIGTERM, the swarm is
stopped in order — followers first (each commands hold or land and exits), then leader and
recorder, plant, router — every child is reaped (SIGKILL after a deadline) and the ports are
checked free. Then ``RUN_DIR`` gets ``summary.json`` and the figures from the recording
(the same as ``goalswap sim`` writes) and ``up.json`` (processes, exit codes, ports, the
last monitor snapshot). ``--compare-sim`` also runs the protocol simulation from the field's
initial state (``goalswap plot --compare-sim``) and prints the field/sim ratios.

A child that dies while flying is reported at once with its last log lines; the swarm flies
on without it (``--stop-on-death`` ends the run instead). A child restarted by hand (its
telemetry or the plant's statistics come back) is shown alive again and noted; ``up`` stops
only its own children, and names (pid, command line) a process it did not start that holds
one of the swarm's ports at the end instead of calling the port leaked (README, "The
verdict").

Exit status (the same verdict as ``up.json``'s ``result``, :mod:`ground.launch.verdict`):
0 when the mission ran and stopped cleanly (end of ``--duration`` or Ctrl-C) with nothing
wrong in flight; 1 (*failed*) when it could not start, a child died, a child had to be
killed, a port stayed bound, or two vehicles touched (*collision*: the plant's contact
event, seen live or in the recording; ``collision: vehicles i and j at t = T s (D m)``);
3 (*degraded*) when a vehicle failed safe, a follower was held by a ground command or went
silent while its process lived, or the plant's physics fell behind the wall clock (an
overloaded machine: vehicles lag the mission clock, so the run says nothing about the
controller; the plant's statistics on ``plant/stats`` are relayed live as warnings and its
real-time factor is in ``up.json``); 4 after a swarm-wide failsafe (every follower's
vehicle failed safe); 2 for a bad scenario or option. The plan is
:mod:`ground.launch.plan`.

Port choices (written down because PX4 SITL may share the machine): the router listens on
127.0.0.1:7447 if free, else on a free port; vehicles use PX4 SITL's ports (offset 0) with
their GCS links if free, else a free offset (≥ 20000) without GCS links — both printed, so
``goalswap monitor`` / QGroundControl can attach from another terminal.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
from typing import TYPE_CHECKING, Any

from ground.foxglove import DEFAULT_PORT as FOXGLOVE_PORT
from ground.foxglove import PORT_TRIES as FOXGLOVE_TRIES
from ground.launch.plan import DEFAULT_ROUTER_PORT, Plan, UpError, make_plan
from ground.launch.processes import Procs, port_bound, port_owners, raise_priority
from ground.launch.secure_up import (
    another_terminal,
    make_run_profile,
    prepare_security,
    watch_creds,
)
from ground.launch.verdict import (
    FlightLog,
    PlantHealth,
    hold_check,
    judge,
    plant_timing,
    print_summary,
)
from ground.recording.contacts import (
    ContactReport,
    collision_result,
    contacts_from_events,
    contacts_from_summary,
)
from gscommon.errors import GoalswapError, make_output_dir
from gscommon.keys import Keys
from gscommon.kinds import EventKind, VehicleState, parse_vehicle
from gscommon.plant_stats import PlantStats
from gscommon.scenario import Scenario
from gscommon.scenario_checks import range_warning
from gscommon.validate import (
    HOVER_ALTITUDE_M,
    OneLineParser,
    count,
    duration_s,
    key_segment,
    number,
    port_number,
)

if TYPE_CHECKING:
    import zenoh

    from ground.monitor.watch import SwarmWatch

__all__ = ["main"]

PLANT_PRIORITY_BOOST = 10  # nice -10 for the plant when permitted


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="goalswap up",
        description="Start a whole local swarm (router, plant, recorder, leader, one process "
                    "per follower), show the live monitor, stop it cleanly and write "
                    "summary.json and figures into RUN_DIR.")
    ap.add_argument("scenario", help="scenario TOML file")
    ap.add_argument("--no-ga", action="store_true", help="fly without goal assignment")
    ap.add_argument("--no-safety", action="store_true",
                    help="followers fly the paper's command unfiltered: no collision "
                         "avoidance (for comparisons)")
    ap.add_argument("--duration", type=duration_s(allow_inf=True), default=None,
                    help="seconds of mission time, then stop (default: the scenario's "
                         "duration_s; 'inf' = until Ctrl-C)")
    ap.add_argument("--headless", action="store_true",
                    help="no live monitor: a status line every --interval seconds")
    ap.add_argument("--plain", action="store_true",
                    help="monitor without cursor control (for logs and dumb terminals)")
    ap.add_argument("--interval", type=number(0.05, 3600.0, unit="s", what="seconds"),
                    default=1.0, help="monitor refresh [s] (1)")
    ap.add_argument("--out", metavar="RUN_DIR", default=None,
                    help="run directory (default runs/<scenario>-<date>-<time>)")
    ap.add_argument("--swarm", type=key_segment, default=None,
                    help="swarm name, the key prefix gs/<swarm> (default 'default', as the "
                         "other tools assume; swarms on different routers never meet)")
    ap.add_argument("--router-port", type=port_number(), default=None,
                    help=f"router TCP port on 127.0.0.1 (default {DEFAULT_ROUTER_PORT} if free)")
    ap.add_argument("--port-offset", type=count(0, 65535, "a port offset"),
                    default=None,
                    help="vehicle UDP port offset (default 0 = PX4 SITL's ports, if free)")
    ap.add_argument("--no-gcs", action="store_true",
                    help="do not open the vehicles' GCS links (14550 for QGroundControl)")
    ap.add_argument("--no-record", action="store_true",
                    help="no recording (and so no figures at the end)")
    ap.add_argument("--no-figures", action="store_true", help="summary.json only")
    ap.add_argument("--compare-sim", action="store_true",
                    help="after the run, simulate the scenario with the swap protocol "
                         "(goalswap sim --assignment protocol) from the field's initial state "
                         "and print the field/sim ratios of int sum|d|^2 and int V, both "
                         "runs' exchanges and swap-backs (also in summary.json's compare_sim)")
    ap.add_argument("--on-exit", choices=("hold", "land"), default="hold",
                    help="what the followers command their vehicles at the end (hold)")
    ap.add_argument("--hover-altitude-m", type=number(*HOVER_ALTITUDE_M, unit="m"),
                    default=10.0,
                    help="altitude of planar (2-D) scenarios' vehicles (10)")
    ap.add_argument("--stop-on-death", action="store_true",
                    help="end the run when any child process dies (default: fly on)")
    ap.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                    help="one more argument for every follower's command line (repeatable, "
                         "e.g. --agent-arg=--impair=loss=0.3,seed=7; see goalswap agent -h)")
    ap.add_argument("--start-timeout", type=duration_s(3600.0), default=None,
                    help="seconds to wait for every vehicle in OFFBOARD (default 30 + 3 per "
                         "follower)")
    sec = ap.add_mutually_exclusive_group()
    sec.add_argument("--secure", metavar="DIR", default=None,
                     help="fly with this security profile (goalswap secure init); default: "
                          "a new one in RUN_DIR/secure")
    sec.add_argument("--insecure", action="store_true",
                     help="no security: plain tcp, no credentials, no access rules, unsigned "
                          "MAVLink (anyone who reaches the router commands the swarm)")
    ap.add_argument("--no-foxglove", action="store_true",
                    help="do not serve the live Foxglove view (goalswap foxglove)")
    ap.add_argument("--foxglove-port", type=port_number(), default=FOXGLOVE_PORT,
                    help=f"its WebSocket port on 127.0.0.1 (default {FOXGLOVE_PORT}; the next "
                         "free one if taken)")
    ap.add_argument("--listen", metavar="ADDR", default=None,
                    help="address the router listens on (default 127.0.0.1: only this "
                         "machine; 0.0.0.0 for every interface)")
    return ap


class _Stop:
    """SIGINT/SIGTERM -> a flag the loops poll (a second Ctrl-C still stops in order)."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True
        self.reason = self.reason or signal.Signals(signum).name

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _say(msg: str) -> None:
    print(f"goalswap up: {msg}", file=sys.stderr, flush=True)


class Supervisor:
    """Starts the children of a plan, watches them and stops them in order."""

    STOP_ORDER = ("agents", "leader", "recorder", "foxglove", "plant", "router")

    def __init__(self, plan: Plan, foxglove: list[str] | None = None) -> None:
        self.plan = plan
        self.foxglove = foxglove  # goalswap foxglove's arguments (None: not served)
        self.procs = Procs(plan.run_dir / "logs")
        self.deaths: dict[str, int] = {}
        self.started_s: dict[str, float] = {}
        self.plant = PlantHealth()
        self.plant_restarts_at_death: int | None = None  # PlantHealth.restarts then
        self.log: FlightLog | None = None  # the flight's (children seen alive again)

    def dead_now(self) -> list[str]:
        """The children that died and were not seen alive again (restarted by hand)."""
        revived = self.log.revived if self.log is not None else {}
        return sorted(n for n in self.deaths if n not in revived)

    def revived(self) -> list[str]:
        return sorted(self.log.revived) if self.log is not None else []

    @property
    def plant_warnings(self) -> int:
        return self.plant.warnings

    @property
    def plant_behind(self) -> bool:
        return self.plant.behind

    def start_all(self, stop: _Stop) -> None:
        for name, argv in self.plan.commands().items():
            if stop.requested:
                return
            proc = self.procs.start(name, *argv)
            self.started_s[name] = time.monotonic()
            if name == "router":
                self._boost(proc.pid, "router")  # it forwards every sample of the swarm
                self._wait_router(stop)
                if self.foxglove is not None:  # before the others: it sees the whole run
                    self.procs.start("foxglove", *self.foxglove)
            elif name == "plant":
                self._boost(proc.pid, "plant")

    def _boost(self, pid: int, name: str) -> None:
        """The plant stands in for physics: when the machine is short of CPU (Example 2 on
        2 cores) it must not be the one that falls behind the wall clock, or every vehicle
        lags the mission. Raise its priority where the OS allows (root / CAP_SYS_NICE):
        its nice value, and — because every child has its own session and Linux schedules
        sessions as autogroups, across which nice values do not count — its autogroup's.
        Otherwise say so once (its log reports any physics it had to skip). The router the
        same way: it forwards every sample of the swarm, and starved at N = 14 on 2 cores it
        queued them for up to seconds (docs/architecture-notes.md, "Swap commit latency at
        N = 14")."""
        if not raise_priority(pid, PLANT_PRIORITY_BOOST):
            _say(f"could not raise the {name}'s priority (needs CAP_SYS_NICE); on a loaded "
                 + ("machine its physics may fall behind (see logs/plant.log)"
                    if name == "plant" else "machine it may delay every message"))

    def _wait_router(self, stop: _Stop) -> None:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not stop.requested:
            if (rc := self.procs.procs["router"].poll()) is not None:
                raise UpError(f"the router exited with code {rc} at start:\n  "
                              + "\n  ".join(self.procs.tail("router")))
            with socket.socket() as s:
                s.settimeout(0.2)
                if s.connect_ex((self.plan.dial_host, self.plan.router_port)) == 0:
                    return
            time.sleep(0.1)
        if not stop.requested:
            raise UpError(f"the router did not listen on {self.plan.endpoint} within 15 s")

    def check_plant(self, stats: PlantStats | None) -> None:
        """Relay the plant's warnings (physics behind the wall clock) as its statistics
        (``plant/stats``) report them."""
        t0 = self.started_s.get("plant")
        warning = self.plant.update(stats, None if t0 is None else time.monotonic() - t0)
        if warning is not None:
            _say("WARNING " + warning)

    def check_children(self) -> list[str]:
        """Names of children that died since the last call (each reported once)."""
        new = []
        for name, rc in self.procs.dead().items():
            if name not in self.deaths:
                self.deaths[name] = rc
                new.append(name)
                if name == "plant":
                    self.plant_restarts_at_death = self.plant.restarts
                tail = "\n    ".join(self.procs.tail(name))
                _say(f"{name} exited with code {rc}; its last log lines "
                     f"({self.procs.log_dir / (name + '.log')}):\n    {tail}")
        return new

    def stop_all(self) -> dict[str, int | None]:
        codes: dict[str, int | None] = {}
        agents = [n for n in self.procs.procs if n.startswith("agent")]
        # followers need the plant alive to confirm hold/land (bounded 3 s in the agent)
        codes.update(self.procs.stop(timeout_s=8.0, only=agents))
        for group in (["leader", "recorder", "foxglove"], ["plant"], ["router"]):
            codes.update(self.procs.stop(timeout_s=8.0, only=group))
        return codes


LEADER_DEATH_GRACE_S = 3.0  # > the agents' --leader-loss-s (1 s) + telemetry to show it


class _Flight:
    """The two phases of a run as one predicate the monitor loop polls: before the mission
    (children alive? every vehicle ready in time?) and during it (duration, deaths, Ctrl-C).
    A failure ends the loop and is kept in ``failure``."""

    def __init__(self, sup: Supervisor, watch: Any, sc: Scenario, stop: _Stop,
                 duration: float, start_timeout: float, stop_on_death: bool) -> None:
        self.sup, self.watch, self.sc, self.stop = sup, watch, sc, stop
        self.duration, self.stop_on_death = duration, stop_on_death
        self.deadline = time.monotonic() + start_timeout
        self.start_timeout = start_timeout
        self.mission_started = False
        self.failure = ""
        self._leader_dead_at: float | None = None
        self._events_seen = 0
        # what went wrong in flight, for the verdict
        self.log = FlightLog(sc.n_agents, rate_hz=sc.control.rate_hz)
        sup.log = self.log
        self._log_events_seen = 0
        self.leader_death_check = ""  # what hold_check saw after the leader died
        self.offset_s: float | None = None  # wall - mission clock, once the leader runs

    def should_stop(self) -> bool:
        if self.stop.requested:
            return True
        died = self.sup.check_children()
        self.sup.check_plant(self.watch.plant_stats)
        t = self.watch.mission_time_s()
        self._report_contacts()
        self._observe(died, t)
        if not self.mission_started:
            if t >= 0:
                self.mission_started = True
                _say(f"mission clock running; flying for {self.duration:g} s of mission "
                     f"time (Ctrl-C stops)")
            else:
                if died and self.stop_on_death:
                    self.failure = f"{died[0]} died before the mission started (--stop-on-death)"
                else:
                    self.failure = self._start_failure()
                return bool(self.failure)
        if died and self.stop_on_death:
            self.stop.requested, self.stop.reason = True, f"{died[0]} died"
            return True
        if math.isfinite(self.duration) and t >= self.duration:
            self.stop.reason = self.stop.reason or "duration reached"
            return True
        if "leader" in self.sup.deaths:
            return self._after_leader_death(t)
        return False

    def _observe(self, died: list[str], t: float) -> None:
        """Feed the flight log: deaths, and while the mission runs the followers' telemetry
        and failsafe events."""
        mt = t if t >= 0 else None
        for name in died:
            self.log.on_death(name, self.sup.deaths[name], mt)
        was = self.sup.plant_restarts_at_death
        if was is not None and self.sup.plant.restarts > was:  # a new plant reports
            self.log.on_revived("plant", mt)
        if not self.mission_started and t < 0:
            return
        new = self.watch.events[self._log_events_seen:]
        self._log_events_seen = len(self.watch.events)
        dead = {int(n[5:]) for n in self.sup.deaths if n.startswith("agent")}
        self.log.observe(time.monotonic(), mt, self.watch.telemetry, new, dead)

    def _after_leader_death(self, t: float) -> bool:
        """The mission clock died with the leader, so --duration can never be reached: the
        followers' leader-loss failsafe should hold their vehicles after --leader-loss-s.
        Check from their telemetry and the plant's truth that they do (for up to twice the
        grace), say what was seen, then stop the run."""
        now = time.monotonic()
        if self._leader_dead_at is None:
            self._leader_dead_at = now
            _say(f"the leader died at t = {t:.2f} s: checking that the followers hold "
                 f"(leader-loss failsafe) before stopping")
            return False
        waited = now - self._leader_dead_at
        if waited < LEADER_DEATH_GRACE_S:
            return False
        dead = {int(n[5:]) for n in self.sup.deaths if n.startswith("agent")}
        check = hold_check(range(1, self.sc.n_agents + 1), self.watch.telemetry,
                           self.watch.truth, dead)
        if not check.all_held and waited < 2 * LEADER_DEATH_GRACE_S:
            return False
        self.leader_death_check = check.text
        _say(f"the leader died: {check.text} {waited:.1f} s later; stopping")
        self.stop.requested, self.stop.reason = True, "the leader died"
        return True

    def _report_contacts(self) -> None:
        """Say a contact the moment the plant reports it (the run flies on)."""
        ld = self.watch.leader
        if ld is not None and ld.running:
            self.offset_s = (ld.stamp_us - ld.t_us) * 1e-6
        new = self.watch.events[self._events_seen:]
        self._events_seen = len(self.watch.events)
        for c in contacts_from_events(new, self.offset_s):
            when = f" at t = {c.t_s:.2f} s" if c.t_s is not None else ""
            _say(f"WARNING CONTACT: vehicles {c.vehicles[0]} and {c.vehicles[1]} "
                 f"{c.distance_m:.3g} m apart{when} (closer than 2 x vehicle_radius_m)")

    def _start_failure(self) -> str:
        deaths = self.sup.deaths
        core = [n for n in ("router", "plant", "leader", "recorder") if n in deaths]
        if core:
            return f"{', '.join(core)} died before the mission started (see above)"
        agents = [n for n in self.sup.procs.procs if n.startswith("agent")]
        if agents and all(n in deaths for n in agents):
            return "every follower died before the mission started (see above)"
        if time.monotonic() <= self.deadline:
            return ""
        tels = self.watch.telemetry
        missing = [i for i in range(1, self.sc.n_agents + 1)
                   if i not in tels or not parse_vehicle(tels[i].vehicle).in_offboard]
        tails = "\n".join(f"  agent{i}: " + " | ".join(self.sup.procs.tail(f"agent{i}", 2))
                          for i in missing[:5])
        grounded = [i for i in missing
                    if parse_vehicle(tels[i].vehicle).state is VehicleState.GROUND_HOLD]
        held = (f" ({grounded} held on the ground by a ground command before take-off: "
                "`goalswap command resume` lets them start)" if grounded else "")
        return (f"the mission did not start within {self.start_timeout:.0f} s: followers "
                f"{missing} not ready{held}\n{tails}")


def _status_line(watch: Any, sc: Scenario, sup: Supervisor) -> str:
    watch.drain()
    t = watch.mission_time_s()
    tels = watch.telemetry
    swaps = len({e.data.get("txn") for e in watch.events if e.kind == EventKind.SWAP})
    v = sum(x.v_i for x in tels.values()) if tels else float("nan")
    hz = [x.loop_hz for x in tels.values()]
    rate = f"{min(hz):.0f}-{max(hz):.0f} Hz" if hz else "-"
    clock = f"t={t:6.2f} s" if t >= 0 else "waiting for OFFBOARD"
    dead = f", dead: {','.join(sup.dead_now())}" if sup.dead_now() else ""
    if sup.revived():
        dead += f", restarted outside up: {','.join(sup.revived())}"
    behind = "  PLANT BEHIND" if sup.plant_behind else ""  # what its newest report says
    return (f"{clock}  agents {len(tels)}/{sc.n_agents}  loop {rate}  V={v:.4g}  "
            f"swaps {swaps}{dead}{behind}")


def _procs_line(sup: Supervisor, duration: float) -> str:
    total = len(sup.procs.procs)
    dead = sup.dead_now()
    end = f"stops at t = {duration:g} s" if math.isfinite(duration) else "Ctrl-C stops"
    latest = sup.plant.latest
    behind = (f"; PLANT BEHIND THE WALL CLOCK ({latest.overruns} overruns, "
              f"{latest.skipped_s:.3f} s skipped)" if latest is not None and sup.plant_behind
              else "")
    return (f"processes {total - len(dead)}/{total} running"
            + (f" (dead: {', '.join(dead)})" if dead else "")
            + (f" (restarted outside up: {', '.join(sup.revived())})" if sup.revived() else "")
            + f"; {end}{behind}; logs in "
            f"{sup.procs.log_dir}")


def _run_headless(stop_cb: Callable[[], bool], line: Callable[[], str],
                  interval_s: float) -> None:
    next_print = 0.0
    while not stop_cb():
        now = time.monotonic()
        if now >= next_print:
            print(line(), flush=True)
            next_print = now + max(interval_s, 0.5)
        time.sleep(0.1)


def _post_process(plan: Plan, no_figures: bool, compare_sim: bool = False,
                  ) -> dict[str, Any] | None:
    rec = plan.run_dir / "recording.mcap"
    if not plan.record:
        return None
    if not rec.exists():
        _say(f"no recording at {rec}: see {plan.run_dir / 'logs' / 'recorder.log'}")
        return None
    from ground.recording.plot import plot_recording  # matplotlib only when needed

    try:
        return plot_recording(rec, plan.run_dir, scenario_path=plan.scenario_path,
                              compare_sim=compare_sim, figures=not no_figures)
    except GoalswapError as exc:
        _say(f"could not turn {rec} into figures: {exc}")
        return None
    except Exception:  # a bug in post-processing must not hide that the flight happened
        _say(f"post-processing {rec} failed (the recording is kept; retry with goalswap "
             f"plot {plan.run_dir}):\n{traceback.format_exc()}")
        return None


@dataclass
class _Flown:
    """What the flight leaves for the verdict."""

    result: str = "ok"  # or "stopped: <reason>", "failed: <why>"
    mission_started: bool = False
    codes: dict[str, int | None] = field(default_factory=dict)  # child -> exit code
    swaps: int = 0  # swap transactions seen live
    contacts: list[ContactReport] = field(default_factory=list)  # seen live
    last_snapshot: dict[str, Any] | None = None  # the monitor's
    plant: PlantStats | None = None  # the plant's last statistics
    log: FlightLog | None = None  # what went wrong in flight
    leader_death_check: str = ""  # what was seen of the followers after the leader died


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    prepare_security(args)
    plan = make_plan(args)
    sc = plan.sc
    duration = sc.duration_s if args.duration is None else args.duration
    start_timeout = (args.start_timeout if args.start_timeout is not None
                     else 30.0 + 3.0 * sc.n_agents)
    make_output_dir(plan.run_dir)
    make_run_profile(plan, args)
    _announce(plan, args)
    sup = Supervisor(plan, None if args.no_foxglove else _foxglove(plan, args.foxglove_port))
    flown = _fly(plan, args, sup, duration, start_timeout)
    return _conclude(plan, args, sup, duration, flown)


def _announce(plan: Plan, args: argparse.Namespace) -> None:
    sc = plan.sc
    _say(f"{sc.name}: {sc.n_agents} followers, swarm {plan.swarm!r}, router {plan.endpoint}, "
         f"vehicle ports offset {plan.udp_offset}, run dir {plan.run_dir}")
    for line in another_terminal(plan):
        _say(line)
    note = plan.policy_note()
    if note:
        _say(note)
    if (far := range_warning(sc)) is not None:  # the plant starts the vehicles on this draw
        _say("WARNING " + far)
    if not plan.gcs and not args.no_gcs:
        _say(f"PX4 SITL's ports are in use (a SITL or another swarm?): vehicles on port offset "
             f"{plan.udp_offset}, without GCS links")


def _foxglove(plan: Plan, port: int) -> list[str]:
    """``goalswap foxglove``'s arguments, on ``port`` or the next free one (said here; the
    child moves on too if it lost a race for it)."""
    got = next((p for p in range(port, min(port + FOXGLOVE_TRIES, 65536))
                if not port_bound(p)), port)
    taken = f" (port {port} is taken)" if got != port else ""
    _say(f"Foxglove: ws://127.0.0.1:{got}{taken} (Foxglove: Open connection -> Foxglove "
         "WebSocket; one-click layout docs/foxglove-layout.json)")
    return ["foxglove", "--swarm", plan.swarm, "--zenoh", plan.endpoint, "--scenario",
            plan.scenario_path, "--port", str(got), *plan.secure_args()]


def _fly(plan: Plan, args: argparse.Namespace, sup: Supervisor, duration: float,
         start_timeout: float) -> _Flown:
    """Start the swarm, watch it until the flight ends and stop it in order, whatever
    happened (a failure becomes the result)."""
    out = _Flown()
    session: zenoh.Session | None = None
    watch: SwarmWatch | None = None
    flight: _Flight | None = None
    with _Stop() as stop:
        try:
            sup.start_all(stop)
            from agent.runtime.zsession import open_session
            from ground.monitor.watch import SwarmWatch

            session = open_session("client", [plan.endpoint], creds=watch_creds(plan))
            keys = Keys(plan.swarm)
            watch = SwarmWatch(session, keys)
            flight = _Flight(sup, watch, plan.sc, stop, duration, start_timeout,
                             args.stop_on_death)
            out.log = flight.log
            out.last_snapshot = _watch_flight(args, flight, session, keys, duration)
            out.mission_started = flight.mission_started
            out.leader_death_check = flight.leader_death_check
            if flight.failure:
                raise UpError(flight.failure)
            if stop.reason and stop.reason != "duration reached":
                out.result = f"stopped: {stop.reason}"
        except GoalswapError as exc:  # UpError, or e.g. no zenoh session to our own router
            out.result = "failed: " + str(exc).splitlines()[0]
            _say(str(exc))
        except Exception:  # a bug (monitor, watch): still stop, reap and write up.json
            out.result = "failed: internal error (traceback above)"
            _say("internal error:\n" + traceback.format_exc())
        finally:
            _stop_swarm(plan, sup, watch, flight, out)
            if session is not None:
                session.close()
    return out


def _watch_flight(args: argparse.Namespace, flight: _Flight, session: zenoh.Session,
                  keys: Keys, duration: float) -> dict[str, Any] | None:
    """The live monitor (or, ``--headless``, status lines) until the flight ends; the
    monitor's last snapshot."""
    sc, sup = flight.sc, flight.sup
    if args.headless:
        _run_headless(flight.should_stop,
                      lambda: _status_line(flight.watch, sc, sup) + flight.log.flags(),
                      args.interval)
        return None
    from ground.monitor.cli import run_monitor

    # from the start: the user sees the followers join and arm, and the monitor sees the
    # first exchanges (they come within the first second)
    return run_monitor(session, keys, sc, stop=flight.should_stop,
                       plain=args.plain or not sys.stdout.isatty(), interval_s=args.interval,
                       status_line=lambda: _procs_line(sup, duration),
                       insecure_endpoint=(sup.plan.listen_endpoint
                                          if sup.plan.secure_dir is None else None))


def _stop_swarm(plan: Plan, sup: Supervisor, watch: SwarmWatch | None,
                flight: _Flight | None, out: _Flown) -> None:
    """Stop every child in order; keep what the watch saw last."""
    if watch is not None:
        watch.drain()
    _say("stopping: followers (" + plan.on_exit + "), leader, recorder, plant, router")
    out.codes = sup.stop_all()
    if watch is None:
        return
    out.swaps = len({e.data.get("txn") for e in watch.events if e.kind == EventKind.SWAP})
    watch.drain()  # the plant's last events and statistics
    out.contacts = contacts_from_events(watch.events,
                                        flight.offset_s if flight is not None else None)
    sup.check_plant(watch.plant_stats)
    out.plant = sup.plant.latest  # the newest report up believed (PlantHealth)
    watch.close()


def _conclude(plan: Plan, args: argparse.Namespace, sup: Supervisor, duration: float,
              flown: _Flown) -> int:
    """Check that every child is gone and every port free, turn the recording into
    summary.json and figures, judge the run (ground/launch/verdict.py), write up.json; the
    exit status."""
    time.sleep(0.2)
    bound = [(p, udp) for p, udp in plan.ports() if port_bound(p, udp)]
    # every child of up's is reaped by now: a port still bound by a live process up did
    # not start (a child restarted by hand, another program) is that process', named
    # and left running; one whose holder cannot be seen is counted as up's own leak
    ours = {p.pid for p in sup.procs.procs.values()}
    others = {port: o for port, o in port_owners(bound).items() if o[0] not in ours}
    foreign = {port: f"pid {pid}: {cmd[:120]}" for port, (pid, cmd) in others.items()}
    still_bound = [p for p, _ in bound if p not in foreign]
    unclean = {n: c for n, c in flown.codes.items() if c not in (0, -signal.SIGTERM)
               and n not in sup.deaths}
    _say("every child reaped; " + ("ports released" if not still_bound else
                                   f"ports still bound: {still_bound}"))
    for pid, ports in _by_pid(others).items():
        _say(f"WARNING ports {ports} are held by a process up did not start, left running "
             f"({foreign[ports[0]]}); stop it with: kill {pid}")
    if unclean:
        _say(f"children that did not exit cleanly (None = killed): {unclean}")
    summary = (_post_process(plan, args.no_figures, args.compare_sim)
               if flown.mission_started else None)
    plant = plant_timing(flown.plant, sup.plant.restarts)
    # the recording's mission times are the better ones (median clock offset); the live
    # events cover a run without a recording
    contacts = contacts_from_summary(summary) or flown.contacts
    log = flown.log if flown.log is not None else FlightLog(plan.sc.n_agents)
    for name, rc in sup.deaths.items():
        log.on_death(name, rc, None)  # seen only at the start (no flight log then)
    verdict = judge(flown.result, flown.mission_started, log, unclean, still_bound, plant,
                    collision_result(contacts), foreign)
    result = verdict.result
    meta = {
        "schema": "goalswap.up/1", "scenario": plan.scenario_path, "swarm": plan.swarm,
        "router": plan.endpoint, "udp_offset": plan.udp_offset, "result": result,
        "secure": str(plan.secure_dir) if plan.secure_dir is not None else None,
        "duration_s": duration if math.isfinite(duration) else None,
        "exit_code": verdict.exit_code,
        "mission_started": flown.mission_started, "exit_codes": flown.codes,
        "died": sup.deaths, "restarted_outside_up": log.revived,
        "ports_still_bound": still_bound, "ports_held_by_others": foreign,
        "swap_events": flown.swaps, "notes": list(verdict.notes),
        "processes": {n: argv for n, argv in plan.commands().items()},
        "pids": {n: p.pid for n, p in sup.procs.procs.items()},
        "plant": plant, "plant_warnings": sup.plant_warnings,
        "loop_hz": _loop_rates(log),
        "contacts": [dataclasses.asdict(c) for c in contacts],
        "leader_death_check": flown.leader_death_check or None,
        "last_snapshot": flown.last_snapshot,
    }
    (plan.run_dir / "up.json").write_text(json.dumps(meta, indent=1, default=str))
    if summary is not None:
        print_summary(summary)
    for note in verdict.notes:
        _say(f"note: {note}")
    _say(f"run directory: {plan.run_dir} ({result})")
    return verdict.exit_code


def _by_pid(owners: dict[int, tuple[int, str]]) -> dict[int, list[int]]:
    """pid -> the ports it holds."""
    out: dict[int, list[int]] = {}
    for port, (pid, _) in sorted(owners.items()):
        out.setdefault(pid, []).append(port)
    return out


def _loop_rates(log: FlightLog) -> dict[str, Any] | None:
    """``up.json``'s ``loop_hz``: the followers' control loop rates over the mission."""
    rates = log.loop_rates()
    if rates is None:
        return None
    return {"rate_hz": log.rate_hz, "median_hz": rates[0], "slowest_agent": rates[1],
            "slowest_median_hz": rates[2]}
