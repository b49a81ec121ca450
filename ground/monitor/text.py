"""The monitor's event log lines: one readable line per event kind (pure). Network values
are bounded and never trusted: anything that is not what the kind promises prints as "?"
or "n/a"."""

from __future__ import annotations

import math
from typing import Any

from gscommon.kinds import EventKind
from gscommon.wire import Event

__all__ = ["contact_text", "event_text", "finite", "id_pair", "late_text", "swap_text"]


def finite(x: Any) -> float | None:
    """A finite number, else None (also for the wire's -1 'not available' sentinels)."""
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _fmt(x: Any, spec: str = ".3g") -> str:
    v = finite(x)
    return "n/a" if v is None else format(v, spec)


def _pair(x: Any) -> tuple[str, str]:
    if isinstance(x, list | tuple) and len(x) == 2:
        return str(x[0])[:8], str(x[1])[:8]
    return "?", "?"


def id_pair(x: Any) -> tuple[int, int] | None:
    if (isinstance(x, list | tuple) and len(x) == 2 and
            all(type(v) is int and 0 < v <= 1_000_000 for v in x)):
        a, b = sorted((int(x[0]), int(x[1])))
        return a, b
    return None


def contact_text(d: dict[str, Any]) -> str:
    a, b = _pair(d.get("vehicles"))
    if d.get("phase") == "end":
        return (f"contact of vehicles {a} and {b} ended after {_fmt(d.get('duration_s'), '.2f')}"
                f" s (closest {_fmt(d.get('min_distance_m'), '.3f')} m)")
    return f"CONTACT: vehicles {a} and {b} {_fmt(d.get('distance_m'), '.3f')} m apart"


def swap_text(d: dict[str, Any]) -> str:
    a, b = _pair(d.get("agents"))
    sa, sb = _pair(d.get("slots_before"))
    return (f"swap agents {a}<->{b}: slots {sa},{sb} -> {sb},{sa}  "
            f"e {_fmt(d.get('e_cur'), '.4g')} -> {_fmt(d.get('e_new'), '.4g')}"
            f"  (t={_fmt(d.get('t'), '.2f')} s)")


def late_text(d: dict[str, Any]) -> str:
    """`` (LATE: raised 2.5 s earlier, 3 dropped)`` for an event its publisher held back
    while it had no router (agent/runtime/event_outbox.py); "" otherwise."""
    if d.get("late") is not True:
        return ""
    dropped = d.get("late_dropped")
    return (f" (LATE: raised {_fmt(d.get('late_by_s'), '.3g')} s earlier, router outage"
            + (f"; {str(dropped)[:8]} earlier events dropped" if dropped else "") + ")")


def event_text(ev: Event) -> str:
    d, k = ev.data, ev.kind

    def g(key: str) -> str:
        return str(d.get(key, "?"))[:60]

    if k == EventKind.VEHICLE:
        return f"vehicle {g('state')} (was {g('was')})"
    if k == EventKind.NEIGHBOUR_LEFT:
        return f"dropped neighbour {g('agent')} (its token went away)"
    if k == EventKind.COMMAND_REJECTED:
        return f"vehicle rejected {g('command')} (MAV_RESULT {g('result')}) in {g('state')}"
    if k == EventKind.FAULT:
        return f"fault: {g('what')} {g('detail')}".rstrip()
    if k == EventKind.AGENT_START:
        return f"agent started in slot {g('slot')}"
    if k == EventKind.AGENT_STOP:
        return f"agent stopped (vehicle {g('vehicle')})"
    if k == EventKind.MISSION_START:
        return f"mission clock started ({g('followers_ready')} followers)"
    if k == EventKind.SAFETY_START:
        return f"safety filter engaged (closest neighbour {_fmt(d.get('closest_m'), '.3f')} m)"
    if k == EventKind.SAFETY_END:
        return (f"safety filter released after {_fmt(d.get('duration_s'), '.2f')} s (closest "
                f"{_fmt(d.get('closest_m'), '.3f')} m, max correction "
                f"{_fmt(d.get('max_correction_m_s2'), '.3g')} m/s^2)")
    if k.startswith("swap_"):
        return f"{k}: {g('detail')}"
    body = ", ".join(f"{key}={str(v)[:30]}" for key, v in list(d.items())[:6]
                     if not key.startswith("late"))
    return f"{k}: {body}" if body else k
