"""``goalswap up``: a whole local swarm in one command.

Starts, each as its own OS process with its own log in ``RUN_DIR/logs/``: the zenoh router,
the plant (every vehicle of the scenario on PX4 SITL ports, with ground truth), the recorder
(``RUN_DIR/recording.mcap``), the virtual leader and one ``goalswap agent`` per follower.
The leader starts the mission clock when every follower's vehicle is in OFFBOARD. The live
monitor runs in this process (``--headless``: a status line every few seconds instead).
At the end of ``--duration`` seconds of mission time, or on Ctrl-C / SIGTERM, the swarm is
stopped in order — followers first (each commands hold or land and exits), then leader and
recorder, plant, router — every child is reaped (SIGKILL after a deadline) and the ports are
checked free. Then ``RUN_DIR`` gets ``summary.json`` and the figures from the recording
(the same as ``goalswap sim`` writes) and ``up.json`` (processes, exit codes, ports, the
last monitor snapshot).

A child that dies while flying is reported at once with its last log lines; the swarm flies
on without it (``--stop-on-death`` ends the run instead).

Exit status: 0 when the mission ran and stopped cleanly (end of ``--duration`` or Ctrl-C),
1 when it could not start, a child died, a child had to be killed, a port stayed bound,
two vehicles touched (*collision*: the plant's contact event, seen live or in the
recording; ``collision: vehicles i and j at t = T s (D m)``), or the run was *degraded* —
the plant's physics fell behind the wall clock (an overloaded machine: vehicles lag the
mission clock, so the run says nothing about the controller; the plant's warnings are
relayed live and its real-time factor is in ``up.json``), 2 for a bad scenario or option.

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
import os
import re
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from ground.launch.agent_command import agent_command
from ground.launch.processes import (
    Procs,
    free_tcp_port,
    free_udp_offset,
    port_bound,
    udp_range_free,
)
from ground.recording.contacts import (
    ContactReport,
    collision_result,
    contacts_from_events,
    contacts_from_summary,
)
from gscommon.errors import GoalswapError, make_output_dir
from gscommon.keys import Keys
from gscommon.scenario import Scenario, load_scenario

__all__ = ["main"]

DEFAULT_ROUTER_PORT = 7447
_RTF = re.compile(r"real-time factor ([0-9.]+)\), \d+ overruns, ([0-9.]+) s skipped")
# a run whose plant's physics ran slower than (1 - this) x real time over its life (start-up
# included: a plant behind at the start lags the whole mission) is reported as degraded
DEGRADED_SKIP_SHARE = 0.02
PLANT_PRIORITY_BOOST = 10  # nice -10 for the plant when permitted


class UpError(GoalswapError):
    """The swarm could not be started (a port, a process, a timeout)."""


@dataclass
class Plan:
    """Everything ``up`` decides before starting a process (kept pure for tests)."""

    scenario_path: str
    sc: Scenario
    run_dir: Path
    swarm: str
    router_port: int
    udp_offset: int
    gcs: bool
    no_ga: bool
    record: bool
    on_exit: str
    hover_altitude_m: float
    extra_agent_args: list[str] = field(default_factory=list)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.router_port}"

    def commands(self) -> dict[str, list[str]]:
        """Process name -> ``goalswap`` arguments, in start order."""
        ep, s, sw = self.endpoint, self.scenario_path, self.swarm
        cmds: dict[str, list[str]] = {"router": ["router", "--listen", ep]}
        plant = ["plant", s, "--port-offset", str(self.udp_offset), "--truth", sw,
                 "--zenoh-connect", ep]
        if not self.gcs:
            plant.append("--no-gcs")
        if self.sc.dim == 2:
            plant += ["--hover-altitude-m", f"{self.hover_altitude_m:g}"]
        cmds["plant"] = plant
        if self.record:
            cmds["recorder"] = ["record", "--out", str(self.run_dir / "recording.mcap"),
                                "--swarm", sw, "--zenoh", ep, "--scenario", s]
        cmds["leader"] = ["leader", s, "--swarm", sw, "--zenoh", ep]
        for i in range(1, self.sc.n_agents + 1):
            cmds[f"agent{i}"] = agent_command(
                s, i, sw, ep, f"udpin:127.0.0.1:{14540 + self.udp_offset + i - 1}",
                on_exit=self.on_exit, no_ga=self.no_ga, extra=self.extra_agent_args)
        return cmds

    def ports(self) -> list[tuple[int, bool]]:
        """(port, udp) pairs this swarm binds on 127.0.0.1."""
        out = [(self.router_port, False)]
        n, o = self.sc.n_agents, self.udp_offset
        out += [(14540 + o + i, True) for i in range(n)]
        out += [(14580 + o + i, True) for i in range(n)]
        if self.gcs:
            out += [(18570 + o + i, True) for i in range(n)]
        return out


def make_plan(args: argparse.Namespace) -> Plan:
    sc = load_scenario(args.scenario)
    if args.duration is not None and not args.duration > 0:
        raise UpError(f"--duration: expected a positive number of seconds (or inf), found "
                      f"{args.duration}")
    if args.router_port is not None:
        if not 1 <= args.router_port <= 65535:
            raise UpError(f"--router-port: expected a TCP port 1..65535, found "
                          f"{args.router_port}")
        if port_bound(args.router_port):
            raise UpError(f"--router-port {args.router_port}: 127.0.0.1:{args.router_port} is "
                          f"in use (another router or swarm?); pick another or omit the flag")
        router_port = args.router_port
    else:
        router_port = (DEFAULT_ROUTER_PORT if not port_bound(DEFAULT_ROUTER_PORT)
                       else free_tcp_port())
    n = sc.n_agents
    if args.port_offset is not None:
        if not 0 <= args.port_offset <= 65535 - 18570 - n:
            raise UpError(f"--port-offset: expected 0..{65535 - 18570 - n} for {n} vehicles, "
                          f"found {args.port_offset}")
        if not udp_range_free(args.port_offset, n, gcs=not args.no_gcs):
            raise UpError(f"--port-offset {args.port_offset}: some of the UDP ports "
                          f"14540/14580/18570+{args.port_offset}+i (i < {n}) are in use "
                          f"(a PX4 SITL or another swarm?); pick another offset or omit it")
        offset, gcs = args.port_offset, not args.no_gcs
    elif not args.no_gcs and udp_range_free(0, n, gcs=True):
        offset, gcs = 0, True
    else:
        offset, gcs = free_udp_offset(n, gcs=False), False
    swarm = args.swarm or "default"  # what monitor/command/record default to
    run_dir = Path(args.out) if args.out else Path("runs") / time.strftime(
        f"{sc.name}-%Y%m%d-%H%M%S")
    return Plan(args.scenario, sc, run_dir, swarm, router_port, offset, gcs, args.no_ga,
                not args.no_record, args.on_exit, args.hover_altitude_m,
                ["--no-safety"] if getattr(args, "no_safety", False) else [])


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="goalswap up",
        description="Start a whole local swarm (router, plant, recorder, leader, one process "
                    "per follower), show the live monitor, stop it cleanly and write "
                    "summary.json and figures into RUN_DIR.")
    ap.add_argument("scenario", help="scenario TOML file")
    ap.add_argument("--no-ga", action="store_true", help="fly without goal assignment")
    ap.add_argument("--no-safety", action="store_true",
                    help="followers fly the paper's command unfiltered: no collision "
                         "avoidance (for comparisons)")
    ap.add_argument("--duration", type=float, default=None,
                    help="seconds of mission time, then stop (default: the scenario's "
                         "duration_s; 'inf' = until Ctrl-C)")
    ap.add_argument("--headless", action="store_true",
                    help="no live monitor: a status line every --interval seconds")
    ap.add_argument("--plain", action="store_true",
                    help="monitor without cursor control (for logs and dumb terminals)")
    ap.add_argument("--interval", type=float, default=1.0, help="monitor refresh [s] (1)")
    ap.add_argument("--out", metavar="RUN_DIR", default=None,
                    help="run directory (default runs/<scenario>-<date>-<time>)")
    ap.add_argument("--swarm", default=None,
                    help="swarm name, the key prefix gs/<swarm> (default 'default', as the "
                         "other tools assume; swarms on different routers never meet)")
    ap.add_argument("--router-port", type=int, default=None,
                    help=f"router TCP port on 127.0.0.1 (default {DEFAULT_ROUTER_PORT} if free)")
    ap.add_argument("--port-offset", type=int, default=None,
                    help="vehicle UDP port offset (default 0 = PX4 SITL's ports, if free)")
    ap.add_argument("--no-gcs", action="store_true",
                    help="do not open the vehicles' GCS links (14550 for QGroundControl)")
    ap.add_argument("--no-record", action="store_true",
                    help="no recording (and so no figures at the end)")
    ap.add_argument("--no-figures", action="store_true", help="summary.json only")
    ap.add_argument("--on-exit", choices=("hold", "land"), default="hold",
                    help="what the followers command their vehicles at the end (hold)")
    ap.add_argument("--hover-altitude-m", type=float, default=10.0,
                    help="altitude of planar (2-D) scenarios' vehicles (10)")
    ap.add_argument("--stop-on-death", action="store_true",
                    help="end the run when any child process dies (default: fly on)")
    ap.add_argument("--start-timeout", type=float, default=None,
                    help="seconds to wait for every vehicle in OFFBOARD (default 30 + 3 per "
                         "follower)")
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

    STOP_ORDER = ("agents", "leader", "recorder", "plant", "router")

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.procs = Procs(plan.run_dir / "logs")
        self.deaths: dict[str, int] = {}
        self.started_s: dict[str, float] = {}
        self._plant_log_pos = 0
        self.plant_warnings = 0

    def start_all(self, stop: _Stop) -> None:
        for name, argv in self.plan.commands().items():
            if stop.requested:
                return
            proc = self.procs.start(name, *argv)
            self.started_s[name] = time.monotonic()
            if name == "router":
                self._wait_router(stop)
            elif name == "plant":
                self._boost(proc.pid)

    def _boost(self, pid: int) -> None:
        """The plant stands in for physics: when the machine is short of CPU (Example 2 on
        2 cores) it must not be the one that falls behind the wall clock, or every vehicle
        lags the mission. Raise its priority where the OS allows (root / CAP_SYS_NICE):
        its nice value, and — because every child has its own session and Linux schedules
        sessions as autogroups, across which nice values do not count — its autogroup's.
        Otherwise say so once (its log reports any physics it had to skip)."""
        done = False
        try:
            os.setpriority(os.PRIO_PROCESS, pid, -PLANT_PRIORITY_BOOST)
            done = True
        except OSError:
            pass
        autogroup = Path(f"/proc/{pid}/autogroup")
        if autogroup.exists():
            try:
                autogroup.write_text(f"{-PLANT_PRIORITY_BOOST}\n")
            except OSError:
                done = False
        if not done:
            _say("could not raise the plant's priority (needs CAP_SYS_NICE); on a loaded "
                 "machine its physics may fall behind (see logs/plant.log)")

    def _wait_router(self, stop: _Stop) -> None:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not stop.requested:
            if (rc := self.procs.procs["router"].poll()) is not None:
                raise UpError(f"the router exited with code {rc} at start:\n  "
                              + "\n  ".join(self.procs.tail("router")))
            with socket.socket() as s:
                s.settimeout(0.2)
                if s.connect_ex(("127.0.0.1", self.plan.router_port)) == 0:
                    return
            time.sleep(0.1)
        if not stop.requested:
            raise UpError(f"the router did not listen on {self.plan.endpoint} within 15 s")

    def check_plant(self) -> None:
        """Relay the plant's warnings (physics behind the wall clock) as they happen."""
        path = self.procs.log_dir / "plant.log"
        try:
            with open(path, "rb") as f:
                f.seek(self._plant_log_pos)
                chunk = f.read()
        except OSError:
            return
        self._plant_log_pos += len(chunk)
        for line in chunk.decode(errors="replace").splitlines():
            if "fell behind" in line:
                self.plant_warnings += 1
                _say("WARNING " + line.split("plant: ", 1)[-1])

    def plant_timing(self) -> dict[str, float] | None:
        """The plant's exit report: real-time factor and physics time skipped."""
        m = None
        for line in self.procs.tail("plant", 40):
            m = _RTF.search(line) or m
        if m is None:
            return None
        return {"real_time_factor": float(m.group(1)), "skipped_s": float(m.group(2))}

    def check_children(self) -> list[str]:
        """Names of children that died since the last call (each reported once)."""
        new = []
        for name, rc in self.procs.dead().items():
            if name not in self.deaths:
                self.deaths[name] = rc
                new.append(name)
                tail = "\n    ".join(self.procs.tail(name))
                _say(f"{name} exited with code {rc}; its last log lines "
                     f"({self.procs.log_dir / (name + '.log')}):\n    {tail}")
        return new

    def stop_all(self) -> dict[str, int | None]:
        codes: dict[str, int | None] = {}
        agents = [n for n in self.procs.procs if n.startswith("agent")]
        # followers need the plant alive to confirm hold/land (bounded 3 s in the agent)
        codes.update(self.procs.stop(timeout_s=8.0, only=agents))
        for group in (["leader", "recorder"], ["plant"], ["router"]):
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
        self.offset_s: float | None = None  # wall - mission clock, once the leader runs

    def should_stop(self) -> bool:
        if self.stop.requested:
            return True
        died = self.sup.check_children()
        self.sup.check_plant()
        t = self.watch.mission_time_s()
        self._report_contacts()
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
            # the mission clock died with it, so --duration can never be reached: the
            # followers' leader-loss failsafe holds their vehicles after --leader-loss-s;
            # let the monitor and the recording show that, then stop the run
            now = time.monotonic()
            if self._leader_dead_at is None:
                self._leader_dead_at = now
                _say(f"the leader died at t = {t:.2f} s: the followers hold (leader-loss "
                     f"failsafe); stopping in {LEADER_DEATH_GRACE_S:g} s")
            elif now - self._leader_dead_at >= LEADER_DEATH_GRACE_S:
                self.stop.requested, self.stop.reason = True, "the leader died"
                return True
        return False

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
                   if i not in tels or not tels[i].vehicle.startswith("offboard")]
        tails = "\n".join(f"  agent{i}: " + " | ".join(self.sup.procs.tail(f"agent{i}", 2))
                          for i in missing[:5])
        return (f"the mission did not start within {self.start_timeout:.0f} s: followers "
                f"{missing} not ready\n{tails}")


