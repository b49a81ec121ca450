"""The CLI as a user meets it: a real ``python -m sim_plant`` process on loopback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from plant_client import Client
from plant_scenarios import scenario_text_di2

from sim_plant.cli import _options, build_parser, main

ROOT = Path(__file__).resolve().parents[2]
OFFSET = 11000  # offboard 25580+i -> 25540+i, GCS 29570+i -> 25550


def _spawn(*args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MAVLINK20="1")
    return subprocess.Popen([sys.executable, "-m", "sim_plant", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _first_heartbeat(proc: subprocess.Popen[str], c: Client, timeout_s: float = 10.0) -> Any:
    """The plant's first HEARTBEAT (interpreter start-up included); if the process dies
    first, fail with its stderr instead of a bare timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            _, err = proc.communicate(timeout=5)
            raise AssertionError(f"plant exited with {proc.returncode}: {err.strip()}")
        m = c.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if m is not None:
            return m
    raise AssertionError(f"no HEARTBEAT from the plant within {timeout_s} s")


def test_bad_scenario_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndim = 4\n')
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.toml" in err and "dim" in err and "Traceback" not in err
    assert len(err.splitlines()) == 1
    assert main([str(tmp_path / "missing.toml")]) == 2


def test_bad_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text(scenario_text_di2(2))
    assert main([str(scen), "--vehicles", "3"]) == 2
    assert "not in 1..2" in capsys.readouterr().err
    assert main([str(scen), "--signing-key", str(tmp_path / "nokey")]) == 2
    assert "signing key" in capsys.readouterr().err
    assert main([str(scen), "--com-obl-rc-act", "6"]) == 2  # Terminate: not simulated
    err = capsys.readouterr().err
    assert "COM_OBL_RC_ACT 6 (Terminate)" in err and len(err.strip().splitlines()) == 1
    assert main([str(scen), "--com-obl-rc-act", "0", "--nav-rcl-act", "0"]) == 2
    assert "NAV_RCL_ACT 0 (Disabled)" in capsys.readouterr().err


def test_offboard_loss_options_reach_every_vehicle() -> None:
    args = build_parser().parse_args(["s.toml", "--com-obl-rc-act", "0", "--nav-rcl-act", "3",
                                      "--offboard-loss-latch"])
    cfg = _options(args, 2).commander
    assert (cfg.com_obl_rc_act, cfg.nav_rcl_act, cfg.offboard_loss_latch) == (0, 3, True)
    default = _options(build_parser().parse_args(["s.toml"]), 2).commander
    assert (default.com_obl_rc_act, default.nav_rcl_act, default.offboard_loss_latch) == (
        5, 2, False)


@pytest.mark.integration
def test_real_process_serves_mavlink_and_stops_on_sigterm(tmp_path: Path) -> None:
    scen = tmp_path / "di2.toml"
    scen.write_text(scenario_text_di2(2))
    key = tmp_path / "key.txt"
    key.write_text("correct horse battery staple\n")
    proc = _spawn(str(scen), "--port-offset", str(OFFSET), "--hover-altitude-m", "3",
                  "--signing-key", f"2={key}", "--log-level", "warning")
    clients: list[Client] = []
    try:
        c1 = Client(14540 + OFFSET)
        clients.append(c1)
        hb = _first_heartbeat(proc, c1)
        assert (hb.get_srcSystem(), hb.type, hb.autopilot) == (1, 2, 12)
        lpn = c1.wait("LOCAL_POSITION_NED", timeout_s=2.0)
        assert lpn.z == pytest.approx(-3.0)  # 2-D vehicles fly at --hover-altitude-m
        assert c1.command(400, 1) == 0
        c1.wait("HEARTBEAT", lambda m: m.base_mode & 128, timeout_s=2.5)
        # vehicle 2 signs (passphrase key file, hashed like MAVProxy's `signing setup`)
        import hashlib
        c2 = Client(14541 + OFFSET, signing_key=hashlib.sha256(
            b"correct horse battery staple").digest())
        clients.append(c2)
        assert c2.wait("HEARTBEAT", timeout_s=2.5).get_signed()
        assert c2.command(400, 1, target=2) == 0
        # a second plant on the same ports: clear one-line error, exit code 2
        dup = _spawn(str(scen), "--port-offset", str(OFFSET))
        _, dup_err = dup.communicate(timeout=20)
        assert dup.returncode == 2
        assert "already in use" in dup_err and "Traceback" not in dup_err
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        proc.wait(timeout=5)
        assert proc.returncode == 0 and time.monotonic() - t0 < 5
    finally:
        for c in clients:
            c.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        out, err = proc.communicate(timeout=5)
    assert "Traceback" not in err


@pytest.mark.integration
def test_sigint_stops_cleanly(tmp_path: Path) -> None:
    scen = tmp_path / "di2.toml"
    scen.write_text(scenario_text_di2(1))
    proc = _spawn(str(scen), "--port-offset", str(OFFSET + 100), "--no-gcs")
    try:
        c = Client(14540 + OFFSET + 100)
        try:
            _first_heartbeat(proc, c)
        finally:
            c.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=5)
        assert proc.returncode == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=5)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err


def test_px4_port_convention_collision_beyond_40_vehicles_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "many.toml"
    scen.write_text(scenario_text_di2(41))
    assert main([str(scen), "--port-offset", "12000"]) == 2
    err = capsys.readouterr().err
    assert "vehicle 41 would send to UDP" in err and "--offboard-remote-port" in err
