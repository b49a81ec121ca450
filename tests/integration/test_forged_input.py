"""Issue 11, defence in depth: an insider session on a plain tcp router (the swarm's
access control is not in play: what the receivers check is) forges each payload of the
issue's table that binding, the epoch bound and the future rule answer, against Example 1
flying as real processes. The receivers' fault counters show every drop and the formation's
slots stay what they were.

The same swarm serves the ground station (one swarm start for both; these were
tests/ground/test_monitor_field.py): before the forgeries, ``goalswap monitor --once --json``
as a child process sees every agent alive, flying and converged; after them, ``goalswap
command pause|resume|hold`` is acked by every agent, with the effect in telemetry and in the
monitor's event log."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from agent.core.swap_messages import Decision, Prepare, TxnId
from agent.runtime.zsession import open_session
from ground.launch.processes import (
    Procs,
    SwarmPorts,
    free_tcp_port,
    free_udp_offset,
    start_swarm,
    wait_for,
)
from ground.monitor.state import SCHEMA, MonitorState
from ground.monitor.watch import SwarmWatch
from gscommon.ids import slot_index
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.wire import Estimate, Swap, Telemetry, decode, encode
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]

BLOCK = zenoh.CongestionControl.BLOCK


def _now_us() -> int:
    return time.time_ns() // 1000


def _real(session: zenoh.Session, keys: Keys, agent: int) -> tuple[str, Estimate]:
    """A beacon key and a real estimate of ``agent`` (its cell, position, claim)."""
    sub = session.declare_subscriber(keys.est_all(), zenoh.handlers.RingChannel(256))
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            smp = sub.try_recv()
            if smp is None:
                time.sleep(0.01)
                continue
            key = str(smp.key_expr)
            if key.endswith(f"/{agent}"):
                msg = decode(smp.payload.to_bytes())
                assert isinstance(msg, Estimate)
                return key, msg
        raise AssertionError(f"no beacon of agent {agent}")
    finally:
        sub.undeclare()


def goalswap(*args: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ground.cli", *args], capture_output=True,
                          text=True, timeout=timeout_s, cwd=ROOT)


def check_monitor_once(sc_path: str, net: list[str]) -> None:
    """``goalswap monitor --once --json`` 4 s into Example 1: every agent alive, ok, flying
    a permutation of the slots, close to its goal."""
    r = goalswap("monitor", "--once", "--json", "--scenario", sc_path, *net)
    assert r.returncode == 0, r.stderr
    snap = json.loads(r.stdout)
    assert snap["schema"] == SCHEMA and snap["scenario"] == "pentagon"
    assert snap["alive"] == 5 and snap["expected"] == 5
    assert snap["mission"]["leader"] == "running" and snap["mission"]["t_s"] > 4.0
    agents = snap["agents"]
    assert [a["id"] for a in agents] == [1, 2, 3, 4, 5]
    assert all(a["alive"] and a["status"] == "ok" for a in agents), agents
    assert sorted(a["slot"] for a in agents) == [1, 2, 3, 4, 5]  # a permutation
    # flying: |delta| is known for everyone. 4 s in, the lockstep sim has max |delta|
    # 0.057 m (`goalswap sim --duration 4`); 0.15 m allows for the field's start at rest,
    # a loaded machine and up to 50 ms of leader motion between truth and leader sample
    deltas = [a["delta_m"] for a in agents]
    assert all(isinstance(d, float) and d < 0.15 for d in deltas), deltas
    assert isinstance(snap["sum_delta_sq"], float) and isinstance(snap["V"], float)
    assert all(a["assignment"] is True for a in agents)


def check_commands(watch: SwarmWatch, state: MonitorState, net: list[str]) -> None:
    """``goalswap command pause``, ``resume``, ``hold``: 5/5 accepted each, assignment off
    and on again in telemetry, every command and every agent's ack in the monitor's log."""

    def assignment(on: bool) -> bool:
        watch.drain()
        tels = watch.telemetry
        return len(tels) == 5 and all(t.assignment is on for t in tels.values())

    r = goalswap("command", "pause", *net)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "pause" in r.stdout and "5/5 accepted" in r.stdout
    wait_for(lambda: assignment(False), 3, "telemetry with assignment off")
    r = goalswap("command", "resume", *net)
    assert r.returncode == 0 and "5/5 accepted" in r.stdout, r.stdout + r.stderr
    wait_for(lambda: assignment(True), 3, "telemetry with assignment on")
    r = goalswap("command", "hold", *net)
    assert r.returncode == 0 and "5/5 accepted" in r.stdout, r.stdout + r.stderr
    # the monitor's event log shows each command and every agent's ack
    watch.drain()
    log = state.snapshot(events=200)["events"]
    for cmd in ("pause", "resume", "hold"):
        sent = [e for e in log if e["kind"] == "cmd" and e["data"]["cmd"] == cmd]
        assert sent, (cmd, log)
        seq = sent[0]["data"]["seq"]
        acked = {e["agent"] for e in log
                 if e["kind"] == "ack" and e["data"]["seq"] == seq}
        assert acked == {1, 2, 3, 4, 5}, (cmd, log)


def test_monitor_forgeries_and_commands_on_a_real_swarm(tmp_path):  # noqa: PLR0915
    sc_path = str(SCENARIOS / "pentagon.toml")
    sc = load_scenario(sc_path)
    port = free_tcp_port()
    ports = SwarmPorts(port, free_udp_offset(sc.n_agents), f"fi{port}")
    procs = Procs(tmp_path)
    session = watch = None
    codes: dict[str, int | None] = {}
    try:
        start_swarm(procs, sc_path, sc.n_agents, ports, plant_args=["--hover-altitude-m", "10"])
        wait_for(lambda: "listening" in procs.log("router"), 10, "the router")
        session = open_session("client", [ports.endpoint])
        keys = Keys(ports.swarm)
        state = MonitorState(ports.swarm, sc)
        watch = SwarmWatch(session, keys, state=state)
        # Example 1's exchanges are over within 3 s of mission time
        wait_for(lambda: watch.mission_time_s() > 4.0, 45,
                 "4 s of mission time (all vehicles OFFBOARD)")
        check_monitor_once(sc_path, ["--swarm", ports.swarm, "--zenoh", ports.endpoint])
        watch.drain()
        slots0 = {a: t.slot for a, t in watch.telemetry.items()}
        assert sorted(slots0.values()) == [0, 1, 2, 3, 4], slots0
        n_events = len(watch.events)
        key5, e5 = _real(session, keys, 5)
        key4, e4 = _real(session, keys, 4)
        holder2 = next(a for a, s in slots0.items() if s == 1)  # who flies slot 2
        assert holder2 != 5
        put = session.put
        for _ in range(10):
            now = _now_us()
            # 1. mismatched sender: "agent 2" speaking on agent 4's keys; a swap message
            #    from 3 on 5's key; telemetry of "5" on 3's key (the monitor)
            fake2 = encode(dataclasses.replace(e4, agent=2, t_us=now))
            put(key4, fake2, congestion_control=BLOCK)
            put(keys.ctl(4), fake2, congestion_control=BLOCK)
            tel = Telemetry(5, now, 0, 0, 0.0, 0.0, 0.0, -1.0, (), 100.0, 0.1, 0.1, 1.0,
                            "OFFBOARD armed", True)
            put(keys.telemetry(3), encode(tel), congestion_control=BLOCK)
            # ... and telemetry stamped 10 s ahead, from the right sender
            put(keys.telemetry(3), encode(dataclasses.replace(tel, agent=3, t_us=now + 10**7)),
                congestion_control=BLOCK)
            # 2. "agent 5 holds slot 2, epoch 10000", from agent 5's own keys
            jump = encode(dataclasses.replace(e5, slot=slot_index(2), epoch=10_000,
                                             t_us=now + 12_000))  # newer than the real
            put(key5, jump, congestion_control=BLOCK)
            put(keys.ctl(5), jump, congestion_control=BLOCK)
            # 3. PREPARE stamped 5 s ahead, then its COMMIT, 5 -> the holder of slot 2
            prep = Prepare(TxnId(4, now), now * 1e-6 + 5.0, holder2 - 1, e5.slot, e5.epoch,
                           1, 10_000, (), e5.p, e5.v, e5.est, (holder2 - 1,), 10.0, 0.0)
            dec = Decision(prep.txn, True, holder2 - 1, e5.slot, 1, prep.new_epoch)
            for body in (prep.to_dict(), dec.to_dict()):
                put(keys.swap(holder2, 5), encode(Swap(5, holder2, body)),
                    congestion_control=BLOCK)
            # ... and the same PREPARE from 3 on 5's key (sender mismatch)
            put(keys.swap(holder2, 5), encode(Swap(3, holder2, prep.to_dict())),
                congestion_control=BLOCK)
            # 4. an estimate of agent 4 stamped 10 s in the future
            ahead = encode(dataclasses.replace(e4, t_us=now + 10**7))
            put(key4, ahead, congestion_control=BLOCK)
            put(keys.ctl(4), ahead, congestion_control=BLOCK)
            time.sleep(0.05)
        time.sleep(1.5)  # the formation flies on
        assert not procs.dead(), procs.dead()
        watch.drain()
        after = watch.events[n_events:]
        assert {a: t.slot for a, t in watch.telemetry.items()} == slots0, [
            (e.agent, e.kind, e.data) for e in after if e.kind in ("swap", "slot_change")]
        changed = [e for e in after if e.kind in ("slot_change", "slot_move", "swap",
                                                  "swap_conflict", "no_vacant_slot")]
        assert not changed, changed
        forged = [e for e in after if e.kind == "fault"
                  and e.data.get("what") == "sender mismatch"]
        assert forged, "no sender-mismatch FAULT event"
        # at most one report per key per second and agent (10 rounds in 0.5 s)
        per = {(e.agent, e.data.get("key"), e.data.get("detail")) for e in forged}
        assert len(forged) <= 2 * len(per), forged
        assert watch.forged >= 10 and watch.future >= 10, (watch.forged, watch.future)
        # the ground station commands the swarm the forgeries left as it was
        check_commands(watch, state, ["--swarm", ports.swarm, "--zenoh", ports.endpoint])
        assert not procs.dead(), procs.dead()
        # every follower stops in order and reports what it dropped
        codes = procs.stop(only=[f"agent{i}" for i in range(1, 6)])
        wait_for(lambda: (watch.drain() or True)
                 and sum(e.kind == "agent_stop" for e in watch.events) == 5, 10,
                 "agent_stop events")
        faults = {e.agent: e.data["faults"] for e in watch.events if e.kind == "agent_stop"}
        total = {k: sum(f.get(k, 0) for f in faults.values())
                 for k in ("sender_mismatch", "epoch_jump", "future", "reordered")}
        assert total["sender_mismatch"] >= 10, faults
        assert total["epoch_jump"] >= 10, faults
        assert faults[holder2].get("future", 0) >= 10, faults  # the PREPAREs
        assert faults[holder2].get("epoch_jump", 0) >= 1, faults  # the COMMIT's claim
        # the future-stamped estimate did not make 4's real ones look reordered (the issue
        # saw 1,300+ dropped as reordered in one agent; a run's own multi-path reordering,
        # ctl/<id> vs the beacon, is ~60 per agent here)
        assert total["future"] >= 20, faults
        assert all(f.get("reordered", 0) < 400 for f in faults.values()), faults
    finally:
        codes.update(procs.stop(order=[f"agent{i}" for i in range(1, 6)]))
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
    codes.pop("leader", None)
    assert all(c == 0 for c in codes.values()), (codes, {n: procs.log(n)[-800:] for n in codes})
