"""What a ``goalswap up`` run comes to (pure: no processes, no zenoh): its one-line result,
its exit status, the plant's health that can make it *degraded*, and the field summary line.

The result is, by precedence, ``collision: ...`` (two vehicles touched), ``failed: ...``
(it could not start, or an internal error), ``degraded: ...`` (the plant's physics ran
slower than ``1 - DEGRADED_SKIP_SHARE`` x real time over its life, start-up included: a plant
behind at the start lags the whole mission), ``stopped: <reason>`` or ``ok``; a result
that a higher one replaces is kept after it in parentheses. The plant's figures come from
its ``plant/stats`` key (gscommon/plant_stats.py), read through the up's SwarmWatch.
"""

from __future__ import annotations

from typing import Any

from gscommon.plant_stats import PlantStats

__all__ = ["DEGRADED_SKIP_SHARE", "PlantHealth", "exit_status", "plant_timing",
           "print_summary", "run_result"]

DEGRADED_SKIP_SHARE = 0.02


def _warn_at(old: int, new: int) -> bool:
    """True when the overrun count passed 1, 10, 100 or a multiple of 1000 going from
    ``old`` to ``new`` (the plant's own log warns at the same counts)."""
    return any(old < t <= new for t in (1, 10, 100)) or new // 1000 > old // 1000


class PlantHealth:
    """The plant's newest statistics and the warnings ``up`` relays live from them."""

    def __init__(self) -> None:
        self.latest: PlantStats | None = None
        self.warnings = 0

    def update(self, stats: PlantStats | None) -> str | None:
        """Take the newest sample (None: none yet); the warning to relay, if any."""
        if stats is None or stats is self.latest:
            return None
        old = self.latest.overruns if self.latest is not None else 0
        self.latest = stats
        if not _warn_at(old, stats.overruns):
            return None
        self.warnings += 1
        return (f"the plant's physics fell behind the wall clock ({stats.overruns} times, "
                f"{stats.skipped_s:.3f} s of simulated time skipped so far): the machine is "
                f"overloaded, vehicles lag the mission clock")


def plant_timing(stats: PlantStats | None) -> dict[str, float] | None:
    """``up.json``'s ``plant``: real-time factor, physics time skipped [s], overruns."""
    if stats is None:
        return None
    return {"real_time_factor": stats.real_time_factor, "skipped_s": stats.skipped_s,
            "overruns": stats.overruns}


def run_result(result: str, plant: dict[str, float] | None, collision: str | None) -> str:
    """The final result from the flight's own (``ok``, ``stopped: ...``, ``failed: ...``),
    the plant's timing and the collision line (None: no contact)."""
    degraded = plant is not None and plant["real_time_factor"] < 1.0 - DEGRADED_SKIP_SHARE
    if degraded and not result.startswith("failed"):
        assert plant is not None
        result = (f"degraded: the plant's physics ran at {plant['real_time_factor']:.2f}x "
                  f"real time ({plant['skipped_s']:.1f} s skipped): the machine was "
                  f"overloaded, vehicles lagged the mission clock and the figures do not show "
                  f"the controller's performance"
                  + (f" ({result})" if result != "ok" else ""))
    if collision is not None:
        result = collision + (f" ({result})" if result != "ok" else "")
    return result


def exit_status(result: str, mission_started: bool, clean: bool) -> int:
    """0 for a mission that ran and stopped cleanly (``clean``: every child exited by
    itself, no port left bound, none died), else 1."""
    if not mission_started or result.startswith(("failed", "degraded", "collision")):
        return 1
    return 0 if clean else 1


def print_summary(summary: dict[str, Any]) -> None:
    """One line on the field run of a ``summary.json`` (nothing without one)."""
    run = summary.get("field")
    if not isinstance(run, dict):
        return
    final = run.get("final", {})
    print(f"field run: {run.get('n_swaps', 0)} swaps, int V dt = {run.get('integral_V', 0):.4g}"
          f", int sum|d|^2 dt = {run.get('integral_sum_delta_sq', 0):.4g}, max|d| at "
          f"t = {final.get('t', 0):.2f} s: {final.get('max_delta_norm', 0):.3g} m"
          + _closest_text(run), flush=True)


def _closest_text(run: dict[str, Any]) -> str:
    sep, pair = run.get("min_separation_m"), run.get("min_separation_pair") or []
    if not isinstance(sep, int | float):
        return ""
    return f", closest pair {'-'.join(map(str, pair))} {sep:.3g} m"
