"""Range-filtered estimate traffic: publish under the current cell, subscribe to the 3^d
cells around a home cell re-centred with hysteresis (gscommon.keys.CellGrid). A re-centre
declares the new subscribers before undeclaring the old ones, so no neighbour is missed
during the switch. It also declares the publishers of the whole block: until the next
re-centre the agent stays inside it (less than the margin outside home), so moving from
cell to cell — take-off, a vehicle dithering on a boundary — declares nothing. Before the
mission starts the vehicles are at rest, so every declaration of a flight that does not
leave its first home happens before the mission clock runs."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import numpy as np
import zenoh

from gscommon.keys import CellGrid, Keys

__all__ = ["CellSubscriptions"]


class CellSubscriptions:
    def __init__(self, session: zenoh.Session, keys: Keys, grid: CellGrid, agent_id: int,
                 ring: int = 32, count: Callable[[str], None] | None = None) -> None:
        """``count(what)``: called at every (un)declaration while flying (``decl_cell_sub``,
        ``undecl_cell_sub``, ``decl_cell_pub``, ``undecl_cell_pub``)."""
        self.session = session
        self.keys = keys
        self.grid = grid
        self.agent_id = agent_id
        self.ring = ring
        self.home: tuple[int, ...] | None = None
        self.subs: dict[tuple[int, ...], zenoh.Subscriber] = {}
        self.pubs: dict[tuple[int, ...], zenoh.Publisher] = {}
        self.recentres = 0
        self._count = count if count is not None else (lambda what: None)

    def update(self, p: Sequence[float] | np.ndarray) -> bool:
        """Re-centre if needed; True when the subscription block changed."""
        if self.home is not None and not self.grid.needs_recentre(self.home, p):
            return False
        home = self.grid.cell_of(p)
        want = set(self.grid.block(home))
        for cell in want - set(self.subs):  # declare new first
            self.subs[cell] = self.session.declare_subscriber(
                self.keys.est_cell(self.grid.name(cell)), zenoh.handlers.RingChannel(self.ring),
                allowed_origin=zenoh.Locality.REMOTE)  # not our own echo
            self._count("decl_cell_sub")
        for cell in want - set(self.pubs):
            self._declare_pub(cell)
        for cell in set(self.subs) - want:  # then let the old ones go
            self.subs.pop(cell).undeclare()
            self._count("undecl_cell_sub")
        for cell in set(self.pubs) - want:
            self.pubs.pop(cell).undeclare()
            self._count("undecl_cell_pub")
        self.home = home
        self.recentres += 1
        return True

    def poll(self) -> Iterator[zenoh.Sample]:
        for sub in self.subs.values():
            while (smp := sub.try_recv()) is not None:
                yield smp

    def _declare_pub(self, cell: tuple[int, ...]) -> zenoh.Publisher:
        pub = self.pubs[cell] = self.session.declare_publisher(
            self.keys.est(self.grid.name(cell), self.agent_id),
            congestion_control=zenoh.CongestionControl.DROP, express=True)
        self._count("decl_cell_pub")
        return pub

    def publish(self, p: Sequence[float] | np.ndarray, payload: bytes) -> None:
        """Under the cell of ``p`` (declared with the block; outside it — :meth:`update`
        not called since the agent moved — declared now)."""
        cell = self.grid.cell_of(p)
        pub = self.pubs.get(cell)
        if pub is None:
            pub = self._declare_pub(cell)
        pub.put(payload)

    def close(self) -> None:
        for sub in self.subs.values():
            sub.undeclare()
        for pub in self.pubs.values():
            pub.undeclare()
        self.subs.clear()
        self.pubs.clear()
