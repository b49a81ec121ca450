"""The fault campaign (issue 10, docs/faults.md): a real swarm on loopback per case
(``goalswap up --headless`` with a recording), one fault injected at a chosen mission time,
the invariants checked from the recording (ground/faults/invariants.py) and up's status.

Marked ``faults``: ``python3 dev.py faults`` runs them all (a few minutes); ``dev.py test``
runs only the ``faults_smoke`` subset. Each case is bounded (its ``--duration`` + 90 s)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ground.faults.cases import CASES
from ground.faults.harness import run_case
from ground.faults.netns import netns_unavailable, run_partition_case
from tests.conftest import SCENARIOS

PENTAGON = str(SCENARIOS / "pentagon.toml")
SMOKE = ("loss30",)  # passes on today's main and exercises injection + every check

# only the smoke case is also `integration`: `pytest -m integration` (which overrides the
# addopts' marker expression) must not start the whole campaign
pytestmark = pytest.mark.faults


# Open problems the campaign shows (docs/faults.md, "Open"): reported, not hidden — a case
# listed here still runs, prints its figures and counts as XPASS when it passes. The two
# kills in an exchange left it on the faults branch (dead vehicles predicted along their
# braking path, 2026-12-24: 8/8 runs at 14 s passed, none closer than 0.229 m to the dead
# vehicle; docs/faults.md, "Dead vehicles").
KNOWN_OPEN: dict[str, str] = {}


def _param(name: str) -> object:
    marks: list[pytest.MarkDecorator] = []
    if name in SMOKE:
        marks += [pytest.mark.faults_smoke, pytest.mark.integration]
    if name in KNOWN_OPEN:
        marks.append(pytest.mark.xfail(reason=KNOWN_OPEN[name], strict=False))
    return pytest.param(name, marks=marks)


@pytest.mark.parametrize("name", [_param(n) for n in CASES])
def test_fault_case(name: str, tmp_path: Path) -> None:
    r = run_case(CASES[name], tmp_path, PENTAGON)
    print(r.line())
    assert r.ok, r.line() + f"\n(run directory {r.run_dir})"


def test_partition_that_heals(tmp_path: Path) -> None:
    why = netns_unavailable()
    if why:
        pytest.skip(f"network partition case: {why}")
    r = run_partition_case(tmp_path, PENTAGON)
    print(r.line())
    assert r.ok, r.line() + f"\n(run directory {r.run_dir})"
