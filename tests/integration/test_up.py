"""``goalswap up`` as a user runs it: the README's main-job command (headless, shortened),
a field-vs-simulation comparison on the same initial conditions, and the stop paths
(Ctrl-C, a follower killed in flight)."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ground.launch.processes import port_bound
from tests.integration.example1_up import FLIGHT_S, PENTAGON, Example1Up
from tests.integration.example1_up import up_cmd as _up_cmd

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): count it as gone only once reaped by its parent
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def field_run(example1_up: Example1Up) -> tuple[Path, subprocess.CompletedProcess[str]]:
    # the README's main job as a user in a terminal runs it, from a directory that is not
    # the repository's, with relative paths (the session's one run of Example 1, which
    # test_foxglove watches live too: tests/integration/example1_up.py)
    return example1_up.run_dir, example1_up.proc


def test_main_job_flies_records_and_leaves_nothing_behind(field_run):
    out, proc = field_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    meta = json.loads((out / "up.json").read_text())
    assert meta["mission_started"] and meta["result"] == "ok", meta["result"]
    names = {"router", "plant", "recorder", "foxglove", "leader",
             *(f"agent{i}" for i in range(1, 6))}
    assert set(meta["exit_codes"]) == names
    assert all(code == 0 for code in meta["exit_codes"].values()), meta["exit_codes"]
    assert not meta["died"] and not meta["ports_still_bound"]
    # no process of the swarm is left, and no port of it is still bound
    assert not [n for n, pid in meta["pids"].items() if _alive(pid)]
    assert not port_bound(int(meta["router"].rsplit(":", 1)[1]))
    for name in names:
        assert (out / "logs" / f"{name}.log").stat().st_size > 0, name
    # swaps happened and the formation converged: after 8 s of Example 1 the lockstep sim
    # has |delta| < 0.02 m; the truth is sampled at 20 Hz while the leader moves at up to
    # 0.2 m/s, so 0.05 m bounds both (the same bound as tests/integration/test_field_swarm)
    summary = json.loads((out / "summary.json").read_text())
    field = summary["field"]
    assert field["n_swaps"] >= 1
    assert field["final"]["t"] > FLIGHT_S - 1.0
    assert field["final"]["max_delta_norm"] < 0.05, field["final"]
    assert sorted(field["final"]["slot_of_agent"]) == [1, 2, 3, 4, 5]
    for fig in ("swaps.png", "lyapunov.png", "formation_error.png"):
        assert (out / fig).stat().st_size > 10_000, fig
    # the recording is a readable MCAP with a schema on every channel
    from mcap.reader import make_reader

    with open(out / "recording.mcap", "rb") as f:
        summ = make_reader(f).get_summary()
    assert summ is not None
    topics = {ch.topic for ch in summ.channels.values()}
    assert any("/ctl/" in t for t in topics) and any("/truth/" in t for t in topics)
    assert all(ch.schema_id != 0 for ch in summ.channels.values() if "raw" not in
               ch.message_encoding)


def _profile_secrets(profile: Path) -> dict[str, bytes]:
    """Every secret of a profile, as the bytes that would betray it: each zenoh password,
    each MAVLink key (its hex, either case, and its 32 raw bytes), each private key's PEM
    body lines (base64) and its raw scalar."""
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.hazmat.primitives.serialization import load_pem_private_key

    out: dict[str, bytes] = {}
    for pw in sorted(profile.glob("roles/*/password")):
        out[f"password of {pw.parent.name}"] = pw.read_bytes().strip()
    for key in sorted(profile.glob("mavlink/*.key")):
        hexkey = key.read_text().strip()
        out[f"{key.name} (hex)"] = hexkey.lower().encode()
        out[f"{key.name} (HEX)"] = hexkey.upper().encode()
        out[f"{key.name} (raw)"] = bytes.fromhex(hexkey)
    for pem in [profile / "ca.key", *sorted(profile.glob("roles/*/key.pem"))]:
        name = str(pem.relative_to(profile))
        body = [ln for ln in pem.read_bytes().splitlines() if ln and not ln.startswith(b"-----")]
        for k, line in enumerate(body):
            if len(line) >= 16:  # a short last line is too short to be evidence of anything
                out[f"{name} line {k + 1}"] = line
        key_obj = load_pem_private_key(pem.read_bytes(), password=None)
        assert isinstance(key_obj, ec.EllipticCurvePrivateKey)
        out[f"{name} (raw scalar)"] = key_obj.private_numbers().private_value.to_bytes(32, "big")
    return out


def leaked(run_dir: Path, printed: str) -> list[str]:
    """Which of the run's profile secrets (RUN_DIR/secure) occur in any other file of the
    run directory (logs, up.json, summary.json, recording.mcap, figures) or in what up
    printed: "file: what"."""
    secrets = _profile_secrets(run_dir / "secure")
    n_roles = len(list((run_dir / "secure" / "roles").iterdir()))
    assert sum(k.startswith("password of") for k in secrets) == n_roles
    assert sum(k.endswith("(raw)") for k in secrets) == 5
    assert sum(k.endswith("(raw scalar)") for k in secrets) == n_roles + 1  # + the CA
    files = [p for p in sorted(run_dir.rglob("*")) if p.is_file() and
             (run_dir / "secure") not in p.parents]
    assert {"up.json", "summary.json", "recording.mcap"} <= {p.name for p in files}
    assert any(p.parent.name == "logs" for p in files)
    texts = {str(p.relative_to(run_dir)): p.read_bytes() for p in files}
    texts["up's stdout/stderr"] = printed.encode()
    return [f"{name}: {what}" for name, data in texts.items()
            for what, secret in secrets.items() if secret in data]


def test_a_secure_run_leaks_no_secret(field_run):
    """up flew with its throwaway profile in RUN_DIR/secure (secure by default): no password,
    MAVLink key or private key of it is in a log, up.json, summary.json, the recording or
    up's own output."""
    out, proc = field_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    meta = json.loads((out / "up.json").read_text())
    assert meta["secure"] is not None and (out / "secure" / "profile.json").exists()
    assert "tls/127.0.0.1:" in meta["router"]
    assert leaked(out, proc.stdout + proc.stderr) == []


