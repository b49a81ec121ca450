"""Bounds on what a user may ask for, and the argparse ``type=`` checks that enforce them.

Every rate, period, duration, count and key option of every ``goalswap`` command goes
through one of these, so that ``--beacon-hz 0``, ``--rate-hz -100``, ``--stale-ms nan`` or
``--swarm a/b`` end in one line naming the option and the value (exit 2), never in a
traceback or a busy loop. The scenario loader (``gscommon/scenario.py``) uses the same
bounds for the same quantities. The numbers and why (also in docs/scenario-format.md):

* **control rate** 1..1000 Hz (``agent``/``leader --rate-hz``, ``[control] rate_hz``): a
  follower costs ~10 % of a core at 100 Hz (README benchmarks), so 1 kHz is one whole core
  per follower, the most one process can tick; below 1 Hz the vehicle's offboard failsafe
  (a setpoint stream of > 2 Hz) would trip anyway.
* **beacon rate** 1 Hz up to the control rate: the beacon goes out on control ticks, and a
  starting follower listens for a few beacon periods before it claims a slot (and the swap
  protocol's staleness is counted in beacon periods), so a slower beacon would leave it
  listening for many seconds.
* **physics rate** 10..10000 Hz (``plant --rate-hz``; ``[plant] physics_dt_s`` 1e-4..0.1 s):
  one loop pass of the plant takes tens of microseconds in Python.
* **durations** (``--duration``, ``duration_s``) at most a day, 86400 s, of mission or
  virtual time; **periods and timeouts** as each option says.
* **counts**: at most ``MAX_AGENTS`` = 2000 followers (loading a scenario builds the n x n
  pairwise goal-spacing matrix, 96 MB at 2000 in 3-D; a simulated step is O(n^2) too).
* **key segments** (``--swarm``, ``plant --truth``): one chunk of a zenoh key expression,
  at most 64 characters. Zenoh itself refuses ``#`` and ``?``, ``$`` outside ``$*``, takes
  ``*`` as a wildcard and ``/`` as the separator (so ``a/b`` would be two chunks); we also
  refuse ``@`` (a chunk starting with it is *verbatim*: wildcards never match it), empty
  names, whitespace and control characters (zenoh takes them; shells, logs and compose
  service names do not).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import NoReturn

__all__ = [
    "BEACON_DEFAULT_HZ",
    "BEACON_RATE_HZ",
    "CONTROL_RATE_HZ",
    "HOVER_ALTITUDE_M",
    "MAX_AGENTS",
    "MAX_DURATION_S",
    "MAX_GAIN",
    "MAX_SEED",
    "MAX_KEY_SEGMENT",
    "PHYSICS_RATE_HZ",
    "OneLineParser",
    "check_key_segment",
    "count",
    "duration_s",
    "in_range",
    "interval",
    "key_segment",
    "number",
    "port_number",
]

CONTROL_RATE_HZ = (1.0, 1000.0)
PHYSICS_RATE_HZ = (10.0, 10000.0)
BEACON_DEFAULT_HZ = 20.0
BEACON_RATE_HZ = (1.0, CONTROL_RATE_HZ[1])  # and at most the control rate in use
MAX_DURATION_S = 86400.0
HOVER_ALTITUDE_M = (0.0, 1000.0)  # a planar scenario's fixed altitude [m, z up]
MAX_AGENTS = 2000
MAX_SEED = 2**63 - 1  # what a TOML integer holds
MAX_GAIN = 1e4  # a typo bound (1e9 for 1e-9), not a stability check (the scenario makes that)
MAX_KEY_SEGMENT = 64
_KEY_FORBIDDEN = "/*$?#@"


def interval(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> str:
    """``[lo, hi]``, ``(lo, hi]``, ... as error messages and docs write ranges."""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def in_range(x: float, lo: float, hi: float, lo_open: bool = False,
             hi_open: bool = False) -> bool:
    """``x`` is finite and inside :func:`interval` (lo, hi, lo_open, hi_open)."""
    return (math.isfinite(x) and (x > lo if lo_open else x >= lo)
            and (x < hi if hi_open else x <= hi))


def number(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
           unit: str = "", what: str = "a number") -> Callable[[str], float]:
    """An argparse ``type=``: a finite float in [lo, hi] (``lo_open``/``hi_open``: without
    that end); the error names the range, the unit and the text given."""
    rng = interval(lo, hi, lo_open, hi_open) + (f" {unit}" if unit else "")

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {rng}, found {text!r}") \
                from None
        if not in_range(x, lo, hi, lo_open, hi_open):
            raise argparse.ArgumentTypeError(f"expected {what} in {rng}, found {text!r}")
        return x

    parse.__name__ = what  # argparse names the type in some messages
    return parse


def duration_s(hi: float = MAX_DURATION_S, *, allow_inf: bool = False) -> Callable[[str], float]:
    """An argparse ``type=``: seconds in (0, hi]; ``allow_inf`` also takes ``inf`` (until
    stopped)."""
    finite = number(0.0, hi, lo_open=True, unit="s", what="a duration")

    def parse(text: str) -> float:
        if allow_inf and text.strip().lower() in ("inf", "infinity"):
            return math.inf
        try:
            return finite(text)
        except argparse.ArgumentTypeError as exc:
            if allow_inf:
                raise argparse.ArgumentTypeError(f"{exc} (or inf)") from None
            raise

    parse.__name__ = "seconds"
    return parse


def count(lo: int, hi: int, what: str = "an integer") -> Callable[[str], int]:
    """An argparse ``type=``: an integer in lo..hi."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {lo}..{hi}, found {text!r}") \
                from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"expected {what} in {lo}..{hi}, found {text!r}")
        return n

    parse.__name__ = what
    return parse


def port_number(lo: int = 1) -> Callable[[str], int]:
    """An argparse ``type=``: a TCP/UDP port number in lo..65535 (``lo=0``: 0 allowed where
    the option gives 0 a meaning)."""
    return count(lo, 65535, "a port")


def check_key_segment(text: str) -> str:
    """``text`` if it can be one chunk of a zenoh key expression (a swarm name in
    ``gs/<swarm>/...``; the rules are in the module docstring), else ValueError saying
    why."""
    if not text:
        raise ValueError("expected a non-empty name")
    if len(text) > MAX_KEY_SEGMENT:
        raise ValueError(f"expected at most {MAX_KEY_SEGMENT} characters, found {len(text)}")
    bad = sorted({c for c in text if c in _KEY_FORBIDDEN})
    if bad:
        raise ValueError(f"{text!r}: expected a name without {' '.join(repr(c) for c in bad)} "
                         "(zenoh's key separator, wildcards and reserved characters: "
                         "/ * $ ? # @)")
    if any(c.isspace() or not c.isprintable() for c in text):
        raise ValueError(f"{text!r}: expected a name without spaces or control characters")
    return text


def key_segment(text: str) -> str:
    """An argparse ``type=`` for ``--swarm`` and the like (:func:`check_key_segment`)."""
    try:
        return check_key_segment(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr,
    ``PROG: error: argument --beacon-hz: expected ... (see PROG --help)``, exit 2 — not the
    usage block followed by the error."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
