"""close_or_exit: a zenoh close that never returns ends the process with its exit code
instead of leaving it for a supervisor to SIGKILL (a router's close can hang under SIGTERM)."""

from __future__ import annotations

import subprocess
import sys
import time

from tests.conftest import ROOT

_SCRIPT = """
import sys, threading, time
from agent.runtime.zsession import close_or_exit

class Hangs:
    def close(self):
        threading.Event().wait()  # never returns

class Closes:
    closed = False
    def close(self):
        Closes.closed = True

ok = Closes()
close_or_exit(ok, "t", timeout_s=5.0)
assert Closes.closed
print("closed", flush=True)
close_or_exit(Hangs(), "goalswap t", timeout_s=0.5, code=int(sys.argv[1]))
print("not reached", flush=True)
"""


def test_a_hanging_close_ends_the_process_with_its_code():
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", _SCRIPT, "3"], cwd=ROOT, capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 3, r.stderr
    assert r.stdout.split() == ["closed"]
    assert "goalswap t: zenoh session close did not return within 0.5 s; exiting" in r.stderr
    assert time.monotonic() - t0 < 20
