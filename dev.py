#!/usr/bin/env python3
"""Bootstrap and task runner: needs nothing but Python 3.11+.

    python3 dev.py demo     # create .venv if missing, install, fly Example 1 as real processes
                            # (goalswap up: router, plant, leader, 5 followers, live monitor)
    python3 dev.py paper    # the paper's Examples 1 and 2 in the lockstep simulator, figures
    python3 dev.py test     # create .venv if missing, install test extras, lint, types,
                            # import-layering contracts (lint-imports), tests
    python3 dev.py faults   # the fault campaign (docs/faults.md), the attack replays
    python3 dev.py faults --soak 100 [--seed S]   # 100 random faults, a summary table
    python3 dev.py fuzz [--n N] [TARGET ...]   # fuzz every network decoder, N inputs each
                            # (default 1e5; atheris, coverage-guided): docs/deployment.md
    python3 dev.py docker   # build the image, fly Example 1 in docker compose, clean up
                            # (root; starts a private dockerd if none runs): docs/deployment.md

The venv is (re)installed whenever pyproject.toml changes (a hash stamp in .venv).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")


def ensure_venv(extras: str) -> None:
    if sys.version_info < (3, 11):  # noqa: UP036 - dev.py runs under any system python
        sys.exit(f"goalswap needs Python >= 3.11, this is {sys.version.split()[0]}")
    if not PY.exists():
        print(f"[dev] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True, clear=True).create(VENV)
    # one stamp "<pyproject hash>:<extras>" per install; an install with more extras of the
    # same pyproject.toml serves one with fewer (demo after test installs nothing)
    base = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    want = f"{base}:{extras}"
    stamp = VENV / ".goalswap-installed"
    have = stamp.read_text().split() if stamp.exists() else []
    need = set(filter(None, extras.split(",")))
    for h in have:
        b, _, ex = h.partition(":")
        if b == base and need <= set(filter(None, ex.split(","))):
            return
    print(f"[dev] installing goalswap[{extras}] into {VENV}", flush=True)
    pip = [str(PY), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["install", "-U", "pip"], check=True)
    spec = f".[{extras}]" if extras else "."
    subprocess.run(pip + ["install", "-e", spec], check=True, cwd=ROOT)
    stamp.write_text(" ".join(have + [want]))


def run(cmd: list[str]) -> int:
    print("[dev] $ " + " ".join(cmd), flush=True)
    return subprocess.call(cmd, cwd=ROOT)


def main(argv: list[str]) -> int:
    task = argv[0] if argv else "help"
    rest = argv[1:]
    if task == "demo":
        ensure_venv("")
        return run([str(BIN / "goalswap"), "up", "scenarios/pentagon.toml", "--out",
                    "runs/example1-field", *rest])
    if task == "paper":
        ensure_venv("")
        rc = run([str(BIN / "goalswap"), "sim", "scenarios/pentagon.toml", "--compare",
                  "--out", "runs/example1"])
        return rc or run([str(BIN / "goalswap"), "sim", "scenarios/sphere14.toml", "--compare",
                          "--out", "runs/example2"])
    if task == "test":
        ensure_venv("test")
        for cmd in ([str(BIN / "ruff"), "check", "."], [str(BIN / "mypy")],
                    [str(BIN / "lint-imports")]):
            if run(cmd) != 0:
                return 1
        rc = run([str(PY), "-m", "pytest", "-q", *rest])
        return 0 if rc == 5 else rc  # 5 = no tests collected
    if task == "faults":
        ensure_venv("test")
        if rest[:1] == ["--soak"]:
            return run([str(PY), "bench/fault_soak.py", "--n", *rest[1:]])
        return run([str(PY), "-m", "pytest", "-q", "-s", "-m", "faults",
                    "tests/integration/test_faults.py", "tests/integration/test_attacks.py",
                    *rest])
    if task == "docker":
        ensure_venv("test")
        return run([str(PY), "-m", "pytest", "-q", "-s", "-m", "docker", "tests/docker",
                    *rest])
    if task == "fuzz":
        ensure_venv("test,fuzz")
        return run([str(PY), "tests/fuzz/campaign.py", *rest])
    print(__doc__)
    return 0 if task == "help" else 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
