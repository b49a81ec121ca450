"""The ``auction`` policy's mission-start auction in the field: ``goalswap up`` (secure
profile, real follower processes over zenoh) on Example 1 with policy auction, where the
identity assignment is not optimal (a 4-cycle pays at t = 0); and a follower killed and
restarted while the auction runs (ground/faults/harness.py ``UpRun``)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from agent.core.leader import LeaderTrajectory
from ground.recording.field_run import field_auction, field_data
from ground.recording.reader import load_recording
from gscommon.kinds import EventKind
from gscommon.scenario import load_scenario
from tests.conftest import SCENARIOS
from tests.integration.example1_up import up_cmd as _up_cmd

pytestmark = pytest.mark.integration

FLIGHT_S = 2.0  # mission seconds: the checks are of the t = 0 auction and its compare-sim (was 4)


def _auction_copy(dest: Path) -> Path:
    """pentagon.toml with policy auction and that policy's defaults (criterion, period_s,
    max_swaps_per_instant left out)."""
    out = []
    for line in (SCENARIOS / "pentagon.toml").read_text().splitlines():
        key = line.split("=")[0].strip()
        if key in ("policy", "criterion", "period_s", "max_swaps_per_instant"):
            continue
        out.append(line)
        if line.strip() == "[assignment]":
            out.append('policy = "auction"')
    path = dest / "pentagon_auction.toml"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.fixture(scope="module")
def auction_run(tmp_path_factory: pytest.TempPathFactory,
                ) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    here = tmp_path_factory.mktemp("fauction")
    scenario = _auction_copy(here)
    cmd = _up_cmd("run", "--duration", str(FLIGHT_S), "--compare-sim", "--no-figures",
                  scenario=os.path.relpath(scenario, here))[0]
    proc = subprocess.run(cmd, cwd=here, capture_output=True, text=True, timeout=150)
    return here / "run", scenario, proc


def test_the_vehicles_fly_the_auctions_assignment_from_t0(auction_run):
    """Every follower applies the same result (one digest), the leader's clock starts on
    it, and the slots flown from t = 0 are the Hungarian optimum of the t = 0 positions (at
    rest, the estimate at the leader: the criterion is then the squared distance)."""
    out, scenario, proc = auction_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "policy auction: the followers run its mission-start auction" in proc.stderr
    assert "router tls/" in proc.stderr  # the secure profile (ACL with auction/*) ran
    sc = load_scenario(scenario)
    rec = load_recording(out / "recording.mcap")
    done = {ev.agent: ev.data for _, ev in rec.events if ev.kind == EventKind.AUCTION_DONE}
    assert sorted(done) == list(range(1, sc.n_agents + 1)), done
    assert {d["outcome"] for d in done.values()} == {"applied"}, done
    digests = {d["digest"] for d in done.values()}
    assert len(digests) == 1, done
    gate = field_auction(rec)
    assert gate is not None and gate["auction"] == "agreed", gate
    assert gate["digest"] == digests.pop() and gate["done"] == sc.n_agents
    fd = field_data(rec, sc)
    t0 = np.array([0.05])
    slots = fd.slots(t0)[:, 0]
    p = fd.positions(np.array([0.0]))[:, 0]
    p0 = LeaderTrajectory.from_config(sc.leader).state(0.0)[0]
    cost = np.sum((p[:, None] - p0 - sc.goals[None]) ** 2, axis=-1)
    rows, cols = linear_sum_assignment(cost)
    assert cost[np.arange(sc.n_agents), slots].sum() == pytest.approx(cost[rows, cols].sum(),
                                                                      rel=1e-9)
    assert not np.array_equal(slots, np.arange(sc.n_agents)), "the identity was optimal"
    for a, d in done.items():
        assert d["slot"] == slots[a - 1] + 1, (a, d, slots)
        assert d["cycles_applied"] >= 1 and d["bad"] == 0 and d["forged"] == 0


def test_compare_sim_runs_the_sims_auction_from_the_same_start(auction_run):
    """``--compare-sim`` on an auction run: the sim runs the t = 0 auction too, from the
    field's t = 0 state, so both start from the same assignment (Σ|δ|² at t = 0 agrees)."""
    out, _, proc = auction_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    cmp = summary["compare_sim"]
    assert cmp["mission_start_auction"] is True
    sim_ms = summary["sim_protocol"]["mission_start"]
    assert sim_ms["converged"] and sim_ms["cycles_applied"] >= 1
    f0 = summary["field"]["series"]["sum_delta_sq"][0]
    s0 = summary["sim_protocol"]["series"]["sum_delta_sq"][0]
    assert f0 == pytest.approx(s0, rel=0.02)
    assert summary["field"]["mission_start_auction"]["cycles_applied"] == sim_ms[
        "cycles_applied"]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("compare-sim: "))
    assert "field/sim int sum|d|^2 = " in line


