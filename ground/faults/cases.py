"""The campaign's cases (issue 10, docs/faults.md), each a :class:`~ground.faults.harness.
CaseSpec` on ``scenarios/pentagon.toml`` (Example 1: five followers, slot 1 the only
leader-linked one, the first exchanges within the first 0.4 s of the mission).

Fault times are chosen from the recorded baseline: every follower is within 0.05 m of its
goal from t = 2.5 s on, exchanges happen in the first second, so t = 3 s is "idle".
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

from ground.faults.harness import CaseSpec, NothingToHit, UpRun
from ground.faults.invariants import Fault
from ground.recording.reader import Recording

__all__ = ["CASES", "FORGED_REORDER_LIMIT", "case_names", "cases"]

IDLE_T_S = 3.0  # every exchange is over, every follower near its goal (baseline)
STOP_S = 2.0  # SIGSTOP length
RESTART_AFTER_S = 1.0  # a kill's restart comes this much later
# 'reordered' drops a receiver may count in a run with one forged sample: a clean run of
# 10 s counts 20-35 per agent (beacon and ctl copies crossing); a poisoned stream, every
# later sample of the sender (~100 Hz x the rest of the run)
FORGED_REORDER_LIMIT = 100


def _wait_idle(run: UpRun, t_s: float, quiet_s: float = 0.5) -> float:
    """Mission time >= ``t_s`` with no exchange event for ``quiet_s``."""
    run.wait_mission(t_s)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        last = max((w for w, e in list(run.seen.events) if e.kind.startswith("swap")),
                   default=0.0)
        if time.time() - last >= quiet_s:
            break
        time.sleep(0.02)
    return run.mission_t()


def kill_idle(run: UpRun) -> Fault:
    t = _wait_idle(run, IDLE_T_S)
    t = run.kill("agent3")
    return Fault("kill idle follower 3", t, t, (3,))


def _arm(kind: str) -> Callable[[UpRun], None]:
    def arm(run: UpRun) -> None:
        run.armed = run.kill_on_event(lambda e: e.kind == kind)
    return arm


def _killed(what: str) -> Callable[[UpRun], Fault]:
    def inject(run: UpRun) -> Fault:
        assert run.armed is not None
        if not run.armed.wait(5.0) or run.killed_by is None:
            raise NothingToHit(f"no event to kill {what} in the first 5 s of the mission")
        t, ev = run.killed_by
        return Fault(f"kill follower {ev.agent} {what} (txn {ev.data.get('txn')})", t, t,
                     (ev.agent,))
    return inject


# the first initiator, killed from the callback delivering its ``swap_initiate`` (PREPARE
# sent) / its commit record (``swap``)
kill_mid_prepare = _killed("mid-PREPARE")
kill_after_commit = _killed("right after COMMIT")


def kill_and_restart(run: UpRun) -> Fault:
    """Follower 3 killed after the first exchanges, started again 1 s later with the same
    command line (the issue's first report)."""
    t0 = _wait_idle(run, 2.0)
    t0 = run.kill("agent3")
    run.wait_mission(t0 + RESTART_AFTER_S)
    t1 = run.restart("agent3")
    return Fault("kill follower 3, restart it", t0, t1, (3,))


def arm_leader_linked_kill(run: UpRun) -> None:
    run.kill_at_mission_start("agent1")


def kill_leader_linked(run: UpRun) -> Fault:
    """The follower in slot 1 (the only leader-linked slot), killed with the first running
    leader sample (armed by :func:`arm_leader_linked_kill`), before the first exchange."""
    t = run.mission_t()
    return Fault("kill leader-linked follower 1 at start", 0.0, max(t, 0.0), (1,))


def killed_in_slot_1(rec: Recording, fault: Fault) -> list[str]:
    """The case is about the leader-linked slot: agent 1 must have died holding it."""
    swaps = [e for _, e in rec.events if e.kind == "slot_change" and e.agent == 1]
    if swaps:
        return [f"harness: agent 1 left slot 1 ({swaps[0].data}) before the kill landed"]
    return []


def _stop_cont(run: UpRun, name: str, agents: tuple[int, ...]) -> Fault:
    t0 = _wait_idle(run, IDLE_T_S)
    t0 = run.signal(name, signal.SIGSTOP)
    try:
        run.wait_mission(t0 + STOP_S)
    finally:
        t1 = run.signal(name, signal.SIGCONT)
    return Fault(f"SIGSTOP {name} {STOP_S:g} s", t0, t1, agents)


def stop_follower(run: UpRun) -> Fault:
    return _stop_cont(run, "agent2", (2,))


def stop_router(run: UpRun) -> Fault:
    return _stop_cont(run, "router", ())


RESUME_AFTER_S = 3.0  # the operator's resume comes this long after the restart


def _kill_restart(run: UpRun, name: str, *resume: str) -> Fault:
    """Kill ``name``, restart it 1 s later, then resume as the operator must (the leader-loss
    hold and a vehicle's failsafe are not left by themselves, by design): the fault ends
    with the resume."""
    t0 = _wait_idle(run, IDLE_T_S)
    run.pid(name)  # its command line, before it is gone
    t0 = run.kill(name)
    run.wait_mission(t0 + RESTART_AFTER_S)
    t1 = run.restart(name)
    run.wait_mission(t1 + RESUME_AFTER_S)
    run.command("resume", *resume)
    return Fault(f"kill {name}, restart it, resume {' '.join(resume)}".rstrip(), t0,
                 run.mission_t(), ())


def restart_router(run: UpRun) -> Fault:
    return _kill_restart(run, "router")


def restart_plant(run: UpRun) -> Fault:
    return _kill_restart(run, "plant", "--arm")


def whole_run(name: str) -> Callable[[UpRun], Fault]:
    def inject(run: UpRun) -> Fault:
        return Fault(name, 0.0, 0.0, ())
    return inject


def forged(shift_s: float, what: str) -> Callable[[UpRun], Fault]:
    def inject(run: UpRun) -> Fault:
        t = _wait_idle(run, IDLE_T_S)
        t = run.forge_estimate(2, shift_s)
        return Fault(f"one {what} sample of agent 2 ({shift_s:+g} s)", t, t, ())
    return inject


def receivers_keep_the_sender(rec: Recording, fault: Fault) -> list[str]:
    """After one forged sample of agent 2 its real samples must still be used: no receiver
    drops more than a few of them as ``reordered`` (counted in each agent's final
    ``agent_stop`` event)."""
    out = []
    stops = [e for _, e in rec.events if e.kind == "agent_stop" and e.agent != 2]
    if not stops:
        return ["no agent_stop event recorded: the receivers' fault counters are unknown"]
    for e in stops:
        n = int(dict(e.data.get("faults") or {}).get("reordered", 0))
        if n > FORGED_REORDER_LIMIT:
            out.append(f"agent {e.agent} dropped {n} samples as 'reordered' after one forged "
                       f"sample of agent 2 (limit {FORGED_REORDER_LIMIT})")
    return out


def txn_outcome(rec: Recording, fault: Fault) -> list[str]:
    """Where the kill landed in the transaction it hit: who recorded a commit of it."""
    txn = fault.name.rsplit("txn ", 1)[-1].rstrip(")")
    by = sorted({e.agent for _, e in rec.events
                 if e.kind in ("swap", "swap_applied", "slot_change") and e.data.get("txn") == txn})
    aborted = sorted({e.agent for _, e in rec.events
                      if e.kind.startswith("swap_") and e.kind not in ("swap_applied",
                                                                       "swap_initiate")
                      and e.data.get("txn") == txn})
    return [f"txn {txn}: committed by agents {by}" if by else
            f"txn {txn}: no commit recorded (the kill landed before COMMIT)"] + \
        ([f"txn {txn}: timeouts/aborts at agents {aborted}"] if aborted else [])


def cases() -> list[CaseSpec]:
    """Every case of the campaign, in the order docs/faults.md lists them."""
    imp = "--impair=seed=7,"
    return [
        CaseSpec("kill_idle", kill_idle),
        # 14 s: the dead vehicle 1 stops near slot 1's goal at t ~ 0.2 s, and slot 3's goal
        # passes within min_separation_m of it at t ~ 7.5 s (the leader flies +x at 0.2
        # m/s): its survivor must go round and is back within 0.1 m ~2 s after the goal
        # clears it, at the edge of a 10 s mission's last second (docs/faults.md)
        CaseSpec("kill_mid_prepare", kill_mid_prepare, describe=txn_outcome,
                 before_mission=_arm("swap_initiate"), retries=2, duration_s=14.0),
        CaseSpec("kill_after_commit", kill_after_commit, describe=txn_outcome,
                 before_mission=_arm("swap"), retries=2, duration_s=14.0),
        # 16 s: under load the restarted process needs ~4 s to start (imports, session) and
        # ~3.4 s more to fly (heartbeat, arm, OFFBOARD, join): a fresh-clone CI run at load
        # 6.6 joined at t = 10 s and ended 0.122 m from its goal at 14 s (tolerance 0.1 m)
        CaseSpec("kill_restart", kill_and_restart, duration_s=16.0),
        # 14 s too: killed at the mission start, vehicle 1 may have flown one eq. (7) command
        # (then held for COM_OF_LOSS_T) or none; both hold points stay obstacles, and slot
        # 3's goal passes the first at t ~ 7.5 s (docs/faults.md)
        CaseSpec("kill_leader_linked", kill_leader_linked, extra=killed_in_slot_1,
                 before_mission=arm_leader_linked_kill, duration_s=14.0),
        CaseSpec("sigstop_follower", stop_follower),
        CaseSpec("sigstop_router", stop_router),
        CaseSpec("restart_router", restart_router, duration_s=20.0),
        CaseSpec("restart_plant", restart_plant, duration_s=24.0),
        CaseSpec("loss10", whole_run("estimate loss 10 %"), agent_args=(imp + "loss=0.1",)),
        CaseSpec("loss30", whole_run("estimate loss 30 %"), agent_args=(imp + "loss=0.3",)),
        CaseSpec("loss50", whole_run("estimate loss 50 %"), agent_args=(imp + "loss=0.5",)),
        CaseSpec("delay_jitter", whole_run("estimate delay 20 +- 10 ms"),
                 agent_args=(imp + "delay_ms=20,jitter_ms=10",)),
        CaseSpec("future_sample", forged(10.0, "future-stamped"),
                 extra=receivers_keep_the_sender),
        CaseSpec("stale_sample", forged(-10.0, "stale-stamped"),
                 extra=receivers_keep_the_sender),
    ]


CASES = {c.name: c for c in cases()}


def case_names() -> list[str]:
    return list(CASES)

