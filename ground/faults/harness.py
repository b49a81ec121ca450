"""Fly a real swarm through ``goalswap up --headless`` (with a recording), inject one fault at
a chosen mission time and judge the run from its recording (ground/faults/invariants.py).

:class:`UpRun` starts ``up`` as a subprocess on free ports with a unique swarm name, finds
its children by their parent pid (``/proc``), watches the swarm over its own zenoh client
session (the leader's mission clock, every event, the estimates of one agent for forging)
and can kill, stop, continue and restart any child with its own command line. Processes it
restarted are its own: it stops them when ``up`` stops (followers when ``up`` says
``stopping``, the plant and the router once ``up``'s recorder is gone, so the recording
keeps the end of the run) and kills whatever is left, whatever happened, in
:meth:`UpRun.close`.

:func:`run_case` is one case: start, wait for the mission clock, run the case's injection
(it returns the :class:`~ground.faults.invariants.Fault` it made, in mission seconds), let
``up`` finish its ``--duration``, then check the recording, ``up``'s exit code and
``up.json``. Every wait is bounded; a case cannot outlive ``duration + 120 s``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground.faults.invariants import (
    CheckParams,
    Fault,
    Verdict,
    check,
    mission_offset_s,
    status_problems,
    vehicle_failsafes,
)
from ground.faults.invariants import timeline_from_recording as _timeline
from ground.launch.processes import Procs, free_tcp_port
from ground.recording.reader import Recording, load_recording
from gscommon.errors import GoalswapError
from gscommon.keys import CellGrid, Keys
from gscommon.scenario import Scenario, load_scenario
from gscommon.secure import MONITOR, RoleCreds, follower_role, load_profile
from gscommon.wire import Estimate, Event, LeaderState, WireError, decode, encode

__all__ = ["CaseResult", "CaseSpec", "HarnessError", "NothingToHit", "SwarmTap", "UpRun",
           "on_recording_clock", "params_for", "run_case"]

START_TIMEOUT_S = 60.0
END_MARGIN_S = 0.2  # up stops the followers when the mission clock reaches --duration


class HarnessError(RuntimeError):
    """The harness could not carry out a case (the swarm did not start, no exchange to hit)."""


class NothingToHit(HarnessError):
    """The run never raised the event the case's fault waits for (e.g. no commit)."""


@dataclass
class _Seen:
    """What the harness' zenoh session received (appended from zenoh's threads)."""

    offset_s: float | None = None  # wall - mission clock [s]
    events: list[tuple[float, Event]] = field(default_factory=list)  # (wall s, event)
    estimates: dict[int, Estimate] = field(default_factory=dict)  # newest per agent
    lock: threading.Lock = field(default_factory=threading.Lock)


