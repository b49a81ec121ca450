"""``goalswap up`` when two vehicles touch: two followers swap sides head-on with the
collision filter off, the plant reports the contact, and the run's verdict is a collision
(exit 1), live, in up.json and in summary.json."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ground.launch.processes import free_tcp_port, free_udp_offset

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
# the lockstep sim of this scenario (at rest, 100 Hz) has the pair 1.1 cm apart at 0.89 s:
# 2.5 s of mission leave 1.6 s for the field's contact to come later (was 4 s)
FLIGHT_S = 2.5
HEAD_ON = """
name = "headon"
description = "two followers swap sides head-on with the collision filter off"
dim = 2
seed = 1
duration_s = 6.0
[slots]
goals = [[1.0, 0.0], [-1.0, 0.0]]
[graph]
edges = [[1, 2]]
leader_linked = [1, 2]
[leader]
[control]
k1 = 1.0
k2 = 2.0
gamma = [1.0, 10.0, 10.0]
rate_hz = 100.0
estimator_init = "leader"
[assignment]
enabled = false
period_s = 0.1
comm_range_m = 5.0
[initial]
positions = [[-1.0, 0.0], [1.0, 0.0]]
[plant]
model = "double_integrator"
[safety]
enabled = false
"""


def test_a_contact_makes_the_run_a_collision(tmp_path: Path) -> None:
    scen = tmp_path / "headon.toml"
    scen.write_text(HEAD_ON)
    out = tmp_path / "run"
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "ground.cli", "up", str(scen), "--headless", "--out", str(out),
           "--router-port", str(port), "--port-offset", str(free_udp_offset(2, gcs=True)),
           "--swarm", f"hc{port}", "--duration", str(FLIGHT_S), "--no-figures"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=150)
    meta = json.loads((out / "up.json").read_text())
    assert meta["mission_started"], proc.stderr[-3000:]
    assert proc.returncode == 1, proc.stderr[-3000:]
    m = re.fullmatch(r"collision: vehicles 1 and 2 at t = (-?[0-9.]+) s \(([0-9.e-]+) m\)"
                     r"( \(.*\))?", meta["result"])
    assert m is not None, meta["result"]
    assert 0.0 < float(m.group(1)) < FLIGHT_S and float(m.group(2)) < 0.2
    assert "WARNING CONTACT: vehicles 1 and 2" in proc.stderr  # said live
    assert f"({meta['result']})" in proc.stderr  # the last line names the verdict
    assert meta["contacts"][0]["vehicles"] == [1, 2]
    field = json.loads((out / "summary.json").read_text())["field"]
    assert field["n_contacts"] >= 1 and field["contacts"][0]["vehicles"] == [1, 2]
    assert field["min_separation_pair"] == [1, 2] and field["min_separation_m"] < 0.2
    assert "CONTACT: vehicles 1 and 2" in (out / "logs" / "plant.log").read_text()
