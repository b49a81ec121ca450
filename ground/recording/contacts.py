"""Vehicle contacts as the ground reports them (pure): the plant's ``contact`` events
(``events/plant``, sim_plant/contact.py) or a field summary's ``contacts`` list in, one
:class:`ContactReport` per contact out, and the verdict line ``goalswap up`` prints.

A contact is one ``start`` event of a pair; its distance is the closest the pair came
(the matching ``end`` event's ``min_distance_m``) when the end was seen, else the distance
at the start. An ``end`` whose start was not seen (published before the subscriber joined,
e.g. vehicles placed in contact) is a contact too, dated by its ``duration_s``. Duplicate
deliveries (same pair, phase and plant time) count once.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from gscommon.truth import CONTACT_EVENT  # the plant's, on events/plant
from gscommon.wire import Event

__all__ = ["CONTACT_EVENT", "ContactReport", "collision_result", "contacts_from_events",
           "contacts_from_summary"]


@dataclass(frozen=True)
class ContactReport:
    vehicles: tuple[int, int]
    t_s: float | None  # mission time of the start [s]; None: unknown (no mission clock)
    distance_m: float  # the closest known distance of the pair during the contact [m]
    plant_t_s: float | None = None  # plant clock of the start [s]


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _pair(x: Any) -> tuple[int, int] | None:
    if (isinstance(x, list | tuple) and len(x) == 2 and
            all(type(v) is int and v > 0 for v in x) and x[0] != x[1]):
        a, b = int(x[0]), int(x[1])
        return (a, b) if a < b else (b, a)
    return None


def _reports(items: Iterable[tuple[Mapping[str, Any], float | None]]) -> list[ContactReport]:
    """(event data, mission time) in arrival order -> one report per start, oldest first."""
    seen: set[tuple[Any, ...]] = set()
    open_: dict[tuple[int, int], int] = {}  # pair -> index in out of its unmatched start
    out: list[ContactReport] = []
    for d, t_s in items:
        pair = _pair(d.get("vehicles"))
        phase = d.get("phase")
        dist = _num(d.get("distance_m"))
        if pair is None or dist is None or phase not in ("start", "end"):
            continue
        plant_t = _num(d.get("plant_t_s"))
        ident = (pair, phase, plant_t)
        if ident in seen:
            continue
        seen.add(ident)
        if phase == "start":
            open_[pair] = len(out)
            out.append(ContactReport(pair, t_s, dist, plant_t))
        elif pair in open_:
            k = open_.pop(pair)
            closest = _num(d.get("min_distance_m"))
            if closest is not None and closest < out[k].distance_m:
                c = out[k]
                out[k] = ContactReport(c.vehicles, c.t_s, closest, c.plant_t_s)
        else:  # the start went unseen (it came before this subscriber): dated from the end
            dur = _num(d.get("duration_s")) or 0.0
            closest = _num(d.get("min_distance_m"))
            out.append(ContactReport(pair, t_s - dur if t_s is not None else None,
                                     min(dist, closest) if closest is not None else dist,
                                     plant_t - dur if plant_t is not None else None))
    out.sort(key=lambda c: (c.t_s is None, c.t_s if c.t_s is not None else 0.0))
    return out


def contacts_from_events(events: Iterable[Event], offset_s: float | None) -> list[ContactReport]:
    """Reports from live ``contact`` events; ``offset_s`` = wall - mission clock (the
    leader's ``stamp_us - t_us`` while it runs), None before the mission clock is known."""
    items = []
    for ev in events:
        if ev.kind != CONTACT_EVENT:
            continue
        t = ev.t_us * 1e-6 - offset_s if offset_s is not None and ev.t_us > 0 else None
        items.append((ev.data, t))
    return _reports(items)


def contacts_from_summary(summary: Mapping[str, Any] | None) -> list[ContactReport]:
    """Reports from ``summary["field"]["contacts"]`` (what ``goalswap plot`` writes)."""
    field = summary.get("field") if isinstance(summary, Mapping) else None
    raw = field.get("contacts") if isinstance(field, Mapping) else None
    if not isinstance(raw, list):
        return []
    return _reports((c, _num(c.get("t_s"))) for c in raw if isinstance(c, Mapping))


def collision_result(contacts: Sequence[ContactReport]) -> str | None:
    """``collision: vehicles i and j at t = T s (D m)`` for the first contact (and how many
    there were in all), None without contacts."""
    if not contacts:
        return None
    c = contacts[0]
    a, b = c.vehicles
    if c.t_s is not None:
        when = f"t = {c.t_s:.2f} s" + (" (before the mission)" if c.t_s < 0 else "")
    elif c.plant_t_s is not None:
        when = f"plant t = {c.plant_t_s:.2f} s"
    else:
        when = "an unknown time"
    more = f"; {len(contacts)} contacts in all" if len(contacts) > 1 else ""
    return f"collision: vehicles {a} and {b} at {when} ({c.distance_m:.3g} m){more}"
