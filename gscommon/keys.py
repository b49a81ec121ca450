"""The zenoh key space ``gs/<swarm>/...`` and the spatial cells used for range filtering.

| key                          | publisher | content (gscommon.wire)            |
|------------------------------|-----------|------------------------------------|
| ``leader/state``             | leader    | LeaderState at the control rate    |
| ``est/<cell>/<agent>``       | agent     | Estimate at the beacon rate (20 Hz)|
| ``ctl/<agent>``              | agent     | Estimate at the control rate       |
| ``swap/<dest>/<src>``        | agent src | Swap (two-phase protocol) to dest  |
| ``auction/<agent>``          | agent     | mission-start auction message      |
|                              |           | (agent/core/auction_agent.py)      |
| ``telemetry/<agent>``        | agent     | Telemetry ~10 Hz                   |
| ``events/<agent>``           | any       | Event on change (``events/leader``:|
|                              |           | mission_start, mission_end;        |
|                              |           | ``events/plant``: contact)         |
| ``cmd``                      | ground    | Command                            |
| ``ack/<agent>``              | agent     | CommandAck                         |
| ``truth/<vehicle>``          | plant     | ground truth (never read by agents)|
|                              |           | (gscommon.truth)                   |
| ``plant/stats``              | plant     | PlantStats ~1 Hz: real-time factor |
|                              |           | (gscommon.plant_stats)             |
| liveliness ``alive/<agent>`` | agent     | membership token                   |
| liveliness ``ready/<agent>`` | agent     | its vehicle is in OFFBOARD         |
| liveliness ``leader/alive``  | leader    | the leader is up (failsafe input)  |

Every per-agent key ends in its sender's id (``swap/<dest>/<src>`` names both), so the
router's access control binds each key to one authenticated role and every receiver checks
that a payload's claimed sender is the one its key names (gscommon/binding.py).

Cells: an agent publishes its estimate under the cell of its current position and
subscribes to the 3^d cells around a *home* cell that it re-centres with hysteresis. With
cell edge L = (1 + eta) R and re-centring once the agent is eta R or more outside its home
cell, every agent within R of it publishes inside the subscribed block (the agent is less
than eta R from home, the neighbour within R of the agent, and eta R + R <= L). eta = 1
(the default: L = 2 R, a margin of R) is the widest hysteresis the 3^d block allows: take-off
and the first metres of flight re-centre nothing (docs/architecture-notes.md, "Range
filtering").
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

from gscommon.validate import check_key_segment

__all__ = ["CellGrid", "Keys", "agent_of_key"]

MAX_AGENT_ID = 1_000_000


def agent_of_key(key: str) -> int | None:
    """The agent id a per-agent key ends with (``.../alive/3``, ``.../ctl/3``), or None when
    the last segment is not an id in 1..MAX_AGENT_ID (a hostile or foreign key)."""
    tail = key.rpartition("/")[2]
    # "²".isdigit(), yet int("²") raises; and int() of over 4300 digits raises too
    if not (tail.isascii() and tail.isdigit()) or len(tail) > len(str(MAX_AGENT_ID)):
        return None
    n = int(tail)
    return n if 0 < n <= MAX_AGENT_ID else None


class Keys:
    """Key expressions of one swarm."""

    def __init__(self, swarm: str) -> None:
        try:
            check_key_segment(swarm)  # one chunk of a zenoh key expression
        except ValueError as exc:
            raise ValueError(f"swarm name: {exc}") from None
        self.root = f"gs/{swarm}"

    def leader(self) -> str:
        return f"{self.root}/leader/state"

    def leader_alive(self) -> str:
        """The leader's liveliness token: agents fail safe when it disappears mid-mission."""
        return f"{self.root}/leader/alive"

    def est(self, cell: str, agent: int) -> str:
        return f"{self.root}/est/{cell}/{agent}"

    def est_cell(self, cell: str) -> str:
        return f"{self.root}/est/{cell}/*"

    def ctl(self, agent: int | str) -> str:
        return f"{self.root}/ctl/{agent}"

    def est_all(self) -> str:
        return f"{self.root}/est/**"

    def swap(self, dest: int | str, src: int | str) -> str:
        """Where ``src`` sends its swap-protocol messages to ``dest``."""
        return f"{self.root}/swap/{dest}/{src}"

    def swap_inbox(self, me: int) -> str:
        """Every swap-protocol message addressed to ``me`` (any sender)."""
        return f"{self.root}/swap/{me}/*"

    def auction(self, agent: int | str) -> str:
        """Agent ``agent``'s mission-start auction messages (``auction/*``: everyone's)."""
        return f"{self.root}/auction/{agent}"

    def telemetry(self, agent: int | str) -> str:
        return f"{self.root}/telemetry/{agent}"

    def events(self, agent: int | str) -> str:
        return f"{self.root}/events/{agent}"

    def cmd(self) -> str:
        return f"{self.root}/cmd"

    def ack(self, agent: int | str) -> str:
        return f"{self.root}/ack/{agent}"

    def truth(self, vehicle: int | str) -> str:
        return f"{self.root}/truth/{vehicle}"

    def plant_stats(self) -> str:
        """The plant's statistics (gscommon.plant_stats): does its physics keep real time?"""
        return f"{self.root}/plant/stats"

    def alive(self, agent: int | str) -> str:
        return f"{self.root}/alive/{agent}"

    def ready(self, agent: int | str) -> str:
        return f"{self.root}/ready/{agent}"

    def all(self) -> str:
        return f"{self.root}/**"


class CellGrid:
    """Cells of edge (1 + eta) R over the paper frame, re-centred at a margin of eta R; cell
    names like ``3_-1_0``."""

    def __init__(self, comm_range_m: float, dim: int, eta: float = 1.0) -> None:
        if comm_range_m <= 0 or dim not in (2, 3) or not 0 < eta <= 1:
            raise ValueError("CellGrid needs comm_range_m > 0, dim 2 or 3, 0 < eta <= 1")
        self.edge_m = (1.0 + eta) * comm_range_m
        self.margin_m = eta * comm_range_m
        self.dim = dim

    def cell_of(self, p: Sequence[float] | Any) -> tuple[int, ...]:
        return tuple(math.floor(float(x) / self.edge_m) for x in p[: self.dim])

    @staticmethod
    def name(cell: tuple[int, ...]) -> str:
        return "_".join(str(c) for c in cell)

    def block(self, home: tuple[int, ...]) -> list[tuple[int, ...]]:
        """The 3^d cells around ``home``."""
        return [tuple(h + o for h, o in zip(home, off, strict=True))
                for off in itertools.product((-1, 0, 1), repeat=self.dim)]

    def needs_recentre(self, home: tuple[int, ...], p: Sequence[float] | Any) -> bool:
        """True once ``p`` is the margin or more outside the home cell (strictly inside,
        a neighbour within R is strictly inside the block: no boundary case)."""
        for h, x in zip(home, p[: self.dim], strict=True):
            lo = h * self.edge_m - self.margin_m
            hi = (h + 1) * self.edge_m + self.margin_m
            if not lo < float(x) < hi:
                return True
        return False