def test_a_follower_run_without_assignment_keeps_the_leader_from_waiting(tmp_path):
    """``up --no-ga``: the followers run no auction and the leader does not wait for one
    (the launch plan passes --no-auction); the mission starts at once."""
    scenario = _auction_copy(tmp_path)
    cmd = _up_cmd(tmp_path / "run", "--duration", "1", "--no-ga", "--no-figures",
                  scenario=str(scenario))[0]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rec = load_recording(tmp_path / "run" / "recording.mcap")
    assert field_auction(rec) is None
    assert not [ev for _, ev in rec.events if ev.kind == EventKind.AUCTION_DONE]


def test_a_follower_killed_and_restarted_while_the_auction_runs(tmp_path):
    """Follower 3 is killed (SIGKILL) the moment it holds its slot, just before its freeze,
    while the others' auctions run, and started again at once with the same command line.
    What a user expects: no process dies of it, the leader's gate agrees (the restarted
    follower rejoined the auction) or times out at its bound, and the mission starts on
    consistent claims: one vehicle per goal."""
    from ground.faults.harness import UpRun
    from ground.recording.field_run import field_data as fdata

    scenario = _auction_copy(tmp_path)
    sc = load_scenario(scenario)
    n = sc.n_agents
    with UpRun(scenario, tmp_path / "run", 3.0) as run:
        run.connect()
        run.wait_children(n + 4)
        killed = run.kill_on_event(lambda e: e.kind == EventKind.SLOT_STATE and e.agent == 3
                                   and e.data.get("state") == "held")
        assert killed.wait(40.0), "follower 3 never held its slot"
        run.restart("agent3")
        rc = run.finish(60.0)
    log = run.up_log.read_text(errors="replace")
    assert "Traceback" not in log, log[-3000:]
    rec = load_recording(tmp_path / "run" / "recording.mcap")
    starts = [ev for _, ev in rec.events if ev.kind == EventKind.AGENT_START and ev.agent == 3]
    again_log = (tmp_path / "run" / "restarted" / "agent3.log").read_text(errors="replace")
    assert "event agent_start" in again_log, "follower 3 did not start again"
    # the recording has the restarted process's start; the first one's may come before the
    # recorder subscribed (seen in a fresh-clone CI run: 1 start recorded, both logged)
    assert 1 <= len(starts) <= 2, starts
    gate = field_auction(rec)
    assert gate is not None and gate["auction"] in ("agreed", "timeout"), gate
    wait = gate["wait_s"]
    assert wait is not None and wait <= 3.0 + 0.5, gate  # the gate's bound (3 s)
    done = [ev.data for _, ev in rec.events if ev.kind == EventKind.AUCTION_DONE
            and ev.data.get("outcome") == "applied"]
    assert len({d["digest"] for d in done}) <= 1, done  # one result, wherever applied
    if gate["auction"] == "agreed":
        assert gate["done"] == n
    # the mission flies on one vehicle per goal: claims a permutation from just after t = 0
    fd = fdata(rec, sc)
    t = np.linspace(0.1, 2.5, 25)
    slots = fd.slots(t)
    for k in range(t.size):
        assert sorted(slots[:, k].tolist()) == list(range(n)), (t[k], slots[:, k])
    # up counts the SIGKILL as a death (its verdict "failed"); nothing else died, and the
    # restarted process ended cleanly when the run stopped it
    up = json.loads((tmp_path / "run" / "up.json").read_text())
    assert up["mission_started"] and up["died"] == {"agent3": -9}, (rc, up["result"])
    assert all(c == 0 for k, c in up["exit_codes"].items() if k != "agent3"), up
    again = run.mine.procs["agent3"]
    assert again.returncode == 0, log[-3000:]