def _children(ppid: int) -> dict[str, tuple[int, list[str]]]:
    """Name -> (pid, argv) of the ``goalswap`` children of ``ppid``."""
    out: dict[str, tuple[int, list[str]]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            argv = [a.decode() for a in (d / "cmdline").read_bytes().split(b"\0") if a]
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[-1].split()
        if len(fields) < 2 or int(fields[1]) != ppid or fields[0] == "Z":
            continue
        if "ground.cli" not in argv:
            continue
        sub = argv[argv.index("ground.cli") + 1:]
        if not sub:
            continue
        name = {"record": "recorder"}.get(sub[0], sub[0])
        if name == "agent" and "--id" in sub:
            name = f"agent{sub[sub.index('--id') + 1]}"
        out[name] = (int(d.name), sub)
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return False


class SwarmTap:
    """The harness' own zenoh client session on a swarm: the leader's mission clock, every
    event and each agent's newest estimate (callbacks only append; nothing blocks there)."""

    def __init__(self, endpoint: str, keys: Keys, alive: Callable[[], None] = lambda: None,
                 secure_dir: Path | None = None) -> None:
        self.endpoint, self.keys, self._alive_check = endpoint, keys, alive
        # the run's security profile (None: an --insecure run): the tap reads as the
        # monitor role, a forged sample of agent i goes out as follower-i (the only role
        # the router lets put on agent i's keys)
        self.secure_dir = secure_dir
        self.seen = _Seen()
        self._session: Any = None
        self._forgers: dict[int, Any] = {}
        self._subs: list[Any] = []
        self.on_wait: Callable[[], None] = lambda: None  # called while waiting
        # called once from zenoh's thread with the first running leader sample (it must not
        # block: e.g. os.kill, a fault at mission start without the polling latency)
        self.on_mission_start: Callable[[], None] | None = None
        self.on_event: Callable[[Event], None] | None = None  # each event, zenoh's thread

    def connect(self, timeout_s: float = 20.0) -> None:
        """Open the session once the router listens (bounded)."""
        from agent.runtime.zsession import open_session

        deadline = time.monotonic() + timeout_s
        while True:
            self._alive_check()
            try:
                self._session = open_session("client", [self.endpoint],
                                             creds=self._creds(MONITOR))
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise HarnessError(f"no zenoh router at {self.endpoint} within "
                                       f"{timeout_s:g} s") from None
                time.sleep(0.2)
        seen = self.seen

        def on_leader(smp: Any) -> None:
            with contextlib.suppress(WireError):
                m = decode(smp.payload.to_bytes())
                if isinstance(m, LeaderState) and m.running:
                    first = seen.offset_s is None
                    seen.offset_s = (m.stamp_us - m.t_us) * 1e-6
                    if first and (hook := self.on_mission_start) is not None:
                        hook()

        def on_event(smp: Any) -> None:
            with contextlib.suppress(WireError):
                m = decode(smp.payload.to_bytes())
                if isinstance(m, Event):
                    if (hook := self.on_event) is not None:
                        hook(m)
                    with seen.lock:
                        seen.events.append((time.time(), m))

        def on_ctl(smp: Any) -> None:
            with contextlib.suppress(WireError):
                m = decode(smp.payload.to_bytes())
                if isinstance(m, Estimate):
                    seen.estimates[m.agent] = m

        s = self._session
        self._subs += [s.declare_subscriber(self.keys.leader(), on_leader),
                       s.declare_subscriber(self.keys.events("*"), on_event),
                       s.declare_subscriber(self.keys.ctl("*"), on_ctl)]

    def _creds(self, role: str) -> RoleCreds | None:
        """``role``'s credentials in the run's profile (which up writes before its first
        child starts; profile.json last). Raises until it is complete."""
        if self.secure_dir is None:
            return None
        if not (self.secure_dir / "profile.json").exists():
            raise HarnessError(f"no profile in {self.secure_dir} yet")
        return load_profile(self.secure_dir).role(role)

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs = []
        for s in self._forgers.values():
            with contextlib.suppress(Exception):
                s.close()
        self._forgers = {}
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None

    def put(self, key: str, payload: bytes, as_agent: int | None = None) -> None:
        """Put ``payload`` on ``key``: from the tap's session, or (``as_agent``, secured
        runs) from a session holding that follower's credentials."""
        if as_agent is None or self.secure_dir is None:
            self._session.put(key, payload)
            return
        if as_agent not in self._forgers:
            from agent.runtime.zsession import open_session

            self._forgers[as_agent] = open_session(
                "client", [self.endpoint], creds=self._creds(follower_role(as_agent)))
        self._forgers[as_agent].put(key, payload)

    def mission_t(self) -> float:
        """The mission clock now [s] (-inf before it runs)."""
        off = self.seen.offset_s
        return -math.inf if off is None else time.time() - off

    def wait_mission(self, t_s: float, timeout_s: float | None = None) -> float:
        """Block until mission time ``t_s``; the mission time reached."""
        limit = START_TIMEOUT_S + 10.0 if timeout_s is None else timeout_s
        if self.seen.offset_s is not None:
            limit = max(limit, t_s - self.mission_t() + 5.0)
        deadline = time.monotonic() + limit
        while (now := self.mission_t()) < t_s:
            self._alive_check()
            if time.monotonic() > deadline:
                raise HarnessError(f"mission time {t_s:g} s not reached within {limit:.0f} s")
            self.on_wait()
            time.sleep(0.005 if now > t_s - 0.1 else 0.05)
        self.on_wait()
        return now

    def wait_event(self, pred: Callable[[Event], bool], timeout_s: float,
                   after_wall_s: float = 0.0) -> tuple[float, Event] | None:
        """The first event (wall time received, event) after ``after_wall_s`` with ``pred``."""
        deadline = time.monotonic() + timeout_s
        k = 0
        while time.monotonic() < deadline:
            with self.seen.lock:
                evs = self.seen.events[k:]
            k += len(evs)
            for w, e in evs:
                if w >= after_wall_s and pred(e):
                    return w, e
            time.sleep(0.001)
        return None

    def forge_estimate(self, sc: Scenario, agent: int, shift_s: float) -> float:
        """Publish one copy of ``agent``'s newest estimate stamped ``shift_s`` later (future:
        > 0; stale: < 0) on its ``ctl/<id>`` and on its beacon key; the mission time."""
        est = self.seen.estimates.get(agent)
        if est is None:
            raise HarnessError(f"no estimate of agent {agent} seen to forge")
        forged = dataclasses.replace(est, t_us=est.t_us + int(round(shift_s * 1e6)))
        grid = CellGrid(sc.assignment.comm_range_m, sc.dim)
        cell = grid.name(grid.cell_of(est.p))
        payload = encode(forged)
        self.put(self.keys.ctl(agent), payload, as_agent=agent)
        self.put(self.keys.est(cell, agent), payload, as_agent=agent)
        return self.mission_t()


class UpRun:
    """One ``goalswap up --headless`` run under the harness' control (see the module)."""

    def __init__(self, scenario: str | Path, run_dir: Path, duration_s: float,
                 agent_args: Sequence[str] = (), up_args: Sequence[str] = (),
                 gcs: bool = False) -> None:
        self.scenario = str(scenario)
        self.sc: Scenario = load_scenario(self.scenario)
        self.run_dir = Path(run_dir)
        self.duration_s = duration_s
        self.port = free_tcp_port()
        self.swarm = f"faults{self.port}"
        self.keys = Keys(self.swarm)
        self.cmd = [sys.executable, "-m", "ground.cli", "up", self.scenario, "--headless",
                    "--interval", "2", "--out", str(self.run_dir), "--router-port",
                    # up picks the vehicles' port offset itself (from its own pid: a choice
                    # made here could be taken by another swarm before up checks it)
                    # gcs: the vehicles' GCS links too (ground/attacks sends to them)
                    str(self.port), *(() if gcs else ("--no-gcs",)), "--swarm", self.swarm,
                    "--duration",
                    f"{duration_s:g}", "--no-figures",
                    "--start-timeout", f"{START_TIMEOUT_S:g}",
                    *(f"--agent-arg={a}" for a in agent_args), *up_args]
        self.proc: subprocess.Popen[bytes] | None = None
        self.mine = Procs(self.run_dir / "restarted")
        self.argv: dict[str, list[str]] = {}  # child -> its goalswap arguments, first seen
        # up is secure by default: it writes a throwaway profile into RUN_DIR/secure
        self.secure_dir: Path | None = (None if "--insecure" in up_args
                                        else self.run_dir / "secure")
        proto = "tcp" if self.secure_dir is None else "tls"
        self.endpoint = f"{proto}/127.0.0.1:{self.port}"
        self.tap = SwarmTap(self.endpoint, self.keys, self._check_up, self.secure_dir)
        self.tap.on_wait = self._snapshot_children
        self.seen = self.tap.seen
        self.returncode: int | None = None
        self.killed_by: tuple[float, Event] | None = None  # kill_on_event's victim
        # operator commands sent: (args, exit code, last output line, wall time taken [s])
        self.commands: list[tuple[tuple[str, ...], int, str, float]] = []
        self.armed: threading.Event | None = None  # kill_on_event's flag

    # ------------------------------------------------------------------ lifetime
    def __enter__(self) -> UpRun:
        self.run_dir.parent.mkdir(parents=True, exist_ok=True)
        out = open(self.run_dir.parent / f"{self.run_dir.name}.up.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(self.cmd, stdout=out, stderr=subprocess.STDOUT,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        out.close()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def up_log(self) -> Path:
        return self.run_dir.parent / f"{self.run_dir.name}.up.log"

    def close(self) -> None:
        """Stop ``up`` (SIGINT, then SIGKILL) and every process the harness restarted."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(40)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        if self.proc is not None:
            self.returncode = self.proc.returncode
        self.mine.stop(timeout_s=8.0)
        self.tap.close()

    # ------------------------------------------------------------------ watching
    def connect(self) -> None:
        self.tap.connect()

    def mission_t(self) -> float:
        return self.tap.mission_t()

    def wait_mission(self, t_s: float) -> float:
        return self.tap.wait_mission(t_s)

    def wait_event(self, pred: Callable[[Event], bool], timeout_s: float
                   ) -> tuple[float, Event] | None:
        return self.tap.wait_event(pred, timeout_s)

    def _check_up(self) -> None:
        if self.proc is not None and self.proc.poll() is not None:
            tail = self.up_log.read_text(errors="replace").splitlines()[-15:]
            raise HarnessError(f"goalswap up exited {self.proc.returncode} early:\n  "
                               + "\n  ".join(tail))

    def wait_children(self, n: int, timeout_s: float = 30.0) -> None:
        """Until up has started ``n`` children (router, plant, recorder, leader, followers)."""
        assert self.proc is not None
        deadline = time.monotonic() + timeout_s
        while len(_children(self.proc.pid)) < n:
            self._check_up()
            if time.monotonic() > deadline:
                raise HarnessError(f"goalswap up did not start {n} processes in {timeout_s:g} s")
            time.sleep(0.1)
        self._snapshot_children()

    def _snapshot_children(self) -> None:
        if self.proc is None:
            return
        for name, (_, argv) in _children(self.proc.pid).items():
            self.argv.setdefault(name, argv)

    def pid(self, name: str) -> int:
        """The pid of child ``name`` (one the harness restarted, else up's)."""
        p = self.mine.procs.get(name)
        if p is not None and p.poll() is None:
            return p.pid
        assert self.proc is not None
        kids = _children(self.proc.pid)
        if name not in kids:
            raise HarnessError(f"no live child {name!r} of goalswap up (have {sorted(kids)})")
        self.argv.setdefault(name, kids[name][1])
        return kids[name][0]

    # ------------------------------------------------------------------ faults
    def signal(self, name: str, sig: signal.Signals) -> float:
        """Send ``sig`` to child ``name``; the mission time it was sent."""
        pid = self.pid(name)
        os.kill(pid, sig)
        return self.mission_t()

    def kill_at_mission_start(self, name: str) -> None:
        """SIGKILL child ``name`` the moment the first running leader sample arrives (call
        before the mission starts)."""
        pid = self.pid(name)
        self.tap.on_mission_start = lambda: os.kill(pid, signal.SIGKILL)

    def kill_on_event(self, pred: Callable[[Event], bool]) -> threading.Event:
        """SIGKILL the follower that raised the first event with ``pred``, from the zenoh
        callback that delivers it (no polling, no /proc scan in between: the pids are
        resolved now, before the mission). The returned flag is set once it was killed;
        ``killed_by`` holds (mission time, event)."""
        pids = {int(n[5:]): self.pid(n) for n in list(self.argv) if n.startswith("agent")}
        done = threading.Event()

        def hook(e: Event) -> None:
            if done.is_set() or e.agent not in pids or not pred(e):
                return
            with contextlib.suppress(ProcessLookupError):
                os.kill(pids[e.agent], signal.SIGKILL)
            self.killed_by = (self.mission_t(), e)
            done.set()

        self.tap.on_event = hook
        return done

    def kill(self, name: str) -> float:
        """SIGKILL child ``name`` and wait until it is gone; the mission time of the kill."""
        pid = self.pid(name)
        t = self.signal(name, signal.SIGKILL)
        deadline = time.monotonic() + 5.0
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        return t

    def restart(self, name: str) -> float:
        """Start child ``name`` again with the command line it had (the same arguments, as a
        restart policy would); the mission time."""
        argv = self.argv.get(name)
        if argv is None:
            raise HarnessError(f"never saw {name!r}'s command line")
        old = self.mine.procs.get(name)
        if old is not None and old.poll() is None:
            raise HarnessError(f"{name} is still running")
        self.mine.start(name, *argv)
        return self.mission_t()

    def forge_estimate(self, agent: int, shift_s: float) -> float:
        return self.tap.forge_estimate(self.sc, agent, shift_s)

    def command(self, *args: str, timeout_s: float = 30.0) -> tuple[int, str]:
        """Run ``goalswap command ARGS`` against this swarm, as an operator would; (exit
        code, its output's last line)."""
        cmd = [sys.executable, "-m", "ground.cli", "command", *args, "--swarm", self.swarm,
               "--zenoh", self.endpoint,
               *(["--secure", str(self.secure_dir)] if self.secure_dir is not None else [])]
        t0 = time.monotonic()
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise HarnessError(f"goalswap command {' '.join(args)} did not end within "
                               f"{timeout_s:g} s") from None
        lines = (r.stdout + r.stderr).strip().splitlines()
        self.commands.append((args, r.returncode, lines[-1] if lines else "",
                              time.monotonic() - t0))
        return r.returncode, lines[-1] if lines else ""

    # ------------------------------------------------------------------ the end
    def finish(self, timeout_s: float) -> int:
        """Wait for ``up`` to end by itself (its ``--duration``), stopping the processes the
        harness restarted in up's order; up's exit code."""
        assert self.proc is not None
        deadline = time.monotonic() + timeout_s
        agents_stopped = False
        recorder = None
        with contextlib.suppress(HarnessError):
            recorder = self.pid("recorder")
        while self.proc.poll() is None and time.monotonic() < deadline:
            if not agents_stopped and b"goalswap up: stopping:" in self.up_log.read_bytes():
                self.mine.stop(timeout_s=8.0, only=[n for n in self.mine.procs
                                                    if n.startswith("agent")])
                agents_stopped = True
            if agents_stopped and (recorder is None or not _alive(recorder)):
                self.mine.stop(timeout_s=8.0, order=("plant", "router"))
            time.sleep(0.02)
        if self.proc.poll() is None:
            raise HarnessError(f"goalswap up did not end within {timeout_s:.0f} s")
        self.mine.stop(timeout_s=8.0)
        self.returncode = self.proc.returncode
        return self.returncode


@dataclass
class CaseSpec:
    """One case of the campaign: ``inject`` runs once the mission clock runs and returns the
    fault it made; ``extra`` adds case-specific problems from the recording."""

    name: str
    inject: Callable[[UpRun], Fault]
    duration_s: float = 10.0
    agent_args: tuple[str, ...] = ()
    params: dict[str, float] = field(default_factory=dict)  # CheckParams overrides
    extra: Callable[[Recording, Fault], list[str]] | None = None
    check_status: bool = True
    before_mission: Callable[[UpRun], None] | None = None  # once every child runs
    describe: Callable[[Recording, Fault], list[str]] | None = None  # notes, not problems
    # fly again (a fresh swarm) when the run offered nothing to hit (NothingToHit): the
    # first exchanges depend on timing, a run may commit none
    retries: int = 0


@dataclass
class CaseResult:
    spec: CaseSpec
    verdict: Verdict | None
    returncode: int | None
    up_json: dict[str, Any] | None
    problems: list[str]  # everything that failed: (a)-(e) and the case's own
    wall_s: float
    run_dir: Path
    load_1min: float = -1.0  # the machine's load average at the end (shared: 2 cores)
    nothing_to_hit: bool = False  # the fault could not be injected (NothingToHit)

    @property
    def ok(self) -> bool:
        return not self.problems

    def line(self) -> str:
        head = (f"{self.verdict.fault.name}: {self.verdict.figures.text()}" if self.verdict
                else self.spec.name)
        res = (self.up_json or {}).get("result", "-")
        notes = f" [{'; '.join(self.verdict.notes)}]" if self.verdict and self.verdict.notes \
            else ""
        return (f"{head}, up exit {self.returncode} ({res}), {self.wall_s:.0f} s wall, "
                f"load {self.load_1min:.1f}: "
                + ("PASS" if self.ok else "FAIL: " + "; ".join(self.problems)) + notes)


def on_recording_clock(fault: Fault, harness_offset_s: float | None, rec: Recording) -> Fault:
    """``fault`` (mission times by the harness' clock: wall - the leader's stamp offset) on
    the recording's mission clock (wall - the median receive offset of the leader's samples,
    later by the recorder's delivery latency, tens of ms on a loaded machine), so that the
    reactions recorded just after a fault are not placed before it."""
    if harness_offset_s is None:
        return fault
    d = harness_offset_s - mission_offset_s(rec)
    return dataclasses.replace(fault, t0_s=fault.t0_s + d, t1_s=fault.t1_s + d)


def params_for(sc: Scenario, overrides: dict[str, float]) -> CheckParams:
    base = CheckParams(min_separation_m=sc.safety.min_separation_m)
    return dataclasses.replace(base, **overrides)


def run_case(spec: CaseSpec, work_dir: Path, scenario: str | Path) -> CaseResult:
    """Fly ``spec`` under ``work_dir/<name>`` and judge it (see the module); again, up to
    ``spec.retries`` times, when the run offered nothing to hit."""
    for attempt in range(spec.retries + 1):
        sub = Path(work_dir) / (f"try{attempt}" if attempt else "")
        r = _run_once(spec, sub, scenario)
        if not r.nothing_to_hit:
            break
    return r


def _run_once(spec: CaseSpec, work_dir: Path, scenario: str | Path) -> CaseResult:
    t_wall = time.monotonic()
    run_dir = Path(work_dir) / spec.name.replace(" ", "_").replace("/", "_")
    nothing = False
    problems: list[str] = []
    verdict: Verdict | None = None
    fault: Fault | None = None
    failsafes: list[tuple[float, int, str]] = []
    with UpRun(scenario, run_dir, spec.duration_s, spec.agent_args) as run:
        try:
            run.connect()
            if spec.before_mission is not None:
                run.wait_children(run.sc.n_agents + 4)
                spec.before_mission(run)
            run.wait_mission(0.0)
            fault = dataclasses.replace(spec.inject(run), end_s=spec.duration_s - END_MARGIN_S)
        except HarnessError as exc:
            nothing = isinstance(exc, NothingToHit)
            problems.append(f"harness: {exc}")
        try:
            run.finish(spec.duration_s + 90.0)
        except HarnessError as exc:
            problems.append(f"harness: {exc}")
    rc = run.returncode
    up_json = None
    with contextlib.suppress(OSError, ValueError):
        up_json = json.loads((run_dir / "up.json").read_text())
    if fault is not None:
        try:
            rec = load_recording(run_dir / "recording.mcap")
            tl = _timeline(rec, run.sc)
            fault = on_recording_clock(fault, run.seen.offset_s, rec)
            verdict = check(tl, fault, params_for(run.sc, spec.params))
            problems += verdict.problems
            if spec.extra is not None:
                problems += spec.extra(rec, fault)
            if spec.describe is not None:
                verdict.notes += spec.describe(rec, fault)
            verdict.notes += [f"goalswap command {' '.join(a)}: exit {rc} after {took:.1f} s: "
                              f"{last}" for a, rc, last, took in run.commands]
            failsafes = vehicle_failsafes(tl, 0.0, fault.end_s)
        except (OSError, ValueError, GoalswapError) as exc:
            problems.append(f"recording: {exc}")
    if spec.check_status and rc is not None:
        out = verdict.out_at_end if verdict is not None else []
        problems += [f"(e) {p}" for p in status_problems(rc, up_json, failsafes, out)]
    return CaseResult(spec, verdict, rc, up_json, problems, time.monotonic() - t_wall, run_dir,
                      os.getloadavg()[0], nothing)
