"""Replaying the forged inputs of issue 11 against a swarm, and what the swarm did.

:func:`replay` plays :data:`~ground.attacks.rows.CASES` in order against a
:class:`~ground.attacks.target.Target` watched by an
:class:`~ground.attacks.observer.Observer`. :func:`fly` starts the swarm itself
(``goalswap up --headless`` through the fault campaign's :class:`~ground.faults.harness.UpRun`,
GCS links on, a free UDP port offset), waits until the first exchanges are over, replays
every row into that one run, stops it, and adds what only the end of the run tells: each
agent's fault counters (its ``agent_stop`` event in the recording) and the input the plant
dropped (its log's ``dropped input`` lines). Secured (``up``'s default once the secure
profile is in) the observer reads as the ``monitor`` role and insiders use the run's
profile in ``RUN_DIR/secure``; insecure, ``up --insecure`` (today: plain ``up``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground.attacks.observer import Observer
from ground.attacks.rows import CASES, NOT_RUN, Case, Ctx, Outcome
from ground.attacks.target import AttackError, Target
from ground.faults.harness import START_TIMEOUT_S, HarnessError, UpRun
from ground.launch.processes import free_udp_offset
from ground.recording.reader import load_recording
from gscommon.errors import GoalswapError
from gscommon.kinds import EventKind
from gscommon.scenario import load_scenario
from gscommon.wire import Event

__all__ = ["Report", "fly", "replay", "up_supports"]

IDLE_T_S = 3.0  # Example 1: every exchange is over, every follower near its goal
RUN_LIMIT_S = 240.0  # up's --duration: never reached, the replay stops the run itself


@dataclass
class Report:
    secure: bool
    outcomes: list[Outcome] = field(default_factory=list)
    # agent -> its final fault counters and counters (agent_stop), nonzero only
    agent_counters: dict[int, dict[str, int]] = field(default_factory=dict)
    plant_dropped: list[str] = field(default_factory=list)  # the plant's "dropped input"
    problems: list[str] = field(default_factory=list)  # the replay itself went wrong
    wall_s: float = 0.0
    replay_s: float = 0.0  # of which the attacks
    run_dir: Path | None = None

    def table(self) -> str:
        """A markdown table: row, as whom, verdict, by what, evidence."""
        lines = ["| attack | as | verdict | by | evidence |", "|---|---|---|---|---|"]
        for o in self.outcomes:
            ev = o.evidence.replace("|", "/")
            lines.append(f"| {o.case} | {o.as_role} | {o.verdict} | {o.by} | {ev} |")
        return "\n".join(lines)

    def text(self) -> str:
        head = (f"{'secured' if self.secure else 'insecure'} swarm, {self.wall_s:.0f} s wall "
                f"({self.replay_s:.0f} s of attacks)")
        parts = [head, self.table()]
        if self.agent_counters:
            parts.append("agents' fault counters at the end: " + "; ".join(
                f"agent {a}: {c}" for a, c in sorted(self.agent_counters.items())))
        if self.plant_dropped:
            parts.append("plant: " + "; ".join(self.plant_dropped))
        if self.problems:
            parts.append("problems: " + "; ".join(self.problems))
        return "\n".join(parts)

    def by_case(self, case: str) -> list[Outcome]:
        return [o for o in self.outcomes if o.case == case]


def replay(target: Target, obs: Observer, cases: Iterable[Case] = CASES) -> list[Outcome]:
    """Every row of ``cases`` against ``target`` (anyone, plus each case's insiders when
    the target is secured); an attack that cannot be carried out is ``not run``."""
    ctx = Ctx(target, obs)
    out: list[Outcome] = []
    try:
        for case in cases:
            roles = case.roles(target.secure) if case.zenoh else [None]
            try:
                got = case.run(ctx, roles)
            except AttackError as exc:
                got = [Outcome(case.name, "-", NOT_RUN, "", str(exc))]
            out += [dataclasses.replace(o, row=case.name) for o in got]
    finally:
        ctx.close()
    return out


def up_supports(flag: str) -> bool:
    """Whether this checkout's ``goalswap up`` has option ``flag`` (``--insecure`` comes
    with the secure profile)."""
    from ground.launch import up

    return flag in up._parser().format_help()


def _wait_idle(obs: Observer, run: UpRun, t_s: float, quiet_s: float = 0.5) -> None:
    """Mission time >= ``t_s`` and no exchange event for ``quiet_s`` (bounded)."""
    alive = run._check_up  # noqa: SLF001 - the harness' own liveness check
    obs.wait_mission(0.0, START_TIMEOUT_S + 10.0, alive)
    obs.wait_mission(t_s, t_s + 10.0, alive)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        swaps = [w for w, _, e in obs.messages("events/", Event)
                 if e.kind.startswith("swap") or e.kind == EventKind.SLOT_CHANGE]
        if time.time() - max(swaps, default=0.0) >= quiet_s:
            return
        time.sleep(0.05)


def _agent_counters(run_dir: Path) -> dict[int, dict[str, int]]:
    rec = load_recording(run_dir / "recording.mcap")
    out: dict[int, dict[str, int]] = {}
    for _, e in rec.events:
        if e.kind != EventKind.AGENT_STOP:
            continue
        both: dict[str, Any] = {**dict(e.data.get("counters") or {}),
                                **dict(e.data.get("faults") or {})}
        out[e.agent] = {k: int(v) for k, v in sorted(both.items())
                        if isinstance(v, int) and v and not k.startswith(("swap_tx", "hold_"))}
    return out


_DROPPED = re.compile(r"vehicle (\d+) dropped input: (.*)$")


def _plant_dropped(run_dir: Path) -> list[str]:
    log = run_dir / "logs" / "plant.log"
    with contextlib.suppress(OSError):
        return [f"vehicle {m.group(1)}: {m.group(2)}"
                for line in log.read_text(errors="replace").splitlines()
                if (m := _DROPPED.search(line))]
    return []


def _with_counters(outcomes: list[Outcome], cases: list[Case],
                   counters: dict[int, dict[str, int]]) -> list[Outcome]:
    """Each ``receiver dropped`` outcome with the end-of-run counters its case names
    (``counter: agent a=n, ...``), where nonzero."""
    names = {c.name: c.counters for c in cases}
    out = []
    for o in outcomes:
        seen = [f"{k}: " + ", ".join(f"agent {a}={c[k]}" for a, c in sorted(counters.items())
                                     if c.get(k))
                for k in names.get(o.row, ()) if any(c.get(k) for c in counters.values())]
        if o.by == "receiver dropped" and seen:
            o = dataclasses.replace(o, evidence=f"{o.evidence}; counted {'; '.join(seen)}")
        out.append(o)
    return out


def fly(scenario: str | Path, run_dir: Path, secure: bool,
        cases: Iterable[Case] = CASES) -> Report:
    """Start a swarm, replay ``cases`` into it, stop it; the :class:`Report`."""
    t_wall = time.monotonic()
    sc = load_scenario(scenario)
    report = Report(secure, run_dir=Path(run_dir))
    offset = free_udp_offset(sc.n_agents, gcs=True)
    up_args = ["--port-offset", str(offset)]
    if not secure and up_supports("--insecure"):
        up_args.append("--insecure")
    with UpRun(scenario, Path(run_dir), RUN_LIMIT_S, up_args=up_args, gcs=True) as run:
        scheme = "tls" if secure else "tcp"
        target = Target(f"{scheme}/127.0.0.1:{run.port}", run.keys, sc, offset, True,
                        Path(run_dir) / "secure" if secure else None, kill=run.kill)
        obs = Observer(run.keys, lambda: target.session("monitor" if secure else None))
        try:
            run.wait_children(sc.n_agents + 4)
            if secure:
                target.creds("monitor")  # the profile API and the run's profile exist
            obs.connect(alive=run._check_up)  # noqa: SLF001
            _wait_idle(obs, run, IDLE_T_S)
            t_replay = time.monotonic()
            report.outcomes = replay(target, obs, cases)
            report.replay_s = time.monotonic() - t_replay
        except (HarnessError, GoalswapError, ConnectionError, TimeoutError) as exc:
            report.problems.append(f"{type(exc).__name__}: {exc}")
        finally:
            obs.close()
    try:
        report.agent_counters = _agent_counters(Path(run_dir))
    except (OSError, ValueError, GoalswapError) as exc:
        report.problems.append(f"recording: {exc}")
    report.plant_dropped = _plant_dropped(Path(run_dir))
    report.outcomes = _with_counters(report.outcomes, list(cases), report.agent_counters)
    report.wall_s = time.monotonic() - t_wall
    return report
