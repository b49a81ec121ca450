"""goalswap record as a child process beside a real 5-agent swarm (loopback): SIGTERM it,
read the file with the mcap reader, turn it into summary.json + figures with goalswap plot.

The swarm is tests/integration/test_field_swarm.py's (one swarm start for both: the recorder
runs beside Example 1 for its first 8 s, garbage on ctl/4 among the other hostile input);
the checks of the file and of the plot are here, and a recorder without a router."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from ground.launch.processes import Procs, free_tcp_port
from ground.recording.plot import main as plot_main
from ground.recording.schemas import KINDS
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.integration

FLIGHT_S = 6.0  # mission seconds the recording must at least hold


def check_recording_file(out, root, swarm, rate_hz):
    """A complete MCAP file: summary, statistics, indexes, every kind and key, metadata."""
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes
        kinds = {s.name.removeprefix("goalswap.") for s in summary.schemas.values()}
        # every kind the swarm published (nobody sent a command, so no Command/CommandAck)
        assert kinds >= set(KINDS) - {"Command", "CommandAck"} | {"Liveliness"}, kinds
        topics = {c.topic for c in summary.channels.values()}
        for key in ["leader/state", *(f"ctl/{i}" for i in range(1, 6)),
                    *(f"telemetry/{i}" for i in range(1, 6)),
                    *(f"truth/{i}" for i in range(1, 6)), "events/leader"]:
            assert f"{root}/{key}" in topics, key
        assert f"_raw/{root}/ctl/4" in topics
        assert any(t.startswith(f"{root}/est/") for t in topics)
        assert any(t.startswith(f"{root}/swap/") for t in topics)
        counts = summary.statistics.channel_message_counts
        by_topic = {c.topic: counts.get(cid, 0) for cid, c in summary.channels.items()}
        mission = by_topic[f"{root}/ctl/1"] / rate_hz
        assert mission > FLIGHT_S  # ~100 Hz of ctl per agent for the whole recording
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["goalswap"]["swarm"] == swarm
        assert [a.name for a in reader.iter_attachments()] == ["scenario.toml"]


def check_plot(run_dir, out, procs):
    """goalswap plot turns the recording into summary.json and figures a user can trust."""
    assert plot_main([str(run_dir), "--quiet"]) == 0
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["schema"] == "goalswap.summary/1" and s["mode"] == "field"
    f = s["field"]
    t, v = np.asarray(f["series"]["t"]), np.asarray(f["series"]["V"])
    assert t[-1] > FLIGHT_S - 0.5
    # what a user sees on lyapunov.png: V falls by orders of magnitude (sim: 0.5 -> 1e-4)
    assert v[t > FLIGHT_S - 1.0].max() < 0.05 * v[t < 0.5].max(), (v[:5], v[-5:])
    # every committed swap the agents reported is in the summary (whether the protocol
    # commits one in a given 6 s flight is the protocol's business, not the recorder's)
    from ground.recording.reader import load_recording

    reported = {e.data.get("txn") for _, e in load_recording(out).events if e.kind == "swap"}
    assert f["n_swaps"] == len(reported)
    # every exchange the agents committed held Algorithm 1's criterion on their own data
    # (e_new < e_cur, the partner's vote), and the exchanges together lower V as rebuilt
    # from the recording at the commits. Not each one: the commit lands 20-100 ms after the
    # partner's evaluation, so a late exchange can have lost its margin by then
    for sw in f["swaps"]:
        assert sw["e_new"] < sw["e_cur"], sw
        assert 0 < sw["V_after"] < 1e3 and 0 < sw["V_before"] < 1e3, sw
    if f["swaps"]:
        gain = sum(sw["V_before"] - sw["V_after"] for sw in f["swaps"])
        assert gain > 0, [(sw["t"], sw["V_before"], sw["V_after"]) for sw in f["swaps"]]
    assert f["final"]["max_delta_norm"] < 0.05
    for name in ("swaps.png", "formation.png", "lyapunov.png", "formation_error.png"):
        assert (run_dir / name).stat().st_size > 5000, (name, f["n_swaps"], _swap_lines(procs))


def _swap_lines(procs: Procs) -> list[str]:
    """The agents' swap log lines (what to read when a run committed none)."""
    return [ln[24:220] for i in range(1, 6) for ln in procs.log(f"agent{i}").splitlines()
            if "swap" in ln][:40]


def test_record_exits_with_a_one_line_error_without_a_router(tmp_path):
    """... and creates nothing: not the file, nor the missing directories of --out."""
    port = free_tcp_port()
    out = tmp_path / "new" / "dir" / "r.mcap"
    p = subprocess.run([sys.executable, "-m", "ground.cli", "record", "--out", str(out),
                        "--zenoh", f"tcp/127.0.0.1:{port}", "--duration", "1"],
                       capture_output=True, text=True, timeout=30,
                       cwd=SCENARIOS.parent)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "cannot open a zenoh client session" in p.stderr
    assert not out.exists() and not (tmp_path / "new").exists()


def test_record_makes_the_missing_directories_of_out_once_the_session_is_up(tmp_path):
    from agent.runtime.zsession import open_session
    from ground.recording.record import record

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session("router", connect=[], listen=[ep])
    try:
        out = tmp_path / "new" / "dir" / "r.mcap"
        record(out, swarm="mk", connect=(ep,), duration_s=0.3)
        with open(out, "rb") as f:
            assert make_reader(f).get_summary() is not None  # a complete, empty recording
    finally:
        router.close()
