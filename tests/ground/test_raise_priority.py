"""ground.launch.processes.raise_priority: the router (and up's plant) run at nice -10, for
the process and, since every child has a session (an autogroup) of its own, for its
autogroup; without the privilege it says so by returning False and changes nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ground.launch.processes import raise_priority


def test_a_child_in_its_own_session_gets_nice_minus_10_for_itself_and_its_autogroup():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"],
                             start_new_session=True)
    try:
        done = raise_priority(child.pid, 10)
        auto = Path(f"/proc/{child.pid}/autogroup")
        assert done or os.geteuid() != 0 or not auto.exists() or not _may_renice()
        if done:
            assert os.getpriority(os.PRIO_PROCESS, child.pid) == -10
            assert auto.read_text().split()[-1] == "-10"
        else:
            assert os.getpriority(os.PRIO_PROCESS, child.pid) >= 0
    finally:
        child.kill()
        child.wait(5)


def _may_renice() -> bool:
    """Whether this process may lower a nice value (root with CAP_SYS_NICE)."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(5)"])
    try:
        os.setpriority(os.PRIO_PROCESS, child.pid, -1)
        return True
    except OSError:
        return False
    finally:
        child.kill()
        child.wait(5)


def test_a_process_that_is_gone_is_reported_not_raised():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait(5)
    assert raise_priority(child.pid) is False
