"""docs/deployment.md's "Across several machines" as a deployment: three hosts (network
namespaces on a bridged LAN, ground/launch/netns_hosts.py), a router on each connected to
host A's, the plant, the leader, the recorder and followers 1-2 on A, followers 3-5 on B
talking MAVLink over UDP across the LAN to A's plant, the monitor on C. Example 1 must fly:
exchanges commit between agents on different hosts, the formation converges, and the
monitor on C sees every agent, the leader and the plant's truth. Root only (``ip netns``)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from ground.launch.netns_hosts import Lan, figures, fly_multihost, netns_unavailable, recipe
from tests.conftest import ROOT, SCENARIOS

PENTAGON = str(SCENARIOS / "pentagon.toml")
SPLIT = {"A": (1, 2), "B": (3, 4, 5)}
MISSION_S = 10.0  # Example 1's duration_s


@pytest.fixture(scope="module")
def netns() -> None:
    why = netns_unavailable()
    if why:
        pytest.skip(f"multi-host deployment needs network namespaces: {why}")


def _doc_commands() -> dict[str, list[list[str]]]:
    """The shell block of docs/deployment.md's "Across several machines": per host (from
    its ``# host X (...)`` comment), the goalswap commands in order."""
    text = (ROOT / "docs" / "deployment.md").read_text()
    section = text.split("## Across several machines", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "no ```sh block in the section"
    out: dict[str, list[list[str]]] = {}
    host = None
    for line in block.group(1).replace("\\\n", " ").splitlines():
        if m := re.match(r"# host (\w+) ", line):
            host = m.group(1)
            out[host] = []
        elif line.startswith("goalswap "):
            assert host is not None, line
            out[host].append(shlex.split(line, comments=True)[1:])
    return out


def test_the_docs_recipe_is_the_one_the_test_runs() -> None:
    lan = Lan(("A", "B", "C"))  # addresses only: nothing is built
    run = recipe("scenarios/pentagon.toml", "multihost", lan, SPLIT, MISSION_S,
                 Path("runs/multihost/recording.mcap"))
    want: dict[str, list[list[str]]] = {}
    for _, host, argv in run:
        want.setdefault(host, []).append(argv)
    assert _doc_commands() == want


@pytest.mark.integration
def test_a_failed_start_leaves_no_process_and_no_namespace(netns: None, tmp_path: Path) -> None:
    # a scenario file that does not exist: the routers come up, the plant exits at once
    run = fly_multihost(str(tmp_path / "missing.toml"), tmp_path, SPLIT, start_timeout_s=30)
    assert run.problems and run.died_early, run.problems
    assert "plant" in run.died_early or any(n.startswith("agent") for n in run.died_early)
    assert run.namespaces_left == []
    assert set(run.codes) >= {"router@A", "router@B", "router@C"}
    assert all(code is not None for code in run.codes.values()), run.codes  # none SIGKILLed


@pytest.mark.integration
def test_example1_flies_across_three_hosts(netns: None, tmp_path: Path) -> None:
    run = fly_multihost(PENTAGON, tmp_path, SPLIT, mission_s=MISSION_S)
    logs = {n: (tmp_path / "logs" / f"{n}.log").read_text(errors="replace")[-1500:]
            for n in run.codes}
    assert not run.problems, (run.problems, logs)
    assert run.namespaces_left == []
    assert all(code == 0 for code in run.codes.values()), (run.codes, logs)
    # the agents on B flew their vehicles over the LAN: the plant learnt B's address
    plant_log = logs["plant"] + (tmp_path / "logs" / "plant.log").read_text()
    b_addr = run.hosts["B"].addr
    for i in SPLIT["B"]:
        assert f"vehicle {i} offboard link: peer {b_addr}:" in plant_log, i
    fig = figures(run, PENTAGON)
    # exchanges committed, at least one between agents on different hosts
    assert fig["n_swaps"] >= 1, fig["swaps"]
    assert fig["n_cross_host"] >= 1, fig["swaps"]
    assert sorted(fig["final_slot_of"]) == [0, 1, 2, 3, 4]  # a permutation
    # converged: after 10 s of Example 1 the lockstep sim has |delta| < 0.01 m; 0.05 m is
    # the bound the loopback tests use (tests/integration/test_up.py)
    assert max(fig["final_delta_m"]) < 0.05, fig["final_delta_m"]
    # the monitor on C (no process of the swarm there) saw all of it
    mon = fig["monitor"]
    assert mon["host"] == "C" and mon["running"] >= 5, mon
    assert mon["max_seen"] == 5 and mon["max_alive"] == 5, mon
    last = mon["last"]
    assert last["mission"]["t_s"] > MISSION_S - 2, last["mission"]
    assert {a["id"] for a in last["agents"]} == {1, 2, 3, 4, 5}
    # |delta| from the plant's truth (published on A), not only from the agents' beacons
    assert all(a["drift_src"] == "truth" for a in last["agents"]), last["agents"]
    assert last["swaps"] >= 1, last["swaps"]
    # the estimates of both hosts reached the recorder on A
    assert set(fig["est_latency_ms"]) == {"A", "B"}, fig["est_latency_ms"]
    assert not [n for n in run.codes if run.codes[n] is None]
