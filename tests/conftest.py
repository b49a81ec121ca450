from __future__ import annotations

from pathlib import Path

import pytest

from gscommon.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def pentagon() -> Scenario:
    return load_scenario(SCENARIOS / "pentagon.toml")


@pytest.fixture(scope="session")
def sphere14() -> Scenario:
    return load_scenario(SCENARIOS / "sphere14.toml")
