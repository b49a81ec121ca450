"""A dependency-free progress bar on stderr for long runs (only when stderr is a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar"]


class ProgressBar:
    """``update(frac)`` redraws the bar when ``frac`` (0..1) moved by 1 % or more, with the
    elapsed time and an estimate of the rest; ``close()`` draws 100 % and ends the line."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.t0 = time.perf_counter()
        self._last = -1.0

    def update(self, frac: float) -> None:
        frac = min(max(frac, 0.0), 1.0)
        if frac - self._last < 0.01 and frac < 1.0:
            return
        self._last = frac
        filled = int(round(frac * self.width))
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        self.stream.write(f"\r{self.label:<24} [{'#' * filled}{'.' * (self.width - filled)}] "
                          f"{100 * frac:5.1f}%  {el:5.1f}s  eta {eta:5.1f}s")
        self.stream.flush()

    def close(self) -> None:
        self.update(1.0)
        self.stream.write("\n")
        self.stream.flush()
