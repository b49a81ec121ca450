from __future__ import annotations

from collections.abc import Callable

import pytest

from ground.sim.engine import LockstepSim, RunResult, SimConfig
from gscommon.scenario import Scenario


@pytest.fixture(scope="session")
def pentagon_run(pentagon: Scenario) -> Callable[[SimConfig], RunResult]:
    """Example 1 in the lockstep simulator, one run per configuration for the session: the
    same runs recur across these modules (seeds 0-9 with and without assignment in
    test_examples, the runs without in test_policies, those with the filter in
    test_safety_sim). A run is deterministic in (scenario, config); the tests only read it."""
    runs: dict[SimConfig, RunResult] = {}

    def run(cfg: SimConfig) -> RunResult:
        if cfg not in runs:
            runs[cfg] = LockstepSim(pentagon, cfg).run()
        return runs[cfg]

    return run
