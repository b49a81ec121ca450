"""Renderers of a monitor snapshot (``MonitorState.snapshot()``): a rich renderable for the
live view and a compact plain-text block (no cursor control) for pipes, logs and SSH
terminals without ANSI. Pure functions of the snapshot dict; network strings are always
inserted as rich ``Text`` (never parsed as markup)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from rich import box
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gscommon.kinds import EventKind, parse_vehicle

__all__ = ["agent_cells", "closest_text", "render_plain", "render_rich", "sparkline",
           "status_text"]

BLOCKS = "▁▂▃▄▅▆▇█"
ASCII_BLOCKS = "_.-=+*#@"
# late: control-tick lateness, lat: estimate latency (neighbour publish -> receive), both
# p50/p99 [ms]; link: the agent's vehicle state, "*" = armed; safe: "on" while the
# collision filter changes the agent's command
COLUMNS = ("id", "slot", "link", "GA", "safe", "nbrs", "|e1| m", "|δ| m", "est err", "Hz",
           "late ms", "lat ms", "cpu%")
ASCII_COLUMNS = ("id", "slot", "link", "GA", "safe", "nbrs", "|e1| m", "|d| m", "est err",
                 "Hz", "late ms", "lat ms", "cpu%")
_MIN_WIDTH = (2, 4, 9, 3, 4, 4)  # the identifying columns never collapse on a narrow terminal


def _n(x: Any, spec: str = ".3g") -> str:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return "n/a"
    return format(x, spec)


def sparkline(values: Sequence[float | None], width: int = 24, ascii_only: bool = False) -> str:
    """The last ``width`` values as block characters on a log scale (V and Σ‖δ‖² span
    decades); unknown or non-positive values are blanks."""
    chars = ASCII_BLOCKS if ascii_only else BLOCKS
    vals = list(values)[-width:]
    logs = [math.log10(v) if isinstance(v, int | float) and math.isfinite(v) and v > 0 else None
            for v in vals]
    known = [x for x in logs if x is not None]
    if not known:
        return " " * len(vals)
    lo, hi = min(known), max(known)
    span = hi - lo
    out = []
    for x in logs:
        if x is None:
            out.append(" ")
        else:
            k = 0 if span < 1e-12 else round((x - lo) / span * (len(chars) - 1))
            out.append(chars[k])
    return "".join(out)


def _link(vehicle: Any) -> str:
    if not isinstance(vehicle, str) or not vehicle:
        return "n/a"
    r = parse_vehicle(vehicle)
    return str(r.state)[:22] + ("*" if r.armed else "")  # hold_leader_restarted


def _slot_cell(a: dict[str, Any]) -> str:
    """The slot, or what it is when the agent does not hold it; ``!`` marks no leader
    path."""
    state = a.get("slot_state")
    if state == "joining":
        return "join"
    if state == "out":
        return "out"
    slot = str(a["slot"]) if a.get("slot") is not None else "n/a"
    if state == "beaten":
        slot += " lost"
    return slot + ("!" if a.get("leader_path") is False else "")


def _delta_cell(a: dict[str, Any]) -> str:
    """‖δ‖ from truth, else from the agent's beacon (marked ``(est)``); ``DRIFT`` when the
    monitor flags it."""
    d = a.get("delta_m")
    est = d is None and a.get("drift_src") == "estimate"
    txt = _n(a.get("drift_m") if est else d, ".4f") + (" (est)" if est else "")
    return txt + (" DRIFT" if a.get("drift") is True else "")


def agent_cells(a: dict[str, Any]) -> list[str]:
    """One agent row as display strings, in ``COLUMNS`` order."""
    ga = a.get("assignment")
    nb = a.get("neighbours") or []
    return [
        str(a.get("id")),
        _slot_cell(a),
        _link(a.get("vehicle")) if a.get("status") != "left" else "left",
        "n/a" if ga is None else ("on" if ga else "off"),
        "on" if a.get("safety_active") is True else "-",
        ",".join(str(x) for x in nb) or "-",
        _n(a.get("e1_m"), ".4f"),  # metres to 0.1 mm; the JSON keeps full precision
        _delta_cell(a),
        _n(a.get("est_err_m"), ".4f"),
        _n(a.get("loop_hz"), ".0f"),
        f"{_n(a.get('late_p50_ms'), '.1f')}/{_n(a.get('late_p99_ms'), '.1f')}",
        f"{_n(a.get('lat_p50_ms'), '.1f')}/{_n(a.get('lat_p99_ms'), '.1f')}",
        _n(a.get("cpu_pct"), ".0f"),
    ]


def _header(s: dict[str, Any]) -> str:
    m = s.get("mission") or {}
    mt = m.get("t_s")
    sc = f" ({s['scenario']})" if s.get("scenario") else ""
    exp = s.get("expected")
    alive = f"{s.get('alive', 0)}/{exp}" if exp is not None else str(s.get("alive", 0))
    when = (f"{_n(mt, '.2f')} s" if mt is not None else
            "over" if m.get("leader") in ("lost", "restarted", "ended") else "not started")
    return (f"swarm {s.get('swarm')}{sc}  mission {when}  leader {m.get('leader')}  "
            f"alive {alive}  swaps seen {s.get('swaps', 0)}")


def closest_text(s: dict[str, Any]) -> tuple[str, bool]:
    """(the header's separation part, flagged): ``closest 3-4 0.52 m`` (``(est.)`` when
    from the estimates), ``BELOW min_separation 0.6 m`` / ``CONTACT`` when so, the
    plant's contacts seen and any slot held by two live agents; flagged when below the
    separation, any contact was seen or a slot is held twice."""
    c = s.get("closest")
    ct = s.get("contacts")
    ct = ct if isinstance(ct, dict) else {}
    parts: list[str] = []
    flagged = False
    if isinstance(c, dict):
        pair = c.get("pair") or ["?", "?"]
        txt = f"closest {pair[0]}-{pair[1]} {_n(c.get('distance_m'), '.2f')} m"
        if c.get("source") == "estimates":
            txt += " (est.)"
        if c.get("contact"):
            txt += " CONTACT"
        elif c.get("below_min_separation"):
            txt += f" BELOW min_separation {_n(c.get('min_separation_m'), '.3g')} m"
        flagged = bool(c.get("below_min_separation") or c.get("contact"))
        parts.append(txt)
    seen = ct.get("seen") if isinstance(ct.get("seen"), int) else 0
    if seen:
        active = ct.get("active") or []
        parts.append(f"CONTACTS {seen}" + (" (now " + ", ".join(
            f"{p[0]}-{p[1]}" for p in active[:4]) + ")" if active else ""))
        flagged = True
    conflicts = s.get("slot_conflicts") or []
    if conflicts:
        parts.append("SLOT HELD TWICE " + ", ".join(
            f"{c.get('slot')}: {'+'.join(str(x) for x in c.get('agents') or [])}"
            for c in conflicts[:4] if isinstance(c, dict)))
        flagged = True
    return "  ".join(parts), flagged


def status_text(s: dict[str, Any]) -> tuple[str, bool]:
    """(the header's status part, flagged): ``status ok``, or ``status WARN: drift 2,3 (> 0.47
    m from their goals about the leader); vehicle 1``."""
    st = s.get("status")
    if not isinstance(st, dict):
        return "", False
    flags = [str(f)[:40] for f in (st.get("flags") or [])][:8]
    if not flags:
        return "status ok", False
    thr = st.get("drift_threshold_m")
    flags = [f + (f" (> {_n(thr, '.2g')} m from goal vs leader)" if f.startswith("drift")
                  and thr is not None else "") for f in flags]
    return "status WARN: " + "; ".join(flags), True


def _sums(s: dict[str, Any], ascii_only: bool) -> str:
    tr = s.get("trend") or {}
    d2 = s.get("sum_delta_sq")
    d2s = _n(d2, ".3g") if s.get("scenario") else "n/a (needs --scenario)"
    mal = s.get("malformed") or {}
    by = ", ".join(f"{k} {v}" for k, v in sorted((mal.get("by_source") or {}).items()))
    sig = "sum|d|^2" if ascii_only else "Σ‖δ‖²"
    return (f"V {_n(s.get('V'), '.3g')} [{sparkline(tr.get('V') or [], ascii_only=ascii_only)}]"
            f"  {sig} {d2s} [{sparkline(tr.get('sum_delta_sq') or [], ascii_only=ascii_only)}]"
            f"  malformed {mal.get('total', 0)}" + (f" ({by})" if by else ""))


def _event_line(e: dict[str, Any]) -> str:
    mt = e.get("mission_t_s")
    wall = e.get("wall_unix_s")
    if isinstance(mt, int | float):
        when = f"t={mt:8.2f}"
    elif isinstance(wall, int | float) and math.isfinite(wall):
        when = time.strftime("%H:%M:%S", time.localtime(wall)) + f".{int(wall * 10) % 10}"
    else:
        when = f"-{_n(e.get('age_s'), '.1f')}s"
    agent = e.get("agent")
    kind = e.get("kind")
    who = (f"agent {agent}" if agent is not None else
           "ground" if kind in ("cmd", "malformed") else
           "plant" if kind == EventKind.CONTACT else "leader")
    return f"{when} {who}: {e.get('text')}"


def insecure_banner(endpoint: str) -> str:
    """The warning a monitor on an unauthenticated swarm shows above everything."""
    return f"INSECURE: anyone who reaches {endpoint} can command this swarm"


def render_plain(s: dict[str, Any], max_events: int = 8, status_line: str | None = None,
                 ascii_only: bool = False, after_seq: int = 0,
                 banner: str | None = None) -> str:
    """A compact text block (fixed-width columns, no escape codes). Only events with a
    ``seq`` above ``after_seq`` are listed (a scrolling log shows each line once).
    ``banner``: a warning line above the block (:func:`insecure_banner`)."""
    cols = ASCII_COLUMNS if ascii_only else COLUMNS
    rows = [list(cols)] + [agent_cells(a) for a in s.get("agents") or []]
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    sep, _ = closest_text(s)
    status, _ = status_text(s)
    lines = [f"!! {banner} !!"] if banner else []
    lines.append("== goalswap monitor: " + _header(s) + (f"  {sep}" if sep else "")
                 + (f"  {status}" if status else ""))
    if status_line:
        lines.append(status_line)
    lines.append(_sums(s, ascii_only))
    for r in rows:
        lines.append("  ".join(c.rjust(w) if i != 2 else c.ljust(w)
                               for i, (c, w) in enumerate(zip(r, widths, strict=True))))
    new = [e for e in s.get("events") or [] if int(e.get("seq", 0)) > after_seq]
    if new:
        more = len(new) - max_events
        lines.append("events:" + (f" ({more} earlier not shown)" if more > 0 else ""))
        lines += ["  " + _event_line(e) for e in new[-max_events:]]
    text = "\n".join(lines)
    return text.encode("ascii", "replace").decode() if ascii_only else text


_STATUS_STYLE = {"ok": "", "drift": "red", "stale": "yellow", "left": "dim", "silent": "dim",
                 "unknown": "magenta", "vehicle": "red", "joining": "yellow", "beaten": "red",
                 "out": "red", "no_leader_path": "red"}


def render_rich(s: dict[str, Any], max_events: int = 10,
                status_line: str | None = None, banner: str | None = None) -> RenderableType:
    """Header, agent table and event log for ``rich.live.Live``; ``banner`` in red above."""
    head = Text(_header(s), style="bold")
    sep, flagged = closest_text(s)
    if sep:
        head.append("  " + sep, style="bold red" if flagged else "bold")
    status, warn = status_text(s)
    if status:
        head.append("  " + status, style="bold red" if warn else "bold green")
    parts: list[RenderableType] = [Text(banner, style="bold white on red")] if banner else []
    parts.append(head)
    if status_line:
        parts.append(Text(status_line, style="cyan"))
    parts.append(Text(_sums(s, False)))
    table = Table(expand=False, pad_edge=False, show_edge=False, header_style="bold",
                  box=box.SIMPLE_HEAD, padding=(0, 1), collapse_padding=True)
    for i, c in enumerate(COLUMNS):
        table.add_column(c, justify="left" if i == 2 else "right", no_wrap=True,
                         min_width=_MIN_WIDTH[i] if i < len(_MIN_WIDTH) else None)
    safe_col = COLUMNS.index("safe")
    for a in s.get("agents") or []:
        table.add_row(*(Text(c, style="bold magenta" if k == safe_col and c == "on" else "")
                        for k, c in enumerate(agent_cells(a))),
                      style=_STATUS_STYLE.get(str(a.get("status")), ""))
    parts.append(table)
    log = Text()
    for e in (s.get("events") or [])[-max_events:]:
        log.append(_event_line(e) + "\n", style="yellow" if e.get("level") == "warn" else "")
    if not log.plain:
        log.append("(no events yet)", style="dim")
    log.rstrip()
    parts.append(Panel(log, title="events", title_align="left", border_style="dim"))
    return Group(*parts)
