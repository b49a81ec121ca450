from __future__ import annotations

import pytest

from tests.integration.example1_up import Example1Up, fly_example1


@pytest.fixture(scope="session")
def example1_up(tmp_path_factory: pytest.TempPathFactory) -> Example1Up:
    """The one ``goalswap up`` of Example 1 that test_up's main-job checks and
    test_foxglove's live-view checks read (tests/integration/example1_up.py)."""
    return fly_example1(tmp_path_factory.mktemp("up"))
