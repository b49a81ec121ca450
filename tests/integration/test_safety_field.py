"""Collision safety in the field: ``goalswap up`` flies the antipodal crossing (six
followers, each starting on the goal opposite its own, assignment off) as real processes —
the crossing the simulator shows piling up without the filter. No pair comes closer than
min_separation_m on the plant's ground truth, nobody touches, everyone arrives, and the
followers said when they gave way."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ground.launch.processes import free_tcp_port, free_udp_offset
from gscommon.scenario import load_scenario
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = SCENARIOS / "antipodal6.toml"
# mission seconds flown: the crossing is over early (one field run, 2026-12-24: closest
# approach at 1.68 s, sum |delta|^2 3.4e-4 m^2 at 5 s, 2e-8 at 8 s; the simulator 6e-4 at
# 5 s), so 8 s leaves 3 s beyond arrival for a loaded machine (was 12 s)
FLIGHT_S = 8.0


def test_the_antipodal_crossing_flies_apart_and_arrives(tmp_path):
    sc = load_scenario(SCENARIO)
    out = tmp_path / "run"
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "ground.cli", "up", str(SCENARIO), "--headless", "--out",
           str(out), "--router-port", str(port), "--port-offset",
           str(free_udp_offset(sc.n_agents, gcs=True)), "--swarm", f"safe{port}",
           "--duration", str(FLIGHT_S), "--no-figures"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=170)
    tail = (proc.stdout + proc.stderr)[-3000:]
    up = json.loads((out / "up.json").read_text())
    assert up["mission_started"], tail
    summary = json.loads((out / "summary.json").read_text())
    run = summary["field"]
    assert run["min_separation_m"] is not None
    if up["result"].startswith("degraded"):  # an overloaded machine: no evidence either way
        pytest.skip(f"the plant fell behind real time: {up['result'][:120]}")
    assert proc.returncode == 0, tail
    assert run["min_separation_m"] >= sc.safety.min_separation_m, (run["min_separation_m"],
                                                                    run["min_separation_pair"])
    assert not run["contacts"]
    assert run["final"]["max_delta_norm"] < 0.05
    # every follower had to give way, and said so (events in the recording)
    assert run["safety"]["agents_intervening"] == sc.n_agents
    assert run["safety"]["interventions"] >= sc.n_agents
