"""The field's processes run numpy and scipy with one BLAS thread (ground/cli.py): no
OpenBLAS workers spinning beside the follower's tick at mission start."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_PROBE = """
import os, sys
from ground import cli
assert cli.main(["agent", "--help"]) == 0  # imports the follower: numpy, scipy, zenoh
import numpy as np, scipy.linalg as sl
a = np.random.default_rng(0).random((200, 200))
sl.expm(a @ a * 1e-3)  # big enough to use BLAS workers if there are any
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(sum(n == "python" or n.startswith("python") for n in names), file=sys.stderr)
"""


def _python_threads(extra_env: dict[str, str]) -> int:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env.update(extra_env)
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, timeout=60, check=True)
    return int(out.stderr.strip().splitlines()[-1])


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
def test_a_follower_runs_one_blas_thread_unless_the_user_asks_for_more():
    assert _python_threads({}) == 1  # the main thread only
    if (os.cpu_count() or 1) >= 2:
        assert _python_threads({"OPENBLAS_NUM_THREADS": "2"}) > 1  # a user's value wins
