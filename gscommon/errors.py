"""The one exception base shared by every goalswap package, and the output-directory check
every command that writes a run directory makes before it starts its work."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["GoalswapError", "make_output_dir"]


class GoalswapError(Exception):
    """Base of every error goalswap raises on purpose; the CLI prints these without a traceback."""


def make_output_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as a directory to write into (created with its parents), or a
    :class:`GoalswapError` naming the option and what is wrong (an existing file, no
    permission, a read-only file system) — before a simulation or a flight, not after."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise GoalswapError(f"{option} {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GoalswapError(f"{option} {out}: cannot create it: {exc.strerror or exc}") from None
    probe = out / ".goalswap-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise GoalswapError(f"{option} {out}: cannot write into it: {exc.strerror or exc}") \
            from None
    return out
