from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from gscommon.scenario import Scenario, load_scenario

# The README's test command draws the same hypothesis examples on every run (derandomized),
# so CI passes or fails on the code, not on the day's draw; `GOALSWAP_HYPOTHESIS=explore`
# draws new ones (what found the partition cases in docs/swap-protocol.md; some are open).
settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("explore" if os.environ.get("GOALSWAP_HYPOTHESIS") == "explore"
                      else "fixed")

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def pentagon() -> Scenario:
    return load_scenario(SCENARIOS / "pentagon.toml")


@pytest.fixture(scope="session")
def sphere14() -> Scenario:
    return load_scenario(SCENARIOS / "sphere14.toml")
