"""Issue 10's bad inputs, run through the real ``goalswap`` console entry point as OS
processes: each must end at once with exit status 2 and one line on stderr that names the
option (or the scenario key) and the value — no traceback, no busy loop, no child started.

The processes are started together (they only parse and exit) and then awaited, so the
module costs about one interpreter start-up rather than one per case."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from ground.scenario_gen import generate

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
PENTAGON = ROOT / "scenarios/pentagon.toml"
TIMEOUT_S = 60.0  # an overloaded 2-core machine; each case needs about a second

# name -> (argv after ``goalswap``, words the one stderr line must hold)
CASES: dict[str, tuple[list[str], list[str]]] = {
    "beacon_zero": (["agent", str(PENTAGON), "--id", "1", "--beacon-hz", "0"],
                    ["--beacon-hz", "'0'", "[1, 1000] Hz"]),
    "beacon_negative": (["agent", str(PENTAGON), "--id", "1", "--beacon-hz", "-20"],
                        ["--beacon-hz", "'-20'"]),
    "beacon_above_rate": (["agent", str(PENTAGON), "--id", "1", "--beacon-hz", "500"],
                          ["--beacon-hz 500", "100 Hz"]),
    "rate_negative": (["agent", str(PENTAGON), "--id", "1", "--rate-hz", "-100"],
                      ["--rate-hz", "'-100'", "[1, 1000] Hz"]),
    "stale_nan": (["agent", str(PENTAGON), "--id", "1", "--stale-ms", "nan"],
                  ["--stale-ms", "'nan'"]),
    "swarm_slash": (["agent", str(PENTAGON), "--id", "1", "--swarm", "a/b"],
                    ["--swarm", "'a/b'", "'/'"]),
    "up_duration_nan": (["up", str(PENTAGON), "--duration", "nan"], ["--duration", "'nan'"]),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hygiene")
    text = PENTAGON.read_bytes()
    (d / "latin1.toml").write_bytes(text.replace(b"# Example 1", b"# Exemple \xe9", 1))
    (d / "fast.toml").write_bytes(text.replace(b"rate_hz = 100.0", b"rate_hz = 1e9", 1))
    (d / "big.toml").write_text(generate("grid", 200, 2), encoding="utf-8")
    return {"dir": d, **{p.stem: p for p in d.glob("*.toml")}}


def _file_cases(f: dict[str, Path]) -> dict[str, tuple[list[str], list[str]]]:
    run = f["dir"] / "big-run"
    return {
        "sim_latin1": (["sim", str(f["latin1"]), "--out", str(f["dir"] / "o")],
                       [str(f["latin1"]), "not UTF-8", "byte 0xe9 at offset"]),
        "agent_latin1": (["agent", str(f["latin1"]), "--id", "1"],
                         [str(f["latin1"]), "not UTF-8"]),
        "up_fast": (["up", str(f["fast"]), "--headless", "--out", str(f["dir"] / "u")],
                    ["[control.rate_hz]", "[1, 1000]", "1000000000.0"]),
        "up_200": (["up", str(f["big"]), "--headless", "--out", str(run)],
                   ["200 followers", "at most 40"]),
    }


@pytest.fixture(scope="module")
def results(files: dict[str, Path]) -> Iterator[dict[str, tuple[int, str]]]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = {name: subprocess.Popen([sys.executable, "-m", "ground.cli", *argv], cwd=ROOT,
                                    env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, text=True)
             for name, (argv, _) in {**CASES, **_file_cases(files)}.items()}
    out: dict[str, tuple[int, str]] = {}
    try:
        for name, p in procs.items():
            _, err = p.communicate(timeout=TIMEOUT_S)
            out[name] = (p.returncode, err)
        yield out
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()


def _check(result: tuple[int, str], words: list[str]) -> None:
    rc, err = result
    assert "Traceback" not in err, err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), err  # one line
    assert err.startswith("goalswap "), err
    for w in words:
        assert w in err, (w, err)


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_option_is_one_line_exit_2(results: dict[str, tuple[int, str]], name: str):
    _check(results[name], CASES[name][1])


@pytest.mark.parametrize("name", ["sim_latin1", "agent_latin1", "up_fast", "up_200"])
def test_bad_scenario_is_one_line_exit_2(results: dict[str, tuple[int, str]],
                                         files: dict[str, Path], name: str):
    _check(results[name], _file_cases(files)[name][1])


def test_up_refuses_200_followers_before_starting_anything(
        results: dict[str, tuple[int, str]], files: dict[str, Path]):
    rc, err = results["up_200"]
    assert rc == 2
    run = files["dir"] / "big-run"
    assert not run.exists()  # no run directory, so no logs/: no child was ever started
    assert "starting" not in err and "router" not in err
