"""Contact between hosted vehicles: the plant's ground-truth collision check (pure).

Two vehicles are *in contact* while their centres are closer than ``2 r`` (r = the
scenario's ``[safety] vehicle_radius_m``): the contact *starts* the first check the pair is
closer than ``2 r`` and *ends* the first check it is farther than ``2 r (1 + hysteresis)``
(10 %), so a pair grazing the threshold reports one contact, not a burst. Between the two
the pair's closest distance is tracked.

:meth:`ContactDetector.update` takes every hosted vehicle's true position (n, 3) [m] and
the plant time [s] and returns the changes; it screens all pairs with one (n, n) Gram
matrix (~13 us for 40 vehicles, ~9 us for 5), so the plant runs it on every loop pass.
:func:`contact_event` turns a change into the wire ``Event`` the plant publishes on
``events/plant`` (agent 0: not a follower). The zenoh and logging side is in
:mod:`sim_plant.server`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gscommon.truth import CONTACT_EVENT
from gscommon.wire import Event

__all__ = ["CONTACT_EVENT", "CONTACT_HYSTERESIS", "Contact", "ContactDetector",
           "contact_event"]

CONTACT_HYSTERESIS = 0.1  # a contact ends beyond 2 r (1 + this)


@dataclass(frozen=True)
class Contact:
    """A contact starting or ending between vehicles ``vehicles`` (ids, lower first)."""

    vehicles: tuple[int, int]
    phase: str  # "start" | "end"
    t_s: float  # plant time of the check that saw the change [s]
    distance_m: float  # centre distance at that check [m]
    min_distance_m: float  # closest during the contact so far (start: = distance_m)
    duration_s: float = 0.0  # end: time since the start [s]


@dataclass
class _Open:
    start_s: float
    min_m: float


class ContactDetector:
    """Tracks which pairs of ``vehicle_ids`` (row order of the positions) are in contact."""

    def __init__(self, vehicle_ids: Sequence[int], radius_m: float,
                 hysteresis: float = CONTACT_HYSTERESIS) -> None:
        if not radius_m > 0 or not math.isfinite(radius_m):
            raise ValueError(f"expected a positive vehicle radius, found {radius_m}")
        if not hysteresis >= 0:
            raise ValueError(f"expected hysteresis >= 0, found {hysteresis}")
        self.vehicle_ids = tuple(int(v) for v in vehicle_ids)
        self.n = len(self.vehicle_ids)
        self.contact_m = 2.0 * radius_m
        self.release_m = self.contact_m * (1.0 + hysteresis)
        self._release2 = self.release_m ** 2
        self._ii, self._jj = np.triu_indices(self.n, k=1)
        self._flat = self._ii * self.n + self._jj
        self._open: dict[int, _Open] = {}  # pair index (into _ii/_jj) -> open contact
        self.count = 0  # contacts started

    @property
    def active(self) -> tuple[tuple[int, int], ...]:
        """Pairs (vehicle ids) in contact now."""
        return tuple(sorted(self._pair(k) for k in self._open))

    def _pair(self, k: int) -> tuple[int, int]:
        a, b = self.vehicle_ids[self._ii[k]], self.vehicle_ids[self._jj[k]]
        return (a, b) if a < b else (b, a)

    def update(self, pos_m: np.ndarray, t_s: float) -> list[Contact]:
        """Check every pair at positions ``pos_m`` (n, 3) [m] (rows = ``vehicle_ids``) at
        plant time ``t_s`` [s]; returns the contacts that started or ended, ends first."""
        if pos_m.ndim != 2 or pos_m.shape[0] != self.n:
            raise ValueError(f"expected positions of shape ({self.n}, d), found {pos_m.shape}")
        if self.n < 2:
            return []
        # screen with the Gram matrix (|a|^2 + |b|^2 - 2 a.b: one matmul, half the cost of
        # the pairwise differences at n = 40) relative to vehicle 0 (small numbers: the
        # formation's size, not its distance from home), with a slack far above its rounding
        # error; the candidates and the open contacts then get exact differences
        q = pos_m - pos_m[0]
        sq = np.einsum("ij,ij->i", q, q)
        g = q @ q.T
        g *= -2.0
        g += sq[:, None]
        g += sq
        slack = 1e-9 * (1.0 + float(sq.max()))
        cand = np.flatnonzero(g.take(self._flat) < self._release2 + slack)
        if cand.size == 0 and not self._open:
            return []
        ks = sorted(set(cand.tolist()) | set(self._open))
        diff = pos_m[self._ii[ks]] - pos_m[self._jj[ks]]
        dist = dict(zip(ks, np.sqrt(np.einsum("ij,ij->i", diff, diff)).tolist(), strict=True))
        out: list[Contact] = []
        for k in sorted(self._open):
            oc, d = self._open[k], dist[k]
            if d < self.release_m:
                oc.min_m = min(oc.min_m, d)
                continue
            del self._open[k]
            out.append(Contact(self._pair(k), "end", t_s, d, oc.min_m, t_s - oc.start_s))
        for k in ks:
            d = dist[k]
            if k in self._open or not d < self.contact_m:
                continue
            self._open[k] = _Open(t_s, d)
            self.count += 1
            out.append(Contact(self._pair(k), "start", t_s, d, d))
        return out


def contact_event(c: Contact, t_us: int) -> Event:
    """The ``contact`` event for ``c``, stamped ``t_us`` (wall clock [us since epoch])::

        {"vehicles": [i, j], "distance_m": d, "phase": "start"|"end", "plant_t_s": t,
         "min_distance_m": closest so far, "duration_s": end only}
    """
    data: dict[str, Any] = {"vehicles": list(c.vehicles), "distance_m": c.distance_m,
                            "phase": c.phase, "plant_t_s": c.t_s,
                            "min_distance_m": c.min_distance_m}
    if c.phase == "end":
        data["duration_s"] = c.duration_s
    return Event(0, t_us, CONTACT_EVENT, data)