def _status_line(watch: Any, sc: Scenario, sup: Supervisor) -> str:
    watch.drain()
    t = watch.mission_time_s()
    tels = watch.telemetry
    swaps = len({e.data.get("txn") for e in watch.events if e.kind == "swap"})
    v = sum(x.v_i for x in tels.values()) if tels else float("nan")
    hz = [x.loop_hz for x in tels.values()]
    rate = f"{min(hz):.0f}-{max(hz):.0f} Hz" if hz else "-"
    clock = f"t={t:6.2f} s" if t >= 0 else "waiting for OFFBOARD"
    dead = f", dead: {','.join(sorted(sup.deaths))}" if sup.deaths else ""
    behind = "  PLANT BEHIND" if sup.plant_warnings else ""
    return (f"{clock}  agents {len(tels)}/{sc.n_agents}  loop {rate}  V={v:.4g}  "
            f"swaps {swaps}{dead}{behind}")


def _procs_line(sup: Supervisor, duration: float) -> str:
    total = len(sup.procs.procs)
    dead = sorted(sup.deaths)
    end = f"stops at t = {duration:g} s" if math.isfinite(duration) else "Ctrl-C stops"
    behind = (f"; PLANT BEHIND THE WALL CLOCK ({sup.plant_warnings} warnings)"
              if sup.plant_warnings else "")
    return (f"processes {total - len(dead)}/{total} running"
            + (f" (dead: {', '.join(dead)})" if dead else "") + f"; {end}{behind}; logs in "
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


def _post_process(plan: Plan, no_figures: bool) -> dict[str, Any] | None:
    rec = plan.run_dir / "recording.mcap"
    if not plan.record:
        return None
    if not rec.exists():
        _say(f"no recording at {rec}: see {plan.run_dir / 'logs' / 'recorder.log'}")
        return None
    from ground.recording.plot import plot_recording  # matplotlib only when needed

    try:
        return plot_recording(rec, plan.run_dir, scenario_path=plan.scenario_path,
                              figures=not no_figures)
    except GoalswapError as exc:
        _say(f"could not turn {rec} into figures: {exc}")
        return None
    except Exception:  # a bug in post-processing must not hide that the flight happened
        _say(f"post-processing {rec} failed (the recording is kept; retry with goalswap "
             f"plot {plan.run_dir}):\n{traceback.format_exc()}")
        return None


def main(argv: list[str] | None = None) -> int:  # noqa: C901, PLR0915 - being split (issue 9)
    args = _parser().parse_args(argv)
    plan = make_plan(args)
    sc = plan.sc
    duration = sc.duration_s if args.duration is None else args.duration
    start_timeout = (args.start_timeout if args.start_timeout is not None
                     else 30.0 + 3.0 * sc.n_agents)
    make_output_dir(plan.run_dir)
    _say(f"{sc.name}: {sc.n_agents} followers, swarm {plan.swarm!r}, router {plan.endpoint}, "
         f"vehicle ports offset {plan.udp_offset}, run dir {plan.run_dir}")
    _say(f"from another terminal: goalswap monitor --zenoh {plan.endpoint} --swarm "
         f"{plan.swarm} --scenario {plan.scenario_path}")
    if not plan.gcs and not args.no_gcs:
        _say(f"PX4 SITL's ports are in use (a SITL or another swarm?): vehicles on port offset "
             f"{plan.udp_offset}, without GCS links")
    sup = Supervisor(plan)
    session = watch = None
    flight: _Flight | None = None
    live_contacts: list[ContactReport] = []
    result = "ok"
    last_snapshot: dict[str, Any] | None = None
    mission_started = False
    with _Stop() as stop:
        try:
            sup.start_all(stop)
            from agent.runtime.zsession import open_session
            from ground.monitor.watch import SwarmWatch

            session = open_session("client", [plan.endpoint])
            keys = Keys(plan.swarm)
            watch = SwarmWatch(session, keys)
            flight = _Flight(sup, watch, sc, stop, duration, start_timeout,
                             args.stop_on_death)
            if args.headless:
                _run_headless(flight.should_stop, lambda: _status_line(watch, sc, sup),
                              args.interval)
            else:
                from ground.monitor.cli import run_monitor

                # from the start: the user sees the followers join and arm, and the monitor
                # sees the first exchanges (they come within the first second)
                last_snapshot = run_monitor(session, keys, sc, stop=flight.should_stop,
                                            plain=args.plain or not sys.stdout.isatty(),
                                            interval_s=args.interval,
                                            status_line=lambda: _procs_line(sup, duration))
            mission_started = flight.mission_started
            if flight.failure:
                raise UpError(flight.failure)
            if stop.reason and stop.reason != "duration reached":
                result = f"stopped: {stop.reason}"
        except GoalswapError as exc:  # UpError, or e.g. no zenoh session to our own router
            result = "failed: " + str(exc).splitlines()[0]
            _say(str(exc))
        except Exception:  # a bug (monitor, watch): still stop, reap and write up.json
            result = "failed: internal error (traceback above)"
            _say("internal error:\n" + traceback.format_exc())
        finally:
            if watch is not None:
                watch.drain()
            _say("stopping: followers (" + plan.on_exit + "), leader, recorder, plant, router")
            codes = sup.stop_all()
            swaps = ({e.data.get("txn") for e in watch.events if e.kind == "swap"}
                     if watch is not None else set())
            if watch is not None:
                watch.drain()  # the plant's last events
                live_contacts = contacts_from_events(
                    watch.events, flight.offset_s if flight is not None else None)
                watch.close()
            if session is not None:
                session.close()
    time.sleep(0.2)
    still_bound = [p for p, udp in plan.ports() if port_bound(p, udp)]
    unclean = {n: c for n, c in codes.items() if c not in (0, -signal.SIGTERM)
               and n not in sup.deaths}
    _say("every child reaped; " + ("ports released" if not still_bound else
                                   f"ports still bound: {still_bound}"))
    if unclean:
        _say(f"children that did not exit cleanly (None = killed): {unclean}")
    summary = _post_process(plan, args.no_figures) if mission_started else None
    plant = sup.plant_timing()
    degraded = plant is not None and plant["real_time_factor"] < 1.0 - DEGRADED_SKIP_SHARE
    if degraded and not result.startswith("failed"):
        assert plant is not None
        result = (f"degraded: the plant's physics ran at {plant['real_time_factor']:.2f}x "
                  f"real time ({plant['skipped_s']:.1f} s skipped): the machine was "
                  f"overloaded, vehicles lagged the mission clock and the figures do not show "
                  f"the controller's performance"
                  + (f" ({result})" if result != "ok" else ""))
    # the recording's mission times are the better ones (median clock offset); the live
    # events cover a run without a recording
    contacts = contacts_from_summary(summary) or live_contacts
    collision = collision_result(contacts)
    if collision is not None:
        result = collision + (f" ({result})" if result != "ok" else "")
    meta = {
        "schema": "goalswap.up/1", "scenario": plan.scenario_path, "swarm": plan.swarm,
        "router": plan.endpoint, "udp_offset": plan.udp_offset, "result": result,
        "duration_s": duration if math.isfinite(duration) else None,
        "mission_started": mission_started, "exit_codes": codes, "died": sup.deaths,
        "ports_still_bound": still_bound, "swap_events": len(swaps),
        "processes": {n: argv for n, argv in plan.commands().items()},
        "pids": {n: p.pid for n, p in sup.procs.procs.items()},
        "plant": plant, "plant_warnings": sup.plant_warnings,
        "contacts": [dataclasses.asdict(c) for c in contacts],
        "last_snapshot": last_snapshot,
    }
    (plan.run_dir / "up.json").write_text(json.dumps(meta, indent=1, default=str))
    if summary is not None:
        _print_summary(summary)
    _say(f"run directory: {plan.run_dir} ({result})")
    if not mission_started or result.startswith(("failed", "degraded", "collision")):
        return 1
    return 0 if not unclean and not still_bound and not sup.deaths else 1


def _print_summary(summary: dict[str, Any]) -> None:
    run = summary.get("field")
    if not isinstance(run, dict):
        return
    final = run.get("final", {})
    print(f"field run: {run.get('n_swaps', 0)} swaps, int V dt = {run.get('integral_V', 0):.4g}"
          f", int sum|d|^2 dt = {run.get('integral_sum_delta_sq', 0):.4g}, max|d| at "
          f"t = {final.get('t', 0):.2f} s: {final.get('max_delta_norm', 0):.3g} m"
          + _closest_text(run), flush=True)


def _closest_text(run: dict[str, Any]) -> str:
    sep, pair = run.get("min_separation_m"), run.get("min_separation_pair") or []
    if not isinstance(sep, int | float):
        return ""
    return f", closest pair {'-'.join(map(str, pair))} {sep:.3g} m"