# How late the field's first exchange may come after the protocol sim's from the same start.
# Measured (bench/bench_fidelity.py, 10 runs of Example 1 on the 2-core machine shared by
# four sessions): 0.005-0.089 s late. 0.3 s leaves room for a first transaction lost to a
# stalled loop and a retry at a later instant (period 0.05 s) on a loaded CI machine.
FIRST_EXCHANGE_LAG_S = 0.3


def test_compare_sim_prints_the_ratios_and_the_field_makes_the_sims_first_exchange(field_run):
    """``goalswap up --compare-sim``: the field/sim line at the end of the run, the same
    figures in summary.json, and the field commits the sim's first exchange (same pair) at
    most FIRST_EXCHANGE_LAG_S after it, with no exchange undone."""
    out, proc = field_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next((x for x in proc.stdout.splitlines() if x.startswith("compare-sim: ")), None)
    assert line is not None and "field/sim int sum|d|^2 = " in line, proc.stdout[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    cmp = summary["compare_sim"]
    ratio = cmp["integral_sum_delta_sq_ratio_field_over_sim"]
    assert ratio == pytest.approx(summary["field"]["integral_sum_delta_sq"]
                                  / summary["sim_protocol"]["integral_sum_delta_sq"])
    assert f"= {ratio:.3g}," in line
    field_sw = sorted(summary["field"]["swaps"], key=lambda s: s["t"])
    sim_sw = sorted(summary["sim_protocol"]["swaps"], key=lambda s: s["t"])
    assert sim_sw, "the protocol sim of Example 1 makes a first exchange"
    assert field_sw, f"the field made no exchange; the sim's first: {sim_sw[0]}"
    assert sorted(field_sw[0]["agents"]) == sorted(sim_sw[0]["agents"]), (field_sw, sim_sw)
    assert field_sw[0]["t"] - sim_sw[0]["t"] <= FIRST_EXCHANGE_LAG_S, (field_sw, sim_sw)
    assert cmp["field_swap_backs"] == [], cmp["field_swap_backs"]


def _sim_integral_v(tmp_path: Path, name: str, *args: str) -> tuple[float, dict]:
    out = tmp_path / name
    subprocess.run([sys.executable, "-m", "ground.cli", "sim", PENTAGON, "--control-rate", "100",
                    "--at-rest", "--duration", str(FLIGHT_S), "--no-figures", "--quiet",
                    "--out", str(out), *args], cwd=ROOT, check=True, timeout=120)
    summary = json.loads((out / "summary.json").read_text())
    run = summary["without_ga" if "--no-ga" in args else "with_ga"]
    return float(run["integral_V"]), run


def _integral(series: dict, t_end: float) -> float:
    t, v = np.asarray(series["t"]), np.asarray(series["V"])
    grid = np.linspace(0.0, t_end, 800)
    return float(np.trapezoid(np.interp(grid, t, v), grid))


def test_field_and_simulation_agree(field_run, tmp_path):
    """The same scenario and initial conditions (at rest, as the plant starts them) through
    the field and through ``goalswap sim`` at the field's 100 Hz.

    Which exchanges the protocol commits depends on message timing, so the field's int V
    must lie between 0.85 x the protocol's over a fast link and 1.3 x no assignment at all
    (the measurements behind the band: docs/architecture-notes.md, "How far the field may
    lie from the simulator"), and both must converge."""
    out, proc = field_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    field = json.loads((out / "summary.json").read_text())["field"]
    t_end = min(FLIGHT_S, float(field["series"]["t"][-1]))
    _, sim = _sim_integral_v(tmp_path, "fast", "--assignment", "protocol", "--delay-ms", "5")
    _, none = _sim_integral_v(tmp_path, "none", "--no-ga")
    int_f = _integral(field["series"], t_end)
    int_fast, int_none = _integral(sim["series"], t_end), _integral(none["series"], t_end)
    print(f"int V over {t_end:.2f} s: field {int_f:.4f}, sim protocol 5 ms {int_fast:.4f} "
          f"(ratio {int_f / int_fast:.3f}), sim without assignment {int_none:.4f}, "
          f"field swaps {[(s['t'], s['agents']) for s in field['swaps']]}")
    assert 0.85 * int_fast <= int_f <= 1.3 * int_none, (int_f, int_fast, int_none)
    vf = np.asarray(field["series"]["V"])
    vs = np.asarray(sim["series"]["V"])
    assert vf[-1] < 0.01 * vf.max() and vs[-1] < 0.01 * vs.max()


def test_ctrl_c_and_a_killed_follower(tmp_path):
    out = tmp_path / "run"
    cmd, swarm = _up_cmd(out, "--duration", "inf", "--no-record")
    proc = subprocess.Popen(cmd, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        started = False
        assert proc.stdout is not None
        while time.monotonic() < deadline and proc.poll() is None:
            ready, _, _ = select.select([proc.stdout], [], [], deadline - time.monotonic())
            if not ready:
                break
            line = proc.stdout.readline()  # the status lines are whole, flushed lines
            if line.startswith("t=") and "waiting" not in line:
                started = True
                break
        assert started, "the mission clock did not start"
        pids = _pids_of(swarm)
        os.kill(pids["agent3"], signal.SIGKILL)
        time.sleep(3.0)
        assert proc.poll() is None, "up stopped although the swarm should fly on"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "agent3 exited with code -9" in err, err[-2000:]
    assert "last log lines" in err
    meta = json.loads((out / "up.json").read_text())
    # a child died: the run failed, and up.json says what up printed and its exit code
    assert meta["result"].startswith("failed: agent3 died (exit -9) at t = "), meta["result"]
    # the verdict nests its clauses: a degraded note the kill caused (e.g. "out of formation:
    # agent 4 beaten") wraps the stop reason, so it need not be the very end
    assert "(stopped: SIGINT)" in meta["result"], meta["result"]
    assert meta["died"] == {"agent3": -9}
    assert proc.returncode == 1 == meta["exit_code"]
    others = {n: c for n, c in meta["exit_codes"].items() if n != "agent3"}
    assert all(c == 0 for c in others.values()), others
    assert not [n for n, pid in meta["pids"].items() if _alive(pid)]
    assert not meta["ports_still_bound"]


def _pids_of(swarm: str) -> dict[str, int]:
    """Followers and leader of a running ``up`` (up.json is written only at the end)."""
    pids: dict[str, int] = {}
    for d in Path("/proc").iterdir():
        try:
            cmd = [a.decode() for a in (d / "cmdline").read_bytes().split(b"\0")]
        except (OSError, NotADirectoryError):
            continue
        if "ground.cli" not in cmd or "--swarm" not in cmd or \
                cmd[cmd.index("--swarm") + 1] != swarm:
            continue
        if "agent" in cmd:
            pids[f"agent{cmd[cmd.index('--id') + 1]}"] = int(d.name)
        elif "leader" in cmd:
            pids["leader"] = int(d.name)
    return pids


def test_a_dead_leader_holds_the_followers_and_ends_the_run(tmp_path):
    """The mission clock dies with the leader, so --duration can never be reached: the
    followers hold (leader-loss failsafe) and up stops on its own a few seconds later."""
    out = tmp_path / "run"
    cmd, swarm = _up_cmd(out, "--duration", "inf")
    proc = subprocess.Popen(cmd, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for_mission(proc, 60), "the mission clock did not start"
        time.sleep(1.0)
        os.kill(_pids_of(swarm)["leader"], signal.SIGKILL)
        _, err = proc.communicate(timeout=40)  # up ends by itself
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "the leader died at t =" in err, err[-2000:]
    meta = json.loads((out / "up.json").read_text())
    assert meta["result"].startswith("failed: leader died (exit -9) at t = "), meta["result"]
    assert meta["died"] == {"leader": -9}
    assert proc.returncode == 1 == meta["exit_code"]
    # up said the followers hold only after it saw it (telemetry and the plant's truth)
    assert "the leader died: followers 1,2,3,4,5 hold (from telemetry and truth:" in err, \
        err[-2000:]
    assert meta["leader_death_check"].startswith("followers 1,2,3,4,5 hold")
    others = {n: c for n, c in meta["exit_codes"].items() if n != "leader"}
    assert all(c == 0 for c in others.values()), others
    assert not [n for n, pid in meta["pids"].items() if _alive(pid)]
    # every follower's vehicle was held by the failsafe before up stopped them
    from ground.recording.reader import load_recording

    held = {e.agent for _, e in load_recording(out / "recording.mcap").events
            if e.kind == "failsafe" and e.data.get("what") == "leader_lost"}
    assert held == {1, 2, 3, 4, 5}, held


def _wait_for_mission(proc: subprocess.Popen[str], timeout_s: float) -> bool:
    """Read up's status lines until the mission clock runs."""
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], deadline - time.monotonic())
        if not ready:
            return False
        line = proc.stdout.readline()  # the status lines are whole, flushed lines
        if line.startswith("t=") and "waiting" not in line:
            return True
    return False


def test_a_swarm_wide_failsafe_is_not_ok(tmp_path):
    """The leader hangs (SIGSTOP) for longer than its lease + --leader-loss-s: every follower
    holds on the leader-loss failsafe, then the leader goes on. No child died, yet the run
    must not say ok: degraded: swarm-wide failsafe, exit 4 (was ok, exit 0)."""
    out = tmp_path / "run"
    # 7 s: the leader goes on at about 4.5-5.5 s of mission time, with 1.5 s or more to fly
    cmd, swarm = _up_cmd(out, "--duration", "7", "--no-record")
    proc = subprocess.Popen(cmd, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for_mission(proc, 60), "the mission clock did not start"
        leader = _pids_of(swarm)["leader"]
        os.kill(leader, signal.SIGSTOP)
        time.sleep(4.5)  # 2 s lease + 1 s --leader-loss-s + telemetry to show the hold
        os.kill(leader, signal.SIGCONT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    meta = json.loads((out / "up.json").read_text())
    assert meta["result"].startswith("degraded: swarm-wide failsafe: every follower's vehicle "
                                     "failed safe (leader_lost) from t = "), meta["result"]
    assert proc.returncode == 4 == meta["exit_code"], err[-2000:]
    assert f"({meta['result']})" in err  # the last line says the same
    assert not meta["died"]
