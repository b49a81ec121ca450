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
EXPLORE = os.environ.get("GOALSWAP_HYPOTHESIS") == "explore"
settings.load_profile("explore" if EXPLORE else "fixed")


def examples(n: int) -> int:
    """``max_examples`` for a property test whose examples are costly: all ``n`` when
    exploring (GOALSWAP_HYPOTHESIS=explore, new draws), a third of them (at least 30) in the
    fixed profile of ``dev.py test``, whose draws are the same every run and so find nothing
    new from a second run on; keeps that command near its time budget (README, Tests)."""
    return n if EXPLORE else max(30, n // 3)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def pentagon() -> Scenario:
    return load_scenario(SCENARIOS / "pentagon.toml")


@pytest.fixture(scope="session")
def sphere14() -> Scenario:
    return load_scenario(SCENARIOS / "sphere14.toml")
